"""Several cameras (issue 43): the joint solve and the rig's calibration, measured.

1. **Real photographs**: OpenCV's stereo samples (tests/data/chessboard, left/right 9x6):
   ``calibrate_rig`` against ``cv2.stereoCalibrate`` (``CALIB_USE_INTRINSIC_GUESS`` from
   ``cv2.calibrateCamera``) on the same corners: rotation (deg), ``T`` (relative), time.
2. **A simulated two-camera basin scene** (the demo pontoon, cameras 60, 75 and 90 deg apart,
   0.3 px noise, OpenCV's projections): per DOF the mean sigma of the joint solve against
   each single camera's, and the error against the truth.
3. **Sigma honesty by Monte Carlo**: 400 frames of one pose, each with its own noise
   (0.5 px): the spread of the joint pose about the truth over its predicted sigma, per DOF
   of the pose's tangent (rad, m; should be 0.9-1.1).
4. **The rig from the video**: ``jr.estimate_rig`` on 12 simulated records against the
   simulator's rig, each extrinsic's error over its own sigma.
5. **Placement**: ``jr.design.place_camera`` for heave and roll from 75 deg, the prediction
   confirmed by Monte Carlo through the joint solve at the start and at the placement.
6. **Speed**: F frames x N cameras (2 cameras x 600 frames; the hard case 4 cameras x 2,000
   frames), the joint solve's cold first call (a fresh process, its single-camera starts
   included) and its warm time, against N single-camera solves of the same frames in the same
   process (aim: at most 1.5x per camera-frame).

    python experiments/bench_rig.py [--record]
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import sys
import time
from pathlib import Path

import cv2
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import _machine  # noqa: E402
import jaxresect as jr  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
DOFS = ("surge", "sway", "heave", "roll", "pitch", "yaw")


def _timed(fn, *a, **k):
    t0 = time.perf_counter()
    out = fn(*a, **k)
    return out, time.perf_counter() - t0


def speed(lines, cameras: int, frames: int):
    from jaxresect.synthetic.rig_scene import rig_scene

    angles = tuple(np.linspace(60.0, 180.0, cameras - 1)) if cameras > 2 else (75.0,)
    sc = rig_scene(frames, angles=angles, seed=5)
    res, cold = _timed(jr.resect_rig, sc.rig, sc.targets, sc.image_points)
    np.asarray(res.t)
    warm = min(_timed(lambda: np.asarray(jr.resect_rig(sc.rig, sc.targets,
                                                       sc.image_points).t))[1]
               for _ in range(7))

    def singles():
        for c, x in zip(sc.rig.cameras, sc.image_points):
            np.asarray(jr.resect(c, sc.targets, x).t)
    single = min(_timed(singles)[1] for _ in range(7))
    ok = int(np.sum(np.asarray(res.status) == 0))
    lines.append(f"| {cameras} x {frames} | {cold:.2f} | {warm:.3f} | {single:.3f} | "
                 f"{warm / single:.2f} | {ok}/{frames} |")


def precision(lines):
    from jaxresect.synthetic.rig_scene import rig_scene

    for angle in (60.0, 75.0, 90.0):
        sc = rig_scene(300, angles=(angle,), seed=11)
        joint = jr.resect_rig(sc.rig, sc.targets, sc.image_points, sigma_px=0.3)
        sj = np.asarray(joint.motion().sigmas).mean(0)
        singles = [np.asarray(jr.resect(c, sc.targets, x, sigma_px=0.3).motion().sigmas)
                   .mean(0) for c, x in zip(sc.rig.cameras, sc.image_points)]
        best = min(singles, key=lambda s: s[:3].max())
        for name, s in (("joint", sj), ("camera 0", singles[0]), ("camera 1", singles[1])):
            cells = " | ".join(f"{v * (1e3 if k < 3 else 1):.4g}" for k, v in enumerate(s))
            lines.append(f"| {angle:.0f} | {name} | {cells} |")
        lines.append(f"| {angle:.0f} | better single / joint, worst translation "
                     f"{best[:3].max() / sj[:3].max():.2f}x, worst rotation "
                     f"{best[3:].max() / sj[3:].max():.2f}x | | | | | | |")


def honesty(lines):
    from jaxresect.rotations import so3_log
    from jaxresect.synthetic.motion import RegularWaves
    from jaxresect.synthetic.rig_scene import rig_scene

    sc = rig_scene(400, noise_px=0.5, seed=7, motion=RegularWaves(amplitude=(0.0,) * 6))
    res = jr.resect_rig(sc.rig, sc.targets, sc.image_points, sigma_px=0.5)
    R, t = np.asarray(res.R), np.asarray(res.t)
    er = np.asarray(so3_log(jnp.asarray(np.einsum("fij,fkj->fik", sc.R, R))))
    err = np.concatenate([er, sc.t - t], -1)
    sig = np.sqrt(np.diagonal(np.asarray(res.pose_covariance), axis1=1, axis2=2)).mean(0)
    ratio = err.std(0) / sig
    names = ("rot x", "rot y", "rot z", "t x", "t y", "t z")
    lines.append("| " + " | ".join(names) + " |")
    lines.append("|" + "---|" * 6)
    lines.append("| " + " | ".join(f"{r:.3f}" for r in ratio) + " |")


board_lines: list[str] = []


def stereo(lines):
    from jaxresect.calibration import CalibrationOptions, calibrate_rig
    from jaxresect.calibration.views import detect_views

    d = ROOT / "tests" / "data" / "chessboard"
    left, size, _ = detect_views(str(d / "left*.jpg"), "chessboard:9x6", 0.025)
    right, _, _ = detect_views(str(d / "right*.jpg"), "chessboard:9x6", 0.025)
    obj = [v.object_points.astype(np.float32) for v in left]
    i0 = [v.image_points.astype(np.float32) for v in left]
    i1 = [v.image_points.astype(np.float32) for v in right]

    def opencv():
        _, K0, d0, rv0, tv0 = cv2.calibrateCamera(obj, i0, size, None, None)
        _, K1, d1, rv1, tv1 = cv2.calibrateCamera(obj, i1, size, None, None)
        singles.update(c0=(rv0, tv0), c1=(rv1, tv1))
        crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 300, 1e-12)
        return cv2.stereoCalibrate(obj, i0, i1, K0, d0, K1, d1, size,
                                   flags=cv2.CALIB_USE_INTRINSIC_GUESS, criteria=crit)
    singles = {}
    (rms, *_, R, T, _, _), t_cv = _timed(opencv)
    for label, opts in (("no rejection", CalibrationOptions(reject=None, blunder=None)),
                        ("defaults", CalibrationOptions())):
        args = ([[v.object_points for v in left], [v.object_points for v in right]],
                [[v.image_points for v in left], [v.image_points for v in right]],
                [size, size])
        cal, cold = _timed(calibrate_rig, *args, options=opts)
        _, warm = _timed(calibrate_rig, *args, options=opts)
        Ro, To = np.asarray(cal.rig.R[1]), np.asarray(cal.rig.T[1])
        ang = np.degrees(np.arccos(np.clip((np.trace(Ro @ R.T) - 1) / 2, -1, 1)))
        rel = np.linalg.norm(To - T.ravel()) / np.linalg.norm(T)
        lines.append(f"| {label} | {ang:.2e} | {rel:.2e} | {cal.rms:.4f} / {rms:.4f} | "
                     f"{float(np.degrees(np.max(cal.rig.rvec_std[1]))):.3f} | "
                     f"{float(np.max(cal.rig.T_std[1])) * 1e3:.3f} | {cold:.2f} | {warm:.2f} | "
                     f"{t_cv:.2f} |")
    # each view's board pose from the joint adjustment against the single-camera poses
    # (cv2.calibrateCamera's per view; camera 1's brought into camera 0's frame by OpenCV's R, T)
    from jaxresect.rotations import so3_log

    def apart(Ra, ta, Rb, tb):
        return (np.degrees(np.linalg.norm(np.asarray(so3_log(jnp.asarray(Ra @ Rb.T))))),
                1e3 * np.linalg.norm(ta - tb))

    d0, d1, sig = [], [], []
    for v in range(len(obj)):
        Rj = cv2.Rodrigues(cal.board_rvecs[v])[0]
        tj = cal.board_tvecs[v]
        R0 = cv2.Rodrigues(singles["c0"][0][v])[0]
        R1 = cv2.Rodrigues(singles["c1"][0][v])[0]
        t0, t1 = singles["c0"][1][v].ravel(), singles["c1"][1][v].ravel()
        d0.append(apart(Rj, tj, R0, t0))
        d1.append(apart(Rj, tj, R.T @ R1, R.T @ (t1 - T.ravel())))
        sig.append((np.degrees(np.linalg.norm(cal.board_rvec_std[v])),
                    1e3 * np.linalg.norm(cal.board_tvec_std[v])))
    d0, d1, sig = np.array(d0), np.array(d1), np.array(sig)
    board_lines.extend([
        f"Each of the {len(obj)} views' board pose from the joint adjustment (camera 0's frame) "
        "against the single-camera poses (cv2.calibrateCamera per camera; camera 1's brought "
        "into camera 0's frame by cv2.stereoCalibrate's R, T): median / worst over the views, "
        "beside the joint pose's own sigma (median):", "",
        "| against | rotation (deg) | translation (mm) |", "|---|---|---|",
        f"| camera 0 alone | {np.median(d0[:, 0]):.4f} / {d0[:, 0].max():.4f} | "
        f"{np.median(d0[:, 1]):.3f} / {d0[:, 1].max():.3f} |",
        f"| camera 1 alone | {np.median(d1[:, 0]):.4f} / {d1[:, 0].max():.4f} | "
        f"{np.median(d1[:, 1]):.3f} / {d1[:, 1].max():.3f} |",
        f"| joint sigma | {np.median(sig[:, 0]):.4f} | {np.median(sig[:, 1]):.3f} |"])


def video_rig(lines, seeds: int = 12):
    """The rig from the video on ``seeds`` simulated 300-frame records: each extrinsic's error
    over its own sigma (the spread of that ratio should be about 1), and the time."""
    from jaxresect.rotations import so3_log
    from jaxresect.synthetic.rig_scene import rig_scene

    z, times = [], []
    for seed in range(seeds):
        sc = rig_scene(300, angles=(75.0,), seed=100 + seed)
        est, t = _timed(jr.estimate_rig, sc.rig.cameras, sc.targets, sc.image_points)
        times.append(t)
        Rt, Re = np.asarray(sc.rig.R[1]), np.asarray(est.rig.R[1])
        er = np.asarray(so3_log(jnp.asarray(Rt @ Re.T)))
        eT = np.asarray(est.rig.T[1]) - np.asarray(sc.rig.T[1])
        z.append(np.r_[er / np.asarray(est.rig.rvec_std[1]), eT / np.asarray(est.rig.T_std[1])])
    z = np.asarray(z)
    lines.append("| | rot x | rot y | rot z | T x | T y | T z |")
    lines.append("|---|---|---|---|---|---|---|")
    lines.append("| RMS of error / sigma | " + " | ".join(f"{v:.2f}" for v in
                                                       np.sqrt(np.mean(z ** 2, 0))) + " |")
    lines.append("| largest abs | " + " | ".join(f"{v:.2f}" for v in np.abs(z).max(0)) + " |")
    lines.append("")
    lines.append(f"Time: first {times[0]:.1f} s (compiles), later median "
                 f"{float(np.median(times[1:])):.2f} s per 300-frame record (100 frames used).")


def placement(lines):
    """Where to put the second camera for heave and roll (jr.design.place_camera from 75 deg),
    confirmed by Monte Carlo: 300 noisy frames of the rest pose through the joint solve, at
    the start and at the placement found, the spread against the prediction."""
    from jaxresect.design import place_camera, predict_rig
    from jaxresect.synthetic import default_scene
    from jaxresect.synthetic.motion import RegularWaves
    from jaxresect.synthetic.rig_scene import rig_scene

    normals = np.asarray(default_scene().normals)
    still = RegularWaves(amplitude=(0.0,) * 6)
    sc0 = rig_scene(1, angles=(75.0,), motion=still)
    pl, took = _timed(place_camera, sc0.rig, 1, sc0.targets, sc0.R, sc0.t, 0.3,
                      centre=(0.2, 0.2, 0.6), normals=normals)
    lines.append(f"place_camera: {pl.azimuth_deg:+.1f} deg from the start (camera 1 at "
                 f"{75.0 + pl.azimuth_deg:.1f} deg from camera 0), {took:.1f} s.")
    lines.append("")
    lines.append("| camera 1 at | predicted heave (mm) | Monte Carlo heave | predicted roll (deg) "
                 "| Monte Carlo roll |")
    lines.append("|---|---|---|---|---|")
    for angle in (75.0, 75.0 + pl.azimuth_deg):
        sc = rig_scene(300, angles=(angle,), noise_px=0.3, seed=9, motion=still)
        truth = (cv2.Rodrigues(sc.R[0])[0].ravel(), sc.t[0])
        m = jr.resect_rig(sc.rig, sc.targets, sc.image_points, sigma_px=0.3).motion(
            reference=truth)
        spread = np.asarray(m.values).std(0)
        pred = np.asarray(predict_rig(sc.rig, sc.targets, sc.R[:1], sc.t[:1], 0.3,
                                      normals=normals).sigmas[0])
        lines.append(f"| {angle:.1f} deg | {pred[2] * 1e3:.4f} | {spread[2] * 1e3:.4f} | "
                     f"{pred[3]:.5f} | {spread[3]:.5f} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record", action="store_true")
    ap.add_argument("--only", choices=("speed", "stereo", "precision", "honesty", "video-rig",
                                       "placement"), default=None,
                    help="measure one part (the record then holds that part alone)")
    args = ap.parse_args()
    jr.configure()
    want = (lambda part: args.only in (None, part))  # noqa: E731
    lines = [f"## {dt.date.today()}, commit {_machine.commit()}", "",
             f"Machine: {_machine.machine()}", ""]
    if want("speed"):
        lines += ["Speed (s; cold = the first call in this process, single-camera starts "
                  "included; ratio = joint warm / N single-camera solves warm, the same "
                  "frames):", "",
                  "| cameras x frames | joint cold | joint warm | N singles warm | ratio | valid |",
                  "|---|---|---|---|---|---|"]
        speed(lines, 2, 600)
        speed(lines, 4, 2000)
    if want("stereo"):
        lines += ["", "Stereo samples, against cv2.stereoCalibrate on the same corners "
                  "(rotation deg, T relative, RMS ours / OpenCV's px, our sigmas, seconds):", "",
                  "| options | rotation | T | RMS | sigma rot (deg) | sigma T (mm) | ours cold | "
                  "ours warm | OpenCV |", "|---|---|---|---|---|---|---|---|---|"]
        stereo(lines)
        lines += [""] + board_lines
    if want("precision"):
        lines += ["", "Two-camera basin scene, 300 frames, 0.3 px: mean 6DOF sigma (mm, deg):",
                  "", "| angle | solve | " + " | ".join(DOFS) + " |", "|---|---|" + "---|" * 6]
        precision(lines)
    if want("honesty"):
        lines += ["", "Monte Carlo, 400 frames of one pose, 0.5 px: spread / predicted sigma:",
                  ""]
        honesty(lines)
    if want("video-rig"):
        lines += ["", "The rig from the video (jr.estimate_rig), 12 simulated records of 300 "
                  "frames (0.3 px, 75 deg), against the simulator's rig:", ""]
        video_rig(lines)
    if want("placement"):
        lines += ["", "A second camera placed for heave and roll, confirmed by Monte Carlo:", ""]
        placement(lines)
    text = "\n".join(lines) + "\n\n"
    print(text)
    if args.record:
        _machine.append_record(ROOT / "experiments" / "results" / "rig.md",
                               "Several cameras: joint solve and rig calibration", text)


if __name__ == "__main__":
    main()
