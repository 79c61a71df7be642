"""The smoothing pass: the whole trajectory's MAP estimate under a learned motion prior.

>>> sm = jr.smooth(cam, object_points, image_points, fps=29.97)   # prior learned from the data
>>> rvecs, tvecs = sm.to_opencv()          # smoothed object -> camera poses, (F, 3) each
>>> sm.covariance, sm.sigmas               # posterior of the pose coordinates, per frame
>>> sm.prior                               # the fitted prior (physical units)
>>> sm.motion().values                     # surge, sway, heave (m), roll, pitch, yaw (deg)

**Model.**  The state of frame ``k`` holds the structure's pose coordinates ``z_k`` (pivot
displacement and rotation vector in the chart centre's structure axes, :mod:`jaxresect._chart`)
and, depending on the prior, their derivatives or oscillator states (:mod:`jaxresect.priors`):
six independent linear SDEs sampled exactly at ``dt = 1 / fps``, or over each frame's own
interval when the frames' ``times`` are given (dropped frames, variable rate: a transition
and process noise per step, :meth:`~jaxresect.priors.Prior.state_space`).  The measurements
are the reprojection residuals of every visible target of every frame with a valid per-frame
pose, through the same camera model as :func:`jaxresect.resect` (OpenCV distortion), with the
pixel noise ``sigma_px`` (default: the pooled ``sigma0`` of the per-frame resections) and an
optional robust loss.  The estimate minimises

    1/2 sum_k (x_{k+1} - A x_k)^T Q^-1 (x_{k+1} - A x_k) + 1/2 x_0^T P0^-1 x_0
        + sum_k sum_i rho(|v_ki|^2) / (2 sigma_px^2),       v_ki = observed - projected (px)

**Solver.**  (1) Per-frame resections (``init``, default :func:`jaxresect.resect`) give each
frame's pose and its information ``H_k = J^T J / sigma^2``; (2) the prior's parameters are
learned from them (:mod:`jaxresect._learning`); (3) one Gauss-Newton step linearised there —
a Kalman filter and modified Bryson-Frazier smoother (:mod:`jaxresect._kalman`), O(F) —
gives the trajectory, the posterior covariances and the evidence; (4) quasi-Newton
refinement with the *exact* gradient of the full reprojection objective and the Gauss-Newton
Hessian of step (3) (only the cheap mean recursions rerun) until no frame's targets move by
more than ``tol`` pixels.  Updates are additive in the pose coordinates (the chart's
retraction, :mod:`jaxresect._chart`).

**Gaps.**  A frame without a valid per-frame pose (too few targets, a failed resection)
contributes no measurement: its pose is the prior's interpolation (or extrapolation at the
ends) between the measured frames, and its posterior uncertainty grows with the distance to
them.  It keeps ``status`` 0 with ``bridged`` True.

**Derivatives.**  ``jax.grad``/``jacfwd``/``jvp`` of :func:`smooth` itself, with respect to
the targets, the camera, the observations, ``sigma_px`` and (``learn=False``) the prior, go
through :mod:`jaxresect._smooth_gradients` (the eager answer, with the tangent of the same
solve).  The MAP trajectory is differentiable with respect to the prior's
parameters (and the observations) by implicit differentiation through the optimum
(``_map_states``, a custom JVP; the tangent system — the exact Hessian of the objective,
block tridiagonal, assembled per block: the prior's constant blocks plus each frame's 6 x 6
measurement Hessian — is solved by :mod:`jaxresect._blocktri`).  The evidence
(:meth:`Smoothed.log_evidence`) is differentiable through the Kalman filter.

**Scale-out.**  ``devices=`` (default: all local devices) shards the frames over a
``jax.sharding.Mesh`` on a ``"frames"`` axis: the padded per-frame arrays are placed with a
``NamedSharding`` and every per-frame part (linearisation, reprojection costs and gradients,
RMS) is constrained to that sharding, so each device computes its own frames; their results
are gathered (replicated) before the time recursions and the sums over frames, which
therefore run in the same order whatever the number of devices (the answer agrees to
rounding, 1e-8 tested).  ``chunk_frames=`` smooths a long video in windows with the Kalman
filter's state carried from one window to the next (see :func:`smooth`): working memory is
one window, whatever the video's length.  :meth:`Smoothed.resolve` and
:meth:`Smoothed.log_evidence` (which may be traced, inside ``jit``/``grad``) use no mesh.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from jaxtyping import Array, Bool, Float, Int

from . import _blocktri as bt
from . import _kalman as kal
from . import _learning as lrn
from . import _linalg as _la
from . import _robust
from ._chart import Chart, mean_chart
from ._validate import concrete
from .camera import Camera, distort
from .io import DEFAULT_FPS
from .motion import Motion, relative_motion
from .priors import ConstantVelocity, Prior
from .resection import Resection, resect
from .rotations import so3_log
from .status import Status

__all__ = ["SmoothOptions", "Smoothed", "Linearisation", "smooth", "smooth_resection",
           "default_prior"]


def default_prior() -> Prior:
    """The prior :func:`smooth` uses when none is given: :class:`ConstantVelocity`, learned."""
    return ConstantVelocity()


class SmoothOptions(eqx.Module):
    """Options of the smoothing solve (static: each distinct set compiles once)."""

    tol: float = eqx.field(static=True, default=1e-2)
    """Refinement stops when no frame's projected targets moved by more than this (pixels,
    the 2-norm over the frame) in the last step."""
    max_iterations: int = eqx.field(static=True, default=10)
    """Most refinement steps after the first Gauss-Newton step."""
    robust_scale: float = eqx.field(static=True, default=2.0)
    """Huber / Cauchy threshold on a target's residual (pixels)."""
    learn_tol: float = eqx.field(static=True, default=1e-6)
    """BFGS tolerance (relative and absolute) of the prior's learning."""
    learn_max_steps: int = eqx.field(static=True, default=256)
    """BFGS iteration limit of the prior's learning."""


