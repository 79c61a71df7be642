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

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import jax
import numpy as np

from . import __version__, io
from ._runtime.numbers import option_fps, option_number
from ._runtime.progress import progress_bar
from ._runtime.validate import (
    check_camera,
    check_resect_inputs,
    check_targets,
    status_breakdown,
)
from .budget import budget_inputs, budget_record, table_budget
from .camera import Camera
from .io.fs import check_output_dir, names, staged_dir
from .io.json import write_json
from .report import ReportOptions, build_report, check_report_inputs
from .resection import AdjustmentOptions, resect
from .resection.eccentricity import correct_eccentricity
from .resection.rolling_shutter import (
    check_readout_use,
    correct_resection,
    parse_readout,
    smooth_corrected,
)
from .resection.systematic import systematic_residuals
from .smoothing.priors import prior_from_name
from .smoothing.result import SmoothOptions
from .status import Status
from .tracking import TrackOptions, open_frames, parse_pattern, track
from .tracking.sync import LedSampler, parse_led_spec
from .tracking.timestamps import time_summary

__all__ = ["PIPELINE_FILES", "RunInputs", "RunOptions", "RunResult", "SolveOptions", "Solved",
           "check_run_inputs", "run_pipeline", "solve_observations", "write_residuals"]

write_residuals = io.write_residuals
"""``residuals.csv``'s writer lives in :mod:`jaxresect.io`; the name stays."""

PIPELINE_FILES = ("observations.csv", "motion.csv", "residuals.csv", "summary.json",
                  "overlay.png", "report.html")
"""The files a run directory holds (plus ``figures/`` and ``analysis.json`` of the report)."""

RUN_DIR_NAMES = (*PIPELINE_FILES, "figures", "analysis.json", "motion.npz", "motion.mat")
"""Everything a run directory may hold: ``--force`` replaces a directory of only these whole,
and refuses one that holds anything else (the user's own files)."""


@dataclass(frozen=True)
class SolveOptions:
    """How observations become the motion table (the chain of ``run``, ``resect`` and
    ``demo``: :func:`solve_observations`), checked once when made: one-line ``ValueError``
    naming the field (the command line names its option)."""

    adjustment: AdjustmentOptions = AdjustmentOptions()
    """The per-frame adjustment's options (``interior``, ``fix``, ``robust``, ...)."""
    sigma_px: float | None = None
    """A-priori pixel noise (default: each frame's sigma0; the smoother's: their pool)."""
    readout: float | str = 0.0
    """Rolling-shutter readout time top to bottom (s; negative: bottom to top), or
    ``"estimate"``; 0: a global shutter."""
    smooth: str | None = None
    """``None``/``"none"`` (per-frame values only), ``"auto"`` (the smoother's default
    learned prior) or a prior name (:func:`jaxresect.priors.prior_from_name`)."""
    reference: int | None = None
    """The 6DOF's reference: a video frame number (default: the first valid frame)."""
    origin: tuple[float, float, float] | None = None
    """Reference point of surge/sway/heave (structure coordinates, m)."""

    def __post_init__(self):
        if not isinstance(self.adjustment, AdjustmentOptions):
            raise ValueError(f"argument 'adjustment': expected jaxresect.AdjustmentOptions, got "
                             f"{type(self.adjustment).__name__}")
        option_number("'sigma_px'", self.sigma_px, minimum=0, strict=True)
        object.__setattr__(self, "readout", parse_readout(self.readout, "'readout'"))
        if self.smooth == "none":
            object.__setattr__(self, "smooth", None)
        if self.smooth not in (None, "auto"):
            prior_from_name(self.smooth)
        ref = self.reference
        if ref is not None and (isinstance(ref, bool) or not isinstance(ref, (int, np.integer))
                                or ref < 0):
            raise ValueError(f"argument 'reference': a frame number, at least 0, got {ref!r}")
        if self.origin is not None:
            try:
                origin = tuple(float(v) for v in self.origin)
            except (TypeError, ValueError):
                raise ValueError(f"argument 'origin': expected X,Y,Z in metres, got "
                                 f"{self.origin!r}") from None
            if len(origin) != 3 or not all(math.isfinite(v) for v in origin):
                raise ValueError(f"argument 'origin': expected three finite numbers X,Y,Z in "
                                 f"metres, got {self.origin!r}")
            object.__setattr__(self, "origin", origin)
        if self.readout and (self.adjustment.interior != "fixed" or self.adjustment.fix):
            raise ValueError("argument 'readout': the rolling-shutter model solves the six pose "
                             "parameters (not with --interior free or --fix)")


