"""The eager smoother's record and its windows: the observations held on the host
(:class:`_Record`), cut into padded windows on demand, solved as one window (the whole record)
or in windows of ``chunk_frames`` (:func:`smooth`'s ``chunk_frames``) with the filter's state
carried from one window to the next, working memory one window; and the :class:`Smoothed`
built from the solution (:func:`_smoothed`)."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh

from ..camera import Camera
from ..resection.solve import Resection
from . import learning as lrn
from .chart import Chart
from .map import MapSolution, _solve_core, _Start
from .measurement import (
    Linearisation,
    _Data,
    _linearise_initial,
    record_data,
    start_coordinates,
    window_of,
)
from .mesh import bucket
from .result import Smoothed, SmoothOptions


@dataclasses.dataclass(frozen=True)
class _Record:
    """One video's observations as the eager smoother holds them (host NumPy), and where its
    windows go (``mesh``/``put``: :func:`jaxresect._frames.placement`)."""

    camera: Camera
    points: np.ndarray
    """``(n, 3)`` the targets, or ``(F, n, 3)`` per frame."""
    observed: np.ndarray
    """``(F, n, 2)`` pixels."""
    weights: np.ndarray
    """``(F, n)`` the measurements used (visible targets of valid frames, outliers out)."""
    valid: np.ndarray
    """``(F,)`` the frames with a valid per-frame pose."""
    raw: Resection
    """The per-frame resection."""
    poses: tuple[np.ndarray, np.ndarray]
    """``raw``'s poses ``(R (F, 3, 3), t (F, 3))`` on the host, once: each window's
    linearisation starts there."""
    chart: Chart
    sigma: float
    """The pixel noise of the measurements."""
    robust: str | None
    options: SmoothOptions
    fps: float
    steps: np.ndarray | None
    """``(F,)`` the interval from each frame to the next (s), or None (``1 / fps``)."""
    mesh: Mesh | None
    put: Callable

    @property
    def frames(self) -> int:
        return self.observed.shape[0]

    @property
    def dt(self) -> float:
        return 1.0 / self.fps

    @property
    def n_devices(self) -> int:
        return 1 if self.mesh is None else self.mesh.devices.size

    @functools.cached_property
    def record(self) -> tuple[_Data, np.ndarray]:
        """The whole record on the host, once: its data (:func:`record_data`) and each frame's
        start coordinates (:func:`start_coordinates`, at the per-frame poses)."""
        data = record_data(self.camera, self.points, self.observed, self.weights, self.valid,
                           self.sigma, distorted=self.camera.has_distortion,
                           robust=self.robust, robust_scale=self.options.robust_scale)
        return data, start_coordinates(self.chart, *self.poses, self.valid)

    def window(self, a: int, e: int, size: int) -> tuple[_Data, jax.Array]:
        """Frames ``a .. e-1`` padded to ``size``, placed: the data and the initial pose
        coordinates (:func:`window_of`)."""
        return window_of(*self.record, a, e - a, size, self.put)

    def window_steps(self, a: int, e: int, size: int):
        """The intervals of frames ``a .. e-1`` padded to ``size`` (at ``dt``), or None."""
        if self.steps is None:
            return None
        return jnp.asarray(np.concatenate([self.steps[a:e], np.full(size - (e - a), self.dt)]))

    def linearised(self, a: int, e: int, size: int):
        """Window ``a .. e-1`` padded to ``size``: its data, its :class:`Linearisation` at the
        per-frame poses, each frame's evidence constant, the mean information ``Rbar``, the
        pose series ``y`` and the frames that count in ``Rbar``
        (:func:`~jaxresect.smoothing._measurement._linearise_initial`)."""
        data, z0 = self.window(a, e, size)
        L, nu, used, const, const_f, Rbar, y, n_used = _linearise_initial(
            data, self.chart, z0, self.mesh)
        lin = Linearisation(L=L, nu=nu, used=used, constant=const, dt=self.dt,
                            steps=self.window_steps(a, e, size))
        return data, lin, const_f, Rbar, y, n_used


def _learned(rec: _Record, prior, learn, y, Rbar, **kw):
    """``(prior, LearnInfo)``: the prior learned from the pose series ``y (F, 6)``, or the
    prior as given (``learn`` False)."""
    if not learn:
        return prior, None
    o = rec.options
    return lrn.learn(prior, y, rec.valid, Rbar, rec.dt, method=learn, rtol=o.learn_tol,
                     atol=o.learn_tol, max_steps=o.learn_max_steps, **kw)


def _smooth_whole(rec: _Record, prior, learn, tick) -> Smoothed:
    """:func:`smooth` in one window (the whole record)."""
    F = rec.frames
    Fb = bucket(F, rec.n_devices)
    data, lin, _, Rbar, y, _ = rec.linearised(0, F, Fb)
    tick(2)
    prior, info = _learned(rec, prior, learn, np.asarray(y)[:F], np.asarray(Rbar), L=lin.L,
                           nu=lin.nu, used=lin.used, steps=lin.steps)
    tick(3)
    sol = _solve_core(prior, lin.interval, data, rec.chart, lin, rec.options, None, rec.mesh)
    jax.block_until_ready(sol.R)
    tick(4)
    # the video's frames of the padded solve, cut on the host (no eager operations to compile)
    per_frame = {name: np.asarray(getattr(sol, name))[:F] for name in MapSolution.PER_FRAME}
    return _smoothed(rec, per_frame, prior, info, sol.log_evidence, sol.iterations,
                     sol.converged, lin, data)


def _smooth_windows(rec: _Record, prior, learn, chunk: int, overlap: int, tick) -> Smoothed:
    """:func:`smooth` in windows of ``chunk + overlap`` frames with the filter's state carried
    from one window to the next (see :func:`smooth`)."""
    F = rec.frames
    size = chunk + overlap
    Wb = bucket(size, rec.n_devices)

    # (2) + (3): the prior learned once, on the whole record's pose series
    y_all = np.zeros((F, 6)) if learn else None
    R_sum, n_sum = np.zeros((6, 6)), 0.0
    if learn:
        for a in range(0, F, size):
            e = min(a + size, F)
            *_, Rbar, y, n_used = rec.linearised(a, e, Wb)
            y_all[a:e] = np.asarray(y)[:e - a]
            R_sum += np.asarray(Rbar) * float(n_used)
            n_sum += float(n_used)
            del Rbar, y
    tick(2)
    prior, info = _learned(rec, prior, learn, y_all, R_sum / max(n_sum, 1.0),
                           steps=rec.window_steps(0, F, F))
    del y_all
    tick(3)

    # (4) the MAP solve, window by window
    _, _, P0, _ = (np.asarray(a) for a in prior.state_space(rec.dt))
    start = _Start.of_prediction(np.zeros(P0.shape[0]), P0)
    per_frame = None
    logev, iterations, converged = 0.0, 0, True
    for a in range(0, F, chunk):
        b, e = min(a + chunk, F), min(a + size, F)
        data, lin, const_f, *_ = rec.linearised(a, e, Wb)
        part = _solve_core(prior, lin.interval, data, rec.chart, lin, rec.options, start,
                           rec.mesh, jnp.asarray(b - a, jnp.int32))
        k = b - a
        if per_frame is None:
            per_frame = {name: np.empty((F,) + np.shape(getattr(part, name))[1:],
                                        np.asarray(getattr(part, name)).dtype)
                         for name in MapSolution.PER_FRAME}
        for name in MapSolution.PER_FRAME:
            per_frame[name][a:b] = np.asarray(getattr(part, name))[:k]
        logev += float(part.kept_log_likelihood) + float(np.sum(np.asarray(const_f)[:k]))
        iterations = max(iterations, int(part.iterations))
        converged = converged and bool(part.converged)
        start = part.next_start()
        del part, data, lin
    tick(4)
    return _smoothed(rec, per_frame, prior, info, logev, iterations, converged, None, None)


def _smoothed(rec: _Record, per_frame: dict[str, np.ndarray], prior, info, log_evidence,
              iterations, converged, lin: Linearisation | None, data: _Data | None) -> Smoothed:
    """The :class:`Smoothed` of a solve whose :attr:`MapSolution.PER_FRAME` fields, cut to the
    video's frames on the host, are ``per_frame``."""
    def arr(name):
        return jnp.asarray(per_frame[name])

    return Smoothed(
        R=arr("R"), t=arr("t"), status=arr("status"), bridged=jnp.asarray(~rec.valid),
        covariance=arr("covariance"), pose_covariance=arr("pose_covariance"),
        coordinates=arr("coordinates"), state=arr("state"),
        state_sigmas=jnp.asarray(np.sqrt(np.clip(per_frame["state_variance"], 0.0, None))),
        rms_px=arr("rms_px"), n_points=jnp.asarray(rec.weights.sum(1).astype(np.int32)),
        prior=prior, raw=rec.raw, chart=rec.chart, sigma_px=jnp.asarray(rec.sigma),
        log_evidence_value=jnp.asarray(log_evidence), iterations=jnp.asarray(iterations),
        converged=jnp.asarray(converged), linearisation=lin, data=data, learning=info,
        fps=rec.fps, options=rec.options)
