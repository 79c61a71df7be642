"""Camera calibration against OpenCV's calibrateCamera(Extended) on the same corners."""

from pathlib import Path

import cv2
import numpy as np
import pytest

import jaxresect as jr
from jaxresect.calibration import CalibrationOptions, calibrate, read_covariance
from jaxresect.calibration.synthetic import Board, OpenCVCamera, render_board, synthetic_views
from jaxresect.calibration.views import coverage_cells, select_views
from jaxresect.cli import main

CRIT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 300, 1e-15)
DATA = Path(__file__).parent / "data" / "chessboard"  # OpenCV's samples/data left*.jpg


def opencv(views, flags=0, K=None, which=None):
    """cv2.calibrateCameraExtended, converged tightly; returns (rms, K, dist, std, per_view)."""
    which = range(len(views.image_points)) if which is None else which
    obj = [views.object_points[i] for i in which]
    img = [views.image_points[i].reshape(-1, 1, 2) for i in which]
    K = np.eye(3) if K is None else K
    out = cv2.calibrateCameraExtended(obj, img, views.image_size, K.copy(), None, flags=flags,
                                      criteria=CRIT)
    rms, K, dist, _, _, std, _, per_view = out
    return rms, K, dist.ravel(), std.ravel(), per_view.ravel()


def ours_vector(K, dist, n):
    return np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], dist][:n]


@pytest.fixture(scope="module")
def views():
    return synthetic_views(np.random.default_rng(7), n_views=8, noise_px=0.3)


@pytest.fixture(scope="module")
def cal(views):
    return calibrate(views.object_points, views.image_points, views.image_size)


def test_same_intrinsics_rms_and_sigmas_as_opencv(views, cal):
    rms, K, dist, std, per_view = opencv(views)
    ref = ours_vector(K, dist, 9)
    # the same minimum, to the solvers' tolerance
    np.testing.assert_allclose(cal.values[:4], ref[:4], rtol=0, atol=2e-6)
    np.testing.assert_allclose(cal.values[4:], ref[4:], rtol=0, atol=2e-9)
    assert abs(cal.rms - rms) < 1e-10
    np.testing.assert_allclose(cal.per_view_rms, per_view, atol=1e-8)
    # sigmas: the intrinsics block of sigma0^2 (J^T J)^-1, poses marginalised, as OpenCV's
    # (fx, fy measured 3.7e-6 relative on an AMD EPYC, below 2e-6 on an Intel Xeon: the two
    # minima agree to 2e-6 px, and the sigmas follow the Jacobians there)
    np.testing.assert_allclose(cal.std, std[:9], rtol=1e-5)
    assert cal.rejected == ()
    # and the truth is within 4 sigma (the noise is the only error)
    truth = ours_vector(views.K, views.dist, 9)
    assert np.all(np.abs(cal.values - truth) < 4 * cal.std)


def test_options_match_opencv_flags(views):
    flags = cv2.CALIB_FIX_ASPECT_RATIO | cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_RATIONAL_MODEL
    ours = calibrate(views.object_points, views.image_points, views.image_size,
                     options=CalibrationOptions(fix_aspect=True, zero_tangent=True,
                                                rational=True))
    rms, K, dist, std, _ = opencv(views, flags)
    ref = ours_vector(K, dist, 12)
    assert ours.names == ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
    # k1..k6 of the rational model trade off against each other (a flat minimum, where the
    # two solvers stop at slightly different coefficients): compare the camera's projection
    np.testing.assert_allclose(ours.values[:4], ref[:4], atol=2e-5)
    g = np.mgrid[-0.7:0.71:0.1, -0.4:0.41:0.1].reshape(2, -1).T
    rays = np.c_[g, np.ones(len(g))]
    uv = [cv2.projectPoints(rays, np.zeros(3), np.zeros(3), Kx, dx)[0].reshape(-1, 2)
          for Kx, dx in ((ours.K, ours.dist), (K, dist))]
    assert np.abs(uv[0] - uv[1]).max() < 1e-5  # px, over the whole image
    assert ours.values[0] == ours.values[1] and np.all(ours.values[6:8] == 0)
    assert abs(ours.rms - rms) < 1e-9
    # OpenCV reports the free parameters' sigmas (fx fixed through fy = fx, p1 p2 zero)
    free = [1, 2, 3, 4, 5, 8, 9, 10, 11]
    np.testing.assert_allclose(ours.std[free], std[free], rtol=1e-4)
    # fy follows fx exactly, and the fixed tangential terms have no variance
    assert ours.std[0] == pytest.approx(ours.std[1], rel=1e-12)
    assert np.all(ours.covariance[6:8] == 0)
    assert ours.dist.shape == (8,)


