"""Derivatives of :func:`jaxresect.smooth` with respect to its inputs.

:func:`~jaxresect.smooth` makes discrete choices on the host: which frames have a valid
per-frame pose, which targets are outliers, the frame bucket, and (``learn=True``) the prior's
parameters, fitted by BFGS.  So a call whose inputs are traced (``jax.grad``, ``jax.jacfwd``,
``jax.jvp``, with respect to the targets, the camera, the observations, ``sigma_px``, the
``pivot``, or with ``learn=False`` the prior's parameters) goes through one
:func:`jax.custom_jvp`:

* the **answer** is the eager call's, on the inputs' values (the differentiated path is the
  answer path: the derivative is taken at the minimum the eager call returns);
* the **tangent** is the forward derivative of the same solve, written in JAX with the host's
  discrete choices held: the per-frame resections (:func:`jaxresect.resection.report_at`: the
  report at the eager per-frame minima, differentiated through the implicit function theorem
  there, no search), the pooled ``sigma_px``, the chart, the linearisation, the Kalman
  smoother (covariances, evidence) and the MAP refinement (started at the eager MAP states;
  implicit differentiation through its optimum, ``smoothing._map._map_states``).  Reverse mode
  transposes that tangent.

With ``learn=True`` (Whittle's likelihood, the default) the learned prior's response to the
data is part of the derivative: the implicit function theorem at Whittle's optimum
(:func:`_learned_prior`).  With ``learn="evidence"`` the learned prior is held at its fitted
value (the derivative of the MAP trajectory under that prior).  With ``learn=False`` the
prior's parameters are inputs like the others.

In windows (``chunk_frames`` shorter than the video) the tangent follows the same windows
(:func:`_resolve_windows`): each window's first state's prior is the filter's prediction from
the window before, linearised at its MAP poses, and its tangent carries into the next window.
Not supported under :func:`jax.jit` or :func:`jax.vmap` (the host's choices need the inputs'
values).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._eager_derivative import at_eager_answer, is_traced
from ._runtime import compile as _compile
from .smoothing.chart import mean_chart
from .smoothing.map import MapSolution, _solve_core, _Start
from .smoothing.measurement import (
    Linearisation,
    _linearise_initial,
    record_data,
    start_coordinates,
    window_of,
)
from .smoothing.mesh import bucket
from .smoothing.smoother import _frame_steps, smooth
from .status import Status

__all__ = ["smooth_traced"]

_FIELDS = ("R", "t", "covariance", "pose_covariance", "coordinates", "state", "state_sigmas",
           "rms_px", "sigma_px", "log_evidence_value")
"""The fields of :class:`~jaxresect.smoothing.Smoothed` that carry derivatives."""

_NOT_EAGER = ("jaxresect.smooth: derivatives are taken at the eager solution, outside jax.jit "
              "and jax.vmap (its frame selection and learned prior are host decisions); call "
              "jax.grad / jax.jacfwd / jax.jvp on it directly")


def smooth_traced(camera, object_points, image_points, visible, kw: dict):
    """:func:`jaxresect.smooth` (keyword arguments ``kw``) on traced inputs; see the module."""
    F = np.shape(image_points)[0]
    chunk = kw["chunk_frames"]
    windows = (chunk, kw["overlap"]) if chunk is not None and chunk < F else None
    if is_traced(visible, kw["init"]):
        raise ValueError("arguments 'visible' and 'init' cannot be traced (they select and "
                         "start; they have no derivative)")
    learn = kw["learn"]
    theta = (camera, object_points, image_points, kw["sigma_px"],
             kw["prior"] if learn is False else None, kw["pivot"])

    def host(values):
        cam, X, x, sig, prior, pivot = values
        args = {**kw, "prior": kw["prior"] if prior is None else prior, "sigma_px": sig,
                "pivot": pivot}
        return smooth(cam, X, x, visible, **args)

    def resolve(sm, values):
        vis, w = _weights(sm, np.asarray(values[2], dtype=float), visible, kw["robust"])
        fit = vis if kw["robust"] is None else vis & ~np.asarray(sm.raw.outliers)
        held = _Held(init=sm.raw.to_opencv(), fit=fit, w=w, prior=sm.prior, state=sm.state)
        _, steps = _frame_steps(kw["times"], F, kw["fps"])
        cfg = _Config(valid=_Mask(np.asarray(sm.raw.status) == Status.OK),
                      learned=sm.learning is not None and sm.learning.method == "whittle",
                      fps=sm.fps, options=sm.options, distorted=values[0].has_distortion,
                      robust=kw["robust"], steps=None if steps is None else _Mask(steps, float),
                      windows=windows)
        if windows is None:
            return lambda th: _resolve(th, held, cfg)
        return lambda th: _resolve_windows(th, held, cfg)

    sm, out = at_eager_answer(theta, host, resolve, _FIELDS, _NOT_EAGER)
    return eqx.tree_at(lambda s: [getattr(s, k) for k in _FIELDS], sm,
                       [out[k] for k in _FIELDS])


def _weights(sm, x, visible, robust) -> tuple[np.ndarray, np.ndarray]:
    """``(F, n)`` the visible targets, and the measurements :func:`~jaxresect.smooth` used
    (visible targets of frames with a valid per-frame pose, outliers out, as eagerly)."""
    F, n = x.shape[:2]
    valid = np.asarray(sm.raw.status) == Status.OK
    vis = np.all(np.isfinite(x), -1)
    if visible is not None:
        vis = vis & np.broadcast_to(np.asarray(visible), (F, n))
    w = vis & valid[:, None]
    if robust is not None:
        w = w & ~np.asarray(sm.raw.outliers)
    return vis, w


class _Mask:
    """An array held static under :func:`equinox.filter_jit` (hashed by value): the frames
    with a valid per-frame pose (boolean) select host-side gap filling in the learned prior;
    the intervals between frames (float) place the pose series on its grid."""

    def __init__(self, a, dtype=bool):
        self.a = np.asarray(a, dtype)
        self._hash = hash((self.a.shape, self.a.tobytes()))

    def __hash__(self):
        return self._hash

    def __eq__(self, other):
        return isinstance(other, _Mask) and np.array_equal(self.a, other.a)


class _Held(eqx.Module):
    """The eager answer's choices that enter the tangent program as arrays (traced: a new
    call with new values reuses the compiled program)."""

    init: tuple
    """``(rvecs, tvecs)`` the eager per-frame poses: the minima the report is taken at."""
    fit: np.ndarray
    """``(F, n)`` the targets each per-frame pose was fitted to (visible, outliers out)."""
    w: np.ndarray
    prior: object
    """The prior the eager call used (learned, or the given one)."""
    state: jax.Array
    """``(F, D)`` the eager MAP states (the refinement starts there)."""


class _Config(eqx.Module):
    """The eager answer's choices that shape the tangent program (static)."""

    valid: _Mask = eqx.field(static=True)
    learned: bool = eqx.field(static=True)
    fps: float = eqx.field(static=True)
    options: object = eqx.field(static=True)
    distorted: bool = eqx.field(static=True)
    robust: str | None = eqx.field(static=True)
    steps: _Mask | None = eqx.field(static=True, default=None)
    """``(F,)`` the intervals between frames (``smooth(times=)``), or None (``1 / fps``)."""
    windows: tuple[int, int] | None = eqx.field(static=True, default=None)
    """``(chunk_frames, overlap)`` when the answer was smoothed in windows, else None."""

    @property
    def window_size(self) -> int:
        """The compiled frame count of one window (as :func:`~jaxresect.smooth` pads it)."""
        return bucket(sum(self.windows))


