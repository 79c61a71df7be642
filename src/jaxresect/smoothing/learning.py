"""Learning a motion prior's parameters by maximising the marginal likelihood.

The data are the per-frame pose coordinates ``y_k`` (the per-frame resections in the chart of
:mod:`jaxresect.smoothing.chart`) with their covariances ``R_k = H_k^-1``: the Gaussian
pseudo-measurements of the linearised state-space model ``y_k = C x_k + e_k``.  Two objectives:

* ``"whittle"`` (default): Whittle's frequency-domain form of the log marginal likelihood
  (Whittle 1953; Dzhaparidze 1986) of the ``d``-times differenced series (``d`` the prior's
  unit roots, so the series is stationary and the diffuse start drops out)::

      -log p(y)  ~=  sum_j  log det S(w_j) + Y_j^H S(w_j)^-1 Y_j / N        (j = 1 .. (N-1)/2)

  with ``Y_j`` the discrete Fourier transform of the differenced series and
  ``S(w) = |1 - e^{-iw}|^{2d} (diag_i S_i(w) + R)`` its 6x6 spectral density: the prior's
  per-DOF spectra ``S_i(w) = |c (e^{iw} I - A_i)^-1|^2_{Q_i}`` (exact for the *sampled*
  process, from the same ``A, Q`` as the smoother) plus the time-averaged measurement
  covariance ``R`` (full 6x6: the per-frame errors of the six DOFs are correlated).  It is
  asymptotically the exact evidence; it ignores the ends of the record and the slow change of
  ``R_k`` along it (gaps are filled by linear interpolation).  One evaluation is a batch of
  6x6 Cholesky factorisations over the frequencies: no recursion over frames.
* ``"evidence"``: the exact log marginal likelihood of the pseudo-measurements by the Kalman
  filter (:func:`jaxresect.smoothing.kalman.loglik`), started from the Whittle optimum — O(F) per
  evaluation with a sequential scan, differentiated in reverse mode: slower.

Both minimise over the logarithms of the free parameters with ``optimistix.BFGS``; initial
values come from the data (variance of the differenced series minus its noise, the
periodogram's peak) unless the prior carries them.
"""

from __future__ import annotations

import dataclasses
from math import comb

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jax.flatten_util import ravel_pytree

from .._numerics import linalg as _la
from .._numerics.implicit import at_minimum
from .._runtime import compile as _compile
from .._runtime import exported as _exported
from .._runtime.decisions import values_of
from . import kalman as kal
from .priors import AbstractPrior, DampedOscillator

__all__ = ["Spectrum", "periodogram", "spectral_density", "whittle", "fit", "learned", "Fitted",
           "LearnInfo"]


@dataclasses.dataclass(frozen=True)
class LearnInfo:
    """How the learning went."""

    method: str
    """``"whittle"``, ``"evidence"`` or ``"none"`` (nothing to learn)."""
    steps: int
    """BFGS iterations (both stages together for ``"evidence"``)."""
    converged: bool
    """Whether BFGS met its tolerance."""
    objective: float
    """The final objective (negative log likelihood per frequency or per frame)."""


N_BINS = 512
"""Frequency bins of the Whittle likelihood (a fixed number: one compiled objective for every
record length)."""


class Spectrum(eqx.Module):
    """The binned cross-periodogram of the differenced pose series (host-computed).

    The ``M = (N - 1) / 2`` Fourier frequencies ``w_j = 2 pi j / N`` are grouped into at most
    :data:`N_BINS` bins of consecutive frequencies, logarithmically spaced (each low frequency
    its own bin; at high frequencies, where spectra are smooth, a bin spans ~1.5 % of its
    frequency), and the spectral density is taken as constant over a bin.

    Attributes:
        omega: ``(K,)`` mean angular frequency of each bin, rad per frame.
        count: ``(K,)`` Fourier frequencies in each bin (0 for padding).
        P: ``(K, 6, 6)`` ``sum_j Re(Y_j Y_j^H) / N`` over the bin (``Y_j`` the DFT).
        n: length ``N`` of the differenced series.
    """

    omega: jax.Array
    count: jax.Array
    P: jax.Array
    n: jax.Array


