"""The 6DOF uncertainty budget: its sensitivities against finite differences through OpenCV's
own PnP solver (cv2.solvePnPRefineLM), re-solved with perturbed intrinsics and targets."""

import cv2
import numpy as np
import pytest

import jaxresect as jr
from jaxresect.budget import uncertainty_budget
from jaxresect.calibration.synthetic import DEFAULT_DIST, DEFAULT_K
from jaxresect.motion import sixdof
from jaxresect.synthetic import sixdof_to_pose

NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


@pytest.fixture(scope="module")
def video():
    rng = np.random.default_rng(4)
    X = rng.uniform(-1, 1, (8, 3)) * np.array([3.0, 1.0, 0.75])
    R0 = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    six = np.zeros((5, 6))
    six[1:] = rng.normal(size=(4, 6)) * np.array([0.2, 0.1, 0.3, 0.05, 0.04, 0.06])
    rv, tv = sixdof_to_pose(six, cv2.Rodrigues(R0)[0].ravel(), np.array([0.0, 0.0, 12.0]))
    obs = np.stack([cv2.projectPoints(X, r, t, DEFAULT_K, DEFAULT_DIST)[0].reshape(-1, 2)
                    for r, t in zip(rv, tv)])
    cam = jr.Camera.from_opencv(DEFAULT_K, DEFAULT_DIST, (1280, 720))
    # the poses from OpenCV (the budget takes jr.resect's R, t, status, or these)
    R = np.stack([cv2.Rodrigues(r)[0] for r in rv])
    R, t = zip(*(solve(X, o, DEFAULT_K, DEFAULT_DIST, Ri, ti) for o, Ri, ti in zip(obs, R, tv)))
    return cam, X, obs, (np.array(R), np.array(t), np.zeros(len(R), int))


def solve(X, uv, K, dist, R, t):
    """cv2.solvePnPRefineLM from a start; returns (R, t)."""
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)
    rv = cv2.Rodrigues(np.asarray(R, float))[0]
    tv = np.asarray(t, float).reshape(3, 1).copy()
    rv, tv = cv2.solvePnPRefineLM(X, uv, K, dist, rv, tv, criteria=crit)
    return cv2.Rodrigues(rv)[0], tv.ravel()


def opencv_sixdof(theta, X, obs, res):
    """Every frame re-solved by cv2.solvePnP + solvePnPRefineLM with intrinsics ``theta``; the
    6DOF relative to frame 0."""
    K = np.array([[theta[0], 0, theta[2]], [0, theta[1], theta[3]], [0, 0, 1]])
    R, t = zip(*(solve(X, obs[k], K, theta[4:], res[0][k], res[1][k])
                 for k in range(obs.shape[0])))
    return np.array([np.asarray(sixdof(R[k], t[k], R[0], t[0], np.zeros(3)))
                     for k in range(len(R))])


def test_sensitivities_match_finite_differences_through_opencv(video):
    cam, X, obs, res = video
    cov = np.diag(np.r_[0.5, 0.5, 0.6, 0.5, 1e-3, 2e-3, 1e-4, 1e-4, 2e-3] ** 2)
    b = uncertainty_budget(cam, X, obs, res, intrinsics_cov=cov,
                           target_sigmas=np.full((8, 3), 0.002))
    theta = np.r_[DEFAULT_K[0, 0], DEFAULT_K[1, 1], DEFAULT_K[0, 2], DEFAULT_K[1, 2],
                  DEFAULT_DIST]
    for j, h in ((0, 0.005), (2, 0.05), (4, 1e-5), (6, 1e-6)):
        e = np.zeros(9)
        e[j] = h
        fd = (opencv_sixdof(theta + e, X, obs, res) - opencv_sixdof(theta - e, X, obs, res)) / (
            2 * h)
        scale = np.abs(fd).max(0) + 1e-12
        # both sides are evaluated at converged poses (LM to 3e-3 px, OpenCV's refinement):
        # measured up to 1.2e-4 of the scale (p1's finite difference, h = 1e-5)
        np.testing.assert_allclose(b.sens_intrinsics[:, :, j] / scale, fd / scale, atol=2e-4,
                                   err_msg=NAMES[j])
    # target coordinates: target 3 in Z, target 5 in X
    for i, axis in ((3, 2), (5, 0)):
        h = 1e-5
        Xp, Xm = X.copy(), X.copy()
        Xp[i, axis] += h
        Xm[i, axis] -= h
        fd = (opencv_sixdof(theta, Xp, obs, res) - opencv_sixdof(theta, Xm, obs, res)) / (2 * h)
        scale = np.abs(fd).max(0) + 1e-12
        # (measured up to 1.15e-4 of the scale, as for the intrinsics)
        np.testing.assert_allclose(b.sens_targets[:, :, 3 * i + axis] / scale, fd / scale,
                                   atol=2e-4)
    # the reference frame carries no systematic error; the parts add in quadrature
    assert np.all(b.sigma_systematic[0] == 0)
    np.testing.assert_allclose(b.sigma_systematic ** 2,
                               b.sigma_intrinsics ** 2 + b.sigma_targets ** 2, rtol=1e-12)
    # the pixel part is the frames' own covariance through jr.motion.relative_motion
    cov = np.tile(np.diag([1e-6, 2e-6, 1e-6, 1e-6, 4e-6, 1e-5]), (5, 1, 1))
    b2 = uncertainty_budget(cam, X, obs, (*res, cov), intrinsics_cov=np.zeros((9, 9)),
                            target_sigmas=np.full((8, 3), 0.002))
    np.testing.assert_allclose(b2.sigma_pixels, np.asarray(jr.motion.relative_motion(
        res[0], res[1], cov, res[2], 0).sigmas), rtol=1e-12)
    np.testing.assert_allclose(b2.sigma_total ** 2, b2.sigma_pixels ** 2 + b2.sigma_targets ** 2,
                               rtol=1e-12)
    np.testing.assert_allclose(b2.sigma_targets, b.sigma_targets, rtol=1e-12)
    assert np.all(np.isnan(b.sigma_pixels))  # no pose covariance given
    cols = b.columns()
    assert set(cols) >= {"sigma_sys_heave", "sigma_intr_roll", "sigma_targ_yaw"}
    assert set(b.table()["heave"]) == {"pixels", "intrinsics", "targets", "systematic", "total"}


