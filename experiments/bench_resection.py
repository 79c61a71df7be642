"""Benchmark: whole-video resection (jr.resect) against a Python loop over cv2.solvePnP.

Issue 3's protocol: F = 20,000 frames x 12 targets, 1 px noise, warm.  The same frames go
through

* a Python loop over ``cv2.solvePnP(..., SOLVEPNP_ITERATIVE)`` (the peer),
* a Python loop over ``cv2.solvePnP(..., SOLVEPNP_SQPNP)``,
* ``jr.resect`` (DLT starts, vmapped Levenberg-Marquardt, the full precision report),

in one process, and the script prints throughput ratios, compile time, accuracy (median
rotation error in degrees, translation error in mm, against the truth), memory per frame and
the machine.  ``--record`` appends the result to experiments/results/resection.md.

    python experiments/bench_resection.py [--frames 20000] [--repeats 3] [--record]
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import resource
import sys
import time
from pathlib import Path

import cv2
import jax
import numpy as np

import jaxresect as jr

jr.configure()  # float64, one CPU device per core, the compilation cache

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _machine  # noqa: E402  (experiments/_machine.py)

K = np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]])


def make_frames(F, n, noise, seed=0):
    """A fixed set of ``n`` targets seen in ``F`` frames with random poses: the targets stay
    inside the standard benchmark's camera-frame box [-2, 2]^2 x [4, 8] (about 5 m away)."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.5, 1.5, (n, 3))
    rv = rng.normal(0, 0.25, (F, 3))
    tv = np.c_[rng.uniform(-0.4, 0.4, (F, 2)), rng.uniform(5, 7, F)]
    uv = np.stack([cv2.projectPoints(X, r, t, K, None)[0][:, 0] for r, t in zip(rv, tv)])
    return X, rv, tv, uv + rng.normal(0, noise, uv.shape)


def rotation_error_deg(rv_a, rv_b):
    Ra = np.stack([cv2.Rodrigues(np.asarray(r, float))[0] for r in rv_a])
    Rb = np.stack([cv2.Rodrigues(np.asarray(r, float))[0] for r in rv_b])
    c = (np.einsum("fij,fij->f", Ra, Rb) - 1) / 2
    return np.degrees(np.arccos(np.clip(c, -1, 1)))


def opencv_loop(X, uv, flag):
    rv, tv = np.zeros((len(uv), 3)), np.zeros((len(uv), 3))
    t0 = time.perf_counter()
    for i in range(len(uv)):
        _, r, t = cv2.solvePnP(X, uv[i], K, None, flags=flag)
        rv[i], tv[i] = r.ravel(), t.ravel()
    return time.perf_counter() - t0, rv, tv


def peak_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def machine() -> str:
    return _machine.machine()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--targets", type=int, default=12)
    ap.add_argument("--noise", type=float, default=1.0, help="pixel noise (default 1)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--record", action="store_true",
                    help="append the result to experiments/results/resection.md")
    args = ap.parse_args()

    cam = jr.Camera.from_opencv(K, None, (640, 480))
    X, rv, tv, uv = make_frames(args.frames, args.targets, args.noise)
    F = args.frames

    rss0 = peak_rss_mb()
    t0 = time.perf_counter()
    res = jr.resect(cam, X, uv)
    jax.block_until_ready(res.R)
    first = time.perf_counter() - t0
    rss1 = peak_rss_mb()
    t_jr = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        res = jr.resect(cam, X, uv)
        jax.block_until_ready(res.R)
        t_jr.append(time.perf_counter() - t0)
    t_it, rv_it, tv_it = min((opencv_loop(X, uv, cv2.SOLVEPNP_ITERATIVE)
                              for _ in range(args.repeats)), key=lambda r: r[0])
    t_sq, rv_sq, tv_sq = min((opencv_loop(X, uv, cv2.SOLVEPNP_SQPNP)
                              for _ in range(args.repeats)), key=lambda r: r[0])
    t_best = min(t_jr)
    rvec, tvec = (np.asarray(a) for a in res.to_opencv())
    valid = np.asarray(res.status) == 0
    out_bytes = sum(np.asarray(leaf).nbytes for leaf in jax.tree_util.tree_leaves(res)
                    if hasattr(leaf, "nbytes") and np.ndim(leaf) > 0 and
                    np.shape(leaf)[0] == F)
    result = {
        "date": dt.date.today().isoformat(),
        "machine": machine(),
        "frames": F, "targets": args.targets, "noise_px": args.noise,
        "opencv_iterative_us_per_frame": 1e6 * t_it / F,
        "opencv_sqpnp_us_per_frame": 1e6 * t_sq / F,
        "jaxresect_us_per_frame": 1e6 * t_best / F,
        "ratio_vs_iterative": t_it / t_best,
        "ratio_vs_sqpnp": t_sq / t_best,
        "first_call_s": first,
        "compile_s_estimate": first - t_best,
        "valid_fraction": float(valid.mean()),
        "iterations_p50_p99_max": [float(np.median(res.iterations)),
                                   float(np.percentile(res.iterations, 99)),
                                   int(np.max(res.iterations))],
        "median_rot_err_deg": {
            "jaxresect": float(np.median(rotation_error_deg(rvec, rv))),
            "opencv_iterative": float(np.median(rotation_error_deg(rv_it, rv))),
            "opencv_sqpnp": float(np.median(rotation_error_deg(rv_sq, rv))),
        },
        "median_trans_err_mm": {
            "jaxresect": float(1e3 * np.median(np.linalg.norm(tvec - tv, axis=1))),
            "opencv_iterative": float(1e3 * np.median(np.linalg.norm(tv_it - tv, axis=1))),
            "opencv_sqpnp": float(1e3 * np.median(np.linalg.norm(tv_sq - tv, axis=1))),
        },
        "output_bytes_per_frame": out_bytes / F,
        "peak_rss_increase_mb_first_call": rss1 - rss0,
    }
    print(json.dumps(result, indent=2))
    print(f"\njr.resect: {result['jaxresect_us_per_frame']:.1f} us/frame warm, "
          f"{result['ratio_vs_iterative']:.2f}x the throughput of the cv2.solvePnP ITERATIVE "
          f"loop ({result['opencv_iterative_us_per_frame']:.1f} us/frame), "
          f"{result['ratio_vs_sqpnp']:.2f}x the SQPNP loop; "
          f"compile ~{result['compile_s_estimate']:.1f} s; "
          f"median rotation error {result['median_rot_err_deg']['jaxresect']:.4f} deg "
          f"(ITERATIVE {result['median_rot_err_deg']['opencv_iterative']:.4f}); "
          f"{result['output_bytes_per_frame']:.0f} B/frame of results")
    if args.record:
        path = Path(__file__).parent / "results" / "resection.md"
        path.parent.mkdir(exist_ok=True)
        new = not path.exists()
        with open(path, "a") as f:
            if new:
                f.write("# Resection benchmark (experiments/bench_resection.py)\n\n"
                        "Throughput of `jr.resect` against Python loops over `cv2.solvePnP` on "
                        "the same frames, measured in one process.\n\n")
            f.write(f"## {result['date']}: {F} frames x {args.targets} targets, "
                    f"{args.noise} px noise\n\n- machine: {result['machine']}\n")
            for k, v in result.items():
                if k not in ("date", "machine"):
                    f.write(f"- {k}: {v}\n")
            f.write("\n")


if __name__ == "__main__":
    main()
