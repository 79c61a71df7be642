"""Design studies (issue 7): the prediction checked by Monte Carlo, DLT against naive starts,
the layout study and the layout optimiser.  Writes experiments/results/design.md, one JSON per
study (experiments/results/design_<study>.json) and the figures design_*.png.

Studies (``--only`` picks some; design.md is rebuilt from every study's JSON that exists):

* ``mc`` — :func:`jaxresect.design.monte_carlo`: 10,000 noisy frames of the demo pontoon
  through the real :func:`jaxresect.resect` per design point; the empirical standard deviation
  of each 6DOF against the predicted one (the Cramér-Rao bound).  The standard error of a
  sample sigma from 10,000 trials is 0.71 %.
* ``dlt`` — the seeds' claim (Kim et al. 2014: DLT initial values make the least-squares
  adjustment effective), measured: the adjustment of ``jr.resect`` started from its DLT (or,
  for planar targets, homography) values, against naive starts — the truth rotated by 10, 30,
  60 and 90 degrees about a random axis with the projection centre moved by 10 % of the range,
  and the textbook "level" start (omega = phi = kappa = 0, the camera above the targets'
  centroid at the true range) — across noise and three layouts.  A frame *converges* when its
  status is 0 and its final cost is within 1e-6 (relative) of the lowest cost any start
  reached on it (the global minimum as far as anyone found it).
* ``layout`` — the predicted sigma of heave and roll (1 px noise; sigmas scale with it) of a
  floating unit seen by the demo camera (1280 x 720, f = 1400 px) from 5 to 30 m, against the
  number of targets, their spread and how far they leave a plane.  Random layouts (64 per
  point), median over them; only targets inside the image count.
* ``optimiser`` — :func:`jaxresect.design.optimise_layout` on the demo pontoon's faces over
  its expected motion (heave +-0.2 m, roll +-5 deg, pitch +-3 deg): a nearly collinear layout
  of six targets and the demo's own 14 targets, with the placement map and the before / after
  figures, and a Monte-Carlo check of the optimised layout.

Run:  python experiments/design_studies.py [--only mc,dlt,layout,optimiser] [--quick]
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
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxresect as jr

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _machine  # noqa: E402  (experiments/_machine.py)
import pnp_benchmark  # noqa: E402  (its frame generator: the standard PnP benchmark)
from jaxresect import design
from jaxresect.io.fs import atomic_write, atomic_write_text
from jaxresect.synthetic import default_scene

jr.configure()  # float64, one CPU device per core, the compilation cache

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
STUDIES = ("mc", "dlt", "layout", "optimiser")
DOFS = jr.DOF_NAMES


def machine() -> str:
    return _machine.machine()


def _save_fig(fig, name):
    path = RESULTS / name
    atomic_write(path, lambda p: fig.savefig(p, format="png", dpi=100))
    return name


def _figure(w, h, rows=1, cols=1):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def scene_poses(scene, distance):
    """The demo camera moved along its line of sight to the structure's centre until it is
    ``distance`` m from it, looking at the centre: ``(rvec, tvec)``."""
    R = cv2.Rodrigues(np.asarray(scene.rvec, float))[0]
    C = -R.T @ np.asarray(scene.tvec, float)
    centre = np.array([0.0, 0.0, 0.5])
    d = C - centre
    return jr.synthetic.look_at(centre + d / np.linalg.norm(d) * distance, centre)


# ================================================================== study: Monte Carlo
def study_mc(quick):
    sc = default_scene()
    cam, X = sc.camera, np.asarray(sc.targets)
    N = 2000 if quick else 10_000
    rv25, tv25 = scene_poses(sc, 25.0)
    points = [
        ("demo pontoon, 14 targets, 9 m, 0.5 px", X, sc.rvec, sc.tvec, 0.5, "fixed"),
        ("demo pontoon, 14 targets, 9 m, 2 px", X, sc.rvec, sc.tvec, 2.0, "fixed"),
        ("demo pontoon, 14 targets, 25 m, 1 px", X, rv25, tv25, 1.0, "fixed"),
        ("6 targets (0, 2, 4, 5, 8, 12), 9 m, 0.5 px", X[[0, 2, 4, 5, 8, 12]], sc.rvec, sc.tvec,
         0.5, "fixed"),
        ("14 targets, 9 m, 0.5 px, self-calibrating (f, x0, y0 free)", X, sc.rvec, sc.tvec,
         0.5, "free"),
    ]
    rows = []
    for k, (label, pts, rv, tv, s, interior) in enumerate(points):
        t0 = time.perf_counter()
        mc = design.monte_carlo(cam, pts, rv, tv, s, N, seed=10 + k,
                                estimation=design.Estimation(interior=interior))
        dt = time.perf_counter() - t0
        r = {"label": label, "n_trials": mc.n_trials, "n_valid": mc.n_valid,
             "sigma_px": s, "interior": interior, "seconds": dt,
             "predicted": np.asarray(mc.predicted).tolist(),
             "empirical": np.asarray(mc.empirical).tolist(),
             "reported": np.asarray(mc.reported).tolist(),
             "ratio": mc.ratio.tolist(), "standard_error": mc.standard_error}
        rows.append(r)
        print(f"mc: {label}: {mc.n_valid}/{mc.n_trials} valid, ratio "
              + " ".join(f"{v:.3f}" for v in mc.ratio) + f" ({dt:.1f} s)", flush=True)
    return {"rows": rows}


def md_mc(res):
    out = ["## Monte-Carlo validation of the predicted precision", "",
           f"{res['rows'][0]['n_trials']} noisy frames per design point (exact projections + "
           "Gaussian pixel noise) through `jr.resect` (default options), the empirical standard "
           "deviation of each 6DOF (relative to the true pose) against "
           "`design.predict` (the Cramér-Rao bound).  Ratio = empirical / predicted; the "
           "standard error of a ratio is given per row.", "",
           "| design point | valid | s.e. | " + " | ".join(DOFS) + " | max abs(ratio - 1) |",
           "|---" * (len(DOFS) + 4) + "|"]
    worst = 0.0
    for r in res["rows"]:
        dev = max(abs(v - 1) for v in r["ratio"])
        worst = max(worst, dev)
        out.append(f"| {r['label']} | {r['n_valid']}/{r['n_trials']} | "
                   f"{100 * r['standard_error']:.2f} % | "
                   + " | ".join(f"{v:.3f}" for v in r["ratio"]) + f" | {100 * dev:.1f} % |")
    out += ["", "Predicted sigmas (mm for surge, sway, heave; degrees for roll, pitch, yaw):", "",
            "| design point | " + " | ".join(DOFS) + " |", "|---" * (len(DOFS) + 1) + "|"]
    for r in res["rows"]:
        out.append(f"| {r['label']} | " + " | ".join(
            f"{v * 1e3:.3g}" if i < 3 else f"{v:.3g}" for i, v in enumerate(r["predicted"]))
            + " |")
    verdict = "within" if worst < 0.05 else "NOT within"
    out += ["", f"**Largest deviation over all design points and degrees of freedom: "
            f"{100 * worst:.1f} % — {verdict} the 5 % required.**", ""]
    return out


# ================================================================== study: DLT vs naive
ANGLES = (10.0, 30.0, 60.0, 90.0)
NOISES = (0.5, 1.0, 2.0, 5.0)
DLT_LAYOUTS = ("pontoon", "centred", "planar")


def dlt_frames(rng, layout, F, sc):
    """``(X (F, n, 3) or (n, 3), R (F, 3, 3), t (F, 3), camera)``."""
    if layout == "pontoon":
        # the demo pontoon seen from 5 to 30 m, azimuth +-30 deg, elevation 5 to 35 deg
        X = np.asarray(sc.targets)
        R = np.empty((F, 3, 3))
        t = np.empty((F, 3))
        centre = np.array([0.0, 0.0, 0.7])
        for k in range(F):
            d = rng.uniform(5, 30)
            az = np.radians(rng.uniform(60, 120))
            el = np.radians(rng.uniform(5, 35))
            eye = centre + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az),
                                         np.sin(el)])
            rv, tv = jr.synthetic.look_at(eye, centre + rng.normal(0, 0.3, 3))
            R[k], t[k] = cv2.Rodrigues(rv)[0], tv
        return X, R, t, sc.camera
    # the standard PnP benchmark's frames (its camera, 10 points)
    X, R, t = pnp_benchmark.make_frames(rng, layout, 10, F)
    cam = jr.Camera.from_opencv(pnp_benchmark.K, None, (640, 480))
    return X, R, t, cam


def naive_starts(rng, start, X, R, t):
    F = R.shape[0]
    Xf = np.broadcast_to(X, (F,) + X.shape[-2:])
    C = -np.einsum("fji,fj->fi", R, t)
    centroid = Xf.mean(1)
    rng_d = np.linalg.norm(C - centroid, axis=1)
    if start == "level":
        R0 = np.broadcast_to(np.diag([1.0, -1.0, -1.0]), (F, 3, 3)).copy()
        C0 = centroid + np.c_[np.zeros((F, 2)), rng_d]
    else:
        ang = np.radians(float(start))
        ax = rng.normal(size=(F, 3))
        ax /= np.linalg.norm(ax, axis=1, keepdims=True)
        R0 = np.stack([cv2.Rodrigues(a * ang)[0] @ r for a, r in zip(ax, R)])
        u = rng.normal(size=(F, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        C0 = C + 0.1 * rng_d[:, None] * u
    t0 = -np.einsum("fij,fj->fi", R0, C0)
    rv0 = np.stack([cv2.Rodrigues(r)[0].ravel() for r in R0])
    return rv0, t0


@jax.jit
def _project_batch(cam, X, rv, t):
    return jax.vmap(cam.project)(X, rv, t)


def _solve(cam, X, uv, init=None, retry=True):
    opts = jr.AdjustmentOptions(retry=retry)
    t0 = time.perf_counter()
    sol = jr.resect(cam, X, uv, init=init, options=opts)
    jax.block_until_ready(sol.R)
    dt = time.perf_counter() - t0
    st = np.asarray(sol.status)
    c = np.where(st == 0, np.asarray(sol.rms_px) ** 2 * np.asarray(sol.n_points), np.inf)
    return dict(status=st, cost=c, iterations=np.asarray(sol.iterations), seconds=dt,
                R=np.asarray(sol.R))


def study_dlt(quick):
    sc = default_scene()
    F = 200 if quick else 1000
    starts = ("DLT", "DLT+retry") + tuple(f"{a:g}" for a in ANGLES) + ("level",)
    rows = []
    for li, layout in enumerate(DLT_LAYOUTS):
        for si, s in enumerate(NOISES):
            rng = np.random.default_rng(100 * li + si)
            X, R, t, cam = dlt_frames(rng, layout, F, sc)
            Xf = np.broadcast_to(X, (F,) + X.shape[-2:])
            rv = np.stack([cv2.Rodrigues(r)[0].ravel() for r in R])
            uv = np.asarray(_project_batch(cam, jnp.asarray(Xf), jnp.asarray(rv),
                                           jnp.asarray(t)))
            uv = uv + rng.normal(0, s, uv.shape)
            res = {"DLT": _solve(cam, X, uv, retry=False), "DLT+retry": _solve(cam, X, uv)}
            for start in starts[2:]:
                init = naive_starts(rng, start if start == "level" else float(start), X, R, t)
                res[start] = _solve(cam, X, uv, init=init)
            best = np.min(np.stack([r["cost"] for r in res.values()]), 0)
            row = {"layout": layout, "sigma": s, "frames": F}
            for name, r in res.items():
                conv = (r["status"] == 0) & (r["cost"] <= best * (1 + 1e-6) + 1e-12)
                it = r["iterations"][conv]
                row[name] = dict(converged=float(conv.mean()), status_ok=float(
                    (r["status"] == 0).mean()), it_mean=float(it.mean()) if it.size else None,
                    it_median=float(np.median(it)) if it.size else None,
                    it_p95=float(np.percentile(it, 95)) if it.size else None,
                    seconds=r["seconds"])
            rows.append(row)
            print(f"dlt: {layout:8s} {s:g} px: " + ", ".join(
                f"{k} {100 * v['converged']:.1f}%/{v['it_mean'] or 0:.1f}it"
                for k, v in row.items() if isinstance(v, dict)), flush=True)
    return {"rows": rows, "starts": list(starts)}


def md_dlt(res):
    starts = res["starts"]
    label = {"DLT": "DLT", "DLT+retry": "DLT + retry"}
    label.update({f"{a:g}": f"truth {a:g} deg off" for a in ANGLES})
    label["level"] = "level start"
    out = ["## DLT initial values against naive starts (the seeds' claim)", "",
           "Convergence rate (status 0 and the lowest cost any start found, 1e-6 relative) and "
           "mean Levenberg-Marquardt iterations of the converged frames (`jr.resect`, "
           "`max_steps` 100, tolerance 3e-3 px).  *DLT*: the DLT (non-planar) or homography "
           "(planar) start alone (`AdjustmentOptions(retry=False)`); *DLT + retry*: the default "
           "(ambiguous or failed frames re-solved from OpenCV's starts).  *truth X deg off*: "
           "the true rotation turned by X degrees about a random axis and the projection "
           "centre moved by 10 % of the range; *level start*: omega = phi = kappa = 0 (camera "
           "looking down -Z), above the targets' centroid at the true range.  Layouts: "
           "*pontoon*: the demo's 14 targets, demo camera (distortion), 5-30 m, azimuth "
           "60-120 deg, elevation 5-35 deg; *centred* / *planar*: the PnP benchmark's "
           "10-point layouts (640 x 480, f = 800 px).", "",
           "| layout | noise (px) | " + " | ".join(label[s] for s in starts) + " |",
           "|---" * (len(starts) + 2) + "|"]
    for r in res["rows"]:
        cells = []
        for s in starts:
            v = r[s]
            it = "-" if v["it_mean"] is None else f"{v['it_mean']:.1f}"
            cells.append(f"{100 * v['converged']:.1f} % / {it}")
        out.append(f"| {r['layout']} | {r['sigma']:g} | " + " | ".join(cells) + " |")
    out.append("")
    return out


def fig_dlt(res):
    starts = res["starts"]
    fig, axes = _figure(13, 3.8, 1, len(DLT_LAYOUTS))
    for j, layout in enumerate(DLT_LAYOUTS):
        ax = axes[0, j]
        sel = [r for r in res["rows"] if r["layout"] == layout]
        xs = [r["sigma"] for r in sel]
        for s in starts:
            lab = s if s.startswith("DLT") or s == "level" else f"truth {s} deg off"
            ax.plot(xs, [100 * r[s]["converged"] for r in sel], marker="o",
                    lw=2.2 if s.startswith("DLT") else 1.2, label=lab)
        from matplotlib.ticker import NullFormatter

        ax.set_xscale("log")
        ax.set_xticks(NOISES, [f"{v:g}" for v in NOISES])
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("noise (px)")
        ax.set_ylabel("converged to the global minimum (%)")
        ax.set_title(layout, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    return _save_fig(fig, "design_dlt_convergence.png")


# ================================================================== study: layouts
DISTANCES = (5.0, 10.0, 20.0, 30.0)
N_TARGETS = (4, 6, 8, 12, 16, 24)
SPREADS = (0.5, 1.0, 2.0, 4.0, 8.0)
DEPTHS = (0.0, 0.05, 0.1, 0.25, 0.5, 1.0, 2.0)
DRAWS = 64


def _camera_pose(distance):
    """The demo camera, ``distance`` m from the unit's centre, 30 deg oblique, 15 deg up."""
    az, el = np.radians(90.0 - 30.0), np.radians(15.0)
    centre = np.array([0.0, 0.0, 0.5])
    eye = centre + distance * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az),
                                        np.sin(el)])
    rv, tv = jr.synthetic.look_at(eye, centre)
    return cv2.Rodrigues(rv)[0], tv


