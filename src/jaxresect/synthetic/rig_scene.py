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
from .motion import RegularWaves, Shifted, sixdof_to_pose
from .scene import default_scene, look_at
from .simulation import Simulation, simulate

__all__ = ["RigScene", "rig_scene", "simulate_cameras", "default_angles", "camera_poses",
           "rig_of"]


@dataclass(frozen=True, eq=False)
class RigScene:
    """Attributes: ``rig``; ``targets (n, 3)``; ``image_points``, one ``(F_i, n, 2)`` per
    camera (NaN where not seen); ``R, t`` the true structure poses relative to camera 0 at
    camera 0's frames ``(F, 3, 3), (F, 3)``; ``times (F,)`` camera 0's frame times;
    ``sixdof (F, 6)`` the true motion (m, rad) about the origin there; ``clocks`` each
    camera's frame times on its own clock (``offsets[i]`` added, camera 0's).  ``pose_at``
    gives the truth at any time."""

    rig: Rig
    targets: np.ndarray
    image_points: tuple
    R: np.ndarray
    t: np.ndarray
    times: np.ndarray
    sixdof: np.ndarray
    clocks: tuple = ()
    offsets: tuple = ()
    motion: object = None
    rest: tuple = ()

    def pose_at(self, times) -> tuple[np.ndarray, np.ndarray]:
        """The true structure poses relative to camera 0 at ``times`` (s, camera 0's clock)."""
        return _poses(self.motion, np.asarray(times, float), *self.rest)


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
                     offsets=None, progress=None) -> tuple[list[Simulation], Rig]:
    """The same motion filmed by camera 0 (the scene's) and cameras turned by ``angles``
    (:func:`camera_poses`): one :class:`~.simulation.Simulation` per camera (each with its own
    noise, ``seed + i``; camera ``i``'s clock ``offsets[i]`` seconds behind camera 0's, its
    frame at its own time ``t`` taken at ``t + offsets[i]``) and the rig."""
    poses = camera_poses(scene, angles)
    shift = np.zeros(len(poses)) if offsets is None else np.asarray(offsets, float)
    sims = []
    for i, (R, t) in enumerate(poses):
        cam_scene = dataclasses.replace(scene, rvec=cv2.Rodrigues(R)[0].ravel(),
                                        tvec=np.asarray(t, float))
        seen = motion if shift[i] == 0 else Shifted(motion, float(shift[i]))
        sims.append(simulate(cam_scene, seen, seconds=seconds, fps=fps, options=options,
                             seed=seed + i, progress=progress))
    return sims, rig_of(scene.camera, poses)


def _poses(motion, times, rv0, tv0):
    rvecs, tvecs = sixdof_to_pose(motion.sixdof(times), rv0, tv0)
    R = np.stack([cv2.Rodrigues(np.asarray(r, float))[0] for r in rvecs])
    return R, np.asarray(tvecs, float)


def rig_scene(frames: int = 100, *, angles=(75.0,), fps=30.0, offsets=None,
              noise_px: float = 0.3, motion: RegularWaves | None = None,
              seed: int = 0) -> RigScene:
    """The pontoon's motion (``motion``, default :class:`~.motion.RegularWaves`) filmed by
    ``1 + len(angles)`` cameras for ``frames`` of camera 0's frames: ``fps`` one rate or one
    per camera (each camera films the same span), ``offsets`` per camera (s): camera ``i``'s
    frame ``k`` is taken at ``k / fps_i + offsets[i]`` on camera 0's clock (default 0)."""
    scene = default_scene()
    cam = scene.camera
    X = np.asarray(scene.targets, float)
    rv0, tv0 = (np.asarray(v, float) for v in (scene.rvec, scene.tvec))
    R0 = cv2.Rodrigues(rv0)[0]
    poses = camera_poses(scene, angles)
    N = len(poses)
    rig = rig_of(cam, poses)
    motion = RegularWaves() if motion is None else motion
    rates = np.broadcast_to(np.asarray(fps, float), (N,))
    shift = np.zeros(N) if offsets is None else np.asarray(offsets, float)
    clocks = tuple(np.arange(int(round(frames * r / rates[0]))) / r for r in rates)
    times = clocks[0]
    R, t = _poses(motion, times, rv0, tv0)
    rng = np.random.default_rng(seed)
    K, dist = np.asarray(cam.K), np.asarray(cam.dist_opencv())
    normals = np.asarray(scene.normals, float)
    views = []
    for i, (Rc, tc) in enumerate(poses):
        Ri, Ti = Rc @ R0.T, tc - Rc @ R0.T @ tv0
        Rs, ts = (R, t) if i == 0 and shift[0] == 0 else _poses(motion, clocks[i] + shift[i],
                                                                 rv0, tv0)
        out = np.full((len(clocks[i]), len(X), 2), np.nan)
        for f in range(len(clocks[i])):
            Rf, tf = Ri @ Rs[f], Ri @ ts[f] + Ti
            uv = cv2.projectPoints(X, cv2.Rodrigues(Rf)[0], tf, K, dist)[0].reshape(-1, 2)
            Xc = X @ Rf.T + tf
            facing = np.einsum("nj,nj->n", normals @ Rf.T, Xc) < 0
            inside = (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & \
                (uv[:, 1] < cam.height) & (Xc[:, 2] > 0)
            seen = facing & inside
            out[f, seen] = uv[seen] + rng.normal(0.0, noise_px, (int(seen.sum()), 2))
        views.append(out)
    return RigScene(rig=rig, targets=X, image_points=tuple(views), R=R, t=t, times=times,
                    sixdof=motion.sixdof(times), clocks=clocks, offsets=tuple(shift),
                    motion=motion, rest=(rv0, tv0))
