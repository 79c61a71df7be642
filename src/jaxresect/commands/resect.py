"""``jaxresect resect``: the exterior orientation and 6DOF of every frame from an observations
file (the poses / motion table of docs/conventions.md)."""

from __future__ import annotations

import math
from pathlib import Path

from ..smoothing.prior_names import SMOOTH_CHOICES


def register(sub):
    p = sub.add_parser(
        "resect",
        help="space resection of every frame: poses, precision and 6DOF (motion table)",
        description="Solve every frame's exterior orientation from the observed targets (DLT "
                    "initial values, then the least-squares adjustment of the collinearity "
                    "equations, vmapped over the video) and write the motion table: OpenCV "
                    "pose, surge/sway/heave (m), roll/pitch/yaw (deg) relative to a reference "
                    "frame, with standard deviations.  Frames with too few visible targets get "
                    "a non-zero status and empty numbers.")
    p.add_argument("--camera", metavar="CAMERA",
                   help="camera file (.json, or OpenCV .yml/.yaml/.xml)")
    p.add_argument("--rig", metavar="RIG.yml",
                   help="instead of --camera: a rig file (jaxresect calibrate --rig); then one "
                        "--observations file per camera, rig order, paired by frame number, "
                        "and one joint adjustment per frame (docs/rig.md)")
    p.add_argument("--rig-from-video", nargs="+", metavar="CAMERA",
                   help="instead of --rig: the cameras' files (rig order), their poses "
                        "relative to camera 0 estimated from the observations themselves "
                        "(docs/rig.md); --save-rig writes the rig")
    p.add_argument("--save-rig", metavar="RIG.yml",
                   help="with --rig-from-video: write the estimated rig file")
    p.add_argument("--offsets", default=None, metavar="SECONDS,...|estimate",
                   help="with several cameras: each camera's clock offset (seconds added to its "
                        "times to give camera 0's; camera 0's is 0), or 'estimate' (from the "
                        "record, with its sigma); the cameras' frames are then paired to the "
                        "nearest time (or, with --smooth, each taken at its own time)")
    p.add_argument("--targets", required=True, metavar="TARGETS.csv", help="targets id,X,Y,Z")
    p.add_argument("--observations", required=True, nargs="+", metavar="OBS.csv",
                   help="observations frame,id,x,y[,time,...] (with --rig: one per camera)")
    p.add_argument("--out", required=True, metavar="POSES.csv", help="motion table to write")
    add_solver_arguments(p)
    p.add_argument("--smooth", nargs="?", const="auto", default="none",
                   choices=SMOOTH_CHOICES, metavar="PRIOR",
                   help="smoothing pass with a motion prior learned from the data: auto "
                        "(the default prior, constant-velocity) or one of "
                        f"{', '.join(SMOOTH_CHOICES[2:])}; the table "
                        "then holds smoothed values with posterior sigmas and the per-frame "
                        "solution as raw_* columns (default none; --smooth alone: auto)")
    p.add_argument("--readout", default=None, metavar="SECONDS|estimate",
                   help="rolling-shutter readout time top to bottom (negative: bottom to top), "
                        "or 'estimate' (from the record's motion, with its sigma): each "
                        "observation is solved at its own row's time, the frame's time (the "
                        "time column) being its first row's (default: a global shutter)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def add_solver_arguments(p, fps_help: str | None = None):
    """Options shared by ``resect`` and ``run`` (``fps_help``: what ``--fps`` means there)."""
    from ..io import DEFAULT_FPS

    p.add_argument("--fps", type=float, default=None,
                   help=fps_help or "frame rate for the time column when the observations have "
                                    f"none (default {DEFAULT_FPS})")
    p.add_argument("--reference", type=int, default=None, metavar="FRAME",
                   help="reference frame of the 6DOF (default: the first valid frame)")
    p.add_argument("--origin", default=None, metavar="X,Y,Z",
                   help="reference point of surge/sway/heave in structure coordinates, m "
                        "(e.g. the centre of gravity; default 0,0,0)")
    p.add_argument("--interior", choices=("fixed", "free"), default="fixed",
                   help="hold the interior orientation (default) or also adjust f, x0, y0")
    p.add_argument("--fix", default="", metavar="NAMES",
                   help="comma-separated parameters to hold fixed (X0,Y0,Z0,omega,phi,kappa,f,"
                        "x0,y0)")
    p.add_argument("--robust", choices=("huber", "cauchy"), default=None,
                   help="robust loss against tracking blunders (outliers are then rejected)")
    p.add_argument("--sigma-px", type=float, default=None,
                   help="a-priori pixel noise for the covariance (default: each frame's sigma0)")


def parse_origin(text):
    if text is None:
        return None
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != 3:
        raise ValueError(f"argument --origin: expected X,Y,Z in metres, got {text!r}")
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"argument --origin: expected finite X,Y,Z in metres, got {text!r}")
    return vals