def _batch_sigmas(cam, X, R, t, interior):
    """Median over layouts ``X (B, n, 3)`` of the sigmas of heave (m) and roll (deg) with the
    visible targets (weights), and the median number visible."""
    s, ok, nv = (np.asarray(a) for a in _layout_sigmas(cam, jnp.asarray(X), R, t,
                                                         interior == "free"))
    s = np.where(ok[:, None], s, np.inf)
    return np.median(s, 0), float(np.median(nv))


@eqx.filter_jit
def _layout_sigmas(cam, X, R, t, free):
    def one(Xb):
        vis = design.visibility(cam, Xb, R[None], t[None], margin_px=0.0)[0]
        p = design.predict(cam, Xb, R, t, 1.0, visible=vis.astype(float),
                           estimation=design.Estimation(interior="free" if free else "fixed"))
        return p.sigmas[0], p.regular[0], jnp.sum(vis)

    return jax.lax.map(one, X)


def study_layout(quick):
    sc = default_scene()
    cam = sc.camera
    draws = 16 if quick else DRAWS
    rng = np.random.default_rng(7)
    out = {"n": [], "spread": [], "depth": []}
    centre = np.array([0.0, 0.0, 0.5])

    def visible_only(sample, n, B, R, t):
        """``B`` layouts of ``n`` targets drawn by ``sample(m) -> (m, 3)``, keeping only
        draws inside the image (rejection sampling); short layouts are topped up with
        invisible draws (they then count as fewer targets)."""
        cand = sample(B * n * 8)
        vis = np.asarray(design.visibility(cam, cand, R[None], t[None]))[0]
        good, bad = cand[vis], cand[~vis]
        need = B * n
        pool = np.concatenate([good[:need], bad[:max(0, need - len(good))]])
        return pool.reshape(B, n, 3)

    def box(size):
        return lambda m: centre + rng.uniform(-0.5, 0.5, (m, 3)) * np.asarray(size)

    def side(h):
        return lambda m: np.stack([rng.uniform(-2.5, 2.5, m), 2.0 + rng.uniform(-h / 2, h / 2, m),
                                   rng.uniform(-0.25, 1.25, m)], -1)

    for d in DISTANCES:
        R, t = (jnp.asarray(a) for a in _camera_pose(d))
        for n in N_TARGETS:                     # seen targets in a 5 x 4 x 1.5 m unit
            Xs = visible_only(box((5.0, 4.0, 1.5)), n, draws, R, t)
            s, nv = _batch_sigmas(cam, Xs, R, t, "fixed")
            out["n"].append(dict(distance=d, n=n, heave=s[2], roll=s[3], n_visible=nv))
        for w in SPREADS:                       # 8 targets, spread w x w x w/3
            Xs = box((w, w, w / 3))(draws * 8).reshape(draws, 8, 3)
            s, nv = _batch_sigmas(cam, Xs, R, t, "fixed")
            out["spread"].append(dict(distance=d, spread=w, heave=s[2], roll=s[3],
                                      n_visible=nv))
        for h in DEPTHS:                        # 8 seen targets on the unit's side facing the
            # camera (the 5 x 1.5 m x-z plane at y = 2), +-h/2 out of it
            Xs = visible_only(side(h), 8, draws, R, t)
            for interior in ("fixed", "free"):
                s, nv = _batch_sigmas(cam, Xs, R, t, interior)
                out["depth"].append(dict(distance=d, depth=h, interior=interior, heave=s[2],
                                         roll=s[3], n_visible=nv))
        print(f"layout: {d:g} m done", flush=True)
    return {k: [{kk: float(vv) if not isinstance(vv, str) else vv for kk, vv in r.items()}
                for r in v] for k, v in out.items()}


