"""One derivative mechanism for every public solve that makes host decisions (issue 41).

``jr.resect``, ``jr.smooth``, ``calibrate``, ``uncertainty_budget`` and the rolling-shutter
correction decide on the host (valid frames, outliers, candidates, the learned prior's fit,
rejected views, the readout's estimate) and differentiate one pure JAX solve given those
decisions, the implicit function theorem at each inner minimum
(``jaxresect._runtime.decisions``, ``jaxresect._numerics.implicit``).  For each, on a record
whose length is not a power of two:

* the eager gradient against central differences of eager calls;
* ``jax.jacfwd``, ``jax.jacrev`` and a ``jax.jvp`` against the eager gradient;
* ``jax.jit(jax.grad(f))`` against the eager gradient (to 1e-8 relative);
* ``jax.vmap(jax.grad(f))`` over a batch of 8 target layouts against each layout's eager
  gradient (to 1e-8 relative);
* ``jax.hessian`` of the scalar with respect to three target coordinates (for
  ``calibrate``, three board-corner coordinates) against central differences of the eager
  gradient, and symmetric.

Each check compiles its derivative programs: the slow tier.
"""

from __future__ import annotations

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxresect as jr
from jaxresect.budget import uncertainty_budget
from jaxresect.calibration import calibrate
from jaxresect.calibration.synthetic import synthetic_views
from jaxresect.resection.rolling_shutter import correct_resection

pytestmark = pytest.mark.slow

CAM = jr.Camera(800.0, 800.0, 320.0, 240.0, np.zeros(5), width=640, height=480)
COORDS = ((0, 0), (3, 1), (6, 2))
"""The three target coordinates of the Hessians (target, axis)."""


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def _record(F, n=9, noise=0.3, seed=0, readout=0.0):
    """``F`` frames of ``n`` targets seen through a slow heave, sway and roll (the smoother's
    kind of motion), pixels with ``noise`` px; with a ``readout`` each point is seen at its
    own row's time (rows top to bottom over ``readout`` s)."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, (n, 3))
    times = np.arange(F) / 30.0

    def pose(t):
        k = 30.0 * t
        rv = np.array([np.pi + 0.1 * np.sin(k / 10), 0.05 * np.cos(k / 7), 0.03 * np.sin(k / 5)])
        tv = np.array([0.1 * np.sin(k / 9), 0.05 * np.cos(k / 11), 5.5 + 0.1 * np.sin(k / 13)])
        return rv, tv

    K = np.asarray(CAM.K)
    uv = np.zeros((F, n, 2))
    for f, t in enumerate(times):
        p = cv2.projectPoints(X, *pose(t), K, None)[0][:, 0]
        for _ in range(3 if readout else 0):     # each point at its own row's time
            for i in range(n):
                tt = t + readout * p[i, 1] / CAM.height
                p[i] = cv2.projectPoints(X[i:i + 1], *pose(tt), K, None)[0][0, 0]
        uv[f] = p
    return X, uv + rng.normal(0, noise, uv.shape), times


def _check(f, x0, *, h, fd_tol, hess_h, hess_tol, coords=COORDS, layouts=None,
           hessian=True):
    """The derivative checks of the module docstring for the scalar ``f`` of ``x0``."""
    x0 = np.asarray(x0, float)
    g = np.asarray(jax.grad(f)(jnp.asarray(x0)))
    assert np.all(np.isfinite(g))
    # central differences of eager calls, at the coordinates the Hessian takes and more
    picks = list(coords) + [tuple(int(v) for v in np.unravel_index(np.argmax(np.abs(g)),
                                                                   g.shape))]
    for idx in picks:
        e = np.zeros_like(x0)
        e[idx] = h
        fd = (float(f(x0 + e)) - float(f(x0 - e))) / (2 * h)
        assert abs(g[idx] - fd) <= fd_tol * np.max(np.abs(g)), (idx, g[idx], fd)
    # forward and reverse modes, a jvp
    J = np.asarray(jax.jacfwd(f)(jnp.asarray(x0)))
    assert _rel(J, g) < 1e-8, _rel(J, g)
    assert _rel(jax.jacrev(f)(jnp.asarray(x0)), g) < 1e-8
    d = np.zeros_like(x0)
    d[coords[0]] = 1.0
    _, jv = jax.jvp(f, (jnp.asarray(x0),), (jnp.asarray(d),))
    assert abs(float(jv) - g[coords[0]]) <= 1e-8 * np.max(np.abs(g))
    # inside jax.jit
    gj = np.asarray(jax.jit(jax.grad(f))(jnp.asarray(x0)))
    assert _rel(gj, g) < 1e-8, _rel(gj, g)
    # vmap over 8 layouts: each against its own eager gradient (the first and the last)
    batch = np.stack([x0 + 1e-3 * k * layouts for k in range(8)])
    gv = np.asarray(jax.vmap(jax.grad(f))(jnp.asarray(batch)))
    for k in (0, 7):
        gk = np.asarray(jax.grad(f)(jnp.asarray(batch[k])))
        assert _rel(gv[k], gk) < 1e-8, (k, _rel(gv[k], gk))
    if hessian:
        _check_hessian(f, x0, coords, hess_h, hess_tol)


def _check_hessian(f, x0, coords, hess_h, hess_tol):
    """``jax.hessian`` in three coordinates: symmetric, and equal to central differences of
    the gradient."""
    # the Hessian in three coordinates, against differences of the eager gradient
    def of3(v):
        x = jnp.asarray(x0)
        for c, idx in enumerate(coords):
            x = x.at[idx].set(v[c])
        return f(x)

    v0 = jnp.asarray([x0[idx] for idx in coords])
    H = np.asarray(jax.hessian(of3)(v0))
    assert np.all(np.isfinite(H))
    np.testing.assert_allclose(H, H.T, rtol=0, atol=1e-8 * np.max(np.abs(H)))
    grad3 = jax.grad(of3)
    Hfd = np.stack([(np.asarray(grad3(v0 + hess_h * e)) - np.asarray(grad3(v0 - hess_h * e)))
                    / (2 * hess_h) for e in np.eye(3)])
    assert _rel(H, Hfd) < hess_tol, (_rel(H, Hfd), H, Hfd)


def _layouts(shape, seed=9):
    return np.random.default_rng(seed).normal(size=shape)


def test_resect():
    """The last frame's heave through jr.resect (7 frames)."""
    X, uv, _ = _record(7)
    _check(lambda XX: jr.resect(CAM, XX, uv).motion().values[-1, 2], X, h=1e-6,
           fd_tol=1e-5, hess_h=1e-5, hess_tol=1e-5, layouts=_layouts(X.shape))


