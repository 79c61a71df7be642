"""The uncertainty budget of the 6DOF: pixels (random), intrinsics and targets (systematic).

A frame's 6DOF sigma from :func:`jaxresect.resect` counts only the pixel noise of that frame.
Two more sources are *common to all frames of a video*: the error of the camera's intrinsics
(their covariance from ``jaxresect calibrate``) and the error of the surveyed target
coordinates (``sX, sY, sZ`` per target, or a full covariance).  They are propagated here to the
motion relative to the reference frame (docs/conventions.md), where much of them cancels.

For every frame, the pose ``y`` (the perturbation ``R = exp(eps_r) R^, t = t^ + eps_t`` of
jr.resect's solution) minimises ``|r(y, theta, X)|^2`` with ``r`` the reprojection residuals,
``theta`` the intrinsics and ``X`` the targets.  By the implicit-function theorem (Gauss-Newton
form)::

    dy/dtheta = -(J^T J)^-1 J^T dr/dtheta,    dy/dX = -(J^T J)^-1 J^T dr/dX

with ``J = dr/dy``; all three Jacobians come from :func:`jax.jacfwd` of the residuals, vmapped
over the frames (jr.resect is not differentiated: its ``R, t, status`` are the linearisation
point).  The 6DOF of frame ``k`` depends on the poses of ``k`` and of the reference frame, so::

    d6dof_k/dtheta = A_k dy_k/dtheta + B_k dy_ref/dtheta

(``A_k, B_k`` the 6DOF's derivatives with respect to the two poses), and the systematic
covariance of frame ``k`` is ``S_theta Sigma_theta S_theta^T + S_X Sigma_X S_X^T``.  The
random part is jr.resect's own per-frame covariance through
:func:`jaxresect.motion.relative_motion` (the reference pose counted exact).

Call :func:`uncertainty_budget`; ``Budget.columns()`` gives motion-table columns and
``Budget.table()`` a per-DOF budget for a report.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ._numerics import linalg as _la
from ._runtime import compile as _compile
from ._runtime.config import require_x64
from ._runtime.decisions import values_of
from .calibration.storage import optional_covariance
from .camera import N_DIST, Camera, distort
from .motion import DOF_NAMES, DOF_UNITS, relative_motion, sixdof
from .resection.adjustment import safe_sqrt
from .rotations import so3_exp

__all__ = ["Budget", "uncertainty_budget", "budget_inputs", "INTRINSIC_NAMES"]

INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")


def camera_vector(camera: Camera, names) -> jax.Array:
    """The camera's intrinsics in the order ``names`` (from ``INTRINSIC_NAMES``)."""
    full = _base(camera)
    return full[np.array([INTRINSIC_NAMES.index(n) for n in names], dtype=int)]


def _project(theta_full, R, t, X):
    Xc = X @ R.T + t
    xn = Xc[:, :2] / Xc[:, 2:3]
    xd = distort(theta_full[4:], xn)
    return jnp.stack([theta_full[0] * xd[:, 0] + theta_full[2],
                      theta_full[1] * xd[:, 1] + theta_full[3]], -1)


def _frame_gains(theta, base, index, X, R, t, obs, w):
    """``dy/dtheta (6, m)`` and ``dy/dX (6, 3n)`` of one frame."""
    def res(y, th, Xf):
        full = base.at[index].set(th)
        uv = _project(full, so3_exp(y[:3]) @ R, t + y[3:], Xf.reshape(-1, 3))
        return ((uv - obs) * w[:, None]).reshape(-1)

    y0 = jnp.zeros(6, R.dtype)
    Xf = X.reshape(-1)
    J = jax.jacfwd(res, 0)(y0, theta, Xf)
    Jt = jax.jacfwd(res, 1)(y0, theta, Xf)
    JX = jax.jacfwd(res, 2)(y0, theta, Xf)
    # unrolled Cholesky (jaxresect._numerics.linalg), not LAPACK: batched LAPACK kernels running
    # concurrently deadlock jaxlib 0.10's CPU backend (10,000 frames hung in block_until_ready)
    L, _ = _la.cholesky(J.T @ J)
    G_theta = -_la.cho_solve(L, J.T @ Jt)
    G_X = -_la.cho_solve(L, J.T @ JX)
    return G_theta, G_X


