"""Gradients through jr.resect and jr.smooth at any video length (issue 20), against central
differences of the eager calls: targets, focal length, observations, sigma_px; grad, jacfwd and
jvp; padded lengths, invalid and planar frames, a robust loss, the free interior; d sigma /
d targets; the smoother (learned prior included, in windows too)."""


import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxresect as jr
from jaxresect import Status

from conftest import central_difference, compiles, in_fresh_process

pytestmark = pytest.mark.slow

CAM = jr.Camera(800.0, 800.0, 320.0, 240.0, np.zeros(5), width=640, height=480)


def _scene(F, n=9, noise=0.3, seed=0, planar=False):
    import cv2

    rng = np.random.default_rng(seed)
    if planar:
        X = np.c_[rng.uniform(-1, 1, (n, 2)), np.zeros(n)]
    else:
        X = rng.uniform(-1.0, 1.0, (n, 3))
    rv = np.c_[np.pi + rng.normal(0, 0.15, F), rng.normal(0, 0.15, (F, 2))]
    tv = np.c_[rng.uniform(-0.2, 0.2, (F, 2)), rng.uniform(5, 6, F)]
    uv = np.stack([cv2.projectPoints(X, r, t, np.asarray(CAM.K), None)[0][:, 0]
                   for r, t in zip(rv, tv)])
    return X, uv + rng.normal(0, noise, uv.shape)


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


def _heave_last(X, uv, **kw):
    return jr.resect(CAM, X, uv, **kw).motion().values[-1, 2]


@pytest.mark.parametrize("F", [1, 3, 8, 100])
def test_grad_wrt_targets_any_length(F, request):
    """Targets at every length; at F = 3 the observations too; at F = 100 the frames sharded
    over two devices (``devices=``); a second gradient compiles nothing."""
    if in_fresh_process(request):
        return
    X, uv = _scene(max(F, 2))
    uv = uv[:F]
    kw = ({"options": jr.AdjustmentOptions(devices=jax.devices()[:2])}
          if F == 100 and len(jax.devices()) >= 2 else {})

    # the last frame relative to the first (a one-frame video: its own X0 height)
    def f(XX, xx=uv):
        res = jr.resect(CAM, XX, xx, **kw)
        return res.X0[-1, 2] if F == 1 else res.motion().values[-1, 2]

    def grads():
        if F == 3:
            return [np.asarray(a) for a in jax.grad(f, argnums=(0, 1))(jnp.asarray(X),
                                                                         jnp.asarray(uv))]
        return [np.asarray(jax.grad(f)(jnp.asarray(X)))]

    first = grads()
    # jax.grad without jit: the second gradient reuses the first's trace and compilations
    # (before, every call re-traced the search and compiled its loops: 19 s)
    with compiles() as c:
        again = grads()
    assert c.count == 0, c.count
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    g = first[0]
    if F == 3:
        gx = first[1]
        fdx = central_difference(lambda xx: f(X, xx), uv, h=1e-4)
        assert np.all(np.isfinite(gx))
        assert _rel(gx, fdx) < 1e-4, _rel(gx, fdx)
    fd = central_difference(lambda XX: f(XX), X, h=1e-6)
    assert np.all(np.isfinite(g))
    assert _rel(g, fd) < 1e-4, _rel(g, fd)