def fig_layout(res):
    fig, axes = _figure(14, 7.2, 2, 3)
    for j, (key, xlab, log) in enumerate((("n", "number of targets", False),
                                          ("spread", "layout extent w (m)", True),
                                          ("depth", "out-of-plane spread h (m)", False))):
        for i, (dof, unit, scale) in enumerate((("heave", "mm", 1e3), ("roll", "deg", 1.0))):
            ax = axes[i, j]
            for c, d in enumerate(DISTANCES):
                for interior, ls in (("fixed", "-"), ("free", "--")):
                    sel = [r for r in res[key] if r["distance"] == d and
                           r.get("interior", "fixed") == interior]
                    if not sel:
                        continue
                    ax.plot([r[key] for r in sel], [r[dof] * scale for r in sel], ls=ls,
                            marker="o", ms=3, color=f"C{c}", label=f"{d:g} m" + (
                                f", {interior} interior" if key == "depth" else ""))
            ax.set_yscale("log")
            if log:
                from matplotlib.ticker import NullFormatter

                ax.set_xscale("log")
                ax.set_xticks(SPREADS, [f"{v:g}" for v in SPREADS])
                ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_xlabel(xlab)
            ax.set_ylabel(f"sigma {dof} ({unit}) at 1 px")
            ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=7)
    axes[0, 2].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    return _save_fig(fig, "design_layout_study.png")


