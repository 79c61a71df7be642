"""The whole job: video -> tracking -> DLT + vmapped adjustment -> smoothing -> 6DOF -> report.

:func:`run_pipeline` is what ``jaxresect run`` (and ``jaxresect demo``) executes.  It writes into
the run directory

* ``observations.csv`` — the tracked targets (docs/conventions.md; plus ``time``, ``quality``);
* ``motion.csv`` — the motion table (smoothed values and posterior sigmas when smoothing, with
  the per-frame values as ``raw_*`` columns);
* ``residuals.csv`` — ``frame,id,res_x,res_y,outlier``: reprojection residuals (pixels,
  observed minus model) of the per-frame adjustment;
* ``summary.json`` — what was run, with what, and how it went (timings per stage);
* ``overlay.png`` — a contact sheet of annotated frames, to check the tracking by eye;
* ``report.html`` with ``figures/*.png`` — see :mod:`jaxresect.report`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import io
from ._fs import atomic_write_text, prepare_output_dir
from ._json import write_json
from ._progress import progress_bar

__all__ = ["PIPELINE_FILES", "RunResult", "run_pipeline", "write_residuals"]

PIPELINE_FILES = ("observations.csv", "motion.csv", "residuals.csv", "summary.json",
                  "overlay.png", "report.html")
"""The files a run directory holds (plus ``figures/`` and ``analysis.json`` of the report)."""


@dataclass
class RunResult:
    """What :func:`run_pipeline` produced."""

    out_dir: Path
    table: dict
    summary: dict
    resection: object
    smoothed: object | None = None
    tracking: object | None = None
    paths: dict = field(default_factory=dict)


def write_residuals(path, frames, ids, residuals, outliers):
    """Write ``frame,id,res_x,res_y,outlier`` for every visible target-frame, atomically."""
    res = np.asarray(residuals, float)
    out = np.asarray(outliers, bool)
    lines = ["frame,id,res_x,res_y,outlier"]
    for fi, fr in enumerate(np.asarray(frames)):
        for j, tid in enumerate(ids):
            dx, dy = res[fi, j]
            if np.isfinite(dx) and np.isfinite(dy):
                lines.append(f"{int(fr)},{tid},{dx:.5f},{dy:.5f},{int(out[fi, j])}")
    return atomic_write_text(path, "\n".join(lines) + "\n")


def run_pipeline(video, camera, targets, out_dir, *, seeds=None, pattern=None,
                 smooth: str | None = "auto", reference_frame: int | None = None,
                 origin=None, fps: float | None = None, interior: str = "fixed",
                 robust: str | None = None, sigma_px: float | None = None,
                 track_options=None, report: bool = True, report_kwargs: dict | None = None,
                 force: bool = False, progress: bool = True) -> RunResult:
    """Run the whole method on a video and write the run directory.

    Args:
        video: video file, image folder or glob.
        camera: camera file or :class:`~jaxresect.camera.Camera`.
        targets: targets file ``id,X,Y,Z`` (metres).
        out_dir: the run directory (refused if it exists and is not empty, unless ``force``).
        seeds / pattern: where the targets are (first-frame clicks, or a coded pattern).
        smooth: ``None``/``"none"`` for per-frame values only, ``"auto"`` (default: the
            smoother's default learned prior) or a prior name (see
            :func:`jaxresect.smoothing.prior_from_name`).
        reference_frame: the 6DOF reference (video frame number; default the first valid one).
        origin: reference point of surge/sway/heave (structure coordinates, m).
        fps: frame-rate override.
        interior, robust, sigma_px: passed to :func:`jaxresect.resect`.
        track_options: :class:`~jaxresect.tracking.TrackOptions`.
        report: build ``report.html``; ``report_kwargs`` go to
            :func:`jaxresect.report.build_report`.
        progress: progress bars per stage.
    """
    import jax

    import jaxresect as jr

    from .tracking import TrackOptions, open_frames, track

    out = prepare_output_dir(out_dir, force)
    cam = camera if isinstance(camera, jr.Camera) else jr.Camera.load(camera)
    ids, X = io.read_targets(targets)
    origin = None if origin is None else [float(v) for v in origin]
    timings = {}
    paths = {}

    # 1. tracking -------------------------------------------------------------------------
    t0 = time.perf_counter()
    source = open_frames(video, fps=fps)
    with progress_bar("tracking", progress) as update:
        tr = track(source, seeds=seeds, pattern=pattern, camera=cam, targets=(ids, X),
                   options=track_options or TrackOptions(), overlay=out / "overlay.png",
                   progress=lambda stage, done, total: update(done, total))
    paths["observations"] = tr.write(out / "observations.csv")
    paths["overlay"] = tr.overlay
    timings["tracking_s"] = time.perf_counter() - t0
    obs = io.read_observations(paths["observations"], ids=ids)
    frames = obs.frames
    fps_used = fps or tr.fps or 29.97
    times = obs.times(fps_used)

    reference = obs.row_of(reference_frame)

    # 2. DLT + vmapped adjustment ----------------------------------------------------------
    t0 = time.perf_counter()
    with progress_bar("resection", progress, total=len(frames)) as update:
        res = jr.resect(cam, X, obs.xy, interior=interior, robust=robust, sigma_px=sigma_px,
                        progress=update)
        jax.block_until_ready(res.R)
    timings["resection_s"] = time.perf_counter() - t0
    raw_motion = res.motion(reference=reference, origin=origin)
    raw_cols = res.columns(raw_motion)
    paths["residuals"] = write_residuals(out / "residuals.csv", frames, ids, res.residuals,
                                         res.outliers)

    # 3. smoothing ---------------------------------------------------------------------------
    smoothed = None
    prior_info = None
    if smooth not in (None, "none"):
        from . import smoothing

        t0 = time.perf_counter()
        with progress_bar("smoothing", progress) as update:
            smoothed = smoothing.smooth_resection(cam, X, obs.xy, res, fps=fps_used,
                                                  prior=smooth, times=times, robust=robust,
                                                  progress=update)
        timings["smoothing_s"] = time.perf_counter() - t0
        motion = smoothed.motion(reference=reference, origin=origin)
        # smoothed values and posterior sigmas, then the per-frame solution (raw_*) referred
        # to the same reference pose
        cols = smoothed.columns(motion)
        prior_info = smoothed.prior_summary()
    else:
        motion, cols = raw_motion, raw_cols

    # 4. 6DOF table ------------------------------------------------------------------------
    table = {"frame": frames, "time": times, **cols}
    paths["motion"] = io.write_table(out / "motion.csv", table)
    status = np.asarray(cols["status"])
    valid = status == 0
    summary = {
        "jaxresect": jr.__version__,
        "video": str(video),
        "camera": {"fx": float(cam.fx), "fy": float(cam.fy), "cx": float(cam.cx),
                   "cy": float(cam.cy), "dist": cam.dist_opencv().tolist(),
                   "size": cam.image_size},
        "targets": len(ids),
        "fps": fps_used,
        "n_frames": int(len(frames)),
        "first_frame": int(frames[0]),
        "valid_fraction": float(valid.mean()),
        "valid_fraction_per_frame_solve": float(np.mean(np.asarray(res.status) == 0)),
        "reference_frame": int(frames[motion.reference]) if motion.reference >= 0 else None,
        "origin": origin or [0.0, 0.0, 0.0],
        "interior": interior,
        "robust": robust,
        "smoothing": smooth if smooth not in (None, "none") else None,
        "prior": prior_info,
        "rms_px_median": float(np.nanmedian(np.asarray(res.rms_px)[np.asarray(res.status) == 0]))
        if np.any(np.asarray(res.status) == 0) else None,
        "tracking": {"rows": int(np.isfinite(obs.xy[..., 0]).sum()),
                     "drops": tr.stats.get("drops", {})},
        "status_counts": {jr.Status(int(c)).name.lower(): int(n)
                          for c, n in zip(*np.unique(status, return_counts=True))},
        "timings": timings,
        "devices": [str(d) for d in jax.devices()],
    }
    paths["summary"] = write_json(out / "summary.json", summary)

    # 5. report ----------------------------------------------------------------------------
    if report:
        from .report import build_report

        t0 = time.perf_counter()
        with progress_bar("report", progress, total=1) as update:
            paths["report"] = build_report(out, **(report_kwargs or {}))
            update(1, 1)
        timings["report_s"] = time.perf_counter() - t0
        summary["timings"] = timings
        write_json(out / "summary.json", summary)
    return RunResult(out_dir=out, table=table, summary=summary, resection=res,
                     smoothed=smoothed, tracking=tr, paths=paths)