class _Data(eqx.Module):
    """Per-frame observations (padded to the compiled frame count)."""

    points: Float[Array, "F n 3"] | Float[Array, "n 3"]
    observed: Float[Array, "F n 2"]
    weights: Float[Array, "F n"]
    used: Bool[Array, " F"]
    camera: Camera
    sigma: Float[Array, ""]
    distorted: bool = eqx.field(static=True)
    robust: str | None = eqx.field(static=True)
    robust_scale: float = eqx.field(static=True)
    shared_points: bool = eqx.field(static=True)


class Linearisation(eqx.Module):
    """The measurements linearised at the per-frame poses, whitened (see
    :mod:`jaxresect._kalman`): what :meth:`Smoothed.log_evidence` needs.

    Attributes:
        L: ``(F, 6, 6)`` ``H_k = L_k L_k^T``, the information about the pose coordinates.
        nu: ``(F, 6)`` whitened measurements.
        used: ``(F,)`` measured frames.
        constant: the part of the log evidence that does not depend on the prior.
        dt: frame interval (s); the nominal one (the median) when ``steps`` are given.
        steps: ``(F,)`` the interval from each frame to the next (s, padded frames at
            ``dt``), when the frames are not evenly spaced (``smooth(times=)``); else None.
    """

    L: Float[Array, "F 6 6"]
    nu: Float[Array, "F 6"]
    used: Bool[Array, " F"]
    constant: Float[Array, ""]
    dt: float = eqx.field(static=True)
    steps: Float[Array, " F"] | None = None

    @property
    def interval(self):
        """What the prior is discretised at: ``steps`` when given, else ``dt``."""
        return self.dt if self.steps is None else self.steps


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
        chart: the :class:`~jaxresect._chart.Chart` of the pose coordinates.
        sigma_px: pixel noise of the measurements.
        log_evidence_value: log marginal likelihood of the observations under the prior,
            linearised at the per-frame poses (pixels; the exact Gaussian integral).
        iterations: refinement steps taken after the first Gauss-Newton step.
        converged: whether the refinement met ``tol``.
        learning: how the prior was learned (:class:`~jaxresect._learning.LearnInfo`).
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
    prior: Prior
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
    options: SmoothOptions = eqx.field(static=True, default=SmoothOptions())

    @property
    def valid(self) -> Bool[Array, " F"]:
        return self.status == Status.OK

    @property
    def sigmas(self) -> Float[Array, "F 6"]:
        """Posterior standard deviations of the pose coordinates (m, m, m, rad, rad, rad)."""
        return jnp.sqrt(jnp.clip(jnp.diagonal(self.covariance, axis1=-2, axis2=-1), 0.0))

    def to_opencv(self):
        """``(rvecs, tvecs)``, each ``(F, 3)``: smoothed object -> camera poses."""
        return so3_log(self.R), self.t

    def motion(self, reference=None, origin=None) -> Motion:
        """The structure's 6DOF relative to ``reference`` (default: the first measured frame,
        i.e. valid and not bridged — an extrapolated pose before the first observation would
        make a poor reference; or a frame index; or a pose ``(rvec, tvec)``) about ``origin``
        (structure coordinates), with standard deviations from the posterior (the reference
        pose counts as exact)."""
        if reference is None:
            measured = np.flatnonzero((np.asarray(self.status) == Status.OK)
                                      & ~np.asarray(self.bridged))
            reference = int(measured[0]) if measured.size else None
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

    def resolve(self, prior: Prior | None = None) -> Float[Array, "F 6"]:
        """The MAP pose coordinates (``(F, 6)``, as :attr:`coordinates`) of the same
        observations under ``prior`` (default: the fitted one), without re-learning.

        Differentiable with respect to the prior's parameters by implicit differentiation
        through the optimum: ``jax.jacobian(lambda p: sm.resolve(p)[:, 2])(sm.prior)`` is
        the sensitivity of the heave coordinate to every prior parameter.
        """
        self._whole("resolve")
        prior = self.prior if prior is None else prior
        if not isinstance(prior, Prior) or not prior.is_complete:
            raise ValueError("argument 'prior': expected a jaxresect prior with every "
                             "parameter given")
        out = _solve_core(prior, self.linearisation.interval, self.data, self.chart,
                          self.linearisation, self.options)
        return out["z"][:self.R.shape[0]]

    def log_evidence(self, prior: Prior | None = None) -> Float[Array, ""]:
        """Log marginal likelihood of the observations (pixels) under ``prior`` (default: the
        fitted one), the measurements linearised at the per-frame poses.  Differentiable
        with respect to the prior's parameters (``jax.grad(sm.log_evidence)(sm.prior)``)."""
        self._whole("log_evidence")
        prior = self.prior if prior is None else prior
        if not isinstance(prior, Prior):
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
        if motion.reference >= 0:
            ref_pose = (np.asarray(so3_log(self.R[motion.reference])),
                        np.asarray(self.t[motion.reference]))
        elif reference is not None and not isinstance(reference, (int, np.integer)):
            ref_pose = reference
        else:
            raise ValueError("argument 'motion': its reference pose is unknown; pass "
                             "reference=(rvec, tvec) as well")
        rvec, tvec = (np.asarray(a) for a in self.to_opencv())
        status = np.asarray(self.status).astype(int)
        cols = {"status": status, "rms_px": np.asarray(self.rms_px)}
        for i, c in enumerate("xyz"):
            cols[f"rvec_{c}"] = np.where(status == 0, rvec[:, i], np.nan)
        for i, c in enumerate("xyz"):
            cols[f"tvec_{c}"] = np.where(status == 0, tvec[:, i], np.nan)
        cols.update(motion.columns())
        cols["bridged"] = np.asarray(self.bridged).astype(int)
        cols["n_points"] = np.asarray(self.n_points).astype(int)
        if raw:
            raw_motion = self.raw.motion(ref_pose, motion.origin)
            cols["raw_status"] = np.asarray(self.raw.status).astype(int)
            cols["raw_rms_px"] = np.asarray(self.raw.rms_px)
            for name, values in raw_motion.columns().items():
                cols[f"raw_{name}"] = values
        return cols


