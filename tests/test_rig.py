"""Several cameras: the rig, its file, and the joint per-frame adjustment.

Independent references: the simulator's truth (pixels from ``cv2.projectPoints``), OpenCV's
FileStorage and the epipolar constraint, the single-camera solve on frames one camera sees
alone, and central differences."""

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxresect as jr
from jaxresect.rotations import so3_log
from jaxresect.synthetic.motion import RegularWaves
from jaxresect.synthetic.rig_scene import rig_scene

TIGHT = jr.AdjustmentOptions(tol=1e-10)


@pytest.fixture(scope="module")
def scene():
    return rig_scene(40, angles=(75.0,), noise_px=0.3, seed=1)


def _tangent_error(R_est, t_est, R_true, t_true):
    """``(eps_r, eps_t)`` with ``R_true = exp(eps_r) R_est``, ``t_true = t_est + eps_t``."""
    er = np.asarray(so3_log(jnp.asarray(np.einsum("fij,fkj->fik", R_true, R_est))))
    return np.concatenate([er, t_true - t_est], -1)


def _sigmas(res):
    return np.sqrt(np.diagonal(np.asarray(res.pose_covariance), axis1=1, axis2=2))


def test_joint_solve_against_the_truth(scene):
    res = jr.resect_rig(scene.rig, scene.targets, scene.image_points, sigma_px=0.3)
    assert np.all(np.asarray(res.status) == 0)
    z = _tangent_error(np.asarray(res.R), np.asarray(res.t), scene.R, scene.t) / _sigmas(res)
    assert np.abs(z).max() < 4.5
    assert 0.7 < np.mean(z ** 2) < 1.35
    # each camera's residuals at the noise: RMS of a 2D residual ~ 0.3 sqrt(2)
    rms = np.asarray(res.camera_rms_px)
    assert 0.3 < np.median(rms) < 0.55
    assert np.all(np.asarray(res.camera_points)[:, 0] == 14)
    cols = res.columns()
    assert {"n_points_0", "n_points_1", "rms_px_0", "rms_px_1", "heave"} <= set(cols)


@pytest.mark.slow
def test_two_cameras_see_depth_that_one_does_not(scene):
    """The joint translation sigmas, worst DOF against the better single camera's worst."""
    joint = np.asarray(jr.resect_rig(scene.rig, scene.targets, scene.image_points)
                       .motion().sigmas).mean(0)
    single = [np.asarray(jr.resect(c, scene.targets, x).motion().sigmas).mean(0)
              for c, x in zip(scene.rig.cameras, scene.image_points)]
    best = min(single, key=lambda s: s[:3].max())
    assert best[:3].max() / joint[:3].max() > 2.0
    assert np.all(joint < best)


@pytest.mark.slow
def test_sigmas_are_honest_by_monte_carlo():
    """300 frames of one pose, each with its own noise: the spread of the joint solve about
    the truth against its own sigma, per DOF of the pose's tangent."""
    sc = rig_scene(300, noise_px=0.5, seed=7,
                   motion=RegularWaves(amplitude=(0.0,) * 6))
    res = jr.resect_rig(sc.rig, sc.targets, sc.image_points, sigma_px=0.5)
    err = _tangent_error(np.asarray(res.R), np.asarray(res.t), sc.R, sc.t)
    ratio = err.std(0) / _sigmas(res).mean(0)
    assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio


def test_a_frame_one_camera_sees_alone_is_that_cameras_resection(scene):
    x1 = scene.image_points[1].copy()
    x1[5] = np.nan
    res = jr.resect_rig(scene.rig, scene.targets, (scene.image_points[0], x1))
    # camera 0's own resection of the record (each frame's answer is its own)
    one = jr.resect(scene.rig.cameras[0], scene.targets, scene.image_points[0])
    # the joint adjustment starts at camera 0's minimum and stays there (3e-12 measured)
    np.testing.assert_allclose(np.asarray(res.R[5]), np.asarray(one.R[5]), atol=3e-11)
    np.testing.assert_allclose(np.asarray(res.t[5]), np.asarray(one.t[5]), atol=3e-11)
    cov = np.asarray(one.pose_covariance[5])
    np.testing.assert_allclose(np.asarray(res.pose_covariance[5]), cov,
                               atol=4e-12 * np.abs(cov).max())
    assert int(res.camera_points[5, 1]) == 0 and np.isnan(float(res.camera_rms_px[5, 1]))


