"""A simulated recording: motion, poses, ground truth, and the video with its files.

:func:`simulate` computes everything but the pixels (fast); :meth:`Simulation.render` draws
one frame and :meth:`Simulation.write` renders the whole video into a folder:

============================  =================================================================
``video.avi``                 MJPG video (``cv2.VideoWriter_fourcc(*"MJPG")``); a ``.mp4`` or
                              ``.mkv`` name is written with PyAV (MJPEG) with each frame's true
                              time as its presentation time stamp (variable frame rate)
``camera.json``               the camera (:meth:`Camera.save`)
``targets.csv``               ``id,X,Y,Z`` of the targets (circle centres) and other truth points
``seeds.csv``                 ``id,x,y``: "clicks" on the targets in frame 0, a few px off
``truth.csv``                 the motion table of docs/conventions.md: pose and 6DOF per frame
``true_observations.csv``     ``frame,id,x,y,time,bias_x,bias_y`` for visible targets only
``hidden.csv``                ``frame,id,reason`` for every target-frame that is not visible
``scene.json``                fps, reference point, rest pose, motion, render options, occluders
============================  =================================================================

Time: frame ``k`` is at ``time[k]`` -- ``k / fps`` unless ``jitter`` / ``drop_rate`` make the
rate variable (frames dropped from the nominal grid keep no index; ``scene.json`` lists them).
With a rolling shutter (``options.readout``) ``time[k]`` is the top row's time and the truth
``x, y`` of a point is its projection at its own row's time ``time[k] + readout * y / height``
(a negative readout reads the rows bottom to top, ``time[k]`` the bottom row's:
:func:`jaxresect._rows.row_delay`)
(``truth.csv``'s pose is the pose at ``time[k]``).

Truth conventions: ``x, y`` are the projection of the 3D circle centre at mid-exposure (not the
area centroid; ``bias = centroid - centre``, see :mod:`.geometry`).  ``truth.csv``'s 6DOF are
the motion about the scene's reference point relative to the rest pose (``rvec``/``tvec`` in
``scene.json``), angles in degrees; ``status`` is 0 and the sigmas 0 (the truth is exact).
"""

from __future__ import annotations

import dataclasses
import fractions
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import jax.numpy as jnp
import numpy as np

from .._rows import row_delay
from .._runtime import compile as _compile
from .._runtime.progress import Progress
from ..io import (
    write_hidden,
    write_observations,
    write_scene,
    write_seeds,
    write_table,
    write_targets,
)
from ..io.fs import atomic_write, prepare_output_dir
from ..io.targets import TargetCircles
from ..rotations import so3_exp
from .geometry import SceneGeometry, Visibility, rotation
from .motion import DOF_NAMES, RegularWaves, sixdof_to_pose
from .occlusion import Occluder, occluded_by, plan_occlusions
from .render import Renderer, RenderOptions
from .scene import Scene, default_scene

__all__ = ["Simulation", "simulate", "drift_out_of_view"]


