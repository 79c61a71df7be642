"""The smoother's MAP solve: the objective (prior plus measurements), one Gauss-Newton step by
the Kalman filter and smoother, quasi-Newton refinement with the exact gradient, and the
implicit derivative of the optimum (:func:`_map_states`)."""

from __future__ import annotations

import dataclasses
import functools
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from jaxtyping import Array, Bool, Float, Int

from .._numerics import linalg as _la
from .._numerics.implicit import at_minimum
from .._runtime import compile as _compile
from .._runtime import exported as _exported
from .._runtime.decisions import all_known, decide
from ..status import Status
from . import blocktri as bt
from . import kalman as kal
from .chart import Chart
from .measurement import (
    Linearisation,
    _Data,
    _frame_cost,
    _frame_gradient,
    _measurements,
    _project,
    _whiten,
)
from .mesh import per_frame, replicated
from .priors import AbstractPrior, dof_blockdiag


class _Start(eqx.Module):
    """The prior of a window's first state (smoothing in windows): the filter's prediction
    ``N(m0, P0)`` given the frames before the window; ``P0inv`` its inverse."""

    m0: Float[Array, " D"]
    P0: Float[Array, "D D"]
    P0inv: Float[Array, "D D"]

    @classmethod
    def of_prediction(cls, m, P) -> _Start:
        """From the filter's prediction ``(m, P)`` (``P`` symmetrised, and its inverse)."""
        P = _la.sym(jnp.asarray(P))
        Pinv = jnp.linalg.inv(P)
        return cls(m0=jnp.asarray(m), P0=P, P0inv=_la.sym(Pinv))


def _model(prior: AbstractPrior, dt, start: _Start | None = None) -> kal.Model:
    A, Q, P0, C = prior.state_space(dt)
    if start is None:
        return kal.Model(A=A, Q=Q, P0=P0, C=C)
    return kal.Model(A=A, Q=Q, P0=start.P0, C=C, m0=start.m0)


def _prior_inverses(prior: AbstractPrior, dt):
    """``Q^-1`` (``(D, D)``, or ``(F, D, D)`` for per-step intervals ``dt (F,)``) and
    ``P0^-1``, inverted per DOF block."""
    _, Q, P0 = prior.per_dof(dt)
    m = prior.order
    inv = jax.vmap(lambda M: _la.spd_inverse(M)[0])
    Qinv = inv(Q.reshape(-1, m, m)).reshape(Q.shape)
    return dof_blockdiag(Qinv), dof_blockdiag(inv(P0))


def _objective(s, prior: AbstractPrior, dt, data: _Data, chart: Chart, start: _Start | None = None,
               mesh: Mesh | None = None):
    """The MAP objective of the state trajectory ``s (F, D)`` (the first state's prior from
    ``start`` when given)."""
    model = _model(prior, dt, start)
    z = s @ model.C.T
    w = data.weights * data.used[:, None].astype(s.dtype)
    meas = per_frame(lambda zz, p, o, ww: _frame_cost(data, chart, zz, p, o, ww), data,
                             mesh, z, w)
    return _prior_cost(s, prior, dt, start) + jnp.sum(meas)


def _prior_hessian(prior: AbstractPrior, dt, start: _Start | None, F: int, D: int,
                   dtype) -> bt.BlockTridiagonal:
    """The Hessian of :func:`_prior_cost` (quadratic: constant), block tridiagonal in closed
    form: with ``e_k = s_{k+1} - A_k s_k`` weighted by ``Q_k^-1``, the diagonal blocks
    ``P0^-1 [k = 0] + Q_{k-1}^-1 [k > 0] + A_k^T Q_k^-1 A_k [k < F - 1]`` and the blocks
    ``H_{k+1, k} = -Q_k^-1 A_k``."""
    model = _model(prior, dt, start)
    Qinv, P0inv = _prior_inverses(prior, dt)
    if start is not None:
        P0inv = start.P0inv
    if model.per_step:
        A, Qi = model.A[:-1], Qinv[:-1]
    else:
        A = jnp.broadcast_to(model.A, (F - 1, D, D))
        Qi = jnp.broadcast_to(Qinv, (F - 1, D, D))
    Qi = _la.sym(Qi)
    AtQA = jnp.einsum("kji,kjl,klm->kim", A, Qi, A)
    diag = jnp.zeros((F, D, D), dtype).at[0].add(_la.sym(P0inv)).at[1:].add(Qi)
    diag = diag.at[:-1].add(AtQA)
    return bt.BlockTridiagonal(diag=_la.sym(diag), sub=-jnp.einsum("kij,kjl->kil", Qi, A))


