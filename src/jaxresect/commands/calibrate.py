"""``jaxresect calibrate``: camera intrinsics, with their covariance, from board photos or a
video of a board."""

from __future__ import annotations

import math
import sys
from pathlib import Path


def register(sub):
    p = sub.add_parser(
        "calibrate",
        help="calibrate the camera from photos or a video of a chessboard / ChArUco board",
        description="Find the board in every photo (or every --step-th video frame), keep a "
                    "well-spread subset of at most --max-views views, and solve the intrinsics "
                    "(fx fy cx cy k1 k2 p1 p2 k3 by default) and one pose per view by a JAX "
                    "bundle adjustment.  Writes an OpenCV FileStorage camera file with the "
                    "intrinsics' standard deviations and covariance and the per-view errors, "
                    "and a figure (corner coverage, per-view errors).")
    p.add_argument("inputs", nargs="+", metavar="IMAGES|VIDEO",
                   help="image files, a folder or glob of images, or a video; with --rig, "
                        "one per camera (rig order)")
    p.add_argument("--rig", action="store_true",
                   help="calibrate a rig: each input is one camera's images (a glob, a folder "
                        "or a video), paired by sorted name (videos: by frame); writes a rig "
                        "file with every camera's intrinsics and its pose relative to camera 0")
    p.add_argument("--pattern", required=True, metavar="SPEC",
                   help="chessboard:COLSxROWS (inner corners) | charuco:DICT:COLSxROWS[:RATIO]")
    p.add_argument("--square", required=True, type=float, metavar="METRES",
                   help="side of one board square, metres")
    p.add_argument("--out", required=True, metavar="camera.yml",
                   help="camera file to write (.yml, .yaml or .xml)")
    p.add_argument("--figure", metavar="PATH.png",
                   help="figure to write (default: next to --out, .png)")
    p.add_argument("--max-views", type=int, default=40,
                   help="at most this many views, chosen for spread (default 40)")
    p.add_argument("--step", type=int, default=None,
                   help="video: look at every N-th frame (default: about 400 frames in all)")
    p.add_argument("--fix-aspect", action="store_true", help="keep fy / fx at 1")
    p.add_argument("--zero-tangent", action="store_true", help="p1 = p2 = 0")
    p.add_argument("--rational", action="store_true", help="also k4 k5 k6 (8 coefficients)")
    p.add_argument("--reject", type=float, default=3.0,
                   help="reject views whose RMS is above this times the median (default 3; "
                        "0 keeps all)")
    p.add_argument("--blunder", type=float, default=5.0,
                   help="leave out single corners whose residual is above this times sigma0 "
                        "and 2 px (default 5; 0 keeps all)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _check(args):
    out = Path(args.out)
    if out.suffix.lower() not in (".yml", ".yaml", ".xml"):
        raise ValueError(f"argument '--out': {out}: expected a .yml, .yaml or .xml file")
    if not out.parent.exists() and str(out.parent):
        raise ValueError(f"argument '--out': directory {out.parent} does not exist")
    if not (math.isfinite(args.square) and args.square > 0):
        raise ValueError(f"argument '--square': must be a positive length in metres, got "
                         f"{args.square}")
    if args.rig and not 2 <= len(args.inputs) <= 8:
        raise ValueError(f"argument '--rig': one input per camera, 2 to 8 cameras; got "
                         f"{len(args.inputs)}")
    if args.max_views < 3:
        raise ValueError(f"argument '--max-views': at least 3, got {args.max_views}")
    if args.step is not None and args.step < 1:
        raise ValueError(f"argument '--step': must be >= 1, got {args.step}")
    if args.reject and not args.reject > 1:
        raise ValueError(f"argument '--reject': must be 0 or > 1, got {args.reject}")
    if args.blunder and not args.blunder > 2:
        raise ValueError(f"argument '--blunder': must be 0 or > 2, got {args.blunder}")
    kind = args.pattern.partition(":")[0].strip().lower()
    if kind not in ("chessboard", "charuco"):
        raise ValueError(f"argument '--pattern': {args.pattern!r}: calibration needs a board "
                         "with a fixed layout (chessboard:COLSxROWS or "
                         "charuco:DICT:COLSxROWS[:RATIO])")
    for src in args.inputs:
        if not any(ch in src for ch in "*?[") and not Path(src).exists():
            raise ValueError(f"{src}: no such file or folder")


def _step(args) -> int:
    if args.step is not None:
        return args.step
    from ..tracking.video import IMAGE_EXTENSIONS, open_frames

    total = 0
    for src in args.inputs:
        if Path(src).is_file() and Path(src).suffix.lower() not in IMAGE_EXTENSIONS:
            total += open_frames(src).count or 0
    return max(1, total // 400)


def run(args) -> int:
    _check(args)
    if args.rig:
        return _run_rig(args)
    from .._runtime.progress import progress_bar
    from ..calibration import CalibrationOptions, calibrate
    from ..calibration.figure import plot_calibration
    from ..calibration.views import detect_views, select_views
    from ..plots import save_png

    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr))  # noqa: E731
    step = _step(args)
    with progress_bar("looking for the board",
                      enabled=not (args.quiet or args.no_progress)) as update:
        views, size, looked = detect_views(args.inputs, args.pattern, args.square, step=step,
                                           progress=update)
    say(f"board found in {len(views)} of {looked} frames"
        + (f" (every {step}th frame)" if step > 1 else ""))
    if not views:
        raise ValueError(f"{args.inputs[0]}: the board {args.pattern} was found in none of "
                         f"the {looked} frames (check --pattern: chessboard COLSxROWS counts "
                         "inner corners, charuco COLSxROWS squares)")
    if len(views) < 3:
        raise ValueError(f"{args.inputs[0]}: the board {args.pattern} was found in only "
                         f"{len(views)} of {looked} frames; at least 3 views are needed "
                         "(photograph it from several angles)")
    obj = [v.object_points for v in views]
    img = [v.image_points for v in views]
    keep = select_views(obj, img, size, args.max_views)
    if len(keep) < len(views):
        say(f"kept {len(keep)} well-spread views of {len(views)}")
    options = CalibrationOptions(fix_aspect=args.fix_aspect, zero_tangent=args.zero_tangent,
                                 rational=args.rational, reject=args.reject or None,
                                 blunder=args.blunder or None)
    cal = calibrate([obj[i] for i in keep], [img[i] for i in keep], size, options=options,
                    view_names=[views[i].name for i in keep])
    out = cal.save(args.out, pattern=args.pattern, square_size=args.square)
    fig_path = Path(args.figure) if args.figure else out.with_suffix(".png")
    save_png(plot_calibration(cal), fig_path)
    if not args.quiet:
        print(cal.summary())
        print(f"wrote {out} and {fig_path}")
    return 0