def test_partly_seen_boards(views):
    # views with different corner subsets (a ChArUco board partly covered): padded, weight 0
    rng = np.random.default_rng(2)
    keep = [np.sort(rng.choice(54, size=rng.integers(20, 55), replace=False)) for _ in range(8)]
    obj = [o[k] for o, k in zip(views.object_points, keep)]
    img = [p[k] for p, k in zip(views.image_points, keep)]
    ours = calibrate(obj, img, views.image_size)
    rms, K, dist, _, _, std, _, per_view = cv2.calibrateCameraExtended(
        obj, [p.reshape(-1, 1, 2) for p in img], views.image_size, None, None, criteria=CRIT)
    np.testing.assert_allclose(ours.values[:4], ours_vector(K, dist.ravel(), 4), atol=2e-6)
    assert abs(ours.rms - rms) < 1e-10
    np.testing.assert_allclose(ours.per_view_rms, per_view.ravel(), atol=1e-8)
    np.testing.assert_allclose(ours.std, std.ravel()[:9], rtol=1e-5)


def test_view_far_above_the_others_is_rejected(views):
    img = [p.copy() for p in views.image_points]
    img[3] += np.random.default_rng(1).normal(scale=3.0, size=img[3].shape)
    ours = calibrate(views.object_points, img, views.image_size,
                     view_names=[f"v{i}" for i in range(8)])
    assert [r.name for r in ours.rejected] == ["v3"]
    assert ours.rejected[0].rms > ours.rejected[0].threshold
    assert list(ours.used) == [i != 3 for i in range(8)]
    keep = [i for i in range(8) if i != 3]
    rms, K, dist, std, _ = opencv(views, which=keep)
    np.testing.assert_allclose(ours.values[:4], ours_vector(K, dist, 4), atol=2e-6)
    assert abs(ours.rms - rms) < 1e-10
    np.testing.assert_allclose(ours.std, std[:9], rtol=1e-5)
    # without rejection the bad view stays in and pulls the RMS up
    kept = calibrate(views.object_points, img, views.image_size,
                     options=CalibrationOptions(reject=None, blunder=None))
    assert kept.used.all() and kept.rms > 2 * ours.rms


def test_blunder_corner_is_left_out(views, tmp_path):
    img = [p.copy() for p in views.image_points]
    img[2][17] += (4.0, -3.0)  # 5 px off: about 17 sigma0
    ours = calibrate(views.object_points, img, views.image_size)
    assert ours.blunders == ((2, 17),) and ours.rejected == ()
    # the same as OpenCV on the views without that corner
    obj = [o.copy() for o in views.object_points]
    obj[2], img[2] = np.delete(obj[2], 17, 0), np.delete(img[2], 17, 0)
    rms, K, dist, _, _, std, _, per_view = cv2.calibrateCameraExtended(
        obj, [p.reshape(-1, 1, 2) for p in img], views.image_size, None, None, criteria=CRIT)
    np.testing.assert_allclose(ours.values[:4], ours_vector(K, dist.ravel(), 4), atol=2e-6)
    assert abs(ours.rms - rms) < 1e-10
    np.testing.assert_allclose(ours.per_view_rms, per_view.ravel(), atol=1e-8)
    np.testing.assert_allclose(ours.std, std.ravel()[:9], rtol=1e-5)
    fs = cv2.FileStorage(str(ours.save(tmp_path / "c.yml")), cv2.FILE_STORAGE_READ)
    assert fs.getNode("blunder_corners").mat().tolist() == [[2, 17]]
    fs.release()


