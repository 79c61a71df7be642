"""``jaxresect demo``: the whole method on the embedded default scene, checked against the truth.

No files needed: it renders a few seconds of 1280x720 MJPG video of a pontoon on regular waves
(with noise, blur, lighting change and a passing object), simulates a total station tracking a
prism on it, runs ``jaxresect run`` on the video exactly as on a user's, and prints the error of
each degree of freedom against the ground truth, with and without smoothing.
"""

from __future__ import annotations

from pathlib import Path

from ..smoothing.prior_names import SMOOTH_CHOICES

MARKER = ".jaxresect-demo"


def register(sub):
    p = sub.add_parser(
        "demo",
        help="run the whole method on a simulated video and compare with the ground truth",
        description=__doc__.split("\n\n")[1].replace("\n", " "))
    p.add_argument("--out", default="jaxresect-demo", metavar="DIR",
                   help="where to write the demo (default ./jaxresect-demo; a previous demo "
                        "there is replaced)")
    p.add_argument("--seconds", type=float, default=5.0, help="video length (default 5 s)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30)")
    p.add_argument("--smooth", default="auto",
                   choices=SMOOTH_CHOICES,
                   help="motion prior of the smoothing pass (default auto)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulation (default 0)")
    p.add_argument("--cameras", type=int, default=1, metavar="N",
                   help="film the pontoon with N cameras (2 to 8): each camera's video tracked, "
                        "one joint adjustment per frame, the errors against the truth beside "
                        "camera 0 alone (default 1: the whole job with smoothing and report)")
    p.add_argument("--force", action="store_true",
                   help="write into DIR even if it holds something other than a demo")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def _prepare(out: Path, force: bool) -> None:
    import shutil

    if out.exists():
        if not out.is_dir():
            raise ValueError(f"{out}: exists and is not a directory")
        if any(out.iterdir()) and not (out / MARKER).exists() and not force:
            raise ValueError(f"{out}: directory exists and is not a jaxresect demo (use --force "
                             "or another --out)")
        shutil.rmtree(out)
    out.mkdir(parents=True)
    (out / MARKER).write_text("written by jaxresect demo; replaced by the next demo\n")


def truth_errors(run_table: dict, truth: dict, reference: int, origin) -> dict:
    """Per-DOF RMS error of a motion table against the simulator's truth (same reference frame
    and reference point), over the frames valid in both; and the valid fraction."""
    import numpy as np

    from ..motion import DOF_NAMES
    from ..synthetic import pose_to_sixdof

    rv = np.c_[truth["rvec_x"], truth["rvec_y"], truth["rvec_z"]]
    tv = np.c_[truth["tvec_x"], truth["tvec_y"], truth["tvec_z"]]
    six = np.asarray(pose_to_sixdof(rv, tv, rv[reference], tv[reference], point=origin))
    six[:, 3:] = np.degrees(six[:, 3:])
    series = {"per-frame": ""} if "raw_surge" not in run_table else \
        {"per-frame": "raw_", "smoothed": ""}
    out = {}
    for name, prefix in series.items():
        est = np.stack([np.asarray(run_table[f"{prefix}{d}"], float) for d in DOF_NAMES], -1)
        ok = np.isfinite(est).all(-1)
        err = est[ok] - six[ok]
        out[name] = {"rms": np.sqrt(np.mean(err ** 2, axis=0)), "max": np.abs(err).max(axis=0),
                     "valid": float(ok.mean())}
    return out


def run(args) -> int:
    import numpy as np

    from .. import io
    from .._runtime.progress import progress_bar
    from ..motion import DOF_NAMES
    from ..pipeline import RunOptions, SolveOptions, run_pipeline
    from ..report import ReportOptions
    from ..synthetic import RegularWaves, default_scene, simulate
    from ..synthetic.total_station import TotalStation, simulate_total_station
    from .simulate import check_recording

    check_recording(args.seconds, args.fps)
    if not 1 <= args.cameras <= 8:
        raise ValueError(f"argument --cameras: 1 to 8, got {args.cameras}")
    out = Path(args.out)
    _prepare(out, args.force)
    if args.cameras > 1:
        return _run_cameras(args, out)
    inputs = out / "input"
    progress = not args.no_progress

    # 1. simulate the recording (this is the only part a real user does not need)
    scene = default_scene()
    waves = RegularWaves()
    with progress_bar("simulating", progress) as update:
        sim = simulate(scene, waves, seconds=args.seconds, fps=args.fps, seed=args.seed)
        files = sim.write(inputs, progress=update)
    prism = np.array([0.0, 0.0, 1.2])
    station = TotalStation(prism=tuple(prism), rate=10.0, noise=0.001, clock_offset=0.4)
    ts = simulate_total_station((sim.time, sim.sixdof),
                                float(sim.time[0]), float(sim.time[-1]), station, angles="rad",
                                seed=args.seed)
    ts_path = ts.write(inputs / "totalstation.csv")

    # 2. the whole job on the video, exactly as on a user's
    origin = [float(v) for v in scene.reference_point]
    options = RunOptions(seeds=files["seeds"],
                         solve=SolveOptions(smooth=args.smooth, origin=origin),
                         report=ReportOptions(sensor=ts_path, prism=prism,
                                              period=float(np.median(waves.period))))
    result = run_pipeline(files["video"], files["camera"], files["targets"], out / "run",
                          options=options, progress=progress)

    # 3. against the truth
    truth = io.read_table(files["truth"])
    ref = result.summary["reference_frame"] - result.summary["first_frame"]
    errs = truth_errors(result.table, truth, ref, origin)
    print()
    print(f"jaxresect demo: {sim.n_frames} frames of 1280x720 MJPG video, "
          f"{len(scene.target_ids)} targets, regular waves; reference frame {ref}, "
          f"reference point {origin} m")
    header = f"{'':<22}" + "".join(f"{d:>10}" for d in DOF_NAMES)
    print(header)
    for name, e in errs.items():
        print(_dof_row(f"RMS error {name}", e["rms"], 22))
    for name, e in errs.items():
        print(f"{'valid poses ' + name:<22}{100 * e['valid']:.1f} %")
    print("timings: " + ", ".join(f"{k[:-2]} {v:.1f} s"
                                   for k, v in result.summary["timings"].items()))
    print(f"run directory: {result.out_dir}")
    if "report" in result.paths:
        print(f"report: {result.paths['report']}")
    return 0


