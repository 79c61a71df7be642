"""The smoothing pass: the whole trajectory's MAP estimate under a learned motion prior.

>>> sm = jr.smooth(cam, object_points, image_points, fps=29.97)   # prior learned from the data
>>> rvecs, tvecs = sm.to_opencv()          # smoothed object -> camera poses, (F, 3) each
>>> sm.covariance, sm.sigmas               # posterior of the pose coordinates, per frame
>>> sm.prior                               # the fitted prior (physical units)
>>> sm.motion().values                     # surge, sway, heave (m), roll, pitch, yaw (deg)

**Model.**  The state of frame ``k`` holds the structure's pose coordinates ``z_k`` (pivot
displacement and rotation vector in the chart centre's structure axes, :mod:`jaxresect._chart`)
and, depending on the prior, their derivatives or oscillator states (:mod:`jaxresect.priors`):
six independent linear SDEs sampled exactly at ``dt = 1 / fps``.  The measurements are the
reprojection residuals of every visible target of every frame with a valid per-frame pose,
through the same camera model as :func:`jaxresect.resect` (OpenCV distortion), with the pixel
noise ``sigma_px`` (default: the pooled ``sigma0`` of the per-frame resections) and an optional
robust loss.  The estimate minimises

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

**Derivatives.**  The MAP trajectory is differentiable with respect to the prior's
parameters (and the observations) by implicit differentiation through the optimum
(``jax.lax.custom_root``; the tangent system — the exact Hessian of the objective, block
tridiagonal — is solved by :mod:`jaxresect._blocktri`).  The evidence
(:meth:`Smoothed.log_evidence`) is differentiable through the Kalman filter.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from . import _blocktri as bt
from . import _config  # noqa: F401
from . import _kalman as kal
from . import _learning as lrn
from . import _linalg as _la
from ._chart import Chart, mean_chart
from ._validate import concrete
from .camera import Camera, distort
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
        dt: frame interval (s).
    """

    L: Float[Array, "F 6 6"]
    nu: Float[Array, "F 6"]
    used: Bool[Array, " F"]
    constant: Float[Array, ""]
    dt: float = eqx.field(static=True)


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
        linearisation: the :class:`Linearisation` (for :meth:`log_evidence`).
        data: the padded observations (for :meth:`resolve`).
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
    linearisation: Linearisation
    data: _Data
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
        """The structure's 6DOF relative to ``reference`` (default: first valid frame; or a
        frame index; or a pose ``(rvec, tvec)``) about ``origin`` (structure coordinates),
        with standard deviations from the posterior (the reference pose counts as exact)."""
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

    def resolve(self, prior: Prior | None = None) -> Float[Array, "F 6"]:
        """The MAP pose coordinates (``(F, 6)``, as :attr:`coordinates`) of the same
        observations under ``prior`` (default: the fitted one), without re-learning.

        Differentiable with respect to the prior's parameters by implicit differentiation
        through the optimum: ``jax.jacobian(lambda p: sm.resolve(p)[:, 2])(sm.prior)`` is
        the sensitivity of the heave coordinate to every prior parameter.
        """
        prior = self.prior if prior is None else prior
        if not isinstance(prior, Prior) or not prior.is_complete:
            raise ValueError("argument 'prior': expected a jaxresect prior with every "
                             "parameter given")
        out = _solve_core(prior, self.linearisation.dt, self.data, self.chart,
                          self.linearisation, self.options)
        return out["z"][:self.R.shape[0]]

    def log_evidence(self, prior: Prior | None = None) -> Float[Array, ""]:
        """Log marginal likelihood of the observations (pixels) under ``prior`` (default: the
        fitted one), the measurements linearised at the per-frame poses.  Differentiable
        with respect to the prior's parameters (``jax.grad(sm.log_evidence)(sm.prior)``)."""
        prior = self.prior if prior is None else prior
        if not isinstance(prior, Prior):
            raise ValueError(f"argument 'prior': expected a jaxresect prior, got "
                             f"{type(prior).__name__}")
        if not prior.is_complete:
            raise ValueError("argument 'prior': every parameter needs a value")
        return _log_evidence(prior, self.linearisation)

    def columns(self, motion: Motion | None = None, *, reference=None, origin=None,
                raw: bool = True) -> dict[str, np.ndarray]:
        """Per-frame table columns as NumPy (without ``frame``/``time``): CONVENTIONS.md's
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


def _rho(kind, s, c):
    """Robust loss of a squared residual norm ``s`` (px^2) and its derivative."""
    if kind is None:
        return s, jnp.ones_like(s)
    c2 = c * c
    if kind == "huber":
        root = jnp.sqrt(jnp.where(s > c2, s, c2))
        return jnp.where(s <= c2, s, 2.0 * c * root - c2), jnp.where(s <= c2, 1.0, c / root)
    return c2 * jnp.log1p(s / c2), 1.0 / (1.0 + s / c2)  # cauchy


def _frame_cost(data: _Data, chart: Chart, z, pts, obs, w):
    """``sum_i w_i rho(|v_i|^2) / (2 sigma^2)`` of one frame."""
    v = obs - _project(data.camera, data.distorted, chart, z, pts)
    s = jnp.sum(v * v, -1)
    rho, _ = _rho(data.robust, s, data.robust_scale)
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
    _, drho = _rho(data.robust, s, data.robust_scale)
    wi = w * drho / data.sigma ** 2
    Jw = (J * jnp.sqrt(wi)[:, None, None]).reshape(-1, 6)
    H = Jw.T @ Jw
    g = Jw.T @ (v * jnp.sqrt(wi)[:, None]).reshape(-1)
    return H, g, jnp.sum(wi * s), 2.0 * jnp.sum(w)


def _frame_gradient(data: _Data, chart: Chart, z, pts, obs, w):
    """``g = -d cost / d z`` of one frame (reverse mode: one pass)."""
    return -jax.grad(_frame_cost, argnums=2)(data, chart, z, pts, obs, w)


def _vmap_frames(fn, data: _Data):
    pts_axis = None if data.shared_points else 0
    return jax.vmap(fn, in_axes=(0, pts_axis, 0, 0))


def _measurements(data: _Data, chart: Chart, z):
    """``H, g, |v|^2 / sigma^2, m`` of every frame at ``z (F, 6)``."""
    return _vmap_frames(lambda zz, p, o, w: _frame_linear(data, chart, zz, p, o, w), data)(
        z, data.points, data.observed, data.weights)


def _whiten(H, eta, used):
    """``L`` (``H = L L^T``, unrolled Cholesky) and ``nu = L^-1 eta`` per frame; unused frames
    get zeros."""
    def one(Hk, ek):
        n = Hk.shape[0]
        Lk, ok = _la.cholesky(Hk + 1e-12 * jnp.trace(Hk) / n * jnp.eye(n, dtype=Hk.dtype))
        z = [None] * n
        for i in range(n):
            s = ek[i]
            for j in range(i):
                s = s - Lk[i, j] * z[j]
            z[i] = s / Lk[i, i]
        return Lk, jnp.stack(z), ok

    L, nu, ok = jax.vmap(one)(H, eta)
    u = used & ok
    return L * u[:, None, None], nu * u[:, None], u


@eqx.filter_jit
def _linearise_initial(data: _Data, chart: Chart, z):
    H, g, r2, m = _measurements(data, chart, z)
    eta = jnp.einsum("fij,fj->fi", H, z) + g
    L, nu, used = _whiten(H, eta, data.used)
    # |rho|^2 / sigma^2 with rho = v + J z: the residual of the linear model at zero
    rho2 = r2 + 2.0 * jnp.einsum("fi,fi->f", g, z) + jnp.einsum("fi,fij,fj->f", z, H, z)
    nu2 = jnp.sum(nu * nu, -1)
    const = jnp.sum(jnp.where(used, 3.0 * jnp.log(2 * jnp.pi) - 0.5 * m * jnp.log(
        2 * jnp.pi * data.sigma ** 2) - 0.5 * (rho2 - nu2), 0.0))
    u = used.astype(H.dtype)
    Hinv = jax.vmap(lambda h: _la.spd_inverse(h)[0])(H + (1.0 - u)[:, None, None] * jnp.eye(6))
    Rbar = jnp.einsum("f,fij->ij", u, Hinv) / jnp.maximum(jnp.sum(u), 1.0)
    y = z + jnp.einsum("fij,fj->fi", Hinv, g) * u[:, None]
    return L, nu, used, const, Rbar, y


# ------------------------------------------------------------------------------- the MAP solve
def _model(prior: Prior, dt) -> kal.Model:
    A, Q, P0, C = prior.state_space(dt)
    return kal.Model(A=A, Q=Q, P0=P0, C=C)


def _prior_inverses(prior: Prior, dt):
    A, Q = prior.discretise(dt)
    P0 = prior.initial_covariance(dt)
    m = prior.order
    inv = jax.vmap(lambda M: _la.spd_inverse(M)[0])
    eye = jnp.eye(6, dtype=A.dtype)

    def blockdiag(B):
        return jnp.einsum("ij,iab->iajb", eye, B).reshape(6 * m, 6 * m)

    return blockdiag(inv(Q)), blockdiag(inv(P0))


def _objective(s, prior: Prior, dt, data: _Data, chart: Chart):
    """The MAP objective of the state trajectory ``s (F, D)``."""
    model = _model(prior, dt)
    Qinv, P0inv = _prior_inverses(prior, dt)
    e = s[1:] - s[:-1] @ model.A.T
    prior_cost = 0.5 * (s[0] @ P0inv @ s[0] + jnp.sum((e @ Qinv) * e))
    z = s @ model.C.T
    w = data.weights * data.used[:, None].astype(s.dtype)
    meas = _vmap_frames(lambda zz, p, o, ww: _frame_cost(data, chart, zz, p, o, ww), data)(
        z, data.points, data.observed, w)
    return prior_cost + jnp.sum(meas)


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


def _tangent_solve(g, y):
    F, D = y.shape

    def solve(matvec, b):
        return bt.solve(_hessian_blocks(matvec, F, D, b.dtype), b, levels=0).x

    return jax.lax.custom_linear_solve(g, y, solve, symmetric=True)


def _refine(prior: Prior, dt, data: _Data, chart: Chart, gains: kal.Gains, s1, opts):
    """Quasi-Newton steps from ``s1`` with the exact gradient and the frozen Gauss-Newton
    Hessian of the first step; returns ``(s, steps, converged)``."""
    model = _model(prior, dt)
    C = model.C
    Hs = gains.Hs
    used = jnp.any(Hs != 0, axis=(1, 2))

    def b_at(s):
        g = _vmap_frames(lambda zz, p, o, ww: _frame_gradient(data, chart, zz, p, o, ww), data)(
            s @ C.T, data.points, data.observed, data.weights * used[:, None])
        return jnp.einsum("fde,fe->fd", Hs, s) + (g * used[:, None]) @ C

    def cost(s):
        return _objective(s, prior, dt, data, chart)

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


def _solve_lower(L, b):
    n = L.shape[0]
    z = [None] * n
    for i in range(n):
        s = b[i]
        for j in range(i):
            s = s - L[i, j] * z[j]
        z[i] = s / L[i, i]
    return jnp.stack(z)


@eqx.filter_jit
def _solve_core(prior: Prior, dt, data: _Data, chart: Chart, lin: Linearisation, opts):
    model = _model(prior, dt)
    first = kal.smooth(model, lin.L, lin.nu, lin.used, covariance=True)
    gains = jax.lax.stop_gradient(first.gains)
    s1 = jax.lax.stop_gradient(first.mean)
    aux = {}

    def f(s):
        return jax.grad(_objective)(s, prior, dt, data, chart)

    def solve(_, s0):
        s, it, done = _refine(prior, dt, data, chart, gains, s0, opts)
        # float aux: custom_root's JVP gives aux outputs float tangents
        return s, jnp.stack([it, done]).astype(s.dtype)

    s, aux_f = jax.lax.custom_root(f, s1, solve, _tangent_solve, has_aux=True)
    aux_f = jax.lax.stop_gradient(aux_f)
    aux.update(iterations=aux_f[0].astype(jnp.int32), converged=aux_f[1] > 0.5)
    z = s @ model.C.T
    R, t = jax.vmap(chart.to_pose)(z)
    Jc = jax.vmap(chart.camera_jacobian)(z)
    pose_cov = jnp.einsum("fij,fjk,flk->fil", Jc, first.pose_cov, Jc)
    # RMS reprojection error at the smoothed poses (all visible targets)
    proj = _vmap_frames(lambda zz, p, o, w: _project(data.camera, data.distorted, chart, zz, p),
                        data)(z, data.points, data.observed, data.weights)
    vis = data.weights > 0
    e2 = jnp.where(vis, jnp.sum((data.observed - proj) ** 2, -1), 0.0)
    rms = jnp.sqrt(jnp.sum(e2, -1) / jnp.maximum(jnp.sum(vis, -1), 1))
    rms = jnp.where(jnp.sum(vis, -1) > 0, rms, jnp.nan)
    finite = jnp.all(jnp.isfinite(z), -1) & jnp.all(jnp.isfinite(first.pose_cov), (-1, -2))
    status = jnp.where(finite & first.ok, Status.OK, Status.DEGENERATE_GEOMETRY)
    logev = first.loglik + lin.constant
    return dict(R=R, t=t, z=z, s=s, cov=first.pose_cov, pose_cov=pose_cov,
                state_var=first.state_var, rms=rms, status=status.astype(jnp.int32),
                log_evidence=logev, **aux)


@eqx.filter_jit
def _log_evidence(prior: Prior, lin: Linearisation):
    return kal.loglik(_model(prior, lin.dt), lin.L, lin.nu, lin.used) + lin.constant


# ---------------------------------------------------------------------------- public entry
def _frames_bucket(F: int) -> int:
    """Padded frame count: a power of two from 64 up to 1024, then multiples of 1024 (calls of
    similar length share one compiled solver)."""
    if F <= 1024:
        return max(64, 1 << max(F - 1, 0).bit_length())
    return -(-F // 1024) * 1024


def smooth(camera: Camera, object_points, image_points, visible=None, *, fps: float = 29.97,
           prior: Prior | None = None, init=None, learn: bool | str = True,
           robust: str | None = None, sigma_px: float | None = None, pivot=None,
           options: SmoothOptions | None = None, progress=None) -> Smoothed:
    """The MAP trajectory of the structure under a motion prior, with its posterior.

    Args:
        camera: the :class:`~jaxresect.camera.Camera`.
        object_points: ``(n, 3)`` target coordinates (m), or ``(F, n, 3)``.
        image_points: ``(F, n, 2)`` pixels (OpenCV convention); NaN where not visible.
        visible: optional ``(F, n)`` boolean mask, combined with the NaNs.
        fps: frames per second (uniform sampling; the prior is discretised at ``1 / fps``).
        prior: a :mod:`jaxresect.priors` prior (default :func:`default_prior`:
            :class:`~jaxresect.priors.ConstantVelocity`).  Its ``None`` parameters are
            learned; given ones are starting values (held when named in its ``fixed``).
        init: the per-frame solution to start from: ``None`` (run :func:`jaxresect.resect`),
            a :class:`~jaxresect.resection.Resection` of these observations, or poses
            ``(rvecs, tvecs)`` to start the per-frame adjustments from.
        learn: ``True``/``"whittle"`` (default: maximise Whittle's frequency-domain evidence),
            ``"evidence"`` (then refine on the exact Kalman-filter evidence: slower), or
            ``False`` (use the prior as given; every parameter needs a value).
        robust: ``None``, ``"huber"`` or ``"cauchy"``: a robust loss on each target's
            residual (scale ``options.robust_scale`` px); the per-frame resections then reject
            outliers, which stay out of the smoothing too.
        sigma_px: pixel noise of the observations (default: the pooled per-frame ``sigma0``).
        pivot: ``(3,)`` the point of the structure (structure coordinates, m) whose
            displacement the prior models (default: the centroid of the targets).
        options: :class:`SmoothOptions`.
        progress: optional ``progress(done, total)`` callback over the four stages
            (per-frame resections, linearisation, learning, MAP solve).

    Returns:
        A :class:`Smoothed`.
    """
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
    prior = default_prior() if prior is None else prior
    if not isinstance(prior, Prior):
        raise ValueError(f"argument 'prior': expected a prior from jaxresect.priors, got "
                         f"{type(prior).__name__}")
    if learn is False and not prior.is_complete:
        missing = [n for n in prior.parameter_names if getattr(prior, n) is None]
        raise ValueError(f"argument 'prior': learn=False needs every parameter; "
                         f"{', '.join(missing)} missing")
    X = jnp.asarray(object_points, dtype=float)
    x = jnp.asarray(image_points, dtype=float)
    if x.ndim != 3 or x.shape[-1] != 2:
        raise ValueError(f"argument 'image_points': expected shape (F, n, 2), got {x.shape}")
    F, n = x.shape[:2]
    if X.ndim not in (2, 3) or X.shape[-1] != 3 or X.shape[-2] != n or (
            X.ndim == 3 and X.shape[0] != F):
        raise ValueError(f"argument 'object_points': expected shape ({n}, 3) or ({F}, {n}, 3), "
                         f"got {X.shape}")
    if F < 2:
        raise ValueError(f"argument 'image_points': smoothing needs at least 2 frames, got {F}")
    vis = np.all(np.isfinite(np.asarray(x)), -1)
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
        raw = resect(camera, X, x, visible, robust=robust, init=init)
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
    Xc = np.asarray(X)
    if pivot is None:
        pivot = Xc.reshape(-1, 3).mean(0)
    pivot = np.asarray(pivot, dtype=float)
    if pivot.shape != (3,) or not np.all(np.isfinite(pivot)):
        raise ValueError(f"argument 'pivot': expected three finite numbers (m), got {pivot!r}")

    # (2) chart and padded data
    Fb = _frames_bucket(F)
    pad = Fb - F
    chart = _chart_of(raw.R, raw.t, jnp.asarray(valid), jnp.asarray(pivot))
    z0 = np.where(valid[:, None], np.asarray(_from_pose(chart, raw.R, raw.t)), 0.0)

    def padded(a, fill=0.0):
        a = np.asarray(a)
        if pad == 0:
            return a
        return np.concatenate([a, np.full((pad,) + a.shape[1:], fill, a.dtype)], 0)

    obs = np.where(w[..., None], np.asarray(x), 0.0)
    data = _Data(points=jnp.asarray(Xc if X.ndim == 2 else padded(Xc)),
                 observed=jnp.asarray(padded(obs)), weights=jnp.asarray(padded(w.astype(float))),
                 used=jnp.asarray(padded(valid, False)), camera=camera,
                 sigma=jnp.asarray(sigma), distorted=_distorted(camera), robust=robust,
                 robust_scale=float(opts.robust_scale), shared_points=X.ndim == 2)
    dt = 1.0 / fps
    L, nu, used, const, Rbar, y = _linearise_initial(data, chart, jnp.asarray(padded(z0)))
    lin = Linearisation(L=L, nu=nu, used=used, constant=const, dt=dt)
    tick(2)

    # (3) the prior's parameters
    info = None
    if learn:
        prior, info = lrn.learn(prior, np.asarray(y)[:F], valid, np.asarray(Rbar), dt,
                                method=learn, L=L, nu=nu, used=used, rtol=opts.learn_tol,
                                atol=opts.learn_tol, max_steps=opts.learn_max_steps)

    tick(3)

    # (4) the MAP solve
    out = _solve_core(prior, dt, data, chart, lin, opts)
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


def _distorted(camera: Camera) -> bool:
    d = concrete(camera.dist)
    return True if d is None else bool(np.any(d != 0))


@jax.jit
def _chart_of(R, t, valid, pivot):
    return mean_chart(R, t, valid, pivot)


@jax.jit
def _from_pose(chart: Chart, R, t):
    return jax.vmap(chart.from_pose)(R, t)



def smooth_resection(camera: Camera, object_points, image_points, resection: Resection, *,
                     fps: float, prior: Prior | str | None = "auto", times=None, robust=None,
                     sigma_px=None, progress=None) -> Smoothed:
    """The smoothing pass of the pipeline and the CLI: :func:`smooth` started from an existing
    per-frame ``resection``; ``prior`` is a :class:`~jaxresect.priors.Prior`, a name of
    :data:`~jaxresect.priors.PRIOR_NAMES` or ``"auto"``/``None`` (the default prior).
    ``times`` (seconds per frame), when given, sets the frame rate from its median step (the
    prior assumes uniform sampling)."""
    from .priors import prior_from_name

    if prior is None or prior == "auto":
        prior = default_prior()
    elif isinstance(prior, str):
        prior = prior_from_name(prior)
    if times is not None:
        steps = np.diff(np.asarray(times, float))
        steps = steps[np.isfinite(steps) & (steps > 0)]
        if steps.size:
            fps = 1.0 / float(np.median(steps))
    return smooth(camera, object_points, image_points, fps=fps, prior=prior, init=resection,
                  robust=robust, sigma_px=sigma_px, progress=progress)