def _setup(theta, held: _Held, cfg: _Config, size: int):
    """The smoothing problem in JAX as a function of ``theta`` with the eager answer's choices
    held: the per-frame data and starting coordinates padded to ``size`` frames, the chart,
    ``sigma_px``, the whole record's linearisation and the prior (learned: its response to
    the data).  Shared by the one-window and the windowed tangents."""
    from .resection.solve import report_at

    camera, X, x, sig, prior, pivot = theta
    learned = prior is None and cfg.learned
    prior = held.prior if prior is None else prior
    opts = cfg.options
    w = held.w
    X = jnp.asarray(X, dtype=float)
    x = jnp.asarray(x, dtype=float)
    F = x.shape[0]
    valid = cfg.valid.a
    # the per-frame minima: the eager poses, differentiated through the implicit function
    # theorem there (the final eager adjustment is plain least squares on the fitted targets)
    raw = report_at(camera, X, x, held.fit, held.init)
    if sig is None:
        red = jnp.where(valid, raw.redundancy, 0.0)
        s0 = jnp.where(valid, raw.sigma0, 0.0)
        sigma = jnp.sqrt(jnp.sum(s0 ** 2 * red) / jnp.maximum(jnp.sum(red), 1.0))
    else:
        sigma = jnp.asarray(sig, dtype=float)
    pivot = X.reshape(-1, 3).mean(0) if pivot is None else jnp.asarray(pivot, dtype=float)
    vR = jnp.asarray(valid)
    chart = mean_chart(jnp.where(vR[:, None, None], raw.R, jnp.eye(3)),
                       jnp.where(vR[:, None], raw.t, 0.0), vR, pivot)
    # the record and its start coordinates as the eager smoother builds them
    # (jaxresect.smoothing._measurement: one builder), padded to ``size`` frames; one device
    # (the tangent program is not sharded; the answer was, with ``devices``)
    record = record_data(camera, X, x, jnp.asarray(w), valid, sigma, robust=cfg.robust,
                         distorted=cfg.distorted or camera.has_distortion,
                         robust_scale=opts.robust_scale)
    data, z0 = window_of(record, start_coordinates(chart, raw.R, raw.t, valid), 0, F, size)
    L, nu, used, const, _, Rbar, y, _ = _linearise_initial(data, chart, z0, None)
    dt = 1.0 / cfg.fps
    steps = None if cfg.steps is None else jnp.concatenate(
        [jnp.asarray(cfg.steps.a), jnp.full(size - F, dt)])
    lin = Linearisation(L=L, nu=nu, used=used, constant=const, dt=dt, steps=steps)
    if learned:
        prior = _learned_prior(prior, y[:F], valid, Rbar, dt,
                               None if cfg.steps is None else cfg.steps.a)
    return data, z0, chart, prior, lin