def test_budget_bad_input(video):
    cam, X, obs, res = video
    with pytest.raises(ValueError, match="argument 'intrinsics_cov': expected"):
        uncertainty_budget(cam, X, obs, res, intrinsics_cov=np.eye(4))
    with pytest.raises(ValueError, match="argument 'target_sigmas'"):
        uncertainty_budget(cam, X, obs, res, target_sigmas=np.ones((7, 3)))
    with pytest.raises(ValueError, match="argument 'image_points'"):
        uncertainty_budget(cam, X, obs[:, :5], res)
    with pytest.raises(ValueError, match="argument 'resection'"):
        uncertainty_budget(cam, X, obs, res[:2])
    with pytest.raises(ValueError, match="argument 'reference': frame 2 has no valid pose"):
        uncertainty_budget(cam, X, obs, (res[0], res[1], np.array([0, 0, 4, 0, 0])),
                           reference=2)
    with pytest.raises(ValueError, match="argument 'intrinsics_cov': unknown intrinsics"):
        uncertainty_budget(cam, X, obs, res, intrinsics_cov=(("fx", "f"), np.eye(2)))


@pytest.mark.slow
def test_budget_derivatives_match_central_differences(video):
    """Issue 20: the budget's sigmas are differentiable w.r.t. the targets' survey sigmas, the
    intrinsics' covariance, the targets and the camera (poses held; through a traced jr.resect
    in tests/test_gradients.py), with grad, jacfwd and jvp; the reference frame and an invalid
    frame give exact zeros, never NaN."""
    import jax
    import jax.numpy as jnp

    from conftest import central_difference

    cam, X, obs, res = video
    rng = np.random.default_rng(11)
    obs = obs + rng.normal(0, 0.3, obs.shape)
    status = np.array([0, 0, 3, 0, 0])
    poses = (res[0], res[1], status, np.tile(np.diag([1e-6, 2e-6, 1e-6, 1e-6, 4e-6, 1e-5]),
                                             (5, 1, 1)))
    cov = np.diag(np.r_[0.5, 0.5, 0.6, 0.5, 1e-3, 2e-3, 1e-4, 1e-4, 2e-3] ** 2)
    s0 = np.full((8, 3), 0.002) * (1 + np.arange(8))[:, None] / 4

    def total(s, c, XX, fx):
        camera = jr.Camera(fx, cam.fy, cam.cx, cam.cy, cam.dist, width=1280, height=720)
        b = uncertainty_budget(camera, XX, obs, poses, intrinsics_cov=c, target_sigmas=s)
        return b.sigma_total[[0, 1, 3, 4], 2]          # heave; frame 2 invalid

    args = (jnp.asarray(s0), jnp.asarray(cov), jnp.asarray(X), jnp.asarray(float(cam.fx)))
    for i, (h, x0) in enumerate(((1e-6, s0), (1e-9, cov), (1e-6, X), (1e-3, float(cam.fx)))):
        def f(v, i=i):
            a = list(args)
            a[i] = v
            return total(*a)

        J = np.asarray(jax.jacfwd(f)(args[i]))
        fd = central_difference(lambda v: f(jnp.asarray(v)), np.asarray(x0), h=h)
        assert np.all(np.isfinite(J)) and np.all(J[0] == 0)   # the reference: exactly zero
        scale = np.max(np.abs(fd))
        assert scale > 0
        # measured 1.1e-10 (intrinsics' covariance) to 1.2e-8 (fx) relative
        assert np.max(np.abs(J - fd)) < 1e-7 * scale, (i, np.max(np.abs(J - fd)) / scale)
        if i == 0:                                     # reverse mode: the same (one compile)
            np.testing.assert_allclose(np.asarray(jax.jacrev(f)(args[i])), J, rtol=0,
                                       atol=1e-12 * scale)
    # jvp: the invalid frame is NaN in the value and has a zero tangent; the others finite
    value, tangent = jax.jvp(lambda s: uncertainty_budget(cam, X, obs, poses, target_sigmas=s)
                             .sigma_targets, (args[0],), (jnp.ones_like(args[0]),))
    value, tangent = np.asarray(value), np.asarray(tangent)
    assert np.all(np.isnan(value[2])) and np.all(tangent[2] == 0)
    assert np.all(np.isfinite(tangent)) and np.all(tangent[[1, 3, 4]] > 0)