@dataclass(frozen=True)
class RunOptions:
    """What :func:`run_pipeline` does besides solving (checked once when made)."""

    seeds: str | Path | None = None
    """First-frame clicks ``id,x,y`` (a file), or ..."""
    pattern: str | None = None
    """... a coded pattern (``chessboard:9x6``, ``aruco:DICT``, ``charuco:...``): exactly one."""
    fps: float | None = None
    """Frame-rate override (default: the video's)."""
    solve: SolveOptions = SolveOptions(smooth="auto")
    """The chain from observations to the motion table."""
    track: TrackOptions = TrackOptions()
    """The tracker's options."""
    report: ReportOptions | None = ReportOptions()
    """The report's options (``None``: no ``report.html``)."""
    sync_led: str | tuple | None = None
    """``(x, y, r)`` pixels or ``"X,Y,R"``: find the switches of a sync LED in that disc to a
    fraction of a frame (:mod:`jaxresect.tracking.sync`), written to ``summary.json``'s
    ``sync_led`` and the report."""

    def __post_init__(self):
        if (self.seeds is None) == (self.pattern is None):
            raise ValueError("give exactly one of --seeds (first-frame clicks) or --pattern")
        option_fps("'fps'", self.fps)
        if not isinstance(self.solve, SolveOptions):
            raise ValueError(f"argument 'solve': expected SolveOptions, got "
                             f"{type(self.solve).__name__}")
        if self.report is not None and not isinstance(self.report, ReportOptions):
            raise ValueError(f"argument 'report': expected jaxresect.ReportOptions or None, got "
                             f"{type(self.report).__name__}")
        if self.pattern is not None:
            parse_pattern(self.pattern)
        if self.sync_led is not None:
            spec = self.sync_led
            parse_led_spec(spec if isinstance(spec, str) else ",".join(str(v) for v in spec))

    @property
    def led_spec(self):
        """The sync LED's ``(x, y, r)``, or None."""
        if self.sync_led is None:
            return None
        spec = self.sync_led
        return parse_led_spec(spec if isinstance(spec, str) else ",".join(str(v) for v in spec))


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


