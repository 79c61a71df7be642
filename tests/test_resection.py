"""Whole-video space resection against OpenCV, status codes, precision, modes, gradients.

Frame counts are chosen so that most tests share one compiled solver (a bucket of 512 frames).
"""

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxresect as jr
from jaxresect import Status

K = np.array([[800.0, 0, 320], [0, 805.0, 240], [0, 0, 1]])
DIST = np.array([-0.22, 0.06, 0.001, -0.0015, -0.01])
CAM = jr.Camera.from_opencv(K, DIST, (640, 480))
F = 400  # -> one 512-frame bucket for every test on SCENE


def make_targets(rng):
    """12 non-coplanar targets: 6 on a line (a degenerate subset), 6 spread in a box."""
    line = np.c_[np.linspace(-1.5, 1.5, 6), np.linspace(-1, 1, 6), np.linspace(-0.5, 0.5, 6)]
    box = rng.uniform(-1.5, 1.5, (6, 3))
    return np.vstack([line, box])


def random_poses(rng, n):
    """Object -> camera poses with the targets 5-7 m in front."""
    rv = rng.normal(0, 0.25, (n, 3))
    tv = np.c_[rng.uniform(-0.3, 0.3, (n, 2)), rng.uniform(5, 7, n)]
    return rv, tv


def project(X, rv, tv):
    return np.stack([cv2.projectPoints(X, r, t, K, DIST)[0][:, 0] for r, t in zip(rv, tv)])


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(7)
    X = make_targets(rng)
    rv, tv = random_poses(rng, F)
    uv = project(X, rv, tv) + rng.normal(0, 0.5, (F, 12, 2))
    return X, rv, tv, uv


@pytest.fixture(scope="module")
def solved(scene):
    X, rv, tv, uv = scene
    return jr.resect(CAM, X, uv)


def opencv_best(X, uv, flags=(cv2.SOLVEPNP_ITERATIVE,)):
    best = None
    for flag in flags:
        ok, r, t = cv2.solvePnP(X, uv, K, DIST, flags=flag)
        if not ok:
            continue
        r, t = cv2.solvePnPRefineLM(X, uv, K, DIST, r, t)
        cost = np.sum((cv2.projectPoints(X, r, t, K, DIST)[0][:, 0] - uv) ** 2)
        if best is None or cost < best[0]:
            best = (cost, r.ravel(), t.ravel())
    return best


def test_matches_opencv_solvepnp_refined(scene, solved):
    X, rv, tv, uv = scene
    rvec, tvec = (np.asarray(a) for a in solved.to_opencv())
    assert np.all(np.asarray(solved.status) == Status.OK)
    for i in range(0, F, 20):
        cost, r, t = opencv_best(X, uv[i])
        np.testing.assert_allclose(cv2.Rodrigues(rvec[i])[0], cv2.Rodrigues(r)[0], atol=2e-7)
        np.testing.assert_allclose(tvec[i], t, atol=2e-6)
        assert np.sum(np.asarray(solved.residuals[i]) ** 2) <= cost * (1 + 1e-9) + 1e-9
    # the residuals are observed - model in image pixels, as cv2.projectPoints would give
    i = 3
    model = cv2.projectPoints(X, rvec[i], tvec[i], K, DIST)[0][:, 0]
    np.testing.assert_allclose(np.asarray(solved.residuals[i]), uv[i] - model, atol=1e-9)
    np.testing.assert_allclose(float(solved.rms_px[i]),
                               np.sqrt(np.mean(np.sum((uv[i] - model) ** 2, -1))), rtol=1e-9)