def solve_options(args):
    """The solver options of ``resect`` (and ``run``) as :class:`jaxresect.pipeline.SolveOptions`,
    checked once, before any file is read (one-line ``ValueError``; the command line names
    the option)."""
    from .._runtime.numbers import option_fps
    from ..pipeline import SolveOptions
    from ..resection import AdjustmentOptions

    option_fps("--fps", args.fps)
    adjustment = AdjustmentOptions(interior=args.interior, fix=parse_fix(args.fix),
                                   robust=args.robust)
    return SolveOptions(adjustment=adjustment, sigma_px=args.sigma_px, readout=args.readout,
                        smooth=args.smooth, reference=args.reference,
                        origin=parse_origin(args.origin))


def parse_fix(text: str) -> tuple[str, ...]:
    """``--fix`` as a tuple of parameter names (empty entries dropped)."""
    return tuple(f.strip() for f in (text or "").split(",") if f.strip())


def print_eccentricity(info) -> None:
    """One line on the eccentricity correction (summary.json's ``eccentricity``; None:
    nothing)."""
    if not info:
        return
    print(f"eccentricity: {info['targets']} circular target(s) corrected, the imaged centroid "
          f"{info['rms_px']:.3f} px RMS (at most {info['max_px']:.3f} px) from the centre's "
          f"image")


def print_rolling_shutter(info) -> None:
    """One line on the rolling-shutter correction (summary.json's ``rolling_shutter``)."""
    if not info or not info["readout_s"]:  # none, or an estimate not told apart from 0 (a
        return                               # warning says so)
    ro = 1e3 * info["readout_s"]
    how = (f"{ro:.2f} +- {1e3 * info['sigma_s']:.2f} ms, estimated from the record"
           if info.get("estimated") else f"{ro:.2f} ms")
    how += ", rows bottom to top" if ro < 0 else ""
    print(f"rolling shutter: readout {how}; pixels moved to their frame's time by up to "
          f"{info['max_shift_px']:.2f} px")


def check_output(path: str | Path, force: bool):
    from ..io.fs import check_writable

    check_writable(path, force)


def add_budget(table, inputs, camera, X, xy, res, motion, origin_text):
    """``table`` with the uncertainty budget's columns (and its per-DOF RMS printed) when the
    camera file has an intrinsics covariance or the targets have sX,sY,sZ; else unchanged.
    The systematic part is the per-frame resection's (smoothing does not reduce an error common
    to all frames); ``sigma_total_*`` combines it with the table's own sigmas."""
    from ..budget import table_budget
    from ..motion import DOF_NAMES

    cols, b = table_budget(camera, X, xy, res, inputs, table, reference=motion.reference,
                           origin=parse_origin(origin_text))
    if b is None:
        return table
    rows = b.table()
    print("uncertainty budget from " + "; ".join(inputs[2]) + ": systematic sigma (RMS) " +
          ", ".join(f"{d} {1000 * rows[d]['systematic']:.2f} mm" if i < 3 else
                    f"{d} {rows[d]['systematic']:.4f} deg" for i, d in enumerate(DOF_NAMES)))
    return {**table, **cols}


