"""Peak memory of jr.resect on a long video: 1,000,000 frames x 12 targets (issue 9).

The frames are solved chunk by chunk into host buffers, so the working memory
does not grow with the video's length; what grows is the result itself (poses, covariances,
residuals).  Prints the peak resident set size of this process and the bytes per frame.

    python experiments/bench_memory.py [--frames 1000000]
"""

from __future__ import annotations

import argparse
import resource
import time

import jax
import numpy as np

import jaxresect as jr

jr.configure()  # float64, one CPU device per core, the compilation cache


def rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--targets", type=int, default=12)
    args = ap.parse_args()
    F, n = args.frames, args.targets
    rng = np.random.default_rng(0)
    cam = jr.Camera.from_opencv(np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]]), None,
                                (640, 480))
    X = rng.uniform(-1.5, 1.5, (n, 3))
    # smooth wave-like motion, projected in blocks to keep the generator small too
    t = np.arange(F) / 30.0
    rv = np.stack([0.05 * np.sin(0.9 * t), 0.04 * np.sin(1.3 * t + 1), 0.03 * np.sin(0.7 * t)], -1)
    tv = np.stack([0.1 * np.sin(0.5 * t), 0.05 * np.sin(0.8 * t), 6 + 0.1 * np.sin(1.1 * t)], -1)
    uv = np.empty((F, n, 2))
    for s in range(0, F, 100_000):
        e = min(s + 100_000, F)
        R = np.asarray(jr.rotations.so3_exp(rv[s:e]))
        Xc = np.einsum("fij,nj->fni", R, X) + tv[s:e, None]
        uv[s:e] = 800.0 * Xc[..., :2] / Xc[..., 2:3] + np.array([320.0, 240.0])
    uv += rng.normal(0, 1.0, uv.shape)
    base = rss_mb()
    t0 = time.perf_counter()
    res = jr.resect(cam, X, uv)
    jax.block_until_ready(res.R)
    dt = time.perf_counter() - t0
    peak = rss_mb()
    out_bytes = sum(a.nbytes for a in jax.tree_util.tree_leaves(res)
                    if np.ndim(a) > 0 and np.shape(a)[0] == F)
    print(f"{F} frames x {n} targets: {dt:.1f} s ({1e6 * dt / F:.1f} us/frame), "
          f"valid {np.mean(np.asarray(res.status) == 0):.4f}")
    print(f"peak RSS {peak / 1024:.2f} GB (inputs {uv.nbytes / 2**30:.2f} GB and "
          f"{base / 1024:.2f} GB before the solve); results {out_bytes / 2**30:.2f} GB = "
          f"{out_bytes / F:.0f} B/frame")


if __name__ == "__main__":
    main()