def _objective_hessian(s, prior: AbstractPrior, dt, data: _Data, chart: Chart,
                       start: _Start | None = None, mesh: Mesh | None = None):
    """The exact Hessian of :func:`_objective` at ``s``, block tridiagonal: the prior's part
    (:func:`_prior_hessian`, closed form) plus the measurements' part, block diagonal (each
    frame's ``6 x 6`` Hessian in its pose coordinates, mapped to the state by ``C``)."""
    F, D = s.shape
    model = _model(prior, dt, start)
    T = _prior_hessian(prior, dt, start, F, D, s.dtype)
    w = data.weights * data.used[:, None].astype(s.dtype)
    Hz = per_frame(lambda zz, p, o, ww: jax.hessian(_frame_cost, argnums=2)(
        data, chart, zz, p, o, ww), data, mesh, s @ model.C.T, w)
    Hm = jnp.einsum("di,fde,ej->fij", model.C, Hz, model.C)
    Hm = _la.sym(Hm)
    return bt.BlockTridiagonal(diag=T.diag + Hm, sub=T.sub)


def _prior_cost(s, prior: AbstractPrior, dt, start: _Start | None = None):
    """The prior's part of :func:`_objective`."""
    model = _model(prior, dt, start)
    Qinv, P0inv = _prior_inverses(prior, dt)
    r0 = s[0]
    if start is not None:
        P0inv, r0 = start.P0inv, s[0] - start.m0
    if model.per_step:
        e = s[1:] - jnp.einsum("fij,fj->fi", model.A[:-1], s[:-1])
        return 0.5 * (r0 @ P0inv @ r0 + jnp.einsum("fi,fij,fj->", e, Qinv[:-1], e))
    e = s[1:] - s[:-1] @ model.A.T
    return 0.5 * (r0 @ P0inv @ r0 + jnp.sum((e @ Qinv) * e))


def _stationarity(s, theta, *, mesh):
    """The MAP objective's gradient at the states ``s`` (``theta``: what the objective depends
    on, ``(prior, dt, data, chart, start)``; ``dt`` the interval, or each frame's)."""
    prior, dt, data, chart, start = theta
    return jax.grad(lambda ss: _objective(ss, prior, dt, data, chart, start, mesh))(s)


def _hessian_solve(s, theta, b, *, mesh):
    """``H^-1 b`` with ``H`` the exact Hessian of the MAP objective at ``s``, block tridiagonal
    (:func:`_objective_hessian`: the prior's constant blocks plus each frame's 6 x 6
    measurement Hessian), solved by :mod:`jaxresect.smoothing.blocktri`."""
    prior, dt, data, chart, start = theta
    T = _objective_hessian(s, prior, dt, data, chart, start, mesh)
    return jax.lax.custom_linear_solve(lambda v: bt.matvec(T, v), b,
                                       lambda _, r: bt.solve(T, r, levels=0, loop=True).x,
                                       symmetric=True)


