"""Benchmark and checks of ``jaxresect.calibration`` against OpenCV (issue 16).

1. **Speed**: 40 views of a 9x6 board (1280x720, 0.3 px noise), ``calibrate`` (start,
   adjustment, covariance, rejection test) warm, against ``cv2.calibrateCamera`` (default
   criteria) on the same corners, median of 7 runs each; also optimistix's dense
   Levenberg-Marquardt on the same stacked problem (the cross-check, not the default solver).
2. **Sigmas by Monte Carlo**: one geometry (20 views), the corners re-noised ``--mc`` times;
   the spread of each estimated parameter over the predicted sigma (should be 0.9-1.1), and the
   predicted sigmas against ``cv2.calibrateCameraExtended``'s.
3. **Coverage over seeds**: ``--seeds`` geometries with known intrinsics; for each parameter,
   the fraction of seeds whose error is within 2 predicted sigmas (issue: >= 95 %), the RMS
   and mean of error / sigma (1 and 0 for exact sigmas; standard error ~1/sqrt(2 seeds)), and,
   over 80 seeds or more, how many blocks of 40 seeds have all 9 parameters at >= 95 %, with
   the chance that exact sigmas would (binomial: 0.73 for one parameter, 0.056 for nine
   independent ones).  Synthetic corners (projected with cv2.projectPoints + noise), and
   ``--rendered`` seeds of board images rendered with ``--supersample`` samples per pixel
   side, through the board detector (also the detected corners' RMS error).
4. **Real photos** (``--photos DIR``, OpenCV's samples/data/left*.jpg): fx, fy, principal point,
   RMS and sigmas against ``cv2.calibrateCamera(Extended)`` on the same corners.

    python experiments/bench_calibration.py [--mc 200] [--seeds 40] [--rendered 6]
        [--supersample 2] [--renoise 2] [--photos /tmp/calib_photos]
        [--skip speed,mc,seeds] [--record]
"""

from __future__ import annotations

import argparse
import datetime as dt
import glob
import os
import sys
import time
from pathlib import Path

import cv2
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _machine  # noqa: E402
from jaxresect.calibration import calibrate  # noqa: E402
from jaxresect.calibration.adjustment import BoardViews, residuals_all  # noqa: E402
from jaxresect.calibration.synthetic import (  # noqa: E402
    Board,
    OpenCVCamera,
    render_board,
    synthetic_views,
)
from jaxresect.calibration.views import detect_views  # noqa: E402

NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
CRIT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 300, 1e-15)


def vec(K, dist):
    return np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], np.ravel(dist)[:5]]


def median_time(fn, n=7):
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def speed(out):
    bv = synthetic_views(np.random.default_rng(0), n_views=40, noise_px=0.3)
    obj, img, size = bv.object_points, bv.image_points, bv.image_size
    obj32 = [o.astype(np.float32) for o in obj]
    img32 = [i.astype(np.float32).reshape(-1, 1, 2) for i in img]
    t = time.perf_counter()
    cal = calibrate(obj, img, size)
    cold = time.perf_counter() - t
    ours = median_time(lambda: calibrate(obj, img, size))
    cv = median_time(lambda: cv2.calibrateCamera(obj32, img32, size, None, None))
    rms, K, dist, _, _ = cv2.calibrateCamera(obj32, img32, size, None, None)
    # the dense optimistix LM on the same problem, from the same start
    m = cal.model
    K0 = cv2.initCameraMatrix2D(obj32, img32, size, 1.0)
    s, L = float(K0[0, 0]), float(np.ptp(obj[0][:, :2], 0).max())
    poses = np.array([np.r_[r.ravel(), t.ravel() / L] for r, t in
                      (cv2.solvePnP(o, i, K0, None)[1:] for o, i in zip(obj, img))])
    args = (jnp.asarray(m.pack(np.r_[K0[0, 0], K0[1, 1], K0[0, 2], K0[1, 2], np.zeros(5)], s)),
            jnp.asarray(poses))
    bv = BoardViews(points=jnp.asarray(np.stack(obj)), observed=jnp.asarray(np.stack(img)),
                    weights=jnp.ones((40, 54)), active=jnp.ones(40, bool),
                    scale=jnp.asarray(s), length=jnp.asarray(L))
    import jax
    import optimistix as optx

    def solve_dense(z0, poses0):
        """The same problem stacked whole, optimistix's dense Levenberg-Marquardt."""
        fn = lambda y, _: residuals_all(m, y[0], y[1], bv)  # noqa: E731
        solver = optx.LevenbergMarquardt(rtol=1e-12, atol=1e-12)
        sol = optx.least_squares(fn, solver, (z0, poses0), None, max_steps=300, throw=False)
        return sol.value, sol.stats["num_steps"]  # arrays only: jit returns no solver state

    dense = jax.jit(solve_dense)
    jax.block_until_ready(dense(*args))
    t_dense = median_time(lambda: jax.block_until_ready(dense(*args)), 3)
    (z, _), dense_steps = dense(*args)
    z = np.asarray(z)
    out["speed"] = {
        "views": 40, "corners_per_view": 54, "image": "1280x720", "noise_px": 0.3,
        "jaxresect_warm_s": ours, "jaxresect_cold_s": cold, "opencv_s": cv,
        "difference_s": ours - cv, "ratio_jaxresect_over_opencv": ours / cv,
        "lm_steps": cal.steps, "optimistix_dense_lm_warm_s": t_dense,
        "optimistix_dense_lm_steps": int(dense_steps),
        "max_abs_diff_vs_opencv_default_fx_fy_cx_cy_px": float(
            np.max(np.abs(cal.values[:4] - vec(K, dist)[:4]))),
        "rms_ours_opencv": [cal.rms, rms],
        "dense_vs_schur_max_abs_diff_fx_px": float(abs(z[0] * s - cal.values[0])),
    }
    print("speed:", out["speed"])


