"""Several cameras, one adjustment per frame: the structure's pose relative to a rig.

For every frame the unknown is one pose ``(R, t)`` of the structure relative to the rig
(object -> camera 0, :mod:`jaxresect.rig`); the collinearity equations of every camera that
sees targets are adjusted together, the cameras' residuals stacked and masked (static shapes,
one ``vmap``-ed Levenberg-Marquardt over the frames,
:mod:`jaxresect._numerics.levenberg_marquardt`).

The solve follows the rule of every solve that makes host decisions
(:mod:`jaxresect._runtime.decisions`, docs/architecture.md):

1. **the decision step** (:meth:`_Plan.decide`, NumPy): each camera's own whole-video
   resection (:func:`jaxresect.resect`: its closed-form starts and search) gives, through the
   rig's extrinsics, one start per camera per frame; the joint adjustment runs from the
   camera that sees most, then from each other camera's start that lies outside the basin
   already found (a degree, a percent of the range), and keeps the lowest objective; a
   frame that no camera can resect alone (three targets in one, two in the other) starts
   from its nearest solved neighbour.  The outcome is a
   :class:`JointMinimum` (the pose, the status, the evaluations spent);
2. **the report** (:func:`_k_report`, pure JAX) at that minimum: the pose with the implicit
   function theorem's derivative (:func:`jaxresect._numerics.implicit.at_minimum`) with respect
   to the targets, the pixels, every camera's intrinsics and the extrinsics; the covariance of
   the pose from the stacked B matrix; sigma0, each camera's RMS and coverage.

The unknowns ``y`` are the pose's tangent ``R = exp(eps_r) R^, t = t^ + eps_t`` (camera 0's
axes; the tangent of the single-camera ``pose_covariance``), scaled so that one unit moves the
image by about ``UNIT`` pixels.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .._numerics import levenberg_marquardt as _lm
from .._numerics.implicit import at_minimum
from .._runtime.config import require_x64
from .._runtime.decisions import decide
from ..camera import Camera, distort
from ..rig import Rig, camera_views
from ..rotations import so3_exp
from ..status import Status
from .adjustment import UNIT, precision, safe_sqrt
from .joint_result import RigResection
from .observations import check_observations
from .options import AdjustmentOptions
from .report import Tests, fit_fails, flagged
from .solve import resect

__all__ = ["resect_rig"]


class Cameras(eqx.Module):
    """The rig's arrays and the targets, shared by every frame (any of them may be traced)."""

    points: Array
    """``(n, 3)`` targets (m)."""
    fx: Array
    fy: Array
    cx: Array
    cy: Array
    dist: Array
    """``(N, 12)``."""
    rvec: Array
    T: Array
    sigma_px: Array | None

    @classmethod
    def of(cls, rig: Rig, points, sigma_px) -> Cameras:
        c = rig.cameras
        stack = lambda name: jnp.stack([jnp.asarray(getattr(k, name), float) for k in c])  # noqa: E731
        return cls(points=points, fx=stack("fx"), fy=stack("fy"), cx=stack("cx"),
                   cy=stack("cy"), dist=stack("dist"), rvec=jnp.asarray(rig.rvec, float),
                   T=jnp.asarray(rig.T, float), sigma_px=sigma_px)


class Views(eqx.Module):
    """Per frame (leading axis when batched): every camera's pixels and visibility."""

    pixels: Array
    """``(N, n, 2)`` OpenCV pixels, 0 where not seen."""
    weights: Array
    """``(N, n)`` 1 seen, 0 not."""


class JointMinimum(eqx.Module):
    """Per frame, the minimum the decision step settles on."""

    R: Array
    t: Array
    status: Array
    steps: Array
    starts: Array
    keep: Array
    """``(N, n)`` the observations the minimum is of: the seen ones, less those a robust loss
    rejected as outliers."""

    @classmethod
    def like(cls, F: int, N: int, n: int) -> JointMinimum:
        def s(*shape, dtype=np.float64):
            return jax.ShapeDtypeStruct((F,) + shape, dtype)
        i32 = np.int32
        return cls(R=s(3, 3), t=s(3), status=s(dtype=i32), steps=s(dtype=i32),
                   starts=s(dtype=i32), keep=s(N, n, dtype=bool))


