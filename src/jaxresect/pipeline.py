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
from ._runtime.progress import progress_bar
from .io.json import write_json

__all__ = ["PIPELINE_FILES", "RunInputs", "RunResult", "RunSettings", "Solved",
           "check_run_inputs", "run_pipeline", "solve_observations", "write_residuals"]

write_residuals = io.write_residuals
"""``residuals.csv``'s writer lives in :mod:`jaxresect.io`; the name stays."""

PIPELINE_FILES = ("observations.csv", "motion.csv", "residuals.csv", "summary.json",
                  "overlay.png", "report.html")
"""The files a run directory holds (plus ``figures/`` and ``analysis.json`` of the report)."""

RUN_DIR_NAMES = (*PIPELINE_FILES, "figures", "analysis.json", "motion.npz", "motion.mat")
"""Everything a run directory may hold: ``--force`` replaces a directory of only these whole,
and refuses one that holds anything else (the user's own files)."""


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


@dataclass(frozen=True)
class RunInputs:
    """What :func:`check_run_inputs` read and checked before the first stage."""

    camera: object
    """The :class:`~jaxresect.camera.Camera`."""
    ids: list
    points: np.ndarray
    """``(n, 3)`` the targets (m)."""
    source: object
    """The video's :class:`~jaxresect.tracking.video.FrameSource`."""
    origin: list | None
    budget: tuple
    """:func:`jaxresect.budget.budget_inputs`'s ``(intrinsics, targets, sources)``."""
    led: object | None
    """The sync LED's sampler (tapping ``source``), or None."""
    circles: object | None
    """:func:`jaxresect.io.read_target_circles`'s answer, or None."""


@dataclass(frozen=True)
class RunSettings:
    """:func:`run_pipeline`'s options, as its stages use them."""

    video: object
    seeds: object
    pattern: object
    smooth: str | None
    reference_frame: int | None
    fps: float | None
    interior: str
    fix: tuple
    robust: str | None
    sigma_px: float | None
    track_options: object
    report: bool
    report_kwargs: dict | None
    progress: bool
    readout: float
    shown_as: object
    """The run directory as the report names it (the final one, not the staging one)."""


@dataclass
class Solved:
    """What :func:`solve_observations` produced: the chain from observations to the table.

    Attributes:
        resection: the final per-frame solve (with a rolling shutter: of the pixels moved to
            each frame's time).
        global_shutter: the global-shutter per-frame solve (``resection`` without a readout;
            after the eccentricity correction).
        correction: the :class:`~jaxresect.rolling_shutter.Correction` (None without a
            readout).
        eccentricity: the :class:`~jaxresect.eccentricity.EccentricityCorrection` (None
            without the targets' circles).
        smoothed: the :class:`~jaxresect.smoothing.Smoothed` pass (None without one).
        motion: the 6DOF of the table (smoothed when smoothing).
        columns: the motion table's columns, ``frame`` and ``time`` first.
        image_points: ``(F, n, 2)`` the pixels the solve used (corrected for the
            eccentricity, moved with a rolling shutter).
        readout: the readout used (s; 0 for a global shutter).
        timings: seconds per stage (``resection_s``, ``eccentricity_s``, ``rolling_shutter_s``,
            ``smoothing_s``).
        warnings: one line each.
    """

    resection: object
    global_shutter: object
    correction: object | None
    eccentricity: object | None
    smoothed: object | None
    motion: object
    columns: dict
    image_points: np.ndarray
    readout: float
    timings: dict
    warnings: list