@dataclass(eq=False)
class Simulation:
    """A simulated recording (see the module docstring for the files it writes).

    Attributes
    ----------
    scene, motion, options : what was simulated.
    fps : frames per second.
    seed : the seed of everything random (occluders, seeds' click errors, sensor noise).
    time : ``(F,)`` seconds, frame ``k`` at ``k / fps`` (mid-exposure).
    sixdof : ``(F, 6)`` motion about ``scene.reference_point`` (metres, radians).
    rvec, tvec : ``(F, 3)`` the camera's object -> camera pose at mid-exposure.
    sub_rvec, sub_tvec : ``(F, S, 3)`` poses at the ``S`` sub-frames of each exposure.
    ids : target ids then truth-point ids (columns of ``xy``).
    xy : ``(F, n, 2)`` true projected centres, NaN where not visible.
    bias : ``(F, n, 2)`` area centroid minus projected centre (0 for points), NaN where hidden.
    visibility : ``(F, n)`` :class:`~.geometry.Visibility` codes.
    radius_px : ``(F, n)`` largest semi-axis of each projected target (0 for points).
    occluders : the passing objects.
    seed_ids, seed_xy : the first-frame clicks.
    jitter : standard deviation of the frame times about the nominal grid, seconds.
    dropped : indices on the nominal grid ``k / fps`` of the frames dropped.
    """

    scene: Scene
    motion: object
    options: RenderOptions
    fps: float
    seed: int
    time: np.ndarray
    sixdof: np.ndarray
    rvec: np.ndarray
    tvec: np.ndarray
    sub_rvec: np.ndarray
    sub_tvec: np.ndarray
    ids: list
    xy: np.ndarray
    bias: np.ndarray
    visibility: np.ndarray
    radius_px: np.ndarray
    occluders: list
    seed_ids: list
    seed_xy: np.ndarray
    jitter: float = 0.0
    dropped: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    _renderer: Renderer | None = field(default=None, repr=False)

    @property
    def n_frames(self) -> int:
        return int(self.time.shape[0])

    @property
    def visible(self) -> np.ndarray:
        """``(F, n)`` bool."""
        return self.visibility == Visibility.VISIBLE

    @property
    def renderer(self) -> Renderer:
        if self._renderer is None:
            self._renderer = Renderer(self.scene, self.options)
        return self._renderer

    def poses_at(self, t) -> tuple[np.ndarray, np.ndarray]:
        """The camera's object -> camera pose ``(rvec, tvec)``, each ``(..., 3)``, at times
        ``t`` (seconds, any shape)."""
        t = np.asarray(t, float)
        six = np.asarray(self.motion.sixdof(t.ravel()), float).reshape(t.shape + (6,))
        return sixdof_to_pose(six, self.scene.rvec, self.scene.tvec, self.scene.reference_point)

    def _sub_offsets(self) -> np.ndarray:
        S = self.sub_rvec.shape[1]
        return ((np.arange(S) - (S - 1) / 2) / max(S - 1, 1) * self.options.exposure / self.fps
                if S > 1 else np.zeros(1))

    def render(self, k: int) -> np.ndarray:
        """Frame ``k`` as uint8 BGR ``(h, w, 3)``, before compression."""
        if not 0 <= k < self.n_frames:
            raise ValueError(f"argument 'k': frame {k} is outside 0..{self.n_frames - 1}")
        poses = list(zip(self.sub_rvec[k], self.sub_tvec[k]))
        ladder = None
        ro = float(self.options.readout)
        if ro:  # rolling shutter: targets at a ladder of row times, the rest mid-frame
            h = self.scene.camera.height
            rows = np.unique(np.r_[np.arange(0, h, int(self.options.rs_rows)), h - 1])
            offs = self._sub_offsets()
            rv, tv = self.poses_at(self.time[k] + row_delay(rows[:, None], h, ro)
                                   + offs[None, :])
            ladder = (rows, [list(zip(rv[i], tv[i])) for i in range(len(rows))])
            rv, tv = self.poses_at(self.time[k] + abs(ro) * 0.5 + offs)
            poses = list(zip(rv, tv))
        return self.renderer.render(k, float(self.time[k]), poses, self.occluders,
                                    noise_seed=self.seed, ladder=ladder, interval=1 / self.fps)

    def frames(self) -> Iterator[np.ndarray]:
        """All frames in order (uncompressed)."""
        for k in range(self.n_frames):
            yield self.render(k)

    # ------------------------------------------------------------------ files
    def truth_table(self) -> dict[str, np.ndarray]:
        """The columns of ``truth.csv`` (docs/conventions.md's motion table)."""
        F = self.n_frames
        cols: dict[str, np.ndarray] = {
            "frame": np.arange(F), "time": self.time, "status": np.zeros(F, int),
            "rms_px": np.full(F, np.nan),
        }
        for i, a in enumerate("xyz"):
            cols[f"rvec_{a}"] = self.rvec[:, i]
        for i, a in enumerate("xyz"):
            cols[f"tvec_{a}"] = self.tvec[:, i]
        for i, name in enumerate(DOF_NAMES):
            cols[name] = self.sixdof[:, i] if i < 3 else np.rad2deg(self.sixdof[:, i])
        for name in DOF_NAMES:
            cols[f"sigma_{name}"] = np.zeros(F)
        cols["n_points"] = self.visible.sum(1)
        return cols

    def target_circles(self):
        """The circles of :attr:`ids` (:class:`~jaxresect.io.targets.TargetCircles`): the
        targets' normals and radii, NaN for the truth points."""
        m = len(self.ids) - len(self.scene.target_ids)
        sc = self.scene
        return TargetCircles(
            normals=np.concatenate([np.asarray(sc.normals, float).reshape(-1, 3),
                                    np.full((m, 3), np.nan)]),
            radii=np.concatenate([np.asarray(sc.radius, float).ravel(), np.full(m, np.nan)]))

    def write(self, out_dir: str | os.PathLike, *, force: bool = False,
              progress: Progress | None = None, video_name: str = "video.avi",
              circles: bool = False) -> dict[str, Path]:
        """Render the video and write every file into ``out_dir`` (see the module docstring).

        Refuses an existing non-empty ``out_dir`` unless ``force``.  Every file is written
        atomically.  Returns the paths by name.  ``circles``: ``targets.csv`` also carries the
        targets' circles (``nX,nY,nZ,radius``; empty for the truth points), so that
        ``resect`` and ``run`` correct their eccentricity.
        """
        out = prepare_output_dir(out_dir, force)
        cam = self.scene.camera
        paths = {"video": out / video_name}
        w, h = cam.width, cam.height
        q = int(self.options.jpeg_quality)

        def write_pts_video(tmp: Path):
            write_video_pts(tmp, (self.render(k) for k in range(self.n_frames)), self.time,
                            self.fps, q,
                            progress=(lambda k: progress("render", k, self.n_frames))
                            if progress else None)

        def write_video(tmp: Path):
            vw = cv2.VideoWriter(str(tmp), cv2.CAP_OPENCV_MJPEG, cv2.VideoWriter_fourcc(*"MJPG"),
                                 float(self.fps), (w, h))
            if not vw.isOpened():
                raise ValueError(f"{paths['video']}: OpenCV cannot write an MJPG video here")
            vw.set(cv2.VIDEOWRITER_PROP_QUALITY, q)
            try:
                for k in range(self.n_frames):
                    vw.write(self.render(k))
                    if progress:
                        progress("render", k + 1, self.n_frames)
            finally:
                vw.release()

        pts = Path(video_name).suffix.lower() in (".mp4", ".mkv", ".mov")
        atomic_write(paths["video"], write_pts_video if pts else write_video)
        paths["camera"] = cam.save(out / "camera.json")
        paths["targets"] = write_targets(out / "targets.csv", self.ids, self.scene.all_points,
                                         circles=self.target_circles() if circles else None)
        paths["seeds"] = write_seeds(out / "seeds.csv", self.seed_ids, self.seed_xy)
        paths["truth"] = write_table(out / "truth.csv", self.truth_table())
        paths["true_observations"] = write_observations(
            out / "true_observations.csv", np.arange(self.n_frames), self.ids, self.xy,
            time=self.time, extra={"bias_x": self.bias[..., 0], "bias_y": self.bias[..., 1]})
        frames, cols = np.nonzero(self.visibility != Visibility.VISIBLE)
        paths["hidden"] = write_hidden(
            out / "hidden.csv", frames, [self.ids[j] for j in cols],
            [Visibility(self.visibility[k, j]).name.lower() for k, j in zip(frames, cols)])
        paths["scene"] = write_scene(out / "scene.json", self.metadata())
        if progress:
            progress("files", 1, 1)
        return paths

    def metadata(self) -> dict:
        """What ``scene.json`` holds."""
        m = self.motion
        motion = {"kind": type(m).__name__}
        motion.update({k: (list(v) if isinstance(v, tuple) else v)
                       for k, v in dataclasses.asdict(m).items() if not k.startswith("_")})
        return {
            "fps": float(self.fps), "n_frames": self.n_frames, "seed": int(self.seed),
            "image_size": [self.scene.camera.width, self.scene.camera.height],
            "reference_point": [float(v) for v in self.scene.reference_point],
            "rest_pose": {"rvec": [float(v) for v in self.scene.rvec],
                          "tvec": [float(v) for v in self.scene.tvec]},
            "truth": {"xy": "projection of the 3D circle centre at mid-exposure",
                      "bias": "area centroid of the projected outline minus xy",
                      "sixdof": "about reference_point, relative to rest_pose, degrees"},
            "polarity": self.scene.polarity,
            "target_radius_m": [float(v) for v in self.scene.radius],
            "motion": motion,
            "render": dataclasses.asdict(self.options),
            "occluders": [dataclasses.asdict(o) for o in self.occluders],
            "timing": {"jitter_s": float(self.jitter),
                       "dropped_nominal_frames": [int(i) for i in self.dropped],
                       "readout_s": float(self.options.readout),
                       "time": "top row (row 0) at mid-exposure"},
        }


