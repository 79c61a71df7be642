"""Several cameras' whole job: each video tracked, the frames on camera 0's clock, the joint
solve (or the smoothing of every camera's frame at its own time), the motion table, a run
directory.

:func:`solve_rig_observations` is the one chain from several cameras' observations to the
motion table (``jaxresect resect --rig``, ``run --rig``, ``demo --cameras``); three ways to
put the frames together, chosen from what the observations carry:

* no clocks (no ``time`` column, no ``offsets``, no smoothing): paired by frame number, one
  joint adjustment per frame (:func:`jaxresect.resect_rig`);
* clocks (each file's ``time`` column, or ``frame / fps``; ``offsets`` given or estimated):
  each of camera 0's frames with every other camera's nearest frame in time
  (:func:`jaxresect.timeline.paired`), the pairing error in ``pair_dt_<i>``;
* smoothing: every camera's frame at its own time (:func:`jaxresect.smooth_rig`), a row per
  sample.

:func:`run_rig_pipeline` writes the run directory: ``camera_<i>/observations.csv``,
``camera_<i>/overlay.png``, ``camera_<i>/residuals.csv`` (the joint solve's residuals of
camera ``i``), ``motion.csv``, ``summary.json`` (``cameras``: each camera's video, frames,
coverage, RMS and offset) and ``report.html``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import jax
import numpy as np

from . import __version__, io
from ._runtime.progress import progress_bar
from ._runtime.validate import check_camera, check_targets
from .io.fs import check_output_dir, names, staged_dir
from .io.json import write_json
from .report import ReportOptions, check_report_inputs
from .resection import AdjustmentOptions
from .resection.joint import resect_rig
from .resection.systematic import systematic_residuals
from .rig import Rig
from .smoothing.result import SmoothOptions
from .smoothing.rig import estimate_offsets, smooth_rig
from .status import Status
from .timeline import check_offsets, paired
from .tracking import TrackOptions, open_frames, parse_pattern, track

__all__ = ["RigSolved", "RigRunOptions", "solve_rig_observations", "run_rig_pipeline",
           "by_frame_number", "camera_clock", "RIG_RUN_NAMES"]

RIG_RUN_NAMES = ("motion.csv", "summary.json", "report.html", "figures", "analysis.json",
                 "motion.npz", "motion.mat")
"""What a rig's run directory holds besides ``camera_<i>/``: ``--force`` replaces one of only
these."""


@dataclass
class RigSolved:
    """What :func:`solve_rig_observations` produced.

    Attributes:
        columns: the motion table, ``frame`` and ``time`` first.
        resection: the joint per-frame solve (:class:`~jaxresect.RigResection`; with
            smoothing, of the samples).
        smoothed: the :class:`~jaxresect.RigSmoothed` (None without smoothing).
        offsets, offset_sigma: ``(N,)`` seconds (None: the clocks were not used); the sigma
            NaN where the offset was given.
        pairing: the :class:`~jaxresect.timeline.Timeline` of paired frames (None: by frame
            number or smoothed).
        rows: ``(S, N)`` each camera's row of its observations in each table row (-1: none).
        lines: what a command prints about it, one line each.
        warnings: one line each (a camera whose residuals have a pattern common to every
            frame: :mod:`jaxresect.resection.systematic`).
    """

    columns: dict
    resection: object
    smoothed: object | None
    offsets: np.ndarray | None
    offset_sigma: np.ndarray | None
    pairing: object | None
    rows: np.ndarray
    lines: list = field(default_factory=list)
    warnings: list = field(default_factory=list)


def camera_clock(obs, fps: float) -> np.ndarray:
    """A camera's frame times on its own clock: its file's ``time`` column (rows without one
    interpolated from their frame numbers), else ``frame / fps``."""
    if obs.time is None:
        return obs.frames / fps
    t = np.asarray(obs.time, float)
    have = np.isfinite(t)
    if have.sum() < 2:
        return obs.frames / fps
    t = np.interp(obs.frames, obs.frames[have], t[have])
    if not np.all(np.diff(t) > 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise ValueError(f"{obs.path}: column 'time': frame {int(obs.frames[k])} is not later "
                         f"than frame {int(obs.frames[k - 1])}")
    return t


def by_frame_number(obs) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """``(frames, pixels, rows)``: every frame number any camera has, each camera's ``(F, n,
    2)`` pixels there (NaN where it has none) and its rows (-1)."""
    frames = np.unique(np.concatenate([o.frames for o in obs]))
    pixels, rows = [], np.full((len(frames), len(obs)), -1, dtype=np.int64)
    for i, o in enumerate(obs):
        xy = np.full((len(frames),) + o.xy.shape[1:], np.nan)
        at = np.searchsorted(frames, o.frames)
        xy[at] = o.xy
        rows[at, i] = np.arange(len(o.frames))
        pixels.append(xy)
    return frames, pixels, rows


def check_rig_solve(solve) -> None:
    """What the joint solve does not take (the per-frame solve's single-camera options), as
    the option's name."""
    adj = solve.adjustment
    default = AdjustmentOptions()
    for name, value, plain in (("readout", solve.readout, 0.0),
                               ("interior", adj.interior, default.interior),
                               ("fix", adj.fix, default.fix)):
        if value != plain:
            raise ValueError(f"argument '{name}': not with several cameras yet (the joint solve "
                             f"adjusts the six exterior parameters)")


def solve_rig_observations(rig: Rig, object_points, obs, *, fps: float, solve,
                           offsets=None) -> RigSolved:
    """The motion table of several cameras' observations (module docstring): ``obs`` one
    :class:`~jaxresect.io.Observations` per camera (rig order); ``fps`` the rate of a file
    without a time column; ``solve`` a :class:`~jaxresect.pipeline.SolveOptions` (its
    smoothing, ``sigma_px``, reference frame of camera 0 and origin); ``offsets`` None, ``N``
    seconds (camera 0's 0) or ``"estimate"``."""
    check_rig_solve(solve)
    if isinstance(offsets, str) and offsets != "estimate":
        raise ValueError(f"argument 'offsets': expected numbers or 'estimate', got {offsets!r}")
    if offsets is not None and not isinstance(offsets, str):
        offsets = check_offsets(offsets, rig.n)
    lines = []
    timed = (offsets is not None or solve.smooth is not None
             or any(o.time is not None for o in obs))
    xy = [o.xy for o in obs]
    sd = None
    if timed:
        clocks = [camera_clock(o, fps) for o in obs]
        if isinstance(offsets, str):
            offsets, sd = estimate_offsets(rig, object_points, xy, clocks,
                                           sigma_px=solve.sigma_px)
            lines += [f"offset of camera {i}: {1e3 * offsets[i]:+.3f} ms +- "
                      f"{1e3 * sd[i]:.3f} ms (estimated from the record)"
                      for i in range(1, rig.n)]
        elif offsets is None:
            offsets = np.zeros(rig.n)
        if sd is None:
            sd = np.where(np.arange(rig.n) == 0, 0.0, np.nan)
    if solve.smooth is not None:
        return _smoothed(rig, object_points, obs, clocks, offsets, sd, solve, lines)
    if timed:
        line = paired(clocks, offsets)
        pixels = list(line.pixels(xy).transpose(1, 0, 2, 3))
        frames, t, rows = obs[0].frames, line.times, line.frames
        extra = {f"pair_dt_{i}": line.gap[:, i] for i in range(1, rig.n)}
    else:
        line = None
        frames, pixels, rows = by_frame_number(obs)
        t, extra = frames / fps, {}
    res = resect_rig(rig, object_points, pixels, sigma_px=solve.sigma_px,
                     options=AdjustmentOptions(robust=solve.adjustment.robust))
    motion = res.motion(reference=_reference_row(solve.reference, frames), origin=solve.origin)
    if line is not None:
        lines += _pairing_lines(line)
    return RigSolved(columns={"frame": frames, "time": t, **res.columns(motion), **extra},
                     resection=res, smoothed=None, offsets=offsets if timed else None,
                     offset_sigma=sd, pairing=line, rows=rows, lines=lines,
                     warnings=_systematic(rig, object_points, res, pixels))


def _smoothed(rig, X, obs, clocks, offsets, sd, solve, lines) -> RigSolved:
    if solve.reference is not None:
        raise ValueError("argument 'reference': not with several cameras smoothed (a row is a "
                         "sample of any camera; the reference is the first measured one)")
    out = smooth_rig(rig, X, [o.xy for o in obs], times=clocks, offsets=offsets,
                     prior=solve.smooth, sigma_px=solve.sigma_px,
                     options=SmoothOptions(robust=solve.adjustment.robust))
    sm = out.smoothed
    cols = out.columns(sm.motion(origin=solve.origin))
    rows = np.asarray(out.frames)
    for i, o in enumerate(obs):
        cols[f"frame_{i}"] = np.where(rows[:, i] >= 0, o.frames[np.maximum(rows[:, i], 0)], -1)
    lines.append(f"smoothing: {type(sm.prior).__name__} prior learned over {len(rows)} samples "
                 f"({', '.join(f'{len(o.frames)} from camera {i}' for i, o in enumerate(obs))})")
    pixels = [np.where((rows[:, i] >= 0)[:, None, None], o.xy[np.maximum(rows[:, i], 0)],
                       np.nan) for i, o in enumerate(obs)]
    return RigSolved(columns={"frame": np.arange(len(rows)), "time": np.asarray(out.times),
                              **cols},
                     resection=sm.raw, smoothed=out, offsets=offsets, offset_sigma=sd,
                     pairing=None, rows=rows, lines=lines,
                     warnings=_systematic(rig, X, sm.raw, pixels))


def _systematic(rig, X, res, pixels) -> list[str]:
    """Each camera's residuals of the joint solve tested for a pattern common to every frame
    (a wrong camera model or wrong targets: :mod:`jaxresect.resection.systematic`)."""
    ok = np.asarray(res.status) == 0
    if not ok.any():
        return []
    k = int(np.flatnonzero(ok)[ok.sum() // 2])
    Rc, tc = (np.asarray(a) for a in rig.camera_poses(res.R[k], res.t[k]))
    out = []
    for i, cam in enumerate(rig.cameras):
        w = systematic_residuals(cam, np.asarray(X, float), Rc[i], tc[i], pixels[i],
                                 np.asarray(res.residuals)[:, i], ok).warning()
        if w is not None:
            out.append(f"camera {i}: {w}")
    return out


def _reference_row(reference, frames):
    """A reference frame number as a row of ``frames`` (None: the first valid)."""
    if reference is None:
        return None
    hit = np.nonzero(frames == reference)[0]
    if hit.size == 0:
        raise ValueError(f"argument 'reference': frame {reference} is in none of the "
                         f"observations files")
    return int(hit[0])


def _pairing_lines(line) -> list[str]:
    """The pairing error: how far each camera's paired frames are from camera 0's."""
    out = []
    worst = line.pairing_error()
    for i in range(1, line.cameras):
        g = np.abs(line.gap[:, i])
        have = np.isfinite(g)
        if not have.any():
            out.append(f"pairing: camera {i} has no frame within half a frame of camera 0's")
            continue
        out.append(f"pairing: camera {i}'s frames {1e3 * np.median(g[have]):.2f} ms from camera "
                   f"0's (median; at most {1e3 * worst[i]:.2f} ms), {int((~have).sum())} "
                   f"of camera 0's frames without one")
    return out


def summary_lines(solved: RigSolved, n: int) -> str:
    """The command's last line: rows, valid, each camera's median RMS."""
    cols = solved.columns
    status = np.asarray(cols["status"])
    valid = status == 0
    per = []
    for i in range(n):
        r = np.asarray(cols[f"rms_px_{i}"], float)[valid]
        per.append(f"camera {i} {np.nanmedian(r):.3f} px" if np.isfinite(r).any()
                   else f"camera {i} -")
    what = "samples" if solved.smoothed is not None else "frames"
    return (f"{len(status)} {what}, {int(valid.sum())} valid ({100 * valid.mean():.1f} %), "
            f"median RMS {', '.join(per)}")


# ------------------------------------------------------------------------------- the run
@dataclass(frozen=True)
class RigRunOptions:
    """What :func:`run_rig_pipeline` does (checked once when made)."""

    seeds: tuple | None = None
    """One first-frame clicks file per camera, rig order, or ..."""
    pattern: str | None = None
    """... a coded pattern every camera tracks: exactly one."""
    fps: float | None = None
    """Frame-rate override for every video (default: each video's)."""
    offsets: object = None
    """None (each video's own time stamps as they are), ``N`` seconds or ``"estimate"``."""
    solve: object = None
    """The :class:`~jaxresect.pipeline.SolveOptions` (default: smoothed, the auto prior)."""
    track: TrackOptions = TrackOptions()
    report: ReportOptions | None = ReportOptions()

    def __post_init__(self):
        from .pipeline import SolveOptions

        if (self.seeds is None) == (self.pattern is None):
            raise ValueError("give exactly one of --seeds (one file per camera) or --pattern")
        if self.seeds is not None:
            object.__setattr__(self, "seeds", tuple(self.seeds))
        if self.pattern is not None:
            parse_pattern(self.pattern)
        if self.solve is None:
            object.__setattr__(self, "solve", SolveOptions(smooth="auto"))
        check_rig_solve(self.solve)


def run_rig_pipeline(videos, rig, targets, out_dir, *, options: RigRunOptions,
                     force: bool = False, progress: bool = True):
    """Several cameras' videos to a run directory (module docstring); ``rig`` a
    :class:`~jaxresect.Rig` or rig file.  Every input is checked before tracking starts; the
    directory is built aside and moved into place (an interrupt leaves the old one)."""
    from .pipeline import RunResult

    if not isinstance(options, RigRunOptions):
        raise ValueError("argument 'options': expected RigRunOptions")
    videos = [str(v) for v in videos]
    rig_path = None if isinstance(rig, Rig) else str(rig)
    rig = rig if isinstance(rig, Rig) else Rig.load(rig)
    if len(videos) != rig.n:
        raise ValueError(f"argument VIDEO: {len(videos)} videos for a rig of {rig.n} cameras "
                         f"(one per camera, rig order)")
    if options.seeds is not None and len(options.seeds) != rig.n:
        raise ValueError(f"argument --seeds: {len(options.seeds)} files for {rig.n} cameras "
                         f"(one per camera, rig order)")
    for i, cam in enumerate(rig.cameras):
        check_camera(cam, f"{rig_path or 'rig'} (camera {i})")
    owned = names(*RIG_RUN_NAMES, *[f"camera_{i}" for i in range(rig.n)])
    check_output_dir(out_dir, force, owned)
    ids, X, _ = io.read_surveyed_targets(targets)
    check_targets(X, str(targets), "fixed")
    if options.seeds is not None:
        for s in options.seeds:
            io.read_seeds(s, ids, targets)
    sources = []
    for v in videos:
        if not Path(v).exists() and not any(c in v for c in "*?["):
            raise ValueError(f"{v}: video not found")
        sources.append(open_frames(v, fps=options.fps))
    if options.report is not None:
        check_report_inputs(options.report)
    with staged_dir(out_dir, force, owned) as stage:
        result = _rig_stages(stage, rig, rig_path, ids, X, videos, sources, options, out_dir,
                             progress)
    final = Path(out_dir)
    paths = {k: (final / Path(p).relative_to(stage) if Path(p).is_relative_to(stage) else p)
             for k, p in result["paths"].items()}
    return RunResult(out_dir=final, table=result["table"], summary=result["summary"],
                     resection=result["solved"].resection,
                     smoothed=result["solved"].smoothed, paths=paths)


def _rig_stages(out: Path, rig, rig_path, ids, X, videos, sources, opts: RigRunOptions,
                shown_as, progress: bool) -> dict:
    timings, paths, obs, rates = {}, {}, [], []
    t0 = time.perf_counter()
    for i, (cam, src) in enumerate(zip(rig.cameras, sources)):
        d = out / f"camera_{i}"
        d.mkdir()
        with progress_bar(f"tracking camera {i}", progress) as update:
            tr = track(src, seeds=None if opts.seeds is None else opts.seeds[i],
                       pattern=opts.pattern, camera=cam, targets=(ids, X), options=opts.track,
                       overlay=d / "overlay.png", progress=update)
        paths[f"observations_{i}"] = tr.write(d / "observations.csv")
        paths[f"overlay_{i}"] = tr.overlay
        obs.append(io.read_observations(paths[f"observations_{i}"], ids=ids))
        rates.append(opts.fps or tr.fps or io.DEFAULT_FPS)
    timings["tracking_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    solved = solve_rig_observations(rig, X, obs, fps=rates[0], solve=opts.solve,
                                    offsets=opts.offsets)
    timings["solve_s"] = time.perf_counter() - t0
    res = solved.resection
    for i, o in enumerate(obs):
        # each camera's residuals of the joint solve, at its own frames
        rows = solved.rows[:, i]
        have = rows >= 0
        r = np.full(o.xy.shape, np.nan)
        out_i = np.zeros(o.xy.shape[:2], bool)
        r[rows[have]] = np.asarray(res.residuals)[have, i]
        out_i[rows[have]] = np.asarray(res.outliers)[have, i]
        paths[f"residuals_{i}"] = io.write_residuals(out / f"camera_{i}" / "residuals.csv",
                                                     o.frames, ids, r, out_i)
    table = solved.columns
    paths["motion"] = io.write_table(out / "motion.csv", table)
    status = np.asarray(table["status"])
    valid = status == 0
    cameras = []
    for i, (v, o) in enumerate(zip(videos, obs)):
        seen = np.isfinite(o.xy[..., 0]).sum(1)
        rms = np.asarray(table[f"rms_px_{i}"], float)
        cameras.append({
            "video": v, "frames": int(len(o.frames)), "fps": rates[i],
            "tracked_rows": int(seen.sum()),
            "coverage": float(np.mean(seen >= 4)) if len(seen) else 0.0,
            "rms_px_median": float(np.nanmedian(rms)) if np.isfinite(rms).any() else None,
            "offset_s": None if solved.offsets is None else float(solved.offsets[i]),
            "offset_sigma_s": None if solved.offset_sigma is None
            or not np.isfinite(solved.offset_sigma[i]) else float(solved.offset_sigma[i]),
            "pairing_error_s": None if solved.pairing is None
            else _finite(solved.pairing.pairing_error()[i]),
        })
    sm = solved.smoothed
    summary = {
        "jaxresect": __version__, "video": videos, "rig": rig_path, "cameras": cameras,
        "targets": len(ids), "fps": rates[0], "n_frames": int(len(status)),
        "rows": "samples" if sm is not None else "frames",
        "first_frame": int(table["frame"][0]),
        "valid_fraction": float(valid.mean()),
        "origin": list(opts.solve.origin or (0.0, 0.0, 0.0)),
        "sigma_px": opts.solve.sigma_px, "smoothing": opts.solve.smooth,
        "prior": None if sm is None else sm.smoothed.prior_summary(),
        "offsets": opts.offsets if isinstance(opts.offsets, str) or opts.offsets is None
        else [float(v) for v in opts.offsets],
        "status_counts": {Status(int(c)).name.lower(): int(n)
                          for c, n in zip(*np.unique(status, return_counts=True))},
        "notes": solved.lines, "warnings": solved.warnings, "timings": timings,
        "devices": [str(d) for d in jax.devices()],
    }
    paths["summary"] = write_json(out / "summary.json", summary)
    if opts.report is not None:
        from .pipeline import report_stage

        paths["report"] = report_stage(out, opts.report, shown_as, progress, summary)
    return {"paths": paths, "table": table, "summary": summary, "solved": solved}


def _finite(v):
    return float(v) if np.isfinite(v) else None
