"""Real cameras' time (issue 19): rolling shutter, variable frame rate, the sync LED.

A. Rolling shutter.  The demo pontoon (1280x720, f = 1400 px, ~8.5 m away) heaving at 1 Hz with
   0.3 m/s peak velocity (plus small surge, sway, roll, pitch, yaw), 30 fps, 25 ms readout,
   10 s.  The 6DOF RMS error against the truth (pose at each frame's top-row time) of:
   the global-shutter model (``jr.resect``) on the rolling-shutter record; the rolling-shutter
   model (:func:`jaxresect.resection.rolling_shutter.rs_resect`, velocity from the neighbouring
   frames,
   one and two passes) with the true readout and with the readout estimated from the record
   (:func:`~jaxresect.resection.rolling_shutter.estimate_readout`); what ``resect``/``run
   --readout``
   do (:func:`~jaxresect.resection.rolling_shutter.correct_resection`: the per-frame adjustment of
   the
   pixels moved to each frame's time), per frame and smoothed (once, and as ``run`` does,
   :func:`~jaxresect.resection.rolling_shutter.smooth_corrected`); the same after the targets'
   eccentricity correction (:mod:`jaxresect.resection.eccentricity`, the circles known); and the
   global-shutter model
   on the same scene recorded with a global shutter, per frame and smoothed.
   ``--mode rendered`` renders both videos and tracks them (the tracker's own errors
   included); ``--mode projected`` uses the simulator's projected centres (rolling-shutter
   timing per row) plus 0.05 px Gaussian noise -- minutes instead of a quarter hour.
B. Variable frame rate: 2 ms jitter and 2 % dropped frames written with their true time stamps
   (PyAV, MJPEG in MP4); the time stamps read back against the truth (max error), the dropped
   frames reported against those dropped, OpenCV's ``CAP_PROP_POS_MSEC`` measured against the
   same truth, and the smoothed 6DOF error (``smoothing.smooth_resection`` with the time
   stamps) on the variable-rate record against the constant-rate one.
C. Sync LED: a 30 fps video with a full-interval exposure, the LED toggled at 6 random times;
   the switch times found against the truth.

Usage::

    python experiments/bench_time.py [--mode projected|rendered] [--write results/time.md]
"""

from __future__ import annotations

import argparse
import datetime
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

import jaxresect as jr
from jaxresect.resection.eccentricity import TargetCircles, correct_eccentricity
from jaxresect.resection.rolling_shutter import (
    ShutterOptions,
    correct_resection,
    estimate_readout,
    rs_resect,
    smooth_corrected,
)
from jaxresect.rotations import so3_log
from jaxresect.synthetic import RegularWaves, RenderOptions, default_scene, simulate
from jaxresect.synthetic.motion import DOF_NAMES, pose_to_sixdof
from jaxresect.tracking import track
from jaxresect.tracking.sync import LedSampler
from jaxresect.tracking.video import FrameSource

sys.path.insert(0, str(Path(__file__).parent))
from _machine import commit as _commit  # noqa: E402
from _machine import machine  # noqa: E402

jr.configure()  # float64, one CPU device per core, the compilation cache

MOTION = RegularWaves(amplitude=(0.02, 0.015, 0.3 / (2 * np.pi), 1.0, 0.8, 0.5),
                      period=(4.1, 3.6, 1.0, 3.3, 2.7, 4.6))
READOUT = 0.025
FPS = 30.0
DEBIAS = False


def errors(rvec, tvec, sim, ok=None):
    """RMS per DOF (mm, deg) and the RMS translation / rotation norms over valid frames."""
    sc = sim.scene
    e = pose_to_sixdof(np.asarray(rvec), np.asarray(tvec), sc.rvec, sc.tvec,
                       sc.reference_point) - sim.sixdof
    ok = np.isfinite(e).all(1) if ok is None else ok & np.isfinite(e).all(1)
    e = e[ok]
    per = np.r_[np.sqrt((e[:, :3] ** 2).mean(0)) * 1e3,
                np.rad2deg(np.sqrt((e[:, 3:] ** 2).mean(0)))]
    trans = float(np.sqrt((e[:, :3] ** 2).sum(1).mean()) * 1e3)
    rot = float(np.rad2deg(np.sqrt((e[:, 3:] ** 2).sum(1).mean())))
    return per, trans, rot