# ---------------------------------------------------------------------------- the model
def project(cams: Cameras, R, t):
    """Pixels ``(N, n, 2)`` of the targets in every camera for the rig pose ``(R, t)``, and
    their depths ``(N, n)``."""
    Ri = so3_exp(cams.rvec)
    Xc0 = cams.points @ R.T + t                                    # (n, 3) camera 0
    Xc = jnp.einsum("kij,nj->kni", Ri, Xc0) + cams.T[:, None, :]  # (N, n, 3)
    z = Xc[..., 2]
    zs = jnp.where(jnp.abs(z) > 1e-12, z, 1e-12)
    xn = Xc[..., :2] / zs[..., None]
    xd = jax.vmap(distort)(cams.dist, xn)
    u = cams.fx[:, None] * xd[..., 0] + cams.cx[:, None]
    v = cams.fy[:, None] * xd[..., 1] + cams.cy[:, None]
    return jnp.stack([u, v], -1), z


class _Linear(eqx.Module):
    """A frame linearised about its approximate pose (no derivative flows through it)."""

    R0: Array
    t0: Array
    scale: Array
    """``(6,)`` the unknowns' units: radians and metres per unit of ``y``."""


def _linear(cams: Cameras, R0, t0) -> _Linear:
    R0, t0 = jax.lax.stop_gradient(R0), jax.lax.stop_gradient(t0)
    ok = jnp.all(jnp.isfinite(R0)) & jnp.all(jnp.isfinite(t0))
    R0 = jnp.where(ok, R0, jnp.eye(3, dtype=R0.dtype))
    t0 = jnp.where(ok, t0, jnp.array([0.0, 0.0, 1.0], t0.dtype))
    f = jax.lax.stop_gradient(jnp.mean(cams.fx))
    depth = jnp.linalg.norm(t0)
    depth = jnp.where(jnp.isfinite(depth) & (depth > 0), depth, 1.0)
    s = UNIT / f
    return _Linear(R0=R0, t0=t0, scale=jnp.concatenate([jnp.full(3, s), jnp.full(3, s * depth)]))


def _pose(lin: _Linear, y):
    e = y * lin.scale
    return so3_exp(e[:3]) @ lin.R0, lin.t0 + e[3:]


def residuals(cams: Cameras, views: Views, lin: _Linear, y):
    """``observed - model`` (px), masked, ``(N * n * 2,)``."""
    R, t = _pose(lin, y)
    uv, _ = project(cams, R, t)
    return ((views.pixels - uv) * views.weights[..., None]).reshape(-1)


def _system(cams, views, lin, y) -> _lm.Normal:
    r, lin_r = jax.linearize(lambda yy: residuals(cams, views, lin, yy), y)
    JT = jax.vmap(lin_r)(jnp.eye(y.shape[0], dtype=y.dtype))
    return _lm.Normal.of(r, JT)


class Refined(eqx.Module):
    R: Array
    t: Array
    status: Array
    steps: Array
    objective: Array


def _k_refine(setup, cams: Cameras, views: Views, R0, t0) -> Refined:
    """Levenberg-Marquardt of one frame's joint adjustment from ``(R0, t0)``."""
    tol, max_steps = setup
    lin = _linear(cams, R0, t0)
    sol = _lm.levenberg_marquardt(lambda yy: _system(cams, views, lin, yy),
                                  jnp.zeros(6, R0.dtype), tol=tol, max_steps=max_steps)
    y = jnp.where(jnp.all(jnp.isfinite(sol.y)), sol.y, 0.0)
    R, t = _pose(lin, y)
    uv, z = project(cams, R, t)          # once: the residuals and the depths
    r = (views.pixels - uv) * views.weights[..., None]
    in_front = jnp.all(jnp.where(views.weights > 0, z > 0, True))
    finite = sol.finite & jnp.all(jnp.isfinite(r))
    status = jnp.where(~finite, Status.DEGENERATE_GEOMETRY,
                       jnp.where(~sol.converged, Status.NO_CONVERGENCE,
                                 jnp.where(in_front, Status.OK, Status.BEHIND_CAMERA)))
    return Refined(R=R, t=t, status=status.astype(jnp.int32), steps=sol.steps.astype(jnp.int32),
                   objective=jnp.where(finite, jnp.sum(r * r), jnp.inf))


_refine_batch = jax.jit(jax.vmap(_k_refine, in_axes=(None, None, 0, 0, 0)), static_argnums=0)


# ---------------------------------------------------------------------------- the report
class Report(eqx.Module):
    R: Array
    t: Array
    status: Array
    rms_px: Array
    sigma0: Array
    redundancy: Array
    residuals: Array
    outliers: Array
    n_points: Array
    camera_points: Array
    camera_rms_px: Array
    pose_covariance: Array
    iterations: Array
    starts: Array


