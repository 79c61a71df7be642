"""``jaxresect run``: the whole job on a video (tracking, resection, smoothing, 6DOF, report)."""

from __future__ import annotations

from ..smoothing.prior_names import SMOOTH_CHOICES


def register(sub):
    from .resect import add_solver_arguments

    p = sub.add_parser(
        "run",
        help="the whole job: track, resect, smooth and report the 6DOF of a video",
        description="Track the targets through VIDEO, solve every frame's exterior orientation "
                    "(DLT + vmapped least-squares adjustment), smooth the trajectory with a "
                    "motion prior, and write observations.csv, motion.csv (the motion table), "
                    "residuals.csv, summary.json, overlay.png and report.html into DIR.")
    p.add_argument("video", metavar="VIDEO", nargs="+",
                   help="video file, image folder, or glob of images (with --rig: one per "
                        "camera, rig order)")
    p.add_argument("--camera", metavar="CAM", help="camera file")
    p.add_argument("--rig", metavar="RIG.yml",
                   help="instead of --camera: a rig file (jaxresect calibrate --rig) and one "
                        "VIDEO per camera; every camera tracked, the frames on camera 0's clock "
                        "(docs/rig.md)")
    p.add_argument("--offsets", default=None, metavar="SECONDS,...|estimate",
                   help="with --rig: each camera's clock offset (seconds added to its time "
                        "stamps to give camera 0's; camera 0's is 0), or 'estimate'")
    p.add_argument("--targets", required=True, metavar="TARGETS.csv", help="targets id,X,Y,Z")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--seeds", metavar="SEEDS.csv", nargs="+",
                     help="first-frame clicks id,x,y (with --rig: one per camera)")
    src.add_argument("--pattern", metavar="SPEC",
                     help="chessboard:COLSxROWS | aruco:DICT | charuco:DICT:COLSxROWS[:RATIO]")
    p.add_argument("--out", required=True, metavar="DIR", help="run directory to write")
    p.add_argument("--smooth", choices=SMOOTH_CHOICES, default="auto",
                   help="motion prior of the smoothing pass (default auto: the smoother's "
                        "default, parameters learned from the data; none: per-frame values)")
    add_solver_arguments(p, fps_help="frame rate (default: the video's)")
    p.add_argument("--period", type=float, default=None,
                   help="wave period (s) for the report's harmonic analysis")
    p.add_argument("--sensor", metavar="TS.csv", default=None,
                   help="independent sensor (total station time,X,Y,Z) to compare against")
    p.add_argument("--sync-led", metavar="X,Y,R", default=None,
                   help="find the switches of a sync LED in this disc (pixels), to a fraction "
                        "of a frame; written to summary.json and the report")
    p.add_argument("--readout", default=None, metavar="SECONDS|estimate",
                   help="rolling-shutter readout time top to bottom (negative: bottom to top), "
                        "or 'estimate' (from the "
                        "record's motion, with its sigma): each observation is then solved "
                        "at its own row's time, and the sync LED's row too (default: a "
                        "global shutter)")
    p.add_argument("--no-report", action="store_true", help="skip report.html")
    p.add_argument("--force", action="store_true", help="overwrite a non-empty DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args) -> int:
    import sys
    from pathlib import Path

    from ..pipeline import RunOptions, run_pipeline
    from ..report import ReportOptions
    from .resect import print_eccentricity, print_rolling_shutter, solve_options

    if (args.camera is None) == (args.rig is None):
        raise ValueError("argument --camera: give --camera (one camera) or --rig (several)")
    if args.rig is not None:
        return _run_rig(args)
    if args.offsets is not None:
        raise ValueError("argument --offsets: only with several cameras (--rig)")
    if len(args.video) != 1:
        raise ValueError(f"argument VIDEO: one video with --camera, got {len(args.video)} "
                         f"(several cameras need --rig)")
    args.video = args.video[0]
    if args.seeds is not None:
        if len(args.seeds) != 1:
            raise ValueError(f"argument --seeds: one file with --camera, got {len(args.seeds)}")
        args.seeds = args.seeds[0]
    if not Path(args.video).exists() and not any(c in args.video for c in "*?["):
        raise ValueError(f"{args.video}: video not found")
    solve = solve_options(args)
    report = None if args.no_report else ReportOptions(period=args.period,
                                                       sensor=args.sensor or None)
    options = RunOptions(seeds=args.seeds, pattern=args.pattern, fps=args.fps, solve=solve,
                         report=report, sync_led=args.sync_led)
    result = run_pipeline(args.video, args.camera, args.targets, args.out, options=options,
                          force=args.force, progress=not args.no_progress)
    s = result.summary
    for w in s.get("warnings", []):
        print(f"warning: {w}", file=sys.stderr)
    if args.reference is None and s.get("reference_frame") not in (None, s["first_frame"]):
        print(f"note: reference frame {s['reference_frame']} (the first with a valid pose; "
              f"frame {s['first_frame']} has none)")
    print(f"{result.out_dir}: {s['n_frames']} frames, {100 * s['valid_fraction']:.1f} % with a "
          f"valid pose; motion table {result.paths['motion']}")
    print_eccentricity(s.get("eccentricity"))
    print_rolling_shutter(s.get("rolling_shutter"))
    for sw in (s.get("sync_led") or {}).get("switches", []):
        print(f"sync LED {sw['direction']} at {sw['time']:.4f} s (+- {sw['sigma'] * 1e3:.2f} "
              f"ms, frame {sw['frame']})")
    if "report" in result.paths:
        print(f"report: {result.paths['report']}")
    return 0


def _run_rig(args) -> int:
    """``run --rig``: every camera's video tracked, solved together
    (:func:`jaxresect.rig_pipeline.run_rig_pipeline`)."""
    import sys

    from ..report import ReportOptions
    from ..rig_pipeline import RigRunOptions, run_rig_pipeline
    from .resect import parse_offsets, solve_options

    if args.sync_led is not None:
        raise ValueError("argument --sync-led: not with several cameras yet (use --offsets "
                         "estimate: the offsets from the record itself)")
    solve = solve_options(args)
    report = None if args.no_report else ReportOptions(period=args.period,
                                                       sensor=args.sensor or None)
    from ..rig import Rig

    rig = Rig.load(args.rig)
    options = RigRunOptions(seeds=args.seeds, pattern=args.pattern, fps=args.fps,
                            offsets=parse_offsets(args.offsets, rig.n), solve=solve,
                            report=report)
    result = run_rig_pipeline(args.video, args.rig, args.targets, args.out, options=options,
                              force=args.force, progress=not args.no_progress)
    s = result.summary
    for line in s["notes"]:
        print(line)
    for w in s["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    for i, c in enumerate(s["cameras"]):
        rms = "-" if c["rms_px_median"] is None else f"{c['rms_px_median']:.3f} px"
        print(f"camera {i}: {c['frames']} frames of {c['video']}, "
              f"{100 * c['coverage']:.1f} % with 4 targets or more, median RMS {rms}")
    print(f"{result.out_dir}: {s['n_frames']} {s['rows']}, {100 * s['valid_fraction']:.1f} % "
          f"with a valid pose; motion table {result.paths['motion']}")
    if "report" in result.paths:
        print(f"report: {result.paths['report']}")
    return 0