@pytest.mark.slow
def test_a_frame_no_camera_resects_alone_is_solved_from_both(scene):
    """Three targets in camera 0 and two in camera 1: no single resection, one joint one."""
    x0, x1 = (v.copy() for v in scene.image_points)
    seen0, seen1 = np.nonzero(np.isfinite(x0[7, :, 0]))[0], np.nonzero(np.isfinite(x1[7, :, 0]))[0]
    x0[7, seen0[3:]] = np.nan
    x1[7, seen1[2:]] = np.nan
    res = jr.resect_rig(scene.rig, scene.targets, (x0, x1), sigma_px=0.3)
    assert int(res.status[7]) == 0 and int(res.n_points[7]) == 5
    z = _tangent_error(np.asarray(res.R[7:8]), np.asarray(res.t[7:8]), scene.R[7:8],
                       scene.t[7:8]) / _sigmas(res)[7]
    assert np.abs(z).max() < 4.5


def test_a_frame_with_three_targets_in_all_is_too_few(scene):
    x0, x1 = (v.copy() for v in scene.image_points)
    seen1 = np.nonzero(np.isfinite(x1[1, :, 0]))[0]
    x0[1, 2:], x1[1] = np.nan, np.nan
    x1[1, seen1[0]] = scene.image_points[1][1, seen1[0]]
    status = np.asarray(jr.resect_rig(scene.rig, scene.targets, (x0, x1)).status)
    assert status[1] == int(jr.Status.TOO_FEW_POINTS)
    assert np.all(np.delete(status, 1) == 0)


@pytest.mark.slow
def test_derivatives_match_central_differences():
    """d(heave of the last frame + its sigma of surge) with respect to a target, camera 1's
    fx, and the rig's T and rvec: eager, under jit, against central differences."""
    sc = rig_scene(12, seed=3)

    def f(X, T1, fx1, rv1):
        cams = list(sc.rig.cameras)
        c = cams[1]
        cams[1] = jr.Camera(fx1, c.fy, c.cx, c.cy, c.dist, c.width, c.height)
        rig = jr.Rig(cameras=tuple(cams), rvec=sc.rig.rvec.at[1].set(rv1),
                     T=sc.rig.T.at[1].set(T1))
        m = jr.resect_rig(rig, X, sc.image_points, options=TIGHT).motion()
        return m.values[-1, 2] + m.sigmas[-1, 0]

    args = (jnp.asarray(sc.targets), sc.rig.T[1], sc.rig.cameras[1].fx, sc.rig.rvec[1])
    g = jax.grad(f, argnums=(0, 1, 2, 3))(*args)
    gj = jax.jit(jax.grad(f, argnums=(0, 1, 2, 3)))(*args)
    for a, b in zip(g, gj):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-9, atol=1e-14)

    def central(i, idx, h):
        up, down = list(args), list(args)
        up[i] = up[i].at[idx].add(h) if idx is not None else up[i] + h
        down[i] = down[i].at[idx].add(-h) if idx is not None else down[i] - h
        return float((f(*up) - f(*down)) / (2 * h))

    for i, idx, h, got in ((0, (3, 2), 1e-5, g[0][3, 2]), (1, 0, 1e-5, g[1][0]),
                           (2, None, 1e-2, g[2]), (3, 1, 1e-6, g[3][1])):
        assert float(got) == pytest.approx(central(i, idx, h), rel=1e-4, abs=1e-12)


