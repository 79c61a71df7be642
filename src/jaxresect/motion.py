"""Inverse resection: the structure's six degrees of freedom from the camera poses.

With the camera fixed on shore and the targets fixed on the structure, each frame's
object -> camera pose ``T_co(t)`` (the seeds' ``x' = R^-1 (X - X0)``: the structure in the camera
system) gives the structure's motion relative to a reference (``shared/CONVENTIONS.md``)::

    T_rel(t) = T_co(ref)^-1 @ T_co(t)
    R_rel = R_ref^T R(t),   d = R_ref^T (t(t) - t_ref)

A structure point ``p`` is at ``R_rel p + d`` in the reference structure axes, so

* ``surge, sway, heave = d + (R_rel - I) p0`` for the reference point ``p0`` (default: the
  structure origin, ``p0 = 0``; e.g. the centre of gravity), in metres;
* ``roll, pitch, yaw`` from ``R_rel = Rz(yaw) Ry(pitch) Rx(roll)`` (ZYX, the marine convention),
  in degrees.

Standard deviations are propagated from each frame's pose covariance by autodiff
(``J Sigma J^T``); the reference pose counts as exact.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._validate import concrete, status_breakdown
from .rotations import matrix_to_rpy, so3_exp

__all__ = ["DOF_NAMES", "Motion", "sixdof", "relative_motion"]

DOF_NAMES = ("surge", "sway", "heave", "roll", "pitch", "yaw")
"""The six degrees of freedom, in table order (metres, metres, metres, degrees x 3)."""


def sixdof(R: Float[Array, "3 3"], t: Float[Array, 3], R_ref: Float[Array, "3 3"],
           t_ref: Float[Array, 3], origin: Float[Array, 3]) -> Float[Array, 6]:
    """The 6DOF of one frame: ``(surge, sway, heave)`` metres, ``(roll, pitch, yaw)`` degrees."""
    R_rel = R_ref.T @ R
    d = R_ref.T @ (t - t_ref)
    pos = d + R_rel @ origin - origin
    return jnp.concatenate([pos, jnp.degrees(matrix_to_rpy(R_rel))])


def _sixdof_and_cov(R, t, cov_eps, R_ref, t_ref, origin):
    def f(eps):
        return sixdof(so3_exp(eps[:3]) @ R, t + eps[3:], R_ref, t_ref, origin)

    zero = jnp.zeros(6, R.dtype)
    J = jax.jacfwd(f)(zero)
    return f(zero), J @ cov_eps @ J.T


@jax.jit
def _motion_core(R, t, cov_eps, R_ref, t_ref, p0, status, ref):
    values, cov = jax.vmap(_sixdof_and_cov, in_axes=(0, 0, 0, None, None, None))(
        R, t, cov_eps, R_ref, t_ref, p0)
    # the reference pose counts as exact
    is_ref = jnp.arange(R.shape[0]) == ref
    cov = jnp.where(is_ref[:, None, None], 0.0, cov)
    bad = status != 0
    values = jnp.where(bad[:, None], jnp.nan, values)
    cov = jnp.where(bad[:, None, None], jnp.nan, cov)
    return values, cov


class Motion(eqx.Module):
    """The structure's 6DOF per frame, with propagated standard deviations.

    Attributes:
        values: ``(F, 6)`` surge, sway, heave (m), roll, pitch, yaw (deg); NaN where invalid.
        covariance: ``(F, 6, 6)`` in the same units.
        status: ``(F,)`` status codes (0 = valid).
        reference: index of the reference frame (-1 when a pose was given, -2 when it was
            chosen inside a trace and is not known concretely).
        origin: ``(3,)`` the reference point ``p0`` in structure coordinates (m).
    """

    values: Float[Array, "F 6"]
    covariance: Float[Array, "F 6 6"]
    status: Int[Array, " F"]
    reference: int = eqx.field(static=True)
    origin: Float[Array, 3]

    @property
    def sigmas(self) -> Float[Array, "F 6"]:
        """Standard deviations of the six values (same units)."""
        return jnp.sqrt(jnp.clip(jnp.diagonal(self.covariance, axis1=-2, axis2=-1), 0.0))

    def columns(self) -> dict[str, np.ndarray]:
        """Table columns ``surge ... yaw, sigma_surge ... sigma_yaw`` (NumPy)."""
        v, s = np.asarray(self.values), np.asarray(self.sigmas)
        out = {name: v[:, i] for i, name in enumerate(DOF_NAMES)}
        out.update({f"sigma_{name}": s[:, i] for i, name in enumerate(DOF_NAMES)})
        return out


def _origin(origin) -> jax.Array:
    """The reference point: shape ``(3,)``, finite (when concrete), or ``ValueError``."""
    if np.iscomplexobj(origin):
        raise ValueError("argument 'origin': complex values; expected 3 real numbers (m)")
    try:
        p0 = jnp.asarray(origin, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"argument 'origin': expected 3 numbers (m), got {origin!r}") from None
    if p0.shape != (3,):
        raise ValueError(f"argument 'origin': expected shape (3,) (X, Y, Z in metres), got "
                         f"shape {p0.shape}")
    known = concrete(p0)
    if known is not None and not np.all(np.isfinite(known)):
        raise ValueError(f"argument 'origin': non-finite value {known.tolist()}")
    return p0


def relative_motion(R: Float[Array, "F 3 3"], t: Float[Array, "F 3"],
                    cov_eps: Float[Array, "F 6 6"], status: Int[Array, " F"],
                    reference=None, origin=None) -> Motion:
    """6DOF of every frame relative to a reference frame or pose.

    Args:
        R, t: object -> camera poses (OpenCV form) per frame.
        cov_eps: pose covariance in the tangent ``R = exp(eps_r) R^, t = t^ + eps_t``.
        status: per-frame status; only frames with 0 can be the reference.
        reference: ``None`` (the first valid frame), a frame index, or a pose ``(rvec, tvec)``.
        origin: reference point ``p0`` (structure coordinates, metres); default the origin.
    """
    status = jnp.asarray(status)
    status_np = concrete(status)
    n_frames = status.shape[0]
    if reference is None:
        if status_np is not None and not np.any(status_np == 0):
            raise ValueError(f"no frame has a valid pose: there is no reference for the 6DOF "
                             f"({status_breakdown(status_np)})")
        ref = jnp.argmax(status == 0)
        ref_index = int(ref) if status_np is not None else -2
        R_ref, t_ref = R[ref], t[ref]
    elif isinstance(reference, (int, np.integer)):
        ref_index = int(reference)
        if not 0 <= ref_index < n_frames:
            raise ValueError(f"argument 'reference': frame index {ref_index} is out of range "
                             f"(0..{n_frames - 1})")
        if status_np is not None and status_np[ref_index] != 0:
            raise ValueError(f"argument 'reference': frame index {ref_index} has no valid pose "
                             f"(status {int(status_np[ref_index])})")
        ref = ref_index
        R_ref, t_ref = R[ref_index], t[ref_index]
    else:
        try:
            rvec, tvec = reference
            rvec = jnp.asarray(rvec, dtype=float).reshape(3)
            tvec = jnp.asarray(tvec, dtype=float).reshape(3)
        except (TypeError, ValueError):
            raise ValueError("argument 'reference': expected None, a frame index or a pose "
                             "(rvec, tvec)") from None
        ref_index, ref = -1, None
        R_ref, t_ref = so3_exp(rvec), tvec
    p0 = jnp.zeros(3) if origin is None else _origin(origin)
    values, cov = _motion_core(R, t, cov_eps, R_ref, t_ref, p0, status,
                               -1 if ref is None else ref)
    return Motion(values=values, covariance=cov, status=status, reference=ref_index, origin=p0)