def observations(sim, mode, work: Path, name: str, rng):
    """``(X, xy)`` of the circular targets: tracked in the rendered video, or projected."""
    nt = len(sim.scene.target_ids)
    X = np.asarray(sim.scene.all_points)[:nt]
    if mode == "projected":
        xy = sim.xy[:, :nt] + rng.normal(0.0, 0.05, sim.xy[:, :nt].shape)
        return X, xy
    paths = sim.write(work / name, force=True, video_name="video.mp4")
    tr = track(str(paths["video"]), seeds=str(paths["seeds"]), camera=sim.scene.camera,
               targets=(list(sim.scene.target_ids), X))
    order = [tr.ids.index(i) for i in sim.scene.target_ids]
    xy = tr.xy[:, order]
    if DEBIAS:  # oracle: remove the perspective bias (area centroid - centre) of the targets
        xy = xy - np.nan_to_num(sim.bias[:, :nt])
    return X, xy


def rolling_shutter(mode: str, seconds: float, work: Path, lines: list[str]):
    sc = default_scene()
    rng = np.random.default_rng(0)
    base = RenderOptions(occlusion_rate=0.0, exposure=0.0)
    out = {}
    t0 = time.perf_counter()
    sims = {}
    for label, ro in (("rs", READOUT), ("gs", 0.0)):
        sim = simulate(sc, MOTION, seconds=seconds, fps=FPS, seed=0,
                       options=RenderOptions(**{**base.__dict__, "readout": ro}))
        X, xy = observations(sim, mode, work, label, rng)
        sims[label] = (sim, X, xy)
    t_obs = time.perf_counter() - t0
    sim, X, xy = sims["rs"]
    t0 = time.perf_counter()
    gs = jr.resect(sc.camera, X, xy)
    ok = np.asarray(gs.status) == 0
    rv, tv = gs.to_opencv()
    out["global-shutter model, rolling-shutter record"] = errors(rv, tv, sim, ok)
    t_gs = time.perf_counter() - t0
    timings = {}
    for passes in (1, 2):
        t0 = time.perf_counter()
        rs = rs_resect(sc.camera, X, xy, (gs.R, gs.t), sim.time, READOUT, valid=ok,
                       options=ShutterOptions(passes=passes))
        rs.R.block_until_ready()
        timings[passes] = time.perf_counter() - t0
        out[f"rolling-shutter model, true readout, {passes} pass(es)"] = errors(
            so3_log(rs.R), rs.t, sim, ok)
    rs2 = rs_resect(sc.camera, X, xy, (gs.R, gs.t), sim.time, READOUT, valid=ok,
                    options=ShutterOptions(order=2))
    out["rolling-shutter model, true readout, 2nd order (acceleration), 2 passes"] = errors(
        so3_log(rs2.R), rs2.t, sim, ok)
    try:  # velocity from the smoothed (global-shutter) trajectory instead of the neighbours
        from jaxresect import smoothing
        from jaxresect.resection.rolling_shutter import pose_velocity

        sm = smoothing.smooth_resection(sc.camera, X, xy, gs, fps=FPS, times=sim.time)
        vel = pose_velocity(sm.R, sm.t, sim.time)
        rs3 = rs_resect(sc.camera, X, xy, (gs.R, gs.t), sim.time, READOUT, valid=ok,
                        velocity=vel)
        out["rolling-shutter model, true readout, velocity of the smoothed trajectory"] = \
            errors(so3_log(rs3.R), rs3.t, sim, ok)
    except Exception as exc:  # the smoother is being rewritten by the lead
        print(f"smoothed-velocity variant skipped: {exc}")
    t0 = time.perf_counter()
    est = estimate_readout(sc.camera, X, xy, (gs.R, gs.t), sim.time, valid=ok)
    t_est = time.perf_counter() - t0
    out["rolling-shutter model, estimated readout"] = errors(so3_log(est.result.R),
                                                             est.result.t, sim, ok)
    est2 = estimate_readout(sc.camera, X, xy, (gs.R, gs.t), sim.time, valid=ok,
                    options=ShutterOptions(order=2))
    out["rolling-shutter model, estimated readout, 2nd order"] = errors(
        so3_log(est2.result.R), est2.result.t, sim, ok)
    sim_g, Xg, xyg = sims["gs"]
    g2 = jr.resect(sc.camera, Xg, xyg)
    rv2, tv2 = g2.to_opencv()
    out["global-shutter model, global-shutter record"] = errors(rv2, tv2, sim_g,
                                                                np.asarray(g2.status) == 0)
    # what resect/run --readout do: the moved pixels' adjustment, then smoothed
    from jaxresect import smoothing

    t0 = time.perf_counter()
    corr = correct_resection(sc.camera, X, xy, gs, sim.time, READOUT)
    t_corr = time.perf_counter() - t0
    out["correct_resection (resect/run --readout 0.025)"] = errors(
        *corr.resection.to_opencv(), sim, ok)
    corr_e = correct_resection(sc.camera, X, xy, gs, sim.time, "estimate")
    out["correct_resection, --readout estimate"] = errors(*corr_e.resection.to_opencv(), sim,
                                                          ok)
    smoothed = {SM_GS: (X, xy, gs, sim),
                SM_RS: (X, corr.image_points, corr.resection, sim),
                "smoothed: correct_resection, --readout estimate":
                    (X, corr_e.image_points, corr_e.resection, sim),
                SM_GS_REC: (Xg, xyg, g2, sim_g)}
    for label, (Xs, xys, rs_, sim_s) in smoothed.items():
        sm_ = smoothing.smooth_resection(sc.camera, Xs, xys, rs_, fps=FPS, times=sim_s.time)
        out[label] = errors(*sm_.to_opencv(), sim_s, np.asarray(rs_.status) == 0)
    for label, c_ in ((SM_RUN, corr), (SM_RUN + ", --readout estimate", corr_e)):
        sm_, again = smooth_corrected(sc.camera, X, xy, c_, sim.time, fps=FPS)
        out[label] = errors(*sm_.to_opencv(), sim, ok)
        if c_ is corr:  # its per-frame solve with the smoothed trajectory's derivatives
            out[PF_SMD] = errors(*again.resection.to_opencv(), sim, ok)
    # the targets' eccentricity corrected first (targets file with nX,nY,nZ,radius)
    nt = len(sc.target_ids)
    circles = TargetCircles(np.asarray(sc.normals)[:nt], np.asarray(sc.radius)[:nt])
    ecc = correct_eccentricity(sc.camera, X, xy, gs, circles)
    ecc_g = correct_eccentricity(sc.camera, Xg, xyg, g2, circles)
    corr_x = correct_resection(sc.camera, X, ecc.image_points, ecc.resection, sim.time, READOUT)
    out[ECC_GS] = errors(*ecc.resection.to_opencv(), sim, ok)
    out[ECC_RS] = errors(*corr_x.resection.to_opencv(), sim, ok)
    out[ECC_REC] = errors(*ecc_g.resection.to_opencv(), sim_g, np.asarray(g2.status) == 0)
    sm_, again = smooth_corrected(sc.camera, X, ecc.image_points, corr_x, sim.time, fps=FPS)
    out[ECC_RS_SM] = errors(*sm_.to_opencv(), sim, ok)
    out[ECC_PF_SMD] = errors(*again.resection.to_opencv(), sim, ok)
    corr_s = correct_resection(sc.camera, X, ecc.image_points, ecc.resection, sim.time, READOUT,
                               options=ShutterOptions(derivatives="smoothed"))
    out[ECC_API_SMD] = errors(*corr_s.resection.to_opencv(), sim, ok)
    sm_ = smoothing.smooth_resection(sc.camera, Xg, ecc_g.image_points, ecc_g.resection,
                                     fps=FPS, times=sim_g.time)
    out[ECC_REC_SM] = errors(*sm_.to_opencv(), sim_g, np.asarray(g2.status) == 0)
    lines += [f"### A. Rolling shutter ({mode}: "
              + ("rendered 1280x720 MP4 videos, tracked" if mode == "rendered" else
                 "projected centres with rolling-shutter timing + 0.05 px noise")
              + f"), {seconds:g} s at {FPS:g} fps, readout {READOUT * 1e3:g} ms, "
              f"peak heave velocity 0.30 m/s", "",
              "| solve | " + " | ".join(f"{n} {'mm' if i < 3 else 'deg'}"
                                        for i, n in enumerate(DOF_NAMES))
              + " | translation RMS mm | rotation RMS deg |",
              "|---|" + "---|" * 8]
    for k, (per, tr_, rot) in out.items():
        lines.append(f"| {k} | " + " | ".join(f"{v:.3f}" if i < 3 else f"{v:.4f}"
                                            for i, v in enumerate(per))
                     + f" | {tr_:.3f} | {rot:.4f} |")
    gsm = out["global-shutter model, rolling-shutter record"]
    rsm = out["rolling-shutter model, true readout, 2 pass(es)"]
    rse = out["rolling-shutter model, estimated readout"]
    ref = out["global-shutter model, global-shutter record"]
    rs2m = out["rolling-shutter model, true readout, 2nd order (acceleration), 2 passes"]
    ratio2_gs = " ".join(f"{n} {a / b:.3f}" for n, a, b in zip(DOF_NAMES, rs2m[0], gsm[0]))
    ratio2_ref = " ".join(f"{n} {a / b:.3f}" for n, a, b in zip(DOF_NAMES, rs2m[0], ref[0]))
    ratio_gs = " ".join(f"{n} {a / b:.3f}" for n, a, b in zip(DOF_NAMES, rsm[0], gsm[0]))
    ratio_ref = " ".join(f"{n} {a / b:.3f}" for n, a, b in zip(DOF_NAMES, rsm[0], ref[0]))
    lines += ["",
              f"- per DOF, RS-aware / GS model: {ratio_gs}",
              f"- per DOF, RS-aware / global-shutter record: {ratio_ref}",
              f"- per DOF, 2nd order / GS model: {ratio2_gs}",
              f"- per DOF, 2nd order / global-shutter record: {ratio2_ref}",
              f"- 2nd order: translation {rs2m[1] / gsm[1]:.3f} / rotation "
              f"{rs2m[2] / gsm[2]:.3f} of the GS model, {rs2m[1] / ref[1]:.3f} / "
              f"{rs2m[2] / ref[2]:.3f} of the global-shutter record; estimated readout "
              f"{est2.readout * 1e3:.3f} +- {est2.sigma * 1e3:.3f} ms",
              f"- RS-aware / GS model (translation RMS): {rsm[1] / gsm[1]:.3f} "
              f"(rotation {rsm[2] / gsm[2]:.3f}); issue: at most 0.2",
              f"- RS-aware / global-shutter record (translation RMS): {rsm[1] / ref[1]:.3f} "
              f"(rotation {rsm[2] / ref[2]:.3f}); issue: at most 1.5",
              f"- with the estimated readout: translation {rse[1] / ref[1]:.3f}x the "
              f"global-shutter record",
              f"- estimated readout {est.readout * 1e3:.3f} +- {est.sigma * 1e3:.3f} ms "
              f"(truth {READOUT * 1e3:g} ms, error {abs(est.readout / READOUT - 1) * 100:.2f} %, "
              f"sigma0 {est.sigma0:.3f} px, {est.steps} Gauss-Newton steps); issue: within 10 %",
              f"- smoothed, correct_resection / the global-shutter record smoothed: "
              f"translation {_ratio(out, SM_RS, SM_GS_REC)}; smoothed twice (what run does): "
              f"translation {_ratio(out, SM_RUN, SM_GS_REC)}; the GS model smoothed / the "
              f"global-shutter record smoothed: translation {_ratio(out, SM_GS, SM_GS_REC)}",
              f"- eccentricity corrected (the targets' circles known): RS-aware / GS model "
              f"translation {_ratio(out, ECC_RS, ECC_GS)} (issue: at most 0.2); RS-aware / "
              f"global-shutter record {_ratio(out, ECC_RS, ECC_REC)} (issue: at most 1.5); "
              f"against the uncorrected GS model {_ratio(out, ECC_RS, GS_MODEL)}; smoothed "
              f"against the global-shutter record smoothed {_ratio(out, ECC_RS_SM, ECC_REC_SM)}",
              f"- per frame with the smoothed trajectory's velocity and acceleration: against "
              f"the global-shutter record {_ratio(out, PF_SMD, GS_REC)}; eccentricity "
              f"corrected: against the global-shutter "
              f"record {_ratio(out, ECC_PF_SMD, ECC_REC)}, against the GS model "
              f"{_ratio(out, ECC_PF_SMD, ECC_GS)}; correct_resection(derivatives='smoothed') "
              f"against the global-shutter record {_ratio(out, ECC_API_SMD, ECC_REC)}",
              f"- correct_resection: {t_corr:.1f} s (rolling-shutter solve and the repeated "
              f"jr.resect); estimated readout {corr_e.readout * 1e3:.3f} +- "
              f"{corr_e.sigma * 1e3:.3f} ms",
              f"- times: observations {t_obs:.1f} s, jr.resect {t_gs:.1f} s, rs_resect "
              f"{timings[1]:.1f} s (1 pass) / {timings[2]:.1f} s (2 passes, incl. compile), "
              f"estimate_readout {t_est:.1f} s", ""]