def test_photogrammetric_parameters_and_report(scene, solved):
    X, rv, tv, uv = scene
    R = np.asarray(solved.R)
    X0 = np.asarray(solved.X0)
    np.testing.assert_allclose(np.einsum("fij,fj->fi", R, X0) + np.asarray(solved.t), 0,
                               atol=1e-9)
    M = np.asarray(jr.rotations.opk_to_matrix(solved.opk))
    np.testing.assert_allclose(M, np.diag([1, -1, -1]) @ R, atol=1e-9)
    np.testing.assert_allclose(np.asarray(solved.interior)[:, 0], K[0, 0])
    assert np.all(np.asarray(solved.redundancy) == 2 * 12 - 6)
    assert np.all(np.asarray(solved.n_points) == 12)
    s0 = np.asarray(solved.sigma0)
    assert 0.4 < np.median(s0) < 0.6  # the simulated noise is 0.5 px
    cov = np.asarray(solved.covariance)
    assert np.allclose(cov[:, 6:, :], 0) and np.all(np.linalg.eigvalsh(cov[:, :6, :6]) > 0)


def test_bad_frames_get_codes_and_do_not_disturb_others(scene, solved):
    X, rv, tv, uv = scene
    bad = uv.copy()
    bad[10, 3:] = np.nan                 # 3 visible targets
    bad[11] = np.nan                     # nothing visible
    bad[12, 6:] = np.nan                 # only the 6 collinear targets
    vis = np.ones((F, 12), bool)
    vis[13, :5] = False                  # 7 visible: fine
    res = jr.resect(CAM, X, bad, visible=vis)
    status = np.asarray(res.status)
    assert status[10] == Status.TOO_FEW_POINTS
    assert status[11] == Status.NO_OBSERVATIONS
    assert status[12] == Status.DEGENERATE_GEOMETRY
    assert status[13] == Status.OK and int(res.n_points[13]) == 7
    assert np.all(np.isnan(np.asarray(res.residuals[13, :5])))
    others = np.setdiff1d(np.arange(F), [10, 11, 12, 13])
    np.testing.assert_allclose(np.asarray(res.R)[others], np.asarray(solved.R)[others],
                               atol=1e-12)
    np.testing.assert_allclose(np.asarray(res.t)[others], np.asarray(solved.t)[others],
                               atol=1e-12)
    # invalid frames have no numbers in the motion table
    m = res.motion()
    assert np.all(np.isnan(np.asarray(m.values)[[10, 11, 12]]))
    assert np.all(np.isfinite(np.asarray(m.values)[others]))


def test_uncertainties_are_honest_on_a_static_scene():
    rng = np.random.default_rng(11)
    X = make_targets(rng)
    rv, tv = random_poses(rng, 1)
    uv = project(X, rv, tv)[0] + rng.normal(0, 1.0, (F, 12, 2))
    res = jr.resect(CAM, X, uv)
    assert np.all(np.asarray(res.status) == Status.OK)
    m = res.motion(reference=(rv[0], tv[0]))
    spread = np.std(np.asarray(m.values), axis=0)
    reported = np.mean(np.asarray(m.sigmas), axis=0)
    np.testing.assert_array_less(np.abs(spread / reported - 1), 0.10)
    # and for the nine photogrammetric parameters of the exterior orientation
    spread = np.std(np.asarray(res.parameters)[:, :6], axis=0)
    reported = np.mean(np.asarray(res.parameter_sigmas)[:, :6], axis=0)
    np.testing.assert_array_less(np.abs(spread / reported - 1), 0.10)


def test_six_dof_against_known_motion():
    rng = np.random.default_rng(5)
    X = make_targets(rng)
    R_ref = cv2.Rodrigues(np.array([0.2, -0.1, 0.05]))[0]
    t_ref = np.array([0.1, -0.2, 6.0])
    rpy = np.radians(rng.uniform(-3, 3, (F, 3)))
    d = rng.uniform(-0.2, 0.2, (F, 3))
    p0 = np.array([0.3, -0.2, 0.5])
    R_rel = np.asarray(jr.rotations.rpy_to_matrix(jnp.asarray(rpy)))
    R = R_ref @ R_rel
    t = np.einsum("ij,fj->fi", R_ref, d) + t_ref
    rv = np.stack([cv2.Rodrigues(r)[0].ravel() for r in R])
    uv = project(X, rv, t)
    res = jr.resect(CAM, X, uv)
    m = res.motion(reference=(cv2.Rodrigues(R_ref)[0].ravel(), t_ref), origin=p0)
    want_pos = d + np.einsum("fij,j->fi", R_rel, p0) - p0
    np.testing.assert_allclose(np.asarray(m.values)[:, :3], want_pos, atol=1e-7)
    np.testing.assert_allclose(np.asarray(m.values)[:, 3:], np.degrees(rpy), atol=1e-5)
    # default reference: the first valid frame, which then has zero motion and zero sigma
    m0 = res.motion()
    assert m0.reference == 0
    np.testing.assert_allclose(np.asarray(m0.values)[0], 0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(m0.sigmas)[0], 0, atol=1e-12)
    with pytest.raises(ValueError, match="argument 'reference'"):
        res.motion(reference=10_000)