def md_layout(res):
    out = ["## Layout study: a floating unit at 5-30 m", "",
           "Predicted sigma of heave (mm) and roll (deg) at **1 px** noise (they scale "
           "linearly with the noise), median over 64 random layouts per cell; demo camera "
           "(1280 x 720, f = 1400 px, distortion), 30 deg oblique, 15 deg above the "
           "horizon, looking at the unit's centre.  For the number of targets and the "
           "non-coplanarity, targets are drawn where the camera sees them; for the spread, "
           "anywhere in the box, and only those inside the image count (median number in "
           "brackets where fewer than placed).  Interior orientation "
           "known unless said.", ""]

    def table(key, title, values, fmtv, extra=None):
        out.extend([f"**{title}**", "", f"| {key} | " + " | ".join(
            f"{d:g} m" for d in DISTANCES) + " |", "|---" * (len(DISTANCES) + 1) + "|"])
        for v in values:
            cells = []
            for d in DISTANCES:
                r = [r for r in res[key] if r["distance"] == d and r[key] == v and
                     (extra is None or r.get("interior") == extra)][0]
                vis = ""
                placed = r["n"] if key == "n" else 8
                if r["n_visible"] < placed:
                    vis = f" ({r['n_visible']:g})"
                cells.append(f"{r['heave'] * 1e3:.3g} / {r['roll']:.3g}{vis}")
            out.append(f"| {fmtv(v)} | " + " | ".join(cells) + " |")
        out.append("")

    table("n", "Number of targets (random in the 5 x 4 x 1.5 m unit): sigma heave (mm) / "
          "roll (deg)", N_TARGETS, str)
    table("spread", "Spread (8 targets in a w x w x w/3 box): sigma heave (mm) / roll (deg)",
          SPREADS, lambda v: f"{v:g} m")
    for interior in ("fixed", "free"):
        table("depth", f"Non-coplanarity (8 targets on the 5 x 1.5 m side facing the camera, "
              f"+-h/2 out of its plane), interior {interior}: sigma heave (mm) / roll (deg)",
              DEPTHS, lambda v: f"h = {v:g} m", extra=interior)
    return out


