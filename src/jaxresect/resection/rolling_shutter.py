"""Rolling shutter in the per-frame solve: each observation at its own row's time.

A CMOS sensor reads its rows one after the other over ``readout`` seconds, so an observation
in row ``y`` of frame ``k`` was seen at ``t_k + readout * y / height`` (rows top to bottom,
``t_k`` the top row's time; a negative ``readout`` reads them bottom to top, ``t_k`` the bottom
row's time: :func:`jaxresect._rows.row_delay`).  At 0.3 m/s a 25 ms readout shears the
structure by ~8 mm.

This module refines per-frame poses (from :func:`jaxresect.resect`) with the first-order
rolling-shutter collinearity model.  For frame ``k`` with pose ``(R_k, t_k)`` (object ->
camera, OpenCV form) and a pose velocity ``(omega_k, v_k)`` (rad/s about the camera axes,
m/s), observation ``i`` with ``delta_i = readout * y_i / height`` is modelled as the
projection of ``X_i`` through

    R(delta_i) = exp([omega_k delta_i]x) R_k,     t(delta_i) = t_k + v_k delta_i

The velocity comes from the neighbouring frames' poses by central differences on the
tangent (``log(R_{k+1} R_{k-1}^T) / (t_{k+1} - t_{k-1})``; one-sided at the ends and next to
invalid frames) and is re-estimated from the refined poses (``passes``).  ``order=2`` adds
the pose acceleration from three-point second differences (``+ 1/2 alpha delta^2`` and
``+ 1/2 a delta^2``): better with low tracking noise, worse with high (docs/time.md).  Each
frame's 6 pose parameters are then re-solved by a vmapped ``optimistix`` Levenberg-Marquardt.

:func:`estimate_readout` finds ``readout`` by least squares over the whole record (Gauss-Newton
on the profile cost: the per-frame poses re-solved at each step, the Hessian the Schur
complement of the frames' pose blocks), with its standard deviation.

Everything is JAX: :func:`rs_resect` is differentiable, including with respect to ``readout``
(implicit differentiation through the solver).

:func:`correct_resection` is what ``jaxresect resect/run --readout`` do: the rolling-shutter
solve of every valid frame, then each observation moved to its frame's time
(:func:`deshear`: minus the model's motion between the frame time and its own row's time) and
the whole per-frame adjustment (:func:`jaxresect.resect`) repeated on those pixels.  The
result is an ordinary :class:`~jaxresect.resection.Resection` (status, covariances,
residuals of the rolling-shutter model), and the smoother works on the moved pixels.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float

from .._numerics import linalg as _la
from .._numerics.implicit import at_minimum
from .._rows import direction, row_delay
from .._runtime import compile as _compile
from .._runtime.decisions import all_known, decide, values_of
from ..camera import Camera
from ..rotations import so3_exp, so3_log
from ..smoothing.result import SmoothOptions
from ..smoothing.smoother import advancing_times, smooth_resection
from ..status import Status
from .options import AdjustmentOptions
from .solve import resect

__all__ = ["RollingShutterResult", "ShutterOptions", "pose_velocity", "rs_resect",
           "estimate_readout", "ReadoutEstimate", "deshear", "Correction", "correct_resection",
           "parse_readout", "trajectory_derivatives", "smooth_corrected", "check_readout_use"]


class RollingShutterResult(eqx.Module):
    """Per-frame poses at each frame's time (its top row), with the rolling-shutter model.

    Attributes:
        R, t: ``(F, 3, 3)``, ``(F, 3)`` object -> camera pose at ``t_k``.
        omega, v: ``(F, 3)`` the pose velocity used (rad/s, m/s; camera axes).
        alpha, accel: ``(F, 3)`` the pose acceleration used (rad/s^2, m/s^2; 0 at order 1).
        rms_px: ``(F,)`` RMS reprojection error of the visible targets.
        cost: ``()`` sum of squared residuals over all frames (px^2).
        readout: ``()`` the readout time used, seconds.
    """

    R: Float[Array, "F 3 3"]
    t: Float[Array, "F 3"]
    omega: Float[Array, "F 3"]
    v: Float[Array, "F 3"]
    alpha: Float[Array, "F 3"]
    accel: Float[Array, "F 3"]
    rms_px: Float[Array, " F"]
    cost: Float[Array, ""]
    readout: Float[Array, ""]


class ReadoutEstimate(eqx.Module):
    """:func:`estimate_readout`'s answer: ``readout`` and ``sigma`` (seconds), the final
    :class:`RollingShutterResult`, the a-posteriori pixel ``sigma0`` and the Newton steps."""

    readout: float
    sigma: float
    result: RollingShutterResult
    sigma0: float
    steps: int


def _velocity(R, t, times, valid, at=None):
    """Central differences of the pose on its tangent; one-sided where a neighbour is missing.
    ``valid``: the frames whose poses may be differenced; ``at``: the frames that get a
    velocity (default ``valid``; a frame outside ``valid`` uses its neighbours' poses)."""
    at = valid if at is None else at
    F = R.shape[0]
    idx = jnp.arange(F)
    prev_ok = jnp.concatenate([jnp.array([False]), valid[:-1]])
    next_ok = jnp.concatenate([valid[1:], jnp.array([False])])
    lo = jnp.where(prev_ok, idx - 1, idx)
    hi = jnp.where(next_ok, idx + 1, idx)
    lo, hi = jnp.clip(lo, 0, F - 1), jnp.clip(hi, 0, F - 1)
    dt = times[hi] - times[lo]
    dR = jnp.einsum("fij,fkj->fik", R[hi], R[lo])
    ok = at & (hi != lo) & (dt > 0)
    dts = jnp.where(ok, dt, 1.0)[:, None]
    omega = jnp.where(ok[:, None], so3_log(dR) / dts, 0.0)
    v = jnp.where(ok[:, None], (t[hi] - t[lo]) / dts, 0.0)
    return omega, v


def _derivatives(R, t, times, valid, order: int, at=None):
    """``(W, V)`` each ``(F, 2, 3)``: ``[rate, acceleration]`` of the rotation (rad/s, rad/s^2)
    and of the translation (m/s, m/s^2), at the frames ``at`` (default ``valid``).  The
    acceleration (``order == 2``) is the three-point second difference where both neighbours
    are valid, else 0."""
    at = valid if at is None else at
    omega, v = _velocity(R, t, times, valid, at)
    z = jnp.zeros_like(omega)
    if order < 2:
        return jnp.stack([omega, z], 1), jnp.stack([v, z], 1)
    F = R.shape[0]
    both = at & jnp.concatenate([jnp.array([False]), valid[:-1]]) \
        & jnp.concatenate([valid[1:], jnp.array([False])])
    im, ip = jnp.clip(jnp.arange(F) - 1, 0, F - 1), jnp.clip(jnp.arange(F) + 1, 0, F - 1)
    h1, h2 = times - times[im], times[ip] - times
    ok = both & (h1 > 0) & (h2 > 0)
    h1s, h2s = jnp.where(ok, h1, 1.0)[:, None], jnp.where(ok, h2, 1.0)[:, None]
    w1 = so3_log(jnp.einsum("fij,fkj->fik", R, R[im])) / h1s
    w2 = so3_log(jnp.einsum("fij,fkj->fik", R[ip], R)) / h2s
    alpha = jnp.where(ok[:, None], 2 * (w2 - w1) / (h1s + h2s), 0.0)
    acc = jnp.where(ok[:, None], 2 * ((t[ip] - t) / h2s - (t - t[im]) / h1s) / (h1s + h2s), 0.0)
    return jnp.stack([omega, alpha], 1), jnp.stack([v, acc], 1)


_velocity_jit = _compile.jit(_velocity)
_derivatives_jit = _compile.jit(_derivatives, static_argnums=4)


def pose_velocity(R, t, times, valid=None):
    """``(omega, v)``, each ``(F, 3)``: the pose velocity of every frame from its neighbours
    (rad/s about the camera axes, left-multiplied: ``R(t + d) ~ exp([omega d]x) R(t)``; m/s).

    ``valid`` ``(F,)`` marks the frames whose pose may be used (default all); a frame with no
    valid neighbour gets zero velocity.
    """
    R, t, times = jnp.asarray(R), jnp.asarray(t), jnp.asarray(times)
    valid = jnp.ones(R.shape[0], bool) if valid is None else jnp.asarray(valid, bool)
    return _velocity_jit(R, t, times, valid)


def trajectory_derivatives(R, t, times, valid=None, order: int = 2):
    """``(W, V)``, each ``(F, 2, 3)``: the pose's rate and acceleration (rotation: rad/s,
    rad/s^2 about the camera axes; translation: m/s, m/s^2) by central and three-point second
    differences of neighbouring frames (``order=1``: acceleration 0); :func:`rs_resect`'s
    ``velocity``.  Meant for a smoothed trajectory, whose second differences are not noise."""
    R, t = jnp.asarray(R), jnp.asarray(t)
    valid = jnp.ones(R.shape[0], bool) if valid is None else jnp.asarray(valid, bool)
    return _derivatives_jit(R, t, jnp.asarray(times, R.dtype), valid, int(order))


class _Observed(eqx.Module):
    """The observations, per frame (leading axis: frames; one frame inside a ``vmap``)."""

    X: Array    # (F, n, 3) targets (m)
    uv: Array   # (F, n, 2) pixels, 0 where not seen
    w: Array    # (F, n) 1 seen, 0 not


class _Moving(eqx.Module):
    """A pose at the frame time (top row) and its motion over the readout, per frame."""

    R: Array      # (F, 3, 3) world -> camera
    t: Array      # (F, 3)
    omega: Array  # (F, 2, 3) rotation rate and acceleration, camera axes (rad/s, rad/s^2)
    v: Array      # (F, 2, 3) translation rate and acceleration (m/s, m/s^2)

    @classmethod
    def of(cls, rs: RollingShutterResult) -> _Moving:
        return cls(R=rs.R, t=rs.t, omega=_packed(rs.omega, rs.alpha), v=_packed(rs.v, rs.accel))


def _project(camera: Camera, m: _Moving, y, X, delta):
    """Pixels ``(n, 2)`` of points ``X`` seen ``delta (n,)`` s after the frame time, pose
    correction ``y = (rotation (3), translation (3))`` applied to ``m``'s pose, moving by its
    rates and accelerations."""
    R = so3_exp(y[:3]) @ m.R
    d1, d2 = delta[:, None], 0.5 * delta[:, None] ** 2
    Rd = so3_exp(m.omega[0] * d1 + m.omega[1] * d2) @ R  # (n, 3, 3)
    td = m.t + y[3:] + m.v[0] * d1 + m.v[1] * d2
    Xc = jnp.einsum("nij,nj->ni", Rd, X) + td
    return camera.project_camera(Xc)


def _frame_residuals(y, args):
    camera, m, ob, readout = args
    delta = row_delay(ob.uv[:, 1], camera.height, readout)
    model = _project(camera, m, y, ob.X, delta)
    return ((ob.uv - model) * ob.w[:, None]).reshape(-1)


def _frame_gradient(y, theta):
    """The gradient of one frame's summed squared residuals in its pose correction ``y``."""
    return jax.grad(lambda yy: 0.5 * jnp.sum(_frame_residuals(yy, theta) ** 2))(y)


def _solve_frame(camera, m: _Moving, ob: _Observed, readout, max_steps):
    """One frame's rolling-shutter solve: optimistix's Levenberg-Marquardt finds the minimum
    (its iterations carry no derivative), the implicit function theorem at it
    (:func:`jaxresect._numerics.implicit.at_minimum`, the package's one rule) carries the
    derivative with respect to the camera, the motion, the observations and the readout."""
    solver = optx.LevenbergMarquardt(rtol=1e-12, atol=1e-12,
                                     linear_solver=_la.NormalCholesky())
    y0 = jnp.zeros(6, m.t.dtype)
    theta = (camera, m, ob, readout)
    sol = optx.least_squares(_frame_residuals, solver, y0, args=jax.lax.stop_gradient(theta),
                             max_steps=max_steps, throw=False)
    y = at_minimum(_frame_gradient, None, jax.lax.stop_gradient(sol.value), theta)
    at = eqx.tree_at(lambda z: (z.R, z.t), m, (so3_exp(y[:3]) @ m.R, m.t + y[3:]))
    r = _frame_residuals(y0, (camera, at, ob, readout))
    return at.R, at.t, jnp.sum(r * r)


def _inputs(X, xy) -> _Observed:
    xy = jnp.asarray(xy)
    vis = jnp.all(jnp.isfinite(xy), -1)
    uv = jnp.where(vis[..., None], xy, 0.0)
    X = jnp.asarray(X)
    Xf = jnp.broadcast_to(X, xy.shape[:-1] + (3,)) if X.ndim == 2 else X
    return _Observed(X=Xf, uv=uv, w=vis.astype(uv.dtype))


def rs_resect(camera: Camera, X, xy, poses, times, readout, *, valid=None, refine=None,
              velocity=None, options: ShutterOptions | None = None) -> RollingShutterResult:
    """Per-frame poses with the first-order rolling-shutter model (module docstring).

    Args:
        camera: the camera (its ``height`` sets the row fraction).
        X: ``(n, 3)`` or ``(F, n, 3)`` target coordinates (m).
        xy: ``(F, n, 2)`` observed pixels, NaN where not visible.
        poses: ``(R, t)``, ``(F, 3, 3)`` and ``(F, 3)``: the starting poses (e.g.
            ``jr.resect(...).R, .t``, the global-shutter solution).
        times: ``(F,)`` frame times (top row), seconds.
        readout: readout time top to bottom, seconds (negative: bottom to top; a JAX scalar
            to differentiate).
        valid: ``(F,)`` frames with a usable pose (default all): their poses give the
            velocities.
        refine: ``(F,)`` frames to re-solve (default ``valid``; e.g. also the frames whose
            global-shutter fit failed the poor-fit test); the others keep ``R, t`` and zero
            velocity.
        velocity: optional ``(omega, v)`` ``(F, 3)`` each, e.g. :func:`pose_velocity` of a
            smoothed trajectory, used instead of the neighbouring frames' (one pass).
        options: :class:`ShutterOptions` (``order``, ``passes``, ``max_steps``).
    """
    if camera.height is None:
        raise ValueError("argument 'camera': the camera must have an image height (rows)")
    opts = ShutterOptions() if options is None else options
    ob = _inputs(X, xy)
    R, t = (jnp.asarray(a) for a in poses)
    times = jnp.asarray(times, R.dtype)
    valid = jnp.ones(R.shape[0], bool) if valid is None else jnp.asarray(valid, bool)
    refine = valid if refine is None else jnp.asarray(refine, bool) | valid
    readout = jnp.asarray(readout, R.dtype)
    passes = opts.passes
    if velocity is not None:
        velocity = tuple(jnp.asarray(a, R.dtype) for a in velocity)
        velocity = tuple(a if a.ndim == 3 else jnp.stack([a, jnp.zeros_like(a)], 1)
                         for a in velocity)
        passes = 1
    track = _Track(R=R, t=t, times=times, valid=valid, refine=refine)
    return _rs_core(camera, ob, track, readout, passes, opts.max_steps, velocity, opts.order)


class _Track(eqx.Module):
    """The starting poses of :func:`rs_resect`, per frame, and which frames take part."""

    R: Array        # (F, 3, 3) global-shutter poses
    t: Array        # (F, 3)
    times: Array    # (F,) frame times (s)
    valid: Array    # (F,) usable poses: they give the velocities
    refine: Array   # (F,) frames re-solved


@_compile.filter_jit
def _rs_core(camera, ob: _Observed, track: _Track, readout, passes: int, max_steps: int,
             velocity=None, order: int = 1):
    R, t, times = track.R, track.t, track.times
    seen = jnp.sum(ob.w, -1) >= 3
    valid, refine = track.valid & seen, track.refine & seen
    solve = jax.vmap(_solve_frame, in_axes=(None, 0, 0, None, None))

    def one_pass(_, carry):  # a loop, not unrolled: the solver is compiled once
        Rk, tk, _o, _v, _c = carry
        omega, v = (_derivatives(Rk, tk, times, valid, order, refine) if velocity is None
                    else tuple(jnp.where(refine[:, None, None], a, 0.0) for a in velocity))
        Rn, tn, cost = solve(camera, _Moving(R=Rk, t=tk, omega=omega, v=v), ob, readout,
                             max_steps)
        Rk = jnp.where(refine[:, None, None], Rn, R)
        tk = jnp.where(refine[:, None], tn, t)
        return Rk, tk, omega, v, cost

    z = jnp.zeros((t.shape[0], 2, 3), t.dtype)
    Rk, tk, omega, v, cost = jax.lax.fori_loop(
        0, passes, one_pass, (R, t, z, z, jnp.zeros(t.shape[0], t.dtype)))
    n = jnp.maximum(jnp.sum(ob.w, -1), 1.0)
    cost = jnp.where(refine, cost, 0.0)
    return RollingShutterResult(R=Rk, t=tk, omega=omega[:, 0], v=v[:, 0],
                                alpha=omega[:, 1], accel=v[:, 1], rms_px=jnp.sqrt(cost / n),
                                cost=jnp.sum(cost), readout=readout)


def _schur_terms(camera, m: _Moving, ob: _Observed, readout):
    """Per frame: ``(g, h)`` with ``g = J_rho^T r`` and ``h`` the Schur complement
    ``J_rho^T J_rho - J_rho^T J_p (J_p^T J_p)^-1 J_p^T J_rho`` at the solved pose."""
    def res(y, rho):
        return _frame_residuals(y, (camera, m, ob, rho))

    t = m.t
    y0 = jnp.zeros(6, t.dtype)
    r = res(y0, readout)
    Jp = jax.jacfwd(res, 0)(y0, readout)
    Jr = jax.jacfwd(res, 1)(y0, readout)
    N = Jp.T @ Jp + 1e-18 * jnp.eye(6, dtype=t.dtype)
    b = Jp.T @ Jr
    h = Jr @ Jr - b @ jnp.linalg.solve(N, b)
    return Jr @ r, h


_schur_all = _compile.filter_jit(jax.vmap(_schur_terms, in_axes=(None, 0, 0, None)))


def _packed(rate, acc):
    return jnp.stack([rate, acc], 1)


def estimate_readout(camera: Camera, X, xy, poses, times, *, readout0: float = 0.0,
                     valid=None, iterations: int = 6, tol: float = 1e-6,
                     options: ShutterOptions | None = None) -> ReadoutEstimate:
    """The readout time by least squares over the record, with its standard deviation.

    Gauss-Newton on the profile cost ``C(rho) = sum_k min_pose_k |r_k(pose_k, rho)|^2``: at
    each step the poses are re-solved (:func:`rs_resect`), the gradient ``2 sum J_rho^T r``
    and Hessian ``2 sum S_k`` (``S_k`` the Schur complement of frame ``k``'s pose block) give
    the step.  ``sigma = sigma0 / sqrt(sum S_k)`` with ``sigma0^2 = C / (m - 6 F - 1)``.  The
    record needs motion: without it the readout is not observable (sigma grows without bound).
    """
    ob = _inputs(X, xy)
    w = ob.w
    used = np.ones(w.shape[0], bool) if valid is None else np.asarray(valid, bool)

    def run(rho):
        return rs_resect(camera, X, xy, poses, times, rho, valid=valid, options=options)

    rho = float(readout0)
    res = run(rho)
    steps = 0
    for steps in range(1, iterations + 1):
        g, h = _schur_all(camera, _Moving.of(res), ob, jnp.asarray(rho))
        ok = np.asarray(jnp.sum(w, -1) >= 3) & used
        G, H = float(np.sum(np.asarray(g)[ok])), float(np.sum(np.asarray(h)[ok]))
        if not H > 0:
            break
        step = -G / H
        rho += step
        res = run(rho)
        if abs(step) < tol:
            break
    g, h = _schur_all(camera, _Moving.of(res), ob, jnp.asarray(rho))
    ok = np.asarray(jnp.sum(w, -1) >= 3) & used
    H = float(np.sum(np.asarray(h)[ok]))
    m = float(np.sum(np.asarray(w)[ok])) * 2
    dof = max(m - 6 * int(ok.sum()) - 1, 1.0)
    sigma0 = float(np.sqrt(float(res.cost) / dof))
    sigma = sigma0 / np.sqrt(H) if H > 0 else float("inf")
    return ReadoutEstimate(readout=rho, sigma=float(sigma), result=res, sigma0=sigma0,
                           steps=steps)


def _deshear_frame(camera, m: _Moving, ob: _Observed, readout):
    delta = row_delay(ob.uv[:, 1], camera.height, readout)
    y0 = jnp.zeros(6, m.t.dtype)
    at_row = _project(camera, m, y0, ob.X, delta)
    at_frame = _project(camera, m, y0, ob.X, jnp.zeros_like(delta))
    return jnp.where(ob.w[:, None] > 0, ob.uv - (at_row - at_frame), jnp.nan)


_deshear_all = _compile.filter_jit(jax.vmap(_deshear_frame, in_axes=(None, 0, 0, None)))


def deshear(camera: Camera, X, xy, rs: RollingShutterResult):
    """``(F, n, 2)``: the observations ``xy`` moved to their frame's time.

    Each pixel, seen ``delta = readout * y / height`` after the frame time, loses the model's
    image motion over ``delta`` (``rs``'s pose, velocity and acceleration): the projection
    at its own row's time minus the projection at the frame time.  A global-shutter
    adjustment of the moved pixels then has the rolling-shutter model's residuals at ``rs``'s
    poses.  NaN (not seen) stays NaN; a frame with zero velocity is unchanged.
    """
    return _deshear_all(camera, _Moving.of(rs), _inputs(X, xy), rs.readout)


SIGNIFICANT = 3.0
"""How many of its sigmas an estimated readout must differ from 0 to be used."""


def parse_readout(value, option: str = "--readout"):
    """``None``/0 (a global shutter), ``"estimate"``, or seconds in ``(-1, 1)`` (negative: the
    rows read bottom to top); one-line ``ValueError`` naming ``option`` otherwise."""
    if value is None:
        return 0.0
    if isinstance(value, str) and value.strip().lower() == "estimate":
        return "estimate"
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"argument {option}: seconds (e.g. 0.025) or 'estimate', got "
                         f"{value!r}") from None
    if not (np.isfinite(v) and -1 < v < 1):
        raise ValueError(f"argument {option}: seconds in (-1, 1) (negative: rows read bottom to "
                         f"top) or 'estimate', got {value!r}")
    return v


