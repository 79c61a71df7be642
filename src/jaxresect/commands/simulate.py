"""``jaxresect simulate``: render a floating structure on waves, with its ground truth."""

from __future__ import annotations

import contextlib
import math


def register(sub):
    p = sub.add_parser(
        "simulate",
        help="render a video of a floating structure on waves, with its ground truth",
        description="Render the demo scene (a pontoon with circular targets, filmed from the "
                    "shore) moving on regular or JONSWAP waves, and write video.avi (MJPG), "
                    "camera.json, targets.csv, seeds.csv, truth.csv (poses and 6DOF), "
                    "true_observations.csv, hidden.csv and scene.json into DIR.")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (must be empty "
                   "or new unless --force)")
    p.add_argument("--seconds", type=float, default=5.0, help="duration (default 5)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30)")
    p.add_argument("--waves", choices=("regular", "jonswap"), default="regular",
                   help="regular waves (a sinusoid per degree of freedom) or an irregular sea "
                        "from a JONSWAP spectrum")
    p.add_argument("--hs", type=float, default=0.12, help="JONSWAP significant wave height, m")
    p.add_argument("--tp", type=float, default=3.0, help="JONSWAP peak period, s")
    p.add_argument("--gamma", type=float, default=3.3, help="JONSWAP peak enhancement factor")
    p.add_argument("--seed", type=int, default=0, help="seed of everything random (default 0)")
    p.add_argument("--size", default="1280x720", metavar="WxH",
                   help="image size (the camera and targets scale with it; default 1280x720)")
    p.add_argument("--polarity", choices=("light", "dark"), default="light",
                   help="light circles on dark plates (default) or dark on light")
    p.add_argument("--noise", type=float, default=2.0, help="sensor read noise, DN")
    p.add_argument("--exposure", type=float, default=0.4,
                   help="shutter-open fraction of the frame interval: motion blur (0: off)")
    p.add_argument("--defocus", type=float, default=0.5, help="optical blur sigma, px")
    p.add_argument("--jpeg-quality", type=int, default=90, help="MJPG quality 1..100")
    p.add_argument("--occlusion-rate", type=float, default=0.01,
                   help="fraction of frames with a target hidden by a passing object")
    p.add_argument("--lighting", type=float, default=0.12,
                   help="amplitude of the slow lighting change (0: constant)")
    p.add_argument("--leave-image", action="store_true",
                   help="let the structure drift sideways so that targets leave the image")
    p.add_argument("--reference-point", metavar="X,Y,Z", default=None,
                   help="report the truth 6DOF about this structure point (e.g. the centre of "
                        "gravity; default the origin)")
    p.add_argument("--cameras", type=int, default=1, metavar="N",
                   help="film the motion with N cameras (2 to 8): DIR/camera_<i>/ holds each "
                        "camera's video and files, DIR/rig.yml the rig (default 1)")
    p.add_argument("--camera-angles", default=None, metavar="DEG,...",
                   help="with --cameras: cameras 1.. turned by these angles about the pontoon "
                        "from camera 0 (default 75 for two; else spread over -75..75)")
    p.add_argument("--offsets", default=None, metavar="SECONDS,...",
                   help="with --cameras: each camera's clock behind camera 0's (camera 0's 0): "
                        "camera i's frame at its own time t is taken at t + offset_i "
                        "(default: synchronised)")
    p.add_argument("--force", action="store_true", help="overwrite a non-empty DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


MAX_SIDE = 8192
"""The largest simulated image width or height (pixels)."""

MAX_FRAMES = 216_000
"""The most frames a simulation renders (two hours at 30 fps)."""


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"argument '--size': expected WxH such as 1280x720, "
                         f"got {text!r}") from None
    if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE):
        raise ValueError(f"argument '--size': width and height from 64 to {MAX_SIDE} pixels, "
                         f"got {text!r}")
    return w, h


def check_recording(seconds, fps) -> None:
    """``--seconds`` and ``--fps`` of a simulated recording (``simulate``, ``demo``): finite,
    positive, at most 1000 fps and :data:`MAX_FRAMES` frames, before any work."""
    from .._runtime.numbers import MIN_FPS, option_number

    option_number("--seconds", seconds, minimum=0, strict=True)
    option_number("--fps", fps, minimum=MIN_FPS, maximum=1000)
    if seconds * fps > MAX_FRAMES:
        raise ValueError(f"argument --seconds: {seconds:g} s at {fps:g} fps is "
                         f"{seconds * fps:.3g} frames; at most {MAX_FRAMES} are simulated")


def _point(text: str):
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"argument '--reference-point': expected X,Y,Z in metres, got {text!r}")
    return vals


@contextlib.contextmanager
def _progress(enabled: bool):
    if not enabled:
        yield None
        return
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(TextColumn("{task.description:<10}"), BarColumn(),
                  TextColumn("{task.completed}/{task.total}"), TimeRemainingColumn(),
                  transient=False) as bar:
        tasks = {}

        def update(stage, done, total):
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done, total=total)

        yield update