def _gradient(y, theta):
    cams, views, lin = theta
    return jax.grad(lambda yy: 0.5 * jnp.sum(residuals(cams, views, lin, yy) ** 2))(y)


GN_STEP_DONE = 1e-6
"""A frame at the step budget whose Gauss-Newton step is below this (in the unknowns' units)
is at its minimum."""


def _gauss_newton_step(cams: Cameras, views: Views, lin: _Linear, y):
    """The size of the Gauss-Newton step still open at ``y`` (the unknowns' units)."""
    r, lin_r = jax.linearize(lambda yy: residuals(cams, views, lin, yy), y)
    JT = jax.vmap(lin_r)(jnp.eye(6, dtype=y.dtype))
    return precision(JT, r, views.weights.reshape(-1), cams.sigma_px)[4]


def _k_report(tests: Tests, cams: Cameras, seen: Views, sol: JointMinimum,
              robust: bool) -> Report:
    """Everything reported for one frame at its minimum, with the derivative of the minimum;
    the adjustment is of the observations ``sol.keep`` (with a robust loss, the outliers
    left out: reported with their residuals and flagged)."""
    lin = _linear(cams, sol.R, sol.t)
    views = Views(pixels=seen.pixels, weights=seen.weights * sol.keep)
    y0 = jnp.zeros(6, sol.t.dtype) * lin.scale[0]
    # at a minimum: converged, or at the step budget with no Gauss-Newton step left (the
    # report calls that valid too, and its derivative is the minimum's)
    gn0 = jax.lax.stop_gradient(_gauss_newton_step(cams, views, lin, y0))
    valid = (sol.status == Status.OK) | ((sol.status == Status.NO_CONVERGENCE) &
                                         (gn0 <= GN_STEP_DONE))
    y = at_minimum(_gradient, None, y0, (cams, views, lin))
    y = jnp.where(valid, y, jax.lax.stop_gradient(y))
    r, lin_r = jax.linearize(lambda yy: residuals(cams, views, lin, yy), y)
    JT = jax.vmap(lin_r)(jnp.eye(6, dtype=y.dtype))
    w = views.weights
    N, n = w.shape
    # two equations per seen point: redundancy 2 n - 6
    cov_y, sigma0, redundancy, ok, gn_step = precision(JT, r, w.reshape(-1), cams.sigma_px)
    R, t = _pose(lin, y)
    S = lin.scale
    cov = cov_y * S[:, None] * S[None, :]
    res = r.reshape(N, n, 2)
    sq = jnp.sum(res * res, -1)
    if robust:
        # the rejected ones: flagged, their residuals at the minimum of the others
        outliers = (seen.weights > 0) & ~sol.keep
        res_all = residuals(cams, seen, lin, y).reshape(N, n, 2)
    else:
        outliers = flagged(tests, safe_sqrt(sq).reshape(-1), w.reshape(-1)).reshape(N, n)
        res_all = res
    n_cam = jnp.sum(w, -1)
    n_vis = jnp.sum(n_cam)
    status = jnp.where((sol.status == Status.NO_CONVERGENCE) & (gn_step <= GN_STEP_DONE),
                       Status.OK, sol.status)
    status = jnp.where((status == Status.OK) & (n_vis < 4), Status.TOO_FEW_POINTS, status)
    status = jnp.where((status == Status.OK) & ~ok, Status.DEGENERATE_GEOMETRY, status)
    poor = fit_fails(tests, jnp.sum(r * r), redundancy, cams.sigma_px)
    status = jnp.where((status == Status.OK) & poor, Status.POOR_FIT, status)
    cam_rms = jnp.where(n_cam > 0, safe_sqrt(jnp.sum(sq, -1) / jnp.maximum(n_cam, 1.0)), jnp.nan)
    rms = safe_sqrt(jnp.sum(sq) / jnp.maximum(n_vis, 1.0))
    res_px = jnp.where(seen.weights[..., None] > 0, res_all, jnp.nan)
    return Report(R=R, t=t, status=status.astype(jnp.int32), rms_px=rms, sigma0=sigma0,
                  redundancy=redundancy, residuals=res_px, outliers=outliers,
                  n_points=n_vis.astype(jnp.int32), camera_points=n_cam.astype(jnp.int32),
                  camera_rms_px=cam_rms, pose_covariance=cov,
                  iterations=sol.steps.astype(jnp.int32), starts=sol.starts.astype(jnp.int32))