def test_rig_file_round_trip_and_opencv_reads_it(tmp_path, scene):
    rig = scene.rig
    path = rig.save(tmp_path / "rig.yml")
    back = jr.Rig.load(path)
    np.testing.assert_allclose(np.asarray(back.R), np.asarray(rig.R), atol=1e-12)
    np.testing.assert_allclose(np.asarray(back.T), np.asarray(rig.T), atol=1e-12)
    for a, b in zip(back.cameras, rig.cameras):
        np.testing.assert_allclose(np.asarray(a.K), np.asarray(b.K))
        np.testing.assert_allclose(a.dist_opencv(), b.dist_opencv())
        assert (a.width, a.height) == (b.width, b.height)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    R, T, F = (fs.getNode(k).mat() for k in ("R", "T", "F"))
    K0, K1 = fs.getNode("camera_matrix_0").mat(), fs.getNode("camera_matrix_1").mat()
    fs.release()
    np.testing.assert_allclose(R, np.asarray(rig.R[1]), atol=1e-12)
    # the epipolar constraint on ideal (undistorted) projections of the targets
    X0 = scene.targets @ scene.R[0].T + scene.t[0]
    u0 = cv2.projectPoints(X0, np.zeros(3), np.zeros(3), K0, None)[0].reshape(-1, 2)
    u1 = cv2.projectPoints(X0, cv2.Rodrigues(R)[0], T, K1, None)[0].reshape(-1, 2)
    h0, h1 = np.c_[u0, np.ones(len(u0))], np.c_[u1, np.ones(len(u1))]
    lines = h0 @ F.T                                   # camera 1's epipolar line of each point
    distance = np.abs(np.einsum("ni,ni->n", h1, lines)) / np.hypot(lines[:, 0], lines[:, 1])
    assert distance.max() < 1e-6                       # pixels


@pytest.mark.parametrize("make, message", [
    (lambda sc: jr.resect_rig(sc.rig, sc.targets, sc.image_points[:1]),
     "argument 'image_points': 1 arrays for a rig of 2 cameras"),
    (lambda sc: jr.resect_rig(sc.rig, sc.targets, (sc.image_points[0], sc.image_points[1][:5])),
     "argument 'image_points': the cameras' arrays differ in shape"),
    (lambda sc: jr.resect_rig(sc.rig, sc.targets, sc.image_points,
                              options=jr.AdjustmentOptions(interior="free")),
     "argument 'options': the joint solve"),
    (lambda sc: jr.Rig.from_cameras(sc.rig.cameras[:1], R=np.zeros((0, 3, 3)),
                                    T=np.zeros((0, 3))),
     "a rig has 2 to 8 cameras, got 1"),
    (lambda sc: jr.Rig.from_cameras(sc.rig.cameras, R=[np.ones((3, 3))], T=[[0, 0, 1]]),
     "field 'R': not a rotation matrix"),
])
def test_bad_input_is_one_line(scene, make, message):
    with pytest.raises(ValueError) as err:
        make(scene)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_rig_file_errors_name_the_file_and_field(tmp_path, scene):
    path = scene.rig.save(tmp_path / "rig.yml")
    text = path.read_text().replace("n_cameras", "n_kameras")
    bad = tmp_path / "bad.yml"
    bad.write_text(text)
    with pytest.raises(ValueError, match=r"bad\.yml: missing field 'n_cameras'"):
        jr.Rig.load(bad)
    text = path.read_text().split("T_1:")[0]
    cut = tmp_path / "cut.yml"
    cut.write_text(text)
    with pytest.raises(ValueError, match=r"cut\.yml: missing field 'T_1'"):
        jr.Rig.load(cut)


def _write_inputs(tmp_path, sc):
    ids = [f"t{k}" for k in range(len(sc.targets))]
    (tmp_path / "targets.csv").write_text("id,X,Y,Z\n" + "".join(
        f"{i},{float(x)!r},{float(y)!r},{float(z)!r}\n" for i, (x, y, z) in zip(ids, sc.targets)))
    files = []
    for c, xy in enumerate(sc.image_points):
        rows = ["frame,id,x,y"]
        for f in range(xy.shape[0]):
            rows += [f"{f},{ids[k]},{float(xy[f, k, 0])!r},{float(xy[f, k, 1])!r}"
                     for k in range(xy.shape[1]) if np.isfinite(xy[f, k, 0])]
        path = tmp_path / f"obs_{c}.csv"
        path.write_text("\n".join(rows) + "\n")
        files.append(str(path))
    return str(tmp_path / "targets.csv"), files, str(sc.rig.save(tmp_path / "rig.yml"))


