"""The smoother's entry points: :func:`smooth` (checks, per-frame resections, the prior's
learning, one window or many) and :func:`smooth_resection` (the pipeline's)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .._runtime import compile as _compile
from .._runtime.config import require_x64
from .._runtime.decisions import all_known, values_of
from ..camera import Camera
from ..io import DEFAULT_FPS
from ..resection import AdjustmentOptions, Resection, resect
from ..resection.observations import check_observations
from ..status import Status
from .measurement import _chart_of
from .mesh import placement
from .priors import AbstractPrior, ConstantVelocity, prior_from_name
from .result import Smoothed, SmoothOptions
from .windows import Record, smooth_whole, smooth_windows


def default_prior() -> AbstractPrior:
    """The prior :func:`smooth` uses when none is given: :class:`ConstantVelocity`, learned."""
    return ConstantVelocity()


def smooth(camera: Camera, object_points, image_points, visible=None, *,
           fps: float = DEFAULT_FPS,
           times=None, prior: AbstractPrior | str | None = None, init=None,
           learn: bool | str = True,
           robust: str | None = None, sigma_px: float | None = None, pivot=None,
           options: SmoothOptions | None = None, resect_options=None, devices=None,
           chunk_frames: int | None = None, overlap: int | None = None,
           progress=None) -> Smoothed:
    """The MAP trajectory of the structure under a motion prior, with its posterior.

    Args:
        camera: the :class:`~jaxresect.camera.Camera`.
        object_points: ``(n, 3)`` target coordinates (m), or ``(F, n, 3)``.
        image_points: ``(F, n, 2)`` pixels (OpenCV convention); NaN where not visible.
        visible: optional ``(F, n)`` boolean mask, combined with the NaNs.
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
        learn: ``True``/``"whittle"`` (default: maximise Whittle's frequency-domain evidence),
            ``"evidence"`` (then refine on the exact Kalman-filter evidence: slower; not with
            ``chunk_frames``), or ``False`` (use the prior as given; every parameter needs a
            value).
        robust: ``None``, ``"huber"`` or ``"cauchy"``: a robust loss on each target's
            residual (scale ``options.robust_scale`` px); the per-frame resections then reject
            outliers, which stay out of the smoothing too.
        sigma_px: pixel noise of the observations (default: the pooled per-frame ``sigma0``).
        pivot: ``(3,)`` the point of the structure (structure coordinates, m) whose
            displacement the prior models (default: the centroid of the targets).
        options: :class:`SmoothOptions`.
        resect_options: the :class:`~jaxresect.resection.AdjustmentOptions` of the per-frame
            resections (when ``init`` is not a ``Resection``), as :func:`jaxresect.resect`
            takes them.  (``resect``'s ``interior="free"`` and ``fix`` have no place here:
            the smoother's state is the six exterior parameters, the camera's interior
            held.)
        devices: the JAX devices to shard the frames over (default: all local devices; also
            passed to :func:`jaxresect.resect`).  The per-frame parts (linearisation,
            reprojection costs and gradients) run sharded over a mesh on the ``"frames"``
            axis; the time recursions (Kalman filter and smoother) run replicated.  The
            result is the same (to rounding) whatever the number of devices.
        chunk_frames: smooth a long video in windows of ``chunk_frames + overlap`` frames
            (see :func:`smooth` notes below), with working memory that does not grow with the
            video's length; ``None`` (default) or ``>= F``: one window.
        overlap: look-ahead frames of each window (default 256, ~8.5 s at 30 fps).
        progress: a :data:`~jaxresect._progress.Progress` callback, called as
            ``progress("smooth", k, 4)`` after each of the four stages (the per-frame
            resections, the linearisation, the prior's learning, the MAP solve).

    **Windows** (``chunk_frames``).  Window ``j`` starts at frame ``a = j * chunk_frames`` and
    holds ``chunk_frames + overlap`` frames; its first ``chunk_frames`` are kept, the look-ahead
    only informs them.  The first state's prior is the Kalman filter's prediction ``N(m, P)``
    of frame ``a`` given every frame before it (the previous window's kept frames,
    linearised at their MAP poses), so the past enters exactly (to linearisation) and only
    the data more than ``overlap`` frames ahead are left out.  The chart (mean of all valid
    per-frame poses), ``sigma_px`` and the prior are global: the prior is learned once, by
    Whittle's likelihood on the whole record's per-frame pose series (linearised in
    windows).  Per-frame results are gathered in host buffers: memory = the inputs, the
    per-frame resection and the result (all O(F), about 2.5 kB per frame with 12 targets)
    plus one window.  The result has no ``linearisation``/``data`` (:meth:`Smoothed.resolve`
    and :meth:`Smoothed.log_evidence` need one window); ``log_evidence_value`` is the sum of
    the windows' conditional evidences of their kept frames.

    Returns:
        A :class:`Smoothed`.
    """
    require_x64("jaxresect.smooth")
    tick = ((lambda done: progress("smooth", done, 4)) if progress is not None
            else (lambda done: None))
    opts = SmoothOptions() if options is None else options
    if not isinstance(camera, Camera):
        raise ValueError(f"argument 'camera': expected a jaxresect.Camera, got "
                         f"{type(camera).__name__}")
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise ValueError(f"argument 'fps': expected a number, got {fps!r}") from None
    if not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"argument 'fps': must be positive, got {fps!r}")
    if robust not in (None, "huber", "cauchy"):
        raise ValueError(f"argument 'robust': expected None, 'huber' or 'cauchy', got {robust!r}")
    if learn is True:
        learn = "whittle"
    if learn not in (False, "whittle", "evidence"):
        raise ValueError(f"argument 'learn': expected True, False, 'whittle' or 'evidence', got "
                         f"{learn!r}")
    if resect_options is not None and not isinstance(resect_options, AdjustmentOptions):
        raise ValueError(f"argument 'resect_options': expected jaxresect.AdjustmentOptions, "
                         f"got {type(resect_options).__name__}")
    prior = _prior_of(prior)
    if not isinstance(prior, AbstractPrior):
        raise ValueError(f"argument 'prior': expected a prior from jaxresect.priors, got "
                         f"{type(prior).__name__}")
    if learn is False and not prior.is_complete:
        missing = [n for n in prior.parameter_names if getattr(prior, n) is None]
        raise ValueError(f"argument 'prior': learn=False needs every parameter; "
                         f"{', '.join(missing)} missing")
    if chunk_frames is not None:
        if isinstance(chunk_frames, bool) or not isinstance(chunk_frames, (int, np.integer)) \
                or chunk_frames < 64:
            raise ValueError(f"argument 'chunk_frames': expected an integer of at least 64 "
                             f"frames (or None), got {chunk_frames!r}")
        chunk_frames = int(chunk_frames)
    if overlap is None:
        overlap = 256
    elif isinstance(overlap, bool) or not isinstance(overlap, (int, np.integer)) or overlap < 0:
        raise ValueError(f"argument 'overlap': expected a non-negative integer (frames), got "
                         f"{overlap!r}")
    overlap = int(overlap)
    ob = check_observations(camera, object_points, image_points, visible, sigma_px=sigma_px,
                            one_frame=False, min_frames=2)
    X, x = ob.points, ob.pixels
    F = ob.frames
    fps, steps = _frame_steps(times, F, fps)
    windowed = chunk_frames is not None and chunk_frames < F
    if windowed and learn == "evidence":
        raise ValueError("argument 'learn': 'evidence' needs the whole record in one window; "
                         "with chunk_frames use True ('whittle') or False")

    plan = _Plan(fps=fps, steps=None if steps is None else tuple(float(v) for v in steps),
                 learn=learn, robust=robust, options=opts, resect_options=resect_options,
                 devices=None if devices is None else tuple(devices),
                 windows=(chunk_frames, overlap) if windowed else None)
    inputs = (camera, X, x, visible, init, sigma_px, pivot, prior)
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


def _smooth(camera, X, x, visible, init, sigma_px, pivot, prior, plan: _Plan,
            tick=lambda done: None) -> Smoothed:
    """The smoothing solve after :func:`smooth`'s checks: the same code eagerly and traced."""
    robust, opts = plan.robust, plan.options
    F = x.shape[0]
    vis = jnp.all(jnp.isfinite(jnp.asarray(x)), -1)
    if visible is not None:
        vis = vis & jnp.broadcast_to(jnp.asarray(visible), vis.shape)


    # (1) per-frame resections (their minima decided on the host, the report in JAX)
    if isinstance(init, Resection):
        if init.R.shape[0] != F:
            raise ValueError(f"argument 'init': the Resection has {init.R.shape[0]} frames, the "
                             f"observations {F}")
        raw = init
    else:
        raw = resect(camera, X, x, visible, robust=robust, init=init,
                     options=plan.resect_options, devices=plan.devices)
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
        w = w & ~raw.outliers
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
    mesh, put = (None, None) if traced else placement(plan.devices)
    chart = _chart_of(raw.R, raw.t, valid, pivot)
    rec = Record.of(camera, X, x, w, valid, raw, chart, sigma, robust=robust, options=opts,
                    fps=plan.fps, steps=plan.step_array, mesh=mesh, put=put)
    if plan.windows is not None:
        return smooth_windows(rec, prior, plan.learn, *plan.windows, tick)
    return smooth_whole(rec, prior, plan.learn, tick)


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
                     robust=None, sigma_px=None, devices=None, chunk_frames=None, overlap=None,
                     progress=None) -> Smoothed:
    """:func:`smooth` started from an existing per-frame ``resection``, with a video
    container's time stamps as they come (what the pipeline, ``jaxresect resect --smooth``
    and the rolling-shutter correction's smoothed velocities call); ``prior`` is a
    :class:`~jaxresect.priors.AbstractPrior`, a name of
    :data:`~jaxresect.priors.PRIOR_NAMES` or ``"auto"``/``None`` (the default prior).
    ``times`` (seconds per frame, the container's time stamps), when given, are
    :func:`smooth`'s: the prior steps through the true intervals (dropped frames, a variable
    rate); a time stamp that does not advance (a repeated one) is taken one median interval
    after the frame before.  ``devices``, ``chunk_frames`` and ``overlap`` are
    :func:`smooth`'s; videos longer than :data:`AUTO_CHUNK_FRAMES` frames are smoothed in
    windows of that many frames unless ``chunk_frames`` says otherwise."""
    if chunk_frames is None and np.shape(image_points)[0] > 2 * AUTO_CHUNK_FRAMES:
        chunk_frames = AUTO_CHUNK_FRAMES
    times = advancing_times(times)
    return smooth(camera, object_points, image_points, fps=fps, times=times, prior=prior,
                  init=resection,
                  robust=robust, sigma_px=sigma_px, devices=devices, chunk_frames=chunk_frames,
                  overlap=overlap, progress=progress)