PF_SMD = ("per frame, the smoothed trajectory's velocity and acceleration (the second pass "
          "of run --readout 0.025 --smooth)")
ECC_PF_SMD = "eccentricity corrected: " + PF_SMD
ECC_API_SMD = "eccentricity corrected: correct_resection(derivatives='smoothed')"
ECC_GS = "eccentricity corrected: global-shutter model, rolling-shutter record"
ECC_RS = "eccentricity corrected: correct_resection (run --readout 0.025)"
ECC_REC = "eccentricity corrected: global-shutter model, global-shutter record"
ECC_RS_SM = "eccentricity corrected, smoothed as run does: --readout 0.025"
ECC_REC_SM = "eccentricity corrected, smoothed: global-shutter model, global-shutter record"
SM_GS = "smoothed: global-shutter model, rolling-shutter record"
GS_MODEL = "global-shutter model, rolling-shutter record"
GS_REC = "global-shutter model, global-shutter record"
SM_RS = "smoothed: correct_resection (run --readout 0.025), the moved pixels"
SM_GS_REC = "smoothed: global-shutter model, global-shutter record"
SM_RUN = ("smoothed twice (run/resect --readout 0.025 --smooth): the moved pixels, then again "
          "with the smoothed trajectory's velocity and acceleration")


def _ratio(out, a, b) -> str:
    """``translation / rotation`` RMS ratio of rows ``a`` and ``b``."""
    return f"{out[a][1] / out[b][1]:.3f} / rotation {out[a][2] / out[b][2]:.3f}"


