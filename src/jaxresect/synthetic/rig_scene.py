"""The demo pontoon seen by several cameras on shore: the rig, the targets' pixels, the truth.

Camera 0 is the demo scene's (:func:`~.scene.default_scene`, ~8.5 m from the pontoon); the
others stand at the same distance and height, turned about the vertical through the pontoon's
centre by ``angles`` degrees, all looking at it.  The targets' pixels are OpenCV's
(``cv2.projectPoints``, independent of jaxresect's model) plus Gaussian noise; a target is seen
where it lies in the image and faces the camera.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from ..rig import Rig
from .motion import RegularWaves, sixdof_to_pose
from .scene import default_scene, look_at
from .simulation import Simulation, simulate

__all__ = ["RigScene", "rig_scene", "simulate_cameras", "default_angles", "camera_poses",
           "rig_of"]


@dataclass(frozen=True, eq=False)
class RigScene:
    """Attributes: ``rig``; ``targets (n, 3)``; ``image_points``, one ``(F, n, 2)`` per camera
    (NaN where not seen); ``R, t`` the true structure poses relative to camera 0 ``(F, 3, 3),
    (F, 3)``; ``times (F,)``; ``sixdof (F, 6)`` the true motion (m, rad) about the origin."""

    rig: Rig
    targets: np.ndarray
    image_points: tuple
    R: np.ndarray
    t: np.ndarray
    times: np.ndarray
    sixdof: np.ndarray


CENTRE = (0.2, 0.2, 0.6)
"""The point of the demo pontoon the cameras look at and turn about (structure axes, m)."""


def default_angles(cameras: int) -> tuple[float, ...]:
    """The turns (deg) of cameras 1.. about the pontoon from camera 0: 75 deg for a pair, else
    spread over -75..75 deg on both sides (the targets face camera 0's side)."""
    if cameras == 2:
        return (75.0,)
    out = [a for a in np.linspace(-75.0, 75.0, cameras) if abs(a) > 1e-9]
    return tuple(float(a) for a in out[:cameras - 1])


def camera_poses(scene, angles) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each camera's object -> camera pose at rest ``(R, t)``: camera 0 the scene's, the others
    at its distance and height turned by ``angles`` (deg) about the vertical through
    :data:`CENTRE`, looking at it."""
    R0 = cv2.Rodrigues(np.asarray(scene.rvec, float))[0]
    t0 = np.asarray(scene.tvec, float)
    eye = -R0.T @ t0
    centre = np.asarray(CENTRE)
    poses = [(R0, t0)]
    for a in angles:
        c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
        d = eye - centre
        e = centre + np.array([c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]])
        rv, tv = look_at(e, centre)
        poses.append((cv2.Rodrigues(rv)[0], tv))
    return poses


def rig_of(camera, poses) -> Rig:
    """The rig of cameras with these rest poses (``X_i = R_i X_0 + T_i``)."""
    (R0, t0), rest = poses[0], poses[1:]
    return Rig.from_cameras([camera] * len(poses), R=np.stack([Rc @ R0.T for Rc, _ in rest]),
                            T=np.stack([tc - Rc @ R0.T @ t0 for Rc, tc in rest]))


def simulate_cameras(scene, motion, angles, *, seconds: float, fps: float, options, seed: int,
                     progress=None) -> tuple[list[Simulation], Rig]:
    """The same motion filmed by camera 0 (the scene's) and cameras turned by ``angles``
    (:func:`camera_poses`): one :class:`~.simulation.Simulation` per camera (each with its own
    noise, ``seed + i``) and the rig."""
    poses = camera_poses(scene, angles)
    sims = []
    for i, (R, t) in enumerate(poses):
        cam_scene = dataclasses.replace(scene, rvec=cv2.Rodrigues(R)[0].ravel(),
                                        tvec=np.asarray(t, float))
        sims.append(simulate(cam_scene, motion, seconds=seconds, fps=fps, options=options,
                             seed=seed + i, progress=progress))
    return sims, rig_of(scene.camera, poses)


def rig_scene(frames: int = 100, *, angles=(75.0,), fps: float = 30.0, noise_px: float = 0.3,
              motion: RegularWaves | None = None, seed: int = 0) -> RigScene:
    """The pontoon's motion (``motion``, default :class:`~.motion.RegularWaves`) filmed by
    ``1 + len(angles)`` cameras for ``frames`` frames at ``fps``."""
    scene = default_scene()
    cam = scene.camera
    X = np.asarray(scene.targets, float)
    rv0, tv0 = (np.asarray(v, float) for v in (scene.rvec, scene.tvec))
    R0 = cv2.Rodrigues(rv0)[0]
    poses = camera_poses(scene, angles)
    rig = rig_of(cam, poses)
    motion = RegularWaves() if motion is None else motion
    times = np.arange(frames) / fps
    six = motion.sixdof(times)
    rvecs, tvecs = sixdof_to_pose(six, rv0, tv0)
    R = np.stack([cv2.Rodrigues(np.asarray(r, float))[0] for r in rvecs])
    t = np.asarray(tvecs, float)
    rng = np.random.default_rng(seed)
    K, dist = np.asarray(cam.K), np.asarray(cam.dist_opencv())
    normals = np.asarray(scene.normals, float)
    views = []
    for Rc, tc in poses:
        Ri, Ti = Rc @ R0.T, tc - Rc @ R0.T @ tv0
        out = np.full((frames, len(X), 2), np.nan)
        for f in range(frames):
            Rf, tf = Ri @ R[f], Ri @ t[f] + Ti
            uv = cv2.projectPoints(X, cv2.Rodrigues(Rf)[0], tf, K, dist)[0].reshape(-1, 2)
            Xc = X @ Rf.T + tf
            facing = np.einsum("nj,nj->n", normals @ Rf.T, Xc) < 0
            inside = (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & \
                (uv[:, 1] < cam.height) & (Xc[:, 2] > 0)
            seen = facing & inside
            out[f, seen] = uv[seen] + rng.normal(0.0, noise_px, (int(seen.sum()), 2))
        views.append(out)
    return RigScene(rig=rig, targets=X, image_points=tuple(views), R=R, t=t, times=times,
                    sixdof=six)
