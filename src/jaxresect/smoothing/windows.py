"""The smoother's record and its windows: one video's measurements (:class:`Record`), solved as
one window (the whole record, :func:`smooth_whole`) or in windows of ``chunk_frames`` with the
Kalman filter's state carried from one window to the next (:func:`smooth_windows`, working
memory one window), and the :class:`Smoothed` built from the solution.

The same code serves an eager call and a traced one (``jit``, ``vmap``, ``grad``): the windows
are static (they follow the record's length), the prior's learning is the one host decision
(:func:`jaxresect.smoothing.learning.fit` through :func:`jaxresect._runtime.decisions.decide`),
and everything else is JAX, its derivative the implicit function theorem's at each minimum
(the per-frame resections, Whittle's optimum, the MAP states).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh

from .._runtime.decisions import all_known, decide, values_of
from ..camera import Camera
from ..resection.joint_result import RigResection
from ..resection.result import Resection
from ..rig import Rig
from . import learning as lrn
from .chart import Chart
from .map import MapSolution, _solve_core, _Start
from .measurement import (
    Linearisation,
    _Data,
    _linearise_initial,
    window_of,
)
from .mesh import bucket
from .result import Smoothed, SmoothOptions

__all__ = ["Record", "smooth_whole", "smooth_windows"]


@dataclasses.dataclass(frozen=True)
class Record:
    """One video's measurements as the smoother holds them, and where its windows go
    (``mesh``/``put``: :func:`jaxresect.smoothing.mesh.placement`; none inside a trace)."""

    camera: Camera | Rig
    data: _Data
    """The whole record's data (:func:`~jaxresect.smoothing.measurement.record_data`)."""
    z0: jax.Array
    """``(F, 6)`` each frame's per-frame pose in the chart's coordinates."""
    valid: jax.Array
    """``(F,)`` the frames with a valid per-frame pose."""
    raw: Resection | RigResection
    """The per-frame resection (a rig's joint one)."""
    chart: Chart
    options: SmoothOptions
    fps: float
    steps: np.ndarray | None
    """``(F,)`` the interval from each frame to the next (s), or None (``1 / fps``)."""
    mesh: Mesh | None
    put: Callable

    @property
    def frames(self) -> int:
        return self.z0.shape[0]

    @property
    def dt(self) -> float:
        return 1.0 / self.fps

    @property
    def n_devices(self) -> int:
        return 1 if self.mesh is None else self.mesh.devices.size

    def window_steps(self, a: int, e: int, size: int):
        """The intervals of frames ``a .. e-1`` padded to ``size`` (at ``dt``), or None."""
        if self.steps is None:
            return None
        # NumPy: host data of the call (the plan's), never a traced value, whatever the call is
        # under
        return np.concatenate([self.steps[a:e], np.full(size - (e - a), self.dt)])

    def linearised(self, a: int, e: int, size: int):
        """Window ``a .. e-1`` padded to ``size``: its data, its :class:`Linearisation` at the
        per-frame poses, each frame's evidence constant, the mean information ``Rbar``, the
        pose series ``y`` and the frames that count in ``Rbar``
        (:func:`~jaxresect.smoothing.measurement._linearise_initial`)."""
        data, z0 = window_of(self.data, self.z0, a, e - a, size, self.put)
        L, nu, used, const, const_f, Rbar, y, n_used = _linearise_initial(
            data, self.chart, z0, self.mesh)
        lin = Linearisation(L=L, nu=nu, used=used, constant=const, dt=self.dt,
                            steps=self.window_steps(a, e, size))
        return data, lin, const_f, Rbar, y, n_used


def _learned(rec: Record, prior, learn, y, Rbar, L=None, nu=None, used=None):
    """``(prior, LearnInfo | None)``: the prior learned from the pose series ``y (F, 6)`` (the
    fit decided on the host, its response to ``y`` and ``Rbar`` the implicit function
    theorem's), or the prior as given (``learn`` False)."""
    if not learn:
        return lrn.floored(prior, Rbar, rec.dt), None
    o = rec.options
    steps = rec.window_steps(0, rec.frames, rec.frames)
    steps = None if steps is None else np.asarray(steps)

    inputs = (prior, y, rec.valid, Rbar, L, nu, used)
    polish = not all_known(inputs)   # traced: the fit ends at the optimum to rounding

    def step(prior_values, y, valid, R, L, nu, used):
        return lrn.fit(prior_values, y, valid, R, rec.dt, method=learn, whitened=(L, nu, used),
                       steps=steps, tol=o.learn_tol, max_steps=o.learn_max_steps,
                       polish=polish)

    fitted = decide(step, lrn.Fitted.like(prior), *inputs)
    out = lrn.learned(prior, fitted, y, rec.valid, Rbar, rec.dt, method=learn, steps=steps)
    known = values_of(fitted)
    return out, None if known is None else known.info(learn if prior.free else "none")


