"""The smoother with several cameras, their clocks apart: :func:`smooth_rig`.

Every frame of every camera is a measurement at its own time on camera 0's clock
(:func:`jaxresect.timeline.merged`): the continuous-time motion prior is discretised over the
intervals between them, so cameras at different frame rates, or with their shutters apart,
are one smoothing problem.  A sample's measurements are the reprojection residuals of every
camera that has a frame in it, through the rig (:func:`.measurement._project`); the per-frame
starts are the rig's joint resection of the samples (:func:`jaxresect.resect_rig`); from there
on it is :func:`jaxresect.smooth`'s solve, the same code.

**Offsets** (``offsets="estimate"``).  An unknown constant offset per camera is the one that
maximises the evidence of the whole record (the Kalman filter's marginal likelihood of every
camera's frames, each linearised at its own pose, under the prior learned from camera 0's
frames): a grid over ``+-offset_search`` seconds at a quarter of the shortest frame interval,
three finer grids in the best cell (to a few microseconds), and its standard deviation from the
evidence's curvature there (``1 / sqrt(-d2 log p / d offset2)``).  With more than two cameras the
offsets are searched one camera at a time, twice over.  The search is a host decision: the
offsets carry no derivative.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .._runtime.config import require_x64
from .._runtime.decisions import all_known
from ..io import DEFAULT_FPS
from ..resection.joint import resect_rig
from ..resection.joint_result import RigResection
from ..rig import Rig, camera_views
from ..status import Status
from ..timeline import camera_times, check_offsets, merged
from . import kalman as kal
from . import learning as lrn
from .measurement import _chart_of, _linearise_initial, record_data, start_coordinates, window_of
from .mesh import bucket
from .priors import AbstractPrior
from .result import Smoothed, SmoothOptions
from .smoother import _frame_steps, _Plan, _pooled_sigma, _prior_of, _smooth, _smooth_traced

__all__ = ["RigSmoothed", "smooth_rig", "estimate_offsets"]

_BATCH = 32
"""Offsets whose evidence one call evaluates."""

OFFSET_SEARCH = 0.5
"""Default half-width (s) of the offsets' search (:func:`smooth_rig`)."""


class RigSmoothed(eqx.Module):
    """Result of :func:`smooth_rig`: the smoother's result over the samples and where each
    came from.

    Attributes:
        smoothed: the :class:`~jaxresect.smoothing.result.Smoothed` of the samples (leading
            axis: samples; its poses relative to the rig, object -> camera 0); ``raw`` is the
            rig's joint resection of the samples.
        times: ``(S,)`` each sample's time on camera 0's clock (s).
        frames: ``(S, N)`` camera ``i``'s frame in each sample, -1 where none.
        offsets: ``(N,)`` the offsets used (s; camera ``i``'s time plus its offset is camera
            0's).
        offset_sigma: ``(N,)`` their standard deviations (s) when estimated; NaN where given.
    """

    smoothed: Smoothed
    times: Float[Array, " S"]
    frames: Int[Array, "S N"]
    offsets: Float[Array, " N"]
    offset_sigma: Float[Array, " N"]

    def motion(self, reference=None, origin=None):
        """The 6DOF of every sample (:meth:`Smoothed.motion`)."""
        return self.smoothed.motion(reference, origin)

    def columns(self, motion=None, *, reference=None, origin=None) -> dict[str, np.ndarray]:
        """:meth:`Smoothed.columns` (without ``raw_*``) and, per camera ``i``, ``frame_<i>``
        (its frame in the sample, -1 where none), ``n_points_<i>`` and ``rms_px_<i>`` (at the
        smoothed pose; NaN where it saw none)."""
        sm = self.smoothed
        cols = sm.columns(motion, reference=reference, origin=origin, raw=False)
        rig = sm.raw.rig
        frames = np.asarray(self.frames)
        x = np.asarray(sm.data.observed)[:frames.shape[0]] if sm.data is not None else None
        w = np.asarray(sm.data.weights)[:frames.shape[0]] if sm.data is not None else None
        n = x.shape[1] // rig.n if x is not None else 0
        Rc, tc = jax.vmap(rig.camera_poses)(sm.R, sm.t)
        X = np.asarray(sm.data.points) if sm.data is not None else None
        for i, cam in enumerate(rig.cameras):
            cols[f"frame_{i}"] = frames[:, i]
            if x is None:
                continue
            wi = w[:, i * n:(i + 1) * n] > 0
            pts = np.einsum("fij,nj->fni", np.asarray(Rc[:, i]), X) + np.asarray(tc[:, i])[:, None]
            uv = np.asarray(cam.project_camera(jnp.asarray(pts)))
            e2 = np.sum((x[:, i * n:(i + 1) * n] - uv) ** 2, -1)
            k = wi.sum(1)
            cols[f"n_points_{i}"] = k
            with np.errstate(invalid="ignore", divide="ignore"):
                cols[f"rms_px_{i}"] = np.where(k > 0, np.sqrt(np.where(wi, e2, 0).sum(1) / k),
                                               np.nan)
        return cols


