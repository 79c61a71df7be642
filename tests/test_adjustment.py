"""The per-frame adjustment's pieces against independent references: the chain-rule B matrix
against ``jax.jacfwd`` through the whole model and finite differences, the robust normal
equations against autodiff, and the Levenberg-Marquardt minimum against
``optimistix.LevenbergMarquardt`` and OpenCV's ``solvePnPRefineLM``."""

from __future__ import annotations

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

import jaxresect as jr
from jaxresect._numerics import levenberg_marquardt as lm
from jaxresect.resection import adjustment as adj
from jaxresect.status import Status

F0 = 900.0
K = np.array([[F0, 0, 640.0], [0, F0 * 1.01, 360.0], [0, 0, 1]])
DIST = np.array([-0.12, 0.05, 1e-3, -5e-4, -0.01, 0, 0, 0, 0, 0, 0, 0])


def _scene(seed=0, n=20, noise=0.5):
    rng = np.random.default_rng(seed)
    X = rng.uniform([-1, -1, -0.3], [1, 1, 0.3], (n, 3))
    rv = rng.normal(0, 0.3, 3)
    tv = np.array([0.1, -0.2, 4.0]) + rng.normal(0, 0.1, 3)
    uv = cv2.projectPoints(X, rv, tv, K, DIST[:5])[0][:, 0]
    uv = uv + rng.normal(0, noise, uv.shape)
    R = cv2.Rodrigues(rv)[0]
    return X, uv, R, tv


def _frame(X, uv, R, t, weights=None):
    obs = np.stack([uv[:, 0] - K[0, 2], -(uv[:, 1] - K[1, 2])], -1)
    w = np.ones(len(X)) if weights is None else weights
    return adj.frame_at(jnp.asarray(R), jnp.asarray(t), jnp.asarray(X), jnp.asarray(obs),
                        jnp.asarray(w))


def _constants():
    return adj.Constants(f0=jnp.asarray(F0), aspect=jnp.asarray(K[1, 1] / K[0, 0]),
                         dist=jnp.asarray(DIST))


SETUPS = {
    "exterior": adj.Setup(free=(0, 1, 2, 3, 4, 5)),
    "opk, a fixed angle": adj.Setup(free=(0, 1, 3, 4, 5), opk=True),
    "self-calibrating": adj.Setup(free=tuple(range(9))),
    "ideal camera": adj.Setup(free=(0, 1, 2, 3, 4, 5), distorted=False),
}


@pytest.mark.parametrize("name", [n if n == "exterior" else
                                  pytest.param(n, marks=pytest.mark.slow) for n in SETUPS])
def test_chain_rule_b_matrix_equals_autodiff_and_finite_differences(name):
    setup = SETUPS[name]
    X, uv, R, t = _scene(1)
    fr, k = _frame(X, uv, R, t, np.r_[np.ones(19), 0.0]), _constants()
    y = jnp.asarray(np.random.default_rng(2).normal(0, 0.4, len(setup.free)))
    r, JT = adj.jacobian_t(setup, y, fr, k)
    J = JT.T
    res = lambda yy: adj.residuals(setup, yy, fr, k, robust=False)  # noqa: E731
    np.testing.assert_allclose(r, res(y), rtol=0, atol=1e-12)
    J_ad = jax.jacfwd(res)(y)
    assert J.shape == (2 * len(X), len(setup.free))
    np.testing.assert_allclose(J, J_ad, rtol=0, atol=1e-10 * float(jnp.max(jnp.abs(J_ad))))
    h = 1e-6
    J_fd = np.stack([(res(y + h * e) - res(y - h * e)) / (2 * h)
                     for e in np.eye(len(setup.free))], -1)
    np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-6 * float(jnp.max(jnp.abs(J_ad))))


@pytest.mark.parametrize("robust", [jr.Huber(scale=1.5), jr.Cauchy(scale=1.5)])
def test_robust_normal_equations_equal_autodiff(robust):
    setup = adj.Setup(free=(0, 1, 2, 3, 4, 5), robust=robust)
    X, uv, R, t = _scene(3, noise=3.0)
    fr, k = _frame(X, uv, R, t), _constants()
    y = jnp.asarray(np.random.default_rng(4).normal(0, 0.2, 6))
    normal = adj.system(setup, y, fr, k)
    res = lambda yy: adj.residuals(setup, yy, fr, k, robust=True)  # noqa: E731
    r, J = res(y), jax.jacfwd(res)(y)
    np.testing.assert_allclose(normal.objective, jnp.sum(r * r), rtol=1e-13)
    np.testing.assert_allclose(normal.N, J.T @ J, rtol=1e-11, atol=1e-9)
    np.testing.assert_allclose(normal.g, J.T @ r, rtol=1e-11, atol=1e-10)