@functools.partial(jax.jit, static_argnums=(0, 4))
def _report_batch(tests: Tests, cams: Cameras, views: Views, sol: JointMinimum,
                  robust: bool) -> Report:
    return jax.vmap(_k_report, in_axes=(None, None, 0, 0, None))(tests, cams, views, sol,
                                                                 robust)


# ---------------------------------------------------------------------------- the decisions
def _bucket(k: int) -> int:
    """Padded batch sizes: powers of two from 32 (few compiled shapes for every video)."""
    return max(32, 1 << (max(k, 1) - 1).bit_length())


class _Plan:
    """The static choices of one call (hashable)."""

    def __init__(self, tol: float, max_steps: int, tests: Tests, options: AdjustmentOptions):
        self.tol, self.max_steps = tol, max_steps
        self.tests, self.options = tests, options
        self._key = (tol, max_steps, tests, options)

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, _Plan) and self._key == other._key

    def _refine(self, cams, views, R0, t0, need) -> Refined:
        """The joint adjustment from ``(R0, t0)`` on the frames of ``need`` (the others get
        ``status`` NO_CONVERGENCE and an infinite objective)."""
        F = need.shape[0]
        out = Refined(R=np.broadcast_to(np.eye(3), (F, 3, 3)).copy(), t=np.zeros((F, 3)),
                      status=np.full(F, int(Status.NO_CONVERGENCE), np.int32),
                      steps=np.zeros(F, np.int32), objective=np.full(F, np.inf))
        rows = np.nonzero(need)[0]
        if rows.size == 0:
            return out
        size = _bucket(rows.size)
        for start in range(0, rows.size, 4096):
            part = rows[start:start + 4096]
            pad = np.concatenate([part, np.full(min(size, 4096) - part.size, part[0])]) \
                if part.size < min(size, 4096) else part
            got = _refine_batch((self.tol, self.max_steps), cams,
                                Views(pixels=views.pixels[pad], weights=views.weights[pad]),
                                R0[pad], t0[pad])
            got = jax.tree.map(np.asarray, got)
            for name in ("R", "t", "status", "steps", "objective"):
                getattr(out, name)[part] = getattr(got, name)[:part.size]
        return out

    def decide(self, views: Views, cams: Cameras) -> JointMinimum:
        """Each frame's minimum (NumPy in, NumPy out)."""
        F, N, n = views.weights.shape
        Ri = np.asarray(so3_exp(cams.rvec))
        T = np.asarray(cams.T)
        starts = []
        for i in range(N):
            w = views.weights[:, i] > 0
            if not np.any(np.sum(w, -1) >= 4):
                continue
            x = np.where(w[..., None], views.pixels[:, i], np.nan)
            cam = Camera(cams.fx[i], cams.fy[i], cams.cx[i], cams.cy[i], cams.dist[i])
            single = resect(cam, cams.points, x, options=self.options)
            ok = np.asarray(single.status) == Status.OK
            Rc, tc = np.asarray(single.R), np.asarray(single.t)
            R0 = np.einsum("ji,fjk->fik", Ri[i], Rc)
            t0 = np.einsum("ji,fj->fi", Ri[i], tc - T[i])
            starts.append((R0, t0, ok, np.sum(w, -1)))
        # the camera that sees most first: the others refine where they can win
        starts.sort(key=lambda s: -int(np.sum(s[3])))
        best = Refined(R=np.broadcast_to(np.eye(3), (F, 3, 3)).copy(), t=np.zeros((F, 3)),
                       status=np.full(F, int(Status.TOO_FEW_POINTS), np.int32),
                       steps=np.zeros(F, np.int32), objective=np.full(F, np.inf))
        spent, tried = np.zeros(F, np.int32), np.zeros(F, np.int32)
        for R0, t0, ok, _ in starts:
            # a start in the basin of the minimum already found ends there: refined only
            # where none is found yet or where it is far (a degree, a percent of the range)
            found = best.status == Status.OK
            cos = (np.einsum("fij,fij->f", R0, best.R) - 1.0) / 2.0
            far = (cos < np.cos(np.radians(1.0))) | (
                np.linalg.norm(t0 - best.t, axis=-1) > 0.01 * np.linalg.norm(best.t, axis=-1))
            need = ok & (~found | far)
            got = self._refine(cams, views, R0, t0, need)
            spent += np.where(need, got.steps, 0)
            tried += need
            best = _take(best, got, need)
        # frames no camera resects alone (too few targets in each): the nearest solved one's
        # pose as the start, when every camera together sees enough
        total = views.weights.sum((1, 2))
        solved = best.status == Status.OK
        need = ~solved & (total >= 4)
        if np.any(need) and np.any(solved):
            idx = np.arange(F)
            src = np.where(solved, idx, -1)
            before = np.maximum.accumulate(src)
            after = np.where(solved, idx, F)[::-1]
            after = np.minimum.accumulate(after)[::-1]
            near = np.where((before >= 0) & ((after >= F) | (idx - before <= after - idx)),
                            before, after)
            got = self._refine(cams, views, best.R[near], best.t[near], need)
            spent += np.where(need, got.steps, 0)
            tried += need
            best = _take(best, got, need)
        keep = views.weights > 0
        if self.options.robust is not None:
            best, keep, more = self._robust(cams, views, best)
            spent += more
        status = np.where(best.status == Status.OK, Status.OK,
                          np.where(total < 4, Status.TOO_FEW_POINTS, best.status))
        return JointMinimum(R=best.R, t=best.t, status=status.astype(np.int32),
                            steps=spent, starts=tried, keep=keep)

    def _robust(self, cams, views: Views, best: Refined):
        """From the least-squares minima: :data:`ROBUST_ROUNDS` rounds of the adjustment
        with the robust loss's weights (iteratively reweighted), then the outlier test of
        each frame at that minimum, the outliers left out, and the least-squares minimum of
        the rest.  ``(minima, kept observations, steps)``."""
        seen = views.weights > 0
        spent = np.zeros(seen.shape[0], np.int32)
        loss = self.options.robust

        def usable(r: Refined):
            # at a minimum: converged, or at the step budget with a tiny step (the report
            # tells them apart)
            return np.isin(r.status, (int(Status.OK), int(Status.NO_CONVERGENCE)))
        for _ in range(ROBUST_ROUNDS):
            s = _squared_norms(cams, views, best.R, best.t)
            _, omega = loss.rho(s)
            w = views.weights * np.sqrt(np.asarray(omega))
            got = self._refine(cams, Views(pixels=views.pixels, weights=w), best.R, best.t,
                               usable(best))
            spent += np.where(usable(best), got.steps, 0)
            best = _replaced(best, got, usable(got))
        norms = np.sqrt(np.asarray(_squared_norms(cams, views, best.R, best.t)))
        out = np.asarray(_flagged_batch(self.tests, norms.reshape(norms.shape[0], -1),
                                        views.weights.reshape(norms.shape[0], -1)))
        keep = seen & ~out.reshape(seen.shape)
        got = self._refine(cams, Views(pixels=views.pixels, weights=keep.astype(float)),
                           best.R, best.t, usable(best))
        spent += np.where(usable(best), got.steps, 0)
        return _replaced(best, got, usable(got)), keep, spent