def _motion_gains(R, t, R_ref, t_ref, origin):
    """``A = d6dof/dy_frame``, ``B = d6dof/dy_ref`` (6 x 6 each)."""
    def f(y, y_ref):
        return sixdof(so3_exp(y[:3]) @ R, t + y[3:], so3_exp(y_ref[:3]) @ R_ref,
                      t_ref + y_ref[3:], origin)

    z = jnp.zeros(6, R.dtype)
    return jax.jacfwd(f, 0)(z, z), jax.jacfwd(f, 1)(z, z)


@_compile.jit
def _sensitivities(theta, base, index, X, R, t, obs, w, ref, origin):
    G_theta, G_X = jax.vmap(_frame_gains, (None, None, None, None, 0, 0, 0, 0))(
        theta, base, index, X, R, t, obs, w)
    A, B = jax.vmap(_motion_gains, (0, 0, None, None, None))(R, t, R[ref], t[ref], origin)
    S_theta = A @ G_theta + B @ G_theta[ref][None]
    S_X = A @ G_X + B @ G_X[ref][None]
    is_ref = (jnp.arange(R.shape[0]) == ref)[:, None, None]
    return jnp.where(is_ref, 0.0, S_theta), jnp.where(is_ref, 0.0, S_X)


@dataclasses.dataclass(frozen=True)
class Budget:
    """Per-frame standard deviations of the 6DOF by source (NaN for invalid frames).

    Attributes:
        sigma_pixels: ``(F, 6)`` random part (the frame's own pixel noise).
        sigma_intrinsics, sigma_targets: ``(F, 6)`` systematic parts.
        sigma_systematic: ``(F, 6)`` both systematic parts together.
        sigma_total: ``(F, 6)`` random and systematic together.
        cov_systematic: ``(F, 6, 6)``.
        sens_intrinsics: ``(F, 6, m)`` d6dof/dtheta (theta in the order ``intrinsics_names``).
        sens_targets: ``(F, 6, 3n)`` d6dof/dX (``X`` flattened target by target).
        intrinsics_names, reference (frame index), dof_names.
    Units: metres (surge, sway, heave) and degrees (roll, pitch, yaw), as the motion table.
    """

    sigma_pixels: np.ndarray
    sigma_intrinsics: np.ndarray
    sigma_targets: np.ndarray
    sigma_systematic: np.ndarray
    sigma_total: np.ndarray
    cov_systematic: np.ndarray
    sens_intrinsics: np.ndarray
    sens_targets: np.ndarray
    intrinsics_names: tuple[str, ...]
    reference: int
    dof_names: tuple[str, ...] = DOF_NAMES

    def columns(self, random_sigmas=None) -> dict[str, np.ndarray]:
        """Motion-table columns ``sigma_sys_<dof>``, ``sigma_intr_<dof>``, ``sigma_targ_<dof>``,
        ``sigma_total_<dof>``.  ``random_sigmas`` ``(F, 6)`` replaces the pixel part in the
        total (e.g. a smoother's posterior sigmas, which the motion table then carries)."""
        total = self.sigma_total if random_sigmas is None else np.sqrt(
            np.asarray(random_sigmas, float) ** 2 + self.sigma_systematic ** 2)
        out = {}
        for key, arr in (("sys", self.sigma_systematic), ("intr", self.sigma_intrinsics),
                         ("targ", self.sigma_targets), ("total", total)):
            out.update({f"sigma_{key}_{d}": arr[:, i] for i, d in enumerate(self.dof_names)})
        return out

    def table(self) -> dict[str, dict[str, float]]:
        """Per DOF, the RMS over valid frames (reference excluded) of each contribution:
        ``{dof: {"pixels", "intrinsics", "targets", "systematic", "total"}}``."""
        keep = np.all(np.isfinite(self.sigma_total), 1)
        keep[self.reference] = False
        rms = lambda a: float(np.sqrt(np.mean(a[keep] ** 2))) if keep.any() else float("nan")  # noqa: E731
        return {d: {"pixels": rms(self.sigma_pixels[:, i]),
                    "intrinsics": rms(self.sigma_intrinsics[:, i]),
                    "targets": rms(self.sigma_targets[:, i]),
                    "systematic": rms(self.sigma_systematic[:, i]),
                    "total": rms(self.sigma_total[:, i])} for i, d in enumerate(self.dof_names)}