def _map_states(s_star, prior, data, chart, start, *, dt, mesh):
    """The MAP states ``s_star`` (found by the refinement, :func:`_refine`: a decision),
    carrying the derivative of the optimum: the implicit function theorem there,
    ``ds = -H^-1 d(grad)`` with ``H`` the exact Hessian (:func:`_hessian_solve`), to any
    order (:func:`jaxresect._numerics.implicit.at_minimum`)."""
    # everything the optimum depends on passes through theta (dt too: an array of intervals
    # may be traced), never a closure
    return at_minimum(functools.partial(_stationarity, mesh=mesh),
                      functools.partial(_hessian_solve, mesh=mesh), s_star,
                      (prior, jnp.asarray(dt), data, chart, start))


def _refine(prior: AbstractPrior, dt, data: _Data, chart: Chart, gains: kal.Gains, s1, opts,
            start: _Start | None = None, mesh: Mesh | None = None):
    """Quasi-Newton steps from ``s1`` with the exact gradient and the frozen Gauss-Newton
    Hessian of the first step; returns ``(s, steps, converged)``."""
    model = _model(prior, dt, start)
    C = model.C
    Hs = gains.Hs
    used = jnp.any(Hs != 0, axis=(1, 2))

    def b_at(s):
        g = per_frame(lambda zz, p, o, ww: _frame_gradient(data, chart, zz, p, o, ww),
                              data, mesh, s @ C.T, data.weights * used[:, None])
        return jnp.einsum("fde,fe->fd", Hs, s) + (g * used[:, None]) @ C

    def cost(s):
        return _objective(s, prior, dt, data, chart, start, mesh)

    def cond(state):
        it, _, _, done = state
        return (it < opts.max_iterations) & ~done

    def body(state):
        it, s, c, _ = state
        s_new = kal.resolve(model, gains, b_at(s))
        step = s_new - s

        def shrink(carry):
            alpha, _ = carry
            return alpha * 0.5, cost(s + 0.5 * alpha * step)

        c_new = cost(s_new)
        alpha, c_try = jax.lax.while_loop(
            lambda carry: (carry[1] > c) & (carry[0] > 1.0 / 64), shrink, (1.0, c_new))
        s_next = s + alpha * step
        ds = alpha * step
        px = data.sigma * jnp.sqrt(jnp.max(jnp.einsum("fd,fde,fe->f", ds, Hs, ds)))
        return it + 1, s_next, jnp.minimum(c_try, c), px <= opts.tol

    state = (jnp.asarray(0), s1, cost(s1), jnp.asarray(False))
    it, s, _, done = jax.lax.while_loop(cond, body, state)
    return s, it, done


class MapSolution(eqx.Module):
    """What :func:`_solve_core` returns: the MAP solve of one padded record (or window),
    leading axis the padded frames.  The per-frame fields (:attr:`PER_FRAME`) are named as
    :class:`~jaxresect.smoothing.Smoothed`'s, except ``state_variance`` (``Smoothed`` holds its
    square root, ``state_sigmas``)."""

    R: Float[Array, "F 3 3"]
    t: Float[Array, "F 3"]
    coordinates: Float[Array, "F 6"]
    """The MAP pose coordinates ``z = C s``."""
    state: Float[Array, "F D"]
    """The MAP states ``s``."""
    covariance: Float[Array, "F 6 6"]
    """The posterior covariance of the pose coordinates (Kalman smoother at the first
    linearisation)."""
    pose_covariance: Float[Array, "F 6 6"]
    """The same, in the tangent of ``Resection.pose_covariance``."""
    state_variance: Float[Array, "F D"]
    """The posterior variance of each state component."""
    rms_px: Float[Array, " F"]
    status: Int[Array, " F"]
    log_evidence: Float[Array, ""]
    """The whole record's evidence (linearised at the per-frame poses)."""
    iterations: Int[Array, ""]
    converged: Bool[Array, ""]
    next_mean: Float[Array, " D"] | None = None
    """Windows (``keep``): the filter's prediction of frame ``keep`` from the kept frames,
    the next window's first-state prior (with :attr:`next_covariance`); else None."""
    next_covariance: Float[Array, "D D"] | None = None
    kept_log_likelihood: Float[Array, ""] | None = None
    """Windows: the kept frames' log-likelihood terms; else None."""

    PER_FRAME: ClassVar[tuple[str, ...]] = (
        "R", "t", "coordinates", "state", "covariance", "pose_covariance", "state_variance",
        "rms_px", "status")

    def next_start(self) -> _Start:
        """The next window's first-state prior."""
        return _Start.of_prediction(self.next_mean, self.next_covariance)


