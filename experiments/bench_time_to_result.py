"""Benchmark: time to result of an ordinary one-minute job, first run included (issue 14).

The job: 1,800 frames x 12 targets (one minute at 30 fps) of a floating structure rolling,
pitching and heaving in regular waves, seen from 12 m with 0.5 px noise; the observations CSV, the
targets CSV and the camera file are written first.  Each measurement is the wall-clock time of a
fresh process, as a user meets it:

* ``jaxresect resect`` (the installed command line, ``python -m jaxresect.cli``), with an empty
  compilation cache (``JAXRESECT_CACHE_DIR`` a new directory: the first run) and again with
  that cache warm (later runs), with ``--smooth none`` and ``--smooth auto``;
* the peer: a plain Python + OpenCV script doing the same job (read the two CSVs,
  ``cv2.solvePnP`` per frame, write a CSV of poses);
* ``jaxresect --help``.

Each jaxresect run is paired with a peer run just before it (the ratio is to that run, so both
meet the same load on a shared machine); wall-clock and CPU seconds are both reported.  The
script prints one row per measurement, the machine line and the commit; ``--record`` writes
experiments/results/time_to_result.md.

    python experiments/bench_time_to_result.py [--frames 1800] [--repeats 2] [--record]
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _machine  # noqa: E402  (experiments/_machine.py)

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results" / "time_to_result.md"

FPS = 30.0
K = np.array([[1400.0, 0.0, 959.5], [0.0, 1400.0, 539.5], [0.0, 0.0, 1.0]])
DIST = np.array([-0.08, 0.05, 0.0005, -0.0003, 0.0])

PEER = r'''
import csv, sys
import cv2
import numpy as np
cam_path, targets_path, obs_path, out_path = sys.argv[1:5]
fs = cv2.FileStorage(cam_path, cv2.FILE_STORAGE_READ)
K = fs.getNode("camera_matrix").mat()
dist = fs.getNode("distortion_coefficients").mat()
fs.release()
with open(targets_path, newline="") as fh:
    targets = {row["id"]: (float(row["X"]), float(row["Y"]), float(row["Z"]))
               for row in csv.DictReader(fh)}
frames = {}
with open(obs_path, newline="") as fh:
    for row in csv.DictReader(fh):
        frames.setdefault(int(row["frame"]), []).append(
            (targets[row["id"]], (float(row["x"]), float(row["y"]))))
with open(out_path, "w", newline="") as fh:
    w = csv.writer(fh)
    w.writerow(["frame", "rx", "ry", "rz", "tx", "ty", "tz"])
    for f in sorted(frames):
        X = np.array([p for p, _ in frames[f]], float)
        uv = np.array([q for _, q in frames[f]], float)
        ok, r, t = cv2.solvePnP(X, uv, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
        w.writerow([f, *(f"{v:.9g}" for v in r.ravel()), *(f"{v:.9g}" for v in t.ravel())])
'''


def rotation(roll, pitch, yaw):
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (radians), one per frame."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
        np.stack([-sp, cp * sr, cp * cr], -1)], -2)


def write_job(folder: Path, frames: int, targets: int, noise: float, seed: int = 0):
    """Write camera.yml, targets.csv and observations.csv of the one-minute job."""
    import cv2

    rng = np.random.default_rng(seed)
    # targets on a 4 m x 2 m x 1.5 m structure (structure axes: x forward, y left, z up)
    X = np.c_[rng.uniform(-2, 2, targets), rng.uniform(-1, 1, targets),
              rng.uniform(0, 1.5, targets)]
    t = np.arange(frames) / FPS
    w = 2 * np.pi / 2.5  # 2.5 s waves
    roll, pitch = np.radians(3.0) * np.sin(w * t), np.radians(1.5) * np.sin(w * t + 1.0)
    yaw = np.radians(0.5) * np.sin(0.5 * w * t)
    d = np.c_[0.05 * np.sin(w * t + 0.3), 0.03 * np.sin(w * t + 2.0), 0.12 * np.sin(w * t)]
    R_rel = rotation(roll, pitch, yaw)
    # camera on shore, 12 m in front of the structure, looking at it (object -> camera pose)
    # (camera z = structure x, camera x = -y, camera y = -z; tilted down by 0.15 rad)
    R_ref = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    R_ref = cv2.Rodrigues(np.array([0.15, 0.0, 0.0]))[0] @ R_ref
    t_ref = np.array([0.0, 1.0, 12.0])
    uv = np.empty((frames, targets, 2))
    for f in range(frames):
        R = R_ref @ R_rel[f]
        tt = t_ref + R_ref @ d[f]
        uv[f] = cv2.projectPoints(X, cv2.Rodrigues(R)[0], tt, K, DIST)[0][:, 0]
    uv += rng.normal(0, noise, uv.shape)
    assert (uv[..., 0] > 0).all() and (uv[..., 0] < 1919).all(), "targets leave the image"
    assert (uv[..., 1] > 0).all() and (uv[..., 1] < 1079).all(), "targets leave the image"
    ids = [f"T{j + 1:02d}" for j in range(targets)]
    fs = cv2.FileStorage(str(folder / "camera.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 1920)
    fs.write("image_height", 1080)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", DIST.reshape(-1, 1))
    fs.release()
    with open(folder / "targets.csv", "w") as fh:
        fh.write("id,X,Y,Z\n")
        fh.writelines(f"{i},{x:.6f},{y:.6f},{z:.6f}\n" for i, (x, y, z) in zip(ids, X))
    with open(folder / "observations.csv", "w") as fh:
        fh.write("frame,id,x,y,time\n")
        for f in range(frames):
            fh.writelines(f"{f},{ids[j]},{uv[f, j, 0]:.4f},{uv[f, j, 1]:.4f},{t[f]:.6f}\n"
                          for j in range(targets))
    return folder / "camera.yml", folder / "targets.csv", folder / "observations.csv"


def timed(cmd: list[str], env: dict) -> tuple[float, float]:
    """Wall-clock and CPU (user + system) seconds of one process running ``cmd``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1800)
    ap.add_argument("--targets", type=int, default=12)
    ap.add_argument("--noise", type=float, default=0.5, help="pixel noise (default 0.5)")
    ap.add_argument("--repeats", type=int, default=2,
                    help="runs per row (each first run gets a new cache; default 2)")
    ap.add_argument("--record", action="store_true", help=f"append to {RESULTS.relative_to(ROOT)}")
    args = ap.parse_args()

    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "XLA_"))}
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("JAXRESECT_CACHE", None)
    py = sys.executable
    cli = [py, "-m", "jaxresect.cli"]
    rows = []
    with tempfile.TemporaryDirectory(prefix="jaxresect-ttr-") as tmp:
        tmp = Path(tmp)
        cam, targets, obs = write_job(tmp, args.frames, args.targets, args.noise)
        peer_script = tmp / "peer.py"
        peer_script.write_text(PEER)

        def peer():
            return timed([py, str(peer_script), str(cam), str(targets), str(obs),
                          str(tmp / "peer.csv")], env)

        def resect(smooth: str, cache: Path):
            """One jaxresect run and a peer run just before it (the same minute's load)."""
            p = peer()
            e = dict(env, JAXRESECT_CACHE_DIR=str(cache))
            j = timed(cli + ["resect", "--camera", str(cam), "--targets", str(targets),
                             "--observations", str(obs), "--out", str(tmp / "poses.csv"),
                             "--force", "--no-progress", "--smooth", smooth], e)
            return j, p

        for smooth in ("none", "auto"):
            first, later = [], []
            for r in range(args.repeats):
                cache = tmp / f"cache-{smooth}-{r}"
                first.append(resect(smooth, cache))         # empty cache
                later.append(resect(smooth, cache))         # the same cache, warm
            label = "" if smooth == "none" else " --smooth auto"
            rows.append((f"jaxresect resect{label}, first run (empty cache)", first))
            rows.append((f"jaxresect resect{label}, later run (warm cache)", later))
        helps = [timed(cli + ["--help"], env) for _ in range(3)]

    sys.path.insert(0, str(ROOT / "src"))  # the jaxresect the command line runs
    import jaxresect

    jaxresect.configure(cache=False)  # the devices the command line uses
    machine = _machine.machine()
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    med = statistics.median
    peers = [p for _, runs in rows for _, p in runs]
    lines = ["| run | wall s (each run) | CPU s | wall ratio to the OpenCV script (each run's "
             "own peer run) | CPU ratio |", "|---|---|---|---|---|"]
    lines.append(f"| plain Python + OpenCV script (solvePnP per frame) | "
                 f"{med([w for w, _ in peers]):.2f} "
                 f"({', '.join(f'{w:.2f}' for w, _ in peers)}) | {med([c for _, c in peers]):.2f}"
                 f" | 1 | 1 |")
    results = {}
    for label, runs in rows:
        wall = [j[0] for j, _ in runs]
        cpu = [j[1] for j, _ in runs]
        ratio = med([j[0] / p[0] for j, p in runs])
        cpu_ratio = med([j[1] / p[1] for j, p in runs])
        results[label] = {"wall_s": wall, "cpu_s": cpu, "peer_wall_s": [p[0] for _, p in runs],
                          "peer_cpu_s": [p[1] for _, p in runs], "wall_ratio": ratio,
                          "cpu_ratio": cpu_ratio}
        lines.append(f"| {label} | {med(wall):.2f} ({', '.join(f'{w:.2f}' for w in wall)}) | "
                     f"{med(cpu):.2f} | {ratio:.1f}x | {cpu_ratio:.1f}x |")
    results["help"] = {"wall_s": [w for w, _ in helps], "cpu_s": [c for _, c in helps]}
    lines.append(f"| `jaxresect --help` | {med([w for w, _ in helps]):.2f} "
                 f"({', '.join(f'{w:.2f}' for w, _ in helps)}) | "
                 f"{med([c for _, c in helps]):.2f} | | |")
    table = "\n".join(lines)
    print(table)
    print(f"\nmachine: {machine}\nload average at the end (1, 5, 15 min): {load}\n"
          f"commit: {_machine.commit()}")
    if args.record:
        day = dt.date.today().isoformat()
        doc = f"""## {day}: `python experiments/bench_time_to_result.py --record`

{args.frames} frames x {args.targets} targets ({args.frames / FPS:.0f} s at 30 fps), regular-wave
motion seen from 12 m, {args.noise} px noise, distorted camera (OpenCV YAML).  Every time is the
wall-clock time of a new process (`python -m jaxresect.cli resect ...`, or the peer script),
imports included; "first run" starts from an empty `JAXRESECT_CACHE_DIR`, "later run" reuses it.

{table}

- machine: {machine}
- load average at the end (1, 5, 15 min): {load} (other jobs shared the cores: the ratios,
  measured in the same minutes, are the evidence, not the seconds)
- commit measured: {_machine.commit()}
- Each jaxresect run is paired with a run of the peer script just before it, and its ratio is
  to that run (then the median over the repeats), so that both meet the same load.  CPU s is
  user + system time of the process (jaxresect uses both cores; the peer one): it is less
  sensitive to other jobs than the wall-clock time.
- Issue 14 asks for at most 12x (goal 5x) on later runs, at most 30x on the first run, at most
  20x for `--smooth auto` later runs, and `--help` under 0.5 s.

Raw: `{json.dumps(results)}`
"""
        _machine.append_record(RESULTS, "Time to result: the one-minute job (issue 14)",
                               "\n" + doc)
        print(f"recorded in {RESULTS.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