def _optimistix_minimum(setup, fr, k):
    fn = lambda yy, args: adj.residuals(setup, yy, *args)  # noqa: E731
    sol = optx.least_squares(fn, optx.LevenbergMarquardt(rtol=1e-12, atol=1e-12),
                             jnp.zeros(len(setup.free)), args=(fr, k), max_steps=200)
    return sol.value


@pytest.mark.parametrize("name", ["exterior",
                                  pytest.param("self-calibrating", marks=pytest.mark.slow)])
def test_levenberg_marquardt_reaches_optimistix_and_opencv_minimum(name):
    setup = SETUPS[name]
    X, uv, R, t = _scene(5, n=30)
    # a start a few degrees and centimetres off
    R0 = cv2.Rodrigues(np.array([0.05, -0.04, 0.03]))[0] @ R
    fr, k = _frame(X, uv, R0, t + np.array([0.05, -0.03, 0.1])), _constants()
    sol = adj.solve(setup, fr, k)
    assert int(sol.status) == Status.OK and 2 <= int(sol.steps) <= 8
    y_ref = _optimistix_minimum(setup, fr, k)
    # the unknowns agree to 1e-4 px (1 unit = 32 px; reached: 3e-5 self-calibrating, 1e-8
    # exterior), the cost to 1e-10 px^2
    np.testing.assert_allclose(sol.y, y_ref, rtol=0, atol=1e-4 / adj.UNIT)
    r_ref = adj.residuals(setup, y_ref, fr, k)
    assert float(sol.cost) - float(jnp.sum(r_ref * r_ref)) < 1e-10
    if name == "exterior":
        Rj, tj = adj.pose_opencv(setup, sol.y, fr, k)
        rv, tv = cv2.solvePnPRefineLM(X, uv, K, DIST[:5], cv2.Rodrigues(R0)[0],
                                      (t + np.array([0.05, -0.03, 0.1]))[:, None],
                                      (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100,
                                       1e-12))
        np.testing.assert_allclose(Rj, cv2.Rodrigues(rv)[0], atol=2e-6)
        np.testing.assert_allclose(tj, tv.ravel(), atol=1e-5)


def test_levenberg_marquardt_rejects_steps_from_a_poor_start_and_reports_its_budget():
    setup = SETUPS["exterior"]
    X, uv, R, t = _scene(6, n=30, noise=0.3)
    R0 = cv2.Rodrigues(np.array([0.4, -0.3, 0.35]))[0] @ R
    fr, k = _frame(X, uv, R0, t * 1.3), _constants()
    sol = adj.solve(setup, fr, k)
    assert int(sol.status) == Status.OK
    np.testing.assert_allclose(sol.y, _optimistix_minimum(setup, fr, k), atol=1e-5 / adj.UNIT)
    short = adj.solve(adj.Setup(free=setup.free, max_steps=2), fr, k)
    assert int(short.status) == Status.NO_CONVERGENCE and int(short.steps) == 2
    assert float(short.cost) > float(sol.cost)


def test_levenberg_marquardt_on_a_quadratic_is_one_gauss_newton_step():
    # a linear least-squares problem: the start's (damped by 1e-6) step is the minimum to 1e-6,
    # the loop accepts it, then takes the Gauss-Newton step still open without evaluating it
    A = jnp.asarray(np.random.default_rng(7).normal(size=(12, 3)))
    b = jnp.asarray(np.random.default_rng(8).normal(size=12))

    def system(y):
        r = A @ y - b
        return lm.Normal.of(r, A.T)

    out = lm.levenberg_marquardt(system, jnp.zeros(3), tol=1e-4, max_steps=10)
    np.testing.assert_allclose(out.y, np.linalg.lstsq(np.asarray(A), np.asarray(b),
                                                      rcond=None)[0], atol=1e-12)
    assert bool(out.converged) and int(out.steps) == 2 and bool(out.finite)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["exterior", "self-calibrating"])