def check_readout_use(readout, camera: Camera, camera_name: str, interior: str = "fixed",
                      fix=()) -> None:
    """The command line's checks of a (parsed) ``--readout`` against the other options and
    the camera, before any work: one-line ``ValueError``."""
    if not readout:
        return
    if interior != "fixed" or tuple(fix):
        raise ValueError("argument --readout: the rolling-shutter model solves the six pose "
                         "parameters (not with --interior free or --fix)")
    if camera.height is None:
        raise ValueError(f"argument --readout: the camera {camera_name} has no image size "
                         f"(the rows' times need the image height)")


class ShutterOptions(eqx.Module):
    """How the rolling-shutter model is solved (static), checked once when made."""

    derivatives: Literal["neighbours", "smoothed"] = eqx.field(static=True,
                                                               default="neighbours")
    """Where the pose velocity (and acceleration) over the readout come from:
    ``"neighbours"`` (default): the neighbouring frames (``order``, ``passes``), so the
    frames stay independent beyond their neighbours.  ``"smoothed"``: first the neighbours,
    then once more the smoothed trajectory's velocity and acceleration
    (:func:`trajectory_derivatives` of :func:`jaxresect.smoothing.smooth_resection` run on
    the moved pixels: the second order without the noise that second differences amplify);
    the answer is still each frame's own adjustment (what ``run/resect --readout --smooth``
    write as the ``raw_*`` columns).  On the rendered 10 s record of docs/time.md with the
    targets' circles known, the smoothed derivatives take the per-frame rotation error from
    3.15x to 1.32x the same scene filmed with a global shutter.  When the record cannot be
    smoothed (fewer than two valid frames) the neighbours' are used, with a warning."""
    order: int = eqx.field(static=True, default=1)
    """1 (the pose velocity over the readout) or 2 (also its acceleration, from the second
    differences of the neighbouring frames' poses)."""
    passes: int = eqx.field(static=True, default=2)
    """Velocity estimates (from the input poses, then from the refined ones)."""
    max_steps: int = eqx.field(static=True, default=50)
    """Levenberg-Marquardt steps of each frame's rolling-shutter solve."""

    def __check_init__(self):
        if self.derivatives not in ("smoothed", "neighbours"):
            raise ValueError(f"argument 'derivatives': 'smoothed' or 'neighbours', got "
                             f"{self.derivatives!r}")
        if self.order not in (1, 2):
            raise ValueError(f"argument 'order': 1 or 2, got {self.order!r}")
        for name in ("passes", "max_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"argument {name!r}: expected a positive integer, got {v!r}")


@dataclasses.dataclass(frozen=True)
class Correction:
    """:func:`correct_resection`'s answer.

    Attributes:
        resection: the per-frame adjustment of the moved pixels (the rolling-shutter model's
            poses, covariances and residuals at each frame's time).
        image_points: ``(F, n, 2)`` the observations moved to their frame's time
            (:func:`deshear`): what the smoother should be given.
        rolling: the rolling-shutter solve (:func:`rs_resect`: velocities, accelerations).
        readout: the readout used (s; negative: the rows read bottom to top).
        source: the global-shutter resection that was corrected (the start of a repeated
            correction) and ``pixels`` its observations.
        estimated: whether it was estimated from the record (``readout="estimate"``).
        estimate, sigma: the estimate and its standard deviation (s; None when not
            estimated).  The estimate is used when it differs from 0 by more than
            :data:`SIGNIFICANT` sigma (a negative one with a note: the rows read bottom to
            top); otherwise a global shutter (0), with a warning: a record whose motion cannot
            tell the readout has too little shear to correct.
        order: 1 (pose velocity over the readout) or 2 (and its acceleration).
        velocity: where the pose velocity came from (words).
        max_shift_px: the largest move of a pixel to its frame's time.
        warnings: one line each (e.g. a readout the record cannot tell).
        adjustment, sigma_px: the repeated per-frame adjustment's options and pixel sigma
            (:func:`jaxresect.resect`), for a repeated correction.
    """

    resection: object
    image_points: np.ndarray
    rolling: RollingShutterResult
    readout: float
    source: object = None
    pixels: object = None
    estimated: bool = False
    estimate: float | None = None
    sigma: float | None = None
    order: int = 1
    velocity: str = ""
    max_shift_px: float = 0.0
    warnings: tuple = ()
    adjustment: AdjustmentOptions = AdjustmentOptions()
    sigma_px: float | None = None

    def summary(self) -> dict:
        """What summary.json records (``rolling_shutter``)."""
        return {"readout_s": self.readout, "estimated": self.estimated,
                "estimate_s": self.estimate, "sigma_s": self.sigma, "order": self.order,
                "max_shift_px": self.max_shift_px,
                "model": f"rows {direction(self.readout)}; pose velocity from "
                         f"{self.velocity}"}


def correct_resection(camera: Camera, object_points, image_points, resection, times,
                      readout, *, options: ShutterOptions | None = None,
                      adjustment: AdjustmentOptions | None = None, sigma_px=None,
                      progress=None) -> Correction:
    """The per-frame solve with a rolling shutter (module docstring).

    Args:
        camera: the camera (its ``height`` sets each row's time).
        object_points, image_points: as for :func:`jaxresect.resect`.
        resection: the global-shutter :func:`jaxresect.resect` of the same observations (the
            start; its outliers are left out of the rolling-shutter solve, not of the
            repeated adjustment).
        times: ``(F,)`` each frame's time (its first row read), seconds.
        readout: seconds top to bottom (negative: bottom to top, :mod:`jaxresect._rows`), or
            ``"estimate"`` (:func:`estimate_readout`, with its sigma; when the record cannot
            tell it from 0, 0 is used with a warning).
        options: :class:`ShutterOptions` (where the pose velocity comes from, the order, the
            passes).
        adjustment, sigma_px, progress: the repeated :func:`jaxresect.resect`'s options, pixel
            sigma and progress (``interior="free"`` and ``fix`` are refused: the
            rolling-shutter model solves the six pose parameters).

    The frames with a valid pose give the velocities; they and the frames that failed only
    the poor-fit test (a shear can fail it) are re-solved, and the repeated adjustment
    decides their status.  Other frames keep zero velocity: their pixels and answer are
    unchanged.  A frame's correction uses its neighbours' poses (the velocity): with
    ``derivatives="neighbours"`` a bad frame can change the answer of the two frames on
    either side, no other; with ``"smoothed"`` every frame's correction depends on the
    smoothed trajectory: a frame the per-frame solve rejects is bridged (left out of the
    smoother), yet it still moves the others' answers a little through the learned prior
    (9.9 um, 2 % of a sigma, for a garbage frame in the 1.5 s record of tests/test_time.py).

    Differentiable (``jax.grad`` ... ``jax.hessian``, inside ``jax.jit`` / ``jax.vmap``) with
    respect to the targets, the pixels and the camera: the rolling-shutter solve is
    optimistix's (implicit derivatives), the repeated adjustment :func:`jaxresect.resect`'s,
    an estimated readout the implicit function theorem's at its profile cost's minimum.
    """
    opts = ShutterOptions() if options is None else options
    adjustment = AdjustmentOptions() if adjustment is None else adjustment
    readout = parse_readout(readout, "'readout'")
    if camera.height is None:
        raise ValueError("argument 'camera': a rolling-shutter correction needs the image "
                         "height (rows); the camera has no image size")
    if adjustment.interior != "fixed" or adjustment.fix:
        raise ValueError("argument 'adjustment': the rolling-shutter correction solves the six "
                         "pose parameters, the interior held ('fixed', nothing in 'fix')")
    xy = jnp.asarray(image_points, float)
    F = xy.shape[0]
    known = values_of(times)
    if known is None:
        raise ValueError("argument 'times': cannot be traced (the rows' times place each "
                         "observation; they have no derivative); pass the frames' times as "
                         "numbers")
    times = np.asarray(known, float)
    if times.shape != (F,) or not np.all(np.isfinite(times)):
        raise ValueError(f"argument 'times': expected {F} finite frame times, got shape "
                         f"{times.shape}")
    if resection.R.shape != (F, 3, 3):
        raise ValueError(f"argument 'resection': {resection.R.shape[0]} frames, "
                         f"the observations have {F}")
    job = _Job(camera=camera, X=object_points, xy=xy, resection=resection, times=times,
               shutter=opts, adjustment=adjustment, sigma_px=sigma_px)

    def smoothed(corr: Correction) -> Correction:
        if opts.derivatives == "neighbours" or values_of(corr.readout) == 0:
            return corr

        def unsmoothed(why: str) -> Correction:
            return dataclasses.replace(corr, warnings=corr.warnings + (
                f"the rolling-shutter correction used the neighbouring frames' velocity: the "
                f"record could not be smoothed ({why})",))

        steps = advancing_times(times)
        if steps is None:
            return unsmoothed("no frame time advances")
        fps = 1.0 / float(np.median(np.diff(steps)))
        try:
            first = smooth_resection(camera, object_points, corr.image_points, corr.resection,
                                     fps=fps, times=steps, sigma_px=sigma_px,
                                     options=SmoothOptions(robust=adjustment.robust))
        except ValueError as exc:
            return unsmoothed(str(exc))
        return _again(job, corr, first, steps)

    if readout != "estimate":
        return smoothed(_corrected(job, float(readout), progress=progress))
    est = _estimated(camera, object_points, _fit_pixels(xy, resection), resection.R,
                     resection.t, times, resection.status == 0, opts.order)
    values = values_of(est)
    if values is None:
        # traced: the readout used is the estimate where the record tells it (decided when the
        # program runs), 0 elsewhere; its derivative is the estimate's
        used = jnp.where(est.use, est.readout, 0.0)
        corr = _corrected(job, used, progress=progress)
        return smoothed(dataclasses.replace(corr, estimated=True, estimate=est.readout,
                                            sigma=est.sigma))
    ok = bool(values.ok)
    estimate, sigma = (float(values.readout), float(values.sigma)) if ok else (None, None)
    told = f"estimated {1e3 * float(values.readout):.2f} +- {1e3 * float(values.sigma):.2f} ms"
    notes = ()
    if bool(values.use):
        warning, used = None, est.readout
        if estimate < 0:  # the shear of rows read bottom to top
            notes = (f"the readout time, {told}, is negative: the rows are read bottom to top "
                     f"(a camera upside down?), each frame's time taken as its bottom row's; "
                     f"--readout {estimate:.4f} says so",)
    elif ok:
        warning = (f"the readout time, {told}, is not told apart from 0 by this record; a "
                   f"global shutter is assumed")
    else:
        warning = ("the readout time cannot be estimated from this record (no motion across "
                   "the rows); a global shutter is assumed")
    if warning is not None:
        used = 0.0
    corr = _corrected(job, used, progress=progress)
    return smoothed(dataclasses.replace(corr, estimated=True, estimate=estimate, sigma=sigma,
                                        warnings=notes if warning is None else (warning,)))


@dataclasses.dataclass(frozen=True)
class _Job:
    """What a correction works on: the observations, the global-shutter resection, the
    frames' times and the options of the rolling-shutter solve and of the repeated
    adjustment."""

    camera: Camera
    X: object
    xy: object
    resection: object
    times: np.ndarray
    shutter: ShutterOptions
    adjustment: AdjustmentOptions
    sigma_px: object


class _Estimate(eqx.Module):
    """The readout estimate as its decision step returns it: the estimate and its sigma (s),
    whether it exists (``ok``) and whether the record tells it from 0 (``use``: more than
    :data:`SIGNIFICANT` sigma)."""

    readout: Array
    sigma: Array
    ok: Array
    use: Array

    @classmethod
    def like(cls) -> _Estimate:
        f, b = jax.ShapeDtypeStruct((), np.float64), jax.ShapeDtypeStruct((), bool)
        return cls(readout=f, sigma=f, ok=b, use=b)


def _estimated(camera, X, xy, R, t, times, valid, order) -> _Estimate:
    """The readout estimated from the record (:func:`estimate_readout`, on the host) and
    carrying its derivative: the implicit function theorem at the profile cost's minimum
    (its gradient, ``sum_k J_rho^T r_k`` at each frame's re-solved pose, and that gradient's
    derivative in ``rho``)."""
    def step(camera, X, xy, R, t, valid):
        est = estimate_readout(camera, X, xy, (R, t), times, valid=valid,
                               options=ShutterOptions(order=order))
        ok = bool(np.isfinite(est.sigma) and np.isfinite(est.readout) and abs(est.readout) < 1)
        return _Estimate(readout=np.float64(est.readout), sigma=np.float64(est.sigma),
                         ok=np.bool_(ok),
                         use=np.bool_(ok and abs(est.readout) > SIGNIFICANT * est.sigma))

    est = decide(step, _Estimate.like(), camera, X, xy, R, t, valid)
    theta = (camera, jnp.asarray(X, float), jnp.asarray(xy, float), jnp.asarray(R),
             jnp.asarray(t), jnp.asarray(valid))
    gradient = functools.partial(_profile_gradient, times=np.asarray(times), order=order)
    rho = at_minimum(gradient, None, jnp.reshape(est.readout, (1,)), theta)[0]
    return eqx.tree_at(lambda e: e.readout, est, rho)


def _profile_gradient(rho, theta, *, times, order):
    """``dC/drho`` of the profile cost at ``rho (1,)``: the frames' poses re-solved there
    (:func:`rs_resect`), ``2 sum_k J_rho^T r_k`` over the frames that count."""
    camera, X, xy, R, t, valid = theta
    res = rs_resect(camera, X, xy, (R, t), times, rho[0], valid=valid,
                    options=ShutterOptions(order=order))
    ob = _inputs(X, xy)
    g, _ = _schur_all(camera, _Moving.of(res), ob, rho[0])
    ok = (jnp.sum(ob.w, -1) >= 3) & valid
    return jnp.reshape(2.0 * jnp.sum(jnp.where(ok, g, 0.0)), (1,))


def _fit_pixels(xy, resection):
    """The pixels the rolling-shutter solve fits: without the global-shutter adjustment's
    outliers, flagged (or, with a robust loss, rejected).  On a 320x180 record with 5 % of its
    points flagged (a 0.55 px RMS tracker) they took the readout's sigma0 from 0.05 to 0.37 px
    and its sigma from 2.7 to 15 ms; the shear itself (at most ~1.5 px over the frame) rarely
    passes the flag's 1 px floor."""
    return jnp.where(resection.outliers[..., None], jnp.nan, xy)


def _corrected(job: _Job, readout, *, velocity=None, progress=None) -> Correction:
    """:func:`correct_resection` at a known readout (``velocity``: an external one)."""
    camera, X, xy, resection = job.camera, job.X, job.xy, job.resection
    order = job.shutter.order
    status = resection.status
    valid = status == Status.OK
    refine = valid | (status == Status.POOR_FIT)
    source = ("the neighbouring frames (central differences, two passes)"
              + ("" if order == 1 else "; acceleration from second differences"))
    if velocity is not None:
        source, order = "the smoothed trajectory (velocity and acceleration)", 2
    rs = rs_resect(camera, X, _fit_pixels(xy, resection), (resection.R, resection.t),
                   job.times, readout, valid=valid, refine=refine, velocity=velocity,
                   options=dataclasses.replace(job.shutter, order=order))
    known = values_of(readout)
    if known is None or known != 0:
        moved = deshear(camera, X, xy, rs)
        shift = jnp.abs(moved - xy)
        shift = jnp.max(jnp.where(jnp.isfinite(shift), shift, 0.0))
        again = resect(camera, X, moved, sigma_px=job.sigma_px, options=job.adjustment,
                       progress=progress)
    else:  # a global shutter: nothing moves, nothing to solve again
        again, moved, shift = resection, xy, 0.0
    if all_known((moved, shift, readout)):
        moved, shift, readout = np.asarray(moved), float(shift), float(readout)
    return Correction(resection=again, image_points=moved, rolling=rs, readout=readout,
                      source=resection, pixels=xy, order=int(order), velocity=source,
                      max_shift_px=shift, adjustment=job.adjustment, sigma_px=job.sigma_px)


def smooth_corrected(camera: Camera, object_points, image_points, start, times, *,
                     fps: float, prior="auto", sigma_px=None,
                     options: SmoothOptions | None = None, progress=None):
    """The smoothing pass with a rolling shutter: ``(Smoothed, Correction | None)``.

    ``start`` is a :class:`Correction` (from :func:`correct_resection`): the smoother
    (:func:`jaxresect.smoothing.smooth_resection`) sees the pixels moved to each frame's
    time; then once more: the rolling-shutter solve with the smoothed trajectory's velocity
    and acceleration (:func:`trajectory_derivatives`, free of the per-frame noise that second
    differences would amplify), the pixels moved again, and the smoother run on them.  A
    correction with readout 0 is smoothed once; a :class:`~jaxresect.Resection` (a global
    shutter) is smoothed with ``image_points``.  ``fps``, ``prior``, ``sigma_px``,
    ``options`` and ``progress`` go to the smoother; the repeated per-frame solve uses the
    correction's own options.
    """
    def smooth(pixels, res, report):
        return smooth_resection(camera, object_points, pixels, res, fps=fps, prior=prior,
                                times=times, sigma_px=sigma_px, options=options,
                                progress=report)

    def half(k):  # the two smoothing passes share one progress bar
        return None if progress is None else (
            lambda stage, done, total: progress(stage, done + k * total, 2 * total))

    if not isinstance(start, Correction):
        return smooth(image_points, start, progress), None
    if values_of(start.readout) == 0:
        return smooth(start.image_points, start.resection, progress), start
    first = smooth(start.image_points, start.resection, half(0))
    steps = advancing_times(times)  # the smoother's own times (a repeated stamp moved on)
    steps = np.arange(len(first.t)) / fps if steps is None else steps
    job = _Job(camera=camera, X=object_points, xy=jnp.asarray(image_points, float),
               resection=start.source, times=np.asarray(times, float),
               shutter=ShutterOptions(), adjustment=start.adjustment, sigma_px=start.sigma_px)
    again = _again(job, start, first, steps)
    return smooth(again.image_points, again.resection, half(1)), again


def _again(job: _Job, correction: Correction, smoothed, steps) -> Correction:
    """The rolling-shutter correction of the global-shutter ``job`` repeated with the
    ``smoothed`` trajectory's velocity and acceleration (at the frames' times ``steps``); it
    keeps ``correction``'s readout estimate and warnings."""
    vel = trajectory_derivatives(smoothed.R, smoothed.t, steps, smoothed.valid, order=2)
    job = dataclasses.replace(job, shutter=dataclasses.replace(job.shutter, order=2, passes=1))
    again = _corrected(job, correction.readout, velocity=vel)
    return dataclasses.replace(again, estimated=correction.estimated,
                               estimate=correction.estimate, sigma=correction.sigma,
                               warnings=correction.warnings)
