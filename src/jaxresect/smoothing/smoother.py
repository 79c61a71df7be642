"""The smoother's entry points: :func:`smooth` (checks, per-frame resections, the prior's
learning, one window or many) and :func:`smooth_resection` (the pipeline's)."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from .._runtime import compile as _compile
from .._runtime.config import require_x64
from .._runtime.decisions import all_known, values_of
from ..camera import Camera
from ..io import DEFAULT_FPS
from ..resection import Resection, resect
from ..resection.joint_result import RigResection
from ..resection.observations import check_observations
from ..rig import Rig
from ..status import Status
from .measurement import _chart_of, record_data, start_coordinates
from .mesh import placement
from .priors import AbstractPrior, ConstantVelocity, prior_from_name
from .result import Smoothed, SmoothOptions
from .windows import Record, smooth_whole, smooth_windows


def default_prior() -> AbstractPrior:
    """The prior :func:`smooth` uses when none is given: :class:`ConstantVelocity`, learned."""
    return ConstantVelocity()


def smooth(camera: Camera, object_points, image_points, *, fps: float = DEFAULT_FPS,
           times=None, prior: AbstractPrior | str | None = None, init=None,
           sigma_px: float | None = None, options: SmoothOptions | None = None,
           progress=None) -> Smoothed:
    """The MAP trajectory of the structure under a motion prior, with its posterior.

    Args:
        camera: the :class:`~jaxresect.camera.Camera`.
        object_points: ``(n, 3)`` target coordinates (m), or ``(F, n, 3)``.
        image_points: ``(F, n, 2)`` pixels (OpenCV convention); NaN where not visible.
        fps: frames per second (uniform sampling; the prior is discretised at ``1 / fps``).
        times: ``(F,)`` each frame's time (s, strictly increasing), when the frames are not
            evenly spaced (dropped frames, a variable frame rate, rows missing from the
            observations): the prior is then discretised exactly over each interval (its
            transition and process noise per step), and ``fps`` is replaced by the median
            rate (which the prior's learning by Whittle's likelihood assumes).  Evenly spaced
            times (to 1e-6 of a step) are the same as ``fps = 1 / step``.
        prior: a :mod:`jaxresect.priors` prior, or its name (``"constant-velocity"``, ...;
            ``"auto"``/``None``: :func:`default_prior`,
            :class:`~jaxresect.priors.ConstantVelocity`).  Its ``None`` parameters are
            learned; given ones are starting values (held when named in its ``fixed``).
        init: the per-frame solution to start from: ``None`` (run :func:`jaxresect.resect`),
            a :class:`~jaxresect.resection.Resection` of these observations, or poses
            ``(rvecs, tvecs)`` to start the per-frame adjustments from.
        sigma_px: pixel noise of the observations (default: the pooled per-frame ``sigma0``).
        options: :class:`SmoothOptions`: how the prior is learned (``learn``), a robust loss
            (``robust``), the ``pivot``, windows (``chunk_frames``, ``overlap``), the
            per-frame resections' options (``resect``), the devices, the refinement's
            tolerances.
        progress: a :data:`~jaxresect._runtime.progress.Progress` callback, called as
            ``progress("smooth", k, 4)`` after each of the four stages (the per-frame
            resections, the linearisation, the prior's learning, the MAP solve).

    **Windows** (``options.chunk_frames``).  Window ``j`` starts at frame ``a = j *
    chunk_frames`` and holds ``chunk_frames + overlap`` frames; its first ``chunk_frames`` are
    kept, the look-ahead only informs them.  The first state's prior is the Kalman filter's
    prediction ``N(m, P)`` of frame ``a`` given every frame before it (the previous window's
    kept frames, linearised at their MAP poses), so the past enters exactly (to linearisation)
    and only the data more than ``overlap`` frames ahead are left out.  The chart (mean of all
    valid per-frame poses), ``sigma_px`` and the prior are global: the prior is learned once, by
    Whittle's likelihood on the whole record's per-frame pose series (linearised in windows).
    Per-frame results are gathered in host buffers: memory = the inputs, the per-frame resection
    and the result (all O(F), about 2.5 kB per frame with 12 targets) plus one window.  The
    result has no ``linearisation``/``data`` (:meth:`Smoothed.resolve` and
    :meth:`Smoothed.log_evidence` need one window); ``log_evidence_value`` is the sum of the
    windows' conditional evidences of their kept frames.

    Returns:
        A :class:`Smoothed`.
    """
    require_x64("jaxresect.smooth")
    tick = ((lambda done: progress("smooth", done, 4)) if progress is not None
            else (lambda done: None))
    opts = SmoothOptions() if options is None else options
    if not isinstance(opts, SmoothOptions):
        raise ValueError(f"argument 'options': expected jaxresect.SmoothOptions, got "
                         f"{type(opts).__name__}")
    if not isinstance(camera, Camera):
        raise ValueError(f"argument 'camera': expected a jaxresect.Camera, got "
                         f"{type(camera).__name__}")
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise ValueError(f"argument 'fps': expected a number, got {fps!r}") from None
    if not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"argument 'fps': must be positive, got {fps!r}")
    prior = _prior_of(prior)
    if not isinstance(prior, AbstractPrior):
        raise ValueError(f"argument 'prior': expected a prior from jaxresect.priors, got "
                         f"{type(prior).__name__}")
    if opts.learn is False and not prior.is_complete:
        missing = [n for n in prior.parameter_names if getattr(prior, n) is None]
        raise ValueError(f"argument 'prior': learn=False needs every parameter; "
                         f"{', '.join(missing)} missing")
    ob = check_observations(camera, object_points, image_points, sigma_px=sigma_px,
                            one_frame=False, min_frames=2)
    X, x = ob.points, ob.pixels
    F = ob.frames
    fps, steps = _frame_steps(times, F, fps)
    chunk = opts.chunk_frames
    plan = _Plan(fps=fps, steps=None if steps is None else tuple(float(v) for v in steps),
                 options=dataclasses.replace(opts, pivot=None),
                 windows=(int(chunk), int(opts.overlap)) if chunk is not None and chunk < F
                 else None)
    inputs = (camera, X, x, init, sigma_px, opts.pivot, prior)
    if not all_known(inputs):
        # traced (jit, vmap, grad): one program, so that a second derivative reuses the first's
        # trace and compilations
        return _smooth_traced(*inputs, plan)
    return _smooth(*inputs, plan, tick)


class _Plan:
    """The static choices of one call (hashable: a traced call's program is cached per plan
    and shape)."""

    def __init__(self, **kw):
        self.__dict__.update(kw)
        self._key = tuple(sorted(kw.items(), key=lambda kv: kv[0]))

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, _Plan) and self._key == other._key

    @property
    def step_array(self):
        return None if self.steps is None else np.asarray(self.steps)


def _smooth(camera, X, x, init, sigma_px, pivot, prior, plan: _Plan,
            tick=lambda done: None) -> Smoothed:
    """The smoothing solve after :func:`smooth`'s checks: the same code eagerly and traced."""
    opts = plan.options
    robust = opts.robust
    F = x.shape[0]
    vis = jnp.all(jnp.isfinite(jnp.asarray(x)), -1)


    # (1) per-frame resections (their minima decided on the host, the report in JAX); a rig's
    # (its joint resection, :func:`jaxresect.smoothing.rig.smooth_rig`) comes as ``init``
    if isinstance(init, (Resection, RigResection)):
        if init.R.shape[0] != F:
            raise ValueError(f"argument 'init': the Resection has {init.R.shape[0]} frames, the "
                             f"observations {F}")
        raw = init
    else:
        raw = resect(camera, X, x, init=init, options=opts.resection_options())
    tick(1)
    valid = raw.status == Status.OK
    known = values_of(valid)
    if known is not None and known.sum() < 2:
        raise ValueError(f"argument 'image_points': {int(known.sum())} frame(s) have a valid "
                         f"per-frame pose; smoothing needs at least 2")
    # the measurements: visible targets of the frames with a valid per-frame pose, the
    # outliers out
    w = jnp.asarray(vis) & valid[:, None]
    if robust is not None:
        w = w & ~raw.outliers.reshape(w.shape)
    if sigma_px is None:
        sigma = _pooled_sigma(raw.sigma0, raw.redundancy, valid)
    else:
        sigma = jnp.asarray(sigma_px, dtype=float)
        s = values_of(sigma)
        if s is not None and not (np.isfinite(s) and s > 0):
            raise ValueError(f"argument 'sigma_px': must be positive, got {sigma_px!r}")
    X = jnp.asarray(X, dtype=float)
    pivot = X.reshape(-1, 3).mean(0) if pivot is None else jnp.asarray(pivot, dtype=float)
    p = values_of(pivot)
    if pivot.shape != (3,) or (p is not None and not np.all(np.isfinite(p))):
        raise ValueError(f"argument 'pivot': expected three finite numbers (m), got {pivot!r}")

    # (2) the chart and the record; eagerly the frames sharded over the devices
    traced = not all_known((raw, X, x, sigma, pivot, prior, camera))
    mesh, put = (None, None) if traced else placement(opts.devices)
    chart = _chart_of(raw.R, raw.t, valid, pivot)
    distorted = (tuple(c.has_distortion for c in camera.cameras) if isinstance(camera, Rig)
                 else camera.has_distortion)
    data = record_data(camera, X, x, w, valid, sigma, distorted=distorted,
                       robust=robust)
    rec = Record(camera=camera, data=data, z0=start_coordinates(chart, raw.R, raw.t, valid),
                 valid=jnp.asarray(valid), raw=raw, chart=chart, options=opts, fps=plan.fps,
                 steps=plan.step_array, mesh=mesh, put=put)
    if plan.windows is not None:
        return smooth_windows(rec, prior, opts.learn, *plan.windows, tick)
    return smooth_whole(rec, prior, opts.learn, tick)


_smooth_traced = _compile.filter_jit(_smooth)





@_compile.jit
def _pooled_sigma(sigma0, redundancy, valid):
    """The pixel noise of the measurements: the per-frame resections' ``sigma0`` pooled over
    the valid frames by their redundancy (1 px when none is finite)."""
    red = jnp.where(valid, redundancy, 0.0)
    s0 = jnp.where(valid, sigma0, 0.0)
    sigma = jnp.sqrt(jnp.sum(s0 ** 2 * red) / jnp.maximum(jnp.sum(red), 1.0))
    return jnp.where(jnp.isfinite(sigma) & (sigma > 0), sigma, 1.0)


def _frame_steps(times, F: int, fps: float):
    """``(fps, steps)`` from :func:`smooth`'s ``times``: ``steps (F,)`` the interval from each
    frame to the next (the last one the median), or None when ``times`` is None or evenly
    spaced (then ``fps`` is its rate)."""
    if times is None:
        return fps, None
    if not all_known(times):
        raise ValueError("argument 'times': cannot be traced (the smoother has no derivative "
                         "with respect to time); pass the frames' times as numbers")
    t = np.asarray(times, dtype=float)
    if t.shape != (F,):
        raise ValueError(f"argument 'times': expected one time per frame, shape ({F},), got "
                         f"{t.shape}")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise ValueError(f"argument 'times': frame {int(bad[0])} has no finite time "
                         f"({float(t[bad[0]])})")
    if F < 2:
        return fps, None
    d = np.diff(t)
    bad = np.flatnonzero(d <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise ValueError(f"argument 'times': must increase strictly; frame {k} at "
                         f"{float(t[k]):.9g} s follows frame {k - 1} at {float(t[k - 1]):.9g} s")
    nominal = float(np.median(d))
    if np.max(np.abs(d - nominal)) <= 1e-6 * nominal:
        return 1.0 / nominal, None
    return 1.0 / nominal, np.append(d, nominal)


AUTO_CHUNK_FRAMES = 32768
"""Window length :func:`smooth_resection` (the pipeline and the CLI) uses for videos of more
than twice as many frames (about 18 minutes at 30 fps): bounded working memory per window."""


def _prior_of(prior):
    """A prior, a name of :data:`~jaxresect.priors.PRIOR_NAMES`, or ``None``/``"auto"`` (the
    default prior) as a :class:`~jaxresect.priors.AbstractPrior` (anything else is returned as is,
    for the caller's own error)."""
    if prior is None or (isinstance(prior, str) and prior == "auto"):
        return default_prior()
    if isinstance(prior, str):
        try:
            return prior_from_name(prior)
        except ValueError as exc:
            raise ValueError(str(exc).replace("argument 'name'", "argument 'prior'")) from None
    return prior


def advancing_times(times):
    """The frame times :func:`smooth_resection` uses: a time stamp that does not advance (a
    repeated one) is taken one median interval after the frame before; None when no
    interval advances (or ``times`` is None), and then ``fps`` sets the times."""
    if times is None:
        return None
    times = np.array(times, dtype=float)
    d = np.diff(times)
    ok = np.isfinite(d) & (d > 0)
    if not ok.any():
        return None
    if not ok.all():
        nominal = float(np.median(d[ok]))
        for k in range(1, len(times)):
            if not times[k] > times[k - 1]:
                times[k] = times[k - 1] + nominal
    return times


def smooth_resection(camera: Camera, object_points, image_points, resection: Resection, *,
                     fps: float, prior: AbstractPrior | str | None = "auto", times=None,
                     sigma_px=None, options: SmoothOptions | None = None,
                     progress=None) -> Smoothed:
    """:func:`smooth` started from an existing per-frame ``resection``, with a video
    container's time stamps as they come (what the pipeline, ``jaxresect resect --smooth``
    and the rolling-shutter correction's smoothed velocities call); ``prior`` is a
    :class:`~jaxresect.priors.AbstractPrior`, a name of
    :data:`~jaxresect.priors.PRIOR_NAMES` or ``"auto"``/``None`` (the default prior).
    ``times`` (seconds per frame, the container's time stamps), when given, are
    :func:`smooth`'s: the prior steps through the true intervals (dropped frames, a variable
    rate); a time stamp that does not advance (a repeated one) is taken one median interval
    after the frame before.  Videos longer than twice :data:`AUTO_CHUNK_FRAMES` frames are
    smoothed in windows of that many frames unless ``options.chunk_frames`` says
    otherwise."""
    opts = SmoothOptions() if options is None else options
    if opts.chunk_frames is None and np.shape(image_points)[0] > 2 * AUTO_CHUNK_FRAMES:
        opts = dataclasses.replace(opts, chunk_frames=AUTO_CHUNK_FRAMES)
    return smooth(camera, object_points, image_points, fps=fps, times=advancing_times(times),
                  prior=prior, init=resection, sigma_px=sigma_px, options=opts,
                  progress=progress)
