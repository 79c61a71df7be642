"""The bundle adjustment of a calibration: shared intrinsics, one pose per view, in JAX.

Unknowns: the free intrinsics ``z`` (scaled, see :mod:`.model`) and a pose ``(rvec, tvec)``
per view.  Residuals: the reprojection errors of every corner, pixels, vmapped over the views.
The Jacobian blocks of each view, ``dr_v/dz`` (``2n x m``) and ``dr_v/dpose_v`` (``2n x 6``),
come from :func:`jax.jacfwd` of that view's residuals, vmapped over the views.

Levenberg-Marquardt (Marquardt's scaling of the damping by the diagonal of ``J^T J``,
Nielsen's update of the damping) solves each step through the Schur complement of the poses,
the classic reduction of bundle adjustment::

    S = U - sum_v W_v V_v^-1 W_v^T          (m x m, m <= 12)

with ``U = sum_v Jz_v^T Jz_v``, ``W_v = Jz_v^T Jp_v``, ``V_v = Jp_v^T Jp_v`` (6 x 6).  A step
costs one vmapped Jacobian, ``V`` 6x6 Cholesky solves and one ``m x m`` solve (lineax), so the
whole adjustment of 40 views takes milliseconds; the whole stacked problem handed to
``optimistix.LevenbergMarquardt`` converges to the same minimum (the tests check it) but costs
~50 ms a step at 40 views x 54 corners, dense (:func:`solve_dense`).

The covariance of the intrinsics is ``sigma0^2 S^-1`` at the solution (undamped): the
intrinsics block of the inverse normal matrix, i.e. with the poses marginalised, where
``sigma0^2 = |r|^2 / (2 N - m - 6 V)`` (``N`` corners, ``V`` views), as
``cv2.calibrateCameraExtended`` computes its ``stdDeviationsIntrinsics``.

Views are padded to a common corner count (weight 0) and the view count to a multiple of 8,
so calibrations of similar size share one compiled solver; an inactive view (padding, or a
rejected view) has weight 0 and its pose block is replaced by the identity.
"""

from __future__ import annotations

from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import lineax as lx

from .._numerics import linalg as _la
from .._runtime import compile as _compile
from .model import Model, view_residuals

__all__ = ["Adjusted", "adjust", "solve_dense", "normal_blocks", "precision"]


class Adjusted(eqx.Module):
    """The outcome of :func:`adjust` (arrays; padded views included)."""

    z: jax.Array  # (m,) scaled free intrinsics
    poses: jax.Array  # (V, 6) rvec, tvec / length_scale
    residuals: jax.Array  # (V, n, 2) pixels, zero for padding
    cov_z: jax.Array  # (m, m) covariance of z (poses marginalised)
    sigma0: jax.Array  # a posteriori standard deviation of a coordinate, pixels
    steps: jax.Array  # LM iterations
    converged: jax.Array  # bool


def _residuals_all(model, z, poses, points, observed, weights, scale, length_scale):
    full = model.expand(z, scale)
    return jax.vmap(view_residuals, (None, 0, 0, 0, 0, None))(
        full, poses, points, observed, weights, length_scale)


def normal_blocks(model, z, poses, points, observed, weights, scale, length_scale):
    """Residuals and the blocks of the normal equations.

    Returns ``r (V, n, 2)``, ``U (m, m)``, ``W (V, m, 6)``, ``Vb (V, 6, 6)``, ``gz (m,)``,
    ``gp (V, 6)`` where ``g = J^T r``.
    """
    full_of = lambda z: model.expand(z, scale)  # noqa: E731

    def one(pose, P, O, w):
        f = lambda z, p: view_residuals(full_of(z), p, P, O, w, length_scale).reshape(-1)  # noqa: E731
        r = f(z, pose)
        Jz, Jp = jax.jacfwd(f, argnums=(0, 1))(z, pose)
        return r, Jz, Jp

    r, Jz, Jp = jax.vmap(one)(poses, points, observed, weights)
    U = jnp.einsum("vki,vkj->ij", Jz, Jz)
    W = jnp.einsum("vki,vkj->vij", Jz, Jp)
    Vb = jnp.einsum("vki,vkj->vij", Jp, Jp)
    gz = jnp.einsum("vki,vk->i", Jz, r)
    gp = jnp.einsum("vki,vk->vi", Jp, r)
    return r.reshape(observed.shape), U, W, Vb, gz, gp


def _schur_step(U, W, Vb, gz, gp, lam, active):
    """Solve the damped normal equations ``(N + lam diag(N)) d = -g`` by the Schur complement."""
    eye6 = jnp.eye(6)
    Ud = U + lam * jnp.diag(jnp.maximum(jnp.diag(U), 1e-12))
    Vd = Vb + lam * jax.vmap(jnp.diag)(jnp.maximum(jnp.diagonal(Vb, axis1=1, axis2=2), 1e-12))
    Vd = jnp.where(active[:, None, None], Vd, eye6)
    gp = jnp.where(active[:, None], gp, 0.0)
    W = jnp.where(active[:, None, None], W, 0.0)
    cf = jax.vmap(lambda A: jsl.cho_factor(A, lower=True)[0])(Vd)
    solve6 = jax.vmap(lambda L, b: jsl.cho_solve((L, True), b))
    ViWt = solve6(cf, jnp.swapaxes(W, 1, 2))  # (V, 6, m)
    Vig = solve6(cf, gp)  # (V, 6)
    S = Ud - jnp.einsum("vim,vmj->ij", W, ViWt)
    rhs = -gz + jnp.einsum("vim,vm->i", W, Vig)
    S = 0.5 * (S + S.T)
    op = lx.MatrixLinearOperator(S, lx.positive_semidefinite_tag)
    dz = lx.linear_solve(op, rhs, lx.Cholesky(), throw=False).value
    dp = -Vig - jnp.einsum("vmi,i->vm", ViWt, dz)
    dp = jnp.where(active[:, None], dp, 0.0)
    return dz, dp, Ud, Vd


