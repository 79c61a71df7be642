"""The smoothing pass: priors against closed forms, the O(F) solvers and the evidence against
dense linear algebra, the whole MAP smoother against the truth, gap bridging, gradients
against finite differences.

The trajectory tests share one per-frame resection of 400 frames x 12 targets (the compiled
solver of test_resection) and one compiled smoother per prior.
"""

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import jaxresect as jr
from jaxresect.smoothing import blocktri as bt
from jaxresect.smoothing import kalman as kal
from jaxresect.smoothing import priors as P

from conftest import central_difference

K = np.array([[800.0, 0, 320], [0, 805.0, 240], [0, 0, 1]])
DIST = np.array([-0.22, 0.06, 0.001, -0.0015, -0.01])
CAM = jr.Camera.from_opencv(K, DIST, (640, 480))
F = 400
FPS = 30.0

PRIORS = {
    "random-walk": P.RandomWalk(sigma=[0.02, 0.03, 0.05, 0.01, 0.02, 0.015]),
    "constant-velocity": P.ConstantVelocity(sigma=[0.2, 0.1, 0.3, 0.05, 0.08, 0.04]),
    "constant-acceleration": P.ConstantAcceleration(sigma=[1.0, 2.0, 1.5, 0.5, 0.7, 0.3]),
    "oscillator": P.DampedOscillator(frequency=[0.3, 0.4, 0.5, 0.6, 0.2, 0.25],
                                     damping=[0.05, 0.1, 0.2, 0.3, 0.5, 1.5],
                                     sigma=[0.1, 0.2, 0.05, 0.02, 0.03, 0.01]),
    "oscillator x2": P.DampedOscillator(frequency=[[0.3] * 6, [1.1] * 6], damping=0.1,
                                        sigma=[[0.1] * 6, [0.02] * 6], n_components=2),
}


# ------------------------------------------------------------------------ priors, closed forms
def continuous_model(prior):
    """(F, L q^2) of one DOF of each prior, as the SDE ``dx = F x dt + L dW`` (DOF 0)."""
    if isinstance(prior, P.DampedOscillator):
        c = prior.n_components
        Fm = np.zeros((2 * c, 2 * c))
        Qc = np.zeros((2 * c, 2 * c))
        for j in range(c):
            w = 2 * np.pi * float(prior.frequency[j, 0])
            z = float(prior.damping[j, 0])
            s = float(prior.sigma[j, 0])
            Fm[2 * j:2 * j + 2, 2 * j:2 * j + 2] = [[0, 1], [-w * w, -2 * z * w]]
            Qc[2 * j + 1, 2 * j + 1] = 4 * z * w ** 3 * s * s
        return Fm, Qc
    m = prior.order
    Fm = np.diag(np.ones(m - 1), 1)
    Qc = np.zeros((m, m))
    Qc[-1, -1] = float(np.atleast_1d(prior.sigma)[0]) ** 2
    return Fm, Qc


