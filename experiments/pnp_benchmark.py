"""The standard PnP benchmark (issue 3's protocol) with the Cramér-Rao bound, and issue 3's
"global sense" criterion, measured (issue 7, study 1).

Protocol: 640x480 camera, f = 800 px, principal point (320, 240), no distortion.  Points:

* ``centred``: camera-frame points uniform in [-2, 2] x [-2, 2] x [4, 8] m;
* ``uncentred``: uniform in [1, 2] x [1, 2] x [4, 8] m;
* ``planar``: object points uniform in [-2, 2]^2 on the plane Z = 0, a uniform random rotation
  (Rodrigues vector ~ N(0, I)) and t = (U(-0.5, 0.5), U(-0.5, 0.5), U(4, 12)) m, as in the
  planar experiments of the PnP literature (the OPnP / RPnP toolboxes).

For the non-planar cases the object frame is a random rotation and translation of the camera
frame.  Gaussian noise of 1 to 5 px on both coordinates; 6 to 50 points; ``--frames`` frames per
configuration (default 1000).  Points are not clipped to the image (the literature's convention).

Methods: ``jr.resect`` (defaults, told the noise: ``sigma_px=sigma``, against which its
per-frame chi-square fit check flags POOR_FIT), OpenCV ``SOLVEPNP_ITERATIVE``, ``SQPNP``,
``EPNP`` and, for planar targets, ``IPPE`` — each refined by ``solvePnPRefineLM`` — PoseLib's
``estimate_absolute_pose`` (LO-RANSAC with P3P, threshold 5 sigma, then least-squares
refinement: loss ``TRIVIAL``), and the Cramér-Rao bound: 64 draws per frame from
``N(0, design.predict(...).pose_covariance)`` at the true pose, i.e. the errors of an efficient
estimator.

Errors: rotation error = angle of ``R_est R_true^T`` (deg); translation error
``|t_est - t_true| / |t_true|`` (%).

Global sense (issue 3): the fraction of frames where jaxresect's final reprojection cost
(``sum |uv - project(X, pose)|^2``, px^2, by ``cv2.projectPoints`` for every method) exceeds the
best of OpenCV's four refined methods by more than a relative ``1e-6`` (also shown: ``1e-3``,
and frames where jaxresect reported a non-zero status, which count as failures: their cost is
taken as infinite).  An OpenCV answer that puts a point behind the camera is not a candidate.
Failing frames (up to five per configuration; the file is removed when there are none) are
saved to ``experiments/results/pnp_global_failures.npz`` as ``f{i}_X``, ``f{i}_uv``, ...
(one set of keys per failure).

Rotation and translation errors of jaxresect are over every frame, including those it flagged
with a non-zero status (their pose is whatever the adjustment ended at); the count of flagged
frames is in the global-sense table.

Run:  python experiments/pnp_benchmark.py [--frames 1000] [--quick]
      python experiments/pnp_benchmark.py --from-json     (tables and figures only)
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import cv2
import jax
import jax.numpy as jnp
import numpy as np

import jaxresect as jr

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _machine  # noqa: E402  (experiments/_machine.py)
from jaxresect import design

jr.configure()  # float64, one CPU device per core, the compilation cache

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
K = np.array([[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]])
CAM = jr.Camera.from_opencv(K, None, (640, 480))
LAYOUTS = ("centred", "uncentred", "planar")
NS = (6, 8, 10, 15, 20, 30, 50)
NOISES = (1.0, 2.0, 3.0, 4.0, 5.0)
CV_METHODS = {"ITERATIVE": cv2.SOLVEPNP_ITERATIVE, "SQPNP": cv2.SOLVEPNP_SQPNP,
              "EPNP": cv2.SOLVEPNP_EPNP, "IPPE": cv2.SOLVEPNP_IPPE}
METHODS = ("jaxresect", "ITERATIVE", "SQPNP", "EPNP", "IPPE", "PoseLib", "CRB")
REL_TOL = (1e-6, 1e-3)
TAG = ""
"""``"_traced"`` with ``--traced``: jr.resect under ``jax.jit`` (issue 13: the traced path must be
as right as the eager one); the results then go to ``pnp_benchmark_traced.*``."""


@jax.jit
def _resect_traced(X, uv, sigma):
    return jr.resect(CAM, X, uv, sigma_px=sigma)


def machine() -> str:
    return _machine.machine("poselib")


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def make_frames(rng, layout: str, n: int, F: int):
    """``X (F, n, 3)`` object points, ``R (F, 3, 3)``, ``t (F, 3)`` true poses."""
    X = np.empty((F, n, 3))
    R = np.empty((F, 3, 3))
    t = np.empty((F, 3))
    for k in range(F):
        if layout == "planar":
            X[k] = np.c_[rng.uniform(-2, 2, (n, 2)), np.zeros(n)]
            R[k] = cv2.Rodrigues(rng.normal(size=3))[0]
            t[k] = [rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(4, 12)]
        else:
            lo, hi = ((-2, -2, 4), (2, 2, 8)) if layout == "centred" else ((1, 1, 4), (2, 2, 8))
            Xc = rng.uniform(lo, hi, (n, 3))
            R[k] = random_rotation(rng)
            t[k] = rng.normal(size=3)
            X[k] = (Xc - t[k]) @ R[k]          # R X + t = Xc
    return X, R, t


def project(X, rvec, tvec):
    return cv2.projectPoints(X, rvec, tvec, K, None)[0][:, 0]


def cost(X, uv, rvec, tvec):
    return float(np.sum((project(X, rvec, tvec) - uv) ** 2))


def errors(R_est, t_est, R, t):
    """Rotation error (deg) and translation error (%), per frame."""
    A = np.einsum("fij,fkj->fik", R_est, R)
    c = np.clip((np.trace(A, axis1=1, axis2=2) - 1) / 2, -1, 1)
    return np.degrees(np.arccos(c)), 100 * np.linalg.norm(t_est - t, axis=1) / \
        np.linalg.norm(t, axis=1)


def run_opencv(X, uv, planar):
    """Every refined OpenCV method on every frame: poses, costs and time per frame."""
    F = X.shape[0]
    out = {}
    for name, flag in CV_METHODS.items():
        if name == "IPPE" and not planar:
            continue
        R_e = np.full((F, 3, 3), np.nan)
        t_e = np.full((F, 3), np.nan)
        c_e = np.full(F, np.inf)
        t0 = time.perf_counter()
        for k in range(F):
            try:
                ok, r, tv = cv2.solvePnP(X[k], uv[k], K, None, flags=flag)
            except cv2.error:
                ok = False
            if not ok or not np.all(np.isfinite(r)) or not np.all(np.isfinite(tv)):
                continue
            r, tv = cv2.solvePnPRefineLM(X[k], uv[k], K, None, r, tv)
            R_e[k] = cv2.Rodrigues(r)[0]
            t_e[k] = tv.ravel()
            # a pose with targets behind the camera is no answer (cheirality), however low
            # its cost
            if np.all(X[k] @ R_e[k][2] + t_e[k][2] > 0):
                c_e[k] = cost(X[k], uv[k], r, tv)
        out[name] = dict(R=R_e, t=t_e, cost=c_e, us=1e6 * (time.perf_counter() - t0) / F)
    return out


def run_poselib(X, uv, sigma):
    import poselib

    cam = {"model": "PINHOLE", "width": 640, "height": 480, "params": [800.0, 800.0, 320.0,
                                                                         240.0]}
    F = X.shape[0]
    R_e = np.full((F, 3, 3), np.nan)
    t_e = np.full((F, 3), np.nan)
    t0 = time.perf_counter()
    for k in range(F):
        pose, _ = poselib.estimate_absolute_pose(uv[k], X[k], cam,
                                                 {"max_reproj_error": 5.0 * sigma},
                                                 {"loss_type": "TRIVIAL"})
        R_e[k] = pose.R
        t_e[k] = pose.t
    return dict(R=R_e, t=t_e, us=1e6 * (time.perf_counter() - t0) / F)


@jax.jit
def _crb_cov(X, R, t, sigma):
    return jax.vmap(lambda x, r, tt: design.predict(CAM, x, r, tt, sigma).pose_covariance[0])(
        X, R, t)


def crb_errors(rng, X, R, t, sigma, draws=64):
    C = np.asarray(_crb_cov(jnp.asarray(X), jnp.asarray(R), jnp.asarray(t), sigma))
    L = np.linalg.cholesky(C + 1e-30 * np.eye(6))
    e = np.einsum("fij,fdj->fdi", L, rng.normal(size=(len(X), draws, 6)))
    rot = np.degrees(np.linalg.norm(e[..., :3], axis=-1))
    tr = 100 * np.linalg.norm(e[..., 3:], axis=-1) / np.linalg.norm(t, axis=1)[:, None]
    return rot.ravel(), tr.ravel()


def run_config(layout, n, sigma, F, seed, failures):
    rng = np.random.default_rng(seed)
    X, R, t = make_frames(rng, layout, n, F)
    rv = np.stack([cv2.Rodrigues(r)[0].ravel() for r in R])
    uv = np.stack([project(X[k], rv[k], t[k]) for k in range(F)])
    uv = uv + rng.normal(0.0, sigma, uv.shape)
    planar = layout == "planar"
    res = {}
    t0 = time.perf_counter()
    # jr.resect is told the protocol's pixel noise: its per-frame chi-square check (status
    # POOR_FIT) tests the fit against it (default 2 px, below this protocol's 3-5 px)
    sol = _resect_traced(X, uv, sigma) if TAG else jr.resect(CAM, X, uv, sigma_px=sigma)
    jax.block_until_ready(sol.R)
    t_jax = time.perf_counter() - t0
    Rj, tj = np.asarray(sol.R), np.asarray(sol.t)
    st = np.asarray(sol.status)
    rvj = np.asarray(sol.to_opencv()[0])
    cj = np.array([cost(X[k], uv[k], rvj[k], tj[k]) if st[k] == 0 else np.inf
                   for k in range(F)])
    res["jaxresect"] = dict(R=Rj, t=tj, cost=cj, us=1e6 * t_jax / F,
                            iterations=np.asarray(sol.iterations))
    res.update(run_opencv(X, uv, planar))
    res["PoseLib"] = run_poselib(X, uv, sigma)
    out = {"layout": layout, "n": n, "sigma": sigma, "frames": F, "seed": seed}
    for name, r in res.items():
        rot, tr = errors(r["R"], r["t"], R, t)
        bad = ~np.isfinite(rot)
        out[name] = dict(rot_mean=float(np.nanmean(rot)), rot_median=float(np.nanmedian(rot)),
                         tr_mean=float(np.nanmean(tr)), tr_median=float(np.nanmedian(tr)),
                         failed=int(bad.sum()), us_per_frame=float(r["us"]))
    # issue 13: jaxresect's mean rotation error against the best OpenCV method's (the refined
    # one with the lowest mean), and the frames that make the difference: where the two differ
    # by more than 1 deg, is jaxresect's cost the lower (a lower minimum farther from the
    # truth: the maximum-likelihood choice) or the higher (a miss)?
    rot_j = errors(Rj, tj, R, t)[0]
    means = {m: float(np.nanmean(errors(res[m]["R"], res[m]["t"], R, t)[0]))
             for m in CV_METHODS if m in res}
    bm = min(means, key=means.get)
    rot_b = errors(res[bm]["R"], res[bm]["t"], R, t)[0]
    differ = np.abs(rot_j - rot_b) > 1.0
    lower = cj <= res[bm]["cost"] * (1 + 1e-6)
    out["vs_best_rotation"] = dict(
        method=bm, ratio=float(np.nanmean(rot_j) / means[bm]), frames_differ=int(differ.sum()),
        jax_worse_and_lower_cost=int(np.sum(differ & (rot_j > rot_b) & lower)),
        jax_worse_and_higher_cost=int(np.sum(differ & (rot_j > rot_b) & ~lower)))
    rot, tr = crb_errors(rng, X, R, t, sigma)
    out["CRB"] = dict(rot_mean=float(rot.mean()), rot_median=float(np.median(rot)),
                      tr_mean=float(tr.mean()), tr_median=float(np.median(tr)))
    # global sense: jaxresect's cost against the best refined OpenCV method
    cv_costs = np.stack([res[m]["cost"] for m in CV_METHODS if m in res])
    best = cv_costs.min(0)
    which = np.array([m for m in CV_METHODS if m in res])[cv_costs.argmin(0)]
    excess = (cj - best) / np.maximum(best, 1e-12)
    g = {"status_fail": int((st != 0).sum())}
    for tol in REL_TOL:
        g[f"exceed_{tol:g}"] = int(np.sum(excess > tol))
    g["better_1e-6"] = int(np.sum(excess < -1e-6))
    g["max_excess"] = float(np.max(np.where(np.isfinite(excess), excess, np.nan), initial=0.0)) \
        if np.any(np.isfinite(excess)) else float("nan")
    out["global"] = g
    idx = np.flatnonzero(excess > REL_TOL[0])
    for k in idx[:5]:
        failures.append(dict(layout=layout, n=n, sigma=sigma, frame=int(k), X=X[k], uv=uv[k],
                             R_true=R[k], t_true=t[k], R_jax=Rj[k], t_jax=tj[k],
                             status=int(st[k]), cost_jax=float(cj[k]), cost_cv=float(best[k]),
                             best_cv=str(which[k]), R_cv=res[str(which[k])]["R"][k],
                             t_cv=res[str(which[k])]["t"][k],
                             iterations=int(res["jaxresect"]["iterations"][k]),
                             planar_init=bool(np.asarray(sol.planar)[k])))
    return out


def fmt(x, nd=3):
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{nd}g}"


def error_tables(rows, layout, axis, fixed):
    """Markdown tables of mean / median errors vs ``axis`` ('sigma' or 'n')."""
    sel = [r for r in rows if r["layout"] == layout and
           (r["n"] == fixed if axis == "sigma" else r["sigma"] == fixed)]
    sel.sort(key=lambda r: r[axis])
    methods = [m for m in METHODS if any(m in r for r in sel)]
    lines = []
    for metric, label in (("rot", "rotation error (deg)"), ("tr", "translation error (%)")):
        head = "noise (px)" if axis == "sigma" else "points"
        where = f"n = {fixed}" if axis == "sigma" else f"noise {fixed:g} px"
        lines.append(f"\n{label}, mean / median, {layout}, {where}\n")
        lines.append(f"| {head} | " + " | ".join(methods) + " |")
        lines.append("|---" * (len(methods) + 1) + "|")
        for r in sel:
            cells = [f"{fmt(r[m][metric + '_mean'])} / {fmt(r[m][metric + '_median'])}"
                     if m in r else "-" for m in methods]
            lines.append(f"| {r[axis]:g} | " + " | ".join(cells) + " |")
    return lines


def global_table(rows):
    lines = ["| layout | points | noise (px) | frames | cost > best OpenCV (1e-6 rel) | "
             "(1e-3 rel) | status != 0 | jaxresect better (1e-6) | max rel. excess |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (LAYOUTS.index(r["layout"]), r["n"], r["sigma"])):
        g, F = r["global"], r["frames"]
        lines.append(f"| {r['layout']} | {r['n']} | {r['sigma']:g} | {F} | "
                     f"{100 * g['exceed_1e-06'] / F:.2f} % ({g['exceed_1e-06']}) | "
                     f"{100 * g['exceed_0.001'] / F:.2f} % ({g['exceed_0.001']}) | "
                     f"{g['status_fail']} | {100 * g['better_1e-6'] / F:.1f} % | "
                     f"{fmt(g['max_excess'], 2)} |")
    return lines


def rotation_table(rows, limit=1.02):
    """Issue 13's accuracy criterion: configurations whose mean rotation error exceeds the best
    OpenCV method's by more than ``limit``, with the frames that make the difference."""
    over = [r for r in rows if "vs_best_rotation" in r and r["vs_best_rotation"]["ratio"] > limit]
    n_all = sum(1 for r in rows if "vs_best_rotation" in r)
    lines = [f"Mean rotation error within {100 * (limit - 1):.0f} % of the best refined OpenCV "
             f"method's (the one with the lowest mean) in {n_all - len(over)} of {n_all} "
             "configurations.  Those above, with the frames where the two differ by more than "
             "1 deg and jaxresect's error is the larger: at a cost no higher than that "
             "method's (jaxresect at the lower minimum, the truth nearer the other: with few "
             "points and much noise, or a plane's two-fold ambiguity, the maximum-likelihood "
             "pose is sometimes the wrong one) or at a higher cost (a miss; the global-sense "
             "table above counts those against every OpenCV method).", "",
             "| layout | points | noise (px) | jaxresect / best | best method | frames worse, "
             "jaxresect cost lower | frames worse, jaxresect cost higher |",
             "|---|---|---|---|---|---|---|"]
    for r in sorted(over, key=lambda r: (LAYOUTS.index(r["layout"]), r["n"], r["sigma"])):
        v = r["vs_best_rotation"]
        lines.append(f"| {r['layout']} | {r['n']} | {r['sigma']:g} | {v['ratio']:.3f} | "
                     f"{v['method']} | {v['jax_worse_and_lower_cost']} | "
                     f"{v['jax_worse_and_higher_cost']} |")
    return lines


