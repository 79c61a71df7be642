"""Tracking accuracy and speed on videos the project renders itself (issue 4).

For each scenario the simulator (:mod:`jaxresect.synthetic`) renders a 1280x720 MJPG video of
the demo pontoon with sensor noise, motion blur, defocus, lighting change and passing
occluders; :func:`jaxresect.tracking.track` follows the circular targets from the seeds (the
simulator's perturbed first-frame clicks), once without and once with ``--camera --targets``
(pose-aided re-acquisition).  Against the ground truth it reports:

* RMS and max error against the **true projected centres** (the issue's metric), and against
  the area centroids (the perspective bias removed, to show what the tracker itself adds);
* the fraction of visible target-frames tracked, and the rows written for hidden targets;
* for every occlusion by a passing object, the frames from reappearance to re-acquisition;
* throughput: ``track`` against a bare ``cv2.VideoCapture.read`` loop over the same video,
  interleaved in the same process (median of 5), with and without the prefetch thread.

Usage::

    python experiments/bench_tracking.py [--seconds 10] [--write experiments/results/tracking.md]
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

import jaxresect
from jaxresect.synthetic import (
    JonswapWaves,
    RegularWaves,
    RenderOptions,
    Visibility,
    default_scene,
    simulate,
)
from jaxresect.synthetic.simulation import drift_out_of_view
from jaxresect.tracking import TrackOptions, track

jaxresect.configure()  # float64, one CPU device per core, the compilation cache

TARGETS = {"rms": 0.05, "max": 0.5, "tracked": 0.99, "hidden_rows": 0, "reacquire": 3,
           "speed": 0.5}


def scenarios(seconds: float):
    base = RenderOptions(noise=2.0, exposure=0.4, defocus=0.5, jpeg_quality=90,
                         occlusion_rate=0.01, lighting=0.12)
    yield ("demo: regular waves, light targets, noise 2 DN, blur 0.4, MJPG q90, 1% occluded",
           default_scene(), RegularWaves(), base, seconds)
    yield ("hard: JONSWAP Hs 0.2 m, dark targets, noise 4 DN, blur 0.6, MJPG q75, 5% occluded, "
           "lighting +-25%",
           default_scene(polarity="dark"), JonswapWaves(hs=0.2, tp=2.8, seed=3),
           dataclasses.replace(base, noise=4.0, exposure=0.6, jpeg_quality=75,
                               occlusion_rate=0.05, lighting=0.25), seconds)
    sc = default_scene()
    yield ("leave: regular waves + sideways drift, targets leave the image",
           sc, dataclasses.replace(RegularWaves(), drift=tuple(drift_out_of_view(sc, seconds))),
           base, seconds)


def accuracy(sim, res) -> dict:
    n_t = len(sim.scene.target_ids)
    cols = [res.ids.index(i) for i in sim.ids[:n_t]]
    xy = res.xy[:, cols]
    truth = sim.xy[:, :n_t]
    cen = truth + sim.bias[:, :n_t]
    vis = sim.visibility[:, :n_t] == Visibility.VISIBLE
    obs = np.isfinite(xy[..., 0])
    both = vis & obs
    e = np.linalg.norm(xy - truth, axis=-1)[both]
    ec = np.linalg.norm(xy - cen, axis=-1)[both]
    bias = np.linalg.norm(sim.bias[:, :n_t], axis=-1)[vis]
    delays = []
    occl = sim.visibility[:, :n_t] == Visibility.OCCLUDER
    for j in range(n_t):
        k = 0
        F = occl.shape[0]
        while k < F:
            if occl[k, j]:
                end = k
                while end < F and occl[end, j]:
                    end += 1
                r = end  # first frame after the occlusion
                if r < F and vis[r, j]:
                    later = np.flatnonzero(obs[r:, j])
                    delays.append(int(later[0]) if later.size else 10**6)
                k = end
            else:
                k += 1
    return {"rms": float(np.sqrt(np.mean(e**2))), "max": float(e.max()),
            "rms_centroid": float(np.sqrt(np.mean(ec**2))), "max_centroid": float(ec.max()),
            "bias_rms": float(np.sqrt(np.mean(bias**2))), "bias_max": float(bias.max()),
            "tracked": float(both.sum() / vis.sum()), "visible": int(vis.sum()),
            "hidden_rows": int((obs & ~vis).sum()), "hidden": int((~vis).sum()),
            "delays": delays, "occluded_frames": float(occl.any(1).mean())}


def throughput(video: Path, seeds: Path, repeats: int = 5) -> dict:
    rates = {"decode": [], "track": [], "track_noprefetch": []}
    n = 0
    for _ in range(repeats):
        cap = cv2.VideoCapture(str(video))
        t = time.perf_counter()
        n = 0
        while True:
            ok, _ = cap.read()
            if not ok:
                break
            n += 1
        rates["decode"].append(n / (time.perf_counter() - t))
        cap.release()
        for key, pre in (("track", True), ("track_noprefetch", False)):
            t = time.perf_counter()
            r = track(str(video), seeds=str(seeds), options=TrackOptions(prefetch=pre))
            rates[key].append(len(r.frames) / (time.perf_counter() - t))
    out = {k: statistics.median(v) for k, v in rates.items()}
    out["frames"] = n
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--write", default=None, help="write the results as Markdown here")
    ap.add_argument("--keep", default=None, help="keep the rendered scenarios in this folder")
    args = ap.parse_args(argv)
    machine = (f"{platform.platform()}, {platform.processor() or platform.machine()}, "
               f"{os.cpu_count()} CPUs, Python {platform.python_version()}, "
               f"OpenCV {cv2.__version__}")
    date = datetime.date.today().isoformat()
    print(f"# bench_tracking  {date}\n# machine: {machine}")
    lines = []
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_tracking_"))
    for s, (title, scene, motion, opts, secs) in enumerate(scenarios(args.seconds)):
        t0 = time.perf_counter()
        sim = simulate(scene, motion, seconds=secs, fps=30, options=opts, seed=s + 1)
        out = root / f"scenario{s}"
        paths = sim.write(out, force=True)
        t_render = time.perf_counter() - t0
        print(f"\n## {title}\n   rendered {sim.n_frames} frames in {t_render:.1f} s "
              f"({t_render / sim.n_frames * 1e3:.0f} ms/frame incl. truth and MJPG writing)")
        rows = []
        for label, kw in (("seeds only", {}),
                          ("seeds + camera + targets", {"camera": paths["camera"],
                                                        "targets": paths["targets"]})):
            res = track(str(paths["video"]), seeds=str(paths["seeds"]), **kw)
            a = accuracy(sim, res)
            rows.append((label, a))
            d = a["delays"]
            print(f"   {label:26s} rms {a['rms']:.4f} px  max {a['max']:.3f} px  "
                  f"(vs centroid rms {a['rms_centroid']:.4f} max {a['max_centroid']:.3f}; "
                  f"perspective bias rms {a['bias_rms']:.4f} max {a['bias_max']:.3f})  "
                  f"tracked {100 * a['tracked']:.2f}% of {a['visible']}  "
                  f"rows for hidden {a['hidden_rows']} of {a['hidden']}  "
                  f"re-acquired after {d} frames  "
                  f"(frames with an occluded target {100 * a['occluded_frames']:.1f}%)")
        sp = throughput(paths["video"], paths["seeds"]) if s == 0 else None
        if sp:
            print(f"   throughput: decode {sp['decode']:.0f} fps, track {sp['track']:.0f} fps "
                  f"(ratio {sp['track'] / sp['decode']:.2f}), without prefetch "
                  f"{sp['track_noprefetch']:.0f} fps (ratio "
                  f"{sp['track_noprefetch'] / sp['decode']:.2f})")
        lines.append((title, sim.n_frames, rows, sp))
    if args.write:
        Path(args.write).parent.mkdir(parents=True, exist_ok=True)
        Path(args.write).write_text(markdown(lines, machine, date, args.seconds))
        print(f"\nwrote {args.write}")
    return 0


def _verdict(ok: bool) -> str:
    return "met" if ok else "**MISSED**"


def markdown(lines, machine, date, seconds) -> str:
    """The results file: targets against measurements (demo scenario), then every scenario."""
    title, nf, rows, sp = lines[0]
    out = [
        "# Tracking accuracy and speed (issue 4)", "",
        f"Generated by `python experiments/bench_tracking.py --seconds {seconds:g} --write "
        f"experiments/results/tracking.md` on {date}.", f"Machine: {machine}.", "",
        "Videos rendered by `jaxresect.synthetic` (1280x720 MJPG, the demo pontoon with 14 "
        "circular targets of 13-19 px), tracked from the simulator's first-frame clicks (a few "
        "px off). Errors are against the **true projected circle centres**; 'vs centroid' "
        "removes the perspective bias (area centroid of the imaged disc minus projected "
        "centre), which no centroid tracker sees and which is listed separately.", "",
        f"## The issue's targets (scenario '{title.split(':')[0]}', {nf} frames: {title})", "",
        "| quantity | target | seeds only | seeds + camera + targets |", "|---|---|---|---|",
    ]
    a0, a1 = rows[0][1], rows[1][1]

    def row(name, target, f, ok):
        out.append(f"| {name} | {target} | {f(a0)} ({_verdict(ok(a0))}) | {f(a1)} "
                   f"({_verdict(ok(a1))}) |")

    row("RMS error vs true projected centres", "<= 0.05 px", lambda a: f"{a['rms']:.4f} px",
        lambda a: a["rms"] <= TARGETS["rms"])
    row("max error", "<= 0.5 px", lambda a: f"{a['max']:.3f} px",
        lambda a: a["max"] <= TARGETS["max"])
    row("visible target-frames tracked", ">= 99 %",
        lambda a: f"{100 * a['tracked']:.2f} % of {a['visible']}",
        lambda a: a["tracked"] >= TARGETS["tracked"])
    row("rows for hidden targets", "0", lambda a: f"{a['hidden_rows']} of {a['hidden']}",
        lambda a: a["hidden_rows"] == 0)
    row("re-acquired after an occlusion", "<= 3 frames",
        lambda a: f"{a['delays']} frames", lambda a: max(a["delays"] or [0]) <= 3)
    if sp:
        r, r0 = sp["track"] / sp["decode"], sp["track_noprefetch"] / sp["decode"]
        out += ["", f"Throughput (same video, same process, interleaved, median of 5): bare "
                f"`cv2.VideoCapture.read` loop {sp['decode']:.0f} fps; `track` (seeds only) "
                f"{sp['track']:.0f} fps: **ratio {r:.2f}** against the target >= 0.5 "
                f"({_verdict(r >= TARGETS['speed'])}). Without the prefetch thread (decoding "
                f"and tracking one after the other on one core) {sp['track_noprefetch']:.0f} "
                f"fps, ratio {r0:.2f} ({_verdict(r0 >= TARGETS['speed'])})."]
    out += ["", "## Every scenario", "",
            "| scenario | pose aid | RMS px | max px | RMS vs centroid | bias RMS / max | "
            "tracked | rows for hidden | re-acquired after (frames) | frames with an occluded "
            "target |", "|---|---|---|---|---|---|---|---|---|---|"]
    for title, nf, rows, _ in lines:
        for label, a in rows:
            out.append(f"| {title.split(':')[0]} ({nf} frames) | {label} | {a['rms']:.4f} | "
                       f"{a['max']:.3f} | {a['rms_centroid']:.4f} | {a['bias_rms']:.4f} / "
                       f"{a['bias_max']:.3f} | {100 * a['tracked']:.2f} % of {a['visible']} | "
                       f"{a['hidden_rows']} of {a['hidden']} | {a['delays']} | "
                       f"{100 * a['occluded_frames']:.1f} % |")
    out += [""] + [f"* {t}" for t, *_ in lines]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    sys.exit(main())