@pytest.mark.slow
def test_calibration_derivatives(views):
    """Issue 20: calibrate is differentiable w.r.t. the corners (jacrev == jacfwd), against
    central differences of eager calls (fx, its sigma, the RMS, a board distance); a blunder
    left out has an exactly zero derivative; w.r.t. the board's square size the intrinsics,
    their sigmas and the RMS do not change and the board distances scale (closed form)."""
    import jax
    import jax.numpy as jnp

    objs, imgs = list(views.object_points), [i.copy() for i in views.image_points]
    imgs[0][5] += (4.0, -3.0)                          # a blunder: left out, held out
    size = views.image_size

    def f(i0):
        c = calibrate(objs, [i0] + imgs[1:], size)
        return jnp.stack([c.camera.fx, c.std[0], c.rms, c.tvecs[2, 2]])

    assert calibrate(objs, imgs, size).blunders == ((0, 5),)
    J = np.asarray(jax.jacrev(f)(jnp.asarray(imgs[0])))
    np.testing.assert_allclose(np.asarray(jax.jacfwd(f)(jnp.asarray(imgs[0]))), J, rtol=0,
                               atol=1e-12 * np.abs(J).max())
    assert np.all(J[:, 5] == 0.0)
    scale = np.abs(J).reshape(4, -1).max(1)
    # the eager minimum's own convergence error (~1e-6 px in fx) makes smaller steps noisy
    h = 3e-2
    for idx in ((0, 0), (3, 1), (20, 0), (53, 1)):
        e = np.zeros_like(imgs[0])
        e[idx] = h
        fd = (np.asarray(f(imgs[0] + e)) - np.asarray(f(imgs[0] - e))) / (2 * h)
        err = np.abs(J[:, idx[0], idx[1]] - fd) / scale
        assert np.all(err < 1e-4), (idx, err)          # measured 1e-7 to 3.8e-5

    def by_square(s):
        c = calibrate([o * s for o in objs], imgs, size)
        return jnp.concatenate([c.values, c.std, c.rms[None]]), c.tvecs

    (v, t), (dv, dt) = jax.jvp(by_square, (1.0,), (1.0,))
    # zero at an exact minimum; at the eager one, of the order of its convergence error:
    # measured 3e-11 (XLA's default CPU emitters), 1.5e-9 (the classic ones,
    # jaxresect._runtime.compile)
    assert np.max(np.abs(np.asarray(dv))) < 5e-9 * np.max(np.abs(np.asarray(v)))
    np.testing.assert_allclose(np.asarray(dt), np.asarray(t), rtol=0, atol=1e-9)
    # the same derivative inside jax.jit (the rounds decided when the program runs)
    Jj = np.asarray(jax.jit(jax.jacrev(f))(jnp.asarray(imgs[0])))
    np.testing.assert_allclose(Jj, J, rtol=0, atol=1e-10 * np.abs(J).max())


def test_camera_file_read_by_opencv_and_camera_load(cal, tmp_path):
    path = cal.save(tmp_path / "camera.yml", pattern="chessboard:9x6", square_size=0.025)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(fs.getNode("camera_matrix").mat(), cal.K, rtol=1e-15)
    np.testing.assert_allclose(fs.getNode("distortion_coefficients").mat().ravel(), cal.dist,
                               rtol=1e-15)
    assert int(fs.getNode("image_width").real()) == 1280
    assert int(fs.getNode("image_height").real()) == 720
    assert fs.getNode("avg_reprojection_error").real() == pytest.approx(cal.rms, rel=1e-15)
    Ks = fs.getNode("camera_matrix_std").mat()
    np.testing.assert_allclose([Ks[0, 0], Ks[1, 1], Ks[0, 2], Ks[1, 2]], cal.std[:4],
                               rtol=1e-15)
    np.testing.assert_allclose(fs.getNode("distortion_std").mat().ravel(), cal.std[4:],
                               rtol=1e-15)
    cov = fs.getNode("intrinsics_covariance").mat()
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), cal.std, rtol=1e-14)
    assert fs.getNode("intrinsics_names").string() == "fx fy cx cy k1 k2 p1 p2 k3"
    np.testing.assert_allclose(fs.getNode("per_view_reprojection_errors").mat().ravel(),
                               cal.per_view_rms, rtol=1e-15)
    names = fs.getNode("view_names")
    assert [names.at(i).string() for i in range(names.size())] == list(cal.view_names)
    fs.release()
    cam = jr.Camera.load(path)
    np.testing.assert_allclose(np.asarray(cam.K), cal.K, rtol=1e-15)
    np.testing.assert_allclose(cam.dist_opencv(), cal.dist, rtol=1e-15)
    assert cam.image_size == (1280, 720)
    got_names, got_cov = read_covariance(path)
    assert got_names == cal.names
    np.testing.assert_allclose(got_cov, cal.covariance, rtol=1e-15)


