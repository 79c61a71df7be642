"""Inverse resection: the structure's six degrees of freedom from the camera poses.

With the camera fixed on shore and the targets fixed on the structure, each frame's
object -> camera pose ``T_co(t)`` (the seeds' ``x' = R^-1 (X - X0)``: the structure in the camera
system) gives the structure's motion relative to a reference (``docs/conventions.md``)::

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

from ._runtime import compile as _compile
from ._runtime.decisions import all_known, values_of
from ._runtime.exported import kept
from ._runtime.validate import status_breakdown
from .rotations import matrix_to_rpy, so3_exp

__all__ = ["DOF_NAMES", "DOF_UNITS", "Motion", "display_scale", "sixdof", "relative_motion"]

DOF_NAMES = ("surge", "sway", "heave", "roll", "pitch", "yaw")
"""The six degrees of freedom, in table order (metres, metres, metres, degrees x 3)."""
DOF_UNITS = {d: ("m" if i < 3 else "deg") for i, d in enumerate(DOF_NAMES)}
"""Units of the motion table: translations in metres, rotations in degrees."""


def display_scale(dof: str) -> tuple[float, str]:
    """The factor and unit a DOF is shown in (reports, plots): translations in mm, rotations
    in degrees."""
    return (1000.0, "mm") if DOF_UNITS[dof] == "m" else (1.0, "deg")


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


@kept("jaxresect.motion._motion_core", out=tuple)
@_compile.jit
def _motion_core(R, t, cov_eps, ref_rvec, ref_tvec, p0, status, ref):
    # the reference pose: frame ``ref``, or (ref < 0) the pose (ref_rvec, ref_tvec); chosen in
    # here so that a call compiles once and runs no eager operations
    has_frame = ref >= 0
    i = jnp.maximum(ref, 0)
    R_ref = jnp.where(has_frame, R[i], so3_exp(ref_rvec.reshape(3).astype(R.dtype)))
    t_ref = jnp.where(has_frame, t[i], ref_tvec.reshape(3).astype(t.dtype))
    p0 = p0.reshape(3)
    values, cov = jax.vmap(_sixdof_and_cov, in_axes=(0, 0, 0, None, None, None))(
        R, t, cov_eps, R_ref, t_ref, p0)
    # the reference pose counts as exact
    is_ref = jnp.arange(R.shape[0]) == ref
    cov = jnp.where(is_ref[:, None, None], 0.0, cov)
    bad = status != 0
    values = jnp.where(bad[:, None], jnp.nan, values)
    cov = jnp.where(bad[:, None, None], jnp.nan, cov)
    return values, cov, p0.astype(values.dtype)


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
        v = np.asarray(self.values)
        s = np.sqrt(np.clip(np.diagonal(np.asarray(self.covariance), axis1=-2, axis2=-1), 0, None))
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
    known = values_of(p0)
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
    status_np = values_of(status)
    n_frames = status.shape[0]
    ref_rvec = ref_tvec = np.zeros(3)
    if reference is None:
        if status_np is not None:
            valid = status_np == 0
            if not np.any(valid):
                raise ValueError(f"no frame has a valid pose: there is no reference for the "
                                 f"6DOF ({status_breakdown(status_np)})")
            ref = ref_index = int(np.argmax(valid))
        else:
            ref, ref_index = jnp.argmax(status == 0), -2
    elif isinstance(reference, jax.Array) and reference.ndim == 0 and jnp.issubdtype(
            reference.dtype, jnp.integer) and not all_known(reference):
        ref, ref_index = reference, -2       # a frame index chosen inside a trace
    elif isinstance(reference, (int, np.integer)):
        ref_index = int(reference)
        if not 0 <= ref_index < n_frames:
            raise ValueError(f"argument 'reference': frame index {ref_index} is out of range "
                             f"(0..{n_frames - 1})")
        if status_np is not None and status_np[ref_index] != 0:
            raise ValueError(f"argument 'reference': frame index {ref_index} has no valid pose "
                             f"(status {int(status_np[ref_index])})")
        ref = ref_index
    else:
        try:
            ref_rvec, ref_tvec = reference
            if np.size(ref_rvec) != 3 or np.size(ref_tvec) != 3:
                raise ValueError
            ref_rvec = jnp.asarray(ref_rvec, dtype=float)
            ref_tvec = jnp.asarray(ref_tvec, dtype=float)
        except (TypeError, ValueError):
            raise ValueError("argument 'reference': expected None, a frame index or a pose "
                             "(rvec, tvec)") from None
        ref = ref_index = -1
    p0 = np.zeros(3) if origin is None else _origin(origin)
    values, cov, p0 = _motion_core(R, t, cov_eps, ref_rvec, ref_tvec, p0, status, ref)
    return Motion(values=values, covariance=cov, status=status, reference=ref_index, origin=p0)