@pytest.mark.slow
def test_motion_derivatives_wrt_origin():
    """Issue 20: ``Motion`` w.r.t. ``origin``: the position's Jacobian is ``R_rel - I`` (closed
    form), the angles do not move, and the sigmas' gradient matches central differences."""
    from conftest import central_difference

    rng = np.random.default_rng(5)
    X = make_targets(rng)
    rv, tv = random_poses(rng, 6)
    uv = project(X, rv, tv)
    res = jr.resect(CAM, X, uv + rng.normal(0, 0.3, uv.shape))
    p0 = np.array([0.3, -0.2, 0.5])
    J = np.asarray(jax.jacfwd(lambda o: res.motion(origin=o).values)(jnp.asarray(p0)))
    R = np.asarray(res.R)
    R_rel = np.einsum("ji,fjk->fik", R[0], R)
    np.testing.assert_allclose(J[:, :3], R_rel - np.eye(3), atol=1e-12)
    np.testing.assert_array_equal(J[:, 3:], 0.0)

    def heave_sigma(o):
        return res.motion(origin=o).sigmas[-1, 2]

    g = np.asarray(jax.grad(heave_sigma)(jnp.asarray(p0)))
    fd = central_difference(heave_sigma, p0, h=1e-6)
    # measured 2.7e-10 relative (central differences' own error)
    assert np.max(np.abs(g - fd)) < 3e-9 * np.max(np.abs(fd)), (g, fd)
    assert np.max(np.abs(fd)) > 1e-6                  # the sigma does depend on the origin


@pytest.mark.slow
def test_self_calibrating_resection_recovers_interior():
    rng = np.random.default_rng(9)
    X = rng.uniform(-1.5, 1.5, (14, 3))
    rv, tv = random_poses(rng, 6)
    truth = jr.Camera.from_opencv(np.array([[830.0, 0, 326.0], [0, 830.0 * 805 / 800, 236.0],
                                            [0, 0, 1]]), DIST)
    uv = np.stack([np.asarray(truth.project(X, r, t)) for r, t in zip(rv, tv)])
    res = jr.resect(CAM, X, uv, options=jr.AdjustmentOptions(interior="free"))
    assert np.all(np.asarray(res.status) == Status.OK)
    f, x0, y0 = (np.asarray(res.interior)[:, i] for i in range(3))
    np.testing.assert_allclose(f, 830.0, atol=1e-3)
    np.testing.assert_allclose(x0, 6.0, atol=1e-3)     # cx 326 = 320 + x0
    np.testing.assert_allclose(y0, 4.0, atol=1e-3)     # cy 236 = 240 - y0 (y up)
    assert np.all(np.asarray(res.redundancy) == 2 * 14 - 9)
    assert np.all(np.asarray(res.parameter_sigmas)[:, 6:] > 0)
    # the old name still answers, with a warning that names the new one
    with pytest.warns(DeprecationWarning, match="Resection.parameter_sigmas"):
        old = res.sigmas
    np.testing.assert_array_equal(np.asarray(old), np.asarray(res.parameter_sigmas))


