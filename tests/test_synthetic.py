"""The simulator: 6DOF conventions, wave models, exact rendering and its ground truth.

Independent references: rotation matrices written out here for the ZYX convention, OpenCV's
``Rodrigues``, ``projectPoints`` and ``fitEllipse``, the rendered pixels themselves for
sub-pixel exactness and occlusion, NumPy integration for the spectrum.
"""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from jaxresect.camera import Camera
from jaxresect.cli import main
from jaxresect.io import (
    read_hidden,
    read_observations,
    read_scene,
    read_seeds,
    read_table,
    read_targets,
)
from jaxresect.synthetic import (
    JonswapWaves,
    RegularWaves,
    RenderOptions,
    Scene,
    SceneGeometry,
    Visibility,
    default_scene,
    jonswap_spectrum,
    look_at,
    polygon_centroid,
    pose_to_sixdof,
    simulate,
    sixdof_about_point,
    sixdof_relative_to,
    sixdof_to_pose,
)
from jaxresect.synthetic.simulation import drift_out_of_view

CLEAN = RenderOptions(noise=0, shot_noise=0, defocus=0, lighting=0, occlusion_rate=0,
                      water=False)


def _R(rvec):
    return cv2.Rodrigues(np.asarray(rvec, float).reshape(3, 1))[0]