class _Refined(eqx.Module):
    """The refinement's outcome, a decision of the MAP solve: the states it ends at and how."""

    state: Array
    """``(F, D)`` the MAP states."""
    iterations: Array
    converged: Array

    @classmethod
    def like(cls, F: int, D: int) -> _Refined:
        return cls(state=jax.ShapeDtypeStruct((F, D), np.float64),
                   iterations=jax.ShapeDtypeStruct((), np.int32),
                   converged=jax.ShapeDtypeStruct((), bool))


@_compile.filter_jit
def _refined(prior, dt, data, chart, gains, s1, opts, start, mesh, polish: bool) -> _Refined:
    """The refinement (:func:`_refine`); with ``polish``, then one Newton step with the exact
    Hessian.  The quasi-Newton steps converge linearly and stop at ``opts.tol``, where an
    eager answer stops (the refinement's tolerance is the answer's); under a transformation
    (``jit``, ``vmap``, a derivative) the Newton step takes the states to the optimum to
    rounding, so that the implicit function theorem's derivative is the optimum's, the same
    whatever rounding the refinement's inputs came with (``vmap``'s batched first pass rounds
    otherwise than the eager one, and can stop the refinement one step apart)."""
    s, it, done = _refine(prior, dt, data, chart, gains, s1, opts, start, mesh)
    if not polish:
        return _Refined(state=s, iterations=it.astype(jnp.int32), converged=done)
    theta = (prior, dt, data, chart, start)
    g = _stationarity(s, theta, mesh=mesh)
    new = s - _hessian_solve(s, theta, g, mesh=mesh)
    better = jnp.all(jnp.isfinite(new)) & (
        jnp.sum(_stationarity(new, theta, mesh=mesh) ** 2) < jnp.sum(g ** 2))
    return _Refined(state=jnp.where(better, new, s), iterations=it.astype(jnp.int32),
                    converged=done)


def _first_pass(prior: AbstractPrior, dt, lin: Linearisation,
                start: _Start | None = None) -> kal.Smoothed:
    """The Kalman filter and smoother at the first linearisation: the Gauss-Newton step, the
    posterior covariances and the evidence (:func:`jaxresect.smoothing.kalman.smooth`)."""
    a = _first_pass_arrays(prior, dt, lin, start)
    gains = kal.Gains(P=a.pop("P"), Hs=a.pop("Hs"))
    return kal.Smoothed(**a, gains=gains)


@_exported.kept_filtered("smoothing.map._first_pass")
@_compile.filter_jit
def _first_pass_arrays(prior, dt, lin, start) -> dict:
    """:func:`_first_pass` as a flat dict of arrays (a kept program's output is plain)."""
    r = kal.smooth(_model(prior, dt, start), lin.L, lin.nu, lin.used, covariance=True)
    fields = {f.name: getattr(r, f.name) for f in dataclasses.fields(r)
              if f.name != "gains" and getattr(r, f.name) is not None}
    return {**fields, "P": r.gains.P, "Hs": r.gains.Hs}