@pytest.mark.slow
def test_fixed_angle_and_given_start():
    rng = np.random.default_rng(13)
    X = make_targets(rng)
    rv, tv = random_poses(rng, 6)
    uv = project(X, rv, tv)
    res = jr.resect(CAM, X, uv, init=(rv, tv), options=jr.AdjustmentOptions(fix=("kappa",)))
    np.testing.assert_allclose(np.asarray(res.t), tv, atol=1e-7)
    assert np.all(np.asarray(res.parameter_sigmas)[:, 5] < 1e-12)  # kappa held: no variance
    with pytest.raises(ValueError, match="argument 'fix': unknown parameter"):
        jr.resect(CAM, X, uv, options=jr.AdjustmentOptions(fix=("theta",)))


def _front_cost(X, uv, r, t):
    """Reprojection cost (px^2) of an OpenCV pose; inf when a point is behind the camera."""
    R = cv2.Rodrigues(np.asarray(r, float))[0]
    if np.any((X @ R.T + np.ravel(t))[:, 2] <= 0):
        return np.inf
    return float(np.sum((cv2.projectPoints(X, np.asarray(r, float), np.asarray(t, float), K,
                                           DIST)[0][:, 0] - uv) ** 2))


@pytest.mark.slow
def test_few_points_and_much_noise_lose_no_frame_behind_the_camera():
    """Six targets off the optical axis, 4 px of noise (the PnP benchmark's uncentred case):
    the DLT and EPnP both end behind the camera on about a quarter of the frames; the rotation
    search (jaxresect.resection.starts.rotation_search) finds every frame's best minimum, no higher
    than the
    best of OpenCV's refined ITERATIVE, SQPNP and EPNP."""
    from jaxresect.resection import AdjustmentOptions

    from conftest import random_frame

    rng = np.random.default_rng(0)
    frames = [random_frame(rng, n=6, box=((1, 1, 4), (2, 2, 8))) for _ in range(100)]
    X = np.stack([f[0] for f in frames])
    uv = np.stack([cv2.projectPoints(f[0], f[1], f[2], K, DIST)[0][:, 0] for f in frames])
    uv = uv + rng.normal(0, 4.0, uv.shape)
    best = []
    for k in range(len(X)):
        costs = [np.inf]
        for flag in (cv2.SOLVEPNP_ITERATIVE, cv2.SOLVEPNP_SQPNP, cv2.SOLVEPNP_EPNP):
            ok, r, t = cv2.solvePnP(X[k], uv[k], K, DIST, flags=flag)
            if ok:
                r, t = cv2.solvePnPRefineLM(X[k], uv[k], K, DIST, r, t)
                costs.append(_front_cost(X[k], uv[k], r, t))
        best.append(min(costs))
    best = np.array(best)
    assert np.all(np.isfinite(best))

    def excess(res):
        rv, tv = (np.asarray(a) for a in res.to_opencv())
        c = np.array([_front_cost(X[k], uv[k], rv[k], tv[k]) if res.status[k] == Status.OK
                      else np.inf for k in range(len(X))])
        return c > best * (1 + 1e-6)

    without = jr.resect(CAM, X, uv, sigma_px=4.0, options=AdjustmentOptions(search=False))
    lost = np.asarray(without.status) == Status.BEHIND_CAMERA
    assert lost.sum() >= 10 and excess(without).sum() >= lost.sum()   # the scene is hard
    res = jr.resect(CAM, X, uv, sigma_px=4.0)
    np.testing.assert_array_equal(np.asarray(res.status), Status.OK)
    assert not np.any(excess(res))