# ================================================================== study: optimiser
def study_optimiser(quick):
    from jaxresect.design.figures import plot_layouts, plot_placement_map

    sc = default_scene()
    cam = sc.camera
    R0 = jr.rotations.so3_exp(jnp.asarray(sc.rvec))
    t0 = jnp.asarray(sc.tvec)
    offsets = design.motion_poses({"heave": 0.2, "roll": 5.0, "pitch": 3.0})
    R, t = design.pose_from_sixdof(offsets, R0, t0)
    regions = design.regions_from_scene(sc)
    opts = design.LayoutOptions(min_spacing=0.3, edge_margin=0.05, margin_px=20,
                                steps=100 if quick else 300, grid=10)
    rng = np.random.default_rng(1)
    x = np.linspace(-2.0, 2.0, 6)
    collinear = np.c_[x, np.full(6, 2.0), 0.2 + 0.01 * x + rng.normal(0, 0.003, 6)]
    cases = {"nearly collinear, 6 targets": collinear,
             "demo layout, 14 targets": np.asarray(sc.targets)}
    rows, figs = [], []
    for k, (label, X) in enumerate(cases.items()):
        t_start = time.perf_counter()
        lay = design.optimise_layout(cam, regions, R, t, 1.0, targets=design.Targets(X),
                                     options=opts)
        dt = time.perf_counter() - t_start
        P = np.asarray(lay.points)
        s_before = np.asarray(design.predict(cam, X, R, t, 1.0).sigmas).max(0)
        s_after = np.asarray(design.predict(cam, P, R, t, 1.0).sigmas).max(0)
        rows.append(dict(label=label, n=len(X), before=lay.before, start=lay.initial,
                         after=lay.after, improvement=lay.improvement,
                         feasible=bool(lay.feasible), seconds=dt,
                         sigmas_before=s_before.tolist(), sigmas_after=s_after.tolist()))
        print(f"optimiser: {label}: {lay.before:.4g} -> {lay.after:.4g} "
              f"({lay.improvement:.3g}x, {dt:.1f} s)", flush=True)
        tag = "collinear" if k == 0 else "demo"
        figs.append(_save_fig(plot_layouts(cam, R0, t0, X, P, s_before, s_after, regions),
                              f"design_layout_{tag}.png"))
        if k == 0:
            pmap = design.placement_map(cam, regions, R, t, 1.0, targets=design.Targets(P),
                                        options=opts)
            figs.append(_save_fig(plot_placement_map(cam, R0, t0, pmap, P, regions),
                                  "design_placement_map.png"))
            N = 2000 if quick else 10_000
            mc = design.monte_carlo(cam, P, sc.rvec, sc.tvec, 1.0, N, seed=5)
            rows[-1]["monte_carlo_ratio"] = mc.ratio.tolist()
            rows[-1]["monte_carlo_trials"] = mc.n_valid
    return {"rows": rows, "figures": figs}