def uncertainty_budget(camera: Camera, object_points, image_points, resection, *,
                       intrinsics_cov=None, target_sigmas=None, target_cov=None, visible=None,
                       reference=None, origin=None) -> Budget:
    """The 6DOF uncertainty budget of a resected video.

    Args:
        camera: the camera the video was resected with.
        object_points: ``(n, 3)`` target coordinates (m).
        image_points: ``(F, n, 2)`` observations (px; NaN where not seen), as given to resect.
        resection: the :class:`~jaxresect.Resection` (its ``R, t, status`` and
            ``pose_covariance`` are used; its ``outliers`` are left out), or poses solved
            elsewhere as a tuple ``(R (F, 3, 3), t (F, 3), status (F,)[, pose_covariance
            (F, 6, 6)])`` (without a pose covariance the pixel part is NaN).
        intrinsics_cov: the intrinsics' covariance: ``(names, cov)`` with ``cov (m, m)`` of the
            intrinsics ``names`` (from :data:`INTRINSIC_NAMES`; what
            :func:`jaxresect.calibration.read_covariance` returns), or a ``(9, 9)`` matrix of
            ``fx fy cx cy k1 k2 p1 p2 k3``; ``None``: no intrinsics part.
        target_sigmas: ``(n, 3)`` standard deviations ``sX, sY, sZ`` (m) of the targets, or
            ``target_cov`` ``(3n, 3n)``; neither: no target part.
        visible: optional ``(F, n)`` mask, as given to resect.
        reference: the reference frame index (default: the first valid frame).
        origin: reference point ``p0`` of the 6DOF (m).

    **Derivatives.**  The budget is pure JAX: differentiable (``jax.grad``, ``jacfwd``,
    ``jvp``, ``hessian``; inside ``jax.jit`` and ``jax.vmap`` too) with respect to the camera,
    the targets, the observations, the poses (``resection``: a :func:`jaxresect.resect`
    inside the differentiated function carries the targets' effect on the poses),
    ``intrinsics_cov``, ``target_sigmas`` / ``target_cov`` and ``origin``.  The frames'
    validity, the visibility and the reference frame select: they follow the values and carry
    no derivative.  The arrays of the :class:`Budget` are NumPy for concrete inputs, JAX
    arrays inside a trace.
    """
    require_x64("jaxresect.budget.uncertainty_budget")
    X = jnp.asarray(object_points, dtype=float)
    obs = jnp.asarray(image_points, dtype=float)
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"argument 'object_points': expected (n, 3), got shape {X.shape}")
    n = X.shape[0]
    if obs.ndim != 3 or obs.shape[1:] != (n, 2):
        raise ValueError(f"argument 'image_points': expected (F, {n}, 2), got shape {obs.shape}")
    F = obs.shape[0]
    names, cov_in = _intrinsics(intrinsics_cov)
    bad = [nm for nm in names if nm not in INTRINSIC_NAMES]
    if bad:
        raise ValueError(f"argument 'intrinsics_cov': unknown intrinsics {bad} (expected names "
                         f"from {' '.join(INTRINSIC_NAMES)})")
    m = len(names)
    cov_t = jnp.zeros((m, m)) if cov_in is None else _covariance(
        "intrinsics_cov", cov_in, m, f"for {' '.join(names)}")
    if target_cov is not None:
        cov_X = _covariance("target_cov", target_cov, 3 * n, "")
    elif target_sigmas is not None:
        s = jnp.asarray(target_sigmas, float)
        s_c = values_of(s)
        if s.shape != (n, 3) or (s_c is not None and (np.any(~np.isfinite(s_c))
                                                      or np.any(s_c < 0))):
            raise ValueError(f"argument 'target_sigmas': expected ({n}, 3) non-negative sX, sY, "
                             f"sZ (m), got shape {s.shape}")
        cov_X = jnp.diag((s ** 2).ravel())
    else:
        cov_X = jnp.zeros((3 * n, 3 * n))
    if isinstance(resection, tuple):
        if len(resection) not in (3, 4):
            raise ValueError("argument 'resection': expected a Resection or a tuple (R, t, "
                             "status[, pose_covariance])")
        R_in, t_in = (jnp.asarray(a, dtype=float) for a in resection[:2])
        status = jnp.asarray(resection[2]).astype(int)
        pose_cov = None if len(resection) == 3 else jnp.asarray(resection[3], dtype=float)
        outl = None
    else:
        R_in, t_in = jnp.asarray(resection.R, dtype=float), jnp.asarray(resection.t, dtype=float)
        status = resection.status
        pose_cov = jnp.asarray(resection.pose_covariance, dtype=float)
        outl = getattr(resection, "outliers", None)
    if R_in.shape != (F, 3, 3) or t_in.shape != (F, 3):
        raise ValueError(f"argument 'resection': poses of shape {R_in.shape}, {t_in.shape}; "
                         f"expected ({F}, 3, 3), ({F}, 3)")
    if status.shape != (F,):
        raise ValueError(f"argument 'resection': {status.shape[0]} frames, the observations have"
                         f" {F}")
    valid = status == 0
    known = values_of(valid)
    if reference is None:
        if known is not None and not known.any():
            raise ValueError("no frame has a valid pose: there is no reference for the 6DOF")
        ref = jnp.argmax(valid) if known is None else int(np.argmax(known))
    else:
        if isinstance(reference, bool) or not isinstance(reference, (int, np.integer)):
            raise ValueError(f"argument 'reference': expected a frame index, got {reference!r}")
        ref = int(reference)
        if not 0 <= ref < F:
            raise ValueError(f"argument 'reference': frame {ref} is out of range (the video "
                             f"has {F} frames, 0..{F - 1})")
        if known is not None and not known[ref]:
            raise ValueError(f"argument 'reference': frame {ref} has no valid pose")
    # the measurements: seen, not outliers, in frames with a valid pose
    w = jnp.all(jnp.isfinite(obs), -1)
    if visible is not None:
        w = w & jnp.asarray(visible, bool)
    if outl is not None:
        w = w & ~jnp.asarray(outl, bool)
    w = w & valid[:, None]
    p0 = jnp.zeros(3) if origin is None else _origin(origin)
    out = _budget(camera, X, obs, (R_in, t_in, pose_cov, status), w, ref, p0, cov_t, cov_X,
                  names)
    concrete = values_of(out)
    if concrete is not None:
        out, ref = concrete, int(ref)
    return Budget(*out, intrinsics_names=names, reference=ref)