def _cut(sol: MapSolution, k: int) -> dict:
    """The first ``k`` frames of the solution's :attr:`MapSolution.PER_FRAME` fields."""
    return {name: getattr(sol, name)[:k] for name in MapSolution.PER_FRAME}


def smooth_whole(rec: Record, prior, learn, tick) -> Smoothed:
    """:func:`~jaxresect.smooth` in one window (the whole record)."""
    F = rec.frames
    Fb = bucket(F, rec.n_devices)
    data, lin, _, Rbar, y, _ = rec.linearised(0, F, Fb)
    tick(2)
    prior, info = _learned(rec, prior, learn, y[:F], Rbar, lin.L[:F], lin.nu[:F],
                           lin.used[:F])
    tick(3)
    sol = _solve_core(prior, lin.interval, data, rec.chart, lin, rec.options, None, rec.mesh)
    tick(4)
    return _smoothed(rec, _cut(sol, F), prior, info, sol.log_evidence, sol.iterations,
                     sol.converged, lin, data)


def smooth_windows(rec: Record, prior, learn, chunk: int, overlap: int, tick) -> Smoothed:
    """:func:`~jaxresect.smooth` in windows of ``chunk + overlap`` frames with the filter's
    state carried from one window to the next (see :func:`~jaxresect.smooth`)."""
    F = rec.frames
    size = chunk + overlap
    Wb = bucket(size, rec.n_devices)

    # (2) + (3): the prior learned once, on the whole record's pose series
    if learn:
        ys, R_sum, n_sum = [], 0.0, 0.0
        for a in range(0, F, size):
            e = min(a + size, F)
            *_, Rbar, y, n_used = rec.linearised(a, e, Wb)
            ys.append(y[:e - a])
            R_sum = R_sum + Rbar * n_used
            n_sum = n_sum + n_used
        tick(2)
        prior, info = _learned(rec, prior, learn, jnp.concatenate(ys),
                               R_sum / jnp.maximum(n_sum, 1.0))
        del ys
    else:
        tick(2)
        info = None
    tick(3)

    # (4) the MAP solve, window by window
    _, _, P0, _ = prior.state_space(rec.dt)
    start = _Start.of_prediction(jnp.zeros(P0.shape[0], P0.dtype), P0)
    parts, logev, iterations, converged = [], 0.0, 0, True
    for a in range(0, F, chunk):
        b, e = min(a + chunk, F), min(a + size, F)
        data, lin, const_f, *_ = rec.linearised(a, e, Wb)
        part = _solve_core(prior, lin.interval, data, rec.chart, lin, rec.options, start,
                           rec.mesh, jnp.asarray(b - a, jnp.int32))
        k = b - a
        parts.append(_cut(part, k))
        logev = logev + part.kept_log_likelihood + jnp.sum(const_f[:k])
        iterations = jnp.maximum(iterations, part.iterations)
        converged = converged & part.converged
        start = part.next_start()
        del part, data, lin
    tick(4)
    per_frame = {name: jnp.concatenate([p[name] for p in parts]) for name in parts[0]}
    return _smoothed(rec, per_frame, prior, info, logev, iterations, converged, None, None)


def _smoothed(rec: Record, per_frame: dict, prior, info, log_evidence, iterations, converged,
              lin: Linearisation | None, data: _Data | None) -> Smoothed:
    """The :class:`Smoothed` of a solve whose :attr:`MapSolution.PER_FRAME` fields, cut to the
    video's frames, are ``per_frame``."""
    return Smoothed(
        R=per_frame["R"], t=per_frame["t"], status=per_frame["status"],
        bridged=~rec.valid, covariance=per_frame["covariance"],
        pose_covariance=per_frame["pose_covariance"], coordinates=per_frame["coordinates"],
        state=per_frame["state"],
        state_sigmas=jnp.sqrt(jnp.clip(per_frame["state_variance"], 0.0)),
        rms_px=per_frame["rms_px"],
        n_points=jnp.sum(rec.data.weights, 1).astype(jnp.int32), prior=prior, raw=rec.raw,
        chart=rec.chart, sigma_px=rec.data.sigma,
        log_evidence_value=jnp.asarray(log_evidence), iterations=jnp.asarray(iterations),
        converged=jnp.asarray(converged), linearisation=lin, data=data, learning=info,
        fps=rec.fps, options=rec.options)