ROBUST_ROUNDS = 4
"""Reweighted rounds of the joint adjustment with a robust loss before the outlier test."""


@jax.jit
def _squared_norms(cams: Cameras, views: Views, R, t):
    """``(F, N, n)`` each observation's squared residual norm (px^2) at the poses ``R, t``."""
    uv = jax.vmap(lambda RR, tt: project(cams, RR, tt)[0])(R, t)
    d = jnp.where(views.weights[..., None] > 0, views.pixels - uv, 0.0)
    return jnp.sum(d * d, -1)


@functools.partial(jax.jit, static_argnums=0)
def _flagged_batch(tests: Tests, norms, w):
    return jax.vmap(lambda nn, ww: flagged(tests, nn, ww))(norms, w)


def _replaced(a: Refined, b: Refined, where) -> Refined:
    """Per frame: ``b`` where ``where``, else ``a``."""
    return Refined(**{name: np.where(where.reshape((-1,) + (1,) * (getattr(a, name).ndim - 1)),
                                     getattr(b, name), getattr(a, name))
                      for name in ("R", "t", "status", "steps", "objective")})


def _take(a: Refined, b: Refined, consider) -> Refined:
    """Per frame: ``b`` where it is valid and lower in objective than ``a`` (or ``a`` failed)."""
    ok_a, ok_b = a.status == Status.OK, b.status == Status.OK
    take = consider & ((ok_b & (~ok_a | (b.objective < a.objective))) |
                       (~ok_a & ~ok_b & (b.objective < a.objective)))
    return _replaced(a, b, take)