def _intrinsics(value):
    """``(names, covariance)`` of :func:`uncertainty_budget`'s ``intrinsics_cov``."""
    if value is None:
        return INTRINSIC_NAMES[:9], None
    if isinstance(value, tuple) and len(value) == 2 and not hasattr(value[0], "shape"):
        names, cov = value
        if isinstance(names, str):
            names = names.split()
        return tuple(names), cov
    return INTRINSIC_NAMES[:9], value


def _covariance(name: str, value, size: int, what: str):
    """A covariance argument: ``(size, size)``, and when concrete finite, symmetric and positive
    semi-definite (one-line ``ValueError`` naming ``name`` and the offending eigenvalue)."""
    c = jnp.asarray(value, float)
    if c.shape != (size, size):
        raise ValueError(f"argument {name!r}: expected ({size}, {size})"
                         f"{' ' + what if what else ''}, got shape {c.shape}")
    v = values_of(c)
    if v is not None:
        if not np.all(np.isfinite(v)):
            raise ValueError(f"argument {name!r}: non-finite entries")
        scale = max(float(np.max(np.abs(v))), 1e-300)
        if np.max(np.abs(v - v.T)) > 1e-6 * scale:
            raise ValueError(f"argument {name!r}: not symmetric")
        low = float(np.min(np.linalg.eigvalsh(0.5 * (v + v.T))))
        if low < -1e-6 * scale:
            raise ValueError(f"argument {name!r}: not positive semi-definite (eigenvalue "
                             f"{low:.3g})")
    return c


def _origin(origin):
    """The 6DOF's reference point: three finite numbers (m), or ``ValueError`` naming
    ``origin``."""
    if np.iscomplexobj(origin):
        raise ValueError("argument 'origin': complex values; expected 3 real numbers (m)")
    try:
        p0 = jnp.asarray(origin, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"argument 'origin': expected 3 numbers (m), got {origin!r}") from None
    if p0.shape != (3,):
        raise ValueError(f"argument 'origin': expected 3 numbers (X, Y, Z in metres), got shape "
                         f"{p0.shape}")
    known = values_of(p0)
    if known is not None and not np.all(np.isfinite(known)):
        raise ValueError(f"argument 'origin': non-finite value {known.tolist()}")
    return p0