def test_resect_command_with_a_rig(tmp_path, scene, capsys):
    from jaxresect import io
    from jaxresect.cli import main

    targets, files, rig = _write_inputs(tmp_path, scene)
    out = tmp_path / "poses.csv"
    rc = main(["resect", "--rig", rig, "--targets", targets, "--observations", *files,
               "--out", str(out), "--no-progress"])
    text = capsys.readouterr()
    assert rc == 0, text.err
    assert "40 valid (100.0 %), median RMS camera 0" in text.out
    assert "warning" not in text.out
    table = io.read_table(out)
    lib = jr.resect_rig(scene.rig, scene.targets, scene.image_points).motion()
    np.testing.assert_allclose(table["heave"], np.asarray(lib.values[:, 2]), atol=1e-9)
    assert np.all(table["n_points_0"] == 14)
    for argv, message in (
            (["--observations", files[0]], "argument --observations: 1 files for a rig of 2"),
            (["--observations", *files, "--readout", "0.01"],
             "argument --readout: not with several cameras yet"),
            (["--observations", *files, "--interior", "free"],
             "argument --interior: not with several cameras yet"),
            (["--observations", *files, "--camera", rig], "argument --camera: give --camera"),
            (["--observations", *files, "--save-rig", str(tmp_path / "r.yml")],
             "argument --save-rig: only with --rig-from-video")):
        rc = main(["resect", "--rig", rig, "--targets", targets, "--out",
                   str(tmp_path / "x.csv"), *argv])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and message in err[-1], err
    video = str(tmp_path / "v.avi")
    for argv, message in (
            (["--camera", files[0], video, video], "argument VIDEO: one video with --camera"),
            (["--rig", rig, video], "argument VIDEO: 1 videos for a rig of 2"),
            (["--rig", rig, video, video, "--sync-led", "1,1,1"], "argument --sync-led: not "),
            (["--rig", rig, video, video, "--fix", "X0"], "argument --fix: not with"),
            (["--camera", files[0], "--rig", rig, video], "argument --camera: give --camera")):
        rc = main(["run", *argv, "--targets", targets, "--seeds", files[0], "--out",
                   str(tmp_path / "r")])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and message in err[-1], err
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_the_rig_from_the_video_against_the_truth():
    """jr.estimate_rig on a 300-frame record: every extrinsic within 3.5 of its sigma of the
    simulator's rig, sigma0 at the pixel noise, and the joint solve with the estimated rig
    within the poses' sigmas of the one with the true rig."""
    sc = rig_scene(300, angles=(75.0,), seed=4)
    est = jr.estimate_rig(sc.rig.cameras, sc.targets, sc.image_points)
    Rt, Re = np.asarray(sc.rig.R[1]), np.asarray(est.rig.R[1])
    e_rot = np.asarray(so3_log(jnp.asarray(Rt @ Re.T)))
    assert np.all(np.abs(e_rot) < 3.5 * np.asarray(est.rig.rvec_std[1]))
    e_T = np.asarray(est.rig.T[1]) - np.asarray(sc.rig.T[1])
    assert np.all(np.abs(e_T) < 3.5 * np.asarray(est.rig.T_std[1]))
    assert 0.27 < est.sigma0 < 0.33
    assert len(est.frames) == 100
    a = jr.resect_rig(est.rig, sc.targets, sc.image_points)
    b = jr.resect_rig(sc.rig, sc.targets, sc.image_points)
    d = _tangent_error(np.asarray(a.R), np.asarray(a.t), np.asarray(b.R), np.asarray(b.t))
    assert np.all(np.abs(d) < 3.0 * _sigmas(b))


@pytest.mark.slow
def test_resect_command_with_the_rig_from_the_video(tmp_path, capsys):
    from jaxresect import io
    from jaxresect.cli import main

    sc = rig_scene(120, seed=6)
    targets, files, _ = _write_inputs(tmp_path, sc)
    cams = [str(c.save(tmp_path / f"cam{i}.yml")) for i, c in enumerate(sc.rig.cameras)]
    out, saved = tmp_path / "poses.csv", tmp_path / "estimated.yml"
    rc = main(["resect", "--rig-from-video", *cams, "--targets", targets, "--observations",
               *files, "--out", str(out), "--save-rig", str(saved), "--no-progress"])
    text = capsys.readouterr()
    assert rc == 0, text.err
    assert "rig from the video (100 frames" in text.out
    rig = jr.Rig.load(saved)
    assert np.abs(np.asarray(rig.T[1]) - np.asarray(sc.rig.T[1])).max() < 5e-3
    assert np.all(io.read_table(out)["status"] == 0)


