"""Several cameras in time (issue 43): clock offsets estimated from the record, and the smoother
taking every camera's frame at its own time, measured against the simulator's truth.

1. **A 13.7 ms offset between two 30 fps cameras** (the demo pontoon, cameras 75 deg apart,
   0.3 px noise, OpenCV's projections, ``records`` records of ``frames`` frames): the offset's
   error and its sigma (the RMS of error / sigma over the records: its honesty), then the
   smoothed translation and rotation error RMS against the truth at every sample with the
   estimated offset, against the same motion filmed synchronised (both cameras at camera 0's
   times, the same noise): the issue's aim is at most 1.2x.  Beside it, what ignoring the
   offset costs (offset 0 assumed, the frames merged as if synchronised).
2. **25 fps + 30 fps** (a 5 ms offset): the same.
3. **The hard case**: a short, quiet record (60 frames, the waves' amplitudes a fifth):
   little motion to time by, the offset's sigma grows.
4. **Speed**: ``estimate_offsets`` and ``smooth_rig`` cold (the first call in this process)
   and warm, against ``jr.smooth`` of camera 0 alone warm (the peer: one camera's smoothing
   of the same record), in the same process.

    python experiments/bench_rig_time.py [--record] [--records 10] [--frames 300]
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import _machine  # noqa: E402
import jaxresect as jr  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _timed(fn, *a, **k):
    t0 = time.perf_counter()
    out = fn(*a, **k)
    np.asarray(getattr(getattr(out, "smoothed", out), "t", 0.0))
    return out, time.perf_counter() - t0


def _errors(out, sc):
    """RMS (over samples) of the smoothed translation (mm) and rotation (deg) errors."""
    import jax.numpy as jnp

    from jaxresect.rotations import so3_log

    R, t = sc.pose_at(np.asarray(out.times))
    et = np.asarray(out.smoothed.t) - t
    er = np.asarray(so3_log(jnp.asarray(np.einsum("fij,fkj->fik", R,
                                                  np.asarray(out.smoothed.R)))))
    return 1e3 * np.sqrt(np.mean(et ** 2, 0)), np.degrees(np.sqrt(np.mean(er ** 2, 0)))


def case(lines, label: str, *, frames: int, fps, offset: float, records: int, motion=None):
    from jaxresect.synthetic.rig_scene import rig_scene

    z, err, ratio_t, ratio_r, ignore_t, sig = [], [], [], [], [], []
    for k in range(records):
        seed = 200 + k
        sc = rig_scene(frames, fps=fps, offsets=(0.0, offset), seed=seed, motion=motion)
        out = jr.smooth_rig(sc.rig, sc.targets, sc.image_points, fps=fps, offsets="estimate")
        d, s = float(out.offsets[1]), float(out.offset_sigma[1])
        err.append(d - offset)
        sig.append(s)
        z.append((d - offset) / s)
        sync = rig_scene(frames, fps=fps[0] if np.ndim(fps) else fps, seed=seed, motion=motion)
        ref = jr.smooth_rig(sync.rig, sync.targets, sync.image_points,
                            fps=fps[0] if np.ndim(fps) else fps)
        et, er = _errors(out, sc)
        st, sr = _errors(ref, sync)
        ratio_t.append(et.max() / st.max())
        ratio_r.append(er.max() / sr.max())
        naive = jr.smooth_rig(sc.rig, sc.targets, sc.image_points, fps=fps)
        ignore_t.append(_errors(naive, sc)[0].max() / st.max())
        print(f"  {label} record {k}: offset {1e3 * d:.3f} ms +- {1e3 * s:.3f}, worst "
              f"translation {et.max():.3f} mm (synchronised {st.max():.3f}), rotation "
              f"{er.max():.4f} deg ({sr.max():.4f})", flush=True)
    err, z = np.array(err), np.array(z)
    lines.append(f"| {label} | {records} x {frames} | {1e3 * np.abs(err).max():.3f} | "
                 f"{1e3 * np.sqrt(np.mean(err ** 2)):.3f} | {1e3 * np.median(sig):.3f} | "
                 f"{np.sqrt(np.mean(z ** 2)):.2f} | {np.median(ratio_t):.3f} "
                 f"(max {np.max(ratio_t):.3f}) | {np.median(ratio_r):.3f} "
                 f"(max {np.max(ratio_r):.3f}) | {np.median(ignore_t):.2f} |")


def speed(lines, frames: int):
    from jaxresect.smoothing.rig import estimate_offsets
    from jaxresect.synthetic.rig_scene import rig_scene

    sc = rig_scene(frames, fps=30.0, offsets=(0.0, 0.0137), seed=9)
    _, est_cold = _timed(estimate_offsets, sc.rig, sc.targets, sc.image_points, sc.clocks)
    _, sm_cold = _timed(jr.smooth_rig, sc.rig, sc.targets, sc.image_points,
                        offsets=[0.0, 0.0137])
    est_warm = min(_timed(estimate_offsets, sc.rig, sc.targets, sc.image_points,
                          sc.clocks)[1] for _ in range(2))
    sm_warm = min(_timed(jr.smooth_rig, sc.rig, sc.targets, sc.image_points,
                         offsets=[0.0, 0.0137])[1] for _ in range(2))
    cam = sc.rig.cameras[0]
    jr.smooth(cam, sc.targets, sc.image_points[0], fps=30.0)
    one = min(_timed(jr.smooth, cam, sc.targets, sc.image_points[0], fps=30.0)[1]
              for _ in range(2))
    lines.append(f"| 2 x {frames} (30 fps, 13.7 ms apart) | {est_cold:.1f} | {est_warm:.2f} | "
                 f"{sm_cold:.1f} | {sm_warm:.2f} | {one:.2f} | "
                 f"{(est_warm + sm_warm) / one:.2f} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record", action="store_true")
    ap.add_argument("--records", type=int, default=10)
    ap.add_argument("--frames", type=int, default=300)
    args = ap.parse_args()
    jr.configure()
    from jaxresect.synthetic.motion import RegularWaves

    lines = [f"## {dt.date.today()}, commit {_machine.commit()}", "",
             f"Machine: {_machine.machine()}", "",
             "Speed (s; cold = the first call in this process; the peer = jr.smooth of camera "
             "0 alone, warm; ratio = (estimate + smooth) warm / the peer):", "",
             "| record | estimate cold | estimate warm | smooth_rig cold | smooth_rig warm | "
             "camera 0 smoothed | ratio |", "|---|---|---|---|---|---|---|"]
    speed(lines, args.frames)
    lines += ["", "Offsets estimated from the record (0.3 px, cameras 75 deg apart); the "
              "smoothed worst-DOF error RMS over the synchronised record's of the same motion "
              "and noise (the aim: at most 1.2x), and with the offset ignored:", "",
              "| case | records x frames | worst offset error (ms) | RMS error (ms) | "
              "median sigma (ms) | RMS error/sigma | translation vs synchronised | "
              "rotation vs synchronised | offset ignored: translation |",
              "|---|---|---|---|---|---|---|---|---|"]
    case(lines, "13.7 ms, 30 + 30 fps", frames=args.frames, fps=30.0, offset=0.0137,
         records=args.records)
    case(lines, "5 ms, 25 + 30 fps", frames=args.frames * 5 // 6, fps=(25.0, 30.0),
         offset=0.005, records=args.records)
    quiet = RegularWaves(amplitude=tuple(a / 5 for a in RegularWaves().amplitude))
    case(lines, "hard: 13.7 ms, quiet, 60 frames", frames=60, fps=30.0, offset=0.0137,
         records=args.records, motion=quiet)
    text = "\n".join(lines) + "\n\n"
    print(text)
    if args.record:
        _machine.append_record(ROOT / "experiments" / "results" / "rig_time.md",
                               "Several cameras in time: offsets and the smoother", text)


if __name__ == "__main__":
    main()
