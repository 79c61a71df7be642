"""Frame times from the container, dropped frames, the sync LED, rolling shutter (issue 19).

Independent references: the simulator's true frame times and LED switching times, frames
constructed with known gaps, the containers PyAV writes with chosen time stamps, OpenCV's
own ``CAP_PROP_POS_MSEC``.
"""

from __future__ import annotations

import dataclasses
import fractions
import json

import cv2
import numpy as np
import pytest

from jaxresect.synthetic import RegularWaves, RenderOptions, default_scene, simulate
from jaxresect.tracking import video as video_mod
from jaxresect.tracking.sync import LedSampler, find_switches, parse_led_spec
from jaxresect.tracking.timestamps import analyse_times, container_times, read_times_csv
from jaxresect.tracking.video import FrameSource

av = pytest.importorskip("av")

QUIET = RenderOptions(occlusion_rate=0.0, lighting=0.0, water=False)
LED_SWITCHES = (0.7137, 1.8321)


@pytest.fixture(scope="module")
def vfr(tmp_path_factory):
    """A 2.5 s, 30 fps variable-frame-rate recording: 2 ms jitter, 2 % of the frames dropped,
    written with PyAV as MJPEG in MP4 with the true times as time stamps; a sync LED in the
    bottom-left corner switches on and off (:data:`LED_SWITCHES`)."""
    opts = dataclasses.replace(QUIET, exposure=1.0, subframes=1, led=(14.0, 166.0, 5.0),
                               led_switches=LED_SWITCHES)
    sim = simulate(default_scene(320, 180), seconds=2.5, fps=30.0, options=opts, seed=3,
                   jitter=0.002, drop_rate=0.02)
    out = tmp_path_factory.mktemp("vfr")
    paths = sim.write(out, force=True, video_name="video.mp4")
    return sim, paths["video"]


# ------------------------------------------------------------------ analysis of times
def test_analyse_times_finds_drops_duplicates_and_variable_rate():
    t = np.arange(100) / 30.0
    t = np.delete(t, [10, 40, 41])  # one gap of 1 frame and one of 2
    t = np.insert(t, 60, t[59])  # a duplicated frame (same time stamp)
    rep = analyse_times(t, nominal_fps=30.0, resolution=1e-5)
    assert rep.dropped == [(10, 1), (39, 2)]
    assert rep.n_dropped == 3
    assert rep.duplicated == [60]
    assert rep.variable_frame_rate
    d = rep.as_dict()
    assert d["n_dropped"] == 3 and d["n_duplicated"] == 1
    assert len(rep.warnings()) == 2
    clean = analyse_times(np.arange(50) / 25.0, nominal_fps=25.0, resolution=1e-3)
    assert not clean.variable_frame_rate and clean.warnings() == []
    assert clean.median_fps == pytest.approx(25.0)
    # jitter beyond 2 % of the interval is variable frame rate, without any drop
    rng = np.random.default_rng(1)
    jit = np.arange(50) / 30.0 + rng.normal(0, 0.003, 50)
    rep = analyse_times(jit, nominal_fps=30.0, resolution=1e-5)
    assert rep.variable_frame_rate and not rep.dropped
    assert "variable frame rate" in rep.warnings()[0]


def test_read_times_csv_and_errors(tmp_path):
    p = tmp_path / "times.csv"
    p.write_text("frame,time\n1,0.05\n0,0.0\n2,0.09\n")
    frames, times = read_times_csv(p)
    np.testing.assert_array_equal(frames, [0, 1, 2])
    np.testing.assert_allclose(times, [0.0, 0.05, 0.09])
    p.write_text("frame,t\n0,0\n")
    with pytest.raises(ValueError, match=r"times.csv, line 1: missing column\(s\) time"):
        read_times_csv(p)
    p.write_text("frame,time\n0,0\n1,abc\n")
    with pytest.raises(ValueError, match=r"times.csv, line 3, column 'time': 'abc' is not a"):
        read_times_csv(p)
    p.write_text("frame,time\n0,0\n-1,0.1\n")
    with pytest.raises(ValueError, match=r"times.csv, line 3, column 'frame': -1 is negative"):
        read_times_csv(p)
    p.write_text("frame,time\n0,0\n1,0.1,7\n")
    with pytest.raises(ValueError, match=r"times.csv, line 3: 3 fields, expected 2"):
        read_times_csv(p)
    p.write_text("frame,time\n0,0.1\n1,0.0\n")
    with pytest.raises(ValueError, match=r"times.csv, line 3, column 'time': time goes backwards "
                                         r"at frame 1 \(0 s, after 0.1 s for frame 0 on line 2\)"):
        read_times_csv(p)
    p.write_text("frame,time\n0,0\n1,0.1\n0,0.2\n")
    with pytest.raises(ValueError, match=r"times.csv, line 4, column 'frame': frame 0 appears "
                                         r"more than once \(also on line 2\)"):
        read_times_csv(p)


