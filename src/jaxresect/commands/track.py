"""``jaxresect track``: find the targets in every frame of a video, to sub-pixel precision."""

from __future__ import annotations

import contextlib
import warnings


def register(sub):
    p = sub.add_parser(
        "track",
        help="track targets through a video and write the observations file",
        description="Track circular targets or natural features from first-frame clicks "
                    "(--seeds), or detect a chessboard / ArUco / ChArUco pattern in every frame "
                    "(--pattern), and write OBS.csv (frame,id,x,y,time,quality; a target that is "
                    "not seen in a frame has no row there).  With --camera and --targets, lost "
                    "targets are re-acquired through the pose of the others and gross outliers "
                    "are rejected by their residual.")
    p.add_argument("video", metavar="VIDEO", help="video file, image folder, or glob of images")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--seeds", metavar="SEEDS.csv", help="first-frame clicks id,x,y")
    src.add_argument("--pattern", metavar="SPEC",
                     help="chessboard:COLSxROWS | aruco:DICT | charuco:DICT:COLSxROWS[:RATIO]")
    p.add_argument("--camera", metavar="CAM", help="camera file (.json, .yml, .xml)")
    p.add_argument("--targets", metavar="TARGETS.csv", help="targets id,X,Y,Z (with --camera)")
    p.add_argument("--out", required=True, metavar="OBS.csv", help="observations file to write")
    p.add_argument("--kind", choices=("circle", "natural"), default="circle",
                   help="what the seeds mark: circular targets (default) or natural features")
    p.add_argument("--polarity", choices=("auto", "light", "dark"), default="auto",
                   help="circular targets: light on dark, dark on light, or auto (default)")
    p.add_argument("--start", type=int, default=0, help="first frame (0-based, default 0)")
    p.add_argument("--stop", type=int, default=None, help="stop before this frame")
    p.add_argument("--fps", type=float, default=None,
                   help="frame rate: times index/fps (default: the container's time stamps)")
    p.add_argument("--times", metavar="TIMES.csv",
                   help="frame times frame,time (seconds), e.g. for an image sequence")
    p.add_argument("--sync-led", metavar="X,Y,R",
                   help="find the switches of a sync LED in this disc (pixels), to a fraction "
                        "of a frame; written to OBS.timing.json")
    p.add_argument("--readout", type=float, default=0.0, metavar="SECONDS",
                   help="rolling-shutter readout time top to bottom, negative bottom to top "
                        "(the sync LED's row time; default 0)")
    p.add_argument("--overlay", metavar="PATH",
                   help="annotated video (.avi, .mp4) or contact sheet (.png, .jpg)")
    p.add_argument("--search", type=float, default=6.0,
                   help="px a target may be from its prediction (default 6)")
    p.add_argument("--seed-radius", type=float, default=8.0,
                   help="px a target may be from its click (default 8)")
    p.add_argument("--max-residual", type=float, default=2.0,
                   help="px: residual against the pose above which an observation is an "
                        "outlier (default 2)")
    p.add_argument("--min-quality", type=float, default=0.0,
                   help="drop observations of lower quality (0..1, default 0)")
    p.add_argument("--no-reacquire", action="store_true",
                   help="do not look for a target again once it is lost")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--force", action="store_true",
                   help="overwrite an existing OBS.csv (and --overlay)")
    p.set_defaults(func=run)


@contextlib.contextmanager
def _progress(enabled: bool, label: str):
    if not enabled:
        yield None
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    with Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                  transient=False) as bar:
        task = bar.add_task(label, total=None)

        def update(stage, done, total):
            bar.update(task, completed=done, total=total)

        yield update


def run(args) -> int:
    from pathlib import Path

    from ..io.fs import check_writable
    from ..tracking import TrackOptions, open_frames, track

    out = Path(args.out)
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"argument '--out': {out}: directory {parent} does not exist")
    check_writable(args.out, force=args.force)      # as typed: a trailing "/" is refused
    if args.overlay:
        check_writable(args.overlay, force=args.force)
    if args.pattern and args.kind != "circle":
        raise ValueError("argument '--kind': applies to --seeds only, not to --pattern")
    opts = TrackOptions(kind=args.kind, polarity=args.polarity, search=args.search,
                        seed_radius=args.seed_radius, max_residual=args.max_residual,
                        min_quality=args.min_quality, reacquire=not args.no_reacquire)
    if not (abs(args.readout) < 1):
        raise ValueError(f"argument '--readout': seconds in (-1, 1) (negative: rows read bottom "
                         f"to top), got {args.readout}")
    from .._runtime.numbers import option_fps

    option_fps("--fps", args.fps)
    if args.fps is not None and args.times is not None:
        raise ValueError("argument '--times': not with --fps (give one)")
    source = open_frames(args.video, start=args.start, stop=args.stop, fps=args.fps,
                         times=args.times)
    led = None
    if args.sync_led:
        from ..tracking.sync import LedSampler, parse_led_spec

        led = LedSampler(*parse_led_spec(args.sync_led))
        source.add_tap(led)
    with _progress(not args.no_progress, "tracking") as progress, warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # printed below from res.stats
        res = track(source, seeds=args.seeds, pattern=args.pattern, camera=args.camera,
                    targets=args.targets, options=opts, overlay=args.overlay, progress=progress)
    res.write(out)
    summary = res.summary()
    rows = sum(s[1] for s in summary)
    F = len(res.frames)
    weak = [f"{tid} {k}/{n}" for tid, k, n in summary if k < 0.99 * n]
    msg = (f"tracked {len(summary)} targets over {F} frames: {rows} observations written to "
           f"{out}")
    if res.time is None:
        msg += " (no frame rate: no time column; give --fps)"
    print(msg)
    if weak:
        print("seen in fewer than 99% of the frames: " + ", ".join(weak))
    if res.stats.get("drops"):
        print("dropped target-frames by reason: " + ", ".join(
            f"{k} {v}" for k, v in sorted(res.stats["drops"].items(), key=lambda kv: -kv[1])))
    for w in res.stats.get("warnings", ()):
        print(f"warning: {w}")
    if res.overlay is not None:
        print(f"overlay: {res.overlay}")
    _report_time(source, led, out, args.readout)
    return 0


def _report_time(source, led, out, readout: float) -> None:
    """Warnings on the frame times, the sync LED's switches, and ``OBS.timing.json``."""
    from ..io.json import write_json
    from ..tracking.timestamps import time_summary

    doc = time_summary(source, led, readout=readout)
    for line in doc.pop("warnings"):
        print(f"warning: {line}")
    for s in doc.get("sync_led", {}).get("switches", []):
        print(f"sync LED {s['direction']} at {s['time']:.4f} s (+- {s['sigma'] * 1e3:.2f} ms, "
              f"frame {s['frame']})")
    if led is not None and not doc["sync_led"]["switches"]:
        print(f"sync LED at ({led.x:g}, {led.y:g}): no switch found")
    path = out.with_name(out.stem + ".timing.json")
    write_json(path, doc)