def run(args) -> int:
    import dataclasses

    from .._runtime.numbers import option_number
    from ..io.fs import check_output_dir, names, staged_dir
    from ..synthetic import JonswapWaves, RegularWaves, RenderOptions, default_scene, simulate
    from ..synthetic.simulation import drift_out_of_view

    check_recording(args.seconds, args.fps)
    w, h = _size(args.size)
    for name, value in (("--hs", args.hs), ("--tp", args.tp), ("--gamma", args.gamma)):
        option_number(name, value, minimum=0, strict=True)
    for name, value in (("--noise", args.noise), ("--defocus", args.defocus),
                        ("--lighting", args.lighting)):
        option_number(name, value, minimum=0)
    for name, value in (("--exposure", args.exposure), ("--occlusion-rate", args.occlusion_rate)):
        option_number(name, value, minimum=0, maximum=1)      # fractions
    option_number("--jpeg-quality", args.jpeg_quality, minimum=1, maximum=100, integer=True)
    ref_point = _point(args.reference_point) if args.reference_point else None
    angles = _angles(args)
    if args.offsets is not None and angles is None:
        raise ValueError("argument --offsets: only with --cameras 2 or more")
    owned = names("camera.json", "targets.csv", "seeds.csv", "truth.csv",
                  "true_observations.csv", "hidden.csv", "scene.json", "rig.yml",
                  *[f"camera_{i}" for i in range(args.cameras if args.cameras > 1 else 0)],
                  suffixes=(".avi", ".mp4"))
    check_output_dir(args.out, args.force, owned)  # refuse early, before any work
    scene = default_scene(w, h, polarity=args.polarity, seed=args.seed)
    if args.reference_point:
        scene = scene.with_reference_point(ref_point)
    if args.waves == "regular":
        motion = RegularWaves()
    else:
        motion = JonswapWaves(hs=args.hs, tp=args.tp, gamma=args.gamma, seed=args.seed)
    if args.leave_image:
        motion = dataclasses.replace(motion, drift=tuple(drift_out_of_view(scene, args.seconds)))
    options = RenderOptions(noise=args.noise, exposure=args.exposure, defocus=args.defocus,
                            jpeg_quality=args.jpeg_quality, occlusion_rate=args.occlusion_rate,
                            lighting=args.lighting)
    if angles is not None:
        return _run_cameras(args, scene, motion, options, angles, owned)
    with _progress(not args.no_progress) as progress:
        sim = simulate(scene, motion, seconds=args.seconds, fps=args.fps, options=options,
                       seed=args.seed, progress=progress)
        with staged_dir(args.out, args.force, owned) as stage:  # interrupted: nothing half-done
            paths = sim.write(stage, force=True, progress=progress)
    hidden = int((~sim.visible[:, :len(scene.target_ids)]).sum())
    print(f"wrote {sim.n_frames} frames ({w}x{h}, {args.fps:g} fps) and the ground truth to "
          f"{args.out}: {len(scene.target_ids)} targets, {hidden} hidden target-frames, "
          f"{len(sim.occluders)} passing object(s); video {paths['video'].name}")
    return 0


def _angles(args):
    """``--cameras`` / ``--camera-angles`` checked: the turns of cameras 1.., or None (one)."""
    from ..rig import MAX_CAMERAS
    from ..synthetic.rig_scene import default_angles

    n = args.cameras
    if not 1 <= n <= MAX_CAMERAS:
        raise ValueError(f"argument --cameras: 1 to {MAX_CAMERAS}, got {n}")
    if n == 1:
        if args.camera_angles is not None:
            raise ValueError("argument --camera-angles: only with --cameras 2 or more")
        return None
    if args.camera_angles is None:
        return default_angles(n)
    try:
        vals = [float(v) for v in args.camera_angles.split(",")]
    except ValueError:
        vals = []
    if len(vals) != n - 1 or not all(math.isfinite(v) and 0 < abs(v) < 180 for v in vals):
        raise ValueError(f"argument --camera-angles: expected {n - 1} angle(s) in degrees, "
                         f"each between -180 and 180 and not 0, got {args.camera_angles!r}")
    return tuple(vals)


def _run_cameras(args, scene, motion, options, angles, owned) -> int:
    """``--cameras N``: the same motion rendered by each camera, each in ``camera_<i>/``, the
    rig in ``rig.yml``."""
    from ..io.fs import staged_dir
    from ..synthetic.rig_scene import simulate_cameras
    from .resect import parse_offsets

    offsets = parse_offsets(args.offsets, len(angles) + 1)
    if isinstance(offsets, str):
        raise ValueError("argument --offsets: the simulation needs numbers (seconds)")

    with _progress(not args.no_progress) as progress:
        sims, rig = simulate_cameras(scene, motion, angles, seconds=args.seconds, fps=args.fps,
                                     options=options, seed=args.seed, offsets=offsets,
                                     progress=progress)
        with staged_dir(args.out, args.force, owned) as stage:
            for i, sim in enumerate(sims):
                sim.write(stage / f"camera_{i}", force=True, progress=progress)
            rig.save(stage / "rig.yml")
    late = "" if offsets is None else (
        ", clocks " + ", ".join(f"{1e3 * d:+.1f}" for d in offsets[1:]) + " ms from camera 0's")
    print(f"wrote {len(sims)} cameras' videos of the same {sims[0].n_frames} frames "
          f"({args.fps:g} fps) to {args.out}/camera_<i>/, the rig to {args.out}/rig.yml "
          f"(cameras 1.. at {', '.join(f'{a:g}' for a in angles)} deg{late})")
    return 0