# ---------------------------------------------------------------------------- the entry point
def resect_rig(rig: Rig, object_points, image_points, *, sigma_px: float | None = None,
               options: AdjustmentOptions | None = None) -> RigResection:
    """Space resection of every frame with several cameras: one joint adjustment per frame.

    Args:
        rig: the :class:`~jaxresect.Rig` (each camera's intrinsics, its pose relative to
            camera 0).
        object_points: ``(n, 3)`` target coordinates (m) in structure coordinates.
        image_points: one ``(F, n, 2)`` array per camera (rig order; the same ``F`` frames,
            paired), NaN where a camera does not see a target.
        sigma_px: a-priori pixel noise; the covariance then uses it instead of sigma0.
        options: :class:`~jaxresect.AdjustmentOptions`: the tolerance, the step budget, the
            tests and a robust loss (``robust``: from the least-squares minimum, rounds
            reweighted by the loss, then each frame's outlier test; the outliers are left out,
            flagged in ``outliers`` with their residuals, and the minimum is of the rest);
            ``interior`` and ``fix`` are single-camera options (refused).

    Returns a :class:`~jaxresect.resection.joint_result.RigResection`: the structure's pose
    relative to camera 0 per frame, its covariance, each camera's RMS and coverage.  A frame
    that one camera sees alone is that camera's resection (in the rig frame).

    **Derivatives.**  Every field is differentiable with respect to the targets, the pixels,
    every camera's intrinsics and the rig's extrinsics, eagerly and inside ``jit``/``vmap``
    (the implicit function theorem at each frame's minimum; the minima decided on the host).
    """
    require_x64("jaxresect.resect_rig")
    opts = AdjustmentOptions() if options is None else options
    if not isinstance(opts, AdjustmentOptions):
        raise ValueError(f"argument 'options': expected jaxresect.AdjustmentOptions, got "
                         f"{type(opts).__name__}")
    if opts.interior != "fixed" or opts.fix:
        raise ValueError("argument 'options': the joint solve adjusts the six exterior "
                         "parameters (interior and fix are single-camera options)")
    views = camera_views(rig, image_points)
    checked = []
    for i, (cam, x) in enumerate(zip(rig.cameras, views)):
        try:
            checked.append(check_observations(cam, object_points, x, sigma_px=sigma_px))
        except ValueError as exc:
            raise ValueError(f"camera {i}: {exc}") from None
    shapes = {c.pixels.shape for c in checked}
    if len(shapes) != 1:
        raise ValueError(f"argument 'image_points': the cameras' arrays differ in shape "
                         f"({', '.join(str(c.pixels.shape) for c in checked)}); pair the "
                         f"frames first")
    if checked[0].points.ndim != 2:
        raise ValueError("argument 'object_points': the joint solve takes (n, 3) targets")
    traced = any(c.traced for c in checked)
    xp = jnp if traced else np
    vis = xp.stack([c.visible for c in checked], 1)                    # (F, N, n)
    px = xp.stack([xp.where(c.visible[..., None], c.pixels, 0.0) for c in checked], 1)
    views_ = Views(pixels=px, weights=vis.astype(float))
    sig = None if sigma_px is None else jnp.asarray(sigma_px, dtype=float)
    cams = Cameras.of(rig, xp.asarray(checked[0].points), sig)
    tests = Tests.of(opts)
    plan = _Plan(float(opts.tol), int(opts.max_steps), tests, opts)
    F = vis.shape[0]
    minimum = decide(plan.decide, JointMinimum.like(F, *vis.shape[1:]), views_, cams)
    # the report over a padded batch (frames no camera sees): one program per bucket of
    # lengths, not one per video length
    pad = _bucket(F) - F
    if pad:
        grow = lambda a: jnp.concatenate(  # noqa: E731
            [a, jnp.zeros((pad,) + a.shape[1:], a.dtype)])
        views_, minimum = jax.tree.map(grow, (views_, minimum))
        minimum = eqx.tree_at(lambda m: m.status, minimum,
                              minimum.status.at[F:].set(int(Status.TOO_FEW_POINTS)))
        minimum = eqx.tree_at(lambda m: m.R, minimum,
                              minimum.R.at[F:].set(jnp.eye(3, dtype=minimum.R.dtype)))
    out = _report_batch(tests, cams, views_, minimum, opts.robust is not None)
    return RigResection(**{f: getattr(out, f)[:F] for f in Report.__dataclass_fields__},
                        rig=rig)