def solve_observations(camera, object_points, obs, *, name: str, fps: float,
                       interior: str = "fixed", fix=(), robust=None, sigma_px=None,
                       readout=0.0, smooth=None, reference=None, origin=None,
                       circles=None, progress: bool = True) -> Solved:
    """Observations to the motion table: the one chain of ``run``, ``resect`` and ``demo``.

    The DLT and vmapped adjustment of every frame (:func:`jaxresect.resect`); with the
    targets' ``circles`` (:class:`~jaxresect.eccentricity.TargetCircles`) the eccentricity
    correction (:func:`jaxresect.eccentricity.correct_eccentricity`: every later stage sees
    the corrected pixels); with a ``readout`` (seconds or ``"estimate"``) the
    rolling-shutter correction (:func:`jaxresect.rolling_shutter.correct_resection`); with
    ``smooth`` (a prior name or ``"auto"``; ``None``/``"none"``: no smoothing) the smoothing
    pass (:func:`jaxresect.rolling_shutter.smooth_corrected`, which is
    :func:`jaxresect.smoothing.smooth_resection` without a readout); then the 6DOF relative
    to ``reference`` (a row of ``obs``; None: the first valid frame) about ``origin``, and the
    table's columns.  ``obs`` is :class:`jaxresect.io.Observations`; its times come from its
    ``time`` column, else ``fps``.  ``name`` (the video or the file) starts the one-line
    error when no frame has a valid pose.
    """
    import jax

    import jaxresect as jr

    from ._runtime.validate import check_resect_inputs, status_breakdown

    check_resect_inputs(camera, object_points, obs.xy, sigma_px=sigma_px)
    times = obs.times(fps)
    timings, warnings = {}, []
    t0 = time.perf_counter()
    with progress_bar("resection", progress, total=len(obs.frames)) as update:
        res = jr.resect(camera, object_points, obs.xy, interior=interior, fix=tuple(fix),
                        robust=robust, sigma_px=sigma_px, progress=update)
        jax.block_until_ready(res.R)
    timings["resection_s"] = time.perf_counter() - t0
    if not np.any(np.asarray(res.status) == 0):
        raise ValueError(f"{name}: no frame has a valid pose ({status_breakdown(res.status)})")
    pixels, ecc = obs.xy, None
    if circles is not None and circles.known.any():
        from .resection.eccentricity import correct_eccentricity

        t0 = time.perf_counter()
        with progress_bar("eccentricity", progress, total=len(obs.frames)) as update:
            ecc = correct_eccentricity(camera, object_points, obs.xy, res, circles,
                                       interior=interior, fix=tuple(fix), robust=robust,
                                       sigma_px=sigma_px, progress=update)
            jax.block_until_ready(ecc.resection.R)
        res, pixels = ecc.resection, ecc.image_points
        timings["eccentricity_s"] = time.perf_counter() - t0
    corr = None
    if readout:
        from .resection.rolling_shutter import correct_resection

        t0 = time.perf_counter()
        with progress_bar("rolling shutter", progress, total=len(obs.frames)) as update:
            # the neighbours' velocity: frames stay independent; with smoothing to follow,
            # smooth_corrected repeats it with the smoothed trajectory's derivatives
            corr = correct_resection(camera, object_points, pixels, res, times, readout,
                                     fix=fix, robust=robust, sigma_px=sigma_px,
                                     progress=update)
            jax.block_until_ready(corr.resection.R)
        warnings.extend(f"{name}: {w}" for w in corr.warnings)
        timings["rolling_shutter_s"] = time.perf_counter() - t0
    smoothed = None
    if smooth not in (None, "none"):
        from .resection.rolling_shutter import smooth_corrected

        t0 = time.perf_counter()
        with progress_bar("smoothing", progress) as update:
            # with a rolling shutter: the moved pixels, then again with the smoothed velocity
            smoothed, corr = smooth_corrected(camera, object_points, pixels, res, corr, times,
                                              fps=fps, prior=smooth, robust=robust,
                                              sigma_px=sigma_px, progress=update)
        timings["smoothing_s"] = time.perf_counter() - t0
    final = res if corr is None else corr.resection
    # smoothed values and posterior sigmas, then the per-frame solution (raw_*) referred to
    # the same reference pose
    table_of = final if smoothed is None else smoothed
    motion = table_of.motion(reference=reference, origin=origin)
    cols = table_of.columns(motion)
    return Solved(resection=final, global_shutter=res, correction=corr, eccentricity=ecc,
                  smoothed=smoothed, motion=motion,
                  columns={"frame": obs.frames, "time": times, **cols},
                  image_points=pixels if corr is None else corr.image_points,
                  readout=0.0 if corr is None else corr.readout, timings=timings,
                  warnings=warnings)