def test_image_sequence_takes_times_file(tmp_path):
    for k in range(4):
        cv2.imwrite(str(tmp_path / f"f{k:02d}.png"), np.full((20, 30), 40 * k, np.uint8))
    times = tmp_path / "times.csv"
    times.write_text("frame,time\n0,0\n1,0.04\n2,0.12\n3,0.16\n")
    src = FrameSource(str(tmp_path), times=str(times))
    assert [k for k, _ in src] == [0, 1, 2, 3]
    assert src.time(2) == pytest.approx(0.12) and src.time_source == "file"
    assert src.fps == pytest.approx(25.0)  # from the median interval
    rep = src.timing()
    assert rep.dropped == [(2, 1)]
    short = tmp_path / "short.csv"
    short.write_text("frame,time\n0,0\n1,0.04\n")
    with pytest.raises(ValueError, match="short.csv: no time for frame 2"):
        FrameSource(str(tmp_path), times=str(short))
    with pytest.raises(ValueError, match="exclude each other"):
        FrameSource(str(tmp_path), times=str(times), fps=25.0)
    plain = FrameSource(str(tmp_path), fps=10.0)
    assert plain.time(3) == pytest.approx(0.3) and plain.time_source == "fps"


# ------------------------------------------------------------------ container time stamps
def test_container_times_equal_the_truth_and_drops_are_reported(vfr):
    sim, path = vfr
    assert sim.dropped.size == 2 and np.ptp(np.diff(sim.time)) > 0.005
    src = FrameSource(path)
    decoded = [k for k, _ in src]
    assert len(decoded) == sim.n_frames and src.time_source == "pts"
    t = np.array([src.time(k) for k in decoded])
    assert np.abs(t - sim.time).max() < 1e-3  # the requirement: 1 ms (MP4 ticks: 11 us)
    assert np.abs(t - sim.time).max() < 2e-5
    rep = src.timing()
    # each nominal frame dropped -> a gap before the recorded frame that followed it
    expected = [(int(d) - i, 1) for i, d in enumerate(sim.dropped)]
    assert rep.dropped == expected
    assert rep.variable_frame_rate and not rep.truncated
    assert rep.decoded_frames == rep.declared_frames == sim.n_frames
    # --fps stays an explicit override
    over = FrameSource(path, fps=30.0)
    assert over.time(10) == pytest.approx(10 / 30.0) and over.time_source == "fps"


def test_opencv_pos_msec_fallback_agrees(vfr, monkeypatch):
    """Without PyAV, OpenCV's CAP_PROP_POS_MSEC after each read gives the same times here."""
    sim, path = vfr
    monkeypatch.setattr(video_mod, "have_pyav", lambda: False)
    src = FrameSource(path)
    decoded = [k for k, _ in src]
    assert src.time_source == "pos_msec"
    t = np.array([src.time(k) for k in decoded])
    assert np.abs(t - sim.time).max() < 2e-5


def test_truncated_video_is_reported(tmp_path):
    """An MP4 with its index first (faststart), cut to 60 %: fewer frames decode than the
    index declares."""
    path = tmp_path / "full.mp4"
    c = av.open(str(path), "w", options={"movflags": "faststart"})
    s = c.add_stream("mjpeg", rate=30)
    s.width, s.height, s.pix_fmt = 64, 48, "yuvj420p"
    rng = np.random.default_rng(0)
    for k in range(40):
        f = av.VideoFrame.from_ndarray(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8),
                                       format="bgr24")
        f.pts, f.time_base = k, fractions.Fraction(1, 30)
        for p in s.encode(f):
            c.mux(p)
    for p in s.encode():
        c.mux(p)
    c.close()
    cut = tmp_path / "cut.mp4"
    data = path.read_bytes()
    cut.write_bytes(data[: int(0.6 * len(data))])
    full = FrameSource(path)
    list(full)
    assert not full.timing().truncated
    src = FrameSource(cut)
    n = len(list(src))
    rep = src.timing()
    assert rep.truncated and rep.declared_frames == 40 and rep.decoded_frames == n < 40
    assert "truncated video" in rep.warnings()[-1]
    assert container_times(path).declared_frames == 40