@dataclass
class Solved:
    """What :func:`solve_observations` produced: the chain from observations to the table.

    Attributes:
        resection: the final per-frame solve (with a rolling shutter: of the pixels moved to
            each frame's time).
        global_shutter: the global-shutter per-frame solve (``resection`` without a readout;
            after the eccentricity correction).
        correction: the :class:`~jaxresect.resection.rolling_shutter.Correction` (None without a
            readout).
        eccentricity: the :class:`~jaxresect.resection.eccentricity.EccentricityCorrection` (None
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
    systematic: object = None
    """The :class:`~jaxresect.resection.systematic.Systematic` test of the residuals."""


def solve_observations(camera, object_points, obs, *, name: str, fps: float,
                       options: SolveOptions | None = None, circles=None,
                       progress: bool = True) -> Solved:
    """Observations to the motion table: the one chain of ``run``, ``resect`` and ``demo``.

    The DLT and vmapped adjustment of every frame (:func:`jaxresect.resect`); with the
    targets' ``circles`` (:class:`~jaxresect.io.targets.TargetCircles`) the eccentricity correction
    (:func:`jaxresect.resection.eccentricity.correct_eccentricity`: every later stage sees the
    corrected pixels); with a ``readout`` the rolling-shutter correction
    (:func:`jaxresect.resection.rolling_shutter.correct_resection`); with ``smooth`` the
    smoothing pass (:func:`jaxresect.resection.rolling_shutter.smooth_corrected`, which is
    :func:`jaxresect.smoothing.smooth_resection` without a readout); then the 6DOF relative
    to ``reference`` about ``origin``, and the table's columns (``options``:
    :class:`SolveOptions`).  ``obs`` is :class:`jaxresect.io.Observations`; its times come from
    its ``time`` column, else ``fps``.  ``name`` (the video or the file) starts the one-line
    error when no frame has a valid pose.
    """
    opts = SolveOptions() if options is None else options
    adj, sigma_px = opts.adjustment, opts.sigma_px
    check_resect_inputs(camera, object_points, obs.xy, sigma_px=sigma_px)
    reference = obs.row_of(opts.reference)
    times = obs.times(fps)
    timings, warnings = {}, []
    t0 = time.perf_counter()
    with progress_bar("resection", progress, total=len(obs.frames)) as update:
        res = resect(camera, object_points, obs.xy, sigma_px=sigma_px, options=adj,
                     progress=update)
        jax.block_until_ready(res.R)
    timings["resection_s"] = time.perf_counter() - t0
    if not np.any(np.asarray(res.status) == 0):
        raise ValueError(f"{name}: no frame has a valid pose ({status_breakdown(res.status)})")
    pixels, ecc = obs.xy, None
    if circles is not None and circles.known.any():
        t0 = time.perf_counter()
        with progress_bar("eccentricity", progress, total=len(obs.frames)) as update:
            ecc = correct_eccentricity(camera, object_points, obs.xy, res, circles,
                                       sigma_px=sigma_px, options=adj, progress=update)
            jax.block_until_ready(ecc.resection.R)
        res, pixels = ecc.resection, ecc.image_points
        timings["eccentricity_s"] = time.perf_counter() - t0
    corr = None
    if opts.readout:
        t0 = time.perf_counter()
        with progress_bar("rolling shutter", progress, total=len(obs.frames)) as update:
            # the neighbours' velocity: frames stay independent; with smoothing to follow,
            # smooth_corrected repeats it with the smoothed trajectory's derivatives
            corr = correct_resection(camera, object_points, pixels, res, times, opts.readout,
                                     adjustment=adj, sigma_px=sigma_px, progress=update)
            jax.block_until_ready(corr.resection.R)
        warnings.extend(f"{name}: {w}" for w in corr.warnings)
        timings["rolling_shutter_s"] = time.perf_counter() - t0
    smoothed = None
    if opts.smooth is not None:
        t0 = time.perf_counter()
        with progress_bar("smoothing", progress) as update:
            # with a rolling shutter: the moved pixels, then again with the smoothed velocity
            smoothed, corr = smooth_corrected(
                camera, object_points, pixels, res if corr is None else corr, times, fps=fps,
                prior=opts.smooth, sigma_px=sigma_px,
                options=SmoothOptions(robust=adj.robust, devices=adj.devices),
                progress=update)
        timings["smoothing_s"] = time.perf_counter() - t0
    final = res if corr is None else corr.resection
    # smoothed values and posterior sigmas, then the per-frame solution (raw_*) referred to
    # the same reference pose
    table_of = final if smoothed is None else smoothed
    motion = table_of.motion(reference=reference, origin=opts.origin)
    cols = table_of.columns(motion)
    used = pixels if corr is None else corr.image_points
    # a wrong camera model or wrong targets: a residual pattern common to every frame
    ok = np.asarray(final.status) == 0
    k = int(np.flatnonzero(ok)[len(np.flatnonzero(ok)) // 2])      # a valid frame's pose
    systematic = systematic_residuals(camera, np.asarray(object_points).reshape(-1, 3)
                                      if np.ndim(object_points) == 2 else
                                      np.asarray(object_points)[k],
                                      np.asarray(final.R[k]), np.asarray(final.t[k]), used,
                                      final.residuals, ok)
    if systematic.warning() is not None:
        warnings.append(f"{name}: {systematic.warning()}")
    return Solved(resection=final, global_shutter=res, correction=corr, eccentricity=ecc,
                  smoothed=smoothed, motion=motion,
                  columns={"frame": obs.frames, "time": times, **cols},
                  image_points=used, readout=0.0 if corr is None else corr.readout,
                  timings=timings, warnings=warnings, systematic=systematic)


def report_stage(out: Path, report: ReportOptions, shown_as, progress: bool,
                 summary: dict) -> Path:
    """A run's last stage: ``report.html`` of the run directory ``out`` (the staging one;
    ``shown_as`` its name on the page), its time added to ``summary.json``'s timings."""
    t0 = time.perf_counter()
    with progress_bar("report", progress, total=1) as update:
        path = build_report(out, report, shown_as=shown_as)
        update("report", 1, 1)
    summary.setdefault("timings", {})["report_s"] = time.perf_counter() - t0
    write_json(out / "summary.json", summary)
    return path