def drift_out_of_view(scene: Scene, seconds: float, fraction: float = 0.6) -> np.ndarray:
    """A steady drift ``(6,)`` (m/s; no rotation) that moves the structure sideways across the
    image by ``fraction`` of its width in ``seconds`` -- so that targets leave the image.

    The direction is the camera's x axis (image right) projected on the structure's horizontal
    plane; the distance is measured at the structure origin's depth.
    """
    if not seconds > 0:
        raise ValueError(f"argument 'seconds': must be positive, got {seconds}")
    R = rotation(scene.rvec)
    right = R[0].copy()  # camera x axis in structure axes
    right[2] = 0.0
    right /= np.linalg.norm(right)
    depth = float(np.asarray(scene.tvec, float)[2])
    width_m = scene.camera.width / float(scene.camera.fx) * depth
    v = -right * fraction * width_m / seconds  # move left in the image
    return np.r_[v, 0.0, 0.0, 0.0]


def simulate(scene: Scene | None = None, motion=None, *, seconds: float = 5.0, fps: float = 30.0,
             options: RenderOptions = RenderOptions(), seed: int = 0, seed_error: float = 3.0,
             progress: Progress | None = None, jitter: float = 0.0,
             drop_rate: float = 0.0) -> Simulation:
    """Simulate a recording: motion, poses, ground truth and occluders (no pixels yet).

    Parameters
    ----------
    scene : the scene (default :func:`~.scene.default_scene`).
    motion : :class:`~.motion.RegularWaves` (default) or :class:`~.motion.JonswapWaves`, or any
        object with ``sixdof(t) -> (F, 6)`` (metres, radians, about the scene's reference point).
    seconds, fps : duration and frame rate; ``round(seconds * fps)`` frames.
    options : how frames are rendered and degraded.
    seed : seed of the occluder schedule, the seeds' click errors and the sensor noise.
    seed_error : the clicks on circular targets in ``seeds.csv`` are off by up to this many
        pixels (truth points -- natural features, corners -- are seeded exactly).
    progress : optional ``progress(stage, done, total)`` callback.
    jitter : variable frame rate: each frame's time is ``k / fps`` plus a Gaussian of this
        standard deviation (seconds, clipped to 0.3 frame intervals; frame 0 stays at 0).
    drop_rate : fraction of the nominal frames dropped (never the first or the last).
    """
    scene = default_scene() if scene is None else scene
    motion = RegularWaves() if motion is None else motion
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"argument 'fps': must be positive, got {fps!r}")
    n_frames = int(round(seconds * fps))
    if n_frames < 1:
        raise ValueError(f"argument 'seconds': {seconds} s at {fps} fps gives no frame")
    if not (np.isfinite(jitter) and jitter >= 0) or not 0 <= drop_rate < 0.5:
        raise ValueError(f"arguments 'jitter' (s, >= 0) and 'drop_rate' (0..0.5): got {jitter!r}"
                         f", {drop_rate!r}")
    rng = np.random.default_rng([int(seed), 4242])
    time = np.arange(n_frames) / fps
    rng_t = np.random.default_rng([int(seed), 5151])  # its own stream: the rest is unchanged
    dropped = np.zeros(0, int)
    if jitter > 0:
        jit = np.clip(rng_t.normal(0.0, jitter, n_frames), -0.3 / fps, 0.3 / fps)
        jit[0] = 0.0
        time = time + jit
    if drop_rate > 0 and n_frames > 2:
        n_drop = int(round(drop_rate * n_frames))
        dropped = np.sort(rng_t.choice(np.arange(1, n_frames - 1), n_drop, replace=False))
        time = np.delete(time, dropped)
        n_frames = time.size
    S = options.n_sub
    offs = (np.arange(S) - (S - 1) / 2) / max(S - 1, 1) * options.exposure / fps if S > 1 \
        else np.zeros(1)
    t_all = time[:, None] + offs[None, :]
    six_all = np.asarray(motion.sixdof(t_all.ravel()), float).reshape(n_frames, S, 6)
    rv_all, tv_all = sixdof_to_pose(six_all, scene.rvec, scene.tvec, scene.reference_point)
    mid = S // 2
    six = np.asarray(motion.sixdof(time), float)
    rvec, tvec = sixdof_to_pose(six, scene.rvec, scene.tvec, scene.reference_point)
    rv_all[:, mid], tv_all[:, mid] = rvec, tvec

    geo = SceneGeometry(scene)
    size = (scene.camera.width, scene.camera.height)
    n_t, n_p = len(scene.target_ids), len(scene.point_ids)
    n = n_t + n_p
    xy = np.full((n_frames, n, 2), np.nan)
    bias = np.zeros((n_frames, n, 2))
    vis = np.zeros((n_frames, n), int)
    rad = np.zeros((n_frames, n))
    outlines = np.zeros((n_frames, S, n_t, geo.n_outline, 2))
    for k in range(n_frames):
        projs = [geo.project_targets(rv_all[k, s], tv_all[k, s]) for s in range(S)]
        p = projs[mid]
        for s in range(S):
            outlines[k, s] = projs[s]["outline"]
        union = {**p, "outline": np.concatenate([q["outline"] for q in projs], 1)}
        vis[k, :n_t] = geo.target_visibility(union, rvec[k], tvec[k], size)
        xy[k, :n_t] = p["centre"]
        bias[k, :n_t] = p["centroid"] - p["centre"]
        rad[k, :n_t] = p["radius_px"]
        uv, code = geo.point_visibility(rvec[k], tvec[k], size)
        xy[k, n_t:], vis[k, n_t:] = uv, code
        if progress and (k % 10 == 9 or k == n_frames - 1):
            progress("geometry", k + 1, n_frames)
    ids = list(scene.all_ids)
    masked = np.where((vis == Visibility.VISIBLE)[..., None], xy, np.nan)
    occluders: list[Occluder] = plan_occlusions(masked[:, :n_t], rad[:, :n_t], ids[:n_t],
                                                options.occlusion_rate,
                                                int(options.occlusion_frames), rng, size)
    if occluders:
        for k in range(n_frames):
            subs = k + offs * fps if S > 1 else np.array([float(k)])
            for s, f in enumerate(subs):
                hit = occluded_by(occluders, f, outlines[k, s], margin=1.0)
                vis[k, :n_t] = np.where(hit & (vis[k, :n_t] == 0), Visibility.OCCLUDER,
                                        vis[k, :n_t])
                if n_p:
                    hp = occluded_by(occluders, f, xy[k, n_t:, None, :], margin=6.0)
                    vis[k, n_t:] = np.where(hp & (vis[k, n_t:] == 0), Visibility.OCCLUDER,
                                            vis[k, n_t:])
    if options.readout:
        xy = _rolling_shutter_xy(scene, motion, time, xy, float(options.readout))
    visible = vis == Visibility.VISIBLE
    xy_out = np.where(visible[..., None], xy, np.nan)
    bias_out = np.where(visible[..., None], bias, np.nan)
    j0 = np.flatnonzero(visible[0])
    ang = rng.uniform(0, 2 * np.pi, len(j0))
    mag = seed_error * np.sqrt(rng.uniform(0, 1, len(j0)))
    mag[j0 >= n_t] = 0.0  # a natural feature *is* where it was clicked: exact seeds for points
    seed_xy = xy[0, j0] + np.c_[np.cos(ang), np.sin(ang)] * mag[:, None]
    return Simulation(scene=scene, motion=motion, options=options, fps=float(fps), seed=int(seed),
                      time=time, sixdof=six, rvec=rvec, tvec=tvec, sub_rvec=rv_all,
                      sub_tvec=tv_all, ids=ids, xy=xy_out, bias=bias_out, visibility=vis,
                      radius_px=rad, occluders=occluders, seed_ids=[ids[j] for j in j0],
                      seed_xy=seed_xy, jitter=float(jitter), dropped=dropped)