# ------------------------------------------------------------------ sync LED
def test_sync_led_switch_times_within_a_fraction_of_a_frame(tmp_path):
    """A 30 fps video with a full-interval exposure; the LED switches on and off at known
    times.  The issue asks for 2 ms; this reaches ~0.05 ms through MJPEG and sensor noise."""
    on, off = 0.4137, 1.0421
    opt = RenderOptions(occlusion_rate=0.0, lighting=0.0, water=False, exposure=1.0,
                        subframes=1, led=(20.0, 80.0, 5.0), led_switches=(on, off))
    sim = simulate(default_scene(160, 96), seconds=1.5, fps=30.0, options=opt, seed=1)
    paths = sim.write(tmp_path / "led", video_name="video.mp4")
    src = FrameSource(paths["video"])
    sampler = LedSampler(*parse_led_spec("20,80,5"))
    src.add_tap(sampler)
    list(src)
    res = sampler.result(src)
    assert [s.direction for s in res.switches] == ["on", "off"]
    got = np.array([s.time for s in res.switches])
    assert np.abs(got - [on, off]).max() < 5e-4
    assert all(s.partial and 0 < s.sigma < 5e-4 for s in res.switches)
    d = res.as_dict()
    assert d["switches"][0]["direction"] == "on" and d["exposure_s"] == pytest.approx(1 / 30)


def test_sync_led_rolling_shutter_row_time_and_gap():
    """find_switches on constructed levels: a 20 ms readout delays the LED's row; a switch
    between short exposures is placed mid-gap."""
    t = np.arange(20) / 30.0
    e, ro, y, h = 0.5 / 30, 0.02, 60.0, 120
    ts = 0.3105  # inside frame 9's window [0.3017, 0.3183]
    t_row = t + ro * y / h
    frac = np.clip((t_row + e / 2 - ts) / e, 0, 1)
    res = find_switches(np.arange(20), t, 30 + 200 * frac, y=y, height=h, exposure=e, readout=ro)
    (sw,) = res.switches
    assert sw.partial and sw.time == pytest.approx(ts, abs=1e-9)
    frac = (t_row > 0.325).astype(float)  # between exposures 9 and 10
    res = find_switches(np.arange(20), t, 30 + 200 * frac, y=y, height=h, exposure=e, readout=ro)
    (sw,) = res.switches
    a, b = t_row[9] + e / 2, t_row[10] - e / 2
    assert not sw.partial and sw.time == pytest.approx(0.5 * (a + b))
    assert sw.sigma == pytest.approx((b - a) / np.sqrt(12))
    with pytest.raises(ValueError, match="--sync-led"):
        parse_led_spec("1,2")