def smooth_rig(rig: Rig, object_points, image_points, *, times=None, fps=DEFAULT_FPS,
               offsets=None, offset_search: float = OFFSET_SEARCH,
               prior: AbstractPrior | str | None = None, sigma_px: float | None = None,
               options: SmoothOptions | None = None, progress=None) -> RigSmoothed:
    """The MAP trajectory of the structure relative to the rig from every camera's frames,
    each at its own time (module docstring).

    Args:
        rig: the :class:`~jaxresect.Rig`.
        object_points: ``(n, 3)`` target coordinates (m).
        image_points: one ``(F_i, n, 2)`` array per camera (rig order; NaN = not seen); the
            cameras may have different numbers of frames.
        times: one sequence of frame times per camera (s, its own clock, increasing), or None
            (``k / fps``).
        fps: one frame rate for every camera or one per camera (when ``times`` is None).
        offsets: None (the clocks agree), ``N`` numbers (s, camera 0's 0) or ``"estimate"``.
        offset_search: half-width (s) of the offsets' search.
        prior, sigma_px, options, progress: as :func:`jaxresect.smooth` (``options.robust``
            applies to the joint resection, whose outliers stay out, and to the smoothing;
            windows are not taken).  When the samples are not evenly spaced (clocks apart,
            different rates) ``learn="whittle"`` (the default) becomes ``"evidence"``:
            Whittle's likelihood takes the samples as evenly spaced, and the prior it learns
            from two cameras' interleaved frames is several times too loose.

    Returns:
        A :class:`RigSmoothed`.
    """
    require_x64("jaxresect.smooth_rig")
    opts = SmoothOptions() if options is None else options
    if not isinstance(opts, SmoothOptions):
        raise ValueError(f"argument 'options': expected jaxresect.SmoothOptions, got "
                         f"{type(opts).__name__}")
    if opts.chunk_frames is not None:
        raise ValueError("argument 'options': chunk_frames is not taken with several cameras "
                         "(the samples are smoothed as one window)")
    views = camera_views(rig, image_points)
    shapes = [np.shape(v) for v in views]
    if any(len(s) != 3 or s[2] != 2 or s[1] != shapes[0][1] for s in shapes):
        raise ValueError(f"argument 'image_points': expected (F_i, n, 2) arrays with the same "
                         f"n, got shapes {', '.join(str(s) for s in shapes)}")
    if not all_known(offsets if not isinstance(offsets, str) else None) or not all_known(times):
        raise ValueError("argument 'offsets'/'times': cannot be traced (host values)")
    prior = _prior_of(prior)
    if not isinstance(prior, AbstractPrior):
        raise ValueError(f"argument 'prior': expected a prior from jaxresect.priors, got "
                         f"{type(prior).__name__}")
    clocks = camera_times([s[0] for s in shapes], times, fps)
    tick = ((lambda done: progress("smooth", done, 4)) if progress is not None
            else (lambda done: None))
    if isinstance(offsets, str):
        if offsets != "estimate":
            raise ValueError(f"argument 'offsets': expected numbers or 'estimate', got "
                             f"{offsets!r}")
        d, sd = estimate_offsets(rig, object_points, views, clocks, prior=prior,
                                 sigma_px=sigma_px, options=opts, search=offset_search)
    else:
        d = np.zeros(rig.n) if offsets is None else check_offsets(offsets, rig.n)
        sd = np.full(rig.n, np.nan)
    line = merged(clocks, d)
    x = line.pixels(views)
    S, N, n, _ = x.shape
    raw = resect_rig(rig, object_points, list(x.transpose(1, 0, 2, 3)), sigma_px=sigma_px,
                     options=opts.resection_options())
    fps_s, steps = _frame_steps(line.times, S, 1.0)
    if steps is not None and opts.learn == "whittle":
        # Whittle's likelihood takes the samples as evenly spaced: cameras apart in time are
        # not (the prior learned that way is several times too loose), the evidence is exact
        opts = dataclasses.replace(opts, learn="evidence")
    plan = _Plan(fps=fps_s, steps=None if steps is None else tuple(float(v) for v in steps),
                 options=dataclasses.replace(opts, pivot=None), windows=None)
    inputs = (rig, object_points, x.reshape(S, N * n, 2), raw, sigma_px, opts.pivot, prior)
    sm = (_smooth(*inputs, plan, tick) if all_known(inputs)
          else _smooth_traced(*inputs, plan))
    return RigSmoothed(smoothed=sm, times=jnp.asarray(line.times),
                       frames=jnp.asarray(line.frames), offsets=jnp.asarray(d),
                       offset_sigma=jnp.asarray(sd))