def run_pipeline(video, camera, targets, out_dir, *, seeds=None, pattern=None,
                 smooth: str | None = "auto", reference_frame: int | None = None,
                 origin=None, fps: float | None = None, interior: str = "fixed",
                 fix=(), robust: str | None = None, sigma_px: float | None = None,
                 track_options=None, report: bool = True, report_kwargs: dict | None = None,
                 force: bool = False, progress: bool = True, sync_led=None,
                 readout: float | str = 0.0) -> RunResult:
    """Run the whole method on a video and write the run directory.

    Args:
        video: video file, image folder or glob.
        camera: camera file or :class:`~jaxresect.camera.Camera`.
        targets: targets file ``id,X,Y,Z`` (metres).
        out_dir: the run directory (refused if it exists and is not empty, unless ``force``).
            It is built aside (a hidden directory beside it) and moved into place at the end:
            a failure or an interrupt leaves the old directory, or nothing, and ``force``
            replaces an old run whole (no stale files).  Every argument and input file is
            checked first (:func:`check_run_inputs`), before tracking starts.
        seeds / pattern: where the targets are (first-frame clicks, or a coded pattern).
        smooth: ``None``/``"none"`` for per-frame values only, ``"auto"`` (default: the
            smoother's default learned prior) or a prior name (see
            :func:`jaxresect.priors.prior_from_name`).
        reference_frame: the 6DOF reference (video frame number; default the first valid one).
        origin: reference point of surge/sway/heave (structure coordinates, m).
        fps: frame-rate override.
        interior, fix, robust, sigma_px: passed to :func:`jaxresect.resect`.
        track_options: :class:`~jaxresect.tracking.TrackOptions`.
        report: build ``report.html``; ``report_kwargs`` go to
            :func:`jaxresect.report.build_report`.
        progress: progress bars per stage.
        sync_led: ``(x, y, r)`` pixels or ``"X,Y,R"``: find the switches of a sync LED in that
            disc to a fraction of a frame (:mod:`jaxresect.tracking.sync`), written to
            ``summary.json``'s ``sync_led`` and the report.
        readout: rolling-shutter readout time top to bottom (s), or ``"estimate"`` (from
            the record, with its sigma).  Each observation in row ``y`` is seen
            ``readout * y / height`` after its frame's time: the per-frame solve uses the
            rolling-shutter model (:func:`jaxresect.rolling_shutter.correct_resection`), the
            smoother the pixels moved to each frame's time, and the sync LED's row time the
            same readout.  Default 0: a global shutter.
    """
    from .io.fs import names, staged_dir
    from .resection.rolling_shutter import parse_readout

    # 0. every argument and input file, before the first stage ------------------------------
    checked = check_run_inputs(video, camera, targets, out_dir, seeds=seeds, pattern=pattern,
                               smooth=smooth, reference_frame=reference_frame, origin=origin,
                               fps=fps, interior=interior, fix=fix, robust=robust,
                               sigma_px=sigma_px, report=report, report_kwargs=report_kwargs,
                               force=force, sync_led=sync_led, readout=readout)
    settings = RunSettings(video=video, seeds=seeds, pattern=pattern, smooth=smooth,
                           reference_frame=reference_frame, fps=fps, interior=interior,
                           fix=tuple(fix), robust=robust, sigma_px=sigma_px,
                           track_options=track_options, report=report,
                           report_kwargs=report_kwargs, progress=progress,
                           readout=parse_readout(readout), shown_as=out_dir)
    with staged_dir(out_dir, force, names(*RUN_DIR_NAMES)) as stage:
        result = _run_stages(stage, checked, settings)
    final = Path(out_dir)
    result.out_dir = final
    result.paths = {k: (final / Path(v).relative_to(stage) if v is not None and
                        Path(v).is_relative_to(stage) else v) for k, v in result.paths.items()}
    return result