def test_track_command_sync_led_and_timing_file(vfr, tmp_path, capsys):
    import json

    from jaxresect.cli import main

    sim, path = vfr
    out = tmp_path / "obs.csv"
    rc = main(["track", str(path), "--seeds", str(path.parent / "seeds.csv"), "--out", str(out),
               "--no-progress", "--sync-led", "10,10,3"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "warning: 2 dropped frame(s)" in text and "no switch found" in text
    doc = json.loads((tmp_path / "obs.timing.json").read_text())
    assert doc["timing"]["n_dropped"] == 2 and doc["sync_led"]["switches"] == []
    import csv

    rows = list(csv.DictReader(out.open()))
    t = {int(r["frame"]): float(r["time"]) for r in rows}
    assert max(abs(t[k] - sim.time[k]) for k in t) < 1e-5
    assert main(["track", str(path), "--seeds", "s.csv", "--out", str(out), "--force", "--sync-led",
                 "a,b,c"]) == 2
    assert "argument '--sync-led'" in capsys.readouterr().err
    assert main(["track", str(path), "--seeds", "s.csv", "--out", str(out), "--force",
                 "--fps", "30", "--times", "t.csv"]) == 2
    assert "argument '--times': not with --fps" in capsys.readouterr().err
    assert main(["track", str(path), "--seeds", "s.csv", "--out", str(out), "--force", "--readout",
                 "-1.5"]) == 2
    assert "argument '--readout'" in capsys.readouterr().err


# ------------------------------------------------------------------ rolling shutter
def _centroid(img, x, y, r):
    """Intensity centroid of a light disc on its dark plate, in a window of radius ``r``."""
    g = img.mean(-1) if img.ndim == 3 else img.astype(float)
    x0, y0 = int(round(x - r)), int(round(y - r))
    p = g[y0:y0 + 2 * int(r) + 1, x0:x0 + 2 * int(r) + 1].astype(float)
    w = np.clip(p - 0.5 * (np.percentile(p, 5) + np.percentile(p, 95)), 0, None)
    yy, xx = np.mgrid[0:p.shape[0], 0:p.shape[1]]
    return np.array([(w * xx).sum() / w.sum() + x0, (w * yy).sum() / w.sum() + y0])


@pytest.mark.slow
def test_run_reports_the_recording_clock(vfr, tmp_path):
    """`jaxresect run` on the dropped-frame recording: summary.json's frame_times (the same
    numbers as the track command's timing file), a warning line, and a report section; the
    sync LED's switches (``--sync-led``) in summary.json and the report, within the issue's
    2 ms of the truth."""
    from jaxresect.pipeline import RunOptions, SolveOptions, run_pipeline

    sim, path = vfr
    d = path.parent
    out = tmp_path / "run"
    options = RunOptions(seeds=d / "seeds.csv", sync_led="14,166,5",
                         solve=SolveOptions(readout="estimate"))
    r = run_pipeline(path, d / "camera.json", d / "targets.csv", out, options=options,
                     progress=False)
    summary = json.loads((out / "summary.json").read_text())
    # a global-shutter recording: the readout estimated from the record is zero within its
    # sigma, and then not used (measured 3.5 +- 2.7 ms)
    shutter = summary["rolling_shutter"]
    assert shutter["estimated"] and abs(shutter["estimate_s"]) < 3 * shutter["sigma_s"] < 0.01
    assert shutter["readout_s"] == 0.0 and shutter["max_shift_px"] == 0.0
    assert any("is not told apart from 0" in w for w in r.summary["warnings"])
    led = summary["sync_led"]
    assert [s["direction"] for s in led["switches"]] == ["on", "off"]
    err = np.abs(np.array([s["time"] for s in led["switches"]]) - LED_SWITCHES)
    assert err.max() < 2e-3, err
    t = summary["frame_times"]
    expected = [{"before_frame": int(k) - i, "missing": 1} for i, k in enumerate(sim.dropped)]
    assert t["n_dropped"] == 2 and t["dropped"] == expected and t["variable_frame_rate"]
    assert t["n_frames"] == sim.n_frames
    assert any("2 dropped frame(s)" in w for w in r.summary["warnings"])
    page = (out / "report.html").read_text()
    assert 'id="frame_times"' in page and "missing before frame" in page
    assert "Rolling shutter: the readout time estimated from the record, " in page
    assert "ms, is not told apart from 0; a global shutter was assumed" in page
    assert "Sync LED at (14, 166) px" in page and "2 switch(es)" in page
    with pytest.raises(ValueError, match="argument '--sync-led'"):
        run_pipeline(path, d / "camera.json", d / "targets.csv", tmp_path / "r2",
                     options=RunOptions(seeds=d / "seeds.csv", sync_led="14,166"),
                     progress=False)


def test_rolling_shutter_rendering_matches_its_truth():
    """Each target is drawn where its own row's time puts it: in the rolling-shutter frame it
    looks as in a global-shutter frame rendered at that row's time, and its truth is the
    projection at that time (a fixed point in the row)."""
    clean = RenderOptions(noise=0.0, shot_noise=0.0, defocus=0.0, lighting=0.0, water=False,
                          occlusion_rate=0.0)
    motion = RegularWaves(amplitude=(0, 0, 0.05, 0, 0, 0), period=(1, 1, 1.0, 1, 1, 1),
                          phase=(0, 0, 90.0, 0, 0, 0))  # heave 0.31 m/s at t = 0.25 s
    sc = default_scene(640, 360)
    ro, k = 0.1, 2  # frame 2 at t = 0.2 s
    gs, rs = (simulate(sc, motion, seconds=0.3, fps=10.0, seed=0,
                       options=dataclasses.replace(clean, readout=r)) for r in (0.0, ro))
    img = rs.render(k)
    geo = gs.renderer.geometry
    checked = 0
    for j in range(len(sc.target_ids)):
        if not rs.visible[k, j] or checked >= 5:
            continue
        t_row = rs.time[k] + ro * rs.xy[k, j, 1] / sc.camera.height
        rv, tv = rs.poses_at(np.array([t_row]))
        np.testing.assert_allclose(geo.project_targets(rv[0], tv[0])["centre"][j], rs.xy[k, j],
                                   atol=1e-6)
        ref = gs.renderer.render(k, float(t_row), [(rv[0], tv[0])])
        r = 1.6 * gs.radius_px[k, j]
        shift = _centroid(img, *rs.xy[k, j], r) - _centroid(ref, *rs.xy[k, j], r)
        assert np.abs(shift).max() < 0.05  # the shear within a target: ~0.02 px here
        assert np.abs(rs.xy[k, j] - gs.xy[k, j]).max() > 0.5  # the rolling shutter shows
        checked += 1
    assert checked == 5


@pytest.fixture(scope="module")
def rs_record():
    """Projected centres of a 1.5 s, 30 fps record with a 25 ms readout, 0.3 m/s heave, plus
    0.05 px noise, and the global-shutter solution of every frame by ``cv2.solvePnP``."""
    motion = RegularWaves(amplitude=(0.02, 0.015, 0.3 / (2 * np.pi), 1.0, 0.8, 0.5),
                          period=(4.1, 3.6, 1.0, 3.3, 2.7, 4.6))
    sc = default_scene()
    sim = simulate(sc, motion, seconds=1.5, fps=30.0, seed=0,
                   options=RenderOptions(occlusion_rate=0.0, readout=0.025))
    nt = len(sc.target_ids)
    X = np.asarray(sc.all_points)[:nt]
    xy = sim.xy[:, :nt] + np.random.default_rng(0).normal(0, 0.05, sim.xy[:, :nt].shape)
    cam = sc.camera
    K, dist = np.asarray(cam.K), cam.dist_opencv()
    R, t = [], []
    for k in range(sim.n_frames):
        vis = np.isfinite(xy[k, :, 0])
        ok, rv, tv = cv2.solvePnP(X[vis], xy[k, vis], K, dist, sim.rvec[k].copy(),
                                  sim.tvec[k].copy(), True, cv2.SOLVEPNP_ITERATIVE)
        assert ok
        R.append(cv2.Rodrigues(rv)[0])
        t.append(tv.ravel())
    return sim, X, xy, np.array(R), np.array(t)


def _pose_errors(sim, R, t):
    from jaxresect.synthetic.motion import pose_to_sixdof

    sc = sim.scene
    rv = np.array([cv2.Rodrigues(np.asarray(r, float))[0].ravel() for r in np.asarray(R)])
    e = pose_to_sixdof(rv, np.asarray(t), sc.rvec, sc.tvec, sc.reference_point) - sim.sixdof
    return np.sqrt((e[:, :3] ** 2).sum(1).mean()), np.sqrt((e[:, 3:] ** 2).sum(1).mean())


def test_pose_velocity_against_the_motion(rs_record):
    from jaxresect.resection.rolling_shutter import pose_velocity

    sim = rs_record[0]

    def rot(rv):
        return np.array([cv2.Rodrigues(r)[0] for r in rv])

    omega, v = pose_velocity(rot(sim.rvec), sim.tvec, sim.time)
    h = 1e-5
    rp, tp = sim.poses_at(sim.time + h)
    rm, tm = sim.poses_at(sim.time - h)
    dR = np.einsum("fij,fkj->fik", rot(rp), rot(rm))
    a = 0.5 * (dR - np.swapaxes(dR, 1, 2))  # the skew part: [w 2h]x to O(h^3)
    w_true = np.stack([a[:, 2, 1], a[:, 0, 2], a[:, 1, 0]], -1) / (2 * h)
    v_true = (tp - tm) / (2 * h)
    inner = slice(1, -1)  # central differences: O(dt^2) at 30 fps, ~1 % of the velocity
    assert np.abs(np.asarray(v)[inner] - v_true[inner]).max() < 0.02 * np.abs(v_true).max()
    assert np.abs(np.asarray(omega)[inner] - w_true[inner]).max() < 0.02 * np.abs(w_true).max()
    # order 2: the translation's acceleration by three-point second differences
    import functools

    import jax

    from jaxresect.resection.rolling_shutter import _derivatives

    h = 1e-4
    a_true = (sim.poses_at(sim.time + h)[1] - 2 * sim.tvec + sim.poses_at(sim.time - h)[1]) / h**2
    deriv = jax.jit(functools.partial(_derivatives, order=2))
    _, V = deriv(rot(sim.rvec), sim.tvec, sim.time, np.ones(sim.n_frames, bool))
    acc = np.asarray(V)[:, 1]
    assert np.abs(acc[inner] - a_true[inner]).max() < 0.02 * np.abs(a_true).max()
    assert np.all(acc[[0, -1]] == 0)  # no three-point stencil at the ends


def test_rolling_shutter_solve_and_readout_estimate(rs_record):
    """On a rolling-shutter record the RS model's error is a fraction of the global-shutter
    model's (OpenCV's solvePnP); the readout is recovered from the record with a consistent
    sigma; with readout 0 the model is the global-shutter one."""
    from jaxresect.resection.rolling_shutter import estimate_readout, rs_resect

    sim, X, xy, R, t = rs_record
    cam = sim.scene.camera
    e_gs = _pose_errors(sim, R, t)
    g0 = rs_resect(cam, X, xy, (R, t), sim.time, 0.0)
    np.testing.assert_allclose(np.asarray(g0.t), t, atol=2e-6)  # the same least squares
    rs = rs_resect(cam, X, xy, (R, t), sim.time, 0.025)
    e_rs = _pose_errors(sim, rs.R, rs.t)
    assert e_rs[0] < 0.3 * e_gs[0] and e_rs[1] < 0.3 * e_gs[1]
    assert float(np.median(rs.rms_px)) < 0.08  # the noise is 0.05 px per coordinate
    est = estimate_readout(cam, X, xy, (R, t), sim.time)
    assert abs(est.readout - 0.025) < 0.05 * 0.025
    assert 0 < est.sigma < 0.05 * 0.025  # 0.6 ms from 45 frames
    assert abs(est.readout - 0.025) < 4 * est.sigma
    assert est.sigma0 == pytest.approx(0.05, rel=0.2)


@pytest.mark.slow
def test_rolling_shutter_solve_is_differentiable_in_readout(rs_record):
    """Forward-mode derivative of the refined heave with respect to ``readout`` (implicit
    differentiation through the solver) against central differences."""
    import jax
    import jax.numpy as jnp

    from jaxresect.resection.rolling_shutter import rs_resect

    sim, X, xy, R, t = rs_record

    def heave_sum(ro):
        r = rs_resect(sim.scene.camera, X, xy, (R, t), sim.time, ro)
        return jnp.sum(r.t[:, 2])

    _, d = jax.jvp(heave_sum, (jnp.asarray(0.025),), (jnp.asarray(1.0),))
    h = 1e-4
    fd = (heave_sum(0.025 + h) - heave_sum(0.025 - h)) / (2 * h)
    assert np.isfinite(d) and abs(float(d)) > 1e-3
    assert float(d) == pytest.approx(float(fd), rel=1e-4)


@pytest.fixture(scope="module")
def rs_global(rs_record):
    """``jr.resect`` (the global-shutter model) of the rolling-shutter record."""
    import jaxresect as jr

    sim, X, xy, _, _ = rs_record
    return jr.resect(sim.scene.camera, X, xy)


@pytest.mark.slow
def test_corrected_resection_on_a_rolling_shutter_record(rs_record, rs_global):
    """``correct_resection``: the per-frame adjustment of the pixels moved to each frame's
    time has the rolling-shutter solve's poses, the simulator's pixel noise as its sigma0
    (the global-shutter model's is inflated by the shear), and a fraction of the
    global-shutter model's 6DOF error; the estimate of the readout too; with readout 0
    nothing moves."""
    import jaxresect as jr
    from jaxresect.resection.rolling_shutter import (
        ShutterOptions,
        correct_resection,
        deshear,
        rs_resect,
    )

    sim, X, xy, _, _ = rs_record
    cam = sim.scene.camera
    g = rs_global
    c = correct_resection(cam, X, xy, g, sim.time, 0.025)
    rs = rs_resect(cam, X, xy, (g.R, g.t), sim.time, 0.025)
    assert np.abs(np.asarray(c.resection.t) - np.asarray(rs.t)).max() < 1.5e-6  # m; 0.56 um
    e_gs, e_c = _pose_errors(sim, g.R, g.t), _pose_errors(sim, c.resection.R, c.resection.t)
    assert e_c[0] < 0.3 * e_gs[0] and e_c[1] < 0.2 * e_gs[1]  # measured 0.25 / 0.14
    s0 = np.asarray(c.resection.sigma0)
    assert np.median(s0) == pytest.approx(0.05, rel=0.1)  # the simulated noise
    assert np.median(np.asarray(g.sigma0)) > 1.4 * np.median(s0)
    assert np.all(np.asarray(c.resection.status) == 0)
    assert 1.0 < c.max_shift_px < 3.0  # 0.3 m/s over up to 25 ms at ~8.5 m, f = 1400 px
    info = c.summary()
    assert info["readout_s"] == 0.025 and info["sigma_s"] is None and not info["estimated"]
    # the moved pixels are the observations minus the model's motion over each row's delay
    moved = np.asarray(c.image_points)
    k, j = 20, 3
    assert np.isfinite(xy[k, j]).all()
    delta = 0.025 * xy[k, j, 1] / cam.height
    w, v = np.asarray(c.rolling.omega[k]), np.asarray(c.rolling.v[k])
    R, t = np.asarray(c.rolling.R[k]), np.asarray(c.rolling.t[k])
    Rd = cv2.Rodrigues(w * delta)[0] @ R
    K, dist = np.asarray(cam.K), cam.dist_opencv()
    at_row = cv2.projectPoints(X[j:j + 1], cv2.Rodrigues(Rd)[0], t + v * delta, K, dist)[0]
    at_frame = cv2.projectPoints(X[j:j + 1], cv2.Rodrigues(R)[0], t, K, dist)[0]
    np.testing.assert_allclose(moved[k, j], xy[k, j] - (at_row - at_frame).ravel(), atol=1e-9)
    same = deshear(cam, X, xy, rs_resect(cam, X, xy, (g.R, g.t), sim.time, 0.0))
    np.testing.assert_array_equal(np.asarray(same), xy)
    est = correct_resection(cam, X, xy, g, sim.time, "estimate")
    assert est.estimated and abs(est.readout - 0.025) < 4 * est.sigma < 0.1 * 0.025
    assert _pose_errors(sim, est.resection.R, est.resection.t)[0] < 1.1 * e_c[0]
    # the record played backwards has the shear of rows read bottom to top: a negative
    # estimate, used, with a note
    back = correct_resection(cam, X, xy[::-1], jr.resect(cam, X, xy[::-1]), sim.time,
                             "estimate")
    assert back.estimate < -10 * back.sigma and back.readout == back.estimate
    assert abs(back.readout + 0.025) < 4 * back.sigma
    assert "bottom to top" in back.warnings[0] and back.max_shift_px > 1.0
    # one garbage frame: its own answer is not valid, and it changes no frame beyond its two
    # neighbours on either side (their velocities)
    bad = xy.copy()
    bad[20] = np.random.default_rng(1).uniform(0, 700, bad[20].shape)
    gb = jr.resect(cam, X, bad)
    cb = correct_resection(cam, X, bad, gb, sim.time, 0.025)
    assert np.asarray(gb.status)[20] != 0 and np.asarray(cb.resection.status)[20] != 0
    far = np.abs(np.arange(sim.n_frames) - 20) >= 3
    np.testing.assert_allclose(np.asarray(cb.resection.t)[far], np.asarray(c.resection.t)[far],
                               rtol=0, atol=1e-12)
    # the smoothed trajectory's velocity and acceleration instead of the neighbours': rotation
    # better (0.943x measured), translation the same (1.025x); a garbage frame is bridged and
    # moves the others only through the smoothed velocity (9.9 um measured, 2 % of a sigma)
    cs = correct_resection(cam, X, xy, g, sim.time, 0.025,
                           options=ShutterOptions(derivatives="smoothed"))
    assert cs.order == 2 and "smoothed" in cs.velocity and not cs.warnings
    e_s = _pose_errors(sim, cs.resection.R, cs.resection.t)
    assert e_s[1] < 0.97 * e_c[1] and e_s[0] < 1.05 * e_c[0], (e_s, e_c)
    cbs = correct_resection(cam, X, bad, gb, sim.time, 0.025,
                            options=ShutterOptions(derivatives="smoothed"))
    assert np.asarray(cbs.resection.status)[20] != 0
    dt = np.abs(np.asarray(cbs.resection.t)[far] - np.asarray(cs.resection.t)[far]).max()
    assert dt < 3e-5, dt
    with pytest.raises(ValueError, match="argument 'derivatives'"):
        correct_resection(cam, X, xy, g, sim.time, 0.025,
                          options=ShutterOptions(derivatives="splines"))
    with pytest.raises(ValueError, match="argument 'adjustment'"):
        correct_resection(cam, X, xy, g, sim.time, 0.025,
                          adjustment=jr.AdjustmentOptions(interior="free"))
    with pytest.raises(ValueError, match="argument 'readout': seconds in"):
        correct_resection(cam, X, xy, g, sim.time, -1.5)


@pytest.mark.slow
def test_rows_read_bottom_to_top(rs_record):
    """A sensor that reads its rows bottom to top (a negative readout; each frame's time its
    bottom row's): the simulator renders it, ``correct_resection`` with the negative readout
    takes the same fraction of the global-shutter model's error as top to bottom, the wrong
    direction does not, and the estimate finds the sign and the duration."""
    import jaxresect as jr
    from jaxresect._rows import row_delay
    from jaxresect.resection.rolling_shutter import correct_resection

    sim_top = rs_record[0]
    sc = default_scene()
    sim = simulate(sc, sim_top.motion, seconds=1.5, fps=30.0, seed=0,
                   options=RenderOptions(occlusion_rate=0.0, readout=-0.025))
    nt = len(sc.target_ids)
    X = np.asarray(sc.all_points)[:nt]
    xy = sim.xy[:, :nt] + np.random.default_rng(0).normal(0, 0.05, sim.xy[:, :nt].shape)
    cam = sc.camera
    assert row_delay(cam.height, cam.height, -0.025) == 0.0       # the bottom row first
    assert row_delay(0.0, cam.height, -0.025) == pytest.approx(0.025)
    g = jr.resect(cam, X, xy)
    c = correct_resection(cam, X, xy, g, sim.time, -0.025)
    wrong = correct_resection(cam, X, xy, g, sim.time, 0.025)
    e_gs = _pose_errors(sim, g.R, g.t)
    e_c, e_w = (_pose_errors(sim, r.resection.R, r.resection.t) for r in (c, wrong))
    assert e_c[0] < 0.3 * e_gs[0] and e_c[1] < 0.2 * e_gs[1], (e_c, e_gs)
    assert e_w[0] > 2 * e_c[0], (e_w, e_c)     # the shear corrected the wrong way round
    assert c.summary()["model"].startswith("rows bottom to top")
    est = correct_resection(cam, X, xy, g, sim.time, "estimate")
    assert abs(est.readout + 0.025) < 4 * est.sigma < 0.1 * 0.025
    assert "bottom to top" in est.warnings[0]


@pytest.mark.slow
def test_resect_command_with_a_rolling_shutter(rs_record, tmp_path, capsys):
    """``jaxresect resect --readout`` (given, and estimated) on the record's observations: the
    motion table's poses carry a fraction of the global-shutter model's error, per frame
    and smoothed; the readout line is printed."""
    from jaxresect import io
    from jaxresect.cli import main

    sim, X, xy, _, _ = rs_record
    sc = sim.scene
    d = tmp_path
    nt = len(sc.target_ids)
    ids = list(sc.target_ids)
    (d / "targets.csv").write_text("id,X,Y,Z\n" + "".join(
        f"{i},{x:.9f},{y:.9f},{z:.9f}\n" for i, (x, y, z) in zip(ids, X[:nt])))
    sc.camera.save(d / "camera.json")
    io.write_observations(d / "obs.csv", np.arange(sim.n_frames), ids, xy, time=sim.time)
    base = ["resect", "--camera", str(d / "camera.json"), "--targets", str(d / "targets.csv"),
            "--observations", str(d / "obs.csv"), "--no-progress"]

    def err(name, *extra):
        assert main([*base, "--out", str(d / name), *extra]) == 0
        tab = io.read_table(d / name)
        rv = np.stack([tab[f"rvec_{c}"] for c in "xyz"], 1)
        tv = np.stack([tab[f"tvec_{c}"] for c in "xyz"], 1)
        return _pose_errors(sim, np.array([cv2.Rodrigues(r)[0] for r in rv]), tv)

    e_gs = err("gs.csv")
    e_rs = err("rs.csv", "--readout", "0.025")
    assert "rolling shutter: readout 25.00 ms" in capsys.readouterr().out
    assert e_rs[0] < 0.3 * e_gs[0] and e_rs[1] < 0.2 * e_gs[1]
    e_est = err("est.csv", "--readout", "estimate", "--smooth")
    line = [s for s in capsys.readouterr().out.splitlines() if "rolling shutter" in s][0]
    assert "estimated from the record" in line
    assert e_est[0] < 0.3 * e_gs[0] and e_est[1] < 0.3 * e_gs[1]
    e_gs_sm = err("gs_sm.csv", "--smooth")
    # measured: 0.25 / 0.14 of the GS model per frame; smoothed 0.11 / 0.074, and below the
    # per-frame rolling-shutter solve (0.21 against 0.50 mm)
    assert e_est[0] < 0.15 * e_gs_sm[0] and e_est[1] < 0.1 * e_gs_sm[1]
    assert e_est[0] < 0.6 * e_rs[0]