@_compile.jit(static_argnames=("model", "max_steps"))
def adjust(model: Model, z0, poses0, points, observed, weights, active, scale, length_scale,
           max_steps: int = 100, tol: float = 1e-12) -> Adjusted:
    """Levenberg-Marquardt bundle adjustment from ``(z0, poses0)``.

    ``points (V, n, 3)``, ``observed (V, n, 2)``, ``weights (V, n)`` (1 observed, 0 padding),
    ``active (V,)`` (False: the view takes no part).  Stops when the largest step of a scaled
    unknown is below ``tol`` (relative), the cost stops decreasing, or after ``max_steps``.
    """
    weights = weights * active[:, None]
    blocks = partial(normal_blocks, model, points=points, observed=observed, weights=weights,
                     scale=scale, length_scale=length_scale)
    cost_of = lambda z, p: jnp.sum(_residuals_all(model, z, p, points, observed, weights,  # noqa: E731
                                                  scale, length_scale) ** 2)

    def cond(s):
        return (s["k"] < max_steps) & ~s["done"]

    def body(s):
        z, p, lam, nu = s["z"], s["p"], s["lam"], s["nu"]
        r, U, W, Vb, gz, gp = blocks(z, p)
        cost = jnp.sum(r * r)
        dz, dp, Ud, Vd = _schur_step(U, W, Vb, gz, gp, lam, active)
        zn, pn = z + dz, p + dp
        new = cost_of(zn, pn)
        # predicted decrease of the Gauss-Newton model: -(2 g.d + d.N.d) = d.(lam D d - g)
        dDd = dz @ ((Ud - U) @ dz) + jnp.einsum("vi,vij,vj->", dp, Vd - Vb, dp)
        pred = dDd - (gz @ dz + jnp.sum(gp * dp))
        rho = (cost - new) / jnp.maximum(pred, 1e-300)
        ok = jnp.isfinite(new) & (new <= cost) & (rho > 0)
        lam_ok = lam * jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
        step = jnp.maximum(jnp.max(jnp.abs(dz) / (jnp.abs(z) + 1e-3)),
                           jnp.max(jnp.abs(dp) / (jnp.abs(p) + 1e-3)))
        small = step < tol
        # at the minimum the Gauss-Newton model predicts no decrease beyond rounding: stop
        # there rather than reject rounding-level steps until the damping blows up
        flat = (ok & (cost - new <= 1e-15 * cost)) | (pred <= 1e-15 * cost)
        return {"z": jnp.where(ok, zn, z), "p": jnp.where(ok, pn, p),
                "lam": jnp.where(ok, lam_ok, lam * nu), "nu": jnp.where(ok, 2.0, 2.0 * nu),
                "k": s["k"] + 1, "done": small | flat | (lam > 1e16),
                "conv": small | flat}

    s0 = {"z": z0, "p": poses0, "lam": jnp.asarray(1e-3), "nu": jnp.asarray(2.0),
          "k": jnp.asarray(0), "done": jnp.asarray(False), "conv": jnp.asarray(False)}
    s = jax.lax.while_loop(cond, body, s0)
    z, p = s["z"], s["p"]
    r, U, W, Vb, _, _ = blocks(z, p)
    cov_z, sigma0 = precision(r, U, W, Vb, weights, active)
    return Adjusted(z=z, poses=p, residuals=r, cov_z=cov_z, sigma0=sigma0, steps=s["k"],
                    converged=s["conv"])


def precision(r, U, W, Vb, weights, active):
    """``(cov_z, sigma0)`` at a minimum: ``sigma0^2 S^-1`` with ``S`` the Schur complement of
    the poses (undamped), ``sigma0^2 = |r|^2 / (2 N - m - 6 V)``; ``weights`` already zero for
    inactive views (whose pose blocks are replaced by the identity)."""
    Vd = jnp.where(active[:, None, None], Vb, jnp.eye(6))
    Wm = jnp.where(active[:, None, None], W, 0.0)
    # unrolled Cholesky of the 6x6 blocks (jaxresect._linalg), not batched LAPACK: see
    # jaxresect.budget
    ViWt = jax.vmap(lambda A, B: _la.cho_solve(_la.cholesky(A)[0], B))(
        Vd, jnp.swapaxes(Wm, 1, 2))
    S = U - jnp.einsum("vim,vmj->ij", Wm, ViWt)
    S = 0.5 * (S + S.T)
    dof = 2 * jnp.sum(weights) - U.shape[0] - 6 * jnp.sum(active)
    sigma0 = jnp.sqrt(jnp.sum(r * r) / jnp.maximum(dof, 1))
    cov_z = sigma0 ** 2 * jnp.linalg.inv(S)
    return 0.5 * (cov_z + cov_z.T), sigma0


def solve_dense(model: Model, z0, poses0, points, observed, weights, scale, length_scale,
                max_steps: int = 300, tol: float = 1e-12):
    """The same least-squares problem, stacked whole, solved by ``optimistix``'s
    Levenberg-Marquardt (dense; a cross-check of :func:`adjust`).  Returns
    ``((z, poses), steps)``."""
    import optimistix as optx

    fn = lambda y, args: _residuals_all(model, y[0], y[1], points, observed, weights,  # noqa: E731
                                        scale, length_scale)
    solver = optx.LevenbergMarquardt(rtol=tol, atol=tol)
    sol = optx.least_squares(fn, solver, (z0, poses0), None, max_steps=max_steps, throw=False)
    return sol.value, sol.stats["num_steps"]