def _budget(camera, X, obs, poses, w, ref, p0, cov_t, cov_X, names):
    """The budget's arrays (JAX), given the selections ``w`` (the measurements) and ``ref``;
    ``poses`` the resection's ``(R, t, covariance or None, status)``."""
    R_in, t_in, pose_cov, status = poses
    F = obs.shape[0]
    valid = status == 0
    # invalid frames get the reference frame's well-posed system (their results are masked)
    take = jnp.where(valid, jnp.arange(F), ref)
    obs0 = jnp.where(w[..., None], obs, 0.0)[take]
    R, t, w = R_in[take], t_in[take], w[take]
    theta = camera_vector(camera, names)
    index = np.array([INTRINSIC_NAMES.index(nm) for nm in names])
    S_t, S_X = _sensitivities(theta, _base(camera), jnp.asarray(index), X, R, t, obs0,
                              w.astype(float), ref, p0)
    cov_i = S_t @ cov_t @ jnp.swapaxes(S_t, 1, 2)
    cov_x = S_X @ cov_X @ jnp.swapaxes(S_X, 1, 2)
    cov_sys = cov_i + cov_x
    if pose_cov is None:
        var_pix = jnp.full((F, 6), jnp.nan)
    else:
        motion = relative_motion(R_in, t_in, pose_cov, status, ref, p0)
        var_pix = jnp.diagonal(motion.covariance, axis1=-2, axis2=-1)
    var = [jnp.diagonal(c, axis1=-2, axis2=-1) for c in (cov_i, cov_x, cov_sys)]
    nan = ~valid
    sig_pix, sig_i, sig_x, sig_sys = (jnp.where(nan[:, None], jnp.nan, safe_sqrt(v))
                                      for v in (var_pix, *var))
    sig_tot = jnp.where(nan[:, None], jnp.nan, safe_sqrt(var_pix + var[2]))
    if pose_cov is None:
        sig_pix = sig_tot = jnp.full((F, 6), jnp.nan)
    cov_sys, S_t, S_X = (jnp.where(nan[:, None, None], jnp.nan, a) for a in (cov_sys, S_t, S_X))
    return sig_pix, sig_i, sig_x, sig_sys, sig_tot, cov_sys, S_t, S_X


def budget_inputs(camera_path, target_sigmas, targets_path):
    """The budget's inputs as the command line finds them: ``(intrinsics, target_sigmas,
    sources)`` with ``intrinsics`` ``(names, covariance)`` from the camera file
    (``intrinsics_covariance``, written by ``jaxresect calibrate``) or ``None``,
    ``target_sigmas`` the targets file's ``sX,sY,sZ`` columns
    (:func:`jaxresect.io.read_surveyed_targets`) or ``None``, and ``sources`` the list of what
    was found (for messages and ``summary.json``)."""
    intr = optional_covariance(camera_path) if camera_path is not None else None
    sources = []
    if intr is not None:
        sources.append(f"intrinsics ({camera_path}: {' '.join(intr[0])})")
    if target_sigmas is not None:
        sources.append(f"targets ({targets_path}: sX,sY,sZ)")
    return intr, target_sigmas, sources


def table_budget(camera, object_points, image_points, resection, inputs, table, *,
                 reference=None, origin=None):
    """The budget's motion-table columns for ``table`` (a motion table's columns, whose
    ``sigma_<dof>`` are the random part: per-frame or smoothed) from :func:`budget_inputs`'
    ``inputs``: ``(columns, Budget)``, or ``({}, None)`` when the inputs carry no budget."""
    intr, sig = inputs[0], inputs[1]
    if intr is None and sig is None:
        return {}, None
    names, cov = intr if intr is not None else (INTRINSIC_NAMES[:9], None)
    b = uncertainty_budget(camera, object_points, image_points, resection,
                           intrinsics_cov=None if cov is None else (names, cov),
                           target_sigmas=sig, reference=reference, origin=origin)
    random = np.stack([np.asarray(table[f"sigma_{d}"], float) for d in DOF_NAMES], -1)
    return b.columns(random_sigmas=random), b


def budget_record(budget: Budget, sources, frames=None) -> dict:
    """The budget for ``summary.json``: sources, reference frame and the per-DOF table (RMS over
    the valid frames; m and deg, as the motion table)."""
    ref = budget.reference if frames is None else int(np.asarray(frames)[budget.reference])
    return {"sources": list(sources), "reference_frame": ref,
            "units": {d: DOF_UNITS[d] for d in budget.dof_names},
            "per_dof": budget.table()}


def _base(camera: Camera) -> jax.Array:
    """``fx fy cx cy`` and the 12 distortion coefficients (the projection's full vector; JAX,
    differentiable w.r.t. the camera's fields)."""
    head = jnp.stack([jnp.asarray(v, dtype=float) for v in
                      (camera.fx, camera.fy, camera.cx, camera.cy)])
    dist = jnp.zeros(N_DIST).at[:jnp.size(camera.dist)].set(
        jnp.ravel(jnp.asarray(camera.dist, dtype=float))[:N_DIST])
    return jnp.concatenate([head, dist])
