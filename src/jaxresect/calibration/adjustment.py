"""The bundle adjustment of a calibration: shared intrinsics, one pose per view, in JAX.

Unknowns: the free intrinsics ``z`` (scaled, see :mod:`.model`) and a pose ``(rvec, tvec)``
per view.  Residuals: the reprojection errors of every corner, pixels, vmapped over the views.
The Jacobian blocks of each view, ``dr_v/dz`` (``2n x m``) and ``dr_v/dpose_v`` (``2n x 6``),
come from :func:`jax.jacfwd` of that view's residuals, vmapped over the views.

Levenberg-Marquardt is the per-frame resection's loop
(:mod:`jaxresect._numerics.levenberg_marquardt`) on the blocks of the normal equations
(:class:`SchurNormal`: Marquardt's scaling of the damping by the diagonal of ``J^T J``); each
step is solved through the Schur complement of the poses, the classic reduction of bundle
adjustment::

    S = U - sum_v W_v V_v^-1 W_v^T          (m x m, m <= 12)

with ``U = sum_v Jz_v^T Jz_v``, ``W_v = Jz_v^T Jp_v``, ``V_v = Jp_v^T Jp_v`` (6 x 6).  A step
costs one vmapped Jacobian, ``V`` 6x6 Cholesky solves and one ``m x m`` solve (lineax), so the
whole adjustment of 40 views takes milliseconds; the whole stacked problem handed to
``optimistix.LevenbergMarquardt`` converges to the same minimum (tests/test_calibration.py
checks it) but costs ~50 ms a step at 40 views x 54 corners, dense.

The covariance of the intrinsics is ``sigma0^2 S^-1`` at the solution (undamped): the
intrinsics block of the inverse normal matrix, i.e. with the poses marginalised, where
``sigma0^2 = |r|^2 / (2 N - m - 6 V)`` (``N`` corners, ``V`` views), as
``cv2.calibrateCameraExtended`` computes its ``stdDeviationsIntrinsics``.

Views are padded to a common corner count (weight 0) and the view count to a multiple of 8,
so calibrations of similar size share one compiled solver; an inactive view (padding, or a
rejected view) has weight 0 and its pose block is replaced by the identity.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import lineax as lx
from jaxtyping import Array

from .._numerics import levenberg_marquardt as _lm
from .._numerics import linalg as _la
from .._runtime import compile as _compile
from .model import Model, view_residuals

__all__ = ["Adjusted", "BoardViews", "SchurNormal", "adjust", "normal_blocks", "precision"]


class BoardViews(eqx.Module):
    """What a calibration's views observed, padded to fixed shapes: the board points
    ``points (V, n, 3)``, the corners ``observed (V, n, 2)``, ``weights (V, n)`` (1 observed,
    0 padding or a rejected corner), ``active (V,)`` (False: the view takes no part), the
    scale of the focal length ``scale`` and the board's size ``length``."""

    points: Array
    observed: Array
    weights: Array
    active: Array
    scale: Array
    length: Array

    @property
    def used(self) -> Array:
        """The weights of the views that take part (zero for inactive views)."""
        return self.weights * self.active[:, None]


class Adjusted(eqx.Module):
    """The outcome of :func:`adjust` (arrays; padded views included)."""

    z: jax.Array  # (m,) scaled free intrinsics
    poses: jax.Array  # (V, 6) rvec, tvec / length_scale
    residuals: jax.Array  # (V, n, 2) pixels, zero for padding
    cov_z: jax.Array  # (m, m) covariance of z (poses marginalised)
    sigma0: jax.Array  # a posteriori standard deviation of a coordinate, pixels
    steps: jax.Array  # LM iterations
    converged: jax.Array  # bool


def residuals_all(model, z, poses, views: BoardViews):
    """Every view's reprojection errors ``(V, n, 2)``, pixels (zero where not used)."""
    full = model.expand(z, views.scale)
    return jax.vmap(view_residuals, (None, 0, 0, 0, 0, None))(
        full, poses, views.points, views.observed, views.used, views.length)


def normal_blocks(model, z, poses, views: BoardViews):
    """Residuals and the blocks of the normal equations (the views that take part).

    Returns ``r (V, n, 2)``, ``U (m, m)``, ``W (V, m, 6)``, ``Vb (V, 6, 6)``, ``gz (m,)``,
    ``gp (V, 6)`` where ``g = J^T r``.
    """
    full_of = lambda z: model.expand(z, views.scale)  # noqa: E731

    def one(pose, P, O, w):
        f = lambda z, p: view_residuals(full_of(z), p, P, O, w, views.length).reshape(-1)  # noqa: E731
        r = f(z, pose)
        Jz, Jp = jax.jacfwd(f, argnums=(0, 1))(z, pose)
        return r, Jz, Jp

    observed = views.observed
    r, Jz, Jp = jax.vmap(one)(poses, views.points, observed, views.used)
    U = jnp.einsum("vki,vkj->ij", Jz, Jz)
    W = jnp.einsum("vki,vkj->vij", Jz, Jp)
    Vb = jnp.einsum("vki,vkj->vij", Jp, Jp)
    gz = jnp.einsum("vki,vk->i", Jz, r)
    gp = jnp.einsum("vki,vk->vi", Jp, r)
    return r.reshape(observed.shape), U, W, Vb, gz, gp


