"""Predicted precision of a resection: the Cramér-Rao bound of the collinearity model.

For a camera, a target layout, a pose and isotropic Gaussian pixel noise ``sigma_px``, the
Fisher information of the pose is ``N = J^T J / sigma_px^2`` with ``J = d(u, v) / d delta`` the
Jacobian of the projected pixels (OpenCV's model, distortion included, exactly what
:func:`jaxresect.resect` adjusts) with respect to the pose perturbation ``delta``.  Its inverse
is the covariance the least-squares adjustment attains to first order (the Cramér-Rao bound for
an unbiased estimator), and what :attr:`jaxresect.Resection.pose_covariance` reports at the
truth.

Perturbation (the tangent of :class:`jaxresect.Resection`): ``R = exp(eps_r) R^``,
``t = t^ + eps_t`` (camera axes; radians, metres); with ``Estimation(interior="free")`` also
the seeds' interior orientation ``f, x0, y0`` (pixels, photogrammetric: ``fx = f``, ``cx += x0``,
``cy -= y0``, ``fy / fx`` kept).  From that covariance, by autodiff (``G C G^T``):

* the nine photogrammetric parameters ``X0, Y0, Z0, omega, phi, kappa, f, x0, y0`` (m, rad, px;
  :data:`jaxresect.PARAMETER_NAMES`, the layout of :attr:`jaxresect.Resection.covariance`);
* the structure's 6DOF relative to a reference pose that counts as exact (surge, sway, heave
  in m; roll, pitch, yaw in degrees; :func:`jaxresect.motion.sixdof`, docs/conventions.md).

Everything is plain JAX: differentiate any of it with respect to the target coordinates, the
camera's intrinsics or its placement (see :mod:`jaxresect.design.sensitivity`).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from .._numerics import linalg as _la
from .._runtime import compile as _compile
from .._runtime.decisions import values_of
from ..camera import Camera, distort
from ..motion import DOF_NAMES, sixdof
from ..rotations import FLIP_YZ, matrix_to_opk, rpy_to_matrix, so3_exp
from .estimation import Estimation, as_rotations

__all__ = ["Prediction", "predict", "information", "pose_jacobians", "look_at",
           "pose_from_sixdof", "motion_poses", "visibility"]

EXTERIOR_NAMES = ("X0", "Y0", "Z0", "omega", "phi", "kappa")


class Prediction(eqx.Module):
    """Predicted precision for ``P`` poses (leading axis), as :func:`predict` returns it.

    Attributes:
        pose_covariance: ``(P, 6, 6)`` of the OpenCV pose perturbation ``R = exp(eps_r) R^``,
            ``t = t^ + eps_t`` (camera axes; rad, m) — as :attr:`Resection.pose_covariance`.
        covariance: ``(P, 9, 9)`` of ``X0, Y0, Z0, omega, phi, kappa, f, x0, y0`` (m, rad, px);
            zero rows and columns for the interior when it is held fixed — as
            :attr:`Resection.covariance`.
        motion_covariance: ``(P, 6, 6)`` of surge, sway, heave (m), roll, pitch, yaw (deg)
            relative to the reference pose (exact) — as :attr:`Motion.covariance`.
        information: ``(P, k, k)`` Fisher information of the perturbation (``k = 6`` or ``9``),
            in units of ``1 / (rad, m, px)^2``.
        regular: ``(P,)`` whether the information matrix is positive definite (otherwise the
            covariances are meaningless: too few or degenerate targets).
        n_visible: ``(P,)`` targets that contribute.
    """

    pose_covariance: Float[Array, "P 6 6"]
    covariance: Float[Array, "P 9 9"]
    motion_covariance: Float[Array, "P 6 6"]
    information: Float[Array, "P k k"]
    regular: Bool[Array, " P"]
    n_visible: Float[Array, " P"]

    @property
    def sigmas(self) -> Float[Array, "P 6"]:
        """Predicted standard deviations of surge, sway, heave (m), roll, pitch, yaw (deg)."""
        return _sqrt_diag(self.motion_covariance)

    @property
    def parameter_sigmas(self) -> Float[Array, "P 9"]:
        """Predicted standard deviations of the nine photogrammetric parameters."""
        return _sqrt_diag(self.covariance)

    @property
    def pose_sigmas(self) -> Float[Array, "P 6"]:
        """Predicted standard deviations of ``eps_r`` (rad) and ``eps_t`` (m)."""
        return _sqrt_diag(self.pose_covariance)


def _sqrt_diag(C):
    return jnp.sqrt(jnp.clip(jnp.diagonal(C, axis1=-2, axis2=-1), 0.0))


# ------------------------------------------------------------------ poses
def look_at(eye: Float[Array, 3], target: Float[Array, 3], up=(0.0, 0.0, 1.0)):
    """OpenCV object -> camera pose ``(R (3, 3), t (3,))`` of a camera at ``eye`` looking at
    ``target`` (structure axes, m) with ``up`` pointing up in the image.

    The differentiable twin of :func:`jaxresect.synthetic.look_at` (which returns a Rodrigues
    vector): camera z along ``target - eye``, x along ``z x up``, y down.
    """
    eye, target, up = (jnp.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    z = z / jnp.linalg.norm(z)
    x = jnp.cross(z, up)
    x = x / jnp.linalg.norm(x)
    y = jnp.cross(z, x)
    R = jnp.stack([x, y, z])
    return R, -R @ eye


def pose_from_sixdof(values: Float[Array, "*b 6"], R_ref: Float[Array, "3 3"],
                     t_ref: Float[Array, 3], origin=None):
    """Object -> camera poses ``(R (..., 3, 3), t (..., 3))`` of the structure moved by
    ``values`` (surge, sway, heave in m; roll, pitch, yaw in **degrees**) from the reference pose.

    The inverse of :func:`jaxresect.motion.sixdof` (docs/conventions.md): ``R_rel = Rz Ry Rx``,
    ``d = pos - (R_rel - I) p0``, ``R = R_ref R_rel``, ``t = R_ref d + t_ref``.
    """
    values = jnp.asarray(values, dtype=float)
    p0 = jnp.zeros(3) if origin is None else jnp.asarray(origin, dtype=float)
    R_rel = rpy_to_matrix(jnp.radians(values[..., 3:]))
    d = values[..., :3] - jnp.einsum("...ij,j->...i", R_rel, p0) + p0
    R = jnp.einsum("ij,...jk->...ik", R_ref, R_rel)
    t = jnp.einsum("ij,...j->...i", R_ref, d) + t_ref
    return R, t


def motion_poses(amplitudes: dict[str, float] | None = None):
    """The 6DOF offsets ``(P, 6)`` (m, deg) of a range of expected poses: the rest pose and
    ``+-`` each non-zero amplitude, one degree of freedom at a time (``P = 1 + 2 m``).

    ``amplitudes`` maps names of :data:`jaxresect.DOF_NAMES` to amplitudes (m or deg).
    """
    amplitudes = dict(amplitudes or {})
    bad = [k for k in amplitudes if k not in DOF_NAMES]
    if bad:
        raise ValueError(f"argument 'amplitudes': unknown degree(s) of freedom "
                         f"{', '.join(map(repr, bad))} (expected some of {', '.join(DOF_NAMES)})")
    rows = [np.zeros(6)]
    for i, name in enumerate(DOF_NAMES):
        a = float(amplitudes.get(name, 0.0))
        if not np.isfinite(a):
            raise ValueError(f"argument 'amplitudes': {name} is not a finite number")
        if a:
            for s in (1.0, -1.0):
                r = np.zeros(6)
                r[i] = s * abs(a)
                rows.append(r)
    return np.stack(rows)


def visibility(camera: Camera, points: Float[Array, "n 3"], R: Float[Array, "*P 3 3"],
               t: Float[Array, "*P 3"], margin_px: float = 0.0, min_depth: float = 1e-6
               ) -> Bool[Array, "*P n"]:
    """Whether each target is in front of the camera (depth > ``min_depth`` m) and, when the
    camera knows its image size, projects inside the image with ``margin_px`` to spare."""
    points = jnp.asarray(points, dtype=float)
    Xc = jnp.einsum("...ij,nj->...ni", R, points) + t[..., None, :]
    ok = Xc[..., 2] > min_depth
    if camera.width is not None:
        uv = camera.project_camera(jnp.where(ok[..., None], Xc, jnp.array([0.0, 0.0, 1.0])))
        lo, hi_u, hi_v = margin_px - 0.5, camera.width - 0.5 - margin_px, \
            camera.height - 0.5 - margin_px
        ok = ok & (uv[..., 0] >= lo) & (uv[..., 0] <= hi_u) & (uv[..., 1] >= lo) & \
            (uv[..., 1] <= hi_v)
    return ok


# ------------------------------------------------------------------ the single-pose kernel
def information(camera: Camera, points: Float[Array, "n 3"], R: Float[Array, "3 3"],
                t: Float[Array, 3], sigma_px, weights: Float[Array, " n"] | None = None,
                interior_free: bool = False) -> Float[Array, "k k"]:
    """Fisher information ``sum_i w_i J_i^T J_i / sigma_px^2`` of one pose (``k = 6`` or ``9``).

    ``J_i = d(u, v)_i / d delta`` by the chain rule: the camera-frame point moves by
    ``d X_c = -[R X]x eps_r + eps_t``; ``d(u, v) / d X_c`` of the projection with distortion is
    taken by forward-mode autodiff (three tangents per point); the interior columns are
    ``du/df = x''``, ``dv/df = (fy/fx) y''``, ``du/dx0 = 1``, ``dv/dy0 = -1``.
    """
    k = 9 if interior_free else 6
    RX = points @ R.T
    Xc = RX + t

    def pix(xc):
        return camera.project_camera(xc)

    D = jax.vmap(jax.jacfwd(pix))(Xc)                         # (n, 2, 3)
    z = jnp.zeros_like(RX[:, 0])
    # d X_c / d eps_r = -[R X]x  (rows: x, y, z of X_c)
    dr = jnp.stack([jnp.stack([z, RX[:, 2], -RX[:, 1]], -1),
                    jnp.stack([-RX[:, 2], z, RX[:, 0]], -1),
                    jnp.stack([RX[:, 1], -RX[:, 0], z], -1)], 1)   # (n, 3, 3)
    J = jnp.concatenate([D @ dr, D], -1)                      # (n, 2, 6)
    if interior_free:
        xn = Xc[:, :2] / Xc[:, 2:3]
        xd = distort(camera.dist, xn)
        one, zero = jnp.ones_like(z), jnp.zeros_like(z)
        Ji = jnp.stack([jnp.stack([xd[:, 0], one, zero], -1),
                        jnp.stack([camera.fy / camera.fx * xd[:, 1], zero, -one], -1)], 1)
        J = jnp.concatenate([J, Ji], -1)                      # (n, 2, 9)
    w = jnp.ones(points.shape[0], points.dtype) if weights is None else weights
    # targets with weight 0 contribute nothing, even where their projection is not finite
    Jw = jnp.where(w[:, None, None] > 0, J * jnp.sqrt(w)[:, None, None], 0.0)
    Jf = Jw.reshape(-1, k)
    return (Jf.T @ Jf) / (jnp.asarray(sigma_px) ** 2)


def pose_jacobians(R: Float[Array, "3 3"], t: Float[Array, 3], R_ref: Float[Array, "3 3"],
                   t_ref: Float[Array, 3], origin: Float[Array, 3], interior_free: bool = False):
    """``(G (9, k), Js (6, 6))``: the nine photogrammetric parameters and the 6DOF as linear
    functions of the perturbation ``delta`` at one pose (they do not depend on the targets)."""
    k = 9 if interior_free else 6
    zero = jnp.zeros(9, R.dtype)

    def p9(d):
        dd = d if interior_free else jnp.concatenate([d, zero[6:]])
        Rd = so3_exp(dd[:3]) @ R
        td = t + dd[3:6]
        # f, x0, y0 relative to the camera's: their corrections themselves
        return jnp.concatenate([-Rd.T @ td, matrix_to_opk(FLIP_YZ @ Rd), dd[6:9]])

    G = jax.jacfwd(p9)(zero[:k])
    Js = jax.jacfwd(lambda e: sixdof(so3_exp(e[:3]) @ R, t + e[3:], R_ref, t_ref, origin))(
        zero[:6])
    return G, Js


@jax.custom_jvp
def _spd_inverse(N):
    """:func:`jaxresect._numerics.linalg.spd_inverse` (unrolled, no LAPACK) with the compact
    derivative
    ``dC = -C dN C``: differentiating through the unrolled factorisation instead makes graphs
    that take XLA many seconds to compile."""
    return _la.spd_inverse(N)


@_spd_inverse.defjvp
def _spd_inverse_jvp(primals, tangents):
    (N,), (dN,) = primals, tangents
    C, ok = _spd_inverse(N)
    return (C, ok), (-C @ dN @ C, np.zeros(np.shape(ok), dtype=jax.dtypes.float0))


def _predict_one(camera, points, R, t, sigma_px, weights, estimation: Estimation, prior=None,
                 jacobians=None):
    """One pose's :class:`Prediction` (no leading axis); ``estimation`` resolved
    (:meth:`Estimation.resolve`); ``jacobians``: :func:`pose_jacobians`' if already known."""
    N = information(camera, points, R, t, sigma_px, weights, estimation.interior_free)
    k = N.shape[0]
    Nreg = N if prior is None else N + prior[:k, :k]
    C, ok = _spd_inverse(Nreg)
    C = 0.5 * (C + C.T)
    G, Js = _jacobians(R, t, estimation) if jacobians is None else jacobians
    cov9 = G @ C @ G.T
    cov_pose = C[:6, :6]
    cov_m = Js @ cov_pose @ Js.T
    return Prediction(pose_covariance=cov_pose, covariance=0.5 * (cov9 + cov9.T),
                      motion_covariance=0.5 * (cov_m + cov_m.T), information=N,
                      regular=ok, n_visible=jnp.sum(weights))


