"""The camera pose from the targets that are tracked, for re-acquisition and outlier rejection.

One small function, :func:`solve_pose`, computes the pose; it uses OpenCV's ``solvePnP`` for
now and is the single place to swap in :func:`jaxresect.resection.resect`.
Poses are OpenCV's object -> camera form ``X_cam = R(rvec) X + tvec`` (docs/conventions.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:  # the camera is a JAX pytree: tracking without a pose must not load JAX
    from ..camera import Camera

__all__ = ["Pose", "solve_pose", "project_points", "robust_pose"]


@dataclass(frozen=True)
class Pose:
    """``rvec, tvec`` (3,) and the RMS reprojection residual (px) of the points used."""

    rvec: np.ndarray
    tvec: np.ndarray
    rms: float


_CV_CACHE: dict[int, tuple] = {}


def _cv_camera(camera: Camera):
    """``(K, dist)`` as OpenCV takes them, cached per camera object (reading them from the JAX
    pytree costs ~1 ms, every frame)."""
    key = id(camera)
    hit = _CV_CACHE.get(key)
    if hit is not None and hit[0] is camera:
        return hit[1], hit[2]
    K = np.asarray(camera.K, dtype=np.float64)
    d = np.asarray(camera.dist_opencv(), dtype=np.float64).reshape(-1, 1)
    if len(_CV_CACHE) > 16:
        _CV_CACHE.clear()
    _CV_CACHE[key] = (camera, K, d)
    return K, d


def project_points(camera: Camera, points: np.ndarray, pose: Pose) -> np.ndarray:
    """Pixels ``(n, 2)`` of ``points (n, 3)`` (``cv2.projectPoints``, same as
    :meth:`Camera.project`)."""
    K, d = _cv_camera(camera)
    pts = np.asarray(points, np.float64).reshape(-1, 1, 3)
    uv, _ = cv2.projectPoints(pts, pose.rvec, pose.tvec, K, d)
    return uv.reshape(-1, 2)


def solve_pose(camera: Camera, points: np.ndarray, pixels: np.ndarray,
               guess: Pose | None = None) -> Pose | None:
    """Pose of the camera from ``n >= 4`` correspondences ``points (n, 3)`` <-> ``pixels (n, 2)``.

    With ``guess`` (e.g. the previous frame's pose) an iterative Levenberg-Marquardt refinement
    from it; otherwise SQPnP followed by the same refinement.  Returns ``None`` when OpenCV
    fails or the result is not finite.
    """
    X = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
    x = np.ascontiguousarray(pixels, np.float64).reshape(-1, 2)
    if X.shape[0] < 4:
        return None
    K, d = _cv_camera(camera)
    try:
        if guess is not None:
            ok, rv, tv = cv2.solvePnP(X, x, K, d, guess.rvec.copy().reshape(3, 1),
                                      guess.tvec.copy().reshape(3, 1), True,
                                      cv2.SOLVEPNP_ITERATIVE)
        else:
            ok, rv, tv = cv2.solvePnP(X, x, K, d, flags=cv2.SOLVEPNP_SQPNP)
            if ok:
                rv, tv = cv2.solvePnPRefineLM(X, x, K, d, rv, tv)
    except cv2.error:
        return None
    if not ok or not (np.all(np.isfinite(rv)) and np.all(np.isfinite(tv))):
        return None
    pose = Pose(rv.ravel(), tv.ravel(), 0.0)
    r = project_points(camera, X, pose) - x
    return Pose(pose.rvec, pose.tvec, float(np.sqrt(np.mean(np.sum(r * r, 1)))))


def robust_pose(camera: Camera, points: np.ndarray, pixels: np.ndarray, max_residual: float,
                guess: Pose | None = None, min_points: int = 5
                ) -> tuple[Pose | None, np.ndarray]:
    """Pose with gross outliers removed: solve, drop the worst point while its residual exceeds
    ``max_residual`` pixels, re-solve.  Returns ``(pose, inlier mask (n,))``; ``pose`` is
    ``None`` when fewer than ``min_points`` points remain or the pose fails."""
    n = points.shape[0]
    keep = np.ones(n, bool)
    pose = None
    while keep.sum() >= min_points:
        pose = solve_pose(camera, points[keep], pixels[keep], guess)
        if pose is None and guess is not None:
            pose = solve_pose(camera, points[keep], pixels[keep], None)
        if pose is None:
            return None, keep
        res = np.linalg.norm(project_points(camera, points, pose) - pixels, axis=1)
        worst = int(np.argmax(np.where(keep, res, -1)))
        if res[worst] <= max_residual:
            return pose, keep
        keep[worst] = False
        guess = pose if guess is None else guess
    return None, keep