def check_run_inputs(video, camera, targets, out_dir, *, seeds=None, pattern=None,
                     smooth="auto", reference_frame=None, origin=None, fps=None,
                     interior="fixed", fix=(), robust=None, sigma_px=None, report=True,
                     report_kwargs=None, force=False, sync_led=None, readout=0.0):
    """Everything :func:`run_pipeline` can check before tracking, in one-line ``ValueError``:
    the numbers, the output directory, the camera, targets, seeds or pattern, the video (and
    the reference frame within it), the smoothing prior and the report's arguments and files.
    Returns the :class:`RunInputs`."""
    import jaxresect as jr

    from ._runtime.validate import check_camera, check_targets, option_number
    from .io.fs import check_output_dir, names
    from .tracking import open_frames, parse_pattern

    option_number("--fps", fps, minimum=0, strict=True)
    option_number("--sigma-px", sigma_px, minimum=0, strict=True)
    option_number("--reference", reference_frame, minimum=0, integer=True)
    from .resection.rolling_shutter import check_readout_use, parse_readout

    readout = parse_readout(readout)
    led_spec = None
    if sync_led is not None:
        from .tracking.sync import parse_led_spec

        led_spec = parse_led_spec(sync_led if isinstance(sync_led, str) else
                                  ",".join(str(v) for v in sync_led))
    if origin is not None:
        try:
            origin = [float(v) for v in origin]
        except (TypeError, ValueError):
            raise ValueError(f"argument --origin: expected X,Y,Z in metres, got {origin!r}"
                             ) from None
        if len(origin) != 3 or not np.all(np.isfinite(origin)):
            raise ValueError(f"argument --origin: expected three finite numbers X,Y,Z in "
                             f"metres, got {origin!r}")
    if interior not in ("fixed", "free"):
        raise ValueError(f"argument --interior: expected 'fixed' or 'free', got {interior!r}")
    from .resection.options import free_parameters as _free_indices

    try:
        _free_indices(interior, tuple(fix))
    except ValueError as exc:
        raise ValueError(str(exc).replace("argument 'fix'", "argument --fix")) from None
    if robust not in (None, "huber", "cauchy"):
        raise ValueError(f"argument --robust: expected 'huber' or 'cauchy', got {robust!r}")
    if smooth not in (None, "none", "auto"):
        from .smoothing.priors import prior_from_name

        prior_from_name(smooth)
    if (seeds is None) == (pattern is None):
        raise ValueError("give exactly one of --seeds (first-frame clicks) or --pattern")
    check_output_dir(out_dir, force, names(*RUN_DIR_NAMES))
    cam = camera if isinstance(camera, jr.Camera) else jr.Camera.load(camera)
    check_camera(cam, str(camera) if not isinstance(camera, jr.Camera) else "camera")
    check_readout_use(readout, cam, "given" if isinstance(camera, jr.Camera) else str(camera),
                      interior, tuple(fix))
    ids, X, target_sigmas = io.read_surveyed_targets(targets)
    check_targets(X, str(targets), interior)
    circles = io.read_target_circles(targets)
    from .budget import budget_inputs

    budget = budget_inputs(None if isinstance(camera, jr.Camera) else camera, target_sigmas,
                           targets)
    if seeds is not None and isinstance(seeds, (str, Path)):
        io.read_seeds(seeds, ids, targets)
    if pattern is not None:
        parse_pattern(pattern)
    source = open_frames(video, fps=fps)
    if (reference_frame is not None and source.count is not None
            and not source.start <= reference_frame < source.start + source.count):
        raise ValueError(f"argument --reference: frame {reference_frame} is not in the video "
                         f"(frames {source.start}..{source.start + source.count - 1})")
    if report:
        from .report import check_report_inputs

        check_report_inputs(**(report_kwargs or {}))
    led = None
    if led_spec is not None:
        from .tracking.sync import LedSampler

        led = LedSampler(*led_spec)
        source.add_tap(led)
    return RunInputs(camera=cam, ids=ids, points=X, source=source, origin=origin,
                     budget=budget, led=led, circles=circles)


