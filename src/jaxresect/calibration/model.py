"""The calibration model: which intrinsics are free, and the reprojection residuals of a view.

The intrinsics are OpenCV's: ``fx, fy, cx, cy`` and the distortion ``k1 k2 p1 p2 k3`` (with
``rational=True`` also ``k4 k5 k6``), projected exactly as ``cv2.projectPoints`` does
(:func:`jaxresect.camera.distort`).  The options take parameters out of the adjustment as
OpenCV's flags do:

* ``fix_aspect`` (``CALIB_FIX_ASPECT_RATIO``): ``fy = aspect * fx`` with ``aspect`` fixed at
  its initial value (1 from :func:`cv2.initCameraMatrix2D` with ``aspectRatio=1``);
* ``zero_tangent`` (``CALIB_ZERO_TANGENT_DIST``): ``p1 = p2 = 0``;
* ``rational`` (``CALIB_RATIONAL_MODEL``): ``k4, k5, k6`` are estimated too.

The unknowns of the adjustment are scaled to order one: lengths in pixels are divided by a
scale ``s`` (the initial ``fx``), translations by the board's size.  Every full intrinsics
vector is an *affine* function of the free ones (:meth:`Model.expand`), so a covariance of the
free parameters maps exactly to the full vector (:meth:`Model.full_covariance`).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..camera import N_DIST, distort
from ..rotations import so3_exp

__all__ = ["Model", "INTRINSIC_NAMES", "project_view", "view_residuals"]

INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
"""The full intrinsics vector, in the order of the covariance written to the camera file."""


@dataclasses.dataclass(frozen=True)
class Model:
    """Which of the intrinsics are estimated.

    Attributes:
        fix_aspect: ``fy = aspect * fx``.
        zero_tangent: ``p1 = p2 = 0``.
        rational: estimate ``k4, k5, k6`` (else they are zero and the vector has 9 entries).
        aspect: the fixed ``fy / fx`` when ``fix_aspect``.
    """

    fix_aspect: bool = False
    zero_tangent: bool = False
    rational: bool = False
    aspect: float = 1.0

    @property
    def n_full(self) -> int:
        """Length of the full intrinsics vector: 9, or 12 with ``rational``."""
        return 12 if self.rational else 9

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the full intrinsics vector (``fx fy cx cy k1 k2 p1 p2 k3[ k4 k5 k6]``)."""
        return INTRINSIC_NAMES[: self.n_full]

    @property
    def free(self) -> tuple[int, ...]:
        """Indices (into :attr:`names`) of the estimated parameters."""
        out = []
        for i, name in enumerate(self.names):
            if name == "fy" and self.fix_aspect:
                continue
            if name in ("p1", "p2") and self.zero_tangent:
                continue
            out.append(i)
        return tuple(out)

    @property
    def n_dist(self) -> int:
        """How many distortion coefficients the camera file gets: 5, or 8 with ``rational``."""
        return 8 if self.rational else 5

    def design(self, scale: float) -> np.ndarray:
        """``A`` with ``full = A @ z`` for the scaled free unknowns ``z``, ``(n_full, n_free)``."""
        A = np.zeros((self.n_full, len(self.free)))
        for j, i in enumerate(self.free):
            A[i, j] = scale if i < 4 else 1.0
        if self.fix_aspect:
            A[1, self.free.index(0)] = self.aspect * scale
        return A

    def expand(self, z, scale):
        """The full intrinsics vector (``n_full``) from the scaled free unknowns ``z``
        (``scale`` may be traced)."""
        rows = jnp.concatenate([jnp.full(4, scale), jnp.ones(self.n_full - 4)])
        return (jnp.asarray(self.design(1.0)) @ z) * rows

    def pack(self, full, scale: float) -> np.ndarray:
        """The scaled free unknowns of a full intrinsics vector (the inverse of :meth:`expand`)."""
        full = np.asarray(full, float)
        return np.array([full[i] / scale if i < 4 else full[i] for i in self.free])

    def full_covariance(self, cov_z, scale: float) -> np.ndarray:
        """Covariance of the full vector from that of the scaled free unknowns."""
        A = self.design(scale)
        return A @ np.asarray(cov_z) @ A.T


def _dist12(full):
    """The camera's 12 distortion coefficients from a full intrinsics vector."""
    d = full[4:]
    return jnp.concatenate([d, jnp.zeros(N_DIST - d.shape[0], d.dtype)])


def project_view(full, rvec, tvec, points):
    """Pixels of board points ``(n, 3)`` seen with pose ``(rvec, tvec)`` (OpenCV form)."""
    Xc = points @ so3_exp(rvec).T + tvec
    xn = Xc[:, :2] / Xc[:, 2:3]
    xd = distort(_dist12(full), xn)
    return jnp.stack([full[0] * xd[:, 0] + full[2], full[1] * xd[:, 1] + full[3]], -1)


def view_residuals(full, pose, points, observed, weights, length_scale):
    """Weighted residuals ``model - observed`` (pixels) of one view, ``(n, 2)``.

    ``pose`` is ``(rvec, tvec / length_scale)``, six numbers; ``weights`` is 1 for an observed
    corner and 0 for padding.
    """
    uv = project_view(full, pose[:3], pose[3:] * length_scale, points)
    return (uv - observed) * weights[:, None]