def test_predicted_precision_is_the_joint_solves_covariance_at_the_truth():
    """jr.design.predict_rig (its own Fisher information) against resect_rig's covariance on
    noise-free pixels from cv2.projectPoints (7e-16 relative measured)."""
    from jaxresect.design.rig import predict_rig
    from jaxresect.synthetic import default_scene

    sc = rig_scene(40, noise_px=0.0, seed=1)          # the fixture's shapes: its programs
    normals = np.asarray(default_scene().normals)
    pred = predict_rig(sc.rig, sc.targets, sc.R, sc.t, 0.3, normals=normals)
    res = jr.resect_rig(sc.rig, sc.targets, sc.image_points, sigma_px=0.3)
    assert np.array_equal(np.asarray(pred.n_visible), np.asarray(res.camera_points))
    C = np.asarray(res.pose_covariance)
    np.testing.assert_allclose(np.asarray(pred.pose_covariance), C, atol=1e-13 * np.abs(C).max())


@pytest.mark.slow
def test_a_second_camera_placed_for_heave_and_roll_is_confirmed_by_monte_carlo():
    """place_camera's azimuth for heave and roll, then 300 noisy frames at the rest pose
    through the joint solve there and at the start: the predicted gain is what the Monte
    Carlo spread shows (each spread within 15 % of its prediction)."""
    from jaxresect.design.rig import place_camera, predict_rig
    from jaxresect.synthetic import default_scene

    normals = np.asarray(default_scene().normals)
    still = RegularWaves(amplitude=(0.0,) * 6)
    start = rig_scene(1, angles=(75.0,), motion=still)
    pl = place_camera(start.rig, 1, start.targets, start.R, start.t, 0.3,
                      centre=(0.2, 0.2, 0.6), normals=normals)
    assert pl.sigmas[2] < pl.sigmas_before[2] and pl.sigmas[3] < pl.sigmas_before[3]
    for angle in (75.0, 75.0 + pl.azimuth_deg):
        sc = rig_scene(300, angles=(angle,), noise_px=0.3, seed=9, motion=still)
        truth = (cv2.Rodrigues(sc.R[0])[0].ravel(), sc.t[0])
        m = jr.resect_rig(sc.rig, sc.targets, sc.image_points, sigma_px=0.3).motion(
            reference=truth)
        spread = np.asarray(m.values).std(0)
        pred = np.asarray(predict_rig(sc.rig, sc.targets, sc.R[:1], sc.t[:1], 0.3,
                                      normals=normals).sigmas[0])
        np.testing.assert_allclose(spread[[2, 3]], pred[[2, 3]], rtol=0.15)


@pytest.mark.slow
def test_simulate_two_cameras_track_each_and_resect_with_the_rig(tmp_path, capsys):
    """simulate --cameras 2 (rendered videos, the rig file), track per camera, resect --rig:
    the joint 6DOF against the simulator's truth, within four of its own mean sigmas, and
    closer to it than camera 0 alone in the worst translation."""
    from jaxresect import io
    from jaxresect.cli import main
    from jaxresect.commands.demo import truth_errors

    out = tmp_path / "sim"
    assert main(["simulate", "--out", str(out), "--cameras", "2", "--seconds", "1",
                 "--size", "640x360", "--no-progress"]) == 0
    assert (out / "rig.yml").exists() and (out / "camera_1" / "video.avi").exists()
    obs = []
    for i in range(2):
        o = tmp_path / f"obs_{i}.csv"
        assert main(["track", str(out / f"camera_{i}" / "video.avi"), "--seeds",
                     str(out / f"camera_{i}" / "seeds.csv"), "--out", str(o),
                     "--no-progress"]) == 0
        obs.append(str(o))
    targets = str(out / "camera_0" / "targets.csv")
    for name, argv in (("joint", ["--rig", str(out / "rig.yml"), "--observations", *obs]),
                       ("single", ["--camera", str(out / "camera_0" / "camera.json"),
                                   "--observations", obs[0]])):
        assert main(["resect", *argv, "--targets", targets, "--out",
                     str(tmp_path / f"{name}.csv"), "--no-progress"]) == 0
    capsys.readouterr()
    truth = io.read_table(out / "camera_0" / "truth.csv")
    joint, single = (io.read_table(tmp_path / f"{n}.csv") for n in ("joint", "single"))
    ej = truth_errors(joint, truth, 0, [0.0, 0.0, 0.0])["per-frame"]
    es = truth_errors(single, truth, 0, [0.0, 0.0, 0.0])["per-frame"]
    sig = np.array([np.nanmean(joint[f"sigma_{d}"]) for d in jr.DOF_NAMES])
    assert ej["valid"] == 1.0
    assert np.all(ej["rms"] < 4 * sig), (ej["rms"], sig)
    assert ej["rms"][:3].max() < es["rms"][:3].max()
    assert main(["simulate", "--out", str(tmp_path / "x"), "--cameras", "2",
                 "--camera-angles", "0"]) == 2
    assert "argument --camera-angles" in capsys.readouterr().err


