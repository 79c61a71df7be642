"""The track of one structure point (a prism, an accelerometer) from the 6DOF.

docs/conventions.md: a structure point ``p`` is at ``R_rel p + d`` in the reference structure axes,
``R_rel = Rz(yaw) Ry(pitch) Rx(roll)``, and the table's ``surge, sway, heave`` are
``d + (R_rel - I) p0`` for the reference point ``p0`` (the run's ``origin``; 0 by default).  So
the point is at ``P(t) = p0 + (surge, sway, heave) + R_rel (p - p0)``.
"""

from __future__ import annotations

import numpy as np

from ..rotations import rpy_to_matrix
from ._series import MotionSeries

__all__ = ["point_track"]


def point_track(series: MotionSeries, point, origin=(0.0, 0.0, 0.0)):
    """Position of a structure point in the reference structure axes, per frame.

    Parameters
    ----------
    series : MotionSeries
        The 6DOF (m, deg) and their sigmas.
    point : (3,)
        The point's structure coordinates ``p`` (metres, the targets' frame).
    origin : (3,)
        The reference point ``p0`` of the table's translations (metres).

    Returns
    -------
    P : (F, 3) ndarray
        Metres; NaN in invalid frames.
    cov : (F, 3, 3) ndarray
        Covariance of ``P`` propagated to first order from the six per-frame sigmas (taken as
        independent; a frame without sigmas has NaN).
    """
    p = np.asarray(point, float).reshape(3)
    p0 = np.asarray(origin, float).reshape(3)
    ang = np.radians(series.values[:, 3:])
    safe = np.where(np.isfinite(ang), ang, 0.0)
    lever = p - p0

    def rot_lever(a):
        return np.asarray(rpy_to_matrix(a)) @ lever

    RL = rot_lever(safe)
    # d(R lever)/d(angle) by central differences (step 1e-6 rad: ~1e-10 relative error), per
    # degree
    h = 1e-6
    J = np.empty((len(safe), 3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        J[:, :, k] = (rot_lever(safe + e) - rot_lever(safe - e)) / (2 * h) * (np.pi / 180.0)
    P = p0 + series.values[:, :3] + RL
    P[~series.valid] = np.nan
    s_t = series.sigmas[:, :3] ** 2
    s_r = series.sigmas[:, 3:] ** 2
    cov = np.einsum("fij,fj,fkj->fik", J, s_r, J) + s_t[:, :, None] * np.eye(3)
    return P, cov
