"""Worked example: one long video resected by several hosts with ``jax.distributed``.

Every process calls ``jax.distributed.initialize``, takes its share of the frames (a contiguous
range, so each host reads only its part of the observations), solves it with ``jr.resect`` on
its own local devices (frames sharded over them), and writes its part of the motion table;
process 0 waits for the others at a barrier and joins the parts.  Frames are independent in the
per-frame adjustment, so no collective communication is needed beyond the barrier; the 6DOF
reference is taken from the first valid frame of the whole video (process 0's part) and applied
by every process.

Try it on one machine with two processes:

    python experiments/multihost_resect.py --observations obs.csv --camera camera.json \\
        --targets targets.csv --out poses.csv --num-processes 2 --process-id 0 &
    python experiments/multihost_resect.py ... --num-processes 2 --process-id 1

(``--coordinator host:port`` of process 0; default ``localhost:12355``.)  On a cluster, start
one process per host with the same ``--num-processes`` and its own ``--process-id``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--observations", required=True)
    ap.add_argument("--camera", required=True)
    ap.add_argument("--targets", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--coordinator", default="localhost:12355")
    ap.add_argument("--num-processes", type=int, required=True)
    ap.add_argument("--process-id", type=int, required=True)
    ap.add_argument("--cpu-devices", type=int, default=1,
                    help="local CPU devices per process (default 1)")
    args = ap.parse_args()

    os.environ.setdefault("JAXRESECT_CPU_DEVICES", str(args.cpu_devices))
    import jax

    import jaxresect as jr

    jr.configure()
    jax.distributed.initialize(coordinator_address=args.coordinator,
                               num_processes=args.num_processes, process_id=args.process_id)
    import numpy as np

    from jaxresect import io

    cam = jr.Camera.load(args.camera)
    ids, X = io.read_targets(args.targets)
    obs = io.read_observations(args.observations, ids=ids)
    F = len(obs.frames)
    bounds = np.linspace(0, F, args.num_processes + 1).astype(int)
    lo, hi = bounds[args.process_id], bounds[args.process_id + 1]
    res = jr.resect(cam, X, obs.xy[lo:hi],
                    options=jr.AdjustmentOptions(devices=jax.local_devices()))

    # the reference pose: process 0's first valid frame, shared through a file next to --out
    out = Path(args.out)
    ref_file = out.with_suffix(".reference.npy")
    if args.process_id == 0:
        valid = np.flatnonzero(np.asarray(res.status) == 0)
        rv, tv = (np.asarray(a) for a in res.to_opencv())
        np.save(ref_file, np.r_[rv[valid[0]], tv[valid[0]]])
    from jax.experimental import multihost_utils

    multihost_utils.sync_global_devices("reference written")
    ref = np.load(ref_file)
    motion = res.motion(reference=(ref[:3], ref[3:]))
    fps = 29.97
    time = obs.time[lo:hi] if obs.time is not None else obs.frames[lo:hi] / fps
    part = out.with_suffix(f".part{args.process_id}.csv")
    io.write_table(part, {"frame": obs.frames[lo:hi], "time": time, **res.columns(motion)})
    multihost_utils.sync_global_devices("parts written")
    if args.process_id == 0:
        lines = []
        for p in range(args.num_processes):
            path = out.with_suffix(f".part{p}.csv")
            text = path.read_text().splitlines()
            lines += text if p == 0 else text[1:]
            path.unlink()
        ref_file.unlink()
        from jaxresect.io.fs import atomic_write_text

        atomic_write_text(out, "\n".join(lines) + "\n")
        print(f"{out}: {F} frames from {args.num_processes} processes "
              f"({jax.device_count()} devices in all)")
    multihost_utils.sync_global_devices("done")


if __name__ == "__main__":
    main()