def _gap_weights(valid):
    """Linear interpolation over the gaps of a series as ``(i0, i1, a)``: the filled series is
    ``(1 - a) y[i0] + a y[i1]`` (``np.interp``'s: constant beyond the ends).  ``valid`` may
    be traced (a decision of the solve): the indices come from running maxima and minima."""
    valid = jnp.asarray(valid, bool)
    F = valid.shape[0]
    t = jnp.arange(F)
    before = jax.lax.cummax(jnp.where(valid, t, -1))                  # last valid <= t
    after = jax.lax.cummin(jnp.where(valid, t, F), reverse=True)      # first valid >= t
    i0 = jnp.where(before < 0, after, before)
    i1 = jnp.where(after >= F, i0, after)
    i0 = jnp.clip(i0, 0, F - 1)
    i1 = jnp.clip(i1, 0, F - 1)
    span = i1 - i0
    a = jnp.where(span > 0, (t - i0) / jnp.maximum(span, 1), 0.0)
    return i0, i1, a


def _fill_gaps(y, valid):
    i0, i1, a = _gap_weights(valid)
    return (1.0 - a)[:, None] * y[i0] + a[:, None] * y[i1]


def periodogram(y, valid: np.ndarray, d: int, bins: int = N_BINS) -> Spectrum:
    """Binned cross-periodogram of the ``d``-times differenced series ``y (F, 6)`` (gaps
    filled by linear interpolation), differentiable with respect to ``y`` (JAX; ``y`` and
    ``valid`` may be traced)."""
    x = jnp.diff(_fill_gaps(jnp.asarray(y, float), valid), n=d, axis=0)
    N = x.shape[0]
    M = (N - 1) // 2
    if M < 1:
        raise ValueError(f"argument 'image_points': {N + d} frames are too few to learn a prior")
    Y = jnp.fft.fft(x, axis=0)[1:M + 1]
    edges = np.unique(np.round(np.geomspace(1, M + 1, bins + 1)).astype(int))
    edges[0], edges[-1] = 1, M + 1
    j = np.arange(1, M + 1)
    which = np.searchsorted(edges, j, side="right") - 1
    K = len(edges) - 1
    cross = (Y.real[:, :, None] * Y.real[:, None, :] + Y.imag[:, :, None] * Y.imag[:, None, :])
    P = jax.ops.segment_sum(cross / N, jnp.asarray(which), num_segments=bins)
    count = np.zeros(bins)
    np.add.at(count, which, 1.0)
    omega = np.full(bins, np.pi / 2)
    wsum = np.zeros(bins)
    np.add.at(wsum, which, 2 * np.pi * j / N)
    omega[:K] = wsum[:K] / np.maximum(count[:K], 1)
    return Spectrum(omega=jnp.asarray(omega), count=jnp.asarray(count), P=jnp.asarray(P),
                    n=jnp.asarray(float(N)))


def _row_solve(M, c):
    """``h = c M^-1`` for complex ``M (..., m, m)`` (Gaussian elimination without pivoting,
    unrolled; ``M`` is triangular or well conditioned here) and a real row ``c (m,)``."""
    m = M.shape[-1]
    # solve M^T h^T = c^T: rows of M^T are columns of M
    a = [[M[..., j, i] for j in range(m)] for i in range(m)]  # a[i][j] = (M^T)[i, j]
    b = [jnp.full(M.shape[:-2], c[i], dtype=M.dtype) for i in range(m)]
    for k in range(m):
        for i in range(k + 1, m):
            f = a[i][k] / a[k][k]
            for j in range(k, m):
                a[i][j] = a[i][j] - f * a[k][j]
            b[i] = b[i] - f * b[k]
    h = [None] * m
    for i in reversed(range(m)):
        s = b[i]
        for j in range(i + 1, m):
            s = s - a[i][j] * h[j]
        h[i] = s / a[i][i]
    return jnp.stack(h, -1)


