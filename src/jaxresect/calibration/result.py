"""The result of a calibration."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from ..camera import Camera
from .model import Model
from .storage import write_calibration

__all__ = ["Calibration", "RejectedView"]


@dataclasses.dataclass(frozen=True)
class RejectedView:
    """A view taken out of the adjustment: its index, name, RMS (px) and the threshold."""

    index: int
    name: str
    rms: float
    threshold: float

    def __str__(self) -> str:
        return (f"{self.name}: RMS {self.rms:.3f} px > {self.threshold:.3f} px "
                "(the threshold times the median)")


@dataclasses.dataclass(frozen=True)
class Calibration:
    """Intrinsics, their covariance, and how well each view fits.

    Attributes:
        camera: the calibrated :class:`~jaxresect.Camera` (with the image size).
        model: which intrinsics were free (:class:`.model.Model`).
        names: the intrinsics vector's names, ``fx fy cx cy k1 k2 p1 p2 k3[ k4 k5 k6]``.
        values: that vector.
        covariance: its covariance (poses marginalised; fixed parameters have zero rows,
            ``fy`` with ``fix_aspect`` is ``aspect * fx``).
        std: square roots of the covariance's diagonal.
        rms: RMS reprojection error of a corner over the used views (px), as
            ``cv2.calibrateCamera`` returns it.
        sigma0: a posteriori standard deviation of one coordinate (px, with the degrees of
            freedom: ``|r|^2 / (2N - m - 6V)``).
        view_names, per_view_rms, used: per input view (a rejected view's RMS is that of the
            last adjustment it took part in).
        rejected: the rejected views, in the order they were rejected.
        blunders: ``(view, corner)`` indices of single corners left out as blunders.
        rvecs, tvecs: the board pose per view (OpenCV form; metres).
        image_points, object_points: the corners each view was calibrated from.
        steps: Levenberg-Marquardt iterations of the last adjustment.
        image_size: ``(width, height)``.
    """

    camera: Camera
    model: Model
    names: tuple[str, ...]
    values: np.ndarray
    covariance: np.ndarray
    std: np.ndarray
    rms: float
    sigma0: float
    view_names: tuple[str, ...]
    per_view_rms: np.ndarray
    used: np.ndarray
    rejected: tuple[RejectedView, ...]
    blunders: tuple[tuple[int, int], ...]
    rvecs: np.ndarray
    tvecs: np.ndarray
    image_points: tuple[np.ndarray, ...]
    object_points: tuple[np.ndarray, ...]
    steps: int
    image_size: tuple[int, int]

    @property
    def K(self) -> np.ndarray:
        """OpenCV camera matrix."""
        return np.asarray(self.camera.K)

    @property
    def dist(self) -> np.ndarray:
        """OpenCV distortion vector (5, or 8 with the rational model)."""
        return self.camera.dist_opencv()

    def stds(self) -> dict[str, float]:
        """``{name: standard deviation}``."""
        return {n: float(s) for n, s in zip(self.names, self.std)}

    def save(self, path: str | os.PathLike, **meta) -> Path:
        """Write the camera file (OpenCV FileStorage YAML/XML), see :mod:`.storage`."""
        return write_calibration(path, self, **meta)

    def summary(self) -> str:
        """A few lines for the terminal."""
        lines = [f"views: {int(self.used.sum())} used of {len(self.used)}, "
                 f"{len(self.rejected)} rejected, {len(self.blunders)} blunder corners left "
                 f"out; RMS {self.rms:.4f} px; "
                 f"{self.steps} LM steps"]
        for n, v, s in zip(self.names, self.values, self.std):
            lines.append(f"  {n:>3} = {v: .6g} +- {s:.3g}")
        for r in self.rejected:
            lines.append(f"  rejected {r}")
        return "\n".join(lines)