def monte_carlo(out, n):
    rng = np.random.default_rng(5)
    bv = synthetic_views(rng, n_views=20, noise_px=0.0)
    clean = bv.image_points
    est, pred = [], []
    for _ in range(n):
        noisy = [p + rng.normal(scale=0.5, size=p.shape) for p in clean]
        c = calibrate(bv.object_points, noisy, bv.image_size, reject=None)
        est.append(c.values)
        pred.append(c.std)
    est, pred = np.array(est), np.array(pred)
    spread = est.std(0, ddof=1)
    ratio = spread / pred.mean(0)
    noisy = [p + rng.normal(scale=0.5, size=p.shape) for p in clean]
    c = calibrate(bv.object_points, noisy, bv.image_size, reject=None)
    std_cv = cv2.calibrateCameraExtended(bv.object_points, [p.reshape(-1, 1, 2) for p in noisy],
                                         bv.image_size, None, None, criteria=CRIT)[5].ravel()[:9]
    out["monte_carlo"] = {
        "views": 20, "noise_px": 0.5, "draws": n,
        "spread_over_predicted": dict(zip(NAMES, np.round(ratio, 3).tolist())),
        "all_within_0.9_1.1": bool(np.all((ratio > 0.9) & (ratio < 1.1))),
        "predicted_over_opencv_std": dict(zip(NAMES, np.round(c.std / std_cv, 6).tolist())),
    }
    print("monte carlo:", out["monte_carlo"])


def _chance_all_met(n: int, params: int = len(NAMES), need: float = 0.95) -> tuple[float, float]:
    """For exact sigmas (each seed inside 2 sigma with p = 0.9545): the chance that one
    parameter is inside in at least ``need`` of ``n`` seeds, and that all ``params`` are
    (taken as independent)."""
    from math import ceil, comb

    p, k0 = 0.9545, ceil(need * n - 1e-9)
    one = sum(comb(n, k) * p ** k * (1 - p) ** (n - k) for k in range(k0, n + 1))
    return one, one ** params