def _rolling_shutter_xy(scene: Scene, motion, time: np.ndarray, xy: np.ndarray,
                        readout: float, iterations: int = 4) -> np.ndarray:
    """Each point's projection at its own row's time ``time + readout * y / height`` (a fixed
    point in ``y``; the row moves by well under a pixel per iteration)."""
    cam = scene.camera
    h = cam.height
    X = np.asarray(scene.all_points, float)  # (n, 3): target centres then truth points
    out = xy.copy()
    ok = np.isfinite(xy[..., 1])
    y = np.where(ok, xy[..., 1], 0.0)
    for _ in range(iterations):
        t = time[:, None] + row_delay(y, h, readout)
        six = np.asarray(motion.sixdof(t.ravel()), float).reshape(t.shape + (6,))
        rv, tv = sixdof_to_pose(six, scene.rvec, scene.tvec, scene.reference_point)
        uv = np.asarray(_project_posed(cam, rv.reshape(-1, 3), tv.reshape(-1, 3),
                                       np.broadcast_to(X, rv.shape).reshape(-1, 3)))
        uv = uv.reshape(rv.shape[:-1] + (2,))
        y = np.where(ok, uv[..., 1], 0.0)
    out[ok] = uv[ok]
    return out


@_compile.jit
def _project_posed(camera, rvec, tvec, X):
    """Pixels of points ``X (m, 3)`` each with its own pose ``(rvec, tvec) (m, 3)``."""
    Xc = jnp.einsum("mij,mj->mi", so3_exp(rvec), X) + tvec
    return camera.project_camera(Xc)