def run(args) -> int:
    import numpy as np

    import jaxresect as jr
    from jaxresect import io

    from .._runtime.validate import check_camera, check_targets

    check_output(args.out, args.force)      # as typed: a trailing "/" is refused
    out = Path(args.out)
    given = [f for f, v in (("--camera", args.camera), ("--rig", args.rig),
                            ("--rig-from-video", args.rig_from_video)) if v is not None]
    if len(given) != 1:
        raise ValueError("argument --camera: give --camera (one camera), --rig or "
                         "--rig-from-video (several)" + (f", not {' and '.join(given)}"
                                                         if given else ""))
    if args.save_rig is not None:
        if args.rig_from_video is None:
            raise ValueError("argument --save-rig: only with --rig-from-video")
        if Path(args.save_rig).suffix.lower() not in (".yml", ".yaml", ".xml"):
            raise ValueError(f"argument --save-rig: {args.save_rig}: expected a .yml, .yaml "
                             f"or .xml file")
        check_output(args.save_rig, args.force)
    if args.camera is None:
        return _run_rig(args, out)
    if args.offsets is not None:
        raise ValueError("argument --offsets: only with several cameras (--rig)")
    if len(args.observations) != 1:
        raise ValueError(f"argument --observations: one file with --camera, got "
                         f"{len(args.observations)} (several cameras need --rig)")
    args.observations = args.observations[0]
    options = solve_options(args)
    camera = jr.Camera.load(args.camera)
    check_camera(camera, args.camera)
    from ..resection.rolling_shutter import check_readout_use

    check_readout_use(options.readout, camera, args.camera, args.interior, parse_fix(args.fix))
    ids, X, target_sigmas = io.read_surveyed_targets(args.targets)
    check_targets(X, args.targets, args.interior)
    circles = io.read_target_circles(args.targets)
    obs = io.read_observations(args.observations, ids=ids, targets_path=args.targets)
    obs.row_of(args.reference)
    from ..budget import budget_inputs

    budget = budget_inputs(args.camera, target_sigmas, args.targets)
    from ..pipeline import solve_observations

    if options.smooth is not None and obs.time is None and args.fps is None:
        print(f"note: no time column and no --fps: the prior assumes {io.DEFAULT_FPS} fps")
    sol = solve_observations(camera, X, obs, name=args.observations,
                             fps=args.fps or io.DEFAULT_FPS, options=options, circles=circles,
                             progress=not args.no_progress)
    for w in sol.warnings:
        print(f"warning: {w}")
    res, motion, table, sm = sol.resection, sol.motion, sol.columns, sol.smoothed
    if sm is not None:
        bridged = int(np.sum(np.asarray(sm.bridged)))
        print(f"smoothing: {type(sm.prior).__name__} prior learned "
              f"({sm.prior.describe().splitlines()[1].strip()}), {bridged} frame(s) bridged")
    if sol.eccentricity is not None:
        print_eccentricity(sol.eccentricity.summary())
    if sol.correction is not None:
        print_rolling_shutter(sol.correction.summary())
    xy = sol.image_points
    table = add_budget(table, budget, camera, X, xy, res, motion, args.origin)
    io.write_table(out, table)
    status = np.asarray(res.status)
    valid = status == 0
    ref = motion.reference
    if args.reference is None and ref > 0:
        print(f"note: reference frame {int(obs.frames[ref])} (the first with a valid pose; "
              f"frame {int(obs.frames[0])} has status {int(status[0])})")
    print(f"{out}: {len(status)} frames, {int(valid.sum())} valid "
          f"({100 * valid.mean():.1f} %), median RMS "
          f"{np.nanmedian(np.asarray(res.rms_px)[valid]) if valid.any() else float('nan'):.3f} px")
    _print_invalid(status)
    return 0