# -------------------------------------------------------------------------- measurement model
def _project(camera: Camera, distorted: bool, chart: Chart, z, points):
    R, t = chart.to_pose(z)
    Xc = points @ R.T + t
    xn = Xc[:, :2] / Xc[:, 2:3]
    if distorted:
        xn = distort(camera.dist, xn)
    return jnp.stack([camera.fx * xn[:, 0] + camera.cx, camera.fy * xn[:, 1] + camera.cy], -1)


def _frame_cost(data: _Data, chart: Chart, z, pts, obs, w):
    """``sum_i w_i rho(|v_i|^2) / (2 sigma^2)`` of one frame."""
    v = obs - _project(data.camera, data.distorted, chart, z, pts)
    s = jnp.sum(v * v, -1)
    rho, _ = _robust.rho(data.robust, s, data.robust_scale)
    return 0.5 * jnp.sum(w * rho) / data.sigma ** 2


def _frame_linear(data: _Data, chart: Chart, z, pts, obs, w):
    """Residuals and Jacobian of one frame at ``z``: ``H = sum w rho' J^T J / sigma^2``,
    ``g = sum w rho' J^T v / sigma^2`` (``-g`` is the cost's gradient), ``|v|^2_w / sigma^2``
    and the weighted number of coordinates."""
    def f(zz):
        m = _project(data.camera, data.distorted, chart, zz, pts)
        return m, m

    J, model = jax.jacfwd(f, has_aux=True)(z)                            # (n, 2, 6)
    v = obs - model
    s = jnp.sum(v * v, -1)
    _, drho = _robust.rho(data.robust, s, data.robust_scale)
    wi = w * drho / data.sigma ** 2
    # no sqrt(w): its derivative at a weight of 0 (a target not seen) is infinite
    H = jnp.einsum("nki,n,nkj->ij", J, wi, J)
    g = jnp.einsum("nki,n,nk->i", J, wi, v)
    return H, g, jnp.sum(wi * s), 2.0 * jnp.sum(w)


def _frame_gradient(data: _Data, chart: Chart, z, pts, obs, w):
    """``g = -d cost / d z`` of one frame (reverse mode: one pass)."""
    return -jax.grad(_frame_cost, argnums=2)(data, chart, z, pts, obs, w)


def _vmap_frames(fn, data: _Data):
    pts_axis = None if data.shared_points else 0
    return jax.vmap(fn, in_axes=(0, pts_axis, 0, 0))


def _shardings(mesh: Mesh):
    """``(frames, replicated)`` shardings of the mesh's ``"frames"`` axis."""
    return NamedSharding(mesh, PartitionSpec("frames")), NamedSharding(mesh, PartitionSpec())


def _replicated(tree, mesh: Mesh | None):
    """Gather per-frame results onto every device of ``mesh`` (for the sequential scans and the
    sums over frames, which then run in the same order as on one device)."""
    if mesh is None:
        return tree
    _, rep = _shardings(mesh)
    return jax.tree_util.tree_map(lambda a: jax.lax.with_sharding_constraint(a, rep), tree)


def _per_frame(fn, data: _Data, mesh: Mesh | None, z, w, replicate: bool = True):
    """``fn(z_k, points_k, observed_k, w_k)`` vmapped over the frames.  With a ``mesh`` the
    frames are sharded over its devices (each device computes its own frames, no
    communication) and the outputs gathered afterwards (unless ``replicate`` is False)."""
    pts, obs = data.points, data.observed
    if mesh is not None:
        frames, _ = _shardings(mesh)
        c = jax.lax.with_sharding_constraint
        z, obs, w = c(z, frames), c(obs, frames), c(w, frames)
        if not data.shared_points:
            pts = c(pts, frames)
    out = _vmap_frames(fn, data)(z, pts, obs, w)
    return _replicated(out, mesh) if replicate else out


def _measurements(data: _Data, chart: Chart, z, mesh: Mesh | None = None,
                  replicate: bool = True):
    """``H, g, |v|^2 / sigma^2, m`` of every frame at ``z (F, 6)``."""
    return _per_frame(lambda zz, p, o, w: _frame_linear(data, chart, zz, p, o, w), data, mesh,
                      z, data.weights, replicate)


