"""The pose chart of the smoothing pass: the structure's motion in structure axes.

The camera is fixed and the structure moves, so the motion prior acts on the structure's pose
relative to a fixed **chart centre** ``T_c = (R_c, t_c)`` (an object -> camera pose near the
middle of the record, by default the mean of the per-frame poses), about a **pivot** ``p0``
(structure coordinates, by default the centroid of the targets).  A frame's pose coordinates
``z = (a, phi)`` are

* ``a`` (m): the displacement of the pivot, in the chart centre's structure axes, and
* ``phi`` (rad): the rotation vector of ``R_rel`` (``R_rel = exp([phi]x)``), the structure's
  rotation in its own (chart-centre) axes — roll, pitch, yaw to first order,

so that (docs/conventions.md: ``T_rel = T_c^-1 T_co``, a point ``p`` moves to ``R_rel p + d``)::

    R_co = R_c exp([phi]x),   t_co = R_c d + t_c,   d = a + p0 - exp([phi]x) p0.

Rotating about the pivot keeps ``a`` fixed, so the six coordinates of a body rotating about its
pivot decouple — the reason the prior lives here and not on the camera pose (a
``BetweenFactorPose3`` chain acts on the camera pose in structure coordinates, where a rotation
of the structure by an angle ``theta`` moves the camera centre by about ``range * theta``).

**Retraction.**  A Gauss-Newton update ``delta`` is added to the coordinates:
``T (+) delta = chart^-1(chart(T) + delta)``, i.e. ``R <- R_c exp([phi + delta_phi]x)``: a
retraction on SE(3) (as SO(3) x R^3 about the pivot), smooth for ``|phi| < pi``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._numerics import linalg as _la
from ..rotations import so3_exp, so3_log

__all__ = ["Chart", "mean_chart"]


class Chart(eqx.Module):
    """Chart centre ``(R_c, t_c)`` (object -> camera, OpenCV) and pivot ``p0`` (m)."""

    R_c: Float[Array, " 3 3"]
    t_c: Float[Array, " 3"]
    pivot: Float[Array, " 3"]

    def to_pose(self, z: Float[Array, " 6"]):
        """Pose coordinates ``(a, phi)`` -> object -> camera ``(R, t)``."""
        R_rel = so3_exp(z[3:])
        d = z[:3] + self.pivot - R_rel @ self.pivot
        return self.R_c @ R_rel, self.R_c @ d + self.t_c

    def from_pose(self, R: Float[Array, " 3 3"], t: Float[Array, " 3"]) -> Float[Array, " 6"]:
        """Object -> camera ``(R, t)`` -> pose coordinates ``(a, phi)``."""
        R_rel = self.R_c.T @ R
        d = self.R_c.T @ (t - self.t_c)
        return jnp.concatenate([d + R_rel @ self.pivot - self.pivot, so3_log(R_rel)])

    def camera_jacobian(self, z: Float[Array, " 6"]) -> Float[Array, " 6 6"]:
        """``d eps / d z`` at ``z``: the OpenCV pose perturbation ``R = exp([eps_r]x) R(z)``,
        ``t = t(z) + eps_t`` (camera axes, the tangent of ``Resection.pose_covariance``) as a
        linear function of a change of the pose coordinates."""
        R0, t0 = self.to_pose(z)

        def eps(zz):
            R, t = self.to_pose(zz)
            A = R @ R0.T
            return jnp.concatenate([0.5 * jnp.stack([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0],
                                                     A[1, 0] - A[0, 1]]), t - t0])

        return jax.jacfwd(eps)(z)


def mean_chart(R: Float[Array, "F 3 3"], t: Float[Array, "F 3"], valid, pivot) -> Chart:
    """The chart centred on the mean of the valid poses: ``R_c`` the rotation nearest to the
    mean rotation matrix (chordal L2 mean, by a polar decomposition), ``t_c`` the mean ``t``."""
    w = jnp.asarray(valid, dtype=R.dtype)
    n = jnp.maximum(jnp.sum(w), 1.0)
    Rm = jnp.einsum("f,fij->ij", w, R) / n
    R_c, _ = _la.polar3(Rm)
    t_c = jnp.einsum("f,fi->i", w, t) / n
    return Chart(R_c=R_c, t_c=t_c, pivot=jnp.asarray(pivot, dtype=R.dtype))
