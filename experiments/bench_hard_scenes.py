"""Benchmark (issue 13): the whole-video resection on the scenes users film, against OpenCV
loops in the same process.

Scenes (experiments/scenes.py): a 9x6 chessboard video (54 coplanar points, 5 cm squares at
~1.5 m, f = 1000 px, 0.3 px); the same board's first two rows (18 points); a narrow 3D field
(12 targets in 2 x 2 x 0.6 m at 8 m, f = 800 px, 1 px); few points (6 non-coplanar targets,
1 px).  For each: jr.resect cold (first call in the process, compile included) and warm
(median of repeats, once the background compilations the first call started are done: the
second device's programs, ``docs/resection.md``); each repeat times jr.resect and then each
OpenCV loop on the same frames, so that every ratio pairs measurements a second apart (the
figure is the median of the repeats' ratios, with their range: on a shared machine the speed
drifts by tens of per cent within a minute, and a ratio of two medians taken minutes apart
carries that drift); the LM iteration distribution
(p50/p99/max over every start refined), how many frames refined more than one start, valid
frames, and the global sense: frames whose
cost ends above the best *refined* OpenCV solution (IPPE's two solutions, or SQPnP / EPnP /
ITERATIVE, each through solvePnPRefineLM) — computed after the timed runs, never used as a
start.  Peers: Python loops over cv2.solvePnP with IPPE (planar), SQPNP and ITERATIVE.

    python experiments/bench_hard_scenes.py [--scale 1.0] [--record]
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import sys
import time
from pathlib import Path

import cv2
import jax
import numpy as np

import jaxresect as jr
from jaxresect._runtime import exported as _exported

jr.configure()
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _machine  # noqa: E402
import scenes  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "hard_scenes.md"


def loop(X, uv, K, flag):
    t0 = time.perf_counter()
    out = [cv2.solvePnP(X, uv[i], K, None, flags=flag) for i in range(len(uv))]
    return (time.perf_counter() - t0) / len(uv) * 1e6, out


def cost(X, uv, K, r, t):
    p = cv2.projectPoints(X, r, t, K, None)[0][:, 0]
    return float(np.sum((p - uv) ** 2))


def best_opencv_cost(X, uv, K, planar):
    best = np.full(len(uv), np.inf)
    for i in range(len(uv)):
        starts = []
        if planar:
            n, rs, ts, _ = cv2.solvePnPGeneric(X, uv[i], K, None, flags=cv2.SOLVEPNP_IPPE)
            starts += list(zip(rs, ts))
        for flag in (cv2.SOLVEPNP_SQPNP, cv2.SOLVEPNP_ITERATIVE) + \
                (() if planar else (cv2.SOLVEPNP_EPNP,)):
            ok, r, t = cv2.solvePnP(X, uv[i], K, None, flags=flag)
            if ok:
                starts.append((r, t))
        for r, t in starts:
            r, t = cv2.solvePnPRefineLM(X, uv[i], K, None, r.copy(), t.copy())
            Xc = X @ cv2.Rodrigues(r)[0].T + t.ravel()
            if np.all(Xc[:, 2] > 0):
                best[i] = min(best[i], cost(X, uv[i], K, r, t))
    return best


def run_scene(name, K, X, uv, planar, repeats):
    cam = jr.Camera(K[0, 0], K[1, 1], K[0, 2], K[1, 2], np.zeros(5), width=1280, height=720)
    t0 = time.perf_counter()
    res = jr.resect(cam, X, uv)
    jax.block_until_ready(res.R)
    cold = time.perf_counter() - t0
    # the second device's programs, compiling in the background since the first call, done:
    # the warm figures are the steady state (a later process reads them from the cache)
    _exported.wait()
    flags = ({"IPPE": cv2.SOLVEPNP_IPPE} if planar else {}) | {
        "SQPNP": cv2.SOLVEPNP_SQPNP, "ITERATIVE": cv2.SOLVEPNP_ITERATIVE}
    warm, times = [], {k: [] for k in flags}
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = jr.resect(cam, X, uv)
        jax.block_until_ready(res.R)
        warm.append((time.perf_counter() - t0) / len(uv) * 1e6)
        for k, flag in flags.items():
            times[k].append(loop(X, uv, K, flag)[0])
    us = float(np.median(warm))
    peers = {k: float(np.median(v)) for k, v in times.items()}
    ratios = {k: np.asarray(v) / np.asarray(warm) for k, v in times.items()}
    it = np.asarray(res.iterations)
    status = np.asarray(res.status)
    ok = status == 0
    rv, tv = (np.asarray(a) for a in res.to_opencv())
    c_jr = np.array([cost(X, uv[i], K, rv[i], tv[i]) if ok[i] else np.inf
                     for i in range(len(uv))])
    c_cv = best_opencv_cost(X, uv, K, planar)
    above = int(np.sum(c_jr > c_cv * (1 + 1e-6) + 1e-9))
    row = dict(scene=name, frames=len(uv), points=len(X), us=us, cold=cold, peers=peers,
               ratio={k: float(np.median(v)) for k, v in ratios.items()},
               spread={k: (float(v.min()), float(v.max())) for k, v in ratios.items()},
               it=np.percentile(it, [50, 99, 100]),
               multi=float(np.mean(np.asarray(res.starts) > 1)),
               valid=float(np.mean(ok)), above=above)
    against = ", ".join(f"{k} {v:.1f} us = {row['ratio'][k]:.2f}x ({row['spread'][k][0]:.2f}-"
                        f"{row['spread'][k][1]:.2f})" for k, v in peers.items())
    print(f"{name}: jr {us:.1f} us/frame warm, cold {cold:.1f} s; {against}; iterations "
          f"p50/p99/max {row['it'][0]:.0f}/{row['it'][1]:.0f}/{row['it'][2]:.0f}; "
          f"{100 * row['multi']:.2f} % frames with extra starts; {100 * row['valid']:.2f} % "
          f"valid; {above} above the best refined OpenCV", flush=True)
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=1.0, help="fraction of the frame counts")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--record", action="store_true")
    a = ap.parse_args()
    n = lambda F: max(int(F * a.scale), 10)  # noqa: E731
    rows = []
    K, X, _, _, uv = scenes.chessboard_video(n(10000))
    rows.append(run_scene("9x6 board video", K, X, uv, True, a.repeats))
    K, X, _, _, uv = scenes.chessboard_video(n(4000), rows_used=2)
    rows.append(run_scene("board, 2 rows (18 points)", K, X, uv, True, a.repeats))
    K, X, _, _, uv = scenes.narrow_field(n(20000))
    rows.append(run_scene("narrow 3D field", K, X, uv, False, a.repeats))
    K, X, _, _, uv = scenes.few_points(n(10000))
    rows.append(run_scene("6 targets", K, X, uv, False, a.repeats))
    machine = _machine.machine()
    print(machine)
    if a.record:
        commit = _machine.commit()
        lines = [f"\n## {dt.date.today()}: hard scenes (code at {commit})\n",
                 f"Machine: {machine}\n",
                 f"{a.repeats} repeats, each timing jr.resect and then the OpenCV loops; the "
                 "ratio is the median of the repeats' ratios (peer / jr), their range in "
                 "brackets.\n",
                 "| scene | frames x points | jr.resect warm (us/frame) | cold (s) | OpenCV loops "
                 "(us/frame, ratio = peer / jr) | LM iterations p50/p99/max | extra starts | "
                 "valid | above best refined OpenCV |",
                 "|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            peers = "; ".join(
                f"{k} {v:.1f} ({r['ratio'][k]:.2f}x, {r['spread'][k][0]:.2f}-"
                f"{r['spread'][k][1]:.2f})" for k, v in r["peers"].items())
            lines.append(f"| {r['scene']} | {r['frames']} x {r['points']} | {r['us']:.1f} | "
                         f"{r['cold']:.1f} | {peers} | {r['it'][0]:.0f}/{r['it'][1]:.0f}/"
                         f"{r['it'][2]:.0f} | {100 * r['multi']:.2f} % | "
                         f"{100 * r['valid']:.2f} % | {r['above']} |")
        with open(RESULTS, "a") as fh:
            fh.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