def _whiten(H, eta, used):
    """``L`` (``H = L L^T``, unrolled Cholesky) and ``nu = L^-1 eta`` per frame; unused frames
    get zeros."""
    def one(Hk, ek, uk):
        n = Hk.shape[0]
        eye = jnp.eye(n, dtype=Hk.dtype)
        # an unused (padded, invalid) frame factors the identity: no zero pivots, whose
        # derivatives would put inf * 0 = NaN into the backward pass
        Hk = jnp.where(uk, Hk, eye)
        Lk, ok = _la.cholesky(Hk + 1e-12 * jnp.trace(Hk) / n * eye)
        return Lk, _la.solve_lower(Lk, jnp.where(uk, ek, 0.0)), ok

    L, nu, ok = jax.vmap(one)(H, eta, used)
    u = used & ok
    return L * u[:, None, None], nu * u[:, None], u


@eqx.filter_jit
def _linearise_initial(data: _Data, chart: Chart, z, mesh: Mesh | None = None):
    """The whitened measurements at ``z`` and what learning needs: ``L, nu, used``, the
    log-evidence constant (total and per frame), ``Rbar`` (mean measurement covariance of the
    used frames), ``y`` (per-frame pose pseudo-measurements) and the number of used frames.
    Every step is per frame (sharded over ``mesh``) until the sums at the end."""
    H, g, r2, m = _measurements(data, chart, z, mesh, replicate=False)
    eta = jnp.einsum("fij,fj->fi", H, z) + g
    L, nu, used = _whiten(H, eta, data.used)
    # |rho|^2 / sigma^2 with rho = v + J z: the residual of the linear model at zero
    rho2 = r2 + 2.0 * jnp.einsum("fi,fi->f", g, z) + jnp.einsum("fi,fij,fj->f", z, H, z)
    nu2 = jnp.sum(nu * nu, -1)
    const_f = jnp.where(used, 3.0 * jnp.log(2 * jnp.pi) - 0.5 * m * jnp.log(
        2 * jnp.pi * data.sigma ** 2) - 0.5 * (rho2 - nu2), 0.0)
    u = used.astype(H.dtype)
    Hinv = jax.vmap(lambda h: _la.spd_inverse(h)[0])(H + (1.0 - u)[:, None, None] * jnp.eye(6))
    Hinv = Hinv * u[:, None, None]
    y = z + jnp.einsum("fij,fj->fi", Hinv, g)
    L, nu, used, const_f, Hinv, y = _replicated((L, nu, used, const_f, Hinv, y), mesh)
    n_used = jnp.sum(used.astype(H.dtype))
    Rbar = jnp.sum(Hinv, 0) / jnp.maximum(n_used, 1.0)
    return L, nu, used, jnp.sum(const_f), const_f, Rbar, y, n_used


# ------------------------------------------------------------------------------- the MAP solve
class _Start(eqx.Module):
    """The prior of a window's first state (smoothing in windows): the filter's prediction
    ``N(m0, P0)`` given the frames before the window; ``P0inv`` its inverse."""

    m0: Float[Array, " D"]
    P0: Float[Array, "D D"]
    P0inv: Float[Array, "D D"]


def _model(prior: Prior, dt, start: _Start | None = None) -> kal.Model:
    A, Q, P0, C = prior.state_space(dt)
    if start is None:
        return kal.Model(A=A, Q=Q, P0=P0, C=C)
    return kal.Model(A=A, Q=Q, P0=start.P0, C=C, m0=start.m0)


def _prior_inverses(prior: Prior, dt):
    """``Q^-1`` (``(D, D)``, or ``(F, D, D)`` for per-step intervals ``dt (F,)``) and
    ``P0^-1``, inverted per DOF block."""
    _, Q, P0 = prior.per_dof(dt)
    m = prior.order
    inv = jax.vmap(lambda M: _la.spd_inverse(M)[0])
    eye = jnp.eye(6, dtype=Q.dtype)

    def blockdiag(B):
        return jnp.einsum("ij,...iab->...iajb", eye, B).reshape(B.shape[:-3] + (6 * m, 6 * m))

    Qinv = inv(Q.reshape(-1, m, m)).reshape(Q.shape)
    return blockdiag(Qinv), blockdiag(inv(P0))


def _objective(s, prior: Prior, dt, data: _Data, chart: Chart, start: _Start | None = None,
               mesh: Mesh | None = None):
    """The MAP objective of the state trajectory ``s (F, D)`` (the first state's prior from
    ``start`` when given)."""
    model = _model(prior, dt, start)
    z = s @ model.C.T
    w = data.weights * data.used[:, None].astype(s.dtype)
    meas = _per_frame(lambda zz, p, o, ww: _frame_cost(data, chart, zz, p, o, ww), data, mesh,
                      z, w)
    return _prior_cost(s, prior, dt, start) + jnp.sum(meas)


def _hessian_blocks(matvec, F: int, D: int, dtype):
    """Blocks of a symmetric block-tridiagonal operator from ``3 D`` products (each probe
    excites every third frame, so the neighbours of a frame never overlap)."""
    k = jnp.arange(F)
    probes = jnp.zeros((3, D, F, D), dtype)
    probes = probes.at[k % 3, :, k, :].set(jnp.broadcast_to(jnp.eye(D, dtype=dtype), (F, D, D)))
    out = jax.vmap(matvec)(probes.reshape(3 * D, F, D)).reshape(3, D, F, D)
    diag = jnp.swapaxes(out[k % 3, :, k, :], -1, -2)
    sub = jnp.swapaxes(out[(k[:-1]) % 3, :, k[:-1] + 1, :], -1, -2)
    return bt.BlockTridiagonal(diag=0.5 * (diag + jnp.swapaxes(diag, -1, -2)), sub=sub)