# ------------------------------------------------------------------------------ offsets
@dataclasses.dataclass(frozen=True)
class _Frames:
    """Every camera's frames as their own samples, linearised at their own poses: what the
    offsets' evidence needs."""

    L: np.ndarray
    nu: np.ndarray
    used: np.ndarray
    camera: np.ndarray          # (S,) which camera
    clock: np.ndarray           # (S,) the frame's time on its own clock


def _linearised_frames(rig, X, views, clocks, sigma_px, opts) -> tuple[_Frames, RigResection]:
    N = rig.n
    rows = [np.asarray(v, float) for v in views]
    S = sum(len(r) for r in rows)
    n = rows[0].shape[1]
    x = np.full((S, N, n, 2), np.nan)
    camera = np.concatenate([np.full(len(r), i) for i, r in enumerate(rows)])
    a = 0
    for i, r in enumerate(rows):
        x[a:a + len(r), i] = r
        a += len(r)
    raw = resect_rig(rig, X, list(x.transpose(1, 0, 2, 3)), sigma_px=sigma_px,
                     options=opts.resection_options())
    valid = np.asarray(raw.status == Status.OK)
    xf = x.reshape(S, N * n, 2)
    w = np.all(np.isfinite(xf), -1) & valid[:, None]
    sigma = (_pooled_sigma(raw.sigma0, raw.redundancy, jnp.asarray(valid)) if sigma_px is None
             else jnp.asarray(sigma_px, float))
    Xa = jnp.asarray(X, float)
    pivot = Xa.mean(0) if opts.pivot is None else jnp.asarray(opts.pivot, float)
    chart = _chart_of(raw.R, raw.t, jnp.asarray(valid), pivot)
    data = record_data(rig, Xa, xf, w, valid, sigma,
                       distorted=tuple(c.has_distortion for c in rig.cameras), robust=None)
    z0 = start_coordinates(chart, raw.R, raw.t, jnp.asarray(valid))
    data, z0 = window_of(data, z0, 0, S, bucket(S))
    L, nu, used, *_ = _linearise_initial(data, chart, z0)
    clock = np.concatenate([np.asarray(t, float) for t in clocks])
    return _Frames(L=np.asarray(L)[:S], nu=np.asarray(nu)[:S], used=np.asarray(used)[:S],
                   camera=camera, clock=clock), raw


def _camera0_prior(prior: AbstractPrior, fr: _Frames, clock0, learn) -> AbstractPrior:
    """The prior learned (Whittle) from camera 0's frames alone, or as given."""
    if not learn or not prior.free:
        if not prior.is_complete:
            raise ValueError("argument 'prior': learn=False needs every parameter")
        return prior
    mine = fr.camera == 0
    L, nu, used = fr.L[mine], fr.nu[mine], fr.used[mine]
    # each frame's pose pseudo-measurement y = H^-1 eta (H = L L^T, eta = L nu) and the mean
    # measurement covariance, as the smoother's learning takes them
    Hinv = np.zeros((len(used), 6, 6))
    Hinv[used] = np.linalg.inv(np.einsum("fij,fkj->fik", L[used], L[used]))
    y = np.einsum("fij,fjk,fk->fi", Hinv, L, nu)
    R = Hinv[used].mean(0)
    fps, steps = _frame_steps(clock0, len(clock0), DEFAULT_FPS)
    fitted = lrn.fit(prior, y, used, R, 1.0 / fps, method="whittle", steps=steps, polish=False)
    return lrn.learned(prior, fitted, y, used, R, 1.0 / fps, method="whittle", steps=steps)