def spectral_density(prior: AbstractPrior, omega, dt) -> jax.Array:
    """``(M, 6)`` spectral density of each pose coordinate's ``d``-th difference (``d`` the
    prior's unit roots), for the process sampled at ``dt``: ``|1 - e^{-iw}|^{2d} h Q h^H`` with
    ``h = c (e^{iw} I - A)^-1``; the convention ``S(w) = sum_h gamma(h) e^{-iwh}``."""
    A, Q = prior.discretise(dt)                           # (6, m, m)
    c = np.asarray(prior.emission())
    m = A.shape[-1]
    w = jnp.asarray(omega)[:, None, None, None]           # (M, 1, 1, 1)
    em1 = -2.0 * jnp.sin(w / 2) ** 2 + 1j * jnp.sin(w)    # e^{iw} - 1, accurately
    eye = jnp.eye(m)
    M = em1 * eye + (eye - A)[None].astype(complex)       # (M, 6, m, m)
    h = _row_solve(M, c)                                  # (M, 6, m)
    S = jnp.real(jnp.einsum("...i,...ij,...j->...", h, Q[None].astype(complex), jnp.conj(h)))
    d = prior.differences
    if d:
        S = S * (4.0 * jnp.sin(jnp.asarray(omega) / 2) ** 2)[:, None] ** d
    return S


_density_compiled = _compile.filter_jit(spectral_density)
"""spectral_density as one compiled program (for the initial values: no eager operations)."""


def whittle(prior: AbstractPrior, spec: Spectrum, R, dt) -> jax.Array:
    """Whittle's negative log likelihood per Fourier frequency (constants dropped):
    ``sum_b count_b log det S(w_b) + tr(S(w_b)^-1 P_b)``, divided by the frequencies."""
    d = prior.differences
    Ssig = spectral_density(prior, spec.omega, dt)                      # (K, 6)
    g = (4.0 * jnp.sin(spec.omega / 2) ** 2) ** d                       # |1 - e^{-iw}|^{2d}
    S = jax.vmap(jnp.diag)(Ssig) + g[:, None, None] * R[None]

    def one(S, P, n):
        L, ok = _la.cholesky(S, loop=True)
        Sinv = _la.cho_solve(L, jnp.eye(6, dtype=S.dtype), loop=True)
        return n * 2.0 * jnp.sum(jnp.log(jnp.diagonal(L))) + jnp.sum(Sinv * P)

    vals = jax.vmap(one)(S, spec.P, spec.count)
    return jnp.sum(jnp.where(spec.count > 0, vals, 0.0)) / jnp.sum(spec.count)


# ------------------------------------------------------------------------- initial values
def _smooth_periodogram(P: np.ndarray, width: int) -> np.ndarray:
    if width <= 1:
        return P
    k = np.ones(width) / width
    return np.stack([np.convolve(P[:, i], k, mode="same") for i in range(P.shape[1])], 1)