def _objective_hessian(s, prior: Prior, dt, data: _Data, chart: Chart,
                       start: _Start | None = None, mesh: Mesh | None = None):
    """The exact Hessian of :func:`_objective` at ``s``, block tridiagonal: the prior's part
    (quadratic: its blocks from ``3 D`` products of the prior's cost alone, O(F D^2) each) plus
    the measurements' part, block diagonal (each frame's ``6 x 6`` Hessian in its pose
    coordinates, mapped to the state by ``C``)."""
    F, D = s.shape
    model = _model(prior, dt, start)

    prior_gradient = jax.grad(lambda ss: _prior_cost(ss, prior, dt, start))
    zeros = jnp.zeros_like(s)
    T = _hessian_blocks(lambda v: jax.jvp(prior_gradient, (zeros,), (v,))[1], F, D, s.dtype)
    w = data.weights * data.used[:, None].astype(s.dtype)
    Hz = _per_frame(lambda zz, p, o, ww: jax.hessian(_frame_cost, argnums=2)(
        data, chart, zz, p, o, ww), data, mesh, s @ model.C.T, w)
    Hm = jnp.einsum("di,fde,ej->fij", model.C, Hz, model.C)
    Hm = 0.5 * (Hm + jnp.swapaxes(Hm, -1, -2))
    return bt.BlockTridiagonal(diag=T.diag + Hm, sub=T.sub)


def _prior_cost(s, prior: Prior, dt, start: _Start | None = None):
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


@eqx.filter_custom_jvp
def _map_states(s1, prior, data, chart, gains, start, *, dt, opts, mesh):
    """The MAP states (:func:`_refine` from ``s1``) and ``[steps, converged]``.  Its
    derivative is the implicit function theorem at the optimum: ``ds = -H^-1 d(grad)``, with
    ``H`` the exact Hessian (:func:`_objective_hessian`, assembled per block) and
    ``d(grad)`` the objective gradient's tangent at the optimum, the states held."""
    s, it, done = _refine(prior, dt, data, chart, gains, s1, opts, start, mesh)
    return s, jnp.stack([it, done]).astype(s.dtype)


@_map_states.def_jvp
def _map_states_jvp(primals, tangents, *, dt, opts, mesh):
    s1, prior, data, chart, gains, start = primals
    s, aux = _map_states(*primals, dt=dt, opts=opts, mesh=mesh)
    theta = (prior, data, chart, start)
    t_theta = tangents[1:4] + tangents[5:]
    diff, nondiff = eqx.partition(theta, eqx.is_inexact_array)
    t_diff = jax.tree_util.tree_map(
        lambda p, t: t if p is None or t is not None else jnp.zeros_like(p), diff, t_theta,
        is_leaf=lambda a: a is None)
    if not jax.tree_util.tree_leaves(t_theta):
        return (s, aux), (jnp.zeros_like(s), jnp.zeros_like(aux))

    def grad_at_s(dd):
        p, d, c, st = eqx.combine(dd, nondiff)
        return jax.grad(lambda ss: _objective(ss, p, dt, d, c, st, mesh))(s)

    _, dg = jax.jvp(grad_at_s, (diff,), (t_diff,))
    T = _objective_hessian(s, prior, dt, data, chart, start, mesh)
    ds = jax.lax.custom_linear_solve(lambda v: bt.matvec(T, v), -dg,
                                     lambda _, b: bt.solve(T, b, levels=0).x, symmetric=True)
    return (s, aux), (ds, jnp.zeros_like(aux))


def _refine(prior: Prior, dt, data: _Data, chart: Chart, gains: kal.Gains, s1, opts,
            start: _Start | None = None, mesh: Mesh | None = None):
    """Quasi-Newton steps from ``s1`` with the exact gradient and the frozen Gauss-Newton
    Hessian of the first step; returns ``(s, steps, converged)``."""
    model = _model(prior, dt, start)
    C = model.C
    Hs = gains.Hs
    used = jnp.any(Hs != 0, axis=(1, 2))

    def b_at(s):
        g = _per_frame(lambda zz, p, o, ww: _frame_gradient(data, chart, zz, p, o, ww), data,
                       mesh, s @ C.T, data.weights * used[:, None])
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


