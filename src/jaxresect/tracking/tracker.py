"""Tracking targets through a video: :func:`track` and its result.

Per frame, for targets started from seeds (a person's first-frame clicks):

1. **predict** every target (constant velocity, :mod:`.prediction`);
2. **measure** it near the prediction -- circular targets by :func:`.circles.measure_circle`,
   natural features by LK + ECC (:mod:`.features`); a measurement that fails a check is dropped
   for that frame (no row, never a wrong place);
3. with a camera and the targets' 3D coordinates: **solve the pose** from the measured targets
   (:func:`.pose.robust_pose`), reject gross outliers by their residual, and **re-acquire**
   every target that is not measured (lost, or never seeded) by looking for it where the pose
   projects it;
4. update each target's appearance and the predictor.

Coded patterns (``chessboard:``, ``aruco:``, ``charuco:``) are detected anew in every frame
(:mod:`.patterns`; chessboards numbered physically and board corners cross-checked, see
:mod:`.chessboard`); with a camera and targets their outliers are rejected the same way.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .._runtime.progress import Progress
from ..io import read_seeds, read_targets, write_observations
from .circles import CircleModel, Drop, detect_circle, measure_circle, relocate_circle
from .features import find_by_template, lk_track, make_template, refine_ecc
from .overlay import Overlay
from .patterns import CharucoDetector, ChessboardDetector, parse_pattern
from .pose import Pose, project_points, robust_pose
from .prediction import ConstantVelocity
from .video import FrameSource, open_frames

if TYPE_CHECKING:
    from ..camera import Camera

__all__ = ["TrackOptions", "TrackResult", "track"]


@dataclass(frozen=True)
class TrackOptions:
    """How targets are found and followed.

    Attributes
    ----------
    kind : ``"circle"`` (circular targets) or ``"natural"`` (textured patches) for seeded
        targets.
    polarity : circular targets: ``"light"`` (light disc on dark), ``"dark"`` or ``"auto"``.
    search : pixels; how far a target may be from its constant-velocity prediction (grows
        while it is lost, up to 3x).
    seed_radius : pixels; how far from a seed (click) its target may be.
    max_radius : pixels; the largest target radius looked for at a seed.
    max_residual : pixels; with a camera and targets, observations further than this from the
        pose's projection are rejected as gross outliers, and re-acquired targets must land
        within it.
    min_quality : rows with a lower quality (0..1) are dropped.
    reacquire : look for lost targets again (at the prediction, or through the pose).
    update_rate : how fast a target's reference appearance follows its measurements.
    relearn : frames a circular target must look the same (but unlike its reference, with
        nothing intruding, where it is predicted) before that look becomes its reference --
        a target turning away or blurring quickly is then kept.
    fb_max : natural features: largest forward-backward LK error, pixels.
    min_correlation : natural features: smallest ECC correlation with the first-frame patch.
    template_half : natural features: half size of the template patch, pixels.
    prefetch : decode frames in a background thread.
    """

    kind: str = "circle"
    polarity: str = "auto"
    search: float = 6.0
    seed_radius: float = 8.0
    max_radius: float = 40.0
    max_residual: float = 2.0
    min_quality: float = 0.0
    reacquire: bool = True
    update_rate: float = 0.3
    relearn: int = 3
    fb_max: float = 1.0
    min_correlation: float = 0.85
    template_half: int = 10
    prefetch: bool = True

    def __post_init__(self):
        if self.kind not in ("circle", "natural"):
            raise ValueError(f"argument 'kind': expected 'circle' or 'natural', got {self.kind!r}")
        if self.polarity not in ("auto", "light", "dark"):
            raise ValueError(f"argument 'polarity': expected 'auto', 'light' or 'dark', "
                             f"got {self.polarity!r}")
        for name in ("search", "seed_radius", "max_radius", "max_residual", "fb_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"argument {name!r}: must be a positive number, got {v!r}")
        if not 0 <= self.min_quality <= 1:
            raise ValueError(f"argument 'min_quality': must be in [0, 1], got {self.min_quality}")


@dataclass
class TrackResult:
    """Observations of every target in every frame of the range.

    Attributes
    ----------
    frames : ``(F,)`` frame indices (0-based in the video).
    time : ``(F,)`` seconds, or ``None`` without a frame rate.
    ids : target ids (columns).
    xy : ``(F, n, 2)`` pixels; NaN where a target has no observation.
    quality : ``(F, n)`` in [0, 1]; how well the measurement agreed with the target's recent
        appearance (1: perfectly; circles), or the ECC correlation (natural features), or 1
        (patterns); NaN where dropped.
    reason : ``(F, n)`` :class:`.circles.Drop` codes (0 where observed).
    rvec, tvec : ``(F, 3)`` pose from the tracked targets (with a camera), else NaN.
    source : what was read; fps : its frame rate (``None`` if unknown).
    overlay : the overlay written, if any.
    stats : ``{"frames", "rows", "drops": {reason: count}}`` for reports; for a chessboard
        also ``"repaired"`` (corners taken from ``cornerSubPix`` instead of the detector), and
        ``"warnings"`` (e.g. a symmetric board's relative ids) when there are any.
    """

    frames: np.ndarray
    time: np.ndarray | None
    ids: list
    xy: np.ndarray
    quality: np.ndarray
    reason: np.ndarray
    rvec: np.ndarray
    tvec: np.ndarray
    source: str = ""
    fps: float | None = None
    overlay: Path | None = None
    stats: dict = field(default_factory=dict)

    @property
    def observed(self) -> np.ndarray:
        """``(F, n)`` bool."""
        return np.isfinite(self.xy).all(-1)

    def write(self, path: str | os.PathLike) -> Path:
        """The observations file of docs/conventions.md (``frame,id,x,y[,time],quality``),
        atomically."""
        return write_observations(path, self.frames, self.ids, self.xy, time=self.time,
                                  extra={"quality": self.quality})

    def summary(self) -> list[tuple[str, int, int]]:
        """``(id, frames observed, frames)`` per target."""
        obs = self.observed
        return [(tid, int(obs[:, j].sum()), int(obs.shape[0])) for j, tid in enumerate(self.ids)]


# ---------------------------------------------------------------------------- inputs
def _load_camera(camera) -> Camera | None:
    if camera is None:
        return None
    from ..camera import Camera  # JAX: loaded only when the pose is used

    if isinstance(camera, Camera):
        return camera
    return Camera.load(camera)


def _load_targets(targets):
    if targets is None:
        return None, None
    if isinstance(targets, (str, os.PathLike)):
        ids, X = read_targets(targets)
        return list(ids), np.asarray(X, float)
    ids, X = targets
    X = np.asarray(X, float).reshape(-1, 3)
    if len(ids) != X.shape[0]:
        raise ValueError(f"argument 'targets': {len(ids)} ids for {X.shape[0]} points")
    return [str(i) for i in ids], X


def _load_seeds(seeds, target_ids, targets_path):
    if isinstance(seeds, (str, os.PathLike)):
        ids, xy = read_seeds(seeds, target_ids, targets_path)
        return list(ids), np.asarray(xy, float), str(seeds)
    ids, xy = seeds
    xy = np.asarray(xy, float).reshape(-1, 2)
    if len(ids) != xy.shape[0]:
        raise ValueError(f"argument 'seeds': {len(ids)} ids for {xy.shape[0]} points")
    if len(set(ids)) != len(ids):
        raise ValueError("argument 'seeds': duplicate target ids")
    if target_ids is not None:
        for i in ids:
            if i not in target_ids:
                raise ValueError(f"argument 'seeds': target {i!r} is not in the targets")
    return [str(i) for i in ids], xy, "seeds"


def _gray(frame):
    return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame


# ---------------------------------------------------------------------------- the run
class _Run:
    """State of one tracking run (seeded targets)."""

    def __init__(self, ids, kinds, opts: TrackOptions, camera, X):
        self.ids, self.kinds, self.opts = ids, kinds, opts
        n = len(ids)
        self.camera, self.X = camera, X  # X: (n, 3) with NaN where unknown
        self.models: list[CircleModel | None] = [None] * n
        self.templates = [None] * n
        self.pred = ConstantVelocity(n, opts.search)
        self.pose: Pose | None = None
        self.prev_gray = None
        self.pending: list = [None] * n  # (appearance, frames) of a consistent new look
        self.sign = 1.0 if opts.polarity != "dark" else -1.0

    def measure(self, frame, gray, j, x, y, radius, lost=False, exclude=None):
        """Measure target ``j`` near ``(x, y)``: ``(ok, x, y, quality, reason, model)``.

        ``lost``: the target was not measured last frame, so the prediction is rough and a
        blob search (:func:`.circles.relocate_circle`) replaces the local refinement, skipping
        blobs at ``exclude`` (other targets' positions in this frame).
        """
        if self.kinds[j] == "circle":
            m = self.models[j]
            res = relocate_circle(frame, x, y, m, radius, exclude) if lost else \
                measure_circle(frame, x, y, m, radius)
            if res.reason == Drop.APPEARANCE and res.model is not None:
                # the same new look in consecutive frames becomes the reference
                prev = self.pending[j]
                count = prev[1] + 1 if prev is not None and prev[0].agrees(res.model) else 1
                self.pending[j] = (res.model, count)
                if count >= self.opts.relearn:
                    self.models[j] = res.model
                    self.pending[j] = None
                    return True, res.x, res.y, 0.0, Drop.OK, None
            else:
                self.pending[j] = None
            return res.ok, res.x, res.y, res.quality, res.reason, res.model
        tpl = self.templates[j]
        mx, my, score = find_by_template(gray, tpl, x, y, radius)
        if score < self.opts.min_correlation - 0.15:
            return False, x, y, 0.0, Drop.TRACKING, None
        nx, ny, cc, A = refine_ecc(gray, tpl, mx, my)
        if cc < self.opts.min_correlation or math.hypot(nx - mx, ny - my) > 3:
            return False, x, y, 0.0, Drop.TRACKING, None
        return True, nx, ny, cc, Drop.OK, A

    def accept(self, j, model):
        if self.kinds[j] == "circle":
            if model is not None:
                self.models[j] = self.models[j].blend(model, self.opts.update_rate)
        elif model is not None:
            self.templates[j].A = model


def track(source, *, seeds=None, pattern: str | None = None, camera=None, targets=None,
          options: TrackOptions = TrackOptions(), overlay: str | os.PathLike | None = None,
          progress: Progress | None = None) -> TrackResult:
    """Track targets through a video (or image sequence, or frames in memory).

    >>> track("video.avi", seeds="seeds.csv", options=TrackOptions(search=4.0))
    >>> track(open_frames("video.avi", start=100, stop=400, fps=25.0), seeds="seeds.csv")

    Parameters
    ----------
    source : video path, image folder or glob, a sequence of frames (all of them, at the
        file's frame rate), or a :class:`.video.FrameSource` -- :func:`.video.open_frames` with
        ``start``, ``stop`` (0-based, ``stop`` exclusive), ``fps`` or ``times`` for a frame
        range or another frame rate (its own ``prefetch`` then, not ``options.prefetch``).
    seeds : the first-frame clicks: a seeds file ``id,x,y`` or ``(ids, xy (k, 2))``.
    pattern : instead of seeds, a coded pattern: ``"chessboard:9x6"``, ``"aruco:DICT_4X4_50"``,
        ``"charuco:DICT_4X4_50:5x7"`` (see :mod:`.patterns`).
    camera : a :class:`~jaxresect.camera.Camera` or camera file; with ``targets`` it enables
        pose-aided re-acquisition and outlier rejection.
    targets : a targets file ``id,X,Y,Z`` or ``(ids, XYZ (n, 3))``.
    options : :class:`TrackOptions`.
    overlay : optional path of an annotated video (``.avi``/``.mp4``) or contact sheet
        (``.png``/``.jpg``).
    progress : optional ``progress(stage, done, total)`` callback.

    Returns
    -------
    :class:`TrackResult`.  Raises ``ValueError`` (one line) for bad inputs: a missing or
    unreadable video, a seed outside the image or with no target near it, camera and targets
    not given together, an empty result.
    """
    if (seeds is None) == (pattern is None):
        raise ValueError("give exactly one of --seeds (first-frame clicks) or --pattern "
                         "(chessboard:COLSxROWS, aruco:DICT, charuco:DICT:COLSxROWS)")
    if (camera is None) != (targets is None):
        raise ValueError("--camera and --targets go together (pose-aided re-acquisition needs "
                         "both)")
    cam = _load_camera(camera)
    t_ids, t_X = _load_targets(targets)
    detector = parse_pattern(pattern) if pattern is not None else None
    src = open_frames(source, prefetch=options.prefetch)
    if cam is not None and cam.image_size is not None and tuple(cam.image_size) != src.size:
        raise ValueError(f"{src.path}: frames are {src.size[0]}x{src.size[1]} but the camera is "
                         f"{cam.width}x{cam.height}")
    ov = Overlay(overlay, src.size, src.fps, src.count, src.start) if overlay else None
    try:
        if detector is not None:
            result = _track_pattern(src, detector, cam, t_ids, t_X, options, ov, progress)
        else:
            s_ids, s_xy, s_name = _load_seeds(seeds, t_ids, targets)
            result = _track_seeds(src, s_ids, s_xy, s_name, cam, t_ids, t_X, options, ov,
                                  progress)
    except BaseException:
        if ov is not None:
            ov.abort()
        raise
    if ov is not None:
        result.overlay = ov.close()
    if not result.observed.any():
        raise ValueError(f"{src.path}: no target was tracked in any frame (empty result)")
    return result


def _finish(src: FrameSource, frames, ids, xy, q, reason, rv, tv) -> TrackResult:
    frames = np.asarray(frames, int)
    time = np.array([src.time(k) for k in frames]) if src.fps else None
    if not len(frames):
        raise ValueError(f"{src.path}: no frame in the requested range")
    xy = np.asarray(xy, float)
    reason = np.asarray(reason, np.int8)
    seen = np.isfinite(xy).all(-1)
    drops = {Drop(int(r)).name.lower(): int(np.sum(reason[~seen] == r))
             for r in np.unique(reason[~seen])}
    return TrackResult(frames=frames, time=time, ids=list(ids), xy=xy,
                       quality=np.asarray(q, float), reason=reason,
                       rvec=np.asarray(rv, float), tvec=np.asarray(tv, float),
                       source=src.path, fps=src.fps,
                       stats={"frames": int(len(frames)), "rows": int(seen.sum()),
                              "drops": drops})


def _track_seeds(src, s_ids, s_xy, s_name, cam, t_ids, t_X, opts, ov, progress):
    use_pose = cam is not None
    ids = list(s_ids)
    if use_pose:  # every known target is tracked: seeded ones, others once the pose finds them
        ids += [i for i in t_ids if i not in s_ids]
    n = len(ids)
    X = np.full((n, 3), np.nan)
    if use_pose:
        where = {t: k for k, t in enumerate(t_ids)}
        for j, tid in enumerate(ids):
            X[j] = t_X[where[tid]]
    kinds = [opts.kind] * n
    run = _Run(ids, kinds, opts, cam, X)
    active = np.zeros(n, bool)  # has a model / template
    frames, out_xy, out_q, out_r, out_rv, out_tv = [], [], [], [], [], []
    total = src.count
    w, h = src.size
    for k, frame in src:
        need_gray = opts.kind == "natural"
        gray = _gray(frame) if need_gray else None
        xy = np.full((n, 2), np.nan)
        q = np.full(n, np.nan)
        reason = np.full(n, Drop.NOT_FOUND, np.int8)
        ok = np.zeros(n, bool)
        predicted, radius = run.pred.predict()
        if not frames:  # first frame: start every seeded target
            for j, (tid, (sx, sy)) in enumerate(zip(s_ids, s_xy)):
                if not (-0.5 <= sx <= w - 0.5 and -0.5 <= sy <= h - 0.5):
                    raise ValueError(f"{s_name}: seed {tid!r} at ({sx:.1f}, {sy:.1f}) is outside "
                                     f"the {w}x{h} image of {src.path}")
                if opts.kind == "circle":
                    found = detect_circle(frame, sx, sy, polarity=opts.polarity,
                                          seed_radius=opts.seed_radius,
                                          max_radius=opts.max_radius)
                    if found is None:
                        raise ValueError(f"{s_name}: no circular target found within "
                                         f"{opts.seed_radius:g} px of seed {tid!r} at "
                                         f"({sx:.1f}, {sy:.1f}) in frame {k} of {src.path}")
                    x, y, model = found
                    run.models[j] = model
                else:
                    tpl = make_template(gray, sx, sy, opts.template_half)
                    if tpl is None:
                        raise ValueError(f"{s_name}: seed {tid!r} at ({sx:.1f}, {sy:.1f}) has no "
                                         f"texture to track, or is too close to the image edge")
                    run.templates[j] = tpl
                    x, y = sx, sy
                active[j] = True
                run.pred.seed(j, (x, y))
                xy[j], q[j], reason[j], ok[j] = (x, y), 1.0, Drop.OK, True
            signs = [m.sign for m in run.models if m is not None]
            if signs:
                run.sign = 1.0 if sum(signs) >= 0 else -1.0
        else:
            # natural features: LK from the previous frame for those tracked last frame
            lk = {}
            nat = [j for j in range(n) if active[j] and kinds[j] == "natural"
                   and run.pred.lost[j] == 0]
            if nat:
                p0 = run.pred.pos[nat]
                p1, fb = lk_track(run.prev_gray, gray, p0)
                lk = {j: (p1[i], fb[i]) for i, j in enumerate(nat)}
            # targets tracked last frame first, then lost ones (which must not take a blob that
            # another target already holds)
            rough = (run.pred.lost > 0) | ~run.pred.known  # prediction not from own velocity
            order = sorted(range(n), key=lambda j: rough[j])
            for j in order:
                if not active[j] or not np.all(np.isfinite(predicted[j])):
                    continue
                if run.pred.lost[j] > 0 and not opts.reacquire:
                    continue
                if kinds[j] == "natural" and j in lk:
                    (lx, ly), fb = lk[j]
                    if not fb <= opts.fb_max:
                        reason[j] = Drop.TRACKING
                        continue
                    nx, ny, cc, A = refine_ecc(gray, run.templates[j], lx, ly)
                    if cc < opts.min_correlation or math.hypot(nx - lx, ny - ly) > 2.0:
                        reason[j] = Drop.TRACKING
                        continue
                    res = (True, nx, ny, cc, Drop.OK, A)
                else:
                    lost = bool(rough[j])
                    res = run.measure(frame, gray, j, predicted[j, 0], predicted[j, 1], radius[j],
                                      lost=lost, exclude=xy[ok] if lost else None)
                good, x, y, qq, why, model = res
                reason[j] = why
                if good:
                    xy[j], q[j], ok[j] = (x, y), qq, True
                    run.accept(j, model)
        pose = None
        if use_pose:
            pose = _pose_step(run, frame, gray, xy, q, reason, ok, active, w, h)
        _unique(xy, ok, reason, run)
        run.pred.update(xy, ok)
        if opts.min_quality > 0:
            low = ok & (q < opts.min_quality)
            xy[low], q[low], reason[low] = np.nan, np.nan, Drop.APPEARANCE
        xy[~ok], q[~ok] = np.nan, np.nan
        frames.append(k)
        out_xy.append(xy)
        out_q.append(q)
        out_r.append(reason)
        out_rv.append(pose.rvec if pose is not None else np.full(3, np.nan))
        out_tv.append(pose.tvec if pose is not None else np.full(3, np.nan))
        if need_gray:
            run.prev_gray = gray
        if ov is not None and ov.wants(k):
            ov.add(k, frame, ids, xy, ok, predicted, src.time(k))
        if progress is not None and (len(frames) % 10 == 0):
            progress("track", len(frames), total)
    if progress is not None:
        progress("track", len(frames), total)
    return _finish(src, frames, ids, out_xy, out_q, out_r, out_rv, out_tv)


def _unique(xy, ok, reason, run: _Run):
    """Two targets never share a place: if two observations of a frame are closer than their
    targets' size, the one that was lost last frame (a re-acquisition) is dropped, or both
    when neither was."""
    idx = np.flatnonzero(ok)
    if idx.size < 2:
        return
    P = xy[idx]
    d = np.hypot(P[:, None, 0] - P[None, :, 0], P[:, None, 1] - P[None, :, 1])
    size = np.array([run.models[j].a if run.models[j] is not None else run.opts.template_half
                     for j in idx])
    clash = (d < size[:, None] + size[None, :] + 2.0) & ~np.eye(idx.size, dtype=bool)
    if not clash.any():
        return
    lost = run.pred.lost[idx] > 0
    for a, b in zip(*np.nonzero(np.triu(clash))):
        ja, jb = idx[a], idx[b]
        if lost[a] != lost[b]:
            drop = [ja] if lost[a] else [jb]
        else:
            drop = [ja, jb]
        for j in drop:
            ok[j], reason[j] = False, Drop.OUTLIER


def _pose_step(run: _Run, frame, gray, xy, q, reason, ok, active, w, h):
    """Outlier rejection and re-acquisition through the pose of the tracked targets."""
    opts, cam, X = run.opts, run.camera, run.X
    has3d = np.isfinite(X[:, 0])
    use = ok & has3d
    if use.sum() < 5:
        run.pose = None
        return None
    idx = np.flatnonzero(use)
    pose, keep = robust_pose(cam, X[idx], xy[idx], opts.max_residual, run.pose)
    if pose is None:
        run.pose = None
        return None
    for i in idx[~keep]:
        ok[i], reason[i] = False, Drop.OUTLIER
    run.pose = pose
    if not opts.reacquire:
        return pose
    miss = np.flatnonzero(~ok & has3d)
    if miss.size == 0:
        return pose
    proj = project_points(cam, X[miss], pose)
    for j, (px, py) in zip(miss, proj):
        if not (0 <= px <= w - 1 and 0 <= py <= h - 1):
            reason[j] = Drop.EDGE
            continue
        if not active[j]:  # never seeded: start it where the pose says it is
            if run.kinds[j] != "circle":
                continue
            polarity = "light" if run.sign > 0 else "dark"
            found = detect_circle(frame, px, py, polarity=polarity,
                                  seed_radius=opts.max_residual + 1.0, max_radius=opts.max_radius)
            if found is None:
                continue
            x, y, model = found
            if math.hypot(x - px, y - py) > opts.max_residual:
                continue
            run.models[j] = model
            active[j] = True
            xy[j], q[j], ok[j], reason[j] = (x, y), 1.0, True, Drop.OK
            run.pred.seed(j, (x, y))
            continue
        good, x, y, qq, why, model = run.measure(frame, gray, j, px, py, opts.max_residual + 1.0,
                                                 exclude=xy[ok])
        if good and math.hypot(x - px, y - py) <= opts.max_residual:
            xy[j], q[j], ok[j], reason[j] = (x, y), qq, True, Drop.OK
            run.accept(j, model)
        elif good:
            reason[j] = Drop.OUTLIER
        else:
            reason[j] = why
    return pose


def _track_pattern(src, detector, cam, t_ids, t_X, opts, ov, progress):
    use_pose = cam is not None
    where = {t: k for k, t in enumerate(t_ids)} if use_pose else {}
    fixed = list(getattr(detector, "ids", []) or [])
    col = {t: j for j, t in enumerate(fixed)}
    rows = []  # (k, {id: xy}, {id: drop reason})
    poses = []
    prev_pose = None
    total = src.count
    repaired = 0
    for k, frame in src:
        ids, xy = detector.detect(frame)
        why = dict(getattr(detector, "rejected", {}))
        repaired += int(getattr(detector, "repaired", 0))
        found = {}
        for tid, p in zip(ids, xy):
            if np.all(np.isfinite(p)):
                found[tid] = np.asarray(p, float)
                if tid not in col:
                    col[tid] = len(col)
        pose = None
        if use_pose:
            known = [t for t in found if t in where]
            if len(known) >= 5:
                P = np.array([t_X[where[t]] for t in known])
                x = np.array([found[t] for t in known])
                pose, keep = robust_pose(cam, P, x, opts.max_residual, prev_pose)
                if pose is not None:
                    for t, kk in zip(known, keep):
                        if not kk:
                            found.pop(t)
                            why[t] = int(Drop.OUTLIER)
            prev_pose = pose
        for t in why:
            if t not in col:
                col[t] = len(col)
        rows.append((k, found, why))
        poses.append(pose)
        if ov is not None and ov.wants(k):
            order = sorted(col, key=col.get)
            P = np.array([found.get(t, (np.nan, np.nan)) for t in order]).reshape(-1, 2)
            ov.add(k, frame, order, P, np.isfinite(P[:, 0]), None, src.time(k))
        if progress is not None and len(rows) % 10 == 0:
            progress("track", len(rows), total)
    if progress is not None:
        progress("track", len(rows), total)
    ids = sorted(col, key=col.get)
    F, n = len(rows), len(ids)
    xy = np.full((F, n, 2), np.nan)
    q = np.full((F, n), np.nan)
    reason = np.full((F, n), Drop.NOT_DETECTED, np.int8)
    for i, (_, found, why) in enumerate(rows):
        for t, r in why.items():
            reason[i, col[t]] = r
        for t, p in found.items():
            xy[i, col[t]] = p
            q[i, col[t]] = 1.0
            reason[i, col[t]] = Drop.OK
    rv = np.array([p.rvec if p is not None else np.full(3, np.nan) for p in poses]).reshape(F, 3)
    tv = np.array([p.tvec if p is not None else np.full(3, np.nan) for p in poses]).reshape(F, 3)
    result = _finish(src, [r[0] for r in rows], ids, xy, q, reason, rv, tv)
    if isinstance(detector, (ChessboardDetector, CharucoDetector)):
        result.stats["repaired"] = repaired
    if getattr(detector, "warning", None):
        result.stats["warnings"] = [detector.warning]
        warnings.warn(detector.warning, UserWarning, stacklevel=3)
    return result
