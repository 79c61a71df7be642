"""Monte Carlo check of the systematic 6DOF uncertainty (issue 16, ``jaxresect.budget``).

A camera calibrated from 20 synthetic board views (``jaxresect.calibration``, 0.3 px) gives
the intrinsics and their covariance; targets on a floating structure (two layouts) have survey
sigmas ``sX = sY = sZ``.  One video's observations (the structure moving, 0.3 px noise) are
resected once with the nominal camera and targets, and the budget is predicted from that
solution.  Then the intrinsics and the target coordinates are redrawn ``--draws`` times from
their covariances, the *same* observations are resected again with each draw (``jr.resect``),
and the spread of each frame's 6DOF relative to the reference frame is compared with the
predicted systematic sigma: RMS over frames of the spread / RMS of the prediction, per DOF
(issue: 0.9-1.1), for the intrinsics alone, the targets alone and both.

    python experiments/budget_montecarlo.py [--draws 300] [--frames 24] [--record]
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
from jaxresect.budget import uncertainty_budget  # noqa: E402
from jaxresect.calibration import calibrate  # noqa: E402
from jaxresect.calibration.synthetic import DEFAULT_DIST, DEFAULT_K, synthetic_views  # noqa: E402
from jaxresect.motion import DOF_NAMES, relative_motion  # noqa: E402
from jaxresect.synthetic import sixdof_to_pose  # noqa: E402

LAYOUTS = {
    # name: (half sizes of the target box (m), distance camera -> structure (m))
    "wide 6x2x1.5 m at 12 m": ((3.0, 1.0, 0.75), 12.0),
    "compact 1.2x0.6x0.4 m at 6 m": ((0.6, 0.3, 0.2), 6.0),
}


def scene(layout, frames, rng):
    half, dist = LAYOUTS[layout]
    X = rng.uniform(-1, 1, (12, 3)) * np.array(half)
    # camera looks along +y at the structure from -y; structure x forward, z up
    R0 = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # object -> camera axes
    t0 = np.array([0.0, 0.0, dist])
    import cv2

    rvec0 = cv2.Rodrigues(R0)[0].ravel()
    tt = np.linspace(0, 2 * np.pi, frames)
    six = np.stack([0.2 * np.sin(tt), 0.1 * np.sin(2 * tt), 0.3 * np.sin(tt + 1),
                    np.deg2rad(3) * np.sin(tt + 0.5), np.deg2rad(2) * np.sin(1.5 * tt),
                    np.deg2rad(4) * np.sin(0.7 * tt)], -1)
    six[0] = 0.0
    rv, tv = sixdof_to_pose(six, rvec0, t0)
    return X, np.asarray(rv), np.asarray(tv)


def run(layout, draws, frames, seed=0):
    rng = np.random.default_rng(seed)
    views = synthetic_views(np.random.default_rng(42), n_views=20, noise_px=0.3)
    cal = calibrate(views.object_points, views.image_points, views.image_size)
    cam = cal.camera
    cov_theta = cal.covariance
    X, rv, tv = scene(layout, frames, rng)
    import cv2

    obs = np.stack([cv2.projectPoints(X, r, t, DEFAULT_K, DEFAULT_DIST)[0].reshape(-1, 2)
                    for r, t in zip(rv, tv)])
    obs = obs + rng.normal(scale=0.3, size=obs.shape)
    s_xyz = np.full((12, 3), 0.002)  # 2 mm survey sigma per axis
    res = jr.resect(cam, X, obs)
    assert np.all(np.asarray(res.status) == 0)
    t0 = time.perf_counter()
    b = uncertainty_budget(cam, X, obs, res, intrinsics_cov=(cal.names, cov_theta),
                           target_sigmas=s_xyz, reference=0)
    t_budget = time.perf_counter() - t0

    theta = np.r_[cal.values]
    L = np.linalg.cholesky(cov_theta + 1e-30 * np.eye(len(theta)))
    results = {}
    for part in ("intrinsics", "targets", "both"):
        vals = []
        for _ in range(draws):
            th = theta + L @ rng.normal(size=len(theta)) if part != "targets" else theta
            Xd = X + rng.normal(size=X.shape) * s_xyz if part != "intrinsics" else X
            cam_d = jr.Camera(th[0], th[1], th[2], th[3], th[4:], *cal.image_size)
            r = jr.resect(cam_d, Xd, obs)
            m = relative_motion(r.R, r.t, r.pose_covariance, r.status, 0)
            vals.append(np.asarray(m.values))
        vals = np.array(vals)  # (draws, F, 6)
        spread = vals.std(0, ddof=1)[1:]
        pred = {"intrinsics": b.sigma_intrinsics, "targets": b.sigma_targets,
                "both": b.sigma_systematic}[part][1:]
        ratio = np.sqrt(np.mean(spread ** 2, 0) / np.mean(pred ** 2, 0))
        results[part] = dict(zip(DOF_NAMES, ratio.round(3).tolist()))
        print(layout, part, results[part], flush=True)
    table = {d: {k: float(f"{v:.3g}") for k, v in row.items()} for d, row in b.table().items()}
    return {"ratios_spread_over_predicted": results, "budget_rms_over_frames": table,
            "budget_s": t_budget, "frames": frames, "draws": draws}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--draws", type=int, default=300)
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--record", action="store_true")
    a = ap.parse_args()
    out = {"machine": _machine.machine()}
    for layout in LAYOUTS:
        out[layout] = run(layout, a.draws, a.frames)
    print(out)
    if a.record:
        commit = _machine.commit()
        lines = [f"\n## {dt.date.today().isoformat()}: uncertainty budget Monte Carlo "
                 f"(experiments/budget_montecarlo.py), code at {commit}\n",
                 f"- machine: {out['machine']}",
                 "- 12 targets, sX = sY = sZ = 2 mm; intrinsics covariance from a 20-view "
                 "synthetic calibration (0.3 px); 0.3 px observation noise; reference frame 0"]
        for layout in LAYOUTS:
            r = out[layout]
            lines.append(f"- **{layout}** ({r['frames']} frames, {r['draws']} draws per part, "
                         f"budget computed in {r['budget_s']:.2f} s)")
            for part, ratios in r["ratios_spread_over_predicted"].items():
                lines.append(f"  - spread / predicted, {part}: {ratios}")
            lines.append("  - budget (RMS over frames; m and deg):")
            for dof, row in r["budget_rms_over_frames"].items():
                lines.append(f"    - {dof}: {row}")
        with open(Path(__file__).parent / "results" / "calibration.md", "a") as fh:
            fh.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