def _coverage(zs: np.ndarray, block: int = 40) -> dict:
    """Coverage statistics of the errors over their predicted sigmas ``zs (seeds, 9)``."""
    zs = np.asarray(zs)
    n = zs.shape[0]
    inside = np.abs(zs) <= 2
    frac = inside.mean(0)
    rms = np.sqrt(np.mean(np.square(zs), 0))
    out = {"within_2_sigma": dict(zip(NAMES, frac.round(3).tolist())),
           "all_params_ge_0.95": bool(np.all(frac >= 0.95)),
           "mean_over_params": round(float(frac.mean()), 4),
           "expected_for_exact_sigmas": 0.9545,
           # the RMS of a unit normal over n seeds has a standard error of about 1/sqrt(2n)
           "rms_error_over_sigma": dict(zip(NAMES, rms.round(2).tolist())),
           "rms_error_over_sigma_se": round(float(1 / np.sqrt(2 * n)), 3),
           "mean_error_over_sigma": dict(zip(NAMES, zs.mean(0).round(2).tolist()))}
    if n >= 2 * block:
        blocks = [np.all(inside[i:i + block].mean(0) >= 0.95) for i in range(0, n - block + 1,
                                                                               block)]
        one, nine = _chance_all_met(block)
        out[f"blocks_of_{block}_meeting_all_9"] = f"{sum(blocks)} of {len(blocks)}"
        out[f"chance_exact_sigmas_meet_one_param_in_{block}"] = round(one, 3)
        out[f"chance_exact_sigmas_meet_all_9_in_{block}_if_independent"] = round(nine, 3)
    return out


def seeds(out, n, n_rendered, supersample=2, renoise=0):
    if n:
        _seeds_synthetic(out, n, renoise)
    if n_rendered:
        _seeds_rendered(out, n_rendered, supersample)


def _error_over_sigma(cal, K, dist) -> np.ndarray:
    """Each parameter's error over its predicted sigma, ``(9,)``."""
    return (cal.values - vec(K, dist)) / cal.std


def _seeds_synthetic(out, n, renoise=0):
    zs = []
    for seed in range(n):
        bv = synthetic_views(np.random.default_rng(100 + seed), n_views=15, noise_px=0.3)
        c = calibrate(bv.object_points, bv.image_points, bv.image_size, reject=None)
        zs.append(_error_over_sigma(c, bv.K, bv.dist))
    out["seeds_synthetic"] = {"seeds": n, "views": 15, "noise_px": 0.3, **_coverage(zs)}
    if n > 40:
        out["seeds_synthetic"]["first_40_within_2_sigma"] = dict(zip(NAMES, np.mean(
            np.abs(np.asarray(zs[:40])) <= 2, 0).round(3).tolist()))
    print("seeds (synthetic corners):", out["seeds_synthetic"])
    for rep in range(renoise):
        # the same geometries, fresh noise: what part of a seed set's coverage is its draw
        zs = []
        for seed in range(n):
            bv = synthetic_views(np.random.default_rng(100 + seed), n_views=15, noise_px=0.0)
            rng = np.random.default_rng(5000 + 1000 * rep + seed)
            imgs = [i + rng.normal(scale=0.3, size=i.shape) for i in bv.image_points]
            c = calibrate(bv.object_points, imgs, bv.image_size, reject=None)
            zs.append(_error_over_sigma(c, bv.K, bv.dist))
        key = f"seeds_synthetic_renoised_{rep + 1}"
        out[key] = {"seeds": n, "views": 15, "noise_px": 0.3, **_coverage(zs)}
        print(f"seeds (synthetic corners, the same geometries, new noise {rep + 1}):", out[key])


def _seeds_rendered(out, n_rendered, supersample):
    K = np.array([[600.0, 0, 322], [0, 600.0, 236], [0, 0, 1]])
    dist = np.array([-0.2, 0.08, 0.0, 0.0, 0.0])
    zs, corner_err = [], []
    import tempfile

    for seed in range(n_rendered):
        camera = OpenCVCamera(K, dist, (640, 480))
        tv = synthetic_views(np.random.default_rng(200 + seed), n_views=12, camera=camera,
                             noise_px=0.0, max_tilt_deg=50)
        frames = [render_board(Board(9, 6, 0.025), camera, tv.rvecs[v], tv.tvecs[v],
                               supersample=supersample) for v in range(12)]
        rng = np.random.default_rng(seed)
        frames = [np.clip(f + rng.normal(scale=2.0, size=f.shape), 0, 255).astype(np.uint8)
                  for f in frames]  # sensor noise, 2 grey levels
        with tempfile.TemporaryDirectory() as d:
            for v, f in enumerate(frames):
                cv2.imwrite(f"{d}/b{v:02d}.png", f)
            views, size, _ = detect_views(d, "chessboard:9x6", 0.025)
        for view in views:  # the detector's corners against the true projections
            v = int(view.name[1:3])
            truth = cv2.projectPoints(view.object_points, tv.rvecs[v], tv.tvecs[v], K,
                                      dist)[0].reshape(-1, 2)
            corner_err.append(view.image_points - truth)
        c = calibrate([v.object_points for v in views], [v.image_points for v in views], size)
        zs.append(_error_over_sigma(c, K, dist))
    e = np.concatenate(corner_err)
    out["seeds_rendered"] = {"seeds": n_rendered, "views": 12, "image": "640x480",
                             "supersample": supersample,
                             "corner_error_rms_px": round(float(np.sqrt(np.mean(e * e))), 4),
                             **_coverage(zs)}
    print("seeds (rendered images):", out["seeds_rendered"])