def _jacobians(R, t, estimation: Estimation):
    """:func:`pose_jacobians` at one pose for a resolved ``estimation``."""
    R_ref, t_ref = estimation.reference
    return pose_jacobians(R, t, R_ref, t_ref, estimation.origin, estimation.interior_free)


def _check_finite(name, x):
    xc = values_of(x)
    if xc is not None and not np.all(np.isfinite(xc)):
        bad = np.argwhere(~np.isfinite(xc))[0]
        raise ValueError(f"argument {name!r}: non-finite value at index "
                         f"{tuple(int(i) for i in bad)}")


def predict(camera: Camera, points: Float[Array, "n 3"], rvec, tvec, sigma_px=1.0, *,
            estimation: Estimation | None = None, visible=None, prior=None) -> Prediction:
    """Predicted covariance of the exterior orientation and of the 6DOF (Cramér-Rao bound).

    Args:
        camera: the :class:`~jaxresect.Camera` (a pytree: differentiable in its intrinsics).
        points: ``(n, 3)`` target coordinates in structure axes (m).
        rvec, tvec: the object -> camera pose(s) of the structure (OpenCV): Rodrigues vectors
            ``(3,)`` / ``(P, 3)`` or rotation matrices ``(3, 3)`` / ``(P, 3, 3)``, and
            translations ``(3,)`` / ``(P, 3)`` in metres.
        sigma_px: standard deviation of the pixel noise of each image coordinate (px).
        estimation: :class:`Estimation`: the 6DOF's reference pose (default the first pose)
            and origin, and whether the interior ``f, x0, y0`` is estimated too (default: the
            six exterior parameters, 6DOF about the origin relative to the first pose).
        visible: optional ``(n,)`` or ``(P, n)`` weights / booleans: which targets are observed
            (default: all, wherever they project).
        prior: optional ``(k, k)`` prior information added to the Fisher information (units as
            :attr:`Prediction.information`); e.g. a weak prior keeps a layout with too few
            targets finite while it is being built.

    Returns:
        A :class:`Prediction` with a leading axis of ``P`` poses (``P = 1`` for one pose).
    """
    if not isinstance(camera, Camera):
        raise ValueError(f"argument 'camera': expected a jaxresect.Camera, got "
                         f"{type(camera).__name__}")
    est = Estimation() if estimation is None else estimation
    if not isinstance(est, Estimation):
        raise ValueError(f"argument 'estimation': expected a design.Estimation, got "
                         f"{type(est).__name__}")
    X = jnp.asarray(points, dtype=float)
    if X.ndim != 2 or X.shape[-1] != 3:
        raise ValueError(f"argument 'points': expected shape (n, 3), got {X.shape}")
    _check_finite("points", X)
    R = as_rotations(rvec, "rvec")
    t = jnp.asarray(tvec, dtype=float).reshape(-1, 3) if jnp.ndim(tvec) <= 2 else None
    if t is None or t.shape[0] != R.shape[0]:
        raise ValueError(f"argument 'tvec': expected shape (3,) or ({R.shape[0]}, 3), got "
                         f"{jnp.shape(tvec)}")
    _check_finite("rvec", R)
    _check_finite("tvec", t)
    s = values_of(sigma_px)
    if s is not None and (np.ndim(s) != 0 or not np.isfinite(s) or s <= 0):
        raise ValueError(f"argument 'sigma_px': expected a positive number, got {s!r}")
    P, n = R.shape[0], X.shape[0]
    if visible is None:
        w = jnp.ones((P, n))
    else:
        w = jnp.asarray(visible, dtype=float)
        if w.shape not in ((n,), (P, n)):
            raise ValueError(f"argument 'visible': expected shape ({n},) or ({P}, {n}), got "
                             f"{w.shape}")
        w = jnp.broadcast_to(w, (P, n))
    return _predict_batch(camera, X, R, t, jnp.asarray(sigma_px, dtype=float), w,
                          est.resolve(R, t), prior)


@_compile.filter_jit
def _predict_batch(camera, X, R, t, sigma_px, w, estimation, prior):
    fn = jax.vmap(lambda Ri, ti, wi: _predict_one(camera, X, Ri, ti, sigma_px, wi, estimation,
                                                  prior))
    return fn(R, t, w)