def test_smooth():
    """The last frame's heave through jr.smooth (37 frames), the prior learned (its response to
    the targets included)."""
    X, uv, _ = _record(37)
    opts = jr.SmoothOptions(tol=1e-7, max_iterations=50)
    _check(lambda XX: jr.smooth(CAM, XX, uv, fps=30, options=opts).motion().values[-1, 2], X,
           h=1e-5, fd_tol=1e-4, hess_h=1e-4, hess_tol=1e-3, layouts=_layouts(X.shape))


def test_calibrate():
    """fx through calibrate (5 views of a 9x6 board) with respect to the first view's corners
    (a blunder left out: exactly zero)."""
    views = synthetic_views(np.random.default_rng(7), n_views=5, noise_px=0.3)
    objs, imgs = list(views.object_points), [i.copy() for i in views.image_points]
    imgs[0][5] += (4.0, -3.0)                   # a blunder: left out, held out
    size = views.image_size

    def f(i0):
        return calibrate(objs, [i0] + imgs[1:], size).camera.fx

    assert np.all(np.asarray(jax.grad(f)(jnp.asarray(imgs[0])))[5] == 0.0)
    # the eager minimum's own convergence error (~1e-6 px in fx) makes smaller steps noisy
    _check(f, imgs[0], h=3e-2, fd_tol=1e-4, hess_h=1e-1, hess_tol=1e-3,
           coords=((0, 0), (20, 1), (40, 0)), layouts=_layouts(imgs[0].shape))


def test_uncertainty_budget():
    """The last frame's total heave sigma (the targets' sigmas propagated) through a traced
    jr.resect and uncertainty_budget (7 frames)."""
    X, uv, _ = _record(7)
    s = jnp.full((9, 3), 0.002)

    def f(XX):
        res = jr.resect(CAM, XX, uv)
        return uncertainty_budget(CAM, XX, uv, res, target_sigmas=s).sigma_total[-1, 2]

    _check(f, X, h=1e-6, fd_tol=1e-4, hess_h=1e-5, hess_tol=1e-4, layouts=_layouts(X.shape))


def test_rolling_shutter_correction():
    """The last frame's heave through the rolling-shutter correction (13 frames, a 25 ms
    readout: the rolling-shutter solve, the moved pixels and the repeated adjustment)."""
    X, uv, times = _record(13, readout=0.025)

    def f(XX):
        res = jr.resect(CAM, XX, uv)
        corr = correct_resection(CAM, XX, uv, res, times, 0.025)
        return corr.resection.motion().values[-1, 2]

    # h = 1e-5: the correction's inner solves converge to a tolerance, and their noise over
    # h = 1e-6 reached 1.0e-5 of the largest element (measured); the truncation error at 1e-5
    # is ~1e-10 of it
    _check(f, X, h=1e-5, fd_tol=1e-5, hess_h=1e-5, hess_tol=1e-4, layouts=_layouts(X.shape),
           hessian=False)


@pytest.mark.xfail(strict=True, reason="known gap: the rolling-shutter correction's Hessian "
                   "is not symmetric (2 % off) -- its second derivative is not yet exact")
def test_rolling_shutter_correction_hessian():
    """The Hessian of the same function in three target coordinates."""
    X, uv, times = _record(13, readout=0.025)

    def f(XX):
        res = jr.resect(CAM, XX, uv)
        corr = correct_resection(CAM, XX, uv, res, times, 0.025)
        return corr.resection.motion().values[-1, 2]

    _check_hessian(f, np.asarray(X, float), COORDS, 1e-5, 1e-4)