def _outputs(sol: MapSolution, sigma, log_evidence) -> dict:
    """A solution's fields under the names of :class:`~jaxresect.smoothing.Smoothed`'s (the
    ones that carry derivatives, :data:`_FIELDS`)."""
    return {"R": sol.R, "t": sol.t, "covariance": sol.covariance,
            "pose_covariance": sol.pose_covariance, "coordinates": sol.coordinates,
            "state": sol.state, "state_sigmas": jnp.sqrt(jnp.clip(sol.state_variance, 0.0)),
            "rms_px": sol.rms_px, "sigma_px": sigma, "log_evidence_value": log_evidence}


@_compile.filter_jit
def _resolve(theta, held: _Held, cfg: _Config) -> dict:
    """The smoothing solve in JAX as a function of ``theta`` with the eager answer's discrete
    choices held (``held``, ``cfg``): what the tangents are taken of.  Compiled once per
    shape and set of choices, so repeated derivatives (an optimisation over the targets, a
    sensitivity study) reuse it."""
    F = theta[2].shape[0]
    size = bucket(F)
    data, _, chart, prior, lin = _setup(theta, held, cfg, size)
    # the refinement starts at the eager MAP states (the minimum under the prior's value)
    sol = _solve_core(prior, lin.interval, data, chart, lin, cfg.options, None, None,
                      s_known=_padded_states(held, size), known=jnp.arange(size) < F)
    return _outputs(_cut(sol, F), data.sigma, sol.log_evidence)