@eqx.filter_jit
def _solve_core(prior: Prior, dt, data: _Data, chart: Chart, lin: Linearisation, opts,
                start: _Start | None = None, mesh: Mesh | None = None, keep=None,
                s_known=None):
    """The MAP solve.  ``start``: the first state's prior (windows); ``mesh``: shard the
    per-frame parts over its ``"frames"`` axis (the scans run replicated); ``keep``: the
    frames of this window that are kept (windows; then the filter's prediction for the next
    window's first frame and the evidence of the kept frames are returned too);
    ``s_known``: ``(F, D)`` the MAP states already found (an eager answer being
    differentiated), where the refinement starts instead of the Kalman smoother's mean
    (padded frames beyond them start there still)."""
    model = _model(prior, dt, start)
    first = kal.smooth(model, lin.L, lin.nu, lin.used, covariance=True)
    gains = jax.lax.stop_gradient(first.gains)
    s1 = jax.lax.stop_gradient(first.mean)
    if s_known is not None:
        n_known = s_known.shape[0]
        s1 = s1.at[:n_known].set(jax.lax.stop_gradient(s_known))
    aux = {}

    s, aux_f = _map_states(s1, prior, data, chart, gains, start, dt=dt, opts=opts, mesh=mesh)
    aux_f = jax.lax.stop_gradient(aux_f)
    aux.update(iterations=aux_f[0].astype(jnp.int32), converged=aux_f[1] > 0.5)
    z = s @ model.C.T
    R, t = jax.vmap(chart.to_pose)(z)
    Jc = jax.vmap(chart.camera_jacobian)(z)
    pose_cov = jnp.einsum("fij,fjk,flk->fil", Jc, first.pose_cov, Jc)
    # RMS reprojection error at the smoothed poses (all visible targets)
    proj = _per_frame(lambda zz, p, o, w: _project(data.camera, data.distorted, chart, zz, p),
                      data, mesh, z, data.weights)
    vis = data.weights > 0
    e2 = jnp.where(vis, jnp.sum((data.observed - proj) ** 2, -1), 0.0)
    rms = jnp.sqrt(jnp.sum(e2, -1) / jnp.maximum(jnp.sum(vis, -1), 1))
    rms = jnp.where(jnp.sum(vis, -1) > 0, rms, jnp.nan)
    finite = jnp.all(jnp.isfinite(z), -1) & jnp.all(jnp.isfinite(first.pose_cov), (-1, -2))
    status = jnp.where(finite & first.ok, Status.OK, Status.DEGENERATE_GEOMETRY)
    logev = first.loglik + lin.constant
    if keep is not None:
        # the next window's prior: the filter's prediction of frame `keep` from the kept
        # frames, their measurements linearised at the MAP trajectory (gradient exact there)
        H, g, _, _ = _measurements(data, chart, jax.lax.stop_gradient(z), mesh,
                                   replicate=False)
        eta = jnp.einsum("fij,fj->fi", H, jax.lax.stop_gradient(z)) + g
        Lz, nuz, usedz = _replicated(_whiten(H, eta, data.used), mesh)
        aux["m_next"], aux["P_next"] = kal.predict(model, Lz, nuz, usedz, keep)
        kept = jnp.arange(z.shape[0]) < keep
        aux["kept_loglik"] = jnp.sum(jnp.where(kept, first.frame_loglik, 0.0))
    return dict(R=R, t=t, z=z, s=s, cov=first.pose_cov, pose_cov=pose_cov,
                state_var=first.state_var, rms=rms, status=status.astype(jnp.int32),
                log_evidence=logev, **aux)


@eqx.filter_jit
def _log_evidence(prior: Prior, lin: Linearisation):
    return kal.loglik(_model(prior, lin.interval), lin.L, lin.nu, lin.used) + lin.constant