@pytest.mark.parametrize("name", list(PRIORS))
def test_prior_discretisation_is_van_loans_exact_one(name):
    """A = expm(F dt), Q = int_0^dt expm(F s) L q L^T expm(F s)^T ds (Van Loan 1978)."""
    prior = PRIORS[name]
    dt = 1 / 29.97
    A, Q = (np.asarray(a)[0] for a in prior.discretise(dt))
    Fm, Qc = continuous_model(prior)
    m = Fm.shape[0]
    V = np.zeros((2 * m, 2 * m))
    V[:m, :m], V[:m, m:], V[m:, m:] = -Fm, Qc, Fm.T
    E = scipy.linalg.expm(V * dt)
    A_ref = E[m:, m:].T
    Q_ref = A_ref @ E[:m, m:]
    np.testing.assert_allclose(A, A_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(Q, Q_ref, rtol=1e-7, atol=1e-16)
    if isinstance(prior, P.DampedOscillator):
        # stationary: P0 = A P0 A^T + Q
        P0 = np.asarray(prior.initial_covariance(dt))[0]
        np.testing.assert_allclose(A @ P0 @ A.T + Q, P0, rtol=1e-9, atol=1e-15)


def test_long_steps_stay_finite_and_restart_only_past_the_first_state():
    """Over a 100 s gap an overdamped oscillator's transition is still expm(F dt) (its
    exponentials would overflow separately), with a finite derivative; the integrators'
    prior restarts only when the process noise alone makes the pose coordinate more
    uncertain than the first state (1 m), and Whittle's grid keeps a short drop when a far
    frame is off the grid."""
    from jaxresect.smoothing import learning as lrn

    for f, z, dt in ((2.0, 1.5, 100.0), (0.3, 2.0, 3.0), (0.5, 0.3, 40.0)):
        w = 2 * np.pi * f
        ref = scipy.linalg.expm(np.array([[0.0, 1.0], [-w * w, -2 * z * w]]) * dt)
        np.testing.assert_allclose(np.asarray(P.oscillator_transition(f, z, dt)), ref,
                                   rtol=1e-9, atol=1e-200)
        g = jax.grad(lambda zz: jnp.sum(P.oscillator_transition(f, zz, dt)))(z)
        assert np.isfinite(float(g))
    cv = P.ConstantVelocity(sigma=2.0)
    A, Q = (np.asarray(a) for a in cv.steps(jnp.asarray([1 / 30, 0.3, 1.0, 30.0])))
    # position variance sigma^2 dt^3 / 3: 0.036 m^2 at 0.3 s, 1.33 at 1 s (> 1: restarts)
    assert [float(a[0, 0, 0]) for a in A] == [1.0, 1.0, 0.0, 0.0]
    np.testing.assert_allclose(Q[2:], np.broadcast_to(np.asarray(cv.initial_covariance(1.0)),
                                                      Q[2:].shape))
    g = jax.grad(lambda sg: jnp.sum(P.ConstantVelocity(sigma=sg).steps(
        jnp.asarray([1 / 30, 3.3e7]))[1]))(2.0)
    assert np.isfinite(float(g))
    y, valid = np.arange(40.0)[:, None] * np.ones(6), np.ones(40, bool)
    steps = np.ones(40)
    steps[[1, 30]] = 2.0, 1e6 + 0.4
    yg, vg = lrn.gridded(y, valid, steps / 30, 1 / 30)
    assert len(yg) == 40 + 1 + lrn.MAX_GRID_GAP and vg.sum() == 40 and not vg[2]


def test_prior_errors_name_the_argument():
    with pytest.raises(ValueError, match="sigma"):
        P.ConstantVelocity(sigma=[1.0, 2.0])
    with pytest.raises(ValueError, match="n_components"):
        P.DampedOscillator(n_components=0)
    with pytest.raises(ValueError, match="unknown prior"):
        P.prior_from_name("spline")
    # jr.smooth takes the names smooth_resection and the CLI take
    from jaxresect.smoothing.smoother import _prior_of

    assert type(_prior_of("oscillator")) is P.DampedOscillator
    assert type(_prior_of("auto")) is type(_prior_of(None)) is P.ConstantVelocity
    with pytest.raises(ValueError, match="argument 'prior': unknown prior 'spline'"):
        jr.smooth(jr.Camera(800, 800, 320, 240), np.zeros((4, 3)), np.zeros((2, 4, 2)),
                  prior="spline")


# ----------------------------------------------------------- linear-Gaussian: dense references
def dense_prior_covariance(A, Q, P0, n):
    """Joint covariance of x_0..x_{n-1} of x_{k+1} = A x_k + w_k."""
    D = A.shape[0]
    S = np.zeros((n * D, n * D))
    marg = [P0]
    for _ in range(1, n):
        marg.append(A @ marg[-1] @ A.T + Q)
    for i in range(n):
        for j in range(i, n):
            block = np.linalg.matrix_power(A, j - i) @ marg[i]
            S[j * D:(j + 1) * D, i * D:(i + 1) * D] = block
            S[i * D:(i + 1) * D, j * D:(j + 1) * D] = block.T
    return S


def assert_dense_posterior(out, S, L, nu, used, C, D):
    """The smoother's means and pose covariances against the dense posterior of the prior
    covariance ``S`` and the whitened measurements; returns ``(G, y, cov)`` (``G`` the used
    frames' ``L_k^T C`` on the block diagonal)."""
    n = len(used)
    G = np.zeros((n * 6, n * D))
    for k in range(n):
        if used[k]:
            G[k * 6:(k + 1) * 6, k * D:(k + 1) * D] = L[k].T @ C
    y = np.where(used[:, None], nu, 0.0).ravel()
    cov = np.linalg.inv(np.linalg.inv(S) + G.T @ G)
    np.testing.assert_allclose(np.asarray(out.mean).ravel(), cov @ G.T @ y, rtol=1e-7,
                               atol=1e-10)
    for k in range(n):
        # covariance-form scalar updates: agreement to ~1e-5 of the block's scale
        ref = C @ cov[k * D:(k + 1) * D, k * D:(k + 1) * D] @ C.T
        np.testing.assert_allclose(np.asarray(out.pose_cov[k]), ref, rtol=1e-4,
                                   atol=1e-5 * np.abs(ref).max())
    return G, y, cov


@pytest.mark.parametrize("name", ["random-walk", "constant-velocity", "oscillator x2"])
def test_kalman_smoother_and_evidence_match_dense_gaussian_algebra(name):
    prior = PRIORS[name]
    rng = np.random.default_rng(3)
    n = 9
    A, Q, P0, C = (np.asarray(a) for a in prior.state_space(1 / 30))
    D = A.shape[0]
    L = rng.normal(size=(n, 6, 6)) * 30.0
    nu = rng.normal(size=(n, 6))
    used = np.ones(n, bool)
    used[[2, 5, 6]] = False          # a gap: the prior bridges it
    model = kal.Model(A=jnp.asarray(A), Q=jnp.asarray(Q), P0=jnp.asarray(P0), C=jnp.asarray(C))
    out = kal.smooth(model, jnp.asarray(L), jnp.asarray(nu), jnp.asarray(used), covariance=True)

    S = dense_prior_covariance(A, Q, P0, n)
    G, y, cov = assert_dense_posterior(out, S, L, nu, used, C, D)
    for k in range(n):
        blk = cov[k * D:(k + 1) * D, k * D:(k + 1) * D]
        np.testing.assert_allclose(np.asarray(out.state_var[k]), np.diag(blk), rtol=1e-5)
    # evidence of the measured rows: N(y; 0, G S G^T + I)
    rows = np.repeat(used, 6)
    Gm = G[rows]
    Sy = Gm @ S @ Gm.T + np.eye(rows.sum())
    ref = -0.5 * (y[rows] @ np.linalg.solve(Sy, y[rows])
                  + np.linalg.slogdet(Sy)[1] + rows.sum() * np.log(2 * np.pi))
    np.testing.assert_allclose(float(out.loglik), ref, rtol=1e-9)
    np.testing.assert_allclose(float(kal.loglik(model, jnp.asarray(L), jnp.asarray(nu),
                                                jnp.asarray(used))), ref, rtol=1e-9)
    # resolve: the same posterior mean for the same information vector
    b = np.einsum("fid,fi->fd", np.einsum("fji,jd->fid", L, C), nu) * used[:, None]
    np.testing.assert_allclose(np.asarray(kal.resolve(model, out.gains, jnp.asarray(b))),
                               np.asarray(out.mean), rtol=1e-6, atol=1e-9)


def test_kalman_with_uneven_intervals_matches_dense_gaussian_algebra():
    """A transition and process noise per step (frames at uneven times): the smoother's mean,
    covariances, evidence, resolve and prediction against the dense joint Gaussian."""
    prior = PRIORS["constant-velocity"]
    rng = np.random.default_rng(5)
    n = 8
    dts = rng.uniform(0.01, 0.2, n)              # the last one is never used
    A, Q, P0, C = (np.asarray(a) for a in prior.state_space(jnp.asarray(dts)))
    assert A.shape == (n,) + P0.shape and Q.shape == A.shape
    for k in (0, 3):                             # each step is the prior's exact one
        Ak, Qk, _, _ = prior.state_space(float(dts[k]))
        np.testing.assert_allclose(A[k], np.asarray(Ak), rtol=1e-14)
        np.testing.assert_allclose(Q[k], np.asarray(Qk), rtol=1e-14)
    D = P0.shape[0]
    L = rng.normal(size=(n, 6, 6)) * 30.0
    nu = rng.normal(size=(n, 6))
    used = np.ones(n, bool)
    used[[3, 4]] = False
    model = kal.Model(A=jnp.asarray(A), Q=jnp.asarray(Q), P0=jnp.asarray(P0), C=jnp.asarray(C))
    out = kal.smooth(model, jnp.asarray(L), jnp.asarray(nu), jnp.asarray(used), covariance=True)

    # dense joint prior: x_{k+1} = A_k x_k + w_k
    marg = [P0]
    for k in range(n - 1):
        marg.append(A[k] @ marg[-1] @ A[k].T + Q[k])
    S = np.zeros((n * D, n * D))
    for i in range(n):
        M = np.eye(D)
        for j in range(i, n):
            if j > i:
                M = A[j - 1] @ M                 # M = A_{j-1} ... A_i
            S[j * D:(j + 1) * D, i * D:(i + 1) * D] = M @ marg[i]
            S[i * D:(i + 1) * D, j * D:(j + 1) * D] = (M @ marg[i]).T
    G, y, _ = assert_dense_posterior(out, S, L, nu, used, C, D)
    rows = np.repeat(used, 6)
    Sy = G[rows] @ S @ G[rows].T + np.eye(rows.sum())
    ref = -0.5 * (y[rows] @ np.linalg.solve(Sy, y[rows]) + np.linalg.slogdet(Sy)[1]
                  + rows.sum() * np.log(2 * np.pi))
    np.testing.assert_allclose(float(out.loglik), ref, rtol=1e-9)
    b = np.einsum("fid,fi->fd", np.einsum("fji,jd->fid", L, C), nu) * used[:, None]
    np.testing.assert_allclose(np.asarray(kal.resolve(model, out.gains, jnp.asarray(b))),
                               np.asarray(out.mean), rtol=1e-6, atol=1e-9)
    # the prediction of frame 5 from frames 0..4: the dense conditional
    m5, P5 = kal.predict(model, jnp.asarray(L), jnp.asarray(nu), jnp.asarray(used), 5)
    past = np.repeat(used & (np.arange(n) < 5), 6)
    Gp = G[past][:, :5 * D]
    Sp = S[:5 * D, :5 * D]
    C5 = S[5 * D:6 * D, :5 * D] @ Gp.T
    Sy = Gp @ Sp @ Gp.T + np.eye(past.sum())
    np.testing.assert_allclose(np.asarray(m5), C5 @ np.linalg.solve(Sy, y[past]), rtol=1e-7,
                               atol=1e-10)
    Pref = S[5 * D:6 * D, 5 * D:6 * D] - C5 @ np.linalg.solve(Sy, C5.T)
    np.testing.assert_allclose(np.asarray(P5), Pref, rtol=1e-5, atol=1e-8 * np.abs(Pref).max())


@pytest.mark.parametrize("levels, loop", [(0, False), (2, False), (0, True), (2, True)])
def test_block_tridiagonal_solver_matches_dense(levels, loop):
    rng = np.random.default_rng(5)
    n, D = 11, 4
    B = rng.normal(size=(n - 1, D, D))
    diag = np.stack([np.eye(D) * 8 + (M := rng.normal(size=(D, D))) @ M.T for _ in range(n)])
    T = bt.BlockTridiagonal(diag=jnp.asarray(diag), sub=jnp.asarray(B))
    dense = np.asarray(bt.to_dense(T))
    b = rng.normal(size=(n, D))
    sol = jax.jit(lambda T, b: bt.solve(T, b, marginals=True, levels=levels, loop=loop))(
        T, jnp.asarray(b))
    np.testing.assert_allclose(np.asarray(sol.x).ravel(), np.linalg.solve(dense, b.ravel()),
                               rtol=1e-9)
    np.testing.assert_allclose(float(sol.logdet), np.linalg.slogdet(dense)[1], rtol=1e-10)
    inv = np.linalg.inv(dense)
    for k in range(n):
        np.testing.assert_allclose(np.asarray(sol.cov_diag[k]),
                                   inv[k * D:(k + 1) * D, k * D:(k + 1) * D], atol=1e-12)
    for k in range(n - 1):
        np.testing.assert_allclose(np.asarray(sol.cov_sub[k]),
                                   inv[(k + 1) * D:(k + 2) * D, k * D:(k + 1) * D], atol=1e-12)
    np.testing.assert_allclose(np.asarray(bt.matvec(T, jnp.asarray(b))).ravel(),
                               dense @ b.ravel(), rtol=1e-12)


# ------------------------------------------------------------------- the MAP smoother, on data
def wave_poses(n, fps):
    """Object -> camera poses of a structure heaving, pitching and rolling on regular waves,
    5-6 m from the camera."""
    t = np.arange(n) / fps
    rv0 = np.array([0.15, -0.2, 0.05])
    rv = rv0 + np.c_[0.05 * np.sin(2 * np.pi * 0.3 * t), 0.04 * np.sin(2 * np.pi * 0.22 * t + 1),
                     0.02 * np.sin(2 * np.pi * 0.17 * t + 2)]
    tv = np.c_[0.2 * np.sin(2 * np.pi * 0.12 * t), 0.15 * np.sin(2 * np.pi * 0.25 * t + 0.5),
               5.5 + 0.3 * np.sin(2 * np.pi * 0.2 * t)]
    return rv, tv


def pose_errors(R, t, rv, tv):
    Rt = np.stack([cv2.Rodrigues(r)[0] for r in rv])
    c = (np.einsum("fij,fij->f", np.asarray(R), Rt) - 1) / 2
    return np.degrees(np.arccos(np.clip(c, -1, 1))), np.linalg.norm(np.asarray(t) - tv, axis=1)


@pytest.fixture(scope="module")
def waves():
    rng = np.random.default_rng(7)
    line = np.c_[np.linspace(-1.5, 1.5, 6), np.linspace(-1, 1, 6), np.linspace(-0.5, 0.5, 6)]
    X = np.vstack([line, rng.uniform(-1.5, 1.5, (6, 3))])
    rv, tv = wave_poses(F, FPS)
    uv = np.stack([cv2.projectPoints(X, r, t, K, DIST)[0][:, 0] for r, t in zip(rv, tv)])
    uv = uv + rng.normal(0, 0.5, uv.shape)
    uv[180:215] = np.nan                 # 35 frames without any target: the prior bridges them
    uv[50, :9] = np.nan                  # too few targets in one frame
    res = jr.resect(CAM, X, uv)
    return X, rv, tv, uv, res


@pytest.fixture(scope="module")
def smoothed(waves):
    X, rv, tv, uv, res = waves
    return jr.smooth(CAM, X, uv, fps=FPS, init=res)


def test_default_smoother_beats_per_frame_and_its_sigmas_are_honest(waves, smoothed):
    X, rv, tv, uv, res = waves
    sm = smoothed
    assert isinstance(sm.prior, P.ConstantVelocity) and sm.prior.is_complete
    assert np.all(np.asarray(sm.status) == 0)
    ok = np.asarray(res.status) == 0
    assert ok.sum() == F - 36
    raw_rot, raw_tr = pose_errors(res.R, res.t, rv, tv)
    rot, tr = pose_errors(sm.R, sm.t, rv, tv)
    rms = lambda e, m: float(np.sqrt(np.mean(e[m] ** 2)))  # noqa: E731
    assert rms(rot, ok) < 0.7 * rms(raw_rot, ok)
    assert rms(tr, ok) < 0.7 * rms(raw_tr, ok)
    # the posterior sigmas of the camera translation describe the actual errors
    sig_t = np.sqrt(np.einsum("fii->fi", np.asarray(sm.pose_covariance))[:, 3:])
    z = (np.asarray(sm.t) - tv) / sig_t
    assert 0.6 < float(np.sqrt(np.mean(z[ok] ** 2))) < 1.6
    # to_opencv / motion / columns follow the conventions
    rvecs, tvecs = sm.to_opencv()
    np.testing.assert_allclose(cv2.Rodrigues(np.asarray(rvecs[10]))[0], np.asarray(sm.R[10]),
                               atol=1e-12)
    cols = sm.columns()
    for name in jr.DOF_NAMES:
        assert np.all(np.isfinite(cols[name])) and np.all(cols[f"sigma_{name}"][1:] > 0)
        assert f"raw_{name}" in cols
    assert cols["bridged"].sum() == 36
    summary = sm.prior_summary()
    assert summary["prior"] == "ConstantVelocity" and len(summary["parameters"]["sigma"]) == 6


def test_gap_is_bridged_with_growing_uncertainty(waves, smoothed):
    X, rv, tv, uv, res = waves
    sm = smoothed
    bridged = np.asarray(sm.bridged)
    assert bridged[180:215].all() and bridged[50] and bridged.sum() == 36
    sig = np.asarray(sm.pose_sigmas)[:, 2]               # heave-like pivot coordinate, m
    assert sig[197] > 3 * sig[170]                  # middle of the gap >> measured frames
    assert np.all(np.diff(sig[180:197]) > 0) and np.all(np.diff(sig[198:215]) < 0)
    rot, tr = pose_errors(sm.R, sm.t, rv, tv)
    # the bridged poses are interpolations, within their posterior uncertainty
    sig_t = np.sqrt(np.einsum("fii->fi", np.asarray(sm.pose_covariance))[:, 3:])
    assert np.all(np.abs(np.asarray(sm.t) - tv)[180:215] < 5 * sig_t[180:215])
    assert tr[197] < 0.2                            # metres, across 1.2 s without data


@pytest.mark.slow
@pytest.mark.parametrize("name", ["oscillator"])
def test_every_prior_learns_and_smooths(waves, name):
    """The whole learned smoother with a non-default prior (the others' state-space models
    are checked against Van Loan and dense algebra above; each full run compiles a solver of
    its own, so CI runs the wave-response prior, the one no peer offers)."""
    X, rv, tv, uv, res = waves
    sm = jr.smooth(CAM, X, uv, fps=FPS, init=res, prior=P.prior_from_name(name))
    assert type(sm.prior) is type(PRIORS[name]) and sm.prior.is_complete
    assert sm.learning is not None and sm.learning.converged
    ok = np.asarray(res.status) == 0
    raw_rot, raw_tr = pose_errors(res.R, res.t, rv, tv)
    rot, tr = pose_errors(sm.R, sm.t, rv, tv)
    assert np.sqrt(np.mean(tr[ok] ** 2)) < np.sqrt(np.mean(raw_tr[ok] ** 2))
    assert np.sqrt(np.mean(rot[ok] ** 2)) < np.sqrt(np.mean(raw_rot[ok] ** 2))
    assert np.isfinite(float(sm.log_evidence_value))
    if name == "oscillator":
        f = np.asarray(sm.prior.frequency)
        assert np.all((f > 0) & (f < FPS / 2))


@pytest.mark.slow
def test_learned_prior_maximises_the_evidence(waves, smoothed):
    """learn="evidence" ends at a maximum of the exact (Kalman-filter) evidence: moving any
    sigma by 20 % either way lowers it.  The default Whittle fit is close to that maximum and
    gives practically the same trajectory."""
    X, rv, tv, uv, res = waves
    ev = jr.smooth(CAM, X, uv, fps=FPS, init=res, options=jr.SmoothOptions(learn="evidence"))
    assert ev.learning.method == "evidence" and ev.learning.converged
    best = float(ev.log_evidence())
    sigma = np.asarray(ev.prior.sigma)
    for i in range(6):
        for f in (0.8, 1.25):
            s = sigma.copy()
            s[i] *= f
            assert float(ev.log_evidence(P.ConstantVelocity(sigma=s))) < best
    whittle = float(smoothed.log_evidence())
    assert whittle <= best + 1e-6
    assert best - whittle < 5.0                     # nats, of ~7000
    sig = np.sqrt(np.einsum("fii->fi", np.asarray(ev.pose_covariance))[:, 3:])
    assert np.max(np.abs(np.asarray(ev.t) - np.asarray(smoothed.t)) / sig) < 0.5


def test_evidence_gradient_matches_finite_differences(smoothed):
    sm = smoothed
    sigma = np.asarray(sm.prior.sigma) * np.array([1.3, 0.7, 1.1, 0.9, 1.5, 0.8])

    def ev(s):
        return sm.log_evidence(P.ConstantVelocity(sigma=s))

    g = np.asarray(jax.grad(ev)(jnp.asarray(sigma)))
    fd = central_difference(ev, sigma, h=1e-6 * sigma)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


@pytest.mark.slow
def test_map_trajectory_gradient_matches_finite_differences(smoothed):
    """Implicit differentiation through the optimum: d(MAP heave coordinates)/d(sigma)."""
    sm = smoothed
    sigma = np.asarray(sm.prior.sigma)
    w = np.random.default_rng(2).normal(size=(F,))

    def heave(s):
        return jnp.sum(sm.resolve(P.ConstantVelocity(sigma=s))[:, 2] * w)

    np.testing.assert_allclose(np.asarray(sm.resolve()), np.asarray(sm.coordinates),
                               atol=1e-9)
    g = np.asarray(jax.grad(heave)(jnp.asarray(sigma)))
    fd = central_difference(heave, sigma, h=1e-4 * sigma)
    np.testing.assert_allclose(g, fd, rtol=2e-3, atol=2e-3 * np.abs(fd).max())


def test_smooth_errors_name_the_argument(waves):
    X, rv, tv, uv, res = waves
    with pytest.raises(ValueError, match="argument 'fps'"):
        jr.smooth(CAM, X, uv, fps=0, init=res)
    # the frames layer's checks, the same as jr.resect's (issue 17)
    with pytest.raises(ValueError, match="12 points per frame but 'object_points' has 5"):
        jr.smooth(CAM, X[:5], uv, init=res)
    with pytest.raises(ValueError, match="argument 'object_points': last axis must have length 3"):
        jr.smooth(CAM, X[:, :2], uv, init=res)
    with pytest.raises(ValueError, match=r"argument 'object_points': shape \(4, 12, 3\) does not"):
        jr.smooth(CAM, np.repeat(X[None], 4, 0), uv, init=res)
    with pytest.raises(ValueError, match="argument 'image_points': expected at least 2 frames"):
        jr.smooth(CAM, X, uv[:1], init=res)
    with pytest.raises(TypeError):        # no 'visible': NaN pixels say what is not seen
        jr.smooth(CAM, X, uv, np.ones(uv.shape[:2]), init=res)
    with pytest.raises(ValueError, match="argument 'prior': unknown prior 'spline'"):
        jr.smooth(CAM, X, uv, init=res, prior="spline")  # names are taken (issue 17)
    with pytest.raises(ValueError, match="argument 'prior': expected a prior"):
        jr.smooth(CAM, X, uv, init=res, prior=3.0)
    with pytest.raises(ValueError, match="learn=False"):
        jr.smooth(CAM, X, uv, init=res, prior=P.ConstantVelocity(),
                  options=jr.SmoothOptions(learn=False))
    with pytest.raises(ValueError, match="argument 'resect': expected jaxresect."):
        jr.smooth(CAM, X, uv, options=jr.SmoothOptions(resect={"tol": 0.5}))
    with pytest.raises(ValueError, match="argument 'options': expected jaxresect.SmoothOptions"):
        jr.smooth(CAM, X, uv, options=jr.AdjustmentOptions())


@pytest.mark.slow
def test_smooth_takes_the_resections_options(waves, smoothed):
    """``SmoothOptions.resect`` reaches the per-frame resections: the smoother's ``raw`` is
    ``jr.resect`` with those options, frame for frame (issue 17: one set of solver
    arguments), and they are not the default's."""
    X, rv, tv, uv, res = waves
    opts = jr.AdjustmentOptions(tol=0.5)   # pixels: stops well before the default 3e-3
    ref = jr.resect(CAM, X, uv[:64], options=opts)
    sm = jr.smooth(CAM, X, uv[:64], fps=FPS, prior=smoothed.prior,
                   options=jr.SmoothOptions(learn=False, resect=opts))
    np.testing.assert_array_equal(np.asarray(sm.raw.R), np.asarray(ref.R))
    np.testing.assert_array_equal(np.asarray(sm.raw.status), np.asarray(ref.status))
    assert not np.array_equal(np.asarray(ref.R), np.asarray(res.R[:64]))


@pytest.mark.slow
def test_true_intervals_equal_the_grid_with_the_dropped_frames_unmeasured(waves, smoothed):
    """Frames removed from the record, their times kept (``times=``): the prior stepping
    through the true intervals is the same Gauss-Markov process marginalised over the
    missing samples, so the answer at the remaining frames is the one of the full time grid
    with those frames unmeasured (the fixture bridges frames 50 and 180..214)."""
    X, rv, tv, uv, res = waves
    sm = smoothed
    keep = ~np.asarray(sm.bridged)
    times = np.flatnonzero(keep) / FPS
    sub = jr.smooth(CAM, X, uv[keep], times=times)
    assert sub.linearisation.steps is not None and abs(sub.fps - FPS) < 1e-9
    np.testing.assert_allclose(np.asarray(sub.prior.sigma), np.asarray(sm.prior.sigma),
                               rtol=1e-10)   # Whittle's on the grid: the same learned prior
    sig = np.asarray(sm.pose_sigmas)[keep]
    dz = np.abs(np.asarray(sub.coordinates) - np.asarray(sm.coordinates)[keep]) / sig
    assert dz.max() < 1e-8, dz.max()      # 5e-10 measured
    np.testing.assert_allclose(np.asarray(sub.pose_sigmas), sig, rtol=1e-9)
    with pytest.warns(DeprecationWarning, match="Smoothed.pose_sigmas"):
        np.testing.assert_array_equal(np.asarray(sub.sigmas), np.asarray(sub.pose_sigmas))
    assert abs(float(sub.log_evidence_value) - float(sm.log_evidence_value)) < 1e-8
    # learned on the exact evidence (the filter through the true intervals): the same too
    ev = jr.smooth(CAM, X, uv[keep], times=times, options=jr.SmoothOptions(learn="evidence"))
    ref = jr.smooth(CAM, X, uv, fps=FPS, init=res, options=jr.SmoothOptions(learn="evidence"))
    np.testing.assert_allclose(np.asarray(ev.prior.sigma), np.asarray(ref.prior.sigma),
                               rtol=1e-10)
    assert abs(float(ev.log_evidence_value) - float(ref.log_evidence_value)) < 1e-8
    # the implicit derivative through the optimum, with a prior per step
    sigma = np.asarray(sub.prior.sigma)
    wts = np.random.default_rng(2).normal(size=(keep.sum(),))

    def heave(s):
        return jnp.sum(sub.resolve(P.ConstantVelocity(sigma=s))[:, 2] * wts)

    g = np.asarray(jax.grad(heave)(jnp.asarray(sigma)))
    fd = central_difference(heave, sigma, h=1e-4 * sigma)
    np.testing.assert_allclose(g, fd, rtol=2e-3, atol=2e-3 * np.abs(fd).max())
    # with the prior given, in windows across the 35-frame jump: the same again
    win = jr.smooth(CAM, X, uv[keep], times=times, prior=sm.prior,
                    options=jr.SmoothOptions(learn=False, chunk_frames=128, overlap=128))
    dz = np.abs(np.asarray(win.coordinates) - np.asarray(sm.coordinates)[keep]) / sig
    assert dz.max() < 1e-4, dz.max()      # 1.5e-5 measured (the windows' linearisation)
    # treated as evenly spaced instead, the jump is one frame: a different (worse) answer
    even = jr.smooth(CAM, X, uv[keep], fps=FPS, prior=sm.prior,
                     options=jr.SmoothOptions(learn=False))
    _, tr_sub = pose_errors(sub.R, sub.t, rv[keep], tv[keep])
    _, tr_even = pose_errors(even.R, even.t, rv[keep], tv[keep])
    assert np.sqrt(np.mean(tr_even ** 2)) > 2.5 * np.sqrt(np.mean(tr_sub ** 2))  # 3.8x
    # evenly spaced times are fps
    same = jr.smooth(CAM, X, uv[:64], times=0.5 + np.arange(64) / 25.0, prior=sm.prior,
                     options=jr.SmoothOptions(learn=False))
    ref = jr.smooth(CAM, X, uv[:64], fps=25.0, prior=sm.prior,
                    options=jr.SmoothOptions(learn=False))
    assert same.linearisation.steps is None and same.fps == pytest.approx(25.0, rel=1e-12)
    np.testing.assert_allclose(np.asarray(same.coordinates), np.asarray(ref.coordinates),
                               rtol=0, atol=1e-12)
    for bad, match in ((times[:-1], rf"shape \({keep.sum()},\)"),
                       (np.r_[times[:5], np.nan, times[6:]], "frame 5 has no finite time"),
                       (np.r_[times[:5], times[3], times[6:]], "frame 5 at .* follows frame 4")):
        with pytest.raises(ValueError, match="argument 'times': .*" + match):
            jr.smooth(CAM, X, uv[keep], times=bad)


# ------------------------------------------------------------ scale-out: devices and windows
@pytest.mark.slow
def test_one_and_two_devices_agree(waves, smoothed):
    """The per-frame parts sharded over all devices (two CPU devices here, see conftest.py)
    give the same answer as one device."""
    X, rv, tv, uv, res = waves
    if len(jax.devices()) < 2:   # conftest.py asks for two CPU devices; one accelerator
        pytest.skip("one device: nothing to shard over")
    assert len(smoothed.data.observed.sharding.device_set) == len(jax.devices())  # sharded
    one = jr.smooth(CAM, X, uv, fps=FPS, init=res,
                    options=jr.SmoothOptions(devices=jax.devices()[:1]))
    assert len(one.data.observed.sharding.device_set) == 1
    np.testing.assert_allclose(np.asarray(one.prior.sigma), np.asarray(smoothed.prior.sigma),
                               rtol=1e-8)
    for name in ("R", "t", "coordinates", "state", "covariance", "pose_covariance", "rms_px"):
        np.testing.assert_allclose(np.asarray(getattr(one, name)),
                                   np.asarray(getattr(smoothed, name)), rtol=0, atol=1e-8,
                                   err_msg=name)
    np.testing.assert_allclose(float(one.log_evidence_value),
                               float(smoothed.log_evidence_value), rtol=1e-12)
    assert int(one.iterations) == int(smoothed.iterations)


@pytest.mark.slow
def test_windows_agree_with_one_window(waves, smoothed):
    """Smoothing in windows of 128 + 128 frames (the filter's state carried across, the gap
    inside the second window) reproduces the one-window smoother; the prior learned on the
    whole record's pose series is the same."""
    X, rv, tv, uv, res = waves
    sm = smoothed
    sig = np.asarray(sm.pose_sigmas)
    fixed = jr.smooth(CAM, X, uv, fps=FPS, init=res, prior=sm.prior,
                      options=jr.SmoothOptions(learn=False, chunk_frames=128, overlap=128))
    learned = jr.smooth(CAM, X, uv, fps=FPS, init=res, options=jr.SmoothOptions(chunk_frames=128,
                                                                                overlap=128))
    np.testing.assert_allclose(np.asarray(learned.prior.sigma), np.asarray(sm.prior.sigma),
                               rtol=1e-6)
    for ch in (fixed, learned):
        dz = np.abs(np.asarray(ch.coordinates) - np.asarray(sm.coordinates)) / sig
        assert dz.max() < 1e-3, dz.max()
        np.testing.assert_allclose(np.asarray(ch.pose_sigmas), sig, rtol=1e-3)
        assert np.all(np.asarray(ch.status) == 0)
        assert np.array_equal(np.asarray(ch.bridged), np.asarray(sm.bridged))
        assert abs(float(ch.log_evidence_value) - float(sm.log_evidence_value)) < 1.0
    with pytest.raises(ValueError, match="whole record"):
        fixed.resolve()
    with pytest.raises(ValueError, match="argument 'chunk_frames'"):
        jr.smooth(CAM, X, uv, fps=FPS, init=res, options=jr.SmoothOptions(chunk_frames=10))
    with pytest.raises(ValueError, match="argument 'overlap'"):
        jr.smooth(CAM, X, uv, fps=FPS, init=res, options=jr.SmoothOptions(chunk_frames=128,
                                                                          overlap=-1))
    with pytest.raises(ValueError, match="argument 'learn'"):
        jr.smooth(CAM, X, uv, fps=FPS, init=res, options=jr.SmoothOptions(chunk_frames=128,
                                                                          learn="evidence"))


def _quiet_record(F, amplitude, seed=0):
    """Eight targets 5 m away, 0.3 px noise, a motion of ``amplitude`` (m and rad) in every
    DOF: a short or quiet record whose learned prior collapses towards zero in some DOF."""
    cam = jr.Camera(1000.0, 1000.0, 640.0, 360.0, width=1280, height=720)
    X = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.3], [0.5, 0.5, 0.6],
                  [0.2, 0.8, 0.1], [0.8, 0.2, 0.4], [0.4, 0.1, 0.2]], float)
    rng = np.random.default_rng(seed)
    t = np.arange(F) / 30
    x = np.zeros((F, 8, 2))
    for f in range(F):
        rv = np.array([0.1, -0.2, 0.05]) + amplitude * np.sin(2 * np.pi * t[f] / 2 + np.arange(3))
        tv = np.array([-0.5, -0.4, 5.0]) + amplitude * np.cos(2 * np.pi * t[f] / 2.5 +
                                                             np.arange(3))
        x[f] = cv2.projectPoints(X, rv, tv, np.asarray(cam.K), None)[0].reshape(-1, 2) + \
            rng.normal(0, 0.3, (8, 2))
    return cam, X, x