def md_optimiser(res):
    out = ["## Layout optimisation", "",
           "`design.optimise_layout` on the demo pontoon's six faces (min spacing 0.3 m, "
           "5 cm from the edges, 20 px inside the image, faces seen within 75 deg of their "
           "normal) over 7 expected poses (rest, heave +-0.2 m, roll +-5 deg, pitch +-3 deg); "
           "criterion: the worst sigma of heave (mm) and roll (mrad) over the poses, at 1 px.",
           "", "| layout | targets | before | after exchange | after descent | improvement | "
           "constraints met | time (s) |", "|---|---|---|---|---|---|---|---|"]
    for r in res["rows"]:
        out.append(f"| {r['label']} | {r['n']} | {r['before']:.4g} | {r['start']:.4g} | "
                   f"{r['after']:.4g} | {r['improvement']:.3g}x | {r['feasible']} | "
                   f"{r['seconds']:.1f} |")
    for r in res["rows"]:
        if "monte_carlo_ratio" in r:
            out += ["", f"Monte-Carlo check of the optimised '{r['label']}' layout "
                    f"({r['monte_carlo_trials']} frames, rest pose): empirical / predicted "
                    "sigma " + ", ".join(f"{d} {v:.3f}" for d, v in
                                         zip(DOFS, r["monte_carlo_ratio"])) + "."]
    out += [""] + [f"![{f}]({f})" for f in res["figures"]] + [""]
    return out


