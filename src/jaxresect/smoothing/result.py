"""The smoother's result, :class:`Smoothed`, and its options, :class:`SmoothOptions`."""

from __future__ import annotations

import dataclasses
from typing import Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .._numerics.robust import AbstractRobustLoss, robust_loss
from .._runtime.decisions import values_of
from ..io import pose_columns
from ..motion import Motion, relative_motion
from ..resection.options import AdjustmentOptions
from ..resection.result import Resection
from ..resection.result import renamed as _renamed
from ..rotations import so3_log_compiled
from ..status import Status
from . import learning as lrn
from .chart import Chart
from .map import _log_evidence, _solve_core
from .measurement import Linearisation, _Data
from .mesh import on_one_device
from .priors import AbstractPrior


def _learn(value):
    return "whittle" if value is True else value


def _pivot(value):
    return None if value is None else jnp.asarray(value, dtype=float)


def _devices(value):
    return None if value is None else tuple(value)


class SmoothOptions(eqx.Module):
    """Options of the smoothing pass, checked once when made (static, but for ``pivot``: each
    distinct set compiles once).

    >>> jr.smooth(cam, X, x, fps=30, options=jr.SmoothOptions(learn="evidence", robust="huber"))
    """

    learn: Literal["whittle", "evidence"] | bool = eqx.field(static=True, default="whittle",
                                                            converter=_learn)
    """How the prior's free parameters are learned: ``"whittle"`` (default, ``True``:
    maximise Whittle's frequency-domain evidence), ``"evidence"`` (then refine on the exact
    Kalman-filter evidence: slower; not with ``chunk_frames``), or ``False`` (use the prior
    as given; every parameter needs a value)."""
    robust: AbstractRobustLoss | None = eqx.field(static=True, default=None,
                                                  converter=robust_loss)
    """``None``, ``"huber"``, ``"cauchy"`` or a loss with its scale: a robust loss on each
    target's residual; the per-frame resections then reject outliers (with the same loss),
    which stay out of the smoothing too."""
    pivot: Float[Array, 3] | None = eqx.field(default=None, converter=_pivot)
    """``(3,)`` the point of the structure (structure coordinates, m) whose displacement the
    prior models (default: the centroid of the targets); differentiable."""
    chunk_frames: int | None = eqx.field(static=True, default=None)
    """Smooth a long video in windows of ``chunk_frames + overlap`` frames, with working
    memory that does not grow with the video's length (:func:`~jaxresect.smooth`);
    ``None`` (default) or at least the video's length: one window."""
    overlap: int = eqx.field(static=True, default=256)
    """Look-ahead frames of each window (~8.5 s at 30 fps)."""
    resect: AdjustmentOptions | None = eqx.field(static=True, default=None)
    """The per-frame resections' :class:`~jaxresect.AdjustmentOptions` (when ``init`` is not a
    ``Resection``); their ``robust`` and ``devices`` are the smoother's.  ``interior="free"``
    and ``fix`` have no place here: the smoother's state is the six exterior parameters."""
    devices: tuple | None = eqx.field(static=True, default=None, converter=_devices)
    """The JAX devices to shard the frames over (default: all local devices; also the per-frame
    resections').  The per-frame parts (linearisation, reprojection costs and gradients) run
    sharded over a mesh on the ``"frames"`` axis; the time recursions run replicated.  The
    result is the same (to rounding) whatever the number of devices."""
    tol: float = eqx.field(static=True, default=1e-2)
    """Refinement stops when no frame's projected targets moved by more than this (pixels,
    the 2-norm over the frame) in the last step."""
    max_iterations: int = eqx.field(static=True, default=10)
    """Most refinement steps after the first Gauss-Newton step."""
    learn_tol: float = eqx.field(static=True, default=1e-6)
    """BFGS tolerance (relative and absolute) of the prior's learning."""
    learn_max_steps: int = eqx.field(static=True, default=256)
    """BFGS iteration limit of the prior's learning."""

    def __check_init__(self):
        if self.learn not in (False, "whittle", "evidence"):
            raise ValueError(f"argument 'learn': expected True, False, 'whittle' or "
                             f"'evidence', got {self.learn!r}")
        if self.pivot is not None:
            p = values_of(self.pivot)
            if self.pivot.shape != (3,) or (p is not None and not np.all(np.isfinite(p))):
                raise ValueError(f"argument 'pivot': expected three finite numbers (m), got "
                                 f"{self.pivot!r}")
        c = self.chunk_frames
        if c is not None and (isinstance(c, bool) or not isinstance(c, (int, np.integer))
                              or c < 64):
            raise ValueError(f"argument 'chunk_frames': expected an integer of at least 64 "
                             f"frames (or None), got {c!r}")
        o = self.overlap
        if isinstance(o, bool) or not isinstance(o, (int, np.integer)) or o < 0:
            raise ValueError(f"argument 'overlap': expected a non-negative integer (frames), "
                             f"got {o!r}")
        if c is not None and self.learn == "evidence":
            raise ValueError("argument 'learn': 'evidence' needs the whole record in one "
                             "window; with chunk_frames use True ('whittle') or False")
        if self.resect is not None:
            if not isinstance(self.resect, AdjustmentOptions):
                raise ValueError(f"argument 'resect': expected jaxresect.AdjustmentOptions, "
                                 f"got {type(self.resect).__name__}")
            if self.resect.interior != "fixed" or self.resect.fix:
                raise ValueError("argument 'resect': the smoother's state is the six exterior "
                                 "parameters (interior='fixed', nothing in fix)")
        if self.devices is not None and not self.devices:
            raise ValueError("argument 'devices': no device given")
        for name in ("max_iterations", "learn_max_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"argument {name!r}: expected a positive integer, got {v!r}")

    def resection_options(self) -> AdjustmentOptions:
        """The per-frame resections' options: :attr:`resect` with the smoother's robust loss
        and devices."""
        base = AdjustmentOptions() if self.resect is None else self.resect
        return dataclasses.replace(base, robust=self.robust, devices=self.devices)


class Smoothed(eqx.Module):
    """Result of :func:`smooth` (leading axis: frames).

    Attributes:
        R, t: ``(F, 3, 3)``, ``(F, 3)`` smoothed object -> camera poses (OpenCV).
        status: ``(F,)`` 0 where the posterior is valid (bridged frames included).
        bridged: ``(F,)`` frames without a valid per-frame pose, bridged by the prior.
        covariance: ``(F, 6, 6)`` posterior covariance of the pose coordinates ``(a, phi)``:
            pivot displacement (m) and rotation vector (rad) in the chart centre's structure
            axes (:attr:`chart`).
        pose_covariance: ``(F, 6, 6)`` the same posterior in the tangent of
            ``Resection.pose_covariance``: ``R = exp(eps_r) R^, t = t^ + eps_t`` (camera axes).
        coordinates: ``(F, 6)`` the pose coordinates ``(a, phi)``.
        state, state_sigmas: ``(F, D)`` posterior means and standard deviations of the
            prior's whole state per DOF (DOF-major: index ``i * m + j`` is component ``j`` of
            DOF ``i``; e.g. for :class:`~jaxresect.priors.ConstantVelocity` the velocities
            in m/s and rad/s).
        rms_px: ``(F,)`` RMS reprojection error at the smoothed pose (visible targets).
        n_points: ``(F,)`` targets measured in each frame (0 where bridged).
        prior: the prior used (fitted unless learning was off).
        raw: the per-frame :class:`~jaxresect.resection.Resection` it started from.
        chart: the :class:`~jaxresect.smoothing.chart.Chart` of the pose coordinates.
        sigma_px: pixel noise of the measurements.
        log_evidence_value: log marginal likelihood of the observations under the prior,
            linearised at the per-frame poses (pixels; the exact Gaussian integral).
        iterations: refinement steps taken after the first Gauss-Newton step.
        converged: whether the refinement met ``tol``.
        learning: how the prior was learned (:class:`~jaxresect.smoothing.learning.LearnInfo`).
        linearisation: the :class:`Linearisation` (for :meth:`log_evidence`); None when
            smoothed in windows (``chunk_frames``).
        data: the padded observations (for :meth:`resolve`); None when smoothed in windows.
        fps: frames per second.
        options: the :class:`SmoothOptions` used.
    """

    R: Float[Array, "F 3 3"]
    t: Float[Array, "F 3"]
    status: Int[Array, " F"]
    bridged: Bool[Array, " F"]
    covariance: Float[Array, "F 6 6"]
    pose_covariance: Float[Array, "F 6 6"]
    coordinates: Float[Array, "F 6"]
    state: Float[Array, "F D"]
    state_sigmas: Float[Array, "F D"]
    rms_px: Float[Array, " F"]
    n_points: Int[Array, " F"]
    prior: AbstractPrior
    raw: Resection
    chart: Chart
    sigma_px: Float[Array, ""]
    log_evidence_value: Float[Array, ""]
    iterations: Int[Array, ""]
    converged: Bool[Array, ""]
    linearisation: Linearisation | None
    data: _Data | None
    learning: lrn.LearnInfo | None = eqx.field(static=True)
    fps: float = eqx.field(static=True)
    options: SmoothOptions = SmoothOptions()

    @property
    def valid(self) -> Bool[Array, " F"]:
        return self.status == Status.OK

    @property
    def pose_sigmas(self) -> Float[Array, "F 6"]:
        """Posterior standard deviations of the pose coordinates (m, m, m, rad, rad, rad: the
        chart of :attr:`covariance`).  The 6DOF's are ``motion().sigmas``."""
        return jnp.sqrt(jnp.clip(jnp.diagonal(self.covariance, axis1=-2, axis2=-1), 0.0))

    @property
    def sigmas(self) -> Float[Array, "F 6"]:
        """Deprecated: :attr:`pose_sigmas` (the name ``sigmas`` is the 6DOF's, in
        :class:`~jaxresect.motion.Motion`)."""
        _renamed("Smoothed.sigmas", "Smoothed.pose_sigmas (the pose coordinates' posterior "
                 "standard deviations; the 6DOF's are motion().sigmas)")
        return self.pose_sigmas

    def to_opencv(self):
        """``(rvecs, tvecs)``, each ``(F, 3)``: smoothed object -> camera poses."""
        return so3_log_compiled(self.R), self.t

    def motion(self, reference=None, origin=None) -> Motion:
        """The structure's 6DOF relative to ``reference`` (default: the first measured frame,
        i.e. valid and not bridged — an extrapolated pose before the first observation would
        make a poor reference; or a frame index; or a pose ``(rvec, tvec)``) about ``origin``
        (structure coordinates), with standard deviations from the posterior (the reference
        pose counts as exact)."""
        if reference is None:
            measured = (self.status == Status.OK) & ~self.bridged
            known = values_of(measured)
            if known is None:        # traced: the first measured frame, chosen in the program
                reference = jnp.argmax(measured)
            elif known.any():
                reference = int(np.flatnonzero(known)[0])
        return relative_motion(self.R, self.t, self.pose_covariance, self.status, reference,
                               origin)

    def prior_summary(self) -> dict:
        """The prior as JSON-ready numbers: its class, each parameter per DOF (physical units,
        see :mod:`jaxresect.priors`), which were fixed, how it was learned and the log
        evidence (for ``summary.json`` and reports)."""
        out = {"prior": type(self.prior).__name__, "parameters": {},
               "fixed": list(self.prior.fixed),
               "log_evidence": float(self.log_evidence_value),
               "sigma_px": float(self.sigma_px),
               "refinement_steps": int(self.iterations), "converged": bool(self.converged),
               "bridged_frames": int(np.sum(np.asarray(self.bridged)))}
        for name in self.prior.parameter_names:
            v = getattr(self.prior, name)
            out["parameters"][name] = None if v is None else np.asarray(v).tolist()
        if self.learning is not None:
            out["learning"] = {"method": self.learning.method, "steps": self.learning.steps,
                               "converged": self.learning.converged}
        return out

    def _whole(self, what: str):
        if self.data is None or self.linearisation is None:
            raise ValueError(f"argument 'self': {what}() needs the whole record in one window; "
                             f"this result was smoothed in windows (chunk_frames)")

    def resolve(self, prior: AbstractPrior | None = None) -> Float[Array, "F 6"]:
        """The MAP pose coordinates (``(F, 6)``, as :attr:`coordinates`) of the same
        observations under ``prior`` (default: the fitted one), without re-learning.

        Differentiable with respect to the prior's parameters by implicit differentiation
        through the optimum: ``jax.jacobian(lambda p: sm.resolve(p)[:, 2])(sm.prior)`` is
        the sensitivity of the heave coordinate to every prior parameter.
        """
        self._whole("resolve")
        prior = self.prior if prior is None else prior
        if not isinstance(prior, AbstractPrior) or not prior.is_complete:
            raise ValueError("argument 'prior': expected a jaxresect prior with every "
                             "parameter given")
        data, lin = on_one_device((self.data, self.linearisation))
        sol = _solve_core(prior, lin.interval, data, self.chart, lin, self.options)
        return sol.coordinates[:self.R.shape[0]]

    def log_evidence(self, prior: AbstractPrior | None = None) -> Float[Array, ""]:
        """Log marginal likelihood of the observations (pixels) under ``prior`` (default: the
        fitted one), the measurements linearised at the per-frame poses.  Differentiable
        with respect to the prior's parameters (``jax.grad(sm.log_evidence)(sm.prior)``)."""
        self._whole("log_evidence")
        prior = self.prior if prior is None else prior
        if not isinstance(prior, AbstractPrior):
            raise ValueError(f"argument 'prior': expected a jaxresect prior, got "
                             f"{type(prior).__name__}")
        if not prior.is_complete:
            raise ValueError("argument 'prior': every parameter needs a value")
        return _log_evidence(prior, self.linearisation)

    def columns(self, motion: Motion | None = None, *, reference=None, origin=None,
                raw: bool = True) -> dict[str, np.ndarray]:
        """Per-frame table columns as NumPy (without ``frame``/``time``): docs/conventions.md's
        ``status, rms_px, rvec_*, tvec_*, surge ... yaw, sigma_surge ... sigma_yaw`` from the
        smoothed poses and the posterior, then ``bridged`` (0/1) and ``n_points``; with
        ``raw`` also the per-frame resection's ``raw_status, raw_rms_px, raw_surge ...
        raw_yaw, raw_sigma_surge ... raw_sigma_yaw``, referred to the same reference pose
        (the smoothed pose of the reference frame) so that raw and smoothed series compare.

        ``motion`` (from :meth:`motion`) or ``reference``/``origin`` choose the 6DOF's
        reference (default: the first valid frame) and reference point.
        """
        if motion is None:
            motion = self.motion(reference, origin)
        elif reference is not None:
            raise ValueError("argument 'reference': give either a motion or a reference")
        rvec, tvec = (np.asarray(a) for a in self.to_opencv())
        if motion.reference >= 0:
            ref_pose = (rvec[motion.reference], tvec[motion.reference])
        elif reference is not None and not isinstance(reference, (int, np.integer)):
            ref_pose = reference
        else:
            raise ValueError("argument 'motion': its reference pose is unknown; pass "
                             "reference=(rvec, tvec) as well")
        cols = pose_columns(self.status, self.rms_px, rvec, tvec, motion.columns(),
                            hide_invalid=True)
        cols["bridged"] = np.asarray(self.bridged).astype(int)
        cols["n_points"] = np.asarray(self.n_points).astype(int)
        if raw:
            raw_motion = self.raw.motion(ref_pose, motion.origin)
            cols["raw_status"] = np.asarray(self.raw.status).astype(int)
            cols["raw_rms_px"] = np.asarray(self.raw.rms_px)
            for name, values in raw_motion.columns().items():
                cols[f"raw_{name}"] = values
        return cols
