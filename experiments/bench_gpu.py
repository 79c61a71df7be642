"""Accelerator benchmark: frames per second of the vectorised resection (and the smoother)
against batch size, in float64 and float32.

One short command on a machine with a GPU (or on the CPU, with smaller batches):

    python experiments/bench_gpu.py                 # both precisions, default batch sizes
    python experiments/bench_gpu.py --batches 10000 100000 1000000 --record

Each precision runs in its own process (float32 needs ``JAXRESECT_X64=0`` before JAX starts).
The goal of issue 9 is at least 1,000,000 frames per second for the 12-target resection on one
H100-class GPU.  Results (with the device named) go to experiments/results/gpu.md with
``--record``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import json, sys, time
import numpy as np
import jax
import jaxresect as jr
jr.configure()
batches = [int(b) for b in sys.argv[1].split(",")]
with_smoother = sys.argv[2] == "1"
n = 12
dtype = jax.numpy.zeros(0).dtype
rng = np.random.default_rng(0)
K = np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]])
cam = jr.Camera.from_opencv(K, None, (640, 480))
X = rng.uniform(-1.5, 1.5, (n, 3))
out = {"device": str(jax.devices()[0]), "device_kind": jax.devices()[0].device_kind,
       "n_devices": len(jax.devices()), "dtype": str(dtype), "resect": {}, "smooth": {}}
for F in batches:
    t = np.arange(F) / 30.0
    rv = np.stack([0.05 * np.sin(0.9 * t), 0.04 * np.sin(1.3 * t + 1),
                   0.03 * np.sin(0.7 * t)], -1)
    tv = np.stack([0.1 * np.sin(0.5 * t), 0.05 * np.sin(0.8 * t),
                   6 + 0.1 * np.sin(1.1 * t)], -1)
    R = np.asarray(jr.rotations.so3_exp(rv))
    Xc = np.einsum("fij,nj->fni", R, X) + tv[:, None]
    uv = 800.0 * Xc[..., :2] / Xc[..., 2:3] + np.array([320.0, 240.0])
    uv = uv + rng.normal(0, 1, (F, n, 2))
    opts = jr.AdjustmentOptions(block_size=max(F, 65536), chunk_size=min(F, 65536))
    t0 = time.perf_counter()
    res = jr.resect(cam, X, uv, options=opts)
    jax.block_until_ready(res.R)
    first = time.perf_counter() - t0
    ts = []
    for _ in range(3):
        t0 = time.perf_counter()
        res = jr.resect(cam, X, uv, options=opts)
        jax.block_until_ready(res.R)
        ts.append(time.perf_counter() - t0)
    out["resect"][F] = {"frames_per_s": F / min(ts), "first_call_s": first,
                        "valid": float(np.mean(np.asarray(res.status) == 0))}
    if with_smoother:
        try:
            from jaxresect import smoothing
        except ImportError:
            with_smoother = False
        else:
            t0 = time.perf_counter(); sm = smoothing.smooth(cam, X, uv, fps=30.0, init=res)
            jax.block_until_ready(sm.R); first = time.perf_counter() - t0
            t0 = time.perf_counter(); sm = smoothing.smooth(cam, X, uv, fps=30.0, init=res)
            jax.block_until_ready(sm.R)
            out["smooth"][F] = {"frames_per_s": F / (time.perf_counter() - t0),
                                "first_call_s": first}
print("RESULT " + json.dumps(out))
"""


def run_child(x64: bool, batches, with_smoother: bool):
    env = dict(os.environ, JAXRESECT_X64="1" if x64 else "0")
    proc = subprocess.run([sys.executable, "-c", CHILD, ",".join(map(str, batches)),
                           "1" if with_smoother else "0"], env=env, capture_output=True,
                          text=True)
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise SystemExit(f"benchmark child failed:\n{proc.stderr[-3000:]}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, nargs="+", default=None,
                    help="frame counts (default: 1e3..1e6 on a GPU, 1e3..1e5 on a CPU)")
    ap.add_argument("--no-smoother", action="store_true")
    ap.add_argument("--record", action="store_true")
    args = ap.parse_args()
    import jax

    gpu = jax.default_backend() != "cpu"
    batches = args.batches or ([1000, 10_000, 100_000, 1_000_000] if gpu else
                               [1000, 10_000, 100_000])
    results = [run_child(x64, batches, not args.no_smoother) for x64 in (True, False)]
    lines = [f"# {dt.date.today().isoformat()} on {results[0]['device_kind']} "
             f"({results[0]['n_devices']} device(s))", "",
             "| dtype | frames | resect frames/s | smoother frames/s |", "|---|---|---|---|"]
    for r in results:
        for F, v in r["resect"].items():
            sm = r["smooth"].get(F, {}).get("frames_per_s")
            lines.append(f"| {r['dtype']} | {F} | {v['frames_per_s']:,.0f} | "
                         f"{'' if sm is None else f'{sm:,.0f}'} |")
    text = "\n".join(lines)
    print(text)
    best = max(v["frames_per_s"] for r in results for v in r["resect"].values())
    print(f"\nbest resection throughput {best:,.0f} frames/s "
          f"({best / 1e6:.2f}x the 1,000,000 frames/s goal)")
    if args.record:
        path = Path(__file__).parent / "results" / "gpu.md"
        path.parent.mkdir(exist_ok=True)
        with open(path, "a") as f:
            f.write(text + "\n\n")


if __name__ == "__main__":
    main()