def test_bad_input_is_one_line_value_error(views):
    o, i, s = views.object_points, views.image_points, views.image_size
    with pytest.raises(ValueError, match="at least 3"):
        calibrate(o[:2], i[:2], s)
    with pytest.raises(ValueError, match="view view1: 54 board points but 53 corners"):
        calibrate(o, [i[0], i[1][:-1]] + list(i[2:]), s)
    bent = [p.copy() for p in o]
    bent[2][0, 2] = 0.01
    with pytest.raises(ValueError, match="view view2: board points must lie on the plane"):
        calibrate(bent, i, s)
    with pytest.raises(ValueError, match="argument 'image_size'"):
        calibrate(o, i, (0, 720))
    with pytest.raises(ValueError, match="argument 'reject'"):
        calibrate(o, i, s, options=CalibrationOptions(reject=0.5))
    with pytest.raises(ValueError, match="argument 'blunder'"):
        calibrate(o, i, s, options=CalibrationOptions(blunder=1.0))
    with pytest.raises(ValueError, match="view view0: the corners lie on one line"):
        line = [np.c_[np.arange(8.0), np.zeros(8), np.zeros(8)]] + list(o[1:])
        calibrate(line, [np.c_[np.arange(8.0), np.zeros(8)]] + list(i[1:]), s)


def test_selection_spreads_views_over_the_image():
    # a "video": most views in one corner of the image, a few elsewhere
    rng = np.random.default_rng(3)
    many = synthetic_views(rng, n_views=60, noise_px=0.3)
    centre_u = np.array([p[:, 0].mean() for p in many.image_points])
    ranked = np.argsort(centre_u)  # first views: all on the left
    obj = [many.object_points[i] for i in ranked]
    img = [many.image_points[i] for i in ranked]
    chosen = select_views(obj, img, many.image_size, 10)
    assert len(chosen) == 10 and len(set(chosen.tolist())) == 10
    cells = lambda idx: set().union(*(coverage_cells(img[i], many.image_size) for i in idx))  # noqa: E731
    assert len(cells(chosen)) > 1.3 * len(cells(range(10)))
    # better spread -> smaller sigmas (OpenCV's own, on the same corners)
    sel = calibrate([obj[i] for i in chosen], [img[i] for i in chosen], many.image_size,
                    options=CalibrationOptions(reject=None))
    fx_first = cv2.calibrateCameraExtended(obj[:10], [p.reshape(-1, 1, 2) for p in img[:10]],
                                           many.image_size, None, None)[5].ravel()
    assert sel.std[4] < fx_first[4] and sel.std[2] < fx_first[2]


def test_rendered_corners_integrate_each_pixel(tmp_path):
    """render_board's area integration (supersample) puts the detected corners on the true
    projections: 0.016 px RMS over 200 seeds in experiments/bench_calibration.py, against
    0.038 px when each pixel is sampled at its centre.  A wrong sub-pixel grid (pixel centres
    off by a fraction of a pixel) would show as a bias of ~0.25 px."""
    from jaxresect.calibration.views import detect_views

    K = np.array([[600.0, 0, 322], [0, 600.0, 236], [0, 0, 1]])
    dist = np.array([-0.2, 0.08, 0.0, 0.0, 0.0])
    camera = OpenCVCamera(K, dist, (640, 480))
    truth = synthetic_views(np.random.default_rng(201), n_views=3, camera=camera, noise_px=0.0,
                            max_tilt_deg=50)
    rms = {}
    for s in (1, 2):
        for v in range(3):
            img = render_board(Board(9, 6, 0.025), camera, truth.rvecs[v], truth.tvecs[v],
                               supersample=s)
            cv2.imwrite(str(tmp_path / f"s{s}_{v}.png"), img)
        views, _, _ = detect_views([str(tmp_path / f"s{s}_{v}.png") for v in range(3)],
                                   "chessboard:9x6", 0.025)
        assert len(views) == 3 and all(len(w.ids) == 54 for w in views)
        err = np.concatenate([w.image_points - cv2.projectPoints(
            w.object_points, truth.rvecs[v], truth.tvecs[v], K, dist)[0].reshape(-1, 2)
            for v, w in enumerate(views)])
        # no shift of the grid: 5e-4 px measured (s = 2), 3e-3 px point-sampled
        assert np.all(np.abs(err.mean(0)) < (0.002 if s == 2 else 0.01)), (s, err.mean(0))
        rms[s] = float(np.sqrt(np.mean(err ** 2)))
    assert rms[2] < 0.02 and rms[1] > 1.5 * rms[2], rms  # 0.014 and 0.031 px measured
    with pytest.raises(ValueError, match="argument 'supersample'"):
        render_board(Board(9, 6, 0.025), camera, truth.rvecs[0], truth.tvecs[0], supersample=0)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    return _render_views(tmp_path_factory.mktemp("boards"))