@pytest.mark.slow
@pytest.mark.parametrize("F, amplitude", [(5, 1e-3), (12, 1e-2), (40, 1e-1)])
def test_gradients_on_short_and_quiet_records_are_finite_and_right(F, amplitude):
    """No NaN where the forward is finite (issue 44): the learned sigma that collapsed to
    1e-18 is held at its floor (smoothing.learning.FLOOR_RATIO) and differentiated there;
    the gradient of the last frame's heave against central differences (8.5e-4 relative
    measured at F = 5, 1.6e-5 at F = 12)."""
    cam, X, x = _quiet_record(F, amplitude)

    def heave(Xj):
        return jr.smooth(cam, Xj, x, fps=30).motion().values[-1, 2]

    g = jax.grad(heave)(jnp.asarray(X))
    assert bool(jnp.all(jnp.isfinite(g)))
    h = 1e-6
    fd = (heave(jnp.asarray(X).at[3, 2].add(h)) - heave(jnp.asarray(X).at[3, 2].add(-h))) / (2 * h)
    assert float(g[3, 2]) == pytest.approx(float(fd), rel=3e-3)


@pytest.mark.slow
@pytest.mark.parametrize("sigma", [1e-8, 1e-5])
def test_a_given_prior_far_stiffer_than_the_data_has_a_finite_right_gradient(sigma):
    """A prior given with a tiny noise level and learning off (issue 44: NaN at 1e-8 before):
    the level is raised to its floor (smoothing.learning.floored), where the answer is the
    same rigid trajectory, and the gradient is finite and equals central differences."""
    cam, X, x = _quiet_record(12, 1e-2)
    prior = jr.priors.ConstantVelocity(sigma=np.full(6, sigma))
    opts = jr.SmoothOptions(learn=False)

    def heave(Xj):
        return jr.smooth(cam, Xj, x, fps=30, prior=prior, options=opts).motion().values[-1, 2]

    sm = jr.smooth(cam, X, x, fps=30, prior=prior, options=opts)
    assert np.all(np.asarray(sm.prior.sigma) >= sigma)
    g = jax.grad(heave)(jnp.asarray(X))
    assert bool(jnp.all(jnp.isfinite(g)))
    h = 1e-6
    fd = (heave(jnp.asarray(X).at[3, 2].add(h)) - heave(jnp.asarray(X).at[3, 2].add(-h))) / (2 * h)
    assert float(g[3, 2]) == pytest.approx(float(fd), rel=3e-3)
