"""The per-frame results of the joint solve with several cameras (:func:`jaxresect.resect_rig`)."""

from __future__ import annotations

import equinox as eqx
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ..io.tables import pose_columns
from ..motion import Motion, relative_motion
from ..rig import Rig
from ..rotations import so3_log
from ..status import Status

__all__ = ["RigResection"]


class RigResection(eqx.Module):
    """Per-frame results of :func:`~jaxresect.resect_rig` (leading axis: frames).

    Attributes:
        R, t: ``(F, 3, 3)``, ``(F, 3)`` the structure's pose relative to the rig (object ->
            camera 0, OpenCV form ``X_0 = R X + t``).
        status: ``(F,)`` :class:`~jaxresect.status.Status`; 0 = valid pose.
        rms_px: ``(F,)`` RMS reprojection error over every camera's seen targets (px).
        sigma0: ``(F,)`` a-posteriori standard deviation of unit weight (px).
        redundancy: ``(F,)`` ``2 n - 6`` over every camera.
        residuals: ``(F, N, n, 2)`` observed minus model (px, ``du, dv``); NaN where not seen.
        outliers: ``(F, N, n)`` residuals beyond the outlier test (reported, not rejected).
        n_points: ``(F,)`` observations used, every camera together.
        camera_points: ``(F, N)`` targets each camera saw.
        camera_rms_px: ``(F, N)`` each camera's RMS (NaN where it saw none).
        pose_covariance: ``(F, 6, 6)`` covariance of ``R = exp(eps_r) R^, t = t^ + eps_t``
            (camera 0's axes; rad, m), as :attr:`jaxresect.Resection.pose_covariance`.
        iterations: ``(F,)`` Levenberg-Marquardt evaluations of the joint adjustment.
        starts: ``(F,)`` starts refined (a camera's own resection, unless it lies within a
            degree of the minimum already found; a neighbour's pose where no camera resects
            the frame alone).
        rig: the rig.
    """

    R: Float[Array, "F 3 3"]
    t: Float[Array, "F 3"]
    status: Int[Array, " F"]
    rms_px: Float[Array, " F"]
    sigma0: Float[Array, " F"]
    redundancy: Float[Array, " F"]
    residuals: Float[Array, "F N n 2"]
    outliers: Bool[Array, "F N n"]
    n_points: Int[Array, " F"]
    camera_points: Int[Array, "F N"]
    camera_rms_px: Float[Array, "F N"]
    pose_covariance: Float[Array, "F 6 6"]
    iterations: Int[Array, " F"]
    starts: Int[Array, " F"]
    rig: Rig

    @property
    def valid(self) -> Bool[Array, " F"]:
        return self.status == Status.OK

    def to_opencv(self):
        """``(rvecs, tvecs)``, each ``(F, 3)``: object -> camera 0."""
        return so3_log(self.R), self.t

    def motion(self, reference=None, origin=None) -> Motion:
        """The structure's 6DOF relative to ``reference`` (default: the first valid frame; a
        frame index; or a pose ``(rvec, tvec)`` relative to camera 0) about ``origin``."""
        return relative_motion(self.R, self.t, self.pose_covariance, self.status, reference,
                               origin)

    def columns(self, motion: Motion | None = None) -> dict[str, np.ndarray]:
        """The motion table's columns (docs/conventions.md, without ``frame``/``time``), plus
        ``n_points``, ``sigma0``, ``iterations`` and per camera ``n_points_<i>``,
        ``rms_px_<i>``."""
        motion = self.motion() if motion is None else motion
        cols = pose_columns(self.status, self.rms_px, np.asarray(so3_log(self.R)), self.t,
                            motion.columns())
        cols["n_points"] = np.asarray(self.n_points).astype(int)
        cols["sigma0"] = np.asarray(self.sigma0)
        cols["iterations"] = np.asarray(self.iterations).astype(int)
        pts, rms = np.asarray(self.camera_points), np.asarray(self.camera_rms_px)
        for i in range(pts.shape[1]):
            cols[f"n_points_{i}"] = pts[:, i].astype(int)
            cols[f"rms_px_{i}"] = rms[:, i]
        return cols
