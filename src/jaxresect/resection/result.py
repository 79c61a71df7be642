"""The typed answer of :func:`jaxresect.resect`: :class:`Resection`, one row per frame."""

from __future__ import annotations

import warnings

import equinox as eqx
import numpy as np
from jax import numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ..camera import Camera
from ..collinearity import PARAMETER_NAMES
from ..io import pose_columns
from ..motion import Motion, relative_motion
from ..rotations import so3_log_compiled
from ..status import Status
from .adjustment import ANGLES

__all__ = ["Resection", "renamed"]


def renamed(old: str, new: str) -> None:
    """A ``DeprecationWarning`` for a renamed attribute, pointing at its caller's line."""
    warnings.warn(f"{old} is renamed {new}", DeprecationWarning, stacklevel=3)


class Resection(eqx.Module):
    """Per-frame results of :func:`resect` (leading axis: frames).

    Attributes:
        R, t: ``(F, 3, 3)``, ``(F, 3)`` object -> camera pose (OpenCV, ``X_c = R X + t``).
        status: ``(F,)`` :class:`~jaxresect.status.Status` codes; 0 = valid pose.
        rms_px: ``(F,)`` RMS reprojection error of the visible targets (pixels).
        sigma0: ``(F,)`` a-posteriori standard deviation of unit weight (pixels).
        redundancy: ``(F,)`` degrees of freedom ``2 n - u``.
        residuals: ``(F, n, 2)`` observed minus model, in image pixels ``(du, dv)``; NaN for
            targets not visible.
        outliers: ``(F, n)`` targets flagged as outliers (and, with a robust loss, rejected).
        n_points: ``(F,)`` targets used.
        parameters: ``(F, 9)`` ``X0, Y0, Z0`` (m), ``omega, phi, kappa`` (rad), ``f, x0, y0``
            (px) — the seeds' photogrammetric parameters (interior relative to the camera's
            principal point; equal to the camera's when it is held fixed).
        covariance: ``(F, 9, 9)`` covariance of ``parameters`` (zero rows for fixed ones).
        pose_covariance: ``(F, 6, 6)`` covariance of the OpenCV pose perturbation
            ``R = exp(eps_r) R^, t = t^ + eps_t`` (camera axes; rad, m).
        iterations: ``(F,)`` Levenberg-Marquardt evaluations of the residuals and their
            Jacobian (over every start refined, each round's start included).
        planar: ``(F,)`` whether the frame was initialised as planar.
        starts: ``(F,)`` candidate starts refined (1: the best closed form alone; more: the
            second closed form, the neighbours' solutions).
        camera: the camera used.
    """

    R: Float[Array, "F 3 3"]
    t: Float[Array, "F 3"]
    status: Int[Array, " F"]
    rms_px: Float[Array, " F"]
    sigma0: Float[Array, " F"]
    redundancy: Float[Array, " F"]
    residuals: Float[Array, "F n 2"]
    outliers: Bool[Array, "F n"]
    n_points: Int[Array, " F"]
    parameters: Float[Array, "F 9"]
    covariance: Float[Array, "F 9 9"]
    pose_covariance: Float[Array, "F 6 6"]
    iterations: Int[Array, " F"]
    planar: Bool[Array, " F"]
    starts: Int[Array, " F"]
    camera: Camera

    @property
    def valid(self) -> Bool[Array, " F"]:
        return self.status == Status.OK

    def to_opencv(self):
        """``(rvecs, tvecs)``, each ``(F, 3)``: object -> camera, as ``cv2.solvePnP`` returns."""
        return so3_log_compiled(self.R), self.t

    @property
    def X0(self) -> Float[Array, "F 3"]:
        """Projection centres in object coordinates (m)."""
        return self.parameters[:, 0:3]

    @property
    def opk(self) -> Float[Array, "F 3"]:
        """omega, phi, kappa (rad) of ``M = diag(1, -1, -1) R``."""
        return self.parameters[:, 3:6]

    @property
    def interior(self) -> Float[Array, "F 3"]:
        """f, x0, y0 (px), relative to the camera's principal point."""
        return self.parameters[:, 6:9]

    @property
    def parameter_sigmas(self) -> Float[Array, "F 9"]:
        """Standard deviations of :attr:`parameters` (m, rad, px), as ``design``'s
        ``parameter_sigmas``.  The 6DOF's are ``motion().sigmas``."""
        return jnp.sqrt(jnp.clip(jnp.diagonal(self.covariance, axis1=-2, axis2=-1), 0.0))

    @property
    def sigmas(self) -> Float[Array, "F 9"]:
        """Deprecated: :attr:`parameter_sigmas` (the name ``sigmas`` is the 6DOF's, in
        :class:`~jaxresect.motion.Motion`)."""
        renamed("Resection.sigmas", "Resection.parameter_sigmas (the 9 parameters' standard "
                 "deviations; the 6DOF's are motion().sigmas)")
        return self.parameter_sigmas

    def motion(self, reference=None, origin=None) -> Motion:
        """The structure's 6DOF relative to ``reference`` (default: first valid frame; or a
        frame index; or a pose ``(rvec, tvec)``) about ``origin`` (structure coordinates)."""
        return relative_motion(self.R, self.t, self.pose_covariance, self.status, reference,
                               origin)

    def columns(self, motion: Motion | None = None) -> dict[str, np.ndarray]:
        """The per-frame table columns of docs/conventions.md (without ``frame``/``time``) as NumPy,
        plus ``X0, Y0, Z0, omega, phi, kappa`` (degrees), ``f, x0, y0``, ``n_points``,
        ``sigma0``, ``iterations``."""
        motion = self.motion() if motion is None else motion
        p = np.asarray(self.parameters)
        cols = pose_columns(self.status, self.rms_px, so3_log_compiled(self.R), self.t,
                            motion.columns())
        for i, name in enumerate(PARAMETER_NAMES):
            cols[name] = np.degrees(p[:, i]) if name in ANGLES else p[:, i]
        cols["n_points"] = np.asarray(self.n_points).astype(int)
        cols["sigma0"] = np.asarray(self.sigma0)
        cols["iterations"] = np.asarray(self.iterations).astype(int)
        return cols

