"""Benchmark: the smoothing pass (jr.smooth, learned prior) against GTSAM's batch smoother.

Issue 5's protocol.  One wave-driven trajectory (JONSWAP sea, the default scene's pontoon and
camera without lens distortion, because GTSAM's ``Cal3_S2`` has none), 30 fps, 13 targets,
0.5 px Gaussian noise.  The same pixels go to

* **jaxresect**: ``jr.smooth(cam, X, xy, fps=30)`` with its defaults — per-frame resections
  (DLT + vmapped LM), the prior (constant velocity) learned by maximising the evidence, the
  O(F) MAP solve and the posterior — timed end to end, warm (compiled in a first call that
  is timed separately as "cold");
* **GTSAM** (the peer): a ``NonlinearFactorGraph`` of ``GenericProjectionFactorCal3_S2``
  (sigma 0.5 px) per observation with the targets pinned (``NonlinearEqualityPoint3``) and
  ``BetweenFactorPose3`` random-walk priors between consecutive camera poses, solved by the
  batch ``LevenbergMarquardtOptimizer`` from per-frame ``cv2.solvePnP`` poses.  The
  random-walk sigmas (rotation, translation) are **tuned on the truth** by a grid search on a
  short stretch of the same data; the timed run is the tuned one, its initialisation
  included, the tuning not.

It prints rotation (deg) and translation (mm) RMSE against the truth for the per-frame
solutions, jaxresect and GTSAM, the time ratio GTSAM / jaxresect, the 60,000 / 6,000-frame
scaling of jr.smooth, and the machine.  ``--record`` appends the result to
experiments/results/smoothing.md.

    python experiments/bench_smoothing.py [--frames 6000] [--scale 60000] [--record]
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

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _machine  # noqa: E402  (experiments/_machine.py)
from jaxresect import synthetic as syn

jr.configure()  # float64, one CPU device per core, the compilation cache


def machine() -> str:
    return _machine.machine("gtsam")


def make_data(F, n_targets=13, noise=0.5, fps=30.0, seed=0):
    scene = syn.default_scene()
    cam0 = scene.camera
    K = np.array([[cam0.fx, 0, cam0.cx], [0, cam0.fy, cam0.cy], [0, 0, 1.0]])
    cam = jr.Camera.from_opencv(K, np.zeros(5), image_size=cam0.image_size)
    t = np.arange(F) / fps
    six = syn.JonswapWaves(seed=seed).sixdof(t)
    rv, tv = syn.sixdof_to_pose(six, scene.rvec, scene.tvec, scene.reference_point)
    X = np.asarray(scene.targets[:n_targets], float)
    R = np.stack([cv2.Rodrigues(r)[0] for r in rv])
    uv = np.einsum("fij,nj->fni", R, X) + tv[:, None]
    uv = uv[..., :2] / uv[..., 2:]
    uv = uv * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    rng = np.random.default_rng(seed + 1)
    return cam, K, X, R, tv, uv + rng.normal(0, noise, uv.shape)


def errors(R, t, R_true, t_true):
    """RMS rotation error (deg) and translation error (mm) of object -> camera poses."""
    c = (np.einsum("fij,fij->f", np.asarray(R), R_true) - 1) / 2
    ang = np.degrees(np.arccos(np.clip(c, -1, 1)))
    d = np.linalg.norm(np.asarray(t) - t_true, axis=1) * 1e3
    return float(np.sqrt(np.mean(ang ** 2))), float(np.sqrt(np.mean(d ** 2)))


# ------------------------------------------------------------------------------- GTSAM peer
def gtsam_smoother(K, X, uv, noise, sigma_rot, sigma_trans, init=None):
    """Batch LM over projection factors (targets pinned) + random-walk between factors.
    Returns ``(R, t, seconds)`` with object -> camera poses; ``init`` (R, t) or per-frame
    cv2.solvePnP (timed)."""
    import gtsam
    from gtsam.symbol_shorthand import L
    from gtsam.symbol_shorthand import X as XP

    t0 = time.perf_counter()
    F, n = uv.shape[:2]
    if init is None:
        Ri, ti = np.zeros((F, 3, 3)), np.zeros((F, 3))
        for k in range(F):
            _, r, tt = cv2.solvePnP(X, uv[k], K, None, flags=cv2.SOLVEPNP_ITERATIVE)
            Ri[k], ti[k] = cv2.Rodrigues(r)[0], tt.ravel()
    else:
        Ri, ti = init
    cal = gtsam.Cal3_S2(K[0, 0], K[1, 1], 0.0, K[0, 2], K[1, 2])
    pix = gtsam.noiseModel.Isotropic.Sigma(2, noise)
    between = gtsam.noiseModel.Diagonal.Sigmas(
        np.r_[np.full(3, sigma_rot), np.full(3, sigma_trans)])
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    for j in range(n):
        p = gtsam.Point3(*X[j])
        graph.add(gtsam.NonlinearEqualityPoint3(L(j), p))
        values.insert(L(j), p)
    ident = gtsam.Pose3()
    for k in range(F):
        # GTSAM's pose is the camera in the world: (R^T, -R^T t)
        values.insert(XP(k), gtsam.Pose3(gtsam.Rot3(Ri[k].T), -Ri[k].T @ ti[k]))
        for j in range(n):
            graph.add(gtsam.GenericProjectionFactorCal3_S2(
                gtsam.Point2(*uv[k, j]), pix, XP(k), L(j), cal))
        if k:
            graph.add(gtsam.BetweenFactorPose3(XP(k - 1), XP(k), ident, between))
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-6)
    params.setMaxIterations(50)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    R = np.zeros((F, 3, 3))
    t = np.zeros((F, 3))
    for k in range(F):
        P = result.atPose3(XP(k))
        Rw = P.rotation().matrix()
        R[k], t[k] = Rw.T, -Rw.T @ np.asarray(P.translation())
    return R, t, time.perf_counter() - t0


def tune_gtsam(K, X, uv, noise, R_true, t_true, frames, base):
    """Grid search of the random-walk sigmas on the truth (the peer at its best): the pair
    minimising the sum of the rotation and translation RMSE, each relative to the per-frame
    error ``base``."""
    uv = uv[:frames]
    Rt, tt = R_true[:frames], t_true[:frames]
    best = None
    grid = (3e-4, 1e-3, 2e-3, 3e-3, 5e-3, 1e-2, 2e-2, 3e-2)
    for s_rot in grid:
        for s_tr in grid:
            R, t, _ = gtsam_smoother(K, X, uv, noise, s_rot, s_tr)
            e = errors(R, t, Rt, tt)
            score = e[0] / base[0] + e[1] / base[1]
            if best is None or score < best[0]:
                best = (score, s_rot, s_tr)
    return best[1], best[2]


# ------------------------------------------------------------------------------------ main
def run_jaxresect(cam, X, uv, fps, repeats=1):
    """``(result, median seconds over repeats)`` of jr.smooth with its defaults."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sm = jr.smooth(cam, X, uv, fps=fps)
        jax.block_until_ready(sm.R)
        times.append(time.perf_counter() - t0)
    return sm, float(np.median(times))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=6000)
    ap.add_argument("--scale", type=int, default=60000,
                    help="frames of the scaling run (0: skip)")
    ap.add_argument("--tune-frames", type=int, default=1500,
                    help="frames of the GTSAM sigma grid search")
    ap.add_argument("--noise", type=float, default=0.5)
    ap.add_argument("--repeats", type=int, default=3,
                    help="timed runs of each solver; the median is reported")
    ap.add_argument("--record", action="store_true",
                    help="append the result to experiments/results/smoothing.md")
    args = ap.parse_args()
    fps = 30.0
    print(machine())
    cam, K, X, R_true, t_true, uv = make_data(args.frames, noise=args.noise, fps=fps)
    print(f"{args.frames} frames x {X.shape[0]} targets, {args.noise} px noise, {fps:g} fps")

    _, cold = run_jaxresect(cam, X, uv, fps)
    sm, warm = run_jaxresect(cam, X, uv, fps, args.repeats)
    raw_err = errors(sm.raw.R, sm.raw.t, R_true, t_true)
    jr_err = errors(sm.R, sm.t, R_true, t_true)
    print(f"jaxresect: cold {cold:.2f} s, warm {warm:.2f} s, prior {sm.prior.describe()}")

    s_rot, s_tr = tune_gtsam(K, X, uv, args.noise, R_true, t_true, args.tune_frames,
                             errors(sm.raw.R[:args.tune_frames], sm.raw.t[:args.tune_frames],
                                    R_true[:args.tune_frames], t_true[:args.tune_frames]))
    print(f"GTSAM tuned on the truth ({args.tune_frames} frames): sigma_rot {s_rot:g} rad, "
          f"sigma_trans {s_tr:g} m")
    runs = [gtsam_smoother(K, X, uv, args.noise, s_rot, s_tr) for _ in range(args.repeats)]
    Rg, tg, _ = runs[0]
    t_gtsam = float(np.median([r[2] for r in runs]))
    g_err = errors(Rg, tg, R_true, t_true)

    lines = [
        f"| per-frame (jr.resect) | {raw_err[0]:.4f} | {raw_err[1]:.3f} | - |",
        f"| GTSAM batch LM, random walk tuned on truth | {g_err[0]:.4f} | {g_err[1]:.3f} | "
        f"{t_gtsam:.2f} |",
        f"| jr.smooth defaults (learned prior), warm | {jr_err[0]:.4f} | {jr_err[1]:.3f} | "
        f"{warm:.2f} |",
        f"| jr.smooth defaults, cold (compile included) | | | {cold:.2f} |",
    ]
    ratio = t_gtsam / warm
    print("| solution | rotation RMSE (deg) | translation RMSE (mm) | time (s) |")
    print("|---|---|---|---|")
    print("\n".join(lines))
    print(f"speed: GTSAM / jaxresect = {ratio:.1f}x warm, {t_gtsam / cold:.1f}x cold")
    ok_acc = jr_err[0] <= g_err[0] and jr_err[1] <= g_err[1]
    print(f"accuracy: jaxresect {'<=' if ok_acc else 'NOT <='} GTSAM in both")

    scale_line = ""
    if args.scale:
        cam2, _, X2, R2, t2, uv2 = make_data(args.scale, noise=args.noise, fps=fps, seed=1)
        run_jaxresect(cam2, X2, uv2, fps)
        sm2, t_big = run_jaxresect(cam2, X2, uv2, fps)
        big_err = errors(sm2.R, sm2.t, R2, t2)
        s = t_big / warm
        scale_line = (f"scaling: {args.scale} frames in {t_big:.2f} s warm, "
                      f"{s:.1f}x the {args.frames}-frame time (target <= "
                      f"{12 * args.scale / args.frames / 10:g}); errors {big_err[0]:.4f} deg, "
                      f"{big_err[1]:.3f} mm")
        print(scale_line)

    if args.record:
        path = Path(__file__).parent / "results" / "smoothing.md"
        head = "" if path.exists() else (
            "# Smoothing benchmark (issue 5)\n\nGenerated by "
            "`python experiments/bench_smoothing.py --record`; newest last.\n")
        text = (f"{head}\n## {dt.date.today()}: {args.frames} frames x {X.shape[0]} targets, "
                f"{args.noise} px, {fps:g} fps\n\ncode at {_machine.commit()}; "
                f"machine: {machine()}\n\n"
                "| solution | rotation RMSE (deg) | translation RMSE (mm) | "
                f"time (s), median of {args.repeats} |\n"
                "|---|---|---|---|\n" + "\n".join(lines) + "\n\n"
                f"- GTSAM random-walk sigmas tuned on the truth: {s_rot:g} rad, {s_tr:g} m\n"
                f"- jr.smooth learned prior: {sm.prior.describe().replace(chr(10), '; ')}\n"
                f"- speed: GTSAM / jaxresect = **{ratio:.1f}x** (warm), "
                f"{t_gtsam / cold:.1f}x (cold)\n"
                + (f"- {scale_line}\n" if scale_line else ""))
        with open(path, "a") as f:
            f.write(text)
        print(f"recorded in {path}")


if __name__ == "__main__":
    main()