def _zyx(roll, pitch, yaw):
    """Rz(yaw) Ry(pitch) Rx(roll), written out (active rotations)."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


# ------------------------------------------------------------------------------- motion
def test_sixdof_pose_round_trip_and_convention(rng):
    """T_rel = T_ref^-1 T_co with R_rel = Rz(yaw) Ry(pitch) Rx(roll)."""
    rv_ref, tv_ref = look_at((6.0, 5.0, 3.0), (0.0, 0.0, 0.5))
    p0 = np.array([0.3, -0.2, 0.4])
    six = np.c_[rng.normal(0, 0.1, (50, 3)), rng.normal(0, 0.15, (50, 3))]
    rv, tv = sixdof_to_pose(six, rv_ref, tv_ref, p0)
    back = pose_to_sixdof(rv, tv, rv_ref, tv_ref, p0)
    np.testing.assert_allclose(back, six, atol=1e-12)
    R_ref = _R(rv_ref)
    for k in range(5):
        R_rel = _zyx(*six[k, 3:])
        R_co = _R(rv[k])
        np.testing.assert_allclose(R_co, R_ref @ R_rel, atol=1e-12)
        d = R_ref.T @ (tv[k] - tv_ref)
        # the reference point moves by exactly (surge, sway, heave) in the reference axes
        np.testing.assert_allclose(R_rel @ p0 + d - p0, six[k, :3], atol=1e-12)
        # a structure point p is at R_rel p + d: its camera coordinates agree both ways
        p = rng.normal(size=3)
        np.testing.assert_allclose(R_co @ p + tv[k], R_ref @ (R_rel @ p + d) + tv_ref,
                                   atol=1e-12)


def test_sixdof_about_point_and_rereference(rng):
    six = np.c_[rng.normal(0, 0.1, (20, 3)), rng.normal(0, 0.1, (20, 3))]
    p1, p2 = np.array([1.0, 2.0, -0.5]), np.array([-0.4, 0.1, 0.9])
    there = sixdof_about_point(six, p2, from_point=p1)
    np.testing.assert_allclose(sixdof_about_point(there, p1, from_point=p2), six, atol=1e-12)
    rel = sixdof_relative_to(six, 3, point=p1)
    np.testing.assert_allclose(rel[3], 0.0, atol=1e-12)
    # composing back with frame 3's motion recovers the original motion
    rv0, tv0 = sixdof_to_pose(six[3], np.zeros(3), np.zeros(3), p1)
    rv, tv = sixdof_to_pose(rel, rv0, tv0, p1)
    np.testing.assert_allclose(pose_to_sixdof(rv, tv, np.zeros(3), np.zeros(3), p1), six,
                               atol=1e-12)


def test_regular_waves_formula():
    w = RegularWaves(amplitude=(0.01, 0.02, 0.03, 1.0, 2.0, 3.0), period=(2, 3, 4, 5, 6, 7),
                     phase=(0, 90, 180, 0, 90, 180))
    t = np.array([0.0, 0.5, 1.25])
    x = w.sixdof(t)
    A = np.array([0.01, 0.02, 0.03, *np.deg2rad([1.0, 2.0, 3.0])])
    ref = A * np.sin(2 * np.pi * t[:, None] / np.array([2, 3, 4, 5, 6, 7])
                     + np.deg2rad([0, 90, 180, 0, 90, 180]))
    np.testing.assert_allclose(x, ref, atol=1e-15)
    with pytest.raises(ValueError, match="period"):
        RegularWaves(period=(1, 1, 1, 1, 1, 0))


def test_jonswap_spectrum_and_waves():
    hs, tp = 0.2, 3.0
    w = np.linspace(0.05, 40, 200_000)
    S = jonswap_spectrum(w, hs, tp, 3.3)
    m0 = np.trapezoid(S, w)
    assert m0 == pytest.approx(hs**2 / 16, rel=1e-3)
    assert w[np.argmax(S)] == pytest.approx(2 * np.pi / tp, rel=1e-3)
    sea = JonswapWaves(hs=hs, tp=tp, seed=1, n_components=400)
    t = np.arange(0, 2000, 0.05)
    eta = sea.elevation(t)
    # the components cover [0.5, 3.5] wp, ~96 % of the variance: Hs = 4 std within 5 %
    assert 4 * eta.std() == pytest.approx(hs, rel=0.05)
    six = sea.sixdof(t[:200])
    assert six.shape == (200, 6) and np.all(np.isfinite(six))
    np.testing.assert_array_equal(six, JonswapWaves(hs=hs, tp=tp, seed=1,
                                                    n_components=400).sixdof(t[:200]))


# ------------------------------------------------------------------------------- truth
@pytest.fixture(scope="module")
def small_sim():
    return simulate(default_scene(640, 360), RegularWaves(), seconds=0.5, fps=30,
                    options=RenderOptions(occlusion_rate=0), seed=4)


def test_truth_is_opencv_projection(small_sim):
    sim = small_sim
    cam = sim.scene.camera
    K, d = np.asarray(cam.K), cam.dist_opencv()
    n = len(sim.scene.target_ids)
    for k in (0, 7, 14):
        uv, _ = cv2.projectPoints(sim.scene.targets, sim.rvec[k], sim.tvec[k], K, d)
        vis = sim.visible[k, :n]
        assert vis.sum() >= 12
        np.testing.assert_allclose(sim.xy[k, :n][vis], uv.reshape(-1, 2)[vis], atol=1e-9)
    # truth table: the 6DOF come back from its poses
    six = pose_to_sixdof(sim.rvec, sim.tvec, sim.scene.rvec, sim.scene.tvec,
                         sim.scene.reference_point)
    np.testing.assert_allclose(six, sim.sixdof, atol=1e-12)


def test_perspective_bias_is_the_conic_centre():
    """The truth's area centroid of a projected circle is the projected conic's centre
    (``cv2.fitEllipse``, no distortion), and differs from the projected 3D centre."""
    cam = Camera(800, 800, 320, 240, [], 640, 480)
    rv, tv = look_at((2.0, -3.0, 1.0), (0.0, 0.0, 0.0))
    sc = Scene(camera=cam, rvec=rv, tvec=tv, target_ids=("A",), targets=np.zeros((1, 3)),
               normals=np.array([[0.0, -1.0, 0.0]]), radius=np.array([0.1]),
               plate=np.array([0.3]), target_face=np.array([-1]), background="grey")
    g = SceneGeometry(sc, n_outline=720)
    p = g.project_targets(rv, tv)
    (ex, ey), _, _ = cv2.fitEllipse(p["outline"][0].astype(np.float32))
    np.testing.assert_allclose(p["centroid"][0], (ex, ey), atol=2e-4)
    bias = np.linalg.norm(p["centroid"][0] - p["centre"][0])
    assert 0.05 < bias < 1.0  # 25 px radius at 3.7 m, tilted ~34 deg: a clear bias


def test_polygon_centroid_square():
    sq = np.array([[[0, 0], [2, 0], [2, 1], [0, 1]]], float) + [3.0, 4.0]
    np.testing.assert_allclose(polygon_centroid(sq), [[4.0, 4.5]])


def _target_scene(w=160, h=120, radius=0.05, polarity="light"):
    cam = Camera(300.0, 300.0, 79.3, 61.1, [-0.2, 0.05, 0.001, -0.001, 0.0], w, h)
    rv, tv = look_at((0.4, -2.0, 0.6), (0.0, 0.0, 0.0))
    return Scene(camera=cam, rvec=rv, tvec=tv, target_ids=("A", "B"),
                 targets=np.array([[0.0, 0.0, 0.0], [0.35, 0.0, -0.12]]),
                 normals=np.array([[0.0, -1.0, 0.0], [0.0, -1.0, 0.0]]),
                 radius=np.array([radius, radius * 0.8]), plate=np.array([0.16, 0.12]),
                 target_face=np.array([-1, -1]), polarity=polarity, background="grey")


@pytest.mark.parametrize("polarity", ["light", "dark"])
def test_render_is_subpixel_exact(polarity):
    """The intensity centroid of a rendered target equals the truth centroid (pixel centres at
    integers, distortion included) to a few thousandths of a pixel."""
    sc = _target_scene(polarity=polarity)
    sim = simulate(sc, RegularWaves(amplitude=(0.05, 0.0, 0.04, 5, 5, 5)), seconds=0.2, fps=30,
                   options=CLEAN)
    for k in range(sim.n_frames):
        img = sim.render(k).astype(float).mean(-1)
        if polarity == "dark":
            img = 255 - img
        for j in range(2):
            c = sim.xy[k, j] + sim.bias[k, j]
            r = sim.radius_px[k, j]
            yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
            d = np.hypot(xx - c[0], yy - c[1])
            plate = np.median(img[(d > r + 2) & (d < r + 4)])
            wgt = np.where(d < r + 1.5, img - plate, 0.0)
            cen = np.array([(wgt * xx).sum(), (wgt * yy).sum()]) / wgt.sum()
            np.testing.assert_allclose(cen, c, atol=6e-3)
            assert 4 < r < 12


def test_render_deterministic_and_degraded(small_sim):
    a = small_sim.render(3)
    np.testing.assert_array_equal(a, small_sim.render(3))
    clean = dataclasses.replace(small_sim, options=CLEAN, _renderer=None).render(3)
    diff = a.astype(float) - clean
    assert 1.0 < diff.std() < 12.0  # noise, defocus, lighting make a difference


def test_occluders_in_truth_and_in_pixels():
    """Target-frames the truth calls hidden by a passing object do change in the pixels near the
    target; visible ones near an active occluder do not (within the disc + 1 px)."""
    sc = default_scene(480, 270)
    opts = dataclasses.replace(CLEAN, occlusion_rate=0.1, occlusion_frames=3)
    sim = simulate(sc, RegularWaves(), seconds=1.5, fps=30, options=opts, seed=2)
    assert sim.occluders
    plain = dataclasses.replace(sim, occluders=[], _renderer=None)
    g = SceneGeometry(sc)
    n = len(sc.target_ids)
    hidden = sim.visibility[:, :n] == Visibility.OCCLUDER
    assert hidden.any()
    frames = sorted({k for oc in sim.occluders for k in range(oc.first, oc.last + 1)})
    for k in frames[::2]:
        img, ref = sim.render(k).astype(float), plain.render(k).astype(float)
        changed = np.abs(img - ref).max(-1) > 1.0
        p = g.project_targets(sim.rvec[k], sim.tvec[k])
        yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
        for j in range(n):
            if sim.visibility[k, j] not in (Visibility.VISIBLE, Visibility.OCCLUDER):
                continue
            c, r = p["centroid"][j], p["radius_px"][j]
            near = np.hypot(xx - c[0], yy - c[1]) < r + 1.0
            if sim.visibility[k, j] == Visibility.VISIBLE:
                assert not changed[near].any(), (k, sc.target_ids[j])
            elif hidden[k, j]:
                wider = np.hypot(xx - c[0], yy - c[1]) < r + 3.0
                assert changed[wider].any(), (k, sc.target_ids[j])


def test_leaving_the_image():
    sc = default_scene(480, 270)
    motion = dataclasses.replace(RegularWaves(), drift=tuple(drift_out_of_view(sc, 1.0)))
    sim = simulate(sc, motion, seconds=1.0, fps=30, options=CLEAN)
    n = len(sc.target_ids)
    outside = sim.visibility[:, :n] == Visibility.OUTSIDE
    assert outside[-1].sum() >= 3 and not outside[0].any()
    g = SceneGeometry(sc)
    for k in (0, 15, 29):
        p = g.project_targets(sim.rvec[k], sim.tvec[k])
        ins = SceneGeometry.inside_image(p["outline"], (480, 270))
        vis = sim.visibility[k, :n] == Visibility.VISIBLE
        assert np.all(ins[vis])
        assert np.all(np.isnan(sim.xy[k, :n][~vis]))


def test_default_scene_geometry():
    sc = default_scene()
    sim = simulate(sc, RegularWaves(), seconds=0.1, fps=30, options=CLEAN)
    n = len(sc.target_ids)
    assert 12 <= n <= 16 and sim.visible[0, :n].all()
    d = 2 * sim.radius_px[0, :n]
    assert d.min() >= 10 and d.max() <= 21  # targets image at 10-20 px
    # non-coplanar control points: the smallest singular value of the centred cloud is large
    X = sc.targets - sc.targets.mean(0)
    assert np.linalg.svd(X, compute_uv=False)[-1] > 0.5
    assert 7.5 < np.linalg.norm(sc.tvec) < 10.0
    # seeds: first-frame clicks a few pixels off
    err = np.linalg.norm(sim.seed_xy - sim.xy[0, :n], axis=1)
    assert 0 < err.max() <= 3.0


# ------------------------------------------------------------------------------- CLI and files
def test_simulate_cli_writes_readable_files(tmp_path, capsys):
    out = tmp_path / "sim"
    rc = main(["simulate", "--out", str(out), "--seconds", "0.5", "--size", "320x180",
               "--waves", "jonswap", "--no-progress", "--reference-point", "0,0,0.3"])
    assert rc == 0
    names = {p.name for p in out.iterdir()}
    assert {"video.avi", "camera.json", "targets.csv", "seeds.csv", "truth.csv",
            "true_observations.csv", "hidden.csv", "scene.json"} <= names
    cam = Camera.load(out / "camera.json")
    ids, X = read_targets(out / "targets.csv")
    s_ids, _ = read_seeds(out / "seeds.csv", ids)
    obs = read_observations(out / "true_observations.csv", ids)
    truth = read_table(out / "truth.csv")
    meta = read_scene(out / "scene.json")
    assert meta == json.loads((out / "scene.json").read_text())
    # hidden.csv lists exactly the target-frames the true observations lack
    hidden = read_hidden(out / "hidden.csv")
    assert sorted(zip(hidden.frames.tolist(), hidden.ids)) == sorted(
        (int(k), ids[j]) for k, j in zip(*np.nonzero(~obs.visible)))
    cap = cv2.VideoCapture(str(out / "video.avi"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 15 == len(truth["frame"])
    assert cap.get(cv2.CAP_PROP_FOURCC) == cv2.VideoWriter_fourcc(*"MJPG")
    ok, frame = cap.read()
    assert ok and frame.shape == (180, 320, 3) and (cam.width, cam.height) == (320, 180)
    assert meta["reference_point"] == [0.0, 0.0, 0.3] and meta["motion"]["kind"] == "JonswapWaves"
    # truth table rows reproduce the true observations through the camera
    uv, _ = cv2.projectPoints(X, np.array([truth["rvec_x"][5], truth["rvec_y"][5],
                                           truth["rvec_z"][5]]),
                              np.array([truth["tvec_x"][5], truth["tvec_y"][5],
                                        truth["tvec_z"][5]]),
                              np.asarray(cam.K), cam.dist_opencv())
    vis = obs.visible[5]
    np.testing.assert_allclose(obs.xy[5][vis], uv.reshape(-1, 2)[vis], atol=2e-4)
    assert set(s_ids) <= set(ids)
    # refuses to overwrite, one line
    rc = main(["simulate", "--out", str(out), "--seconds", "0.2", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "not empty" in err and "--force" in err and err.count("\n") == 1
