"""The eccentricity of circular targets (jaxresect.resection.eccentricity).

Independent references: the closed-form centre of the conic that a circle images to (no
distortion), the area centroid of the outline projected by OpenCV's ``projectPoints`` (with
distortion), and the simulator's true poses.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import jaxresect as jr
from jaxresect import io
from jaxresect.resection.eccentricity import TargetCircles, circle_bias, correct_eccentricity
from jaxresect.synthetic import RegularWaves, RenderOptions, default_scene, simulate
from jaxresect.synthetic.geometry import polygon_centroid, target_axes


@pytest.fixture(scope="module")
def record():
    """The demo pontoon moving for 1.5 s at 10 fps: the true poses, the projected centres
    and the area centroids of the imaged circles (what a centroid tracker measures)."""
    sc = default_scene()
    motion = RegularWaves(amplitude=(0.05, 0.04, 0.1, 3.0, 2.0, 4.0),
                          period=(4.1, 3.6, 2.0, 3.3, 2.7, 4.6))
    sim = simulate(sc, motion, seconds=1.5, fps=10.0, seed=0,
                   options=RenderOptions(occlusion_rate=0.0))
    nt = len(sc.target_ids)
    circles = TargetCircles(np.asarray(sc.normals)[:nt], np.asarray(sc.radius)[:nt])
    return sim, np.asarray(sc.targets)[:nt], circles


def _rotations(rvecs):
    return np.array([cv2.Rodrigues(np.asarray(r, float))[0] for r in rvecs])


def _opencv_centroids(sim, C, circles, vertices=4096):
    """``(F, n, 2)``: the area centroid of each circle's outline projected by OpenCV's
    ``projectPoints`` at ``vertices`` points (distortion included): what a centroid tracker
    measures, independently of :mod:`jaxresect.resection.eccentricity` and of the simulator."""
    sc = sim.scene
    e1, e2 = target_axes(circles.normals)
    K, dist = np.asarray(sc.camera.K), sc.camera.dist_opencv()
    theta = np.linspace(0, 2 * np.pi, vertices, endpoint=False)
    ring = (C[:, None] + circles.radii[:, None, None] * (np.cos(theta)[None, :, None] * e1[:, None]
                                                         + np.sin(theta)[None, :, None]
                                                         * e2[:, None]))
    out = np.zeros((sim.n_frames, len(C), 2))
    for k in range(sim.n_frames):
        uv = cv2.projectPoints(ring.reshape(-1, 3), sim.rvec[k], sim.tvec[k], K,
                               dist)[0].reshape(len(C), vertices, 2)
        out[k] = polygon_centroid(uv)
    return out


def _projected(sim, C):
    sc = sim.scene
    K, dist = np.asarray(sc.camera.K), sc.camera.dist_opencv()
    return np.stack([cv2.projectPoints(C, sim.rvec[k], sim.tvec[k], K, dist)[0].reshape(-1, 2)
                     for k in range(sim.n_frames)])


def test_circle_bias_is_the_imaged_outlines_centroid(record):
    sim, C, circles = record
    sc = sim.scene
    R, t = _rotations(sim.rvec), sim.tvec
    # no distortion: the centre of the conic H^-T diag(1, 1, -r^2) H^-1 (closed form)
    pinhole = jr.Camera(sc.camera.fx, sc.camera.fy, sc.camera.cx, sc.camera.cy,
                        width=sc.camera.width, height=sc.camera.height)
    b0 = np.asarray(circle_bias(pinhole, R, t, C, circles))
    e1, e2 = target_axes(circles.normals)
    K = np.asarray(pinhole.K)
    for k in range(sim.n_frames):
        for j in range(len(C)):
            H = K @ np.stack([R[k] @ e1[j], R[k] @ e2[j], R[k] @ C[j] + t[k]], 1)
            Hi = np.linalg.inv(H)
            Q = Hi.T @ np.diag([1.0, 1.0, -circles.radii[j] ** 2]) @ Hi
            centre = np.linalg.solve(Q[:2, :2], -Q[:2, 2])
            # the inscribed 128-gon's centroid is off by (2 pi / 128)^2 / 6 = 4e-4 of the bias
            np.testing.assert_allclose(b0[k, j], centre - H[:2, 2] / H[2, 2], rtol=6e-4,
                                       atol=1e-9)
    assert np.abs(b0).max() > 0.02  # a few hundredths of a pixel
    # with the camera's distortion: the centroid of a fine outline through OpenCV
    b = np.asarray(circle_bias(sc.camera, R, t, C, circles))
    np.testing.assert_allclose(b, _opencv_centroids(sim, C, circles) - _projected(sim, C),
                               atol=3e-5)
    assert np.abs(b - b0).max() > 1e-3  # the distortion's warp is in it
    # a target that is not a circle gets no bias
    part = TargetCircles(np.where(np.arange(len(C))[:, None] == 2, np.nan, circles.normals),
                         np.where(np.arange(len(C)) == 2, np.nan, circles.radii))
    bp = np.asarray(circle_bias(sc.camera, R, t, C, part))
    assert np.all(bp[:, 2] == 0) and np.allclose(bp[:, 3], b[:, 3])


def test_long_videos_are_taken_in_blocks(record, monkeypatch):
    """Blocks of frames (the last one padded) give the answer of one block."""
    from jaxresect.resection import eccentricity

    sim, C, circles = record
    R, t = _rotations(sim.rvec), sim.tvec
    whole = np.asarray(circle_bias(sim.scene.camera, R, t, C, circles))
    monkeypatch.setattr(eccentricity, "_BLOCK", 4)  # 15 frames: 4 + 4 + 4 + 3
    np.testing.assert_array_equal(
        np.asarray(circle_bias(sim.scene.camera, R, t, C, circles)), whole)


@pytest.mark.slow
def test_correction_removes_the_centroid_floor(record):
    """Observations that are the circles' imaged centroids (OpenCV's outlines, no noise): the
    global solve keeps the eccentricity as a pose error; corrected, the poses are the truth
    to the 128-gon's 4e-4 of the bias."""
    from jaxresect.synthetic.motion import pose_to_sixdof

    sim, C, circles = record
    sc = sim.scene
    xy = _opencv_centroids(sim, C, circles)
    g = jr.resect(sc.camera, C, xy)
    e = correct_eccentricity(sc.camera, C, xy, g, circles)

    def err(res):
        rv, tv = res.to_opencv()
        d = pose_to_sixdof(np.asarray(rv), np.asarray(tv), sc.rvec, sc.tvec,
                           sc.reference_point) - sim.sixdof
        return np.sqrt((d[:, :3] ** 2).sum(1).mean()), np.sqrt((d[:, 3:] ** 2).sum(1).mean())

    before, after = err(g), err(e.resection)
    assert before[0] > 1e-4  # m: the floor (0.1-0.4 mm)
    # measured 5e-4 / 3e-4 of the uncorrected error
    assert after[0] < 1.5e-3 * before[0] and after[1] < 1.5e-3 * before[1]
    np.testing.assert_allclose(e.image_points, _projected(sim, C), atol=5e-5)  # 2.0e-5
    info = e.summary()
    assert info["targets"] == len(C) and 0.01 < info["rms_px"] < info["max_px"] < 0.1
    with pytest.raises(ValueError, match="argument 'circles': target 0 has a zero normal"):
        correct_eccentricity(sc.camera, C, xy, g,
                             TargetCircles(np.zeros_like(circles.normals), circles.radii))