def test_grad_wrt_every_camera_field_and_jacfwd_jvp_agree(request):
    """fx, fy, cx, cy and the first distortion coefficients (k1 k2 p1 p2 k3) at once; reverse
    mode, forward mode and a jvp agree."""
    if in_fresh_process(request):
        return
    X, uv = _scene(3)
    p0 = np.array([800.0, 800.0, 320.0, 240.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    h = np.array([1e-3, 1e-3, 1e-3, 1e-3, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6])

    def f(p):
        cam = jr.Camera(p[0], p[1], p[2], p[3], p[4:9], width=640, height=480)
        return jr.resect(cam, X, uv).motion().values[-1]

    g = np.asarray(jax.jacrev(f)(jnp.asarray(p0)))
    gf = np.asarray(jax.jacfwd(f)(jnp.asarray(p0)))
    e = np.zeros(9)
    e[0] = 1.0
    _, jv = jax.jvp(f, (jnp.asarray(p0),), (jnp.asarray(e),))
    fd = central_difference(lambda p: f(jnp.asarray(p)), p0, h=h)
    for k in range(9):               # each field against its own differences
        assert _rel(g[:, k], fd[:, k]) < 1e-4, (k, _rel(g[:, k], fd[:, k]))
    np.testing.assert_allclose(gf, g, rtol=1e-9, atol=1e-12 * np.max(np.abs(g)))
    np.testing.assert_allclose(np.asarray(jv), g[:, 0], rtol=1e-9,
                               atol=1e-12 * np.max(np.abs(g)))


def test_invalid_and_planar_frames_contribute_exact_zeros(request):
    if in_fresh_process(request):
        return
    X, uv = _scene(3, planar=True)
    uv = uv.copy()
    uv[1, 3:] = np.nan            # frame 1: 3 points, too few
    uv[2] = np.nan                # frame 2: no observations

    def f(XX):
        res = jr.resect(CAM, XX, uv)
        return jnp.sum(jnp.where(res.valid, res.t[:, 2], 0.0))

    status = np.asarray(jr.resect(CAM, X, uv).status)
    assert status[0] == jr.Status.OK
    assert status[1] == jr.Status.TOO_FEW_POINTS and status[2] == jr.Status.NO_OBSERVATIONS
    g = np.asarray(jax.grad(f)(jnp.asarray(X)))
    fd = central_difference(f, X, h=1e-6)
    assert np.all(np.isfinite(g))
    # a planar frame of 9 points at 5.7 m with 0.3 px noise is not well conditioned: measured
    # 3.1e-4 here (the same at h = 1e-5, so not the differences' noise), below 1e-4 on the CI
    # machine
    assert _rel(g, fd) < 1e-3, _rel(g, fd)
    # a frame with nothing valid in it has an exactly zero derivative
    g2 = np.asarray(jax.grad(lambda XX: jr.resect(CAM, XX, uv).t[2, 2])(jnp.asarray(X)))
    assert np.all(g2 == 0.0)


def test_grad_of_heave_sigma_wrt_targets(request):
    if in_fresh_process(request):
        return
    X, uv = _scene(3)

    def f(XX):
        return jr.resect(CAM, XX, uv).motion().sigmas[-1, 2]

    g = np.asarray(jax.grad(f)(jnp.asarray(X)))
    fd = central_difference(f, X, h=1e-6)
    assert _rel(g, fd) < 1e-4

    # the uncertainty budget through the same traced resection: the total heave sigma (pixels
    # and the targets' survey error) w.r.t. the targets, the poses re-solved
    from jaxresect.budget import uncertainty_budget

    def total(XX):
        res = jr.resect(CAM, XX, uv)
        return uncertainty_budget(CAM, XX, uv, res, target_sigmas=jnp.full((9, 3), 0.002)
                                  ).sigma_total[-1, 2]

    gb = np.asarray(jax.grad(total)(jnp.asarray(X)))
    fdb = central_difference(total, X, h=1e-6)
    assert np.all(np.isfinite(gb))
    assert _rel(gb, fdb) < 1e-4, _rel(gb, fdb)


def test_grad_robust_free_interior_and_sigma_px(request):
    if in_fresh_process(request):
        return
    X, uv = _scene(3)
    uv = uv.copy()
    uv[1, 0] += 25.0               # a blunder, rejected by the robust loss

    # the minimum converged below the default tolerance (1e-3 px of residual motion): nine
    # unknowns from nine points leave a weakly determined direction, along which a 1e-3 px stop
    # moves the parameters enough to blur a finite difference at this step (relative error
    # 1.1e-2 at 1e-3 px, 9.5e-5 at 1e-5 px, measured 2026-12-23)
    tight = jr.AdjustmentOptions(tol=1e-5)

    def f(XX, s):
        free = dataclasses.replace(tight, robust="huber", interior="free")
        res = jr.resect(CAM, XX, uv, sigma_px=s, options=free)
        return res.X0[1, 2] + 10.0 * res.parameter_sigmas[1, 2]

    g = np.asarray(jax.grad(f)(jnp.asarray(X), 0.3))
    fd = central_difference(lambda XX: f(XX, 0.3), X, h=1e-4)
    assert _rel(g, fd) < 5e-4, _rel(g, fd)
    gs = float(jax.grad(f, argnums=1)(jnp.asarray(X), 0.3))
    fds = float(central_difference(lambda s: f(X, float(s)), np.array(0.3), h=1e-5))
    assert abs(gs - fds) < 1e-4 * abs(fds)


def test_traced_and_eager_choose_the_same_solution(request):
    """One algorithm: under jit the same candidates and the same choice as eagerly, on planar
    (two-fold), few-point and ordinary frames, and on few points with much noise, where the
    closed forms end behind the camera and the rotation search finds the pose."""
    if in_fresh_process(request):
        return
    import cv2

    from jaxresect.resection import AdjustmentOptions

    from conftest import random_frame

    traced = jax.jit(lambda XX, xx: (lambda r: (r.to_opencv(), r.status, r.starts))(
        jr.resect(CAM, XX, xx)))
    rng = np.random.default_rng(8)    # 4 of its 12 frames lost without the search
    hard = [random_frame(rng, n=6, box=((1, 1, 4), (2, 2, 8))) for _ in range(12)]
    X_hard = np.stack([f[0] for f in hard])
    uv_hard = np.stack([cv2.projectPoints(f[0], f[1], f[2], np.asarray(CAM.K), None)[0][:, 0]
                        for f in hard])
    uv_hard = uv_hard + rng.normal(0, 4.0, uv_hard.shape)
    for planar, n in ((True, 5), (False, 6), (False, 12), (None, 6)):
        if planar is None:
            X, uv = X_hard, uv_hard
            lost = jr.resect(CAM, X, uv, options=AdjustmentOptions(search=False)).status
            assert np.sum(np.asarray(lost) == Status.BEHIND_CAMERA) >= 4
        else:
            X, uv = _scene(12, n=n, noise=1.0, planar=planar, seed=3)
            X = np.broadcast_to(X, (12,) + X.shape)
        # one compiled program for all: per-frame targets padded to 12, the extra ones unseen
        X = np.concatenate([X, np.repeat(X[:, :1], 12 - n, 1)], 1)
        uv = np.concatenate([uv, np.full((12, 12 - n, 2), np.nan)], 1)
        eager = jr.resect(CAM, X, uv)
        (rv_t, tv_t), st_t, starts_t = traced(X, uv)
        rv_e, tv_e = eager.to_opencv()
        np.testing.assert_array_equal(np.asarray(st_t), np.asarray(eager.status))
        np.testing.assert_array_equal(np.asarray(starts_t), np.asarray(eager.starts))
        ok = np.asarray(eager.valid)
        assert ok.sum() >= 10
        np.testing.assert_allclose(np.asarray(rv_t)[ok], np.asarray(rv_e)[ok], atol=1e-9)
        np.testing.assert_allclose(np.asarray(tv_t)[ok], np.asarray(tv_e)[ok], atol=1e-9)


def _wave_scene(F, n=9, noise=0.3, seed=0):
    """A 9-target field seen through a slow heave, sway and roll (smooth motion: what the
    smoother's prior is for), 0.3 px noise."""
    import cv2

    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, (n, 3))
    k = np.arange(F)
    rv = np.c_[np.pi + 0.1 * np.sin(k / 10), 0.05 * np.cos(k / 7), 0.03 * np.sin(k / 5)]
    tv = np.c_[0.1 * np.sin(k / 9), 0.05 * np.cos(k / 11), 5.5 + 0.1 * np.sin(k / 13)]
    uv = np.stack([cv2.projectPoints(X, r, t, np.asarray(CAM.K), None)[0][:, 0]
                   for r, t in zip(rv, tv)])
    return X, uv + rng.normal(0, noise, uv.shape)


def test_grad_through_smooth_targets_focal_length_and_sigma(request):
    """jr.smooth at F = 100 (padded to 128): the heave of the last frame w.r.t. the targets
    with the prior learned (its response to the targets included), its sigma w.r.t. the
    targets (three frames dropped: the prior steps through the true intervals, ``times=``),
    and the 6DOF w.r.t. fx (forward mode), against central differences of eager calls."""
    if in_fresh_process(request):
        return
    from jaxresect.smoothing import SmoothOptions

    X, uv = _wave_scene(100)
    opts = SmoothOptions(tol=1e-7, max_iterations=50)   # converged well below the steps

    def heave(XX):
        return jr.smooth(CAM, XX, uv, fps=30, options=opts).motion().values[-1, 2]

    g = np.asarray(jax.grad(heave)(jnp.asarray(X)))
    fd = central_difference(heave, X, h=1e-6)
    assert np.all(np.isfinite(g))
    assert _rel(g, fd) < 1e-4, _rel(g, fd)

    sigma = jr.smooth(CAM, X, uv, fps=30, options=opts)
    prior = sigma.prior

    keep = np.ones(len(uv), bool)
    keep[[20, 21, 57]] = False

    def heave_sigma(XX):
        sm = jr.smooth(CAM, XX, uv[keep], times=np.flatnonzero(keep) / 30.0, prior=prior,
                       options=dataclasses.replace(opts, learn=False))
        return sm.motion().sigmas[-1, 2]

    gs = np.asarray(jax.grad(heave_sigma)(jnp.asarray(X)))
    fds = central_difference(heave_sigma, X, h=1e-6)
    assert _rel(gs, fds) < 1e-4, _rel(gs, fds)

    def six_dof(fx):
        cam = jr.Camera(fx, fx, 320.0, 240.0, jnp.zeros(5), width=640, height=480)
        held = dataclasses.replace(opts, learn=False)
        return jr.smooth(cam, X, uv, fps=30, prior=prior, options=held).motion().values[-1]

    gx = np.asarray(jax.jacfwd(six_dof)(800.0))
    # h = 0.01 px of fx = 800: the eager solves' convergence noise (~1e-10 in the 6DOF) is then
    # far below the difference (measured against jacfwd: h = 1e-3 gave 1.7e-4, noise; 3e-3
    # 3.4e-5; 1e-2 6.6e-6, truncation still negligible)
    fdx = central_difference(lambda v: six_dof(float(v)), np.array(800.0), h=1e-2)
    assert _rel(gx, fdx) < 5e-5, _rel(gx, fdx)
    # inside jax.jit: the same value (the host decisions made when the program runs)
    np.testing.assert_allclose(np.asarray(jax.jit(heave_sigma)(jnp.asarray(X))),
                               np.asarray(heave_sigma(X)), rtol=1e-10)


def test_grad_through_smooth_in_windows(request):
    """jr.smooth in windows (200 frames, windows of 64 + 32: four windows, the filter's
    prediction carried from one to the next): the last frame's heave w.r.t. the targets,
    with the prior learned on the whole record, against central differences of the eager
    windowed calls."""
    if in_fresh_process(request):
        return
    from jaxresect.smoothing import SmoothOptions

    X, uv = _wave_scene(200)
    opts = SmoothOptions(tol=1e-7, max_iterations=50, chunk_frames=64, overlap=32)
    kw = dict(fps=30, options=opts)
    assert jr.smooth(CAM, X, uv, **kw).linearisation is None     # smoothed in windows

    def heave(XX):
        return jr.smooth(CAM, XX, uv, **kw).motion().values[-1, 2]

    g = np.asarray(jax.grad(heave)(jnp.asarray(X)))
    fd = central_difference(heave, X, h=1e-6)
    assert np.all(np.isfinite(g))
    assert _rel(g, fd) < 1e-4, _rel(g, fd)       # 2.3e-5 measured