# ================================================================== PnP benchmark summary
def md_pnp():
    """A summary of experiments/results/pnp_benchmark.json (written by pnp_benchmark.py)."""
    p = RESULTS / "pnp_benchmark.json"
    if not p.exists():
        return ["## PnP benchmark: not run yet", ""]
    doc = json.loads(p.read_text())
    rows, m = doc["rows"], doc["meta"]
    tot = sum(r["frames"] for r in rows)
    exc = sum(r["global"]["exceed_1e-06"] for r in rows)
    bad = sum(r["global"]["status_fail"] for r in rows)
    out = ["## PnP benchmark (summary)", "",
           f"*{m['date'][:10]}, {m['machine']}, {m['elapsed_s']:.0f} s; full tables in "
           "[pnp_benchmark.md](pnp_benchmark.md), figures pnp_benchmark_{centred,uncentred,"
           "planar}.png.*", "",
           f"Global sense: over {tot} frames (3 layouts x 7 point counts x 5 noise levels x "
           f"{m['frames']}), jaxresect's final cost exceeds the best valid refined OpenCV "
           f"answer in {exc} frames and reports a failure in {bad} (OpenCV answers with "
           "targets behind the camera, the z < 0 mirror twin, are excluded from the "
           "comparison).", "",
           "jaxresect against the Cramér-Rao bound: ratio of jaxresect's mean (median) "
           "rotation error to the bound's, per layout, over all point counts and noise "
           "levels:", "", "| layout | mean ratio: min - max | median ratio: min - max | "
           "configurations where the mean ratio > 1.05 |", "|---|---|---|---|"]
    for layout in ("centred", "uncentred", "planar"):
        sel = [r for r in rows if r["layout"] == layout]
        mr = [r["jaxresect"]["rot_mean"] / r["CRB"]["rot_mean"] for r in sel]
        md = [r["jaxresect"]["rot_median"] / r["CRB"]["rot_median"] for r in sel]
        over = [f"n={r['n']} {r['sigma']:g} px ({v:.2f})" for r, v in zip(sel, mr) if v > 1.05]
        out.append(f"| {layout} | {min(mr):.3f} - {max(mr):.3f} | {min(md):.3f} - "
                   f"{max(md):.3f} | {', '.join(over) or 'none'} |")
    out += ["", "Where the mean exceeds the bound (planar targets, few points, high noise) "
            "the median stays within 6 % of it: the mean is pulled up by a tail of large "
            "errors, frames where the planar two-fold ambiguity makes the lowest-cost pose a "
            "poor one.  jaxresect reaches the lowest cost on those frames too (the global-sense "
            "count); a method can only be nearer the truth there by stopping at a higher-cost "
            "pose, and the bound, a local first-order statement, does not describe them.", ""]
    return out


# ================================================================== findings
def md_findings():
    """The headline numbers of every study whose JSON exists (computed, not typed)."""
    docs = {}
    for study in STUDIES:
        p = RESULTS / f"design_{study}.json"
        if p.exists():
            docs[study] = json.loads(p.read_text())["result"]
    out = ["## Findings", ""]
    if "mc" in docs:
        rows = docs["mc"]["rows"]
        worst = max(abs(v - 1) for r in rows for v in r["ratio"])
        out.append(f"* **Prediction vs Monte Carlo**: over {len(rows)} design points of "
                   f"{rows[0]['n_trials']} frames each through `jr.resect`, the empirical "
                   f"sigma of every 6DOF is within {100 * worst:.1f} % of the predicted one "
                   f"(required: 5 %; standard error of one ratio "
                   f"{100 * rows[0]['standard_error']:.2f} %).")
    if "dlt" in docs:
        rows = docs["dlt"]["rows"]

        def rng_of(start, key="converged"):
            v = [r[start][key] for r in rows if r[start][key] is not None]
            return min(v), max(v)

        d0, d1 = rng_of("DLT")
        r0, _ = rng_of("DLT+retry")
        i0, i1 = rng_of("DLT", "it_mean")
        out.append(
            f"* **DLT vs naive starts** (the seeds' claim holds): DLT starts reach the global "
            f"minimum in {100 * d0:.1f}-{100 * d1:.1f} % of frames alone and "
            f"at least {100 * r0:.1f} % with the retry pass, in {i0:.1f}-{i1:.1f} mean "
            f"iterations.  A start 10 deg off does as well; 30 deg off costs a few iterations "
            f"and up to {100 * (1 - rng_of('30')[0]):.1f} % of the frames; 60 deg off "
            f"converges in {100 * rng_of('60')[0]:.0f}-"
            f"{100 * rng_of('60')[1]:.0f} %, 90 deg off in {100 * rng_of('90')[0]:.0f}-"
            f"{100 * rng_of('90')[1]:.0f} %, and the textbook level start in "
            f"{100 * rng_of('level')[0]:.0f}-{100 * rng_of('level')[1]:.0f} % with "
            f"{rng_of('level', 'it_mean')[0]:.0f}-{rng_of('level', 'it_mean')[1]:.0f} "
            f"iterations.")
    if "layout" in docs:
        L = docs["layout"]

        def get(key, **kw):
            return [r for r in L[key] if all(r.get(k) == v for k, v in kw.items())][0]

        a, b = get("n", distance=5.0, n=8.0), get("n", distance=30.0, n=8.0)
        n4, n24 = get("n", distance=30.0, n=4.0), get("n", distance=30.0, n=24.0)
        s1, s4 = get("spread", distance=30.0, spread=1.0), get("spread", distance=30.0,
                                                                spread=4.0)
        h0, h2 = (get("depth", distance=10.0, depth=h, interior="fixed") for h in (0.0, 2.0))
        f0 = get("depth", distance=10.0, depth=0.0, interior="free")
        out.append(
            f"* **Layouts at 5-30 m** (1 px): with 8 targets, sigma heave grows from "
            f"{a['heave'] * 1e3:.1f} mm at 5 m to {b['heave'] * 1e3:.0f} mm at 30 m "
            f"(about distance^{np.log(b['heave'] / a['heave']) / np.log(6):.1f}) and roll from "
            f"{a['roll']:.3f} to {b['roll']:.2f} deg (distance^"
            f"{np.log(b['roll'] / a['roll']) / np.log(6):.1f}).  More targets help a little "
            f"faster than 1/sqrt(n) at first (at 30 m, 4 -> 24 targets: heave "
            f"{n4['heave'] * 1e3:.0f} -> {n24['heave'] * 1e3:.0f} mm).  Spread helps most: "
            f"sigma falls as 1/extent (at 30 m, a 1 m -> 4 m layout: heave "
            f"{s1['heave'] * 1e3:.0f} -> {s4['heave'] * 1e3:.0f} mm) until targets leave the "
            f"image.  With a known interior, relief out of the plane helps only once it is "
            f"large (10 m: heave {h0['heave'] * 1e3:.0f} mm planar, "
            f"{h2['heave'] * 1e3:.0f} mm with 2 m of relief, no gain below 0.25 m), "
            f"but a self-calibrating resection (f, x0, y0 free) on such a small, distant "
            f"field is hopeless ({f0['heave'] * 1e3:.0f} mm at 10 m): calibrate the camera "
            f"beforehand.")
    if "optimiser" in docs:
        r0, r1 = docs["optimiser"]["rows"][:2]
        out.append(
            f"* **Optimiser**: the nearly collinear 6-target layout improves "
            f"{r0['improvement']:.0f}x (worst of heave / roll {r0['before']:.0f} -> "
            f"{r0['after']:.2f} mm|mrad at 1 px), constraints met; the demo's own 14 targets "
            f"improve {r1['improvement']:.2f}x.")
    out.append("")
    return out