def _dof_row(label: str, values, width: int, angle_digits: int = 3) -> str:
    """One printed row of six DOF values (m and deg), in mm and deg."""
    units = ("mm", "mm", "mm", "deg", "deg", "deg")
    scale = (1e3, 1e3, 1e3, 1.0, 1.0, 1.0)
    digits = (3, 3, 3) + (angle_digits,) * 3
    return f"{label:<{width}}" + "".join(
        f"{values[i] * scale[i]:>7.{digits[i]}f} {units[i]:<2}" for i in range(6))


def _run_cameras(args, out: Path) -> int:
    """``demo --cameras N``: simulate N cameras, then the whole job on their videos
    (:func:`jaxresect.rig_pipeline.run_rig_pipeline`: each tracked, smoothed together, the
    report), and print the errors against the truth beside camera 0's own resection."""
    import numpy as np

    import jaxresect as jr

    from .. import io
    from .._runtime.progress import progress_bar
    from ..motion import DOF_NAMES
    from ..pipeline import SolveOptions
    from ..rig_pipeline import RigRunOptions, run_rig_pipeline
    from ..synthetic import RegularWaves, RenderOptions, default_scene
    from ..synthetic.rig_scene import default_angles, simulate_cameras

    jr.configure()
    inputs, run_dir = out / "input", out / "run"
    progress = not args.no_progress
    scene = default_scene()
    with progress_bar("simulating", progress) as update:
        sims, rig = simulate_cameras(scene, RegularWaves(), default_angles(args.cameras),
                                     seconds=args.seconds, fps=args.fps,
                                     options=RenderOptions(), seed=args.seed, progress=update)
        files = [sim.write(inputs / f"camera_{i}", progress=update)
                 for i, sim in enumerate(sims)]
    rig.save(inputs / "rig.yml")
    origin = tuple(float(v) for v in scene.reference_point)
    options = RigRunOptions(seeds=[f["seeds"] for f in files],
                            solve=SolveOptions(smooth="auto", origin=origin))
    result = run_rig_pipeline([f["video"] for f in files], inputs / "rig.yml",
                              files[0]["targets"], run_dir, options=options, force=True,
                              progress=progress)
    joint = result.table
    ids, X, _ = io.read_surveyed_targets(files[0]["targets"])
    obs0 = io.read_observations(run_dir / "camera_0" / "observations.csv", ids=ids)
    single = jr.resect(rig.cameras[0], X, obs0.xy)
    mine = np.asarray(joint["frame_0"]) >= 0
    tables = {"joint, smoothed": {**{k: np.asarray(v)[mine] for k, v in joint.items()},
                                  "frame": np.asarray(joint["frame_0"])[mine]},
              "camera 0": {"frame": obs0.frames, **single.columns(single.motion(origin=origin))}}
    truth = io.read_table(files[0]["truth"])
    print()
    print(f"jaxresect demo: {sims[0].n_frames} frames from each of {rig.n} cameras "
          f"(cameras 1.. turned {', '.join(f'{a:g}' for a in default_angles(args.cameras))} "
          f"deg about the pontoon), {len(ids)} targets, regular waves")
    print(f"{'':<30}" + "".join(f"{d:>10}" for d in DOF_NAMES))
    for name, table in tables.items():
        e = truth_errors(table, truth, 0, list(origin))["per-frame"]
        sig = [float(np.nanmean(table[f"sigma_{d}"])) for d in DOF_NAMES]
        print(_dof_row(f"RMS error {name}", e["rms"], 30, angle_digits=4))
        print(_dof_row(f"mean sigma {name}", sig, 30, angle_digits=4))
    print(f"run directory: {run_dir} (motion.csv, camera_<i>/, report.html)")
    return 0