def _render_views(tmp_path, n=6):
    K = np.array([[600.0, 0, 322], [0, 600.0, 236], [0, 0, 1]])
    dist = np.array([-0.2, 0.08, 0.0, 0.0, 0.0])
    camera = OpenCVCamera(K, dist, (640, 480))
    truth = synthetic_views(np.random.default_rng(11), n_views=n, camera=camera, noise_px=0.0,
                            max_tilt_deg=50)
    files = []
    for v in range(n):
        img = render_board(Board(9, 6, 0.025), camera, truth.rvecs[v], truth.tvecs[v])
        files.append(tmp_path / f"board{v:02d}.png")
        cv2.imwrite(str(files[-1]), img)
    return files, truth


def test_cli_calibrates_rendered_photos(rendered, tmp_path):
    files, truth = rendered
    out = tmp_path / "camera.yml"
    # every view and corner kept (--reject 0 --blunder 0), so OpenCV solves the same problem
    rc = main(["calibrate", *map(str, files), "--pattern", "chessboard:9x6", "--square",
               "0.025", "--out", str(out), "--quiet", "--reject", "0", "--blunder", "0"])
    assert rc == 0 and out.exists() and out.with_suffix(".png").exists()
    cam = jr.Camera.load(out)
    # OpenCV's calibrateCamera on the corners the command measured (detector corners checked
    # and refined by jaxresect.tracking.chessboard: not the detector's own, so the peer is
    # given the same observations)
    from jaxresect.calibration.views import detect_views

    views, size, _ = detect_views([str(f) for f in files], "chessboard:9x6", 0.025)
    assert size == (640, 480) and len(views) == len(files)
    obj = [np.asarray(v.object_points, np.float64) for v in views]
    img = [np.asarray(v.image_points, np.float64).reshape(-1, 1, 2) for v in views]
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, (640, 480), None, None, criteria=CRIT)
    np.testing.assert_allclose(np.asarray(cam.K), K, atol=1e-5)
    np.testing.assert_allclose(cam.dist_opencv(), dist.ravel(), atol=1e-8)
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    assert int(fs.getNode("nr_of_frames").real()) == len(files)
    assert fs.getNode("avg_reprojection_error").real() == pytest.approx(rms, rel=1e-8)
    fs.release()
    # and the rendering's truth within 1 % (fx) and 2 px (principal point)
    assert float(cam.fx) == pytest.approx(600.0, rel=0.01)
    assert abs(float(cam.cx) - 322) < 2 and abs(float(cam.cy) - 236) < 2


def test_cli_calibrates_from_a_video(rendered, tmp_path):
    files, _ = rendered
    video = tmp_path / "boards.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 480))
    for f in files:
        writer.write(cv2.imread(str(f)))
    writer.release()
    out = tmp_path / "camera.xml"
    rc = main(["calibrate", str(video), "--pattern", "chessboard:9x6", "--square", "0.025",
               "--out", str(out), "--step", "2", "--quiet"])
    assert rc == 0
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    names = fs.getNode("view_names")
    assert [names.at(i).string() for i in range(names.size())] == [
        "boards.avi#0", "boards.avi#2", "boards.avi#4"]
    assert fs.getNode("flags").string() == "none"
    assert int(fs.getNode("nr_of_frames").real()) == 3
    fs.release()
    assert jr.Camera.load(out).image_size == (640, 480)


