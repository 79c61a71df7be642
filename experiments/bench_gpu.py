"""Accelerator benchmark: frames per second of the whole-video resection against batch size, on
the benign 12-target scene and on issue 13's hard scenes (the 9x6 chessboard video and the
narrow 3D field of ``experiments/scenes.py``), with the smoother on the benign scene.

One short command on a machine with a GPU (or on the CPU, with smaller batches):

    python experiments/bench_gpu.py                 # every scene, default batch sizes
    python experiments/bench_gpu.py --batches 10000 100000 1000000 --record
    python experiments/bench_gpu.py --scenes board narrow --no-smoother --batches 1000 10000

The adjustment runs in float64 (``jr.resect`` refuses JAX's 32-bit mode), in a child process
so that the parent's JAX stays unconfigured. Per scene and batch it reports the warm frames per
second (best of three), the first call of the process (tracing and compilation included), the
valid fraction and the LM evaluations' p50/p99. The peer is the OpenCV loop that issue 13 names
for the scene (ITERATIVE on the benign scene, the IPPE loop on the board, SQPNP on the narrow
field), one ``cv2.solvePnP`` per frame on the host's CPU, timed in the same process on up to
5,000 frames of the scene (the ratio is jaxresect's frames/s over the loop's). The goal of
issues 9 and 13 is 1,000,000 frames per second on one H100-class GPU. With ``--record`` the
table (device, commit and machine named) is appended to experiments/results/gpu.md.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))   # scenes.py and _machine.py beside this file
SCENES = ("benign", "board", "narrow")
PEER = {"benign": "ITERATIVE", "board": "IPPE", "narrow": "SQPNP"}
PEER_FRAMES = 5000


def make_scene(name: str, F: int, seed: int = 0):
    """``(K, object points, pixels, image size)`` of ``F`` frames of one scene."""
    import numpy as np

    import scenes

    if name == "board":
        K, X, _, _, uv = scenes.chessboard_video(F, seed=seed)
        return K, X, uv, (1280, 720)
    if name == "narrow":
        K, X, _, _, uv = scenes.narrow_field(F, seed=seed)
        return K, X, uv, (1280, 720)
    if name != "benign":
        raise SystemExit(f"argument --scenes: unknown scene {name!r} (expected one of "
                         f"{', '.join(SCENES)})")
    # 12 well-spread targets at ~6 m, smooth motion, 1 px noise (the first round's benchmark)
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    K = np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]])
    X = rng.uniform(-1.5, 1.5, (12, 3))
    t = np.arange(F) / 30.0
    rv = np.stack([0.05 * np.sin(0.9 * t), 0.04 * np.sin(1.3 * t + 1),
                   0.03 * np.sin(0.7 * t)], -1)
    tv = np.stack([0.1 * np.sin(0.5 * t), 0.05 * np.sin(0.8 * t),
                   6 + 0.1 * np.sin(1.1 * t)], -1)
    R = Rotation.from_rotvec(rv).as_matrix()
    Xc = np.einsum("fij,nj->fni", R, X) + tv[:, None]
    uv = 800.0 * Xc[..., :2] / Xc[..., 2:3] + np.array([320.0, 240.0])
    return K, X, uv + rng.normal(0, 1, (F, 12, 2)), (640, 480)


def peer_us(name: str, K, X, uv) -> float:
    """Microseconds per frame of the scene's OpenCV loop (best of three passes)."""
    import cv2
    import numpy as np

    flag = getattr(cv2, f"SOLVEPNP_{PEER[name]}")
    X = np.ascontiguousarray(X, dtype=np.float64)
    frames = [np.ascontiguousarray(f) for f in uv[:PEER_FRAMES]]
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for x in frames:
            cv2.solvePnP(X, x, K, None, flags=flag)
        best = min(best, time.perf_counter() - t0)
    return best / len(frames) * 1e6