def run_pipeline(video, camera, targets, out_dir, *, options: RunOptions | None = None,
                 force: bool = False, progress: bool = True) -> RunResult:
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
        options: :class:`RunOptions`: where the targets are (``seeds`` or ``pattern``), the
            frame rate, the chain from observations to the motion table (``solve``:
            :class:`SolveOptions`; its readout also sets the sync LED's row time), the
            tracker's and the report's options, a sync LED.
        force: replace an existing run directory.
        progress: progress bars per stage.
    """
    if options is None:
        raise ValueError("argument 'options': a run needs RunOptions(seeds=...) or "
                         "RunOptions(pattern=...)")
    # 0. every argument and input file, before the first stage ------------------------------
    checked = check_run_inputs(video, camera, targets, out_dir, options, force)
    with staged_dir(out_dir, force, names(*RUN_DIR_NAMES)) as stage:
        result = _run_stages(stage, checked, options, video, out_dir, progress)
    final = Path(out_dir)
    result.out_dir = final
    result.paths = {k: (final / Path(v).relative_to(stage) if v is not None and
                        Path(v).is_relative_to(stage) else v) for k, v in result.paths.items()}
    return result


def check_run_inputs(video, camera, targets, out_dir, options: RunOptions,
                     force: bool = False) -> RunInputs:
    """Everything :func:`run_pipeline` can check before tracking, in one-line ``ValueError``:
    the output directory, the camera, targets, seeds or pattern, the video (and the reference
    frame within it) and the report's files (the options checked themselves when made).
    Returns the :class:`RunInputs`."""
    solve = options.solve
    check_output_dir(out_dir, force, names(*RUN_DIR_NAMES))
    cam = camera if isinstance(camera, Camera) else Camera.load(camera)
    check_camera(cam, str(camera) if not isinstance(camera, Camera) else "camera")
    check_readout_use(solve.readout, cam,
                      "given" if isinstance(camera, Camera) else str(camera),
                      solve.adjustment.interior, solve.adjustment.fix)
    ids, X, target_sigmas = io.read_surveyed_targets(targets)
    check_targets(X, str(targets), solve.adjustment.interior)
    circles = io.read_target_circles(targets)
    budget = budget_inputs(None if isinstance(camera, Camera) else camera, target_sigmas,
                           targets)
    if options.seeds is not None and isinstance(options.seeds, (str, Path)):
        io.read_seeds(options.seeds, ids, targets)
    source = open_frames(video, fps=options.fps)
    ref = solve.reference
    if (ref is not None and source.count is not None
            and not source.start <= ref < source.start + source.count):
        raise ValueError(f"argument --reference: frame {ref} is not in the video "
                         f"(frames {source.start}..{source.start + source.count - 1})")
    if options.report is not None:
        check_report_inputs(options.report)
    led = None
    if options.led_spec is not None:
        led = LedSampler(*options.led_spec)
        source.add_tap(led)
    return RunInputs(camera=cam, ids=ids, points=X, source=source,
                     origin=None if solve.origin is None else list(solve.origin),
                     budget=budget, led=led, circles=circles)


def _run_stages(out: Path, inp: RunInputs, cfg: RunOptions, video, shown_as,
                progress: bool) -> RunResult:
    """The stages of :func:`run_pipeline`, writing into ``out`` (the staging directory;
    ``shown_as``: the run directory as the report names it)."""
    cam, ids, X, source, origin = inp.camera, inp.ids, inp.points, inp.source, inp.origin
    budget, led, circles = inp.budget, inp.led, inp.circles
    solve = cfg.solve
    adj = solve.adjustment
    timings = {}
    paths = {}
    warnings = []

    # 1. tracking -------------------------------------------------------------------------
    t0 = time.perf_counter()
    with progress_bar("tracking", progress) as update:
        tr = track(source, seeds=cfg.seeds, pattern=cfg.pattern, camera=cam, targets=(ids, X),
                   options=cfg.track, overlay=out / "overlay.png", progress=update)
    paths["observations"] = tr.write(out / "observations.csv")
    paths["overlay"] = tr.overlay
    timings["tracking_s"] = time.perf_counter() - t0
    obs = io.read_observations(paths["observations"], ids=ids)
    frames = obs.frames
    fps_used = cfg.fps or tr.fps or io.DEFAULT_FPS

    # 2-3. DLT + vmapped adjustment (+ rolling shutter), smoothing ---------------------------
    sol = solve_observations(cam, X, obs, name=str(video), fps=fps_used, options=solve,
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
    frame_times = time_summary(source, led, readout=sol.readout)
    warnings.extend(f"{video}: {w}" for w in frame_times["warnings"])
    if led is not None and not frame_times["sync_led"]["switches"]:
        warnings.append(f"{video}: sync LED at ({led.x:g}, {led.y:g}): no switch found")

    # 4. 6DOF table (and the uncertainty budget, when the inputs carry one) -----------------
    table = {"frame": frames, "time": times, **cols}
    budget_info = None
    if budget[2]:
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
        "jaxresect": __version__,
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
        "interior": adj.interior,
        "fix": list(adj.fix),
        "sigma_px": solve.sigma_px,
        "robust": None if adj.robust is None else adj.robust.name,
        "smoothing": solve.smooth,
        "prior": prior_info,
        "uncertainty_budget": budget_info,
        "frame_times": frame_times["timing"],
        "rolling_shutter": rolling,
        "eccentricity": None if sol.eccentricity is None else sol.eccentricity.summary(),
        "systematic_residuals": None if sol.systematic is None else sol.systematic.as_dict(),
        "sync_led": frame_times.get("sync_led"),
        "rms_px_median": float(np.nanmedian(np.asarray(res.rms_px)[np.asarray(res.status) == 0]))
        if np.any(np.asarray(res.status) == 0) else None,
        "tracking": {"rows": int(np.isfinite(obs.xy[..., 0]).sum()),
                     "drops": tr.stats.get("drops", {})},
        "status_counts": {Status(int(c)).name.lower(): int(n)
                          for c, n in zip(*np.unique(status, return_counts=True))},
        "warnings": warnings,
        "timings": timings,
        "devices": [str(d) for d in jax.devices()],
    }
    paths["summary"] = write_json(out / "summary.json", summary)

    # 5. report ----------------------------------------------------------------------------
    if cfg.report is not None:
        paths["report"] = report_stage(out, cfg.report, shown_as, progress, summary)
    return RunResult(out_dir=out, table=table, summary=summary, resection=res,
                     smoothed=smoothed, tracking=tr, paths=paths)