def photos(out, folder):
    files = sorted(glob.glob(os.path.join(folder, "left*.jpg")))
    files = [f for f in files if cv2.imread(f, 0).shape == (480, 640)]  # OpenCV's samples
    views, size, looked = detect_views(files, "chessboard:9x6", 0.025)
    obj = [v.object_points for v in views]
    img = [v.image_points for v in views]
    c = calibrate(obj, img, size, reject=None, blunder=None, view_names=[v.name for v in views])
    c_default = calibrate(obj, img, size, view_names=[v.name for v in views])
    res = cv2.calibrateCameraExtended(obj, [p.reshape(-1, 1, 2) for p in img], size, None,
                                      None, criteria=CRIT)
    rms, K, std = res[0], res[1], res[5].ravel()[:9]
    rms_d = cv2.calibrateCamera([o.astype(np.float32) for o in obj],
                                [p.astype(np.float32).reshape(-1, 1, 2) for p in img], size,
                                None, None)
    out["photos"] = {
        "files": [v.name for v in views], "views_with_board": len(views), "looked": looked,
        "fx_rel_diff": float(c.values[0] / K[0, 0] - 1), "fy_rel_diff": float(
            c.values[1] / K[1, 1] - 1),
        "cx_diff_px": float(c.values[2] - K[0, 2]), "cy_diff_px": float(c.values[3] - K[1, 2]),
        "rms_ours_opencv": [c.rms, rms], "rms_rel_diff": float(c.rms / rms - 1),
        "opencv_default_criteria_fx_fy_cx_cy": vec(rms_d[1], rms_d[2])[:4].round(4).tolist(),
        "ours_fx_fy_cx_cy": c.values[:4].round(4).tolist(),
        "sigma_ratio_ours_over_opencv": dict(zip(NAMES, np.round(c.std / std, 6).tolist())),
        "ours_std": dict(zip(NAMES, c.std.tolist())),
        "with_default_rejection": {"rejected": [str(r) for r in c_default.rejected],
                                   "blunders": list(c_default.blunders),
                                   "fx_fy_cx_cy": c_default.values[:4].round(4).tolist(),
                                   "rms": c_default.rms},
    }
    print("photos:", out["photos"])


def record(out, path):
    commit = _machine.commit()
    lines = [f"\n## {dt.date.today().isoformat()}: code at {commit}\n",
             f"- machine: {out['machine']}"]
    for section, vals in out.items():
        if section == "machine":
            continue
        lines.append(f"- **{section}**")
        for k, v in vals.items():
            lines.append(f"  - {k}: {v}")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
    print(f"appended to {path}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mc", type=int, default=200)
    ap.add_argument("--seeds", type=int, default=40)
    ap.add_argument("--rendered", type=int, default=6)
    ap.add_argument("--supersample", type=int, default=2,
                    help="render the board images with s x s samples per pixel (area "
                         "integration, as a sensor; render_board's default); 1 = point "
                         "sampling")
    ap.add_argument("--renoise", type=int, default=0,
                    help="also solve the synthetic seeds' geometries this many times with "
                         "fresh noise")
    ap.add_argument("--photos", default="")
    ap.add_argument("--skip", default="", help="comma-separated sections to skip")
    ap.add_argument("--record", action="store_true")
    a = ap.parse_args()
    out = {"machine": _machine.machine()}
    skip = set(a.skip.split(","))
    if "speed" not in skip:
        speed(out)
    if "mc" not in skip:
        monte_carlo(out, a.mc)
    if "seeds" not in skip:
        seeds(out, a.seeds, a.rendered, a.supersample, a.renoise)
    if a.photos:
        photos(out, a.photos)
    if a.record:
        record(out, Path(__file__).parent / "results" / "calibration.md")


if __name__ == "__main__":
    main()