def _run_rig(args) -> int:
    """``--rig``: each camera's views found, paired by position, one joint adjustment."""
    from .._runtime.progress import progress_bar
    from ..calibration import CalibrationOptions
    from ..calibration.rig import calibrate_rig
    from ..calibration.views import detect_views

    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr))  # noqa: E731
    found, sizes = [], []
    for i, src in enumerate(args.inputs):
        with progress_bar(f"camera {i}: looking for the board",
                          enabled=not (args.quiet or args.no_progress)) as update:
            views, size, looked = detect_views(src, args.pattern, args.square,
                                               step=args.step or 1, progress=update)
        say(f"camera {i}: board found in {len(views)} of {looked} frames of {src}")
        if len(views) < 3:
            raise ValueError(f"{src}: the board {args.pattern} was found in {len(views)} "
                             f"frames; each camera needs at least 3 views")
        found.append({v.position: v for v in views})
        sizes.append(size)
    positions = sorted(set().union(*found))
    both = [p for p in positions if sum(p in f for f in found) >= 2]
    say(f"{len(positions)} views, {len(both)} seen by two cameras or more")
    obj = [[f[p].object_points if p in f else None for p in positions] for f in found]
    img = [[f[p].image_points if p in f else None for p in positions] for f in found]
    names = [next(f[p].name for f in found if p in f) for p in positions]
    options = CalibrationOptions(fix_aspect=args.fix_aspect, zero_tangent=args.zero_tangent,
                                 rational=args.rational, reject=args.reject or None,
                                 blunder=args.blunder or None)
    cal = calibrate_rig(obj, img, sizes, options=options, view_names=names)
    out = cal.save(args.out, pattern=args.pattern, square_size=args.square)
    if not args.quiet:
        print(cal.summary())
        print(f"wrote {out}")
    return 0