def write_video_pts(path, frames, times, fps: float, quality: int = 90, progress=None) -> None:
    """Write BGR frames as MJPEG in an MP4 / MKV container with presentation time stamps
    ``times`` (seconds; MP4 ticks of 1/90000 s, MKV of 1 ms), using PyAV."""
    try:
        import av
    except ImportError:
        raise ValueError(f"{path}: PyAV is needed to write time stamps (pip install av)") \
            from None
    times = np.asarray(times, float)
    mkv = Path(path).suffix.lower() == ".mkv"
    tb = fractions.Fraction(1, 1000) if mkv else fractions.Fraction(1, 90000)
    pts = np.round((times - times[0]) / float(tb)).astype(np.int64)
    if np.any(np.diff(pts) <= 0):
        raise ValueError(f"{path}: frame times must increase by at least one tick ({tb} s)")
    container = av.open(str(path), "w", format="matroska" if mkv else "mp4")
    try:
        stream = None
        for k, img in enumerate(frames):
            if stream is None:
                rate = fractions.Fraction(fps).limit_denominator(1001)
                stream = container.add_stream("mjpeg", rate=rate)
                stream.width, stream.height = img.shape[1], img.shape[0]
                stream.pix_fmt = "yuvj420p"
                stream.time_base = tb
                stream.codec_context.time_base = tb
                # MJPEG qscale (1 best .. 31): 90 -> 2, about OpenCV's MJPG writer at 90
                qs = int(np.clip(round(2 + (90 - int(quality)) * 0.3), 1, 31))
                stream.codec_context.qmin = stream.codec_context.qmax = qs
            fr = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="bgr24")
            fr.pts, fr.time_base = int(pts[k]), tb
            for packet in stream.encode(fr):
                container.mux(packet)
            if progress:
                progress(k + 1)
        if stream is not None:
            for packet in stream.encode():
                container.mux(packet)
    finally:
        container.close()