def test_targets_file_circles_and_the_resect_command(record, tmp_path, capsys):
    """``nX,nY,nZ,radius`` in the targets file: read back, and ``jaxresect resect`` corrects
    with them (the poses then equal the truth); a file without them is not corrected."""
    from jaxresect.cli import main

    sim, C, circles = record
    sc = sim.scene
    ids = list(sc.target_ids)
    io.write_targets(tmp_path / "circles.csv", ids, C, circles=circles)
    io.write_targets(tmp_path / "plain.csv", ids, C)
    back = io.read_target_circles(tmp_path / "circles.csv")
    np.testing.assert_allclose(back.normals, circles.normals, atol=1e-9)
    np.testing.assert_allclose(back.radii, circles.radii, rtol=1e-9)
    assert io.read_target_circles(tmp_path / "plain.csv") is None
    sc.camera.save(tmp_path / "camera.json")
    xy = sim.xy[:, :len(C)] + sim.bias[:, :len(C)]
    io.write_observations(tmp_path / "obs.csv", np.arange(sim.n_frames), ids, xy,
                          time=sim.time)

    def tvec_error(targets):
        out = tmp_path / f"{targets}.poses.csv"
        assert main(["resect", "--camera", str(tmp_path / "camera.json"), "--targets",
                     str(tmp_path / targets), "--observations", str(tmp_path / "obs.csv"),
                     "--out", str(out), "--no-progress"]) == 0
        tab = io.read_table(out)
        tv = np.stack([tab[f"tvec_{c}"] for c in "xyz"], 1)
        return np.abs(tv - sim.tvec).max()

    assert tvec_error("circles.csv") < 3e-6  # the CSV files' rounding (1.3e-6 measured)
    assert "eccentricity: 14 circular target(s) corrected" in capsys.readouterr().out
    assert tvec_error("plain.csv") > 1e-4
    assert "eccentricity" not in capsys.readouterr().out


def test_run_corrects_circular_targets_from_the_targets_file(tmp_path):
    """``jaxresect run`` on a rendered video whose targets file carries the circles:
    summary.json, the report and the printed facts say the eccentricity was corrected."""
    import json

    from jaxresect.pipeline import RunOptions, SolveOptions, run_pipeline

    sim = simulate(default_scene(640, 360), seconds=0.6, fps=10.0, seed=1,
                   options=RenderOptions(occlusion_rate=0.0, lighting=0.0, water=False))
    paths = sim.write(tmp_path / "sim", force=True, circles=True)
    d = paths["video"].parent
    assert io.read_target_circles(d / "targets.csv").known.sum() == len(sim.scene.target_ids)
    r = run_pipeline(paths["video"], d / "camera.json", d / "targets.csv", tmp_path / "run",
                     options=RunOptions(seeds=d / "seeds.csv", solve=SolveOptions()),
                     progress=False)
    ecc = json.loads((tmp_path / "run" / "summary.json").read_text())["eccentricity"]
    assert ecc == r.summary["eccentricity"]
    assert ecc["targets"] == len(sim.scene.target_ids)
    assert 0.003 < ecc["rms_px"] < ecc["max_px"] < 0.2  # measured 0.072 px at most
    assert "eccentricity of circular targets" in (tmp_path / "run" / "report.html").read_text()
