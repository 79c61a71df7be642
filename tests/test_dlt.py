"""DLT initial values: exact recovery, stability under noise, planar targets, degenerate cases."""

import cv2
import jax.numpy as jnp
import numpy as np
import pytest

import jaxresect as jr
from jaxresect import Camera, Status
from jaxresect.rotations import so3_exp

from conftest import random_frame

K = np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]])
IDEAL = Camera.from_opencv(K, None, (640, 480))
LENS = Camera.from_opencv(K, [-0.3, 0.12, 0.001, -0.002, -0.02], (640, 480))


def rot_err_deg(r1, r2):
    R = np.asarray(so3_exp(jnp.asarray(r1))).T @ cv2.Rodrigues(np.asarray(r2))[0]
    return np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


def test_dlt_exact_recovery_noise_free(rng):
    for _ in range(10):
        X, rvec, tvec = random_frame(rng, n=8)
        uv = np.asarray(IDEAL.project(X, rvec, tvec))
        res = jr.solve_dlt(X, uv)
        assert int(res.status) == Status.OK
        np.testing.assert_allclose(np.asarray(res.K), K, atol=1e-6)
        np.testing.assert_allclose(np.asarray(so3_exp(res.rvec)), cv2.Rodrigues(rvec)[0],
                                   atol=1e-8)
        np.testing.assert_allclose(np.asarray(res.tvec), tvec, atol=1e-8)
        C = -cv2.Rodrigues(rvec)[0].T @ tvec
        np.testing.assert_allclose(np.asarray(res.X0), C, atol=1e-8)
        f, x0, y0 = res.interior(IDEAL)
        assert abs(float(f) - 800) < 1e-6 and abs(float(x0)) < 1e-6 and abs(float(y0)) < 1e-6
        # the eleven coefficients reproduce the image points
        L = np.asarray(res.L)
        Xh = np.c_[X, np.ones(len(X))]
        den = Xh[:, :3] @ L[8:11] + 1
        np.testing.assert_allclose(np.c_[Xh @ L[0:4], Xh @ L[4:8]] / den[:, None], uv, atol=1e-6)


@pytest.mark.parametrize("planar", [False, True])
def test_initial_pose_exact_with_distortion(rng, planar):
    for _ in range(10):
        X, rvec, tvec = random_frame(rng, n=10, planar=planar)
        uv = np.asarray(LENS.project(X, rvec, tvec))
        r, t, status, is_planar = jr.initial_pose(LENS, X, uv)
        assert int(status) == Status.OK and bool(is_planar) == planar
        np.testing.assert_allclose(np.asarray(so3_exp(r)), cv2.Rodrigues(rvec)[0], atol=1e-8)
        np.testing.assert_allclose(np.asarray(t), tvec, atol=1e-8)


@pytest.mark.parametrize("planar", [False, True])
def test_initial_pose_stable_under_noise(rng, planar):
    errs, terrs = [], []
    for _ in range(40):
        X, rvec, tvec = random_frame(rng, n=12, planar=planar)
        uv = np.asarray(LENS.project(X, rvec, tvec)) + rng.normal(0, 1.0, (12, 2))
        r, t, status, _ = jr.initial_pose(LENS, X, uv)
        assert int(status) == Status.OK
        errs.append(rot_err_deg(r, rvec))
        depth = np.mean((X @ cv2.Rodrigues(rvec)[0].T + tvec)[:, 2])
        terrs.append(np.linalg.norm(np.asarray(t) - tvec) / depth)
    # a good start for the adjustment: a degree or two, a few percent of the distance
    assert np.median(errs) < 1.0 and np.max(errs) < 10.0
    assert np.median(terrs) < 0.02 and np.max(terrs) < 0.1


def test_batched_equals_single_and_status_codes(rng):
    frames = [random_frame(rng, n=8) for _ in range(4)]
    uv = np.stack([np.asarray(LENS.project(X, r, t)) for X, r, t in frames])
    vis = np.ones((4, 8), bool)
    vis[1, 3:] = False          # 3 points left: too few
    uv[2, 0, 0] = np.nan        # a NaN point counts as not visible: 7 left, fine
    X_collinear = np.c_[np.linspace(0, 1, 8), np.linspace(0, 2, 8), np.linspace(1, 3, 8)]
    Xb = np.stack([frames[0][0], frames[1][0], frames[2][0], X_collinear])
    r, t, status, _ = jr.initial_pose(LENS, Xb, uv, visible=vis)
    assert [int(s) for s in status] == [Status.OK, Status.TOO_FEW_POINTS, Status.OK,
                                        Status.DEGENERATE_GEOMETRY]
    for i in (0, 2):
        rs, ts, _, _ = jr.initial_pose(LENS, Xb[i], uv[i])
        np.testing.assert_allclose(np.asarray(r[i]), np.asarray(rs), atol=1e-12)
        np.testing.assert_allclose(np.asarray(t[i]), np.asarray(ts), atol=1e-12)
    # frame 0 is unaffected by the bad frames around it
    np.testing.assert_allclose(np.asarray(so3_exp(r[0])), cv2.Rodrigues(frames[0][1])[0],
                               atol=1e-8)