def variable_rate(mode: str, seconds: float, work: Path, lines: list[str]):
    from jaxresect import smoothing

    sc = default_scene()
    opts = RenderOptions(occlusion_rate=0.0)
    rng = np.random.default_rng(1)
    res = {}
    for label, jit, drop in (("constant rate", 0.0, 0.0),
                             ("2 ms jitter, 2 % dropped", 0.002, 0.02),
                             ("2 ms jitter, 15 % dropped", 0.002, 0.15)):
        sim = simulate(sc, RegularWaves(), seconds=seconds, fps=FPS, options=opts, seed=2,
                       jitter=jit, drop_rate=drop)
        paths = sim.write(work / f"vfr{int(drop * 100)}", force=True, video_name="video.mp4")
        src = FrameSource(paths["video"])
        t_av = time.perf_counter()
        n = sum(1 for _ in src)
        t_av = time.perf_counter() - t_av
        t = np.array([src.time(k) for k in range(n)])
        rep = src.timing()
        cap = cv2.VideoCapture(str(paths["video"]))
        ms = []
        while cap.read()[0]:
            ms.append(cap.get(cv2.CAP_PROP_POS_MSEC) / 1e3)
        ms = np.array(ms) - ms[0]
        expected = [(int(d) - i, 1) for i, d in enumerate(sim.dropped)]
        X, xy = observations(sim, mode, work, f"vfr_track{int(drop * 100)}", rng)
        r = jr.resect(sc.camera, X, xy)
        ok = np.asarray(r.status) == 0
        per_frame = errors(*r.to_opencv(), sim, ok)
        sm = {}
        for tname, times in (("time stamps", t), ("index / fps", np.arange(n) / FPS)):
            s = smoothing.smooth_resection(sc.camera, X, xy, r, fps=FPS, times=times)
            rv, tv = so3_log(s.R), s.t
            sm[tname] = errors(rv, tv, sim)
        res[label] = dict(n=n, max_err=float(np.abs(t - sim.time).max()),
                          pos_err=float(np.abs(ms - sim.time).max()) if ms.size == n else None,
                          dropped_true=len(sim.dropped), dropped_found=rep.n_dropped,
                          match=rep.dropped == expected, vfr=rep.variable_frame_rate,
                          per_frame=per_frame, smoothed=sm, decode_s=t_av)
    lines += [f"### B. Variable frame rate ({mode}), {seconds:g} s, nominal {FPS:g} fps, "
              "MJPEG in MP4 written with PyAV", "",
              "| record | frames | PTS max error ms | POS_MSEC max error ms | dropped (true / "
              "reported, same frames) | VFR flagged | per-frame transl. RMS mm | smoothed, "
              "PTS times, mm | smoothed, index/fps, mm |", "|---|" + "---|" * 8]
    for k, v in res.items():
        pos = f"{v['pos_err'] * 1e3:.4f}" if v["pos_err"] is not None else "n/a"
        lines.append(f"| {k} | {v['n']} | {v['max_err'] * 1e3:.4f} | {pos} | "
                     f"{v['dropped_true']} / {v['dropped_found']}, {v['match']} | {v['vfr']} | "
                     f"{v['per_frame'][1]:.3f} | {v['smoothed']['time stamps'][1]:.3f} | "
                     f"{v['smoothed']['index / fps'][1]:.3f} |")
    lines.append("")


