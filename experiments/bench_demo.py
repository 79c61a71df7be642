"""Accuracy of the whole job against the simulator's truth (issue 6).

Renders scenes like the demo's (a ~5 m pontoon ~8.5 m from a 1280x720, f = 1400 px camera,
MJPG, noise, blur, lighting change, 1 % of frames with an occluded target), runs the pipeline
on each video exactly as ``jaxresect run`` would, and reports the per-degree-of-freedom RMS
error against the truth, with and without smoothing, and the fraction of valid frames.
Targets: <= 1.0 mm (surge, sway, heave), <= 0.04 deg (roll, pitch, yaw), >= 99 % valid.

    python experiments/bench_demo.py [--seconds 10] [--smooth auto] [--record]
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import platform
import tempfile
from pathlib import Path

import numpy as np

import jaxresect
from jaxresect import io
from jaxresect.commands.demo import truth_errors
from jaxresect.motion import DOF_NAMES
from jaxresect.pipeline import RunOptions, SolveOptions, run_pipeline
from jaxresect.synthetic import JonswapWaves, RegularWaves, default_scene, simulate

jaxresect.configure()  # float64, one CPU device per core, the compilation cache

TARGET = np.array([1e-3, 1e-3, 1e-3, 0.04, 0.04, 0.04])


def one(name, motion, seconds, smooth, seed, work: Path):
    scene = default_scene()
    sim = simulate(scene, motion, seconds=seconds, fps=30.0, seed=seed)
    files = sim.write(work / name / "input")
    origin = [float(v) for v in scene.reference_point]
    options = RunOptions(seeds=files["seeds"], report=None,
                         solve=SolveOptions(smooth=smooth, origin=origin))
    res = run_pipeline(files["video"], files["camera"], files["targets"], work / name / "run",
                       options=options, progress=False)
    truth = io.read_table(files["truth"])
    ref = res.summary["reference_frame"] - res.summary["first_frame"]
    return truth_errors(res.table, truth, ref, origin), res.summary


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--smooth", default="auto")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--record", action="store_true")
    args = ap.parse_args()
    scenarios = {"regular waves": RegularWaves(),
                 "JONSWAP sea (Hs 0.12 m, Tp 3 s)": JonswapWaves()}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, motion) in enumerate(scenarios.items()):
            errs, summary = one(f"s{i}", motion, args.seconds, args.smooth, args.seed + i,
                                Path(tmp))
            for kind, e in errs.items():
                rows.append({"scenario": name, "series": kind, "rms": e["rms"].tolist(),
                             "valid": e["valid"], "ok": bool(np.all(e["rms"] <= TARGET)
                                                             and e["valid"] >= 0.99),
                             "timings": summary["timings"]})
    units = [1e3, 1e3, 1e3, 1, 1, 1]
    lines = ["| scenario | series | " + " | ".join(
        f"{d} [{'mm' if i < 3 else 'deg'}]" for i, d in enumerate(DOF_NAMES)) +
        " | valid | meets target |", "|---" * 10 + "|"]
    for r in rows:
        lines.append(f"| {r['scenario']} | {r['series']} | " + " | ".join(
            f"{v * u:.4f}" for v, u in zip(r["rms"], units)) +
            f" | {100 * r['valid']:.1f} % | {'yes' if r['ok'] else 'NO'} |")
    table = "\n".join(lines)
    print(table)
    print(json.dumps(rows, indent=1))
    if args.record:
        path = Path(__file__).parent / "results" / "demo.md"
        path.parent.mkdir(exist_ok=True)
        head = "" if path.exists() else (
            "# Whole-job accuracy against the simulator's truth (experiments/bench_demo.py)\n\n"
            "Per-degree-of-freedom RMS error of `jaxresect run` on rendered 1280x720 MJPG "
            "videos (14 targets, ~8.5 m, f = 1400 px, noise, blur, lighting change, 1 % of "
            "frames with an occluded target). Targets: <= 1.0 mm, <= 0.04 deg, >= 99 % valid."
            "\n\n")
        with open(path, "a") as f:
            f.write(head + f"## {dt.date.today().isoformat()}: {args.seconds:g} s per scenario, "
                    f"smoothing {args.smooth}, {platform.node()}\n\n{table}\n\n")


if __name__ == "__main__":
    main()