def _order(fr: _Frames, d: np.ndarray):
    """``(perm, times)``: the frames in time order at offsets ``d``."""
    t = fr.clock + d[fr.camera]
    perm = np.argsort(t, kind="stable")
    return perm, t[perm]


def _steps(ts):
    dt = jnp.diff(ts)
    return jnp.concatenate([dt, jnp.median(dt)[None]])


@eqx.filter_jit
def _logliks(prior, L, nu, used, perms, times):
    """The evidence of each ordering ``perms (G, S)`` with its sorted ``times (G, S)``."""
    def one(p, ts):
        model = _model_of(prior, _steps(ts))
        return kal.loglik(model, L[p], nu[p], used[p])
    return jax.vmap(one)(perms, times)


def _model_of(prior, steps):
    A, Q, P0, C = prior.state_space(steps)
    return kal.Model(A=A, Q=Q, P0=P0, C=C)


@eqx.filter_jit
def _curvature(prior, L, nu, used, perm, base, shift):
    """``d2 log p / d delta2`` of the ordering ``perm`` at its times ``base + delta shift``."""
    def f(delta):
        ts = base + delta * shift
        return kal.loglik(_model_of(prior, _steps(ts)), L[perm], nu[perm], used[perm])
    return jax.hessian(f)(jnp.asarray(0.0))


def estimate_offsets(rig: Rig, object_points, image_points, clocks, *, prior=None,
                     sigma_px=None, options: SmoothOptions | None = None,
                     search: float = OFFSET_SEARCH) -> tuple[np.ndarray, np.ndarray]:
    """``(offsets, sigmas)`` (s, ``(N,)`` each; camera 0's 0) that maximise the record's
    evidence (module docstring); ``clocks`` one sequence of frame times per camera (its own
    clock)."""
    require_x64("jaxresect.smoothing.rig.estimate_offsets")
    opts = SmoothOptions() if options is None else options
    prior = _prior_of(prior)
    if not (np.isfinite(search) and search > 0):
        raise ValueError(f"argument 'offset_search': must be positive (s), got {search!r}")
    fr, _ = _linearised_frames(rig, object_points, image_points, clocks, sigma_px, opts)
    for i in range(rig.n):
        if not fr.used[fr.camera == i].any():
            raise ValueError(f"argument 'offsets': camera {i} has no frame with a pose of its "
                             f"own; its offset cannot be estimated")
    p = _camera0_prior(prior, fr, np.asarray(clocks[0], float), opts.learn)
    L, nu, used = jnp.asarray(fr.L), jnp.asarray(fr.nu), jnp.asarray(fr.used)
    h = 0.25 * min(float(np.median(np.diff(c))) for c in clocks if len(c) > 1)
    grid = np.arange(-search, search + 0.5 * h, h)
    d = np.zeros(rig.n)

    def evidence(cam, values):
        # batches of one size: one compiled program
        values = np.asarray(values, float)
        out = []
        for a in range(0, len(values), _BATCH):
            part = values[a:a + _BATCH]
            part = np.concatenate([part, np.full(_BATCH - len(part), part[-1])])
            orders = [_order(fr, np.where(np.arange(rig.n) == cam, v, d)) for v in part]
            out.append(np.asarray(_logliks(p, L, nu, used,
                                           jnp.asarray(np.stack([o[0] for o in orders])),
                                           jnp.asarray(np.stack([o[1] for o in orders])))))
        return np.concatenate(out)[:len(values)]

    for _ in range(1 if rig.n == 2 else 2):
        for cam in range(1, rig.n):
            values = grid + d[cam]
            best = values[int(np.nanargmax(evidence(cam, values)))]
            # the best cell, evaluated at _BATCH points three times over: to h / 30^3
            lo, hi = best - h, best + h
            for _ in range(3):
                values = np.linspace(lo, hi, _BATCH)
                best = values[int(np.nanargmax(evidence(cam, values)))]
                step = (hi - lo) / (_BATCH - 1)
                lo, hi = best - step, best + step
            d[cam] = best
    sd = np.zeros(rig.n)
    for cam in range(1, rig.n):
        perm, ts = _order(fr, d)
        shift = (fr.camera[perm] == cam).astype(float)
        c = float(_curvature(p, L, nu, used, jnp.asarray(perm), jnp.asarray(ts),
                             jnp.asarray(shift)))
        sd[cam] = 1.0 / np.sqrt(-c) if c < 0 else np.inf
    return d, sd
