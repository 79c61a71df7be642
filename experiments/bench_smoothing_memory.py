"""Peak memory of jr.smooth in windows (``chunk_frames``) on a long video (issue 9).

A smooth wave-like trajectory of ``--frames`` frames x 12 targets (30 fps, 0.5 px noise, a
camera without distortion) is smoothed with ``jr.smooth(..., chunk_frames=C, overlap=V)``
(per-frame resections included, the prior learned on the whole record).  Each length runs in
its own process, so each peak resident set size (``ru_maxrss``) is that length's alone.
Printed per length: time, peak RSS, the inputs and the O(F) results (the per-frame
resection ``raw`` and the smoothed arrays), and the *working* memory = peak - (RSS before the
call) - results, which must not grow with the length.

``--compare N`` also smooths N frames in one window and in windows and prints the largest
difference of the pose coordinates in units of the posterior sigma.

    python experiments/bench_smoothing_memory.py [--frames 200000 1000000] [--chunk 7936]
        [--overlap 256] [--compare 16384] [--record]

``--record`` appends the table to experiments/results/scaleout.md.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _machine  # noqa: E402  (experiments/_machine.py)

RESULTS = Path(__file__).resolve().parent / "results" / "scaleout.md"


def machine():
    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2 ** 30
    return f"{_machine.machine()}, {mem:.0f} GB RAM"


def rss_bytes():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0


def scene(F, n=12, seed=0):
    import jaxresect as jr

    rng = np.random.default_rng(seed)
    cam = jr.Camera.from_opencv(np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]]), None,
                                (640, 480))
    X = rng.uniform(-1.5, 1.5, (n, 3))
    uv = np.empty((F, n, 2))
    for s in range(0, F, 100_000):  # in blocks: the generator stays small too
        e = min(s + 100_000, F)
        t = np.arange(s, e) / 30.0
        rv = np.stack([0.15 + 0.05 * np.sin(2 * np.pi * 0.3 * t),
                       -0.2 + 0.04 * np.sin(2 * np.pi * 0.22 * t + 1),
                       0.05 + 0.02 * np.sin(2 * np.pi * 0.17 * t + 2)], -1)
        tv = np.stack([0.2 * np.sin(2 * np.pi * 0.12 * t),
                       0.15 * np.sin(2 * np.pi * 0.25 * t + 0.5),
                       6 + 0.3 * np.sin(2 * np.pi * 0.2 * t)], -1)
        R = np.asarray(jr.rotations.so3_exp(rv))
        Xc = np.einsum("fij,nj->fni", R, X) + tv[:, None]
        uv[s:e] = 800.0 * Xc[..., :2] / Xc[..., 2:3] + np.array([320.0, 240.0])
    uv += rng.normal(0, 0.5, uv.shape)
    return cam, X, uv


def nbytes_per_frame(tree, F):
    import jax

    return sum(np.asarray(a).nbytes for a in jax.tree_util.tree_leaves(tree)
               if np.ndim(a) > 0 and np.shape(a)[0] == F)


def one(F, chunk, overlap):
    """Child process: smooth F frames in windows, print one JSON line."""
    import jax

    import jaxresect as jr

    cam, X, uv = scene(F)
    base = rss_bytes()
    t0 = time.perf_counter()
    sm = jr.smooth(cam, X, uv, fps=30.0, chunk_frames=chunk, overlap=overlap)
    jax.block_until_ready(sm.R)
    wall = time.perf_counter() - t0
    peak = rss_bytes()
    results = nbytes_per_frame(sm, F)
    print(json.dumps(dict(frames=F, chunk=chunk, overlap=overlap, seconds=wall, peak=peak,
                          base=base, inputs=uv.nbytes, results=results,
                          valid=float(np.mean(np.asarray(sm.status) == 0)),
                          converged=bool(sm.converged), prior=type(sm.prior).__name__)))


def compare(F, chunk, overlap):
    import jaxresect as jr

    cam, X, uv = scene(F, seed=1)
    full = jr.smooth(cam, X, uv, fps=30.0)
    win = jr.smooth(cam, X, uv, fps=30.0, init=full.raw, chunk_frames=chunk, overlap=overlap)
    fixed = jr.smooth(cam, X, uv, fps=30.0, init=full.raw, prior=full.prior, learn=False,
                      chunk_frames=chunk, overlap=overlap)
    sig = np.asarray(full.sigmas)
    out = {}
    for name, sm in (("learned", win), ("fixed prior", fixed)):
        d = np.abs(np.asarray(sm.coordinates) - np.asarray(full.coordinates)) / sig
        out[name] = dict(max_sigma=float(d.max()), rms_sigma=float(np.sqrt(np.mean(d ** 2))),
                         sigma_ratio=float(np.max(np.abs(np.asarray(sm.sigmas) / sig - 1))),
                         log_evidence_diff=float(sm.log_evidence_value
                                                 - full.log_evidence_value))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, nargs="+", default=[200_000, 1_000_000])
    ap.add_argument("--chunk", type=int, default=7936)
    ap.add_argument("--overlap", type=int, default=256)
    ap.add_argument("--compare", type=int, default=0)
    ap.add_argument("--record", action="store_true")
    ap.add_argument("--child", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        one(args.child, args.chunk, args.overlap)
        return
    rows = []
    for F in args.frames:
        p = subprocess.run([sys.executable, __file__, "--child", str(F), "--chunk",
                            str(args.chunk), "--overlap", str(args.overlap)],
                           capture_output=True, text=True)
        if p.returncode != 0:
            print(p.stderr[-3000:])
            raise SystemExit(f"{F} frames failed")
        r = json.loads(p.stdout.strip().splitlines()[-1])
        rows.append(r)
        work = r["peak"] - r["base"] - r["results"]
        print(f"{F} frames x 12 targets, windows {args.chunk} + {args.overlap}: "
              f"{r['seconds']:.1f} s ({1e6 * r['seconds'] / F:.0f} us/frame), valid "
              f"{r['valid']:.4f}, converged {r['converged']}; peak RSS {r['peak'] / 2**30:.2f} GB"
              f" = before {r['base'] / 2**30:.2f} GB (inputs {r['inputs'] / 2**30:.2f} GB) + "
              f"results {r['results'] / 2**30:.2f} GB ({r['results'] / F:.0f} B/frame) + "
              f"working {work / 2**30:.2f} GB ({work / F:.0f} B/frame)", flush=True)
    cmp = compare(args.compare, min(args.chunk, args.compare // 4) // 64 * 64 or 64,
                  args.overlap) if args.compare else None
    if cmp:
        print(f"{args.compare} frames, windows vs one window (|dz| / posterior sigma): "
              + json.dumps(cmp))
    mach = machine()
    print("machine:", mach)
    if args.record:
        lines = [f"\n## jr.smooth in windows: peak memory ({dt.date.today().isoformat()})\n",
                 f"`python experiments/bench_smoothing_memory.py --frames "
                 f"{' '.join(map(str, args.frames))} --chunk {args.chunk} --overlap "
                 f"{args.overlap}{f' --compare {args.compare}' if args.compare else ''}`, on "
                 f"{mach}.  Wave-like trajectory, 12 targets, 30 fps, 0.5 px noise, per-frame "
                 f"resections and prior learning included; each length in its own process "
                 f"(peak RSS = `ru_maxrss`).  *working* = peak - RSS before the call "
                 f"(inputs, JAX runtime) - the O(F) results (per-frame `raw` resection and "
                 f"smoothed arrays).\n",
                 "| frames | time (s) | us/frame | peak RSS (GB) | before (GB) | results "
                 "(GB) | results B/frame | working (GB) | working B/frame |",
                 "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in rows:
            work = r["peak"] - r["base"] - r["results"]
            lines.append(f"| {r['frames']:,} | {r['seconds']:.1f} | "
                         f"{1e6 * r['seconds'] / r['frames']:.0f} | {r['peak'] / 2**30:.2f} | "
                         f"{r['base'] / 2**30:.2f} | {r['results'] / 2**30:.2f} | "
                         f"{r['results'] / r['frames']:.0f} | {work / 2**30:.2f} | "
                         f"{work / r['frames']:.0f} |")
        if cmp:
            lines.append(f"\nWindows vs one window on {args.compare:,} frames "
                         f"(largest |dz| / posterior sigma of the pose coordinates): "
                         + ", ".join(f"{k}: {v['max_sigma']:.2e} (rms {v['rms_sigma']:.1e}, "
                                     f"sigmas within {v['sigma_ratio']:.1e}, log-evidence "
                                     f"{v['log_evidence_diff']:+.3f})"
                                     for k, v in cmp.items()) + "\n")
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        new = not RESULTS.exists()
        with open(RESULTS, "a") as f:
            if new:
                f.write("# Scale-out results\n")
            f.write("\n".join(lines) + "\n")
        print("appended to", RESULTS)


if __name__ == "__main__":
    main()
