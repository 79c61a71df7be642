"""Peak memory of jr.smooth in windows (``chunk_frames``) on a long video (issue 9).

A smooth wave-like trajectory of ``--frames`` frames x 12 targets (30 fps, 0.5 px noise, a
camera without distortion).  Each length runs in its own process: stage 1 ``jr.resect``,
stage 2 ``jr.smooth(..., init=raw, chunk_frames=C, overlap=V)`` (the prior learned on the
whole record) — together what ``jr.smooth(..., chunk_frames=C)`` does.  Printed per length:
the times, the peak resident set size (``ru_maxrss``), and for the smoothing stage its own
peak (VmHWM, reset between the stages through ``/proc/self/clear_refs``), its O(F) result
and its *working* memory = peak - RSS before it - result.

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

    jr.configure()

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


def _status_kb(field):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return float(line.split()[1]) * 1024.0
    return float("nan")


def _reset_peak():
    """Reset the kernel's peak RSS (VmHWM) of this process (Linux >= 4.0)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def one(F, chunk, overlap):
    """Child process: resect F frames, then smooth them in windows; print one JSON line.  The
    two stages are what ``jr.smooth(..., chunk_frames=...)`` does; they are timed and their
    peaks measured apart (VmHWM reset in between)."""
    import jax

    import jaxresect as jr

    jr.configure()

    cam, X, uv = scene(F)
    base = rss_bytes()
    t0 = time.perf_counter()
    raw = jr.resect(cam, X, uv)
    jax.block_until_ready(raw.R)
    t_resect = time.perf_counter() - t0
    peak_resect = rss_bytes()
    reset = _reset_peak()
    before = _status_kb("VmRSS")
    t0 = time.perf_counter()
    sm = jr.smooth(cam, X, uv, fps=30.0, init=raw, options=jr.SmoothOptions(chunk_frames=chunk,
                                                                            overlap=overlap))
    jax.block_until_ready(sm.R)
    t_smooth = time.perf_counter() - t0
    peak_smooth = _status_kb("VmHWM") if reset else float("nan")
    smoothed = nbytes_per_frame(sm, F) - nbytes_per_frame(raw, F)
    print(json.dumps(dict(frames=F, chunk=chunk, overlap=overlap, seconds_resect=t_resect,
                          seconds_smooth=t_smooth, base=base, peak_resect=peak_resect,
                          before_smooth=before, peak_smooth=peak_smooth,
                          peak=max(rss_bytes(), peak_smooth if reset else 0.0),
                          inputs=uv.nbytes, raw=nbytes_per_frame(raw, F), smoothed=smoothed,
                          valid=float(np.mean(np.asarray(sm.status) == 0)),
                          converged=bool(sm.converged), prior=type(sm.prior).__name__)))


def compare(F, chunk, overlap):
    import jaxresect as jr

    jr.configure()

    cam, X, uv = scene(F, seed=1)
    full = jr.smooth(cam, X, uv, fps=30.0)
    win = jr.smooth(cam, X, uv, fps=30.0, init=full.raw,
                    options=jr.SmoothOptions(chunk_frames=chunk, overlap=overlap))
    fixed = jr.smooth(cam, X, uv, fps=30.0, init=full.raw, prior=full.prior,
                      options=jr.SmoothOptions(learn=False, chunk_frames=chunk, overlap=overlap))
    sig = np.asarray(full.sigmas)
    out = {}
    for name, sm in (("learned", win), ("fixed prior", fixed)):
        d = np.abs(np.asarray(sm.coordinates) - np.asarray(full.coordinates)) / sig
        out[name] = dict(max_sigma=float(d.max()), rms_sigma=float(np.sqrt(np.mean(d ** 2))),
                         sigma_ratio=float(np.max(np.abs(np.asarray(sm.sigmas) / sig - 1))),
                         log_evidence_diff=float(sm.log_evidence_value
                                                 - full.log_evidence_value))
    return out


def _work(r):
    return r["peak_smooth"] - r["before_smooth"] - r["smoothed"]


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
        print(f"{F} frames x 12 targets: resect {r['seconds_resect']:.1f} s, smooth in windows "
              f"{args.chunk} + {args.overlap}: {r['seconds_smooth']:.1f} s "
              f"({1e6 * r['seconds_smooth'] / F:.0f} us/frame), valid {r['valid']:.4f}, "
              f"converged {r['converged']}; peak RSS {r['peak'] / 2**30:.2f} GB; smoothing "
              f"stage: {r['before_smooth'] / 2**30:.2f} GB before -> peak "
              f"{r['peak_smooth'] / 2**30:.2f} GB, of which its result "
              f"{r['smoothed'] / 2**30:.2f} GB ({r['smoothed'] / F:.0f} B/frame) and working "
              f"{_work(r) / 2**30:.2f} GB ({_work(r) / F:.0f} B/frame)", flush=True)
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
                 f"{mach}.  Wave-like trajectory, 12 targets, 30 fps, 0.5 px noise; each "
                 f"length in its own process.  Stage 1 `raw = jr.resect(...)`, stage 2 "
                 f"`jr.smooth(..., init=raw, chunk_frames={args.chunk}, overlap={args.overlap})`"
                 f" (prior learned on the whole record) — together what `jr.smooth(..., "
                 f"chunk_frames=...)` does.  Peak RSS = `ru_maxrss`; the smoothing stage's "
                 f"own peak = VmHWM after resetting it (`/proc/self/clear_refs`) between the "
                 f"stages; its *working* memory = that peak - RSS before it - its O(F) result "
                 f"(smoothed arrays, {rows[0]['smoothed'] / rows[0]['frames']:.0f} B/frame; "
                 f"the per-frame resection is "
                 f"{rows[0]['raw'] / rows[0]['frames']:.0f} B/frame).\n",
                 "| frames | resect (s) | smooth (s) | smooth us/frame | peak RSS (GB) | "
                 "smoothing: before (GB) | peak (GB) | result (GB) | working (GB) |",
                 "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in rows:
            lines.append(f"| {r['frames']:,} | {r['seconds_resect']:.1f} | "
                         f"{r['seconds_smooth']:.1f} | "
                         f"{1e6 * r['seconds_smooth'] / r['frames']:.0f} | "
                         f"{r['peak'] / 2**30:.2f} | {r['before_smooth'] / 2**30:.2f} | "
                         f"{r['peak_smooth'] / 2**30:.2f} | {r['smoothed'] / 2**30:.2f} | "
                         f"{_work(r) / 2**30:.2f} |")
        if cmp:
            lines.append(f"\nWindows vs one window on {args.compare:,} frames "
                         f"(largest |dz| / posterior sigma of the pose coordinates): "
                         + ", ".join(f"{k}: {v['max_sigma']:.2e} (rms {v['rms_sigma']:.1e}, "
                                     f"sigmas within {v['sigma_ratio']:.1e}, log-evidence "
                                     f"{v['log_evidence_diff']:+.3f})"
                                     for k, v in cmp.items()) + "\n")
        _machine.append_record(RESULTS, "Scale-out results", "\n".join(lines) + "\n")
        print("appended to", RESULTS)


if __name__ == "__main__":
    main()