def _solve_core(prior: AbstractPrior, dt, data: _Data, chart: Chart, lin: Linearisation, opts,
                start: _Start | None = None, mesh: Mesh | None = None,
                keep=None) -> MapSolution:
    """The MAP solve.  ``start``: the first state's prior (windows); ``mesh``: shard the
    per-frame parts over its ``"frames"`` axis (the scans run replicated); ``keep``: the
    frames of this window that are kept (windows; then the filter's prediction for the next
    window's first frame and the evidence of the kept frames are returned too).

    Three parts: the Kalman pass (the first Gauss-Newton step, the covariances, the evidence);
    the quasi-Newton refinement from its mean, a decision (:func:`jaxresect._runtime.decisions.
    decide`: the same states whatever transformation the call is under); and the solution at
    those states, with the implicit function theorem's derivative (:func:`_map_states`)."""
    first = _first_pass(prior, dt, lin, start)
    F, D = first.mean.shape

    # everything the decision looks at passes through decide's arguments (dt too: an array of
    # intervals may be traced), never a closure
    inputs = (prior, dt, data, chart, first.gains, first.mean, start)
    polish = not all_known(inputs)     # traced: the Newton step (see _refined)

    def step(prior, dt, data, chart, gains, s1, start):
        return _refined(prior, dt, data, chart, gains, s1, opts, start, mesh, polish)

    refined = decide(step, _Refined.like(F, D), *inputs)
    return _solution(prior, dt, data, chart, lin, first, refined, start, mesh, keep)


@_exported.kept_filtered("smoothing.map._solution", out=MapSolution)
@_compile.filter_jit
def _solution(prior, dt, data, chart, lin, first, refined: _Refined, start, mesh,
              keep) -> MapSolution:
    """The MAP solution at the refined states (module docstring of :func:`_solve_core`)."""
    model = _model(prior, dt, start)
    s = _map_states(refined.state, prior, data, chart, start, dt=dt, mesh=mesh)
    z = s @ model.C.T
    R, t = jax.vmap(chart.to_pose)(z)
    Jc = jax.vmap(chart.camera_jacobian)(z)
    pose_cov = jnp.einsum("fij,fjk,flk->fil", Jc, first.pose_cov, Jc)
    # RMS reprojection error at the smoothed poses (all visible targets)
    proj = per_frame(
        lambda zz, p, o, w: _project(data.camera, data.distorted, chart, zz, p), data, mesh, z,
        data.weights)
    vis = data.weights > 0
    e2 = jnp.where(vis, jnp.sum((data.observed - proj) ** 2, -1), 0.0)
    rms = jnp.sqrt(jnp.sum(e2, -1) / jnp.maximum(jnp.sum(vis, -1), 1))
    rms = jnp.where(jnp.sum(vis, -1) > 0, rms, jnp.nan)
    finite = jnp.all(jnp.isfinite(z), -1) & jnp.all(jnp.isfinite(first.pose_cov), (-1, -2))
    status = jnp.where(finite & first.ok, Status.OK, Status.DEGENERATE_GEOMETRY)
    m_next = P_next = kept_loglik = None
    if keep is not None:
        # the next window's prior: the filter's prediction of frame `keep` from the kept
        # frames, their measurements linearised at the MAP trajectory (the point of
        # linearisation moves with the inputs too: the windows' derivative is exact)
        H, g, _, _ = _measurements(data, chart, z, mesh, replicate=False)
        eta = jnp.einsum("fij,fj->fi", H, z) + g
        Lz, nuz, usedz = replicated(_whiten(H, eta, data.used), mesh)
        m_next, P_next = kal.predict(model, Lz, nuz, usedz, keep)
        kept = jnp.arange(z.shape[0]) < keep
        kept_loglik = jnp.sum(jnp.where(kept, first.frame_loglik, 0.0))
    return MapSolution(
        R=R, t=t, coordinates=z, state=s, covariance=first.pose_cov, pose_covariance=pose_cov,
        state_variance=first.state_var, rms_px=rms, status=status.astype(jnp.int32),
        log_evidence=first.loglik + lin.constant, iterations=refined.iterations,
        converged=refined.converged, next_mean=m_next, next_covariance=P_next,
        kept_log_likelihood=kept_loglik)


@_compile.filter_jit
def _log_evidence(prior: AbstractPrior, lin: Linearisation):
    return kal.loglik(_model(prior, lin.interval), lin.L, lin.nu, lin.used) + lin.constant