@pytest.mark.slow
def test_demo_with_two_cameras(tmp_path, capsys):
    from jaxresect import io
    from jaxresect.cli import main

    assert main(["demo", "--cameras", "2", "--out", str(tmp_path / "d"), "--seconds", "1",
                 "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "RMS error joint" in text and "RMS error camera 0" in text
    table = io.read_table(tmp_path / "d" / "run" / "motion.csv")
    assert np.all(table["status"] == 0) and "rms_px_1" in table


@pytest.mark.slow
def test_design_command_with_a_rig(tmp_path, scene, capsys):
    """design --rig: the joint prediction beside each camera's, the second camera placed for
    heave and roll, both checked by Monte Carlo through the joint solve."""
    import json

    from jaxresect.cli import main

    targets, files, rig = _write_inputs(tmp_path, scene)
    rv = cv2.Rodrigues(scene.R[0])[0].ravel()
    pose = ",".join(f"{v:.9f}" for v in (*rv, *scene.t[0]))
    out = tmp_path / "design"
    assert main(["design", "--rig", rig, "--targets", targets, "--pose", pose,
                 "--sigma-px", "0.3", "--place-camera", "1", "--centre", "0.2,0.2,0.6",
                 "--monte-carlo", "150", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "worst predicted sigmas (rig)" in text and "camera 1 placed" in text
    d = json.loads((out / "design.json").read_text())
    w = d["worst_sigmas"]
    for dof in ("surge", "sway", "heave"):
        assert w["rig"][dof] < min(w["camera_0"][dof], w["camera_1"][dof])
    for check in ("rig", "placed"):
        ratios = np.array(list(d["monte_carlo"][check]["ratio_empirical_to_predicted"].values()))
        assert np.all((ratios > 0.75) & (ratios < 1.3)), ratios
    placed = jr.Rig.load(out / "rig_placed.yml")
    assert not np.allclose(np.asarray(placed.T[1]), np.asarray(scene.rig.T[1]))
    assert (out / "placement.png").exists() and (out / "sigmas.png").exists()
    for argv, message in ((["--optimise", "r.json"], "argument --optimise: not with --rig"),
                          (["--place-camera", "0"], "argument --place-camera: a camera")):
        assert main(["design", "--rig", rig, "--targets", targets, "--pose", pose,
                     "--sigma-px", "0.3", "--out", str(tmp_path / "x"), *argv]) == 2
        assert message in capsys.readouterr().err


def test_a_wrong_camera_in_the_rig_is_named(tmp_path, scene, capsys):
    """Camera 1's distortion wrong in the rig file (k1 off by 0.05): the joint solve's
    residuals of camera 1 have a pattern common to every frame, and the warning names it
    (camera 0's, pulled by the joint pose, smaller)."""
    from jaxresect.cli import main

    targets, files, _ = _write_inputs(tmp_path, scene)
    cams = list(scene.rig.cameras)
    c = cams[1]
    dist = np.array(c.dist)
    dist[0] += 0.05
    cams[1] = jr.Camera(c.fx, c.fy, c.cx, c.cy, dist, c.width, c.height)
    bad = jr.Rig(cameras=tuple(cams), rvec=scene.rig.rvec, T=scene.rig.T)
    rig = str(bad.save(tmp_path / "bad.yml"))
    assert main(["resect", "--rig", rig, "--targets", targets, "--observations", *files,
                 "--out", str(tmp_path / "p.csv"), "--no-progress"]) == 0
    warned = {t.split(":")[1].strip(): t for t in capsys.readouterr().out.splitlines()
              if t.startswith("warning: camera ")}
    assert "camera 1" in warned and "pattern common to every frame" in warned["camera 1"]
    assert "wrong distortion" in warned["camera 1"]

    def size(line):
        return float(line.split("frame (")[1].split(" px")[0])
    assert "camera 0" not in warned or size(warned["camera 0"]) < size(warned["camera 1"])


def test_a_robust_loss_leaves_a_cameras_blunders_out(scene):
    """25 of camera 1's observations moved by 8 px (tracking blunders): least squares is
    pulled millimetres off; with Huber's loss exactly those are flagged as outliers, left
    out, and the joint solve is least squares without them (to 3e-5 of its sigma)."""
    x1 = scene.image_points[1].copy()
    rng = np.random.default_rng(0)
    seen = np.argwhere(np.isfinite(x1[..., 0]))
    pick = seen[rng.choice(len(seen), 25, replace=False)]
    for f, j in pick:
        x1[f, j] += rng.choice([-1, 1], 2) * 8.0
    views = [scene.image_points[0], x1]
    clean = jr.resect_rig(scene.rig, scene.targets, scene.image_points)
    ls = jr.resect_rig(scene.rig, scene.targets, views)
    x_out = scene.image_points[1].copy()
    x_out[pick[:, 0], pick[:, 1]] = np.nan
    without = jr.resect_rig(scene.rig, scene.targets, [scene.image_points[0], x_out],
                            options=TIGHT)
    rob = jr.resect_rig(scene.rig, scene.targets, views,
                        options=jr.AdjustmentOptions(robust="huber"))
    assert np.all(np.asarray(rob.status) == 0)
    hit = np.zeros(np.asarray(rob.outliers).shape, bool)
    hit[pick[:, 0], 1, pick[:, 1]] = True
    assert np.array_equal(np.asarray(rob.outliers), hit)
    sig = _sigmas(clean)
    moved = np.abs(_tangent_error(np.asarray(ls.R), np.asarray(ls.t), np.asarray(clean.R),
                                  np.asarray(clean.t))) / sig
    assert moved.max() > 3.0                       # least squares pulled off
    z = np.abs(_tangent_error(np.asarray(rob.R), np.asarray(rob.t), np.asarray(without.R),
                              np.asarray(without.t))) / sig
    assert z.max() < 3e-5, z.max()                 # 2.8e-6 measured (the default tol)
    # the flagged ones are reported with their residuals (about the 8 px they were moved)
    r = np.linalg.norm(np.asarray(rob.residuals)[hit], axis=-1)
    assert np.all((r > 8.0) & (r < 14.0)), r


@pytest.mark.slow
def test_derivatives_with_a_robust_loss_match_central_differences():
    """With Huber's loss and blunders left out: d(heave of the last frame) with respect to a
    target and the rig's T, eager and under jit, against central differences (the outliers
    decided on the host, the minimum of the rest differentiated)."""
    sc = rig_scene(12, seed=3)
    x1 = sc.image_points[1].copy()
    x1[::3, 2] += 9.0
    views = [sc.image_points[0], x1]
    opts = jr.AdjustmentOptions(tol=1e-10, robust="huber")

    def f(X, T1):
        rig = jr.Rig(cameras=sc.rig.cameras, rvec=sc.rig.rvec, T=sc.rig.T.at[1].set(T1))
        return jr.resect_rig(rig, X, views, options=opts).motion().values[-1, 2]

    args = (jnp.asarray(sc.targets), sc.rig.T[1])
    assert int(np.asarray(jr.resect_rig(sc.rig, args[0], views, options=opts)
                          .outliers).sum()) == 4
    g = jax.grad(f, argnums=(0, 1))(*args)
    gj = jax.jit(jax.grad(f, argnums=(0, 1)))(*args)
    for a, b in zip(g, gj):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-9, atol=1e-14)
    # the robust minimum stops at ~1e-10 (the step budget at this tol): steps of 1 mm keep
    # the differences' rounding under 1e-5 of the derivative
    h = 1e-3
    fd0 = (f(args[0].at[3, 2].add(h), args[1]) - f(args[0].at[3, 2].add(-h), args[1])) / (2 * h)
    fd1 = (f(args[0], args[1].at[0].add(h)) - f(args[0], args[1].at[0].add(-h))) / (2 * h)
    assert float(g[0][3, 2]) == pytest.approx(float(fd0), rel=1e-4)
    assert float(g[1][0]) == pytest.approx(float(fd1), rel=1e-4)