def test_degenerate_inputs_raise_clear_errors(rng):
    X, rvec, tvec = random_frame(rng, n=8)
    uv = np.asarray(IDEAL.project(X, rvec, tvec))
    with pytest.raises(ValueError, match="at least 6"):
        jr.solve_dlt(X[:5], uv[:5])
    Xp = X.copy()
    Xp[:, 2] = 0.0
    with pytest.raises(ValueError, match="coplanar"):
        jr.solve_dlt(Xp, uv)
    Xl = np.c_[np.arange(8.0), 2 * np.arange(8.0), np.ones(8)]
    with pytest.raises(ValueError, match="collinear"):
        jr.solve_dlt(Xl, uv)
    with pytest.raises(ValueError, match="degenerate geometry"):
        jr.initial_pose(IDEAL, Xl, uv)
    with pytest.raises(ValueError, match="argument 'image_points'"):
        jr.solve_dlt(X, uv[:, :1])
    with pytest.raises(ValueError, match="argument 'object_points'"):
        jr.solve_dlt(X[:6], uv)
    with pytest.raises(ValueError, match="argument 'object_points': non-finite"):
        jr.solve_dlt(np.where(np.arange(8)[:, None] == 2, np.nan, X), uv)


def test_planar_detection_uses_singular_values(rng):
    X, rvec, tvec = random_frame(rng, n=10, planar=True)
    # a slightly non-flat "plane" (1 mm on a 4 m board) still counts as planar ...
    Xn = X + np.c_[np.zeros((10, 2)), rng.normal(0, 1e-3, 10)]
    uv = np.asarray(IDEAL.project(Xn, rvec, tvec))
    *_, planar = jr.initial_pose(IDEAL, Xn, uv)
    assert bool(planar)
    # ... a box is not
    Xb, rb, tb = random_frame(rng, n=10)
    *_, planar = jr.initial_pose(IDEAL, Xb, np.asarray(IDEAL.project(Xb, rb, tb)))
    assert not bool(planar)


def test_epnp_normal_matrix_from_moments_equals_dense_rows_and_pose_is_exact(rng):
    # EPnP's 12x12 M^T M from four 4x4 moment matrices against the dense sum over its rows,
    # and the noise-free pose against OpenCV's (both exact)
    from jaxresect.resection.starts import epnp

    for _ in range(5):
        X, rvec, tvec = random_frame(rng, n=10)
        uv = np.asarray(IDEAL.project(X, rvec, tvec))
        xn = (uv - K[:2, 2]) / np.diag(K)[:2]
        w = np.r_[np.ones(9), 0.0]
        alpha = rng.uniform(-1, 1, (10, 4))
        rows = np.concatenate([
            np.stack([alpha, 0 * alpha, -alpha * xn[:, :1]], -1).reshape(-1, 12),
            np.stack([0 * alpha, alpha, -alpha * xn[:, 1:]], -1).reshape(-1, 12)])
        dense = rows.T @ (np.r_[w, w][:, None] * rows)
        got = epnp._normal_matrix(jnp.asarray(alpha), jnp.asarray(xn[:, 0]),
                                  jnp.asarray(xn[:, 1]), jnp.asarray(w))
        np.testing.assert_allclose(np.asarray(got), dense, rtol=0, atol=1e-12 * np.abs(dense).max())
        R, t = epnp.epnp_pose(jnp.asarray(X), jnp.asarray(xn), jnp.ones(10))
        ok, rv, tv = cv2.solvePnP(X, uv, K, None, flags=cv2.SOLVEPNP_EPNP)
        # reached: 1.5e-13
        np.testing.assert_allclose(np.asarray(R), cv2.Rodrigues(rv)[0], atol=1e-11)
        np.testing.assert_allclose(np.asarray(t), tv.ravel(), atol=1e-11)