@_compile.filter_jit
def _resolve_windows(theta, held: _Held, cfg: _Config) -> dict:
    """:func:`_resolve` for an answer smoothed in windows (``chunk_frames``): the same windows
    as :func:`~jaxresect.smooth`, each window's first state's prior the filter's prediction
    from the window before (so the derivative carries across windows), the windows one
    :func:`jax.lax.scan` over :func:`_window` (one compiled body)."""
    chunk, overlap = cfg.windows
    F = theta[2].shape[0]
    size = cfg.window_size
    starts = np.arange(0, F, chunk)
    data, z0, chart, prior, lin = _setup(theta, held, cfg, int(starts[-1]) + size)
    s_known = _padded_states(held, int(starts[-1]) + size)
    _, _, P0, _ = prior.state_space(lin.dt)

    def one(start, window):
        a, n_in, keep = window
        sol, kept_evidence = _window(data, z0, lin.steps, chart, prior, s_known, start, a,
                                     n_in, keep, size=size, options=cfg.options, dt=lin.dt)
        return sol.next_start(), (_cut(sol, chunk), kept_evidence)

    windows = (jnp.asarray(starts), jnp.asarray(np.minimum(chunk + overlap, F - starts)),
               jnp.asarray(np.minimum(chunk, F - starts), jnp.int32))
    first = _Start.of_prediction(jnp.zeros(P0.shape[0], P0.dtype), P0)
    _, (parts, evidence) = jax.lax.scan(one, first, windows)
    # the windows' kept frames, one after the other
    sol = eqx.tree_at(lambda q: [getattr(q, k) for k in MapSolution.PER_FRAME], parts,
                      [getattr(parts, k).reshape((-1,) + getattr(parts, k).shape[2:])
                       for k in MapSolution.PER_FRAME])
    return _outputs(_cut(sol, F), data.sigma, jnp.sum(evidence))


def _cut(sol: MapSolution, k: int) -> MapSolution:
    """The solution's first ``k`` frames (its :attr:`MapSolution.PER_FRAME` fields cut); the
    next window's start is dropped."""
    sol = eqx.tree_at(lambda q: [getattr(q, f) for f in MapSolution.PER_FRAME], sol,
                      [getattr(sol, f)[:k] for f in MapSolution.PER_FRAME])
    return eqx.tree_at(lambda q: (q.next_mean, q.next_covariance), sol, (None, None),
                       is_leaf=lambda a: a is None)


def _padded_states(held: _Held, size: int):
    """``(size, D)``: the eager MAP states, zero-padded (the padding is not ``known``)."""
    F, D = held.state.shape
    return jnp.zeros((size, D), held.state.dtype).at[:F].set(held.state)


def _window(data, z0, steps, chart, prior, s_known, start: _Start, a, n_in, keep, *,
            size: int, options, dt: float) -> tuple[MapSolution, jax.Array]:
    """One window of :func:`_resolve_windows`: frames ``a .. a + n_in - 1`` of the padded
    record (``data``, ``z0``, ``steps``), solved with the first state's prior ``start``; the
    outputs of its ``keep`` first frames are the answer's.  Returns the solution and the
    kept frames' evidence."""
    def part(arr):
        return jax.lax.dynamic_slice_in_dim(arr, a, size, 0)

    inside = jnp.arange(size) < n_in
    d, zw = window_of(data, z0, a, n_in, size)
    L, nu, u, const, const_f, *_ = _linearise_initial(d, chart, zw, None)
    st = None if steps is None else jnp.where(inside, part(steps), dt)
    lin = Linearisation(L=L, nu=nu, used=u, constant=const, dt=dt, steps=st)
    sol = _solve_core(prior, lin.interval, d, chart, lin, options, start, None, keep,
                      s_known=part(s_known), known=inside)
    kept = jnp.arange(size) < keep
    return sol, sol.kept_log_likelihood + jnp.sum(jnp.where(kept, const_f, 0.0))


def _learned_prior(prior, y, valid, R, dt, steps=None):
    """The learned ``prior`` (Whittle's optimum ``u*`` over the logarithms of its free
    parameters) as a function of the pose series ``y`` and its mean covariance ``R``, by the
    implicit function theorem: ``du = -H^-1 d(grad_u W)``, with ``H`` the Hessian of Whittle's
    objective ``W`` at ``u*``.  Written as one Newton step from ``u*`` whose primal change is
    removed, so the value stays the eager call's."""
    from jax.flatten_util import ravel_pytree

    from .smoothing import learning as lrn

    if not prior.free:
        return prior
    u0, unravel = ravel_pytree(lrn._pack(prior))
    spec = lrn.periodogram(*lrn.gridded(y, valid, steps, dt), prior.differences)

    def objective(u, spec, R):
        return lrn.whittle(lrn._unpack(prior, unravel(u)), spec, R, dt)

    g = jax.grad(objective)(u0, spec, R)
    H = jax.hessian(objective)(u0, jax.lax.stop_gradient(spec), jax.lax.stop_gradient(R))
    du = -jnp.linalg.solve(jax.lax.stop_gradient(H), g - jax.lax.stop_gradient(g))
    return lrn._unpack(prior, unravel(u0 + du))
