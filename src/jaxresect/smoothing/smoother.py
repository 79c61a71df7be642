"""The smoother's entry points: :func:`smooth` (checks, per-frame resections, the prior's
learning, one window or many) and :func:`smooth_resection` (the pipeline's)."""

from __future__ import annotations

import numpy as np

from .._runtime.validate import concrete
from ..camera import Camera
from ..io import DEFAULT_FPS
from ..resection.observations import check_observations
from ..resection.solve import AdjustmentOptions, Resection, resect
from ..status import Status
from .measurement import _chart_of
from .mesh import placement
from .priors import AbstractPrior, ConstantVelocity
from .result import Smoothed, SmoothOptions
from .windows import _Record, _smooth_whole, _smooth_windows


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
    from .._runtime.config import require_x64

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
    from .._eager_derivative import is_traced
    from .._smooth_gradients import smooth_traced

    if is_traced(camera, object_points, image_points, sigma_px, prior, pivot, visible, init):
        return smooth_traced(camera, object_points, image_points, visible, dict(
            fps=fps, times=times, prior=prior, init=init, learn=learn, robust=robust,
            sigma_px=sigma_px, pivot=pivot, options=opts, resect_options=resect_options,
            devices=devices, chunk_frames=chunk_frames, overlap=overlap, progress=progress))
    mesh, put = placement(devices)
    ob = check_observations(camera, object_points, image_points, visible, sigma_px=sigma_px,
                            one_frame=False, min_frames=2)
    X, x, vis = ob.points, ob.pixels, ob.visible
    F = ob.frames
    fps, steps = _frame_steps(times, F, fps)
    windowed = chunk_frames is not None and chunk_frames < F
    if windowed and learn == "evidence":
        raise ValueError("argument 'learn': 'evidence' needs the whole record in one window; "
                         "with chunk_frames use True ('whittle') or False")

    # (1) per-frame resections
    if isinstance(init, Resection):
        if init.R.shape[0] != F:
            raise ValueError(f"argument 'init': the Resection has {init.R.shape[0]} frames, the "
                             f"observations {F}")
        raw = init
    else:
        raw = resect(camera, X, x, visible, robust=robust, init=init, options=resect_options,
                     devices=devices)
    tick(1)
    status_raw = np.asarray(raw.status)
    valid = status_raw == Status.OK
    if valid.sum() < 2:
        raise ValueError(f"argument 'image_points': {int(valid.sum())} frame(s) have a valid "
                         f"per-frame pose; smoothing needs at least 2")
    w = vis & valid[:, None]
    if robust is not None:
        w = w & ~np.asarray(raw.outliers)
    if sigma_px is None:
        red = np.asarray(raw.redundancy)[valid]
        s0 = np.asarray(raw.sigma0)[valid]
        sigma = float(np.sqrt(np.sum(s0 ** 2 * red) / max(np.sum(red), 1.0)))
        sigma = sigma if np.isfinite(sigma) and sigma > 0 else 1.0
    else:
        sigma = float(sigma_px)
        if not np.isfinite(sigma) or sigma <= 0:
            raise ValueError(f"argument 'sigma_px': must be positive, got {sigma_px!r}")
    if pivot is None:
        pivot = X.reshape(-1, 3).mean(0)
    pivot = np.asarray(pivot, dtype=float)
    if pivot.shape != (3,) or not np.all(np.isfinite(pivot)):
        raise ValueError(f"argument 'pivot': expected three finite numbers (m), got {pivot!r}")

    # (2) chart (on the host's default device: the same whatever `devices`) and the record
    poses = (np.asarray(raw.R), np.asarray(raw.t))
    chart = _chart_of(*poses, valid, pivot)
    rec = _Record(camera=camera, points=X, observed=x, weights=w, valid=valid, raw=raw,
                  poses=poses,
                  chart=chart, sigma=sigma, robust=robust, options=opts, fps=fps, steps=steps,
                  mesh=mesh, put=put)
    if windowed:
        return _smooth_windows(rec, prior, learn, chunk_frames, overlap, tick)
    return _smooth_whole(rec, prior, learn, tick)


def _frame_steps(times, F: int, fps: float):
    """``(fps, steps)`` from :func:`smooth`'s ``times``: ``steps (F,)`` the interval from each
    frame to the next (the last one the median), or None when ``times`` is None or evenly
    spaced (then ``fps`` is its rate)."""
    if times is None:
        return fps, None
    if concrete(times) is None:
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
        from .priors import prior_from_name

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