@pytest.mark.slow
def test_second_start_near_the_first_minimum_is_skipped():
    """A narrow 3D field (12 targets in 2 x 2 x 0.6 m at 8 m, f = 800 px, 1 px): the DLT and
    EPnP both start a few degrees off the one minimum, often more than ``same_deg`` apart.
    Where the second start lies within ``near_deg`` of the first one's minimum it is not
    refined: here a third of the frames refined it, a third fewer do now (the benchmark's
    smooth video: 22 % -> 11 %), and every frame ends at the minimum that refining it too
    reaches (``near_deg=0``), within the adjustment's bound (2e-8 of the objective)."""
    from jaxresect.resection import AdjustmentOptions

    rng = np.random.default_rng(3)
    F = 200
    Kn = np.array([[800.0, 0, 640.0], [0, 800.0, 360.0], [0, 0, 1]])
    cam = jr.Camera(800.0, 800.0, 640.0, 360.0, np.zeros(5), width=1280, height=720)
    X = np.c_[rng.uniform(-1, 1, (12, 2)), rng.uniform(-0.3, 0.3, 12)]
    rv = np.array([0.3, -0.2, 0.1]) + rng.normal(0, 0.05, (F, 3))
    tv = np.c_[rng.normal(0, 0.2, (F, 2)), 8.0 + rng.normal(0, 0.3, F)]
    uv = np.stack([cv2.projectPoints(X, r, t, Kn, None)[0][:, 0] for r, t in zip(rv, tv)])
    uv = uv + rng.normal(0, 1.0, uv.shape)
    every = jr.resect(cam, X, uv, options=AdjustmentOptions(near_deg=0.0))
    res = jr.resect(cam, X, uv)
    np.testing.assert_array_equal(np.asarray(res.status), Status.OK)
    np.testing.assert_array_equal(np.asarray(every.status), Status.OK)
    before = np.mean(np.asarray(every.starts) > 1)
    after = np.mean(np.asarray(res.starts) > 1)
    assert before > 0.25 and after < 0.8 * before, (before, after)   # 0.34 -> 0.23
    # the same minimum (reached: 1.5e-9 of the objective, 4e-7 m)
    obj, obj_every = np.asarray(res.rms_px) ** 2, np.asarray(every.rms_px) ** 2
    assert np.max(np.abs(obj - obj_every) / obj_every) < 2e-8
    np.testing.assert_allclose(np.asarray(res.t), np.asarray(every.t), atol=5e-6)


@pytest.mark.slow
def test_robust_loss_rejects_blunders(scene, solved):
    X, rv, tv, uv = scene
    blunder = uv[:16].copy()
    blunder[:, 8] += np.array([30.0, -20.0])
    plain = jr.resect(CAM, X, blunder)
    robust = jr.resect(CAM, X, blunder, options=jr.AdjustmentOptions(robust="cauchy"))
    assert np.all(np.asarray(robust.outliers)[:, 8])
    assert np.asarray(robust.outliers).sum() == 16
    assert np.all(np.asarray(robust.n_points) == 11)
    clean = np.asarray(solved.t)[:16]
    err_r = np.abs(np.asarray(robust.t) - clean).max()
    err_p = np.abs(np.asarray(plain.t) - clean).max()
    assert err_r < 0.1 * err_p
    # the blunder's residual is still reported
    assert np.all(np.linalg.norm(np.asarray(robust.residuals)[:, 8], axis=-1) > 20)