def initial_values(prior: AbstractPrior, y: np.ndarray, valid: np.ndarray, R: np.ndarray,
                   dt: float) -> AbstractPrior:
    """The prior with every missing parameter filled from the data (moments / periodogram)."""
    R = np.asarray(R)
    yf = _fill_gaps(np.asarray(y, float), np.asarray(valid, bool))
    values = {}
    if isinstance(prior, DampedOscillator):
        c = prior.n_components
        N = len(yf)
        M = (N - 1) // 2
        om = 2 * np.pi * np.arange(1, M + 1) / N
        P = np.abs(np.fft.fft(yf - yf.mean(0), axis=0)[1:M + 1]) ** 2 / N
        P = _smooth_periodogram(P, max(1, M // 200)) - np.diag(R)[None]  # noise floor
        P = np.clip(P, 0.0, None) + 1e-300
        freq = np.zeros((c, 6))
        for i in range(6):
            if c == 1:
                freq[0, i] = om[np.argmax(P[:, i])]
            else:
                cdf = np.cumsum(P[:, i]) / np.sum(P[:, i])
                freq[:, i] = [om[min(np.searchsorted(cdf, (j + 0.5) / c), M - 1)]
                              for j in range(c)]
        freq = freq / (2 * np.pi * dt)
        var = np.clip(np.var(yf, axis=0) - np.diag(R), 0.05 * np.var(yf, axis=0), None)
        values = {"frequency": freq, "damping": np.full((c, 6), 0.2),
                  "sigma": np.broadcast_to(np.sqrt(var / c), (c, 6))}
    else:
        d = prior.differences
        x = np.diff(yf, n=d, axis=0)
        var = np.var(x, axis=0)
        noise = comb(2 * d, d) * np.diag(R)
        signal = np.clip(var - noise, 0.05 * var, None)
        probe = type(prior)(sigma=np.ones(6))
        grid = np.linspace(0.0, np.pi, 4097)[1:]
        v_unit = np.asarray(_density_compiled(probe, jnp.asarray(grid), dt)).mean(0)
        values = {"sigma": np.sqrt(signal / np.maximum(v_unit, 1e-300))}
    kw = {}
    for name in prior.parameter_names:
        given = getattr(prior, name)
        kw[name] = given if given is not None else values[name]
    return _rebuild(prior, kw)


def _rebuild(prior: AbstractPrior, values: dict) -> AbstractPrior:
    out = prior
    for name, v in values.items():
        v = jnp.asarray(v, dtype=float)
        out = eqx.tree_at(lambda p, n=name: getattr(p, n), out, v,
                          is_leaf=lambda x: x is None)
    return out


# --------------------------------------------------------------------------------- learning
def _pack(prior: AbstractPrior):
    return {n: jnp.log(getattr(prior, n)) for n in prior.free}


def _unpack(prior: AbstractPrior, u, lo: dict | None = None):
    """The prior with its free parameters ``exp(u)``, each logarithm within ``[lo, 40]``
    (``lo``: :func:`_floors`; default -40)."""
    out = prior
    for n, v in u.items():
        low = -40.0 if lo is None else lo.get(n, -40.0)
        out = eqx.tree_at(lambda p, n=n: getattr(p, n), out,
                          jnp.exp(jnp.clip(v, low, 40.0)), is_leaf=lambda x: x is None)
    return out


FLOOR_RATIO = 1e6
"""A learned noise level ``sigma`` is at least the one whose one-frame process variance of a
DOF's position is ``1 / FLOOR_RATIO`` of that DOF's measurement variance: a prior a thousand
times stiffer than the data in standard deviation, already a rigid constraint for the
answer.  Below it the MAP solve's Hessian is so ill-conditioned (1e10 and more between the
prior's blocks and the measurements') that its derivative is rounding (NaN at 1e-18: a
quiet or short record's learned sigma collapses towards zero); a parameter at this bound
gets the derivative of the bound (:func:`learned`)."""


def _floors(prior: AbstractPrior, R, dt) -> dict:
    """The logarithms' lower bounds of the free noise levels (``sigma``) of a complete
    ``prior`` (:data:`FLOOR_RATIO`; differentiable in ``R``)."""
    if "sigma" not in prior.free:
        return {}
    return {"sigma": _sigma_floor(prior, R, dt)}


GIVEN_FLOOR = 1e-2
"""A given noise level (held, or learning off) is raised to this fraction of the learning's
floor (:data:`FLOOR_RATIO`) when below it: low enough that a prior reused from another record
of the same scene is never touched, high enough that the MAP solve's derivative stays finite
(it was NaN at 1e-8)."""


def floored(prior: AbstractPrior, R, dt) -> AbstractPrior:
    """``prior`` with its noise level ``sigma`` at least :data:`GIVEN_FLOOR` of its floor
    (:data:`FLOOR_RATIO`): a given one (held, or learning off) below it is raised to it,
    since far below it the MAP solve's derivative is rounding (NaN), while a prior that much
    stiffer than the data is already rigid, so the answer does not change.  A raised value
    carries the derivative of the floor; a learned one is at its floor or above (the
    learning's) and is not touched."""
    if "sigma" not in prior.parameter_names or prior.sigma is None:
        return prior
    low = GIVEN_FLOOR * jnp.exp(_sigma_floor(prior, R, dt))
    known = values_of((prior.sigma, low))
    if known is not None:
        # eagerly: the prior as given unless raised (and then on the default device, as a
        # given one is: the floor is computed on the frames' mesh)
        s, lo = (np.asarray(v, float) for v in known)
        if not np.any(s < lo):
            return prior
        return eqx.tree_at(lambda p: p.sigma, prior, jnp.asarray(np.maximum(s, lo)))
    return eqx.tree_at(lambda p: p.sigma, prior,
                       jnp.where(prior.sigma < low, low, prior.sigma))


def _sigma_floor(prior: AbstractPrior, R, dt):
    """The logarithm of the lowest noise level ``sigma`` per DOF (:data:`FLOOR_RATIO`)."""
    shape = prior.parameter_shape("sigma")
    unit = eqx.tree_at(lambda p: p.sigma, prior, jnp.ones(shape), is_leaf=lambda x: x is None)
    _, Q, _ = unit.per_dof(jnp.asarray(dt, float))
    q = Q[..., 0, 0]
    r = jnp.clip(jnp.diagonal(jnp.asarray(R, float)), 1e-300, None)
    low = 0.5 * jnp.log(r / (FLOOR_RATIO * jnp.clip(q, 1e-300, None)))
    return jnp.clip(jnp.broadcast_to(low, shape), -40.0, 40.0)


# the two fits return the free parameters' logarithms (a dict of arrays, unpacked by the caller):
# plain containers, so that their programs are kept between processes (jaxresect._runtime.exported)
@_exported.kept_filtered("smoothing.learning._fit_whittle")
@_compile.filter_jit
def _fit_whittle(prior: AbstractPrior, spec: Spectrum, R, dt, rtol, atol, max_steps,
                 polish: bool):
    lo = _floors(prior, R, dt)

    def fn(u, _):
        return whittle(_unpack(prior, u, lo), spec, R, dt)

    solver = optx.BFGS(rtol=rtol, atol=atol)
    start = _raised(_pack(prior), lo)
    sol = optx.minimise(fn, solver, start, max_steps=max_steps, throw=False)
    # a parameter below its bound is at it (the objective is flat there)
    u = _raised(sol.value, lo)
    if polish:
        u = _polished(lambda v: fn(v, None), u, _active(u, lo))
    return u, sol.stats["num_steps"], sol.result == optx.RESULTS.successful, fn(u, None)


def _raised(u: dict, lo: dict) -> dict:
    """Each free parameter's logarithm at least its bound (:func:`_floors`)."""
    return {n: jnp.maximum(v, lo[n]) if n in lo else v for n, v in u.items()}


def _active(u: dict, lo: dict) -> dict:
    """Per free parameter, where its logarithm is at its bound (:func:`_floors`)."""
    return {n: (v <= lo[n] + 1e-9) if n in lo else jnp.zeros(jnp.shape(v), bool)
            for n, v in u.items()}


def _polished(objective, u, active, steps: int = 3):
    """``u`` after a few Newton steps with the exact Hessian, each kept where it shrinks the
    gradient: BFGS stops where the objective's change reaches its tolerance (the objective is
    flat there to rounding, the optimum known to ~1e-8), Newton where the gradient reaches
    rounding, so the learned prior is the optimum to rounding (the implicit function theorem's
    derivative is then exact, and the same whatever rounding its inputs came with)."""
    flat, unravel = ravel_pytree(u)
    held, _ = ravel_pytree(active)        # at a bound: held there
    f = lambda v: objective(unravel(v))  # noqa: E731

    def grad(v):
        return jnp.where(held, 0.0, jax.grad(f)(v))

    g = grad(flat)
    for _ in range(steps):
        H = jax.hessian(f)(flat)
        H = jnp.where(held[:, None] | held[None, :], jnp.diag(held.astype(H.dtype)), H)
        L, ok = _la.cholesky(H, loop=True)
        new = flat - _la.cho_solve(jnp.where(ok, L, jnp.eye(L.shape[0])), g, loop=True)
        g_new = grad(new)
        better = ok & jnp.all(jnp.isfinite(new)) & (jnp.sum(g_new ** 2) < jnp.sum(g ** 2))
        flat = jnp.where(better, new, flat)
        g = jnp.where(better, g_new, g)
    return unravel(flat)


@_exported.kept_filtered("smoothing.learning._fit_evidence")
@_compile.filter_jit
def _fit_evidence(prior: AbstractPrior, L, nu, used, dt, rtol, atol, max_steps, lo):
    n = jnp.maximum(jnp.sum(used), 1)

    def fn(u, _):
        A, Q, P0, C = _unpack(prior, u, lo).state_space(dt)
        return -kal.loglik(kal.Model(A=A, Q=Q, P0=P0, C=C), L, nu, used) / n

    solver = optx.BFGS(rtol=rtol, atol=atol)
    sol = optx.minimise(fn, solver, _pack(prior), max_steps=max_steps, throw=False)
    u = _raised(sol.value, lo)
    return u, sol.stats["num_steps"], sol.result == optx.RESULTS.successful, fn(u, None)


class Fitted(eqx.Module):
    """The prior's learning as its decision step returns it: the free parameters' logarithms
    at the optimum (``u``) and how the fit went."""

    u: dict
    """Free parameter name -> its logarithm at the optimum (``prior.parameter_shape``)."""
    steps: jax.Array
    """BFGS iterations (both stages together for ``"evidence"``)."""
    converged: jax.Array
    objective: jax.Array

    @classmethod
    def like(cls, prior: AbstractPrior) -> Fitted:
        """The decision's shapes and dtypes for ``prior`` (its free parameters)."""
        return cls(u={n: jax.ShapeDtypeStruct(prior.parameter_shape(n), np.float64)
                      for n in prior.free},
                   steps=jax.ShapeDtypeStruct((), np.int32),
                   converged=jax.ShapeDtypeStruct((), bool),
                   objective=jax.ShapeDtypeStruct((), np.float64))

    def info(self, method: str) -> LearnInfo:
        """The fit as :class:`LearnInfo` (concrete values: an eager call)."""
        return LearnInfo(method, int(self.steps), bool(self.converged), float(self.objective))


def fit(prior: AbstractPrior, y, valid, R, dt: float, *, method: str = "whittle",
        whitened=None, steps=None, tol: float = 1e-6, max_steps: int = 256,
        polish: bool = True) -> Fitted:
    """The decision step of the prior's learning (NumPy in, on the host): the free parameters
    of ``prior`` fitted to the pose series.

    Args:
        prior: the prior; ``None`` parameters are initialised from the data, given ones are
            the starting point; names in ``prior.fixed`` are held.
        y: ``(F, 6)`` per-frame pose coordinates; valid: ``(F,)`` which are measured.
        R: ``(6, 6)`` mean measurement covariance of ``y`` (for ``"whittle"``).
        dt: frame interval, seconds (the nominal one when ``steps`` are given).
        method: ``"whittle"`` or ``"evidence"`` (then ``whitened``, ``(L, nu, used)``: the
            whitened measurements of :mod:`jaxresect.smoothing.kalman` and the frames they
            count in, is needed).
        steps: ``(F,)`` (or longer, padded) intervals from each frame to the next, when the
            frames are not evenly spaced.  Whittle's likelihood needs a uniform series: when
            every interval is a whole number of ``dt`` (dropped frames), the series is placed
            on that grid with the dropped samples missing; otherwise it is taken as evenly
            spaced at ``dt`` (an approximation of the learning only).  The evidence uses the
            intervals exactly.
        tol: relative and absolute tolerance of the fit; max_steps: its iterations at most.
        polish: end Whittle's fit with Newton steps (:func:`_polished`), at the optimum to
            rounding: for derivatives (the smoother asks for it under a transformation; an
            eager answer stops at ``tol``).

    Returns:
        :class:`Fitted` (:func:`learned` turns it into the prior, with its derivative).
    """
    measured = np.asarray(valid, bool)
    yg, vg = gridded(np.asarray(y, float), measured, steps, dt)
    start = initial_values(prior, yg, vg, R, dt)
    if not start.free:
        return Fitted(u={}, steps=np.int32(0), converged=np.bool_(True),
                      objective=np.float64(np.nan))
    spec = periodogram(yg, vg, start.differences)
    u, n, ok, obj = _fit_whittle(start, spec, jnp.asarray(R), dt, tol, tol, max_steps,
                                 bool(polish))
    n, ok, obj = int(n), bool(ok), float(obj)
    if method == "evidence":
        fitted = _unpack(start, {k: np.asarray(v) for k, v in u.items()})
        L, nu, used = whitened
        used = jnp.asarray(measured) if used is None else used
        u, n2, ok, obj = _fit_evidence(fitted, L, nu, used, dt if steps is None else steps,
                                       tol, tol, max_steps, _floors(fitted, jnp.asarray(R), dt))
        n, ok, obj = n + int(n2), bool(ok), float(obj)
    return Fitted(u={k: np.asarray(v) for k, v in u.items()}, steps=np.int32(n),
                  converged=np.bool_(ok), objective=np.float64(obj))


def learned(prior: AbstractPrior, fitted: Fitted, y, valid, R, dt: float, *, method: str,
            steps=None) -> AbstractPrior:
    """The learned prior: ``prior`` with its free parameters at the fit (``fitted``, the
    decision of :func:`fit`), carrying their response to the data.

    With Whittle's likelihood the optimum ``u*`` moves with the pose series ``y`` and its
    covariance ``R``: the implicit function theorem there
    (:func:`jaxresect._numerics.implicit.at_minimum`, the gradient of Whittle's objective in
    ``u``).  With ``"evidence"`` the learned prior is held at its fitted value (the derivative
    of the MAP trajectory under that prior).
    """
    if not prior.free:
        return prior
    u, unravel = ravel_pytree(fitted.u)
    if method != "whittle":
        return _unpack(prior, unravel(jax.lax.stop_gradient(u)))
    yg, vg = gridded(y, valid, steps, dt)

    # everything the optimum depends on passes through ``theta`` (a custom_jvp's rule must not
    # close over traced values)
    # a parameter at its bound (:func:`_floors`) moves with the bound: its stationarity
    # condition is ``u - lo = 0``, the others' the objective's gradient
    def gradient(uu, theta):
        yy, RR, vv, pp = theta
        lo = _floors(_unpack(pp, unravel(jax.lax.stop_gradient(uu))), RR, dt)
        full = {n: lo.get(n, jnp.full(jnp.shape(v), -40.0)) for n, v in fitted.u.items()}
        low, _ = ravel_pytree(full)
        spec = periodogram(yy, vv, pp.differences)
        g = jax.grad(lambda v: whittle(_unpack(pp, unravel(v), lo), spec, RR, dt))(uu)
        held = jax.lax.stop_gradient(uu) <= jax.lax.stop_gradient(low) + 1e-9
        return jnp.where(held, uu - low, g)

    return _unpack(prior, unravel(at_minimum(gradient, None, u, (yg, R, vg, prior))))


MAX_GRID_GAP = 64
"""Most missing samples :func:`gridded` puts into one gap (about two seconds at 30 fps): a
longer gap is shortened to this many, so that a stray frame far away neither grows the
series nor weighs much on the spectrum (learning only: the smoother itself steps through
the true interval).  A grid of more than four times the frames is not built at all."""


def gridded(y, valid, steps, dt: float):
    """``(y, valid)`` on the uniform grid of ``dt`` when every interval in ``steps`` is a whole
    number of ``dt`` (to a quarter of one; dropped frames), the missing samples unmeasured
    (at most :data:`MAX_GRID_GAP` per gap, and the grid at most four times the frames);
    else (or ``steps`` None) as given.  ``y`` and ``valid`` may be JAX arrays (traced)."""
    if steps is None:
        return y, valid
    F = len(y)
    if F < 2:
        return y, valid
    r = np.asarray(steps, dtype=float)[:F - 1] / dt
    k = np.rint(r)
    near = k <= MAX_GRID_GAP + 1          # longer gaps are shortened: their phase is moot
    if np.any(k < 1) or np.any(np.abs(r - k)[near] > 0.25):
        return y, valid
    k = np.minimum(k, MAX_GRID_GAP + 1)
    if k.sum() > 4 * F:
        return y, valid
    at = np.concatenate([[0], np.cumsum(k)]).astype(int)
    if isinstance(y, np.ndarray) and isinstance(valid, np.ndarray):   # the decision step's
        vg = np.zeros(at[-1] + 1, bool)
        vg[at] = valid
        yg = np.zeros((at[-1] + 1,) + y.shape[1:], y.dtype)
        yg[at] = y
        return yg, vg
    vg = jnp.zeros(at[-1] + 1, bool).at[at].set(valid)
    return jnp.zeros((at[-1] + 1,) + y.shape[1:], y.dtype).at[at].set(y), vg