def sync_led(work: Path, lines: list[str]):
    rng = np.random.default_rng(5)
    sw = 0.3 + np.cumsum(rng.uniform(0.25, 0.7, 6))  # at least 7 frames apart
    opt = RenderOptions(occlusion_rate=0.0, exposure=1.0, subframes=1, led=(40.0, 300.0, 6.0),
                        led_switches=tuple(float(s) for s in sw))
    sim = simulate(default_scene(640, 360), seconds=4.0, fps=FPS, options=opt, seed=4)
    paths = sim.write(work / "led", force=True, video_name="video.mp4")
    src = FrameSource(paths["video"])
    smp = LedSampler(40.0, 300.0, 6.0)
    src.add_tap(smp)
    list(src)
    res = smp.result(src)
    got = np.array([s.time for s in res.switches])
    err = np.abs(got - sw) if got.size == sw.size else np.array([np.inf])
    lines += [f"### C. Sync LED, 640x360 MJPEG/MP4 at {FPS:g} fps, exposure = frame interval, "
              f"{sw.size} switches", "",
              f"- found {got.size} of {sw.size}; error max {err.max() * 1e3:.3f} ms, RMS "
              f"{np.sqrt((err ** 2).mean()) * 1e3:.3f} ms (issue: within 2 ms); reported sigma "
              f"{np.median([s.sigma for s in res.switches]) * 1e3:.3f} ms", ""]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", choices=("projected", "rendered"), default="projected")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--vfr-seconds", type=float, default=6.0)
    ap.add_argument("--parts", default="ABC")
    ap.add_argument("--debias", action="store_true",
                    help="rendered mode: subtract the simulator's perspective bias (area "
                         "centroid minus projected centre) from the tracked centres, to see the "
                         "rolling shutter without the centroid trackers' floor")
    ap.add_argument("--write", metavar="MD", help="append the results to this markdown file")
    args = ap.parse_args(argv)
    global DEBIAS
    DEBIAS = bool(args.debias)
    commit = _commit()
    flag = " --debias" if args.debias else ""
    lines = [f"## bench_time.py --mode {args.mode}{flag} ({datetime.date.today()}, commit "
             f"{commit})",
             "", f"machine: {machine('av', 'optimistix')}", ""]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if "A" in args.parts:
            rolling_shutter(args.mode, args.seconds, work, lines)
        if "B" in args.parts:
            variable_rate(args.mode, args.vfr_seconds, work, lines)
        if "C" in args.parts:
            sync_led(work, lines)
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        with open(args.write, "a", encoding="utf-8") as fh:
            fh.write(text + "\n")


if __name__ == "__main__":
    main()