def test_cli_bad_input_one_line(rendered, tmp_path, capsys):
    files, _ = rendered
    rc = main(["calibrate", str(files[0]), "--pattern", "chessboard:7x5", "--square",
               "0.025", "--out", str(tmp_path / "c.yml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err[-1].startswith("jaxresect: error: ") and "found in none of" in err[-1]
    rc = main(["calibrate", str(files[0]), "--pattern", "aruco:DICT_4X4_50", "--square",
               "0.025", "--out", str(tmp_path / "c.yml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "fixed layout" in err[-1]
    rc = main(["calibrate", str(tmp_path / "missing.png"), "--pattern", "chessboard:9x6",
               "--square", "0.025", "--out", str(tmp_path / "c.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "argument '--out'" in err[-1]


@pytest.mark.skipif(not list(DATA.glob("left*.jpg")),
                    reason="OpenCV's sample photos left*.jpg are not in tests/data/chessboard")
def test_real_photos_against_opencv():
    from jaxresect.calibration.views import detect_views

    files = [f for f in sorted(DATA.glob("left*.jpg")) if cv2.imread(str(f), 0).shape == (480, 640)]
    views, size, _ = detect_views(files[:8], "chessboard:9x6", 0.025)
    assert len(views) >= 6
    obj = [v.object_points for v in views]
    img = [v.image_points for v in views]
    ours = calibrate(obj, img, size)  # the default rejection rules keep every corner here
    assert ours.rejected == () and ours.blunders == ()
    rms, K, dist, _, _, std, _, _ = cv2.calibrateCameraExtended(
        obj, [p.reshape(-1, 1, 2) for p in img], size, None, None, criteria=CRIT)
    np.testing.assert_allclose(ours.values[:4], ours_vector(K, dist.ravel(), 4), atol=1e-6)
    np.testing.assert_allclose(ours.values[4:], dist.ravel(), atol=1e-8)
    assert ours.rms == pytest.approx(rms, rel=1e-10)
    np.testing.assert_allclose(ours.std, std.ravel()[:9], rtol=1e-5)


def test_shared_lm_reaches_optimistix_dense_minimum(views, cal):
    """The bundle adjustment on the shared Levenberg-Marquardt loop (Schur-reduced steps) and
    optimistix's dense Levenberg-Marquardt on the whole stacked problem, from the same start
    (OpenCV's initial camera matrix, IPPE poses), reach the same minimum."""
    import jax
    import jax.numpy as jnp
    import optimistix as optx

    from jaxresect.calibration.adjustment import BoardViews, residuals_all

    obj, img, size = views.object_points, views.image_points, views.image_size
    m = cal.model
    K0 = cv2.initCameraMatrix2D([o.astype(np.float32) for o in obj],
                                [i.astype(np.float32).reshape(-1, 1, 2) for i in img], size, 1.0)
    s, L = float(K0[0, 0]), float(np.ptp(obj[0][:, :2], 0).max())
    poses = np.array([np.r_[r.ravel(), t.ravel() / L] for r, t in
                      (cv2.solvePnP(o, i, K0, None, flags=cv2.SOLVEPNP_IPPE)[1:]
                       for o, i in zip(obj, img))])
    n = obj[0].shape[0]
    bv = BoardViews(points=jnp.asarray(np.stack(obj)), observed=jnp.asarray(np.stack(img)),
                    weights=jnp.ones((len(obj), n)), active=jnp.ones(len(obj), bool),
                    scale=jnp.asarray(s), length=jnp.asarray(L))
    z0 = jnp.asarray(m.pack(np.r_[K0[0, 0], K0[1, 1], K0[0, 2], K0[1, 2], np.zeros(5)], s))
    fn = lambda y, _: residuals_all(m, y[0], y[1], bv)  # noqa: E731
    solver = optx.LevenbergMarquardt(rtol=1e-12, atol=1e-12)
    value = jax.jit(lambda y: optx.least_squares(fn, solver, y, None, max_steps=300,
                                                 throw=False).value)((z0, jnp.asarray(poses)))
    dense = np.asarray(m.expand(value[0], s))
    np.testing.assert_allclose(dense[:4], cal.values[:4], rtol=0, atol=2e-6)
    np.testing.assert_allclose(dense[4:], cal.values[4:], rtol=0, atol=2e-9)