def _print_invalid(status) -> None:
    """One line counting the invalid frames by status (nothing when every frame is valid)."""
    import numpy as np

    from ..status import Status

    bad = status[status != 0]
    if bad.size:
        codes, counts = np.unique(bad, return_counts=True)
        print("  invalid frames: " + ", ".join(
            f"{n} x {Status(int(c)).name.lower()}" for c, n in zip(codes, counts)))


def _run_rig(args, out: Path) -> int:
    """``--rig`` / ``--rig-from-video``: each camera's observations, paired by frame number or
    by time, or smoothed each at its own time (:func:`jaxresect.rig_pipeline
    .solve_rig_observations`)."""
    import jaxresect as jr
    from jaxresect import io

    from .._runtime.validate import check_camera
    from ..rig_pipeline import by_frame_number, solve_rig_observations, summary_lines

    solve = solve_options(args)
    if args.rig is not None:
        rig = jr.Rig.load(args.rig)
        cameras = rig.cameras
        for i, cam in enumerate(cameras):
            check_camera(cam, f"{args.rig} (camera {i})")
    else:
        if not 2 <= len(args.rig_from_video) <= 8:
            raise ValueError(f"argument --rig-from-video: 2 to 8 camera files, got "
                             f"{len(args.rig_from_video)}")
        cameras = [jr.Camera.load(p) for p in args.rig_from_video]
        for p, cam in zip(args.rig_from_video, cameras):
            check_camera(cam, p)
    if len(args.observations) != len(cameras):
        raise ValueError(f"argument --observations: {len(args.observations)} files for a rig "
                         f"of {len(cameras)} cameras (one per camera, rig order)")
    offsets = parse_offsets(args.offsets, len(cameras))
    ids, X, _ = io.read_surveyed_targets(args.targets)
    obs = [io.read_observations(p, ids=ids, targets_path=args.targets)
           for p in args.observations]
    if args.rig is None:
        rig = _rig_from_video(args, cameras, X, by_frame_number(obs)[1])
    solved = solve_rig_observations(rig, X, obs, fps=args.fps or io.DEFAULT_FPS, solve=solve,
                                    offsets=offsets)
    for line in solved.lines:
        print(line)
    for w in solved.warnings:
        print(f"warning: {w}")
    io.write_table(out, solved.columns)
    print(f"{out}: {summary_lines(solved, rig.n)}")
    _print_invalid(solved.columns["status"])
    return 0


def parse_offsets(text, n: int):
    """``--offsets``: None, ``"estimate"`` or ``(n,)`` seconds (camera 0's 0)."""
    import numpy as np

    from ..timeline import check_offsets

    if text is None:
        return None
    if text.strip().lower() == "estimate":
        return "estimate"
    try:
        values = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise ValueError(f"argument --offsets: expected {n} numbers in seconds (camera 0's 0) "
                         f"or 'estimate', got {text!r}") from None
    try:
        return check_offsets(values, n)
    except ValueError as exc:
        raise ValueError(str(exc).replace("argument 'offsets'", "argument --offsets")) from None


def _rig_from_video(args, cameras, X, pixels):
    """``--rig-from-video``: the rig estimated from the observations paired by frame number
    (and ``--save-rig``)."""
    import numpy as np

    import jaxresect as jr

    if args.offsets is not None or args.smooth != "none":
        raise ValueError("argument --rig-from-video: pairs the cameras' frames by frame number "
                         "(not with --offsets or --smooth)")
    est = jr.estimate_rig(cameras, X, pixels)
    rig = est.rig
    for i in range(1, rig.n):
        T, s = np.asarray(rig.T[i]), np.asarray(rig.T_std[i])
        print(f"rig from the video ({len(est.frames)} frames, sigma0 {est.sigma0:.3f} "
              f"px): camera {i} T = {np.array2string(T, precision=4)} m +- "
              f"{np.array2string(s, precision=2)}, rotation +- "
              f"{np.degrees(np.linalg.norm(np.asarray(rig.rvec_std[i]))):.3g} deg")
    if args.save_rig is not None:
        print(f"wrote {rig.save(args.save_rig)}")
    return rig