def test_contraction_stop_ends_at_the_minimum_in_fewer_evaluations(name, monkeypatch):
    # forty frames from starts a few pixels off: the stop on Gauss-Newton's observed rate
    # (RATE, SAFETY) ends within 2e-8 of the minimum's objective (optimistix's, converged to
    # 1e-12), in no more evaluations than the test on the open step alone, and fewer in all
    setup = SETUPS[name]
    rng = np.random.default_rng(11)
    frames = []
    for i in range(40):
        X, uv, R, t = _scene(100 + i, n=20, noise=0.5)
        R0 = cv2.Rodrigues(rng.normal(0, 4e-3, 3))[0] @ R
        frames.append(_frame(X, uv, R0, t + rng.normal(0, 4e-3, 3)))
    fr = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *frames)
    k = _constants()
    solve = jax.jit(jax.vmap(lambda f: adj.solve(setup, f, k)))
    sol = solve(fr)
    ref = jax.vmap(lambda f: _optimistix_minimum(setup, f, k))(fr)
    r_ref = jax.vmap(lambda y, f: adj.residuals(setup, y, f, k))(ref, fr)
    c_ref = np.sum(np.asarray(r_ref) ** 2, -1)
    assert np.all(np.asarray(sol.status) == Status.OK)
    excess = (np.asarray(sol.cost) - c_ref) / c_ref
    # reached: 2.4e-10 exterior, 3.7e-9 self-calibrating
    assert np.max(excess) < 2e-8
    monkeypatch.setattr(lm, "RATE", 0.0)
    plain = jax.jit(jax.vmap(lambda f: adj.solve(setup, f, k)))(fr)
    steps, steps_plain = np.asarray(sol.steps), np.asarray(plain.steps)
    # reached: 112 against 119 evaluations exterior, 124 against 147 self-calibrating
    assert np.all(steps <= steps_plain) and steps.sum() < steps_plain.sum()


@pytest.mark.parametrize("n", [4, 6, 12])
def test_small_factorisations_unrolled_and_in_loops_match_numpy(n):
    """jaxresect._numerics.linalg's Cholesky factor, triangular solves and SPD inverse, written out
    and
    as ``fori_loop``s (``loop=True``: the smoother's Whittle matrices, the implicit
    derivatives), vmapped over a batch, against NumPy's dense algebra (measured: at most
    3.5e-15 of the largest element, 12x12)."""
    from jaxresect._numerics import linalg as la

    rng = np.random.default_rng(n)
    A = rng.normal(size=(8, n, n + 3))
    A = np.einsum("bij,bkj->bik", A, A) + 0.1 * np.eye(n)
    b = rng.normal(size=(8, n, 2))
    L_np = np.linalg.cholesky(A)
    x_np = np.linalg.solve(A, b)
    z_np = np.stack([np.linalg.solve(L, bb) for L, bb in zip(L_np, b)])
    for loop in (False, True):
        L, ok = jax.vmap(lambda a: la.cholesky(a, loop))(A)
        assert np.all(np.asarray(ok))
        np.testing.assert_allclose(L, L_np, rtol=0, atol=2e-14 * np.abs(L_np).max())
        z = jax.vmap(lambda L, bb: la.solve_lower(L, bb, loop))(L, b)
        np.testing.assert_allclose(z, z_np, rtol=0, atol=2e-14 * np.abs(z_np).max())
        x = jax.vmap(lambda L, bb: la.cho_solve(L, bb, loop))(L, b)
        np.testing.assert_allclose(x, x_np, rtol=0, atol=2e-14 * np.abs(x_np).max())
        inv, ok = jax.vmap(lambda a: la.spd_inverse(a, loop))(A)
        inv_np = np.linalg.inv(A)
        np.testing.assert_allclose(inv, inv_np, rtol=0, atol=2e-14 * np.abs(inv_np).max())
    # a non-positive-definite matrix: finite, and reported
    _, ok = la.cholesky(jnp.asarray(-np.eye(n)), loop=True)
    assert not bool(ok)


def test_epnp_block_solve_equals_the_dense_system():
    """EPnP's inverse-iteration step by the blocks of ``M^T M`` (two 4x4 inverses) against
    NumPy's solve of the dense 12x12 ``M^T M + mu I`` (measured 3.4e-15 of the largest
    element)."""
    from jaxresect.resection.starts import epnp

    rng = np.random.default_rng(3)
    alpha = rng.uniform(-0.5, 1.0, (10, 4))
    u, v, w = rng.normal(0, 0.3, 10), rng.normal(0, 0.3, 10), np.ones(10)
    args = [jnp.asarray(a) for a in (alpha, u, v, w)]
    N = np.asarray(epnp._normal_matrix(*args))
    mu = 1e-6 * np.trace(N) / 12
    rhs = rng.normal(size=(4, 3))
    got = np.asarray(epnp._block_inverse(epnp._moments(*args), mu)(jnp.asarray(rhs)))
    want = np.linalg.solve(N + mu * np.eye(12), rhs.reshape(12)).reshape(4, 3)
    np.testing.assert_allclose(got, want, rtol=0, atol=3e-14 * np.abs(want).max())