def child(scene_names, batches, with_smoother: bool, chunk: int | None) -> dict:
    """The measurements, in this process (``jr.configure()``: float64, the devices)."""
    import jax
    import numpy as np

    import jaxresect as jr

    jr.configure()
    import _machine

    dev = jax.devices()[0]
    gpu = dev.platform != "cpu"
    chunk = chunk or (65536 if gpu else None)
    batches = batches or ([1000, 10_000, 100_000, 1_000_000] if gpu else [1000, 10_000])
    out = {"device": str(dev), "device_kind": dev.device_kind, "n_devices": len(jax.devices()),
           "gpu": gpu, "machine": _machine.machine(), "scenes": {}}
    for name in scene_names:
        rows = {}
        K, X, uv, size = make_scene(name, max(batches))
        cam = jr.Camera.from_opencv(K, None, size)
        peer = peer_us(name, K, X, uv)
        for F in batches:
            opts = (jr.AdjustmentOptions() if chunk is None else
                    jr.AdjustmentOptions(chunk_size=min(F, chunk)))
            x = uv[:F]
            t0 = time.perf_counter()
            res = jr.resect(cam, X, x, options=opts)
            jax.block_until_ready(res.R)
            first = time.perf_counter() - t0
            ts = []
            for _ in range(3):
                t0 = time.perf_counter()
                res = jr.resect(cam, X, x, options=opts)
                jax.block_until_ready(res.R)
                ts.append(time.perf_counter() - t0)
            fps = F / min(ts)
            it = np.asarray(res.iterations)
            row = {"frames_per_s": fps, "first_call_s": first,
                   "valid": float(np.mean(np.asarray(res.status) == 0)),
                   "evals_p50": float(np.percentile(it, 50)),
                   "evals_p99": float(np.percentile(it, 99)),
                   "peer_frames_per_s": 1e6 / peer, "ratio": fps * peer / 1e6}
            if with_smoother and name == "benign":
                t0 = time.perf_counter()
                sm = jr.smooth(cam, X, x, fps=30.0, init=res)
                jax.block_until_ready(sm.R)
                row["smooth_first_s"] = time.perf_counter() - t0
                t0 = time.perf_counter()
                sm = jr.smooth(cam, X, x, fps=30.0, init=res)
                jax.block_until_ready(sm.R)
                row["smooth_frames_per_s"] = F / (time.perf_counter() - t0)
            rows[F] = row
            print(f"  {name} {F}: {fps:,.0f} frames/s warm "
                  f"({row['ratio']:.2f}x the {PEER[name]} loop), first call {first:.1f} s, "
                  f"{100 * row['valid']:.2f} % valid", file=sys.stderr, flush=True)
        out["scenes"][name] = rows
    return out


def run_child(args) -> dict:
    cmd = [sys.executable, __file__, "--child", "--scenes", *args.scenes]
    if args.batches:
        cmd += ["--batches", *map(str, args.batches)]
    if args.no_smoother:
        cmd.append("--no-smoother")
    if args.chunk:
        cmd += ["--chunk", str(args.chunk)]
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True)
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise SystemExit(f"benchmark child failed with exit code {proc.returncode} (its messages "
                     "are above)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, nargs="+", default=None,
                    help="frame counts (default: 1e3..1e6 on a GPU, 1e3 and 1e4 on a CPU)")
    ap.add_argument("--scenes", nargs="+", default=list(SCENES), choices=SCENES)
    ap.add_argument("--chunk", type=int, default=None,
                    help="frames per chunk (default: 65536 on a GPU, the library's on a CPU)")
    ap.add_argument("--no-smoother", action="store_true")
    ap.add_argument("--record", action="store_true")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.batches is not None and min(args.batches) < 1:
        ap.error("argument --batches: frame counts must be positive")
    if args.child:
        print("RESULT " + json.dumps(child(args.scenes, args.batches, not args.no_smoother,
                                           args.chunk)), flush=True)
        return
    # no JAX in this process: on a GPU it would take most of the device's memory from the child
    import _machine

    r = run_child(args)
    where = "" if r["gpu"] else " (no GPU: the CPU's devices)"
    lines = [f"\n## {dt.date.today().isoformat()} on {r['device_kind']}{where}, "
             f"{r['n_devices']} device(s), float64, code at {_machine.commit()}\n",
             f"Machine: {r['machine']}\n",
             "| scene | frames | jr.resect frames/s (warm) | first call (s) | OpenCV "
             "loop frames/s (ratio) | LM evaluations p50/p99 | valid | smoother frames/s |",
             "|---|---|---|---|---|---|---|---|"]
    best = {}
    for name, rows in r["scenes"].items():
        for F, v in rows.items():
            sm = v.get("smooth_frames_per_s")
            lines.append(
                f"| {name} | {F} | {v['frames_per_s']:,.0f} | "
                f"{v['first_call_s']:.1f} | {PEER[name]} {v['peer_frames_per_s']:,.0f} "
                f"({v['ratio']:.2f}x) | {v['evals_p50']:.0f}/{v['evals_p99']:.0f} | "
                f"{100 * v['valid']:.2f} % | {'' if sm is None else f'{sm:,.0f}'} |")
            best[name] = max(best.get(name, 0.0), v["frames_per_s"])
    text = "\n".join(lines)
    print(text)
    for name, fps in best.items():
        print(f"best {name} throughput {fps:,.0f} frames/s ({fps / 1e6:.3f}x the 1,000,000 "
              f"frames/s goal)")
    if args.record:
        path = HERE / "results" / "gpu.md"
        new = not path.exists()
        with open(path, "a") as f:
            if new:
                f.write("# Accelerator benchmark (experiments/bench_gpu.py)\n\nFrames per second "
                        "of jr.resect by scene and batch; the ratio is against the scene's "
                        "OpenCV loop on the same machine's CPU, timed in the same process. The "
                        "first call is the process's first at that batch size, with the "
                        "persistent caches as found.\n")
            f.write(text + "\n")


if __name__ == "__main__":
    main()