def _run_stages(out: Path, inp: RunInputs, cfg: RunSettings) -> RunResult:
    """The stages of :func:`run_pipeline`, writing into ``out`` (the staging directory)."""
    import jax

    import jaxresect as jr

    from .tracking import TrackOptions, track

    cam, ids, X, source, origin = inp.camera, inp.ids, inp.points, inp.source, inp.origin
    budget, led, circles = inp.budget, inp.led, inp.circles
    video, smooth, fix, readout = cfg.video, cfg.smooth, cfg.fix, cfg.readout
    interior, robust, sigma_px, progress = cfg.interior, cfg.robust, cfg.sigma_px, cfg.progress
    timings = {}
    paths = {}
    warnings = []

    # 1. tracking -------------------------------------------------------------------------
    t0 = time.perf_counter()
    with progress_bar("tracking", progress) as update:
        tr = track(source, seeds=cfg.seeds, pattern=cfg.pattern, camera=cam, targets=(ids, X),
                   options=cfg.track_options or TrackOptions(), overlay=out / "overlay.png",
                   progress=update)
    paths["observations"] = tr.write(out / "observations.csv")
    paths["overlay"] = tr.overlay
    timings["tracking_s"] = time.perf_counter() - t0
    obs = io.read_observations(paths["observations"], ids=ids)
    frames = obs.frames
    fps_used = cfg.fps or tr.fps or io.DEFAULT_FPS

    # 2-3. DLT + vmapped adjustment (+ rolling shutter), smoothing ---------------------------
    sol = solve_observations(cam, X, obs, name=str(video), fps=fps_used, interior=interior,
                             fix=fix, robust=robust, sigma_px=sigma_px, readout=readout,
                             smooth=smooth, reference=obs.row_of(cfg.reference_frame),
                             origin=origin,
                             circles=circles, progress=progress)
    timings.update(sol.timings)
    warnings.extend(sol.warnings)
    res, smoothed, motion, times, xy = (sol.resection, sol.smoothed, sol.motion,
                                        sol.columns["time"], sol.image_points)
    cols = {k: v for k, v in sol.columns.items() if k not in ("frame", "time")}
    prior_info = None if smoothed is None else smoothed.prior_summary()
    rolling = None if sol.correction is None else sol.correction.summary()
    paths["residuals"] = io.write_residuals(out / "residuals.csv", frames, ids, res.residuals,
                                         res.outliers)
    from .tracking.timestamps import time_summary

    frame_times = time_summary(source, led, readout=sol.readout)
    warnings.extend(f"{video}: {w}" for w in frame_times["warnings"])
    if led is not None and not frame_times["sync_led"]["switches"]:
        warnings.append(f"{video}: sync LED at ({led.x:g}, {led.y:g}): no switch found")

    # 4. 6DOF table (and the uncertainty budget, when the inputs carry one) -----------------
    table = {"frame": frames, "time": times, **cols}
    budget_info = None
    if budget[2]:
        from .budget import budget_record, table_budget

        t0 = time.perf_counter()
        bcols, b = table_budget(cam, X, xy, res, budget, table, reference=motion.reference,
                                origin=origin)
        table.update(bcols)
        budget_info = budget_record(b, budget[2], frames)
        timings["budget_s"] = time.perf_counter() - t0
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
        "fix": list(fix),
        "sigma_px": sigma_px,
        "robust": robust,
        "smoothing": smooth if smooth not in (None, "none") else None,
        "prior": prior_info,
        "uncertainty_budget": budget_info,
        "frame_times": frame_times["timing"],
        "rolling_shutter": rolling,
        "eccentricity": None if sol.eccentricity is None else sol.eccentricity.summary(),
        "sync_led": frame_times.get("sync_led"),
        "rms_px_median": float(np.nanmedian(np.asarray(res.rms_px)[np.asarray(res.status) == 0]))
        if np.any(np.asarray(res.status) == 0) else None,
        "tracking": {"rows": int(np.isfinite(obs.xy[..., 0]).sum()),
                     "drops": tr.stats.get("drops", {})},
        "status_counts": {jr.Status(int(c)).name.lower(): int(n)
                          for c, n in zip(*np.unique(status, return_counts=True))},
        "warnings": warnings,
        "timings": timings,
        "devices": [str(d) for d in jax.devices()],
    }
    paths["summary"] = write_json(out / "summary.json", summary)

    # 5. report ----------------------------------------------------------------------------
    if cfg.report:
        from .report import build_report

        t0 = time.perf_counter()
        with progress_bar("report", progress, total=1) as update:
            paths["report"] = build_report(out, **{"shown_as": cfg.shown_as,
                                                   **(cfg.report_kwargs or {})})
            update("report", 1, 1)
        timings["report_s"] = time.perf_counter() - t0
        summary["timings"] = timings
        write_json(out / "summary.json", summary)
    return RunResult(out_dir=out, table=table, summary=summary, resection=res,
                     smoothed=smoothed, tracking=tr, paths=paths)