def test_planar_targets_and_a_real_chessboard_image():
    # render a chessboard photograph with OpenCV and detect its corners
    cols, rows, sq = 9, 6, 0.05
    board = np.full(((rows + 1) * 60 + 120, (cols + 1) * 60 + 120), 255, np.uint8)
    for i in range(rows + 1):
        for j in range(cols + 1):
            if (i + j) % 2 == 0:
                board[60 + i * 60:120 + i * 60, 60 + j * 60:120 + j * 60] = 0
    obj = np.array([[j * sq, i * sq, 0.0] for i in range(rows) for j in range(cols)])
    # board pixel (60 + 60 (j + 1), 60 + 60 (i + 1)) is object corner (j sq, i sq)
    src = np.float32([[120, 120], [120 + 60 * (cols - 1), 120], [120, 120 + 60 * (rows - 1)],
                      [120 + 60 * (cols - 1), 120 + 60 * (rows - 1)]])
    Kc = np.array([[700.0, 0, 319.5], [0, 700.0, 239.5], [0, 0, 1]])
    rvec, tvec = np.array([0.3, -0.35, 0.1]), np.array([-0.2, -0.12, 0.9])
    dst = cv2.projectPoints(obj[[0, cols - 1, (rows - 1) * cols, rows * cols - 1]], rvec, tvec,
                            Kc, None)[0][:, 0].astype(np.float32)
    H = cv2.getPerspectiveTransform(src, dst)
    img = cv2.warpPerspective(board, H, (640, 480), flags=cv2.INTER_LINEAR,
                              borderValue=200)
    img = cv2.GaussianBlur(img, (3, 3), 0.7)
    ok, corners = cv2.findChessboardCorners(img, (cols, rows))
    assert ok
    corners = cv2.cornerSubPix(img, corners, (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4))
    corners = np.asarray(corners, np.float64).reshape(-1, 2)
    if np.linalg.norm(corners[0] - dst[0]) > np.linalg.norm(corners[-1] - dst[0]):
        corners = corners[::-1]
    cam = jr.Camera.from_opencv(Kc, None, (640, 480))
    res = jr.resect(cam, obj, corners)
    assert int(res.status[0]) == Status.OK and bool(res.planar[0])
    ok, r_cv, t_cv = cv2.solvePnP(obj, corners, Kc, None, flags=cv2.SOLVEPNP_IPPE)
    r_cv, t_cv = cv2.solvePnPRefineLM(obj, corners, Kc, None, r_cv, t_cv)
    r, t = (np.asarray(a)[0] for a in res.to_opencv())
    np.testing.assert_allclose(cv2.Rodrigues(r)[0], cv2.Rodrigues(r_cv)[0], atol=1e-6)
    np.testing.assert_allclose(t, t_cv.ravel(), atol=1e-6)
    # and close to the truth used to render it (sub-pixel corners)
    np.testing.assert_allclose(t, tvec, atol=5e-3)
    assert float(res.rms_px[0]) < 0.2


@pytest.mark.slow
def test_gradients_of_six_dof_wrt_targets_match_finite_differences():
    rng = np.random.default_rng(17)
    X = make_targets(rng)
    rv, tv = random_poses(rng, 2)
    uv = project(X, rv, tv) + rng.normal(0, 0.3, (2, 12, 2))

    def heave(Xflat):
        res = jr.resect(CAM, Xflat.reshape(12, 3), uv, options=jr.AdjustmentOptions(tol=1e-7))
        return res.motion().values[1, 2]

    x = jnp.asarray(X.ravel())
    g = np.asarray(jax.grad(heave)(x))
    assert np.all(np.isfinite(g)) and np.abs(g).max() > 1e-3
    for seed in (0, 1):  # directional derivatives against central differences
        v = np.random.default_rng(seed).normal(size=x.shape)
        h = 1e-5
        fd = (float(heave(x + h * v)) - float(heave(x - h * v))) / (2 * h)
        np.testing.assert_allclose(g @ v, fd, rtol=1e-4, atol=1e-7)


def test_bad_arguments_name_the_argument(scene):
    X, rv, tv, uv = scene
    with pytest.raises(ValueError, match="argument '(object|image)_points'"):
        jr.resect(CAM, X[:5], uv[:4])
    with pytest.raises(ValueError, match="argument 'image_points'"):
        jr.resect(CAM, X, uv[:4, :, :1])
    with pytest.raises(ValueError, match="argument 'interior'"):
        jr.resect(CAM, X, uv[:4], options=jr.AdjustmentOptions(interior="auto"))
    with pytest.raises(ValueError, match="argument 'robust'"):
        jr.resect(CAM, X, uv[:4], options=jr.AdjustmentOptions(robust="tukey"))
    with pytest.raises(ValueError, match="argument 'camera'"):
        jr.resect(K, X, uv[:4])
    with pytest.raises(ValueError, match="argument 'object_points': non-finite"):
        jr.resect(CAM, np.where(np.arange(12)[:, None] == 1, np.inf, X), uv[:4])