# ---------------------------------------------------------------------------- public entry
def _frames_bucket(F: int, n_dev: int = 1) -> int:
    """Padded frame count: a power of two from 64 up to 1024, then multiples of 1024 (calls of
    similar length share one compiled solver), rounded up to a multiple of the number of
    devices the frames are sharded over."""
    if F <= 1024:
        size = max(64, 1 << max(F - 1, 0).bit_length())
    else:
        size = -(-F // 1024) * 1024
    return -(-size // n_dev) * n_dev


def _placement(devices):
    """``(mesh, put)`` for ``devices`` (default: all local devices): ``mesh`` is None for one
    device; ``put(a)`` places a per-frame array, sharded over the mesh's ``"frames"`` axis
    or committed to the one device."""
    try:
        devices = jax.local_devices() if devices is None else list(devices)
    except TypeError:
        raise ValueError(f"argument 'devices': expected a list of JAX devices, got "
                         f"{devices!r}") from None
    if not devices:
        raise ValueError("argument 'devices': no device given")
    if len(devices) == 1:
        d = devices[0]
        if d == jax.local_devices()[0]:  # the default device: uncommitted, like resect's
            return None, jnp.asarray
        return None, (lambda a: jax.device_put(a, d))
    mesh = Mesh(np.array(devices), ("frames",))
    frames, _ = _shardings(mesh)
    return mesh, (lambda a: jax.device_put(a, frames))


def smooth(camera: Camera, object_points, image_points, visible=None, *,
           fps: float = DEFAULT_FPS,
           times=None, prior: Prior | str | None = None, init=None, learn: bool | str = True,
           robust: str | None = None, sigma_px: float | None = None, pivot=None,
           options: SmoothOptions | None = None, devices=None, chunk_frames: int | None = None,
           overlap: int | None = None, progress=None) -> Smoothed:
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
        devices: the JAX devices to shard the frames over (default: all local devices; also
            passed to :func:`jaxresect.resect`).  The per-frame parts (linearisation,
            reprojection costs and gradients) run sharded over a mesh on the ``"frames"``
            axis; the time recursions (Kalman filter and smoother) run replicated.  The
            result is the same (to rounding) whatever the number of devices.
        chunk_frames: smooth a long video in windows of ``chunk_frames + overlap`` frames
            (see :func:`smooth` notes below), with working memory that does not grow with the
            video's length; ``None`` (default) or ``>= F``: one window.
        overlap: look-ahead frames of each window (default 256, ~8.5 s at 30 fps).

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
    from ._config import require_x64

    require_x64("jaxresect.smooth")
    tick = (lambda done: progress(done, 4)) if progress is not None else (lambda done: None)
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
    prior = _prior_of(prior)
    if not isinstance(prior, Prior):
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
    from ._eager_derivative import is_traced
    from ._smooth_gradients import smooth_traced

    if is_traced(camera, object_points, image_points, sigma_px, prior, pivot, visible, init):
        return smooth_traced(camera, object_points, image_points, visible, dict(
            fps=fps, times=times, prior=prior, init=init, learn=learn, robust=robust,
            sigma_px=sigma_px, pivot=pivot, options=opts, devices=devices,
            chunk_frames=chunk_frames, overlap=overlap, progress=progress))
    mesh, put = _placement(devices)
    n_dev = 1 if mesh is None else mesh.devices.size
    X = np.asarray(object_points, dtype=float)
    x = np.asarray(image_points, dtype=float)
    if x.ndim != 3 or x.shape[-1] != 2:
        raise ValueError(f"argument 'image_points': expected shape (F, n, 2), got {x.shape}")
    F, n = x.shape[:2]
    if X.ndim not in (2, 3) or X.shape[-1] != 3 or X.shape[-2] != n or (
            X.ndim == 3 and X.shape[0] != F):
        raise ValueError(f"argument 'object_points': expected shape ({n}, 3) or ({F}, {n}, 3), "
                         f"got {X.shape}")
    if F < 2:
        raise ValueError(f"argument 'image_points': smoothing needs at least 2 frames, got {F}")
    fps, steps = _frame_steps(times, F, fps)
    windowed = chunk_frames is not None and chunk_frames < F
    if windowed and learn == "evidence":
        raise ValueError("argument 'learn': 'evidence' needs the whole record in one window; "
                         "with chunk_frames use True ('whittle') or False")
    vis = np.all(np.isfinite(x), -1)
    if visible is not None:
        v = np.asarray(visible)
        if v.dtype != bool or v.shape not in ((F, n), (n,)):
            raise ValueError(f"argument 'visible': expected a boolean array of shape {(F, n)}")
        vis = vis & np.broadcast_to(v, (F, n))

    # (1) per-frame resections
    if isinstance(init, Resection):
        if init.R.shape[0] != F:
            raise ValueError(f"argument 'init': the Resection has {init.R.shape[0]} frames, the "
                             f"observations {F}")
        raw = init
    else:
        raw = resect(camera, X, x, visible, robust=robust, init=init, devices=devices)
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

    # (2) chart (on the host's default device: the same whatever `devices`) and padded data
    R_raw, t_raw = np.asarray(raw.R), np.asarray(raw.t)
    chart = _chart_of(R_raw, t_raw, valid, pivot)
    dt = 1.0 / fps
    distorted = camera.has_distortion
    shared = X.ndim == 2
    X_shared = jnp.asarray(X) if shared else None

    def window(a, e, size):
        """Frames ``a .. e-1`` padded to ``size``: the data and the initial coordinates."""
        pad = size - (e - a)

        def padded(arr, fill=0.0):
            arr = np.asarray(arr)
            if pad == 0:
                return arr
            return np.concatenate([arr, np.full((pad,) + arr.shape[1:], fill, arr.dtype)], 0)

        ww = w[a:e]
        obs = np.where(ww[..., None], x[a:e], 0.0)
        vk = padded(valid[a:e], False)
        Rw = np.where(vk[:, None, None], padded(R_raw[a:e]), np.eye(3))
        tw = np.where(vk[:, None], padded(t_raw[a:e]), 0.0)
        z0 = np.where(vk[:, None], np.asarray(_from_pose(chart, Rw, tw)), 0.0)
        data = _Data(points=X_shared if shared else put(padded(X[a:e])),
                     observed=put(padded(obs)), weights=put(padded(ww.astype(float))),
                     used=put(vk), camera=camera, sigma=jnp.asarray(sigma),
                     distorted=distorted, robust=robust,
                     robust_scale=float(opts.robust_scale), shared_points=shared)
        return data, put(z0)

    def window_steps(a, e, size):
        """The intervals of frames ``a .. e-1`` padded to ``size`` (at ``dt``), or None."""
        if steps is None:
            return None
        return jnp.asarray(np.concatenate([steps[a:e], np.full(size - (e - a), dt)]))

    if windowed:
        return _smooth_windows(window, window_steps, F, chunk_frames, overlap, n_dev, mesh,
                               prior, learn, dt, chart, raw, valid, w, sigma, opts, fps, tick)

    Fb = _frames_bucket(F, n_dev)
    data, z0 = window(0, F, Fb)
    L, nu, used, const, _, Rbar, y, _ = _linearise_initial(data, chart, z0, mesh)
    lin = Linearisation(L=L, nu=nu, used=used, constant=const, dt=dt,
                        steps=window_steps(0, F, Fb))
    tick(2)

    # (3) the prior's parameters
    info = None
    if learn:
        prior, info = lrn.learn(prior, np.asarray(y)[:F], valid, np.asarray(Rbar), dt,
                                method=learn, L=L, nu=nu, used=used, steps=lin.steps,
                                rtol=opts.learn_tol, atol=opts.learn_tol,
                                max_steps=opts.learn_max_steps)

    tick(3)

    # (4) the MAP solve
    out = _solve_core(prior, lin.interval, data, chart, lin, opts, None, mesh)
    jax.block_until_ready(out["R"])
    tick(4)
    sl = slice(0, F)
    state_var = out["state_var"][sl]
    return Smoothed(
        R=out["R"][sl], t=out["t"][sl], status=out["status"][sl], bridged=jnp.asarray(~valid),
        covariance=out["cov"][sl], pose_covariance=out["pose_cov"][sl],
        coordinates=out["z"][sl], state=out["s"][sl],
        state_sigmas=jnp.sqrt(jnp.clip(state_var, 0.0)), rms_px=out["rms"][sl],
        n_points=jnp.asarray(w.sum(1).astype(np.int32)), prior=prior, raw=raw, chart=chart,
        sigma_px=jnp.asarray(sigma), log_evidence_value=out["log_evidence"],
        iterations=out["iterations"], converged=out["converged"], linearisation=lin,
        data=data, learning=info, fps=fps, options=opts)


_WINDOW_KEYS = {"R": "R", "t": "t", "status": "status", "cov": "covariance",
                "pose_cov": "pose_covariance", "z": "coordinates", "s": "state",
                "state_var": "state_sigmas", "rms": "rms_px"}


def _smooth_windows(window, window_steps, F, chunk, overlap, n_dev, mesh, prior, learn, dt,
                    chart, raw, valid, w, sigma, opts, fps, tick) -> Smoothed:
    """:func:`smooth` in windows of ``chunk + overlap`` frames with the filter's state carried
    from one window to the next (see :func:`smooth`)."""
    size = chunk + overlap
    Wb = _frames_bucket(size, n_dev)

    # (2) + (3): the prior learned once, on the whole record's pose series
    info = None
    if learn:
        y_all = np.zeros((F, 6))
        R_sum, n_sum = np.zeros((6, 6)), 0.0
        for a in range(0, F, size):
            e = min(a + size, F)
            data, z0 = window(a, e, Wb)
            *_, Rbar, y, n_used = _linearise_initial(data, chart, z0, mesh)
            y_all[a:e] = np.asarray(y)[:e - a]
            R_sum += np.asarray(Rbar) * float(n_used)
            n_sum += float(n_used)
            del data, z0, Rbar, y
        tick(2)
        prior, info = lrn.learn(prior, y_all, valid, R_sum / max(n_sum, 1.0), dt,
                                method=learn, steps=window_steps(0, F, F),
                                rtol=opts.learn_tol, atol=opts.learn_tol,
                                max_steps=opts.learn_max_steps)
        del y_all
    else:
        tick(2)
    tick(3)

    # (4) the MAP solve, window by window
    A, Q, P0, C = (np.asarray(a) for a in prior.state_space(dt))
    D = A.shape[0]
    m, P = np.zeros(D), P0
    out = None
    logev, iterations, converged = 0.0, 0, True
    for a in range(0, F, chunk):
        b, e = min(a + chunk, F), min(a + size, F)
        data, z0 = window(a, e, Wb)
        L, nu, used, const, const_f, *_ = _linearise_initial(data, chart, z0, mesh)
        lin = Linearisation(L=L, nu=nu, used=used, constant=const, dt=dt,
                            steps=window_steps(a, e, Wb))
        P = 0.5 * (P + P.T)
        Pinv = np.linalg.inv(P)
        start = _Start(m0=jnp.asarray(m), P0=jnp.asarray(P),
                       P0inv=jnp.asarray(0.5 * (Pinv + Pinv.T)))
        part = _solve_core(prior, lin.interval, data, chart, lin, opts, start, mesh,
                           jnp.asarray(b - a, jnp.int32))
        k = b - a
        if out is None:
            out = {name: np.empty((F,) + np.shape(part[key])[1:], np.asarray(part[key]).dtype)
                   for key, name in _WINDOW_KEYS.items()}
        for key, name in _WINDOW_KEYS.items():
            out[name][a:b] = np.asarray(part[key])[:k]
        logev += float(part["kept_loglik"]) + float(np.sum(np.asarray(const_f)[:k]))
        iterations = max(iterations, int(part["iterations"]))
        converged = converged and bool(part["converged"])
        m, P = np.asarray(part["m_next"]), np.asarray(part["P_next"])
        del part, data, z0, lin, L, nu, used
    out["state_sigmas"] = np.sqrt(np.clip(out["state_sigmas"], 0.0, None))
    arrays = {name: jnp.asarray(out.pop(name)) for name in list(out)}
    tick(4)
    return Smoothed(
        bridged=jnp.asarray(~valid), n_points=jnp.asarray(w.sum(1).astype(np.int32)),
        prior=prior, raw=raw, chart=chart, sigma_px=jnp.asarray(sigma),
        log_evidence_value=jnp.asarray(logev), iterations=jnp.asarray(iterations),
        converged=jnp.asarray(converged), linearisation=None, data=None, learning=info,
        fps=fps, options=opts, **arrays)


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


@jax.jit
def _chart_of(R, t, valid, pivot):
    return mean_chart(R, t, valid, pivot)


@jax.jit
def _from_pose(chart: Chart, R, t):
    return jax.vmap(chart.from_pose)(R, t)



AUTO_CHUNK_FRAMES = 32768
"""Window length :func:`smooth_resection` (the pipeline and the CLI) uses for videos of more
than twice as many frames (about 18 minutes at 30 fps): bounded working memory per window."""


def _prior_of(prior):
    """A prior, a name of :data:`~jaxresect.priors.PRIOR_NAMES`, or ``None``/``"auto"`` (the
    default prior) as a :class:`~jaxresect.priors.Prior` (anything else is returned as is,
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
                     fps: float, prior: Prior | str | None = "auto", times=None, robust=None,
                     sigma_px=None, devices=None, chunk_frames=None, overlap=None,
                     progress=None) -> Smoothed:
    """The smoothing pass of the pipeline and the CLI: :func:`smooth` started from an existing
    per-frame ``resection``; ``prior`` is a :class:`~jaxresect.priors.Prior`, a name of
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