# ================================================================== main
def build_md(meta):
    parts = ["# Design studies (issue 7)", "",
             "Regenerate with `python experiments/design_studies.py` (this file, the "
             "`design_*.json` and the `design_*.png`) and `python experiments/pnp_benchmark.py` "
             "(the PnP benchmark, [pnp_benchmark.md](pnp_benchmark.md)).", ""]
    parts += md_findings()
    for study in STUDIES:
        p = RESULTS / f"design_{study}.json"
        if not p.exists():
            parts += [f"## {study}: not run yet", ""]
            continue
        doc = json.loads(p.read_text())
        m = doc["meta"]
        body = {"mc": md_mc, "dlt": md_dlt, "layout": md_layout,
                "optimiser": md_optimiser}[study](doc["result"])
        body.insert(1, f"\n*{m['date'][:10]}, {m['machine']}, {m['elapsed_s']:.0f} s"
                       f"{', --quick' if m.get('quick') else ''}.*")
        if study == "dlt":
            body += ["![DLT vs naive starts](design_dlt_convergence.png)", ""]
        if study == "layout":
            body += ["![layout study](design_layout_study.png)", ""]
        parts += body
    parts += md_pnp()
    atomic_write_text(RESULTS / "design.md", "\n".join(parts) + "\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", default=",".join(STUDIES),
                    help=f"comma-separated studies among {', '.join(STUDIES)}")
    ap.add_argument("--quick", action="store_true", help="fewer frames / steps / draws")
    args = ap.parse_args(argv)
    todo = [s.strip() for s in args.only.split(",") if s.strip()]
    bad = [s for s in todo if s not in STUDIES]
    if bad:
        ap.error(f"unknown study {bad[0]!r}")
    mach = machine()
    print(f"machine: {mach}", flush=True)
    for study in todo:
        t0 = time.time()
        result = {"mc": study_mc, "dlt": study_dlt, "layout": study_layout,
                  "optimiser": study_optimiser}[study](args.quick)
        if study == "dlt":
            fig_dlt(result)
        if study == "layout":
            fig_layout(result)
        meta = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                "machine": mach, "elapsed_s": time.time() - t0, "quick": args.quick,
                "command": " ".join([Path(sys.argv[0]).name] + (argv or sys.argv[1:]))}
        atomic_write_text(RESULTS / f"design_{study}.json",
                          json.dumps({"meta": meta, "result": result}, indent=1) + "\n")
        print(f"{study}: {meta['elapsed_s']:.0f} s", flush=True)
    for study, fig in (("dlt", fig_dlt), ("layout", fig_layout)):
        p = RESULTS / f"design_{study}.json"
        if study not in todo and p.exists():     # figures follow the recorded numbers
            fig(json.loads(p.read_text())["result"])
    build_md(None)
    print((RESULTS / "design.md").read_text())


if __name__ == "__main__":
    main()