def figures(rows, path_prefix):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles = {"jaxresect": dict(color="#1f4e79", lw=2.2, marker="o"),
              "ITERATIVE": dict(color="#c55a11", marker="s", ms=4),
              "SQPNP": dict(color="#70ad47", marker="^", ms=4),
              "EPNP": dict(color="#7f7f7f", marker="v", ms=4),
              "IPPE": dict(color="#ffc000", marker="D", ms=4),
              "PoseLib": dict(color="#7030a0", marker="x", ms=5),
              "CRB": dict(color="k", ls="--", lw=1.4)}
    paths = []
    for layout in LAYOUTS:
        fig, axes = plt.subplots(2, 2, figsize=(10, 7.5))
        for col, (axis, fixed) in enumerate((("sigma", 10), ("n", 2.0))):
            sel = sorted([r for r in rows if r["layout"] == layout and
                          (r["n"] == fixed if axis == "sigma" else r["sigma"] == fixed)],
                         key=lambda r: r[axis])
            if not sel:
                continue
            xs = [r[axis] for r in sel]
            for row, metric in enumerate(("rot", "tr")):
                ax = axes[row, col]
                for m in METHODS:
                    if all(m in r for r in sel):
                        ax.plot(xs, [r[m][metric + "_mean"] for r in sel], label=m,
                                **styles[m])
                ax.set_yscale("log")
                ax.set_xlabel("noise (px)" if axis == "sigma" else "points")
                ax.set_ylabel("mean rotation error (deg)" if metric == "rot"
                              else "mean translation error (%)")
                ax.set_title(f"{layout}, " + (f"n = {fixed}" if axis == "sigma"
                                              else f"noise {fixed:g} px"), fontsize=10)
                ax.grid(alpha=0.3, which="both")
        axes[0, 0].legend(fontsize=8)
        fig.tight_layout()
        p = Path(f"{path_prefix}_{layout}.png")
        from jaxresect.io.fs import atomic_write

        atomic_write(p, lambda tmp: fig.savefig(tmp, dpi=100))
        plt.close(fig)
        paths.append(p)
    return paths


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--quick", action="store_true", help="a few configurations, 200 frames")
    ap.add_argument("--json", default=None)
    ap.add_argument("--traced", action="store_true",
                    help="jr.resect under jax.jit (results in pnp_benchmark_traced.*)")
    ap.add_argument("--from-json", action="store_true",
                    help="only rebuild the tables and figures from --json")
    args = ap.parse_args(argv)
    global TAG
    TAG = "_traced" if args.traced else ""
    if args.json is None:
        args.json = str(RESULTS / f"pnp_benchmark{TAG}.json")
    if args.from_json:
        doc = json.loads(Path(args.json).read_text())
        render(doc["rows"], doc["meta"])
        return
    F = 200 if args.quick else args.frames
    ns = (6, 10, 50) if args.quick else NS
    noises = (1.0, 2.0, 5.0) if args.quick else NOISES
    print(f"machine: {machine()}", flush=True)
    rows, failures = [], []
    t_start = time.time()
    for li, layout in enumerate(LAYOUTS):
        for ni, n in enumerate(ns):
            for si, sigma in enumerate(noises):
                seed = 1000 * li + 100 * ni + si
                t0 = time.time()
                r = run_config(layout, n, sigma, F, seed, failures)
                rows.append(r)
                g = r["global"]
                print(f"{layout:9s} n={n:2d} sigma={sigma:g}: jax rot "
                      f"{r['jaxresect']['rot_mean']:.4f} crb {r['CRB']['rot_mean']:.4f} deg, "
                      f"exceed {g['exceed_1e-06']}/{g['exceed_0.001']} status "
                      f"{g['status_fail']} "
                      f"({time.time() - t0:.1f} s)", flush=True)
    meta = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "machine": machine(), "frames": F, "elapsed_s": time.time() - t_start,
            "commit": _machine.commit(),
            "command": " ".join([Path(sys.argv[0]).name] + (argv or sys.argv[1:]))}
    from jaxresect.io.fs import atomic_write, atomic_write_text

    atomic_write_text(args.json, json.dumps({"meta": meta, "rows": rows}, indent=1) + "\n")
    if failures:
        # one set of keys per failure: f{i}_X, f{i}_uv, ... (point counts differ)
        arrays = {f"f{i}_{k}": np.asarray(v) for i, f in enumerate(failures)
                  for k, v in f.items()}
        atomic_write(RESULTS / f"pnp_global_failures{TAG}.npz", lambda p: np.savez(p, **arrays))
    else:
        (RESULTS / f"pnp_global_failures{TAG}.npz").unlink(missing_ok=True)   # none: no stale file
    render(rows, meta)