class SchurNormal(_lm.Normal):
    """The normal equations of a bundle adjustment by their blocks: ``U (m, m)`` of the shared
    intrinsics, ``W (V, m, 6)`` between them and each view's pose, ``Vb (V, 6, 6)`` of the
    poses; the unknowns flat, ``(z, poses.ravel())``.  Levenberg-Marquardt's step solves the
    damped system (Marquardt's scaling, ``N + lam diag(N)``) through the Schur complement of
    the poses; an inactive view (padding, rejected) has its pose block replaced by the
    identity, so its pose stays where it is."""

    U: Array
    W: Array
    Vb: Array
    active: Array

    @classmethod
    def of_blocks(cls, r, U, W, Vb, gz, gp, active) -> SchurNormal:
        gp = jnp.where(active[:, None], gp, 0.0)
        N = jnp.zeros((0, 0), U.dtype)      # the dense matrix is never formed
        return cls(objective=jnp.sum(r * r), N=N, g=jnp.concatenate([gz, gp.ravel()]),
                   U=U, W=jnp.where(active[:, None, None], W, 0.0), Vb=Vb, active=active)

    def _split(self, d):
        m = self.U.shape[0]
        return d[:m], d[m:].reshape(-1, 6)

    def step(self, lam):
        gz, gp = self._split(self.g)
        eye6 = jnp.eye(6, dtype=self.U.dtype)
        Ud = self.U + lam * jnp.diag(jnp.maximum(jnp.diag(self.U), 1e-12))
        Vd = self.Vb + lam * jax.vmap(jnp.diag)(
            jnp.maximum(jnp.diagonal(self.Vb, axis1=1, axis2=2), 1e-12))
        Vd = jnp.where(self.active[:, None, None], Vd, eye6)
        cf = jax.vmap(lambda A: jsl.cho_factor(A, lower=True)[0])(Vd)
        solve6 = jax.vmap(lambda L, b: jsl.cho_solve((L, True), b))
        ViWt = solve6(cf, jnp.swapaxes(self.W, 1, 2))  # (V, 6, m)
        Vig = solve6(cf, gp)  # (V, 6)
        S = Ud - jnp.einsum("vim,vmj->ij", self.W, ViWt)
        rhs = -gz + jnp.einsum("vim,vm->i", self.W, Vig)
        S = 0.5 * (S + S.T)
        op = lx.MatrixLinearOperator(S, lx.positive_semidefinite_tag)
        dz = lx.linear_solve(op, rhs, lx.Cholesky(), throw=False).value
        dp = -Vig - jnp.einsum("vmi,i->vm", ViWt, dz)
        dp = jnp.where(self.active[:, None], dp, 0.0)
        d = jnp.concatenate([dz, dp.ravel()])
        return d, jnp.all(jnp.isfinite(d))

    def quadratic(self, d):
        dz, dp = self._split(d)
        return (dz @ self.U @ dz + 2.0 * jnp.einsum("i,vij,vj->", dz, self.W, dp)
                + jnp.einsum("vi,vij,vj->", dp, self.Vb, dp))

    def scale(self):
        return jnp.ones((), self.U.dtype)       # Marquardt's damping is relative already


@_compile.jit(static_argnames=("model", "max_steps"))
def adjust(model: Model, z0, poses0, views: BoardViews, max_steps: int = 100,
           tol: float = 1e-7) -> Adjusted:
    """Levenberg-Marquardt bundle adjustment from ``(z0, poses0)``
    (:func:`jaxresect._numerics.levenberg_marquardt.levenberg_marquardt`, the per-frame
    resection's loop, on :class:`SchurNormal`).

    ``views`` (:class:`BoardViews`): what each view observed.  Converged when the Gauss-Newton step
    still open would move the residuals by less than ``tol`` pixels, or when a step's decrease
    reaches the rounding floor (1e-15 of the objective: an ill-conditioned model, the rational
    one, crawls there); at most ``max_steps`` evaluations.
    """
    m, V = z0.shape[0], poses0.shape[0]

    def system(y):
        r, U, W, Vb, gz, gp = normal_blocks(model, y[:m], y[m:].reshape(V, 6), views)
        return SchurNormal.of_blocks(r, U, W, Vb, gz, gp, views.active)

    sol = _lm.levenberg_marquardt(system, jnp.concatenate([z0, poses0.ravel()]), tol=tol,
                                  max_steps=max_steps, tau=1e-3, tau_rejected=0.0,
                                  flat=1e-15)
    z, p = sol.y[:m], sol.y[m:].reshape(V, 6)
    r, U, W, Vb, _, _ = normal_blocks(model, z, p, views)
    cov_z, sigma0 = precision(r, U, W, Vb, views.used, views.active)
    return Adjusted(z=z, poses=p, residuals=r, cov_z=cov_z, sigma0=sigma0, steps=sol.steps,
                    converged=sol.converged & sol.finite)


def precision(r, U, W, Vb, weights, active):
    """``(cov_z, sigma0)`` at a minimum: ``sigma0^2 S^-1`` with ``S`` the Schur complement of
    the poses (undamped), ``sigma0^2 = |r|^2 / (2 N - m - 6 V)``; ``weights`` already zero for
    inactive views (whose pose blocks are replaced by the identity)."""
    Vd = jnp.where(active[:, None, None], Vb, jnp.eye(6))
    Wm = jnp.where(active[:, None, None], W, 0.0)
    # unrolled Cholesky of the 6x6 blocks (jaxresect._numerics.linalg), not batched LAPACK: see
    # jaxresect.budget
    ViWt = jax.vmap(lambda A, B: _la.cho_solve(_la.cholesky(A)[0], B))(
        Vd, jnp.swapaxes(Wm, 1, 2))
    S = U - jnp.einsum("vim,vmj->ij", Wm, ViWt)
    S = 0.5 * (S + S.T)
    dof = 2 * jnp.sum(weights) - U.shape[0] - 6 * jnp.sum(active)
    sigma0 = jnp.sqrt(jnp.sum(r * r) / jnp.maximum(dof, 1))
    cov_z = sigma0 ** 2 * jnp.linalg.inv(S)
    return 0.5 * (cov_z + cov_z.T), sigma0