def render(rows, meta):
    """Figures and pnp_benchmark.md from the rows (also ``--from-json``)."""
    from jaxresect.io.fs import atomic_write_text

    figures(rows, RESULTS / f"pnp_benchmark{TAG}")
    F = meta["frames"]
    md = [f"Generated by `python experiments/pnp_benchmark.py` on {meta['date'][:10]}"
          f"{', code at ' + meta['commit'] if meta.get('commit') else ''}; "
          f"{F} frames per configuration; machine: {meta['machine']}; "
          f"{meta['elapsed_s']:.0f} s.", ""]
    tot = sum(r["frames"] for r in rows)
    exc = sum(r["global"]["exceed_1e-06"] for r in rows)
    bad = sum(r["global"]["status_fail"] for r in rows)
    better = sum(r["global"]["better_1e-6"] for r in rows)
    md += ["### Global sense (issue 3): jaxresect's final cost vs the best refined OpenCV "
           "method", "",
           "Per frame, jaxresect's final reprojection cost against the lowest of OpenCV's "
           "refined methods (ITERATIVE, SQPNP, EPNP, and IPPE for planar targets, each "
           "followed by `solvePnPRefineLM`).  **OpenCV solutions that put any target behind "
           "the camera (z < 0: the mirror twin that a pinhole cost cannot tell from the "
           "real pose, cheirality) are excluded from that best**: such a pose is no answer "
           "however low its cost.  A jaxresect frame with a non-zero status counts as a "
           "failure (infinite cost).  The error tables below, by contrast, show every "
           "method's output as it comes (mirror twins and local minima included).", "",
           f"Over all {tot} frames: jaxresect's cost exceeds the best valid OpenCV cost "
           f"(1e-6 relative) in {exc} frames, reports a non-zero status in {bad}, and is "
           f"lower than every valid OpenCV answer in {better}.", ""] + global_table(rows)
    md += ["", "### Rotation error against the best OpenCV method (issue 13)", ""] + \
        rotation_table(rows)
    for layout in LAYOUTS:
        md += error_tables(rows, layout, "sigma", 10)
        md += error_tables(rows, layout, "n", 2.0)
    t_us = {m: np.mean([r[m]["us_per_frame"] for r in rows if m in r and
                        "us_per_frame" in r[m]]) for m in METHODS if m != "CRB"}
    md += ["", "Mean time per frame over all configurations (us; jaxresect includes its "
           "compilations and the retry pass): " + ", ".join(f"{m} {v:.0f}"
                                                          for m, v in t_us.items())]
    atomic_write_text(RESULTS / f"pnp_benchmark{TAG}.md", "\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
