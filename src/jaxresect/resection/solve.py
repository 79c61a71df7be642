"""Whole-video space resection: every frame's exterior orientation, in one vmapped solve.

For each frame: approximate values from the DLT (non-coplanar targets) or a plane homography
(coplanar ones, both two-fold candidates), then the least-squares adjustment of the
collinearity equations by ``optimistix.LevenbergMarquardt`` (see :mod:`jaxresect._adjustment`),
``vmap``-ed over the frames in chunks, each frame with its own result code.  Then the
photogrammetric adjustment report: sigma0, covariance, residuals, redundancy.

>>> res = jr.resect(cam, object_points, image_points)
>>> rvecs, tvecs = res.to_opencv()          # as cv2.solvePnP returns them
>>> res.status, res.rms_px, res.sigma0, res.covariance, res.residuals
>>> res.motion().values                     # surge, sway, heave (m), roll, pitch, yaw (deg)
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .._numerics.median import median
from .._runtime import compile as _compile
from .._runtime.config import require_x64
from .._runtime.validate import concrete
from ..camera import Camera
from ..collinearity import PARAMETER_NAMES
from ..io import pose_columns
from ..motion import Motion, relative_motion
from ..rotations import so3_exp, so3_log_compiled
from ..status import Status
from . import adjustment as adj
from .frames import Frames, batched
from .observations import check_observations
from .starts.candidates import Candidates
from .starts.dlt import PLANAR_TOL

__all__ = ["AdjustmentOptions", "Resection", "resect"]


def _renamed(old: str, new: str) -> None:
    """A ``DeprecationWarning`` for a renamed attribute, pointing at its caller's line."""
    import warnings

    warnings.warn(f"{old} is renamed {new}", DeprecationWarning, stacklevel=3)


class AdjustmentOptions(eqx.Module):
    """Options of the per-frame adjustment (all static: each distinct set compiles once)."""

    tol: float = eqx.field(static=True, default=1e-3)
    """Termination tolerance in pixels: a frame has converged when the Gauss-Newton step still
    open would move its residuals by less than this (``|J s|``)."""
    max_steps: int = eqx.field(static=True, default=100)
    """Evaluations of the residuals and their Jacobian allowed per start (every round's start
    counts as one); a frame that reaches it gets ``Status.NO_CONVERGENCE``."""
    chunk_size: int | None = eqx.field(static=True, default=256)
    """Frames per compiled batch (eager inputs); a stage that only some frames need runs on
    those frames alone, in batches of this size (or one batch of 32 when fewer)."""
    round_steps: int = eqx.field(static=True, default=4)
    """Levenberg-Marquardt evaluations in the first round: every frame gets this many, then
    only the frames still unconverged go on from where they stopped, in rounds of twice the
    last round's evaluations, up to ``max_steps`` in all.  A batch pays for its typical frame,
    not its slowest: a closed-form start converges in two (a board) to three (a narrow 3D
    field) evaluations, and every round's start is evaluated again."""
    block_size: int = eqx.field(static=True, default=65536)
    """Kept for compatibility: results are written to host buffers chunk by chunk, so the
    working memory does not grow with the video's length whatever this is."""
    planar_tol: float = eqx.field(static=True, default=PLANAR_TOL)
    """Targets whose centred point cloud has ``s3 / s1`` below this are treated as planar."""
    robust_scale: float = eqx.field(static=True, default=2.0)
    """Huber / Cauchy threshold in pixels (residuals beyond it are down-weighted)."""
    outlier_threshold: float = eqx.field(static=True, default=4.0)
    """A point is an outlier when its residual exceeds this many robust standard deviations
    (``sigma = median |v| / 1.1774``, the Rayleigh median) ..."""
    outlier_min_px: float = eqx.field(static=True, default=1.0)
    """... and this many pixels."""
    retry: bool = eqx.field(static=True, default=True)
    """Refine the further candidates too: the second closed-form start (the other IPPE pose of
    a planar target; EPnP or the DLT, whichever came second) where it can win, and the
    neighbouring frames' solutions where a frame failed or its rotation jumps by more than
    ``neighbour_deg`` from a neighbour's.  Each frame keeps its lowest-cost valid solution.
    All in JAX, the same eagerly and under ``jit``."""
    second_ratio: float = eqx.field(static=True, default=4.0)
    """The second closed-form start is refined when its closed-form cost is within this factor
    of the first's (or the first failed): otherwise it cannot end lower."""
    same_deg: float = eqx.field(static=True, default=2.0)
    """Two closed-form starts closer than this (degrees of rotation, and the same fraction of a
    radian in translation relative to the range) lie in one basin: the second is skipped."""
    near_deg: float = eqx.field(static=True, default=5.0)
    """Non-coplanar targets: the second closed-form start (EPnP or the DLT) is skipped where it
    lies this close (as for ``same_deg``) to the minimum refined from the first: both closed
    forms estimate the one pose, and a start that near it ends there (0: never skipped)."""
    search: bool = eqx.field(static=True, default=True)
    """The rotation search (:mod:`jaxresect.rotation_search`) for non-coplanar frames whose
    closed-form starts all end behind the camera, unconverged, or at a fit that fails the
    poor-fit test (few points, much noise: the DLT and EPnP degrade there).  It costs only the
    frames that need it, eagerly and under ``jit``."""
    neighbours: bool = eqx.field(static=True, default=True)
    """The neighbours' sweep (see ``retry``)."""
    neighbour_deg: float = eqx.field(static=True, default=10.0)
    """Rotation jump (degrees) from a neighbour's solution that makes it a candidate."""
    fit_sigma_px: float = eqx.field(static=True, default=2.0)
    """A-priori pixel sigma of the poor-fit test when ``sigma_px`` is not given: a frame whose
    residuals fail the chi-square test against it (at ``fit_z`` standard normal quantiles,
    p = 1e-6) gets ``Status.POOR_FIT``.  Decided per frame, from that frame alone."""
    fit_z: float = eqx.field(static=True, default=4.753)
    """Normal quantile of the poor-fit test (4.753: one false alarm in a million frames)."""


def _free_indices(interior: str, fix: Sequence[str]) -> tuple[tuple[int, ...], bool]:
    if interior not in ("fixed", "free"):
        raise ValueError(f"argument 'interior': expected 'fixed' or 'free', got {interior!r}")
    if isinstance(fix, str):
        fix = (fix,)
    unknown = [p for p in fix if p not in PARAMETER_NAMES]
    if unknown:
        raise ValueError(f"argument 'fix': unknown parameter(s) {', '.join(map(repr, unknown))} "
                         f"(expected some of {', '.join(PARAMETER_NAMES)})")
    names = list(adj.EXTERIOR) + (list(adj.INTERIOR) if interior == "free" else [])
    free = [PARAMETER_NAMES.index(p) for p in names if p not in fix]
    if not free:
        raise ValueError("argument 'fix': every parameter is fixed; nothing to adjust")
    # unknowns are ordered (rotation, translation, interior) inside the adjustment
    order = {3: 0, 4: 1, 5: 2, 0: 3, 1: 4, 2: 5, 6: 6, 7: 7, 8: 8}
    slots = tuple(sorted(order[i] for i in free))
    return slots, any(a in fix for a in adj.ANGLES)


class Resection(eqx.Module):
    """Per-frame results of :func:`resect` (leading axis: frames).

    Attributes:
        R, t: ``(F, 3, 3)``, ``(F, 3)`` object -> camera pose (OpenCV, ``X_c = R X + t``).
        status: ``(F,)`` :class:`~jaxresect.status.Status` codes; 0 = valid pose.
        rms_px: ``(F,)`` RMS reprojection error of the visible targets (pixels).
        sigma0: ``(F,)`` a-posteriori standard deviation of unit weight (pixels).
        redundancy: ``(F,)`` degrees of freedom ``2 n - u``.
        residuals: ``(F, n, 2)`` observed minus model, in image pixels ``(du, dv)``; NaN for
            targets not visible.
        outliers: ``(F, n)`` targets flagged as outliers (and, with a robust loss, rejected).
        n_points: ``(F,)`` targets used.
        parameters: ``(F, 9)`` ``X0, Y0, Z0`` (m), ``omega, phi, kappa`` (rad), ``f, x0, y0``
            (px) — the seeds' photogrammetric parameters (interior relative to the camera's
            principal point; equal to the camera's when it is held fixed).
        covariance: ``(F, 9, 9)`` covariance of ``parameters`` (zero rows for fixed ones).
        pose_covariance: ``(F, 6, 6)`` covariance of the OpenCV pose perturbation
            ``R = exp(eps_r) R^, t = t^ + eps_t`` (camera axes; rad, m).
        iterations: ``(F,)`` Levenberg-Marquardt evaluations of the residuals and their
            Jacobian (over every start refined, each round's start included).
        planar: ``(F,)`` whether the frame was initialised as planar.
        starts: ``(F,)`` candidate starts refined (1: the best closed form alone; more: the
            second closed form, the neighbours' solutions).
        camera: the camera used.
    """

    R: Float[Array, "F 3 3"]
    t: Float[Array, "F 3"]
    status: Int[Array, " F"]
    rms_px: Float[Array, " F"]
    sigma0: Float[Array, " F"]
    redundancy: Float[Array, " F"]
    residuals: Float[Array, "F n 2"]
    outliers: Bool[Array, "F n"]
    n_points: Int[Array, " F"]
    parameters: Float[Array, "F 9"]
    covariance: Float[Array, "F 9 9"]
    pose_covariance: Float[Array, "F 6 6"]
    iterations: Int[Array, " F"]
    planar: Bool[Array, " F"]
    starts: Int[Array, " F"]
    camera: Camera

    @property
    def valid(self) -> Bool[Array, " F"]:
        return self.status == Status.OK

    def to_opencv(self):
        """``(rvecs, tvecs)``, each ``(F, 3)``: object -> camera, as ``cv2.solvePnP`` returns."""
        return so3_log_compiled(self.R), self.t

    @property
    def X0(self) -> Float[Array, "F 3"]:
        """Projection centres in object coordinates (m)."""
        return self.parameters[:, 0:3]

    @property
    def opk(self) -> Float[Array, "F 3"]:
        """omega, phi, kappa (rad) of ``M = diag(1, -1, -1) R``."""
        return self.parameters[:, 3:6]

    @property
    def interior(self) -> Float[Array, "F 3"]:
        """f, x0, y0 (px), relative to the camera's principal point."""
        return self.parameters[:, 6:9]

    @property
    def parameter_sigmas(self) -> Float[Array, "F 9"]:
        """Standard deviations of :attr:`parameters` (m, rad, px), as ``design``'s
        ``parameter_sigmas``.  The 6DOF's are ``motion().sigmas``."""
        return jnp.sqrt(jnp.clip(jnp.diagonal(self.covariance, axis1=-2, axis2=-1), 0.0))

    @property
    def sigmas(self) -> Float[Array, "F 9"]:
        """Deprecated: :attr:`parameter_sigmas` (the name ``sigmas`` is the 6DOF's, in
        :class:`~jaxresect.motion.Motion`)."""
        _renamed("Resection.sigmas", "Resection.parameter_sigmas (the 9 parameters' standard "
                 "deviations; the 6DOF's are motion().sigmas)")
        return self.parameter_sigmas

    def motion(self, reference=None, origin=None) -> Motion:
        """The structure's 6DOF relative to ``reference`` (default: first valid frame; or a
        frame index; or a pose ``(rvec, tvec)``) about ``origin`` (structure coordinates)."""
        return relative_motion(self.R, self.t, self.pose_covariance, self.status, reference,
                               origin)

    def columns(self, motion: Motion | None = None) -> dict[str, np.ndarray]:
        """The per-frame table columns of docs/conventions.md (without ``frame``/``time``) as NumPy,
        plus ``X0, Y0, Z0, omega, phi, kappa`` (degrees), ``f, x0, y0``, ``n_points``,
        ``sigma0``, ``iterations``."""
        motion = self.motion() if motion is None else motion
        p = np.asarray(self.parameters)
        cols = pose_columns(self.status, self.rms_px, so3_log_compiled(self.R), self.t,
                            motion.columns())
        for i, name in enumerate(PARAMETER_NAMES):
            cols[name] = np.degrees(p[:, i]) if name in adj.ANGLES else p[:, i]
        cols["n_points"] = np.asarray(self.n_points).astype(int)
        cols["sigma0"] = np.asarray(self.sigma0)
        cols["iterations"] = np.asarray(self.iterations).astype(int)
        return cols


# ------------------------------------------------------------------------- per-frame kernels
class _Statics(eqx.Module):
    """Everything static about one solve (one compiled kernel set per distinct value)."""

    setup: adj.Setup = eqx.field(static=True)
    mode: str = eqx.field(static=True)
    has_init: bool = eqx.field(static=True)
    at_init: bool = eqx.field(static=True)
    """The starts are the minimum (a derivative at an eager solution): report there."""
    planar_tol: float = eqx.field(static=True)
    outlier_threshold: float = eqx.field(static=True)
    outlier_min_px: float = eqx.field(static=True)
    fit_sigma_px: float = eqx.field(static=True)
    fit_quantile_z: float = eqx.field(static=True)

    @property
    def plain(self) -> adj.Setup:
        return dataclasses.replace(self.setup, robust=None)


class _Shared(eqx.Module):
    """Arrays shared by every frame: the camera constants and the targets (when shared)."""

    k: adj.Constants
    dist: Array
    K: Array
    points: Array | None
    sigma_px: Array | None


class _FrameData(eqx.Module):
    """One video's per-frame inputs (leading axis: frames); a kernel sees one frame of them."""

    points: Array | None    # (F, n, 3) targets per frame; None when shared (_Shared.points)
    pixels: Array           # (F, n, 2) OpenCV pixels, 0 where not seen
    obs: Array              # (F, n, 2) photogrammetric: relative to the principal point, y up
    weights: Array          # (F, n) 1 seen, 0 not
    geometry: Array         # (F,) 0 general, 1 planar, 2 degenerate (the visible targets)
    R_init: Array | None    # (F, 3, 3) the user's starts (init=), else None
    t_init: Array | None    # (F, 3)


class _Solved(eqx.Module):
    """Per frame, what the search ends with: the report is computed there."""

    R: Array                # (F, 3, 3) world -> camera
    t: Array                # (F, 3)
    interior: Array         # (F, 3) corrections to f, x0, y0
    status: Array           # (F,) the search's Status
    steps: Array            # (F,) Levenberg-Marquardt steps spent
    planar: Array           # (F,) the targets were handled as a plane
    outliers: Array         # (F, n) flagged by the robust loss (dropped from weights_fit)
    weights_fit: Array      # (F, n) the weights of the final, plain adjustment
    starts: Array           # (F,) starts refined


class _Report(eqx.Module):
    """The adjustment report of one frame (the fields of :class:`Resection`)."""

    R: Array
    t: Array
    status: Array
    rms_px: Array
    sigma0: Array
    redundancy: Array
    residuals: Array
    outliers: Array
    n_points: Array
    parameters: Array
    covariance: Array
    pose_covariance: Array
    iterations: Array
    planar: Array
    starts: Array

    def resection(self, camera: Camera) -> Resection:
        """The :class:`Resection` of these frames (every field a JAX array)."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if all(isinstance(v, np.ndarray) for v in fields.values()):
            # eager: the host buffers in one transfer (a third of 15 jnp.asarray calls)
            moved = dict(zip(fields, jax.device_put(list(fields.values()))))
        else:
            moved = {name: jnp.asarray(v) for name, v in fields.items()}
        return Resection(**moved, camera=camera)


def _points(shared: _Shared, fd: _FrameData):
    return shared.points if fd.points is None else fd.points


def _k_candidates(st: _Statics, sh: _Shared, fd: _FrameData) -> Candidates:
    from .starts.candidates import frame_candidates

    # the search for the minimum carries no derivative: that comes from the report's
    # implicit function theorem at the minimum (jaxresect._adjustment.at_optimum)
    sh, pts, uv = jax.lax.stop_gradient((sh, _points(sh, fd), fd.pixels))

    mode = st.mode
    return frame_candidates(
        sh.dist, sh.K, pts, uv, fd.weights, planar_tol=st.planar_tol,
        distorted=st.setup.distorted, geometry=None if mode == "auto" else fd.geometry,
        branches="both" if mode == "auto" else mode,
        init=(fd.R_init, fd.t_init) if st.has_init else None)


def _k_search(st: _Statics, sh: _Shared, fd: _FrameData, R1, R2):
    """The rotation search's start (:mod:`jaxresect.rotation_search`), the closed forms'
    rotations among its starts: ``(R, t, ok)``."""
    from .starts.candidates import normalised
    from .starts.rotation_search import search_pose

    sh, fd = jax.lax.stop_gradient((sh, fd))
    xn = normalised(sh.dist, sh.K, fd.pixels, fd.weights, st.setup.distorted)
    R, t, cost = search_pose(_points(sh, fd), xn, fd.weights, extra_starts=jnp.stack([R1, R2]))
    return R, t, jnp.isfinite(cost)


def _k_refine(setup: adj.Setup, sh: _Shared, fd: _FrameData, start: adj.Refined,
              weights, budget) -> adj.Refined:
    """Levenberg-Marquardt from ``start`` with these point ``weights``, for at most ``budget``
    evaluations (a per-frame number: one program serves every round)."""
    sh, fd, weights = jax.lax.stop_gradient((sh, fd, weights))
    return adj.refine(setup, sh.k, _points(sh, fd), fd.obs, weights, start.R, start.t,
                      start.interior, max_steps=budget)


def _k_outliers(st: _Statics, sh: _Shared, fd: _FrameData, at: adj.Refined):
    """Outliers at a pose: residual norms against a robust scale (Rayleigh median)."""
    w = fd.weights
    n = w.shape[0]
    sh, fd = jax.lax.stop_gradient((sh, fd))
    frame = adj.frame_at(at.R, at.t, _points(sh, fd), fd.obs, w, at.interior)
    r = adj.residuals(st.plain, jnp.zeros(len(st.setup.free), fd.obs.dtype), frame, sh.k)
    return _flagged(st, jnp.sqrt(jnp.sum(r.reshape(2, n).T ** 2, -1)), w)


def _flagged(st: _Statics, norms, w):
    """The outlier test of one frame's residual norms (px): beyond ``outlier_threshold``
    robust scales (the Rayleigh median, median / 1.1774) and ``outlier_min_px``."""
    scale = median(norms, w > 0) / 1.1774
    return (w > 0) & (norms > jnp.maximum(st.outlier_threshold * scale, st.outlier_min_px))


def _chi2_quantile(nu, z, xp=jnp):
    """Wilson-Hilferty approximation of the chi-square quantile with ``nu`` degrees of freedom
    at the standard normal quantile ``z``."""
    nu = xp.maximum(nu, 1.0)
    a = 2.0 / (9.0 * nu)
    return nu * (1.0 - a + z * xp.sqrt(a)) ** 3


def _fit_fails(st: _Statics, sum_sq, redundancy, sigma_px, xp=jnp):
    """The poor-fit test of one frame (or of each, batched): the squared residuals ``sum_sq``
    (px^2) against the a-priori pixel sigma (``sigma_px``, else ``fit_sigma_px``) exceed the
    chi-square quantile of ``redundancy`` degrees of freedom."""
    s_fit = st.fit_sigma_px if sigma_px is None else sigma_px
    return sum_sq / (s_fit * s_fit) > _chi2_quantile(redundancy, st.fit_quantile_z, xp)


def _poor(fr: Frames, st: _Statics, sol: adj.Refined, w):
    """Per frame: the report's poor-fit test fails at ``sol`` (a local minimum far above the
    pixel noise; the robust objective, when robust, is a lower bound)."""
    xp = fr.xp
    sig = fr.shared.sigma_px
    sig = sig if sig is None or fr.traced else np.asarray(sig)
    return _fit_fails(st, sol.objective, 2.0 * xp.sum(w, -1) - len(st.setup.free), sig, xp)


def _k_report(st: _Statics, sh: _Shared, fd: _FrameData, sol: _Solved) -> _Report:
    """Everything reported for one frame at its solution, with the derivative of the minimum
    (:func:`jaxresect._adjustment.at_optimum`)."""
    setup, plain = st.setup, st.plain
    k = sh.k
    pts = _points(sh, fd)
    w, obs = fd.weights, fd.obs
    n = pts.shape[0]
    w_fit = w if setup.robust is None else sol.weights_fit
    status_in, outliers = sol.status, sol.outliers
    frame = adj.frame_at(sol.R, sol.t, pts, obs, w_fit, sol.interior)
    valid = (status_in == Status.OK).astype(obs.dtype)
    y = adj.at_optimum(plain, frame, k, valid)
    r, JT = adj.jacobian_t(plain, y, frame, k)
    res2 = r.reshape(2, n).T
    if setup.robust is None:
        outliers = _flagged(st, adj.safe_sqrt(jnp.sum(res2 * res2, -1)), w)
        res_all = res2
    else:
        res_all = adj.residuals(plain, y, eqx.tree_at(lambda z: z.weights, frame, w),
                                k).reshape(2, n).T
    cov_y, sigma0, redundancy, ok, gn_step = adj.precision(JT, r, w_fit, sh.sigma_px)
    # Levenberg-Marquardt can run out of steps at the rounding floor when asked for a tolerance
    # below it: a frame whose Gauss-Newton step is below max(tol, 1e-6 px) is converged.
    stationary = gn_step <= max(setup.tol, 1e-6)
    status = jnp.where((status_in == Status.NO_CONVERGENCE) & stationary, Status.OK, status_in)
    R, t = adj.pose_opencv(setup, y, frame, k)
    p9, G = adj.parameters_jacobian(setup, y, frame, k)
    E = adj.pose_tangent_jacobian(setup, y, frame, k)
    n_vis = jnp.sum(w_fit)
    need = (len(setup.free) + 1) // 2 + 1  # at least one redundant observation
    status = jnp.where((status == Status.OK) & (n_vis < need),
                       jnp.where(jnp.sum(outliers) > 0, Status.TOO_MANY_OUTLIERS,
                                 Status.TOO_FEW_POINTS), status)
    status = jnp.where((status == Status.OK) & ~ok, Status.DEGENERATE_GEOMETRY, status)
    # a fit grossly inconsistent with the pixel noise: chi-square test of this frame alone
    poor = _fit_fails(st, jnp.sum(r * r), redundancy, sh.sigma_px)
    status = jnp.where((status == Status.OK) & poor, Status.POOR_FIT, status)
    res_px = jnp.where(w[:, None] > 0, jnp.stack([res_all[:, 0], -res_all[:, 1]], -1), jnp.nan)
    rms = adj.safe_sqrt(jnp.sum(jnp.where(w_fit > 0, jnp.sum(res2 ** 2, -1), 0.0)) /
                        jnp.maximum(n_vis, 1.0))
    return _Report(R=R, t=t, status=status.astype(jnp.int32), rms_px=rms, sigma0=sigma0,
                   redundancy=redundancy, residuals=res_px, outliers=outliers,
                   n_points=n_vis.astype(jnp.int32), parameters=p9, covariance=G @ cov_y @ G.T,
                   pose_covariance=E @ cov_y @ E.T, iterations=sol.steps.astype(jnp.int32),
                   planar=sol.planar, starts=sol.starts.astype(jnp.int32))


_candidates_batch = batched(_k_candidates, out=Candidates)
_search_batch = batched(_k_search, out=tuple)
_refine_batch = batched(_k_refine, out=adj.Refined)
_outliers_batch = batched(_k_outliers)
_report_batch = batched(_k_report, out=_Report)


# ------------------------------------------------------------------------- the staged solve
def _budgets(first: int, total: int) -> list[int]:
    """The evaluations allowed in each round: ``first``, then twice the last round's, until
    ``total`` are spent."""
    out, b = [], max(1, first)
    while sum(out) < total:
        out.append(min(b, total - sum(out)))
        b *= 2
    return out


def _refine_rounds(fr: Frames, setup: adj.Setup, budgets: list[int], start: adj.Refined, mask,
                   weights) -> adj.Refined:
    """Levenberg-Marquardt from ``start`` on the frames of ``mask``, in rounds of ``budgets``
    evaluations (:func:`_budgets`): after each round only the frames still unconverged go on,
    from where they stopped, so a batch never waits for its slowest frame (eager), or are
    updated (traced)."""
    kernel = functools.partial(_refine_batch, setup)
    xp = fr.xp
    n = start.status.shape[0]
    cur = eqx.tree_at(lambda z: z.status, start,
                      xp.full(start.status.shape, int(Status.NO_CONVERGENCE), np.int32))
    cur = eqx.tree_at(lambda z: z.steps, cur, xp.zeros(start.steps.shape, np.int32))
    pending = mask

    def one_round(cur, pending, budget):
        out = fr.apply(kernel, pending, cur, cur, weights, xp.full((n,), budget, np.int32))
        out = eqx.tree_at(lambda z: z.steps, out,
                          xp.where(pending, cur.steps + out.steps, cur.steps))
        return out, pending & (out.status == Status.NO_CONVERGENCE)

    if fr.traced:
        # rounds until no frame is pending (a stage no frame needs costs nothing)
        table = jnp.asarray(budgets, jnp.int32)

        def cond(carry):
            i, _, pend = carry
            return (i < len(budgets)) & jnp.any(pend)

        def body(carry):
            i, c, pend = carry
            return (i + 1,) + one_round(c, pend, table[i])
        _, cur, _ = jax.lax.while_loop(cond, body, (0, cur, pending))
        return cur
    for budget in budgets:
        if not np.any(pending):
            break
        cur, pending = one_round(cur, pending, budget)
    return cur


def _better(fr: Frames, a: adj.Refined, b: adj.Refined, consider, replace=False):
    """Per frame: ``b`` where it is valid and lower in objective than ``a`` (or ``a`` failed);
    ``b`` everywhere when ``replace`` (a Python or traced scalar)."""
    ok_a, ok_b = a.status == Status.OK, b.status == Status.OK
    take = consider & ok_b & (~ok_a | (b.objective < a.objective * (1 - 1e-12)))
    return fr.where(fr.xp.logical_or(replace, take), b, a)


def _rotation_angle_deg(xp, Ra, Rb):
    c = (xp.einsum("fij,fij->f", Ra, Rb) - 1.0) / 2.0
    return xp.degrees(xp.arccos(xp.clip(c, -1.0, 1.0)))


def _shifted(xp, a, by):
    """``a`` moved ``by`` frames along its first axis (edge frames repeat)."""
    if by > 0:
        return xp.concatenate([a[:1]] * by + [a[:-by]], 0)
    return xp.concatenate([a[-by:]] + [a[-1:]] * (-by), 0)


class _Search(eqx.Module):
    """The search's state between its stages, per frame: the best solution so far, the
    Levenberg-Marquardt steps and the starts spent, and whether the frame has a start."""

    best: adj.Refined
    steps: Array
    starts: Array
    ok0: Array


def _stages(fr: Frames, st: _Statics, opts, cand, w) -> list:
    """The search's stages in order, each ``state -> (start, need, ok0)``: the start it refines,
    the frames that need it, and which frames have a start afterwards.

    1. the first candidate (every frame that has one);
    2. the second candidate, where it can win: the other IPPE pose or EPnP/DLT (two starts in
       the same basin -- DLT and EPnP usually agree -- are refined once);
    3. few points and much noise: where the closed forms' starts end behind the camera, never
       converge or fit far worse than the noise, the rotation search from the cube's rotations;
    4. a video is smooth: a neighbour's solution (the one before, then the one after), where
       the frame failed or its rotation jumps from that neighbour's.
    """
    xp = fr.xp
    zero = xp.zeros(cand.cost1.shape, np.int32)
    inf = xp.full(cand.cost1.shape, np.inf)

    def start(R, t, interior=None):
        interior = xp.zeros(R.shape[:1] + (3,)) if interior is None else interior
        return adj.Refined(R=R, t=t, interior=interior, status=zero, steps=zero, objective=inf)

    def first(s: _Search):
        return start(cand.R1, cand.t1), s.ok0, s.ok0

    def close(R, t, deg):
        return (_rotation_angle_deg(xp, R, cand.R2) < deg) & (
            xp.linalg.norm(t - cand.t2, axis=-1) < deg * np.pi / 180 * xp.linalg.norm(t, axis=-1))

    def second(s: _Search):
        same = close(cand.R1, cand.t1, opts.same_deg)
        # non-coplanar: both closed forms estimate the one pose; the second start within
        # near_deg of the first one's minimum ends there (the narrow 3D field: 22 % of its
        # frames refined it, 11 % now)
        same = same | (~cand.planar & (s.best.status == Status.OK) &
                       close(s.best.R, s.best.t, opts.near_deg))
        need = s.ok0 & opts.retry & (cand.cost2 < np.inf) & (
            ((cand.cost2 <= opts.second_ratio * cand.cost1) & ~same) |
            (s.best.status != Status.OK))
        return start(cand.R2, cand.t2), need, s.ok0

    def search(s: _Search):
        need = ~cand.planar & ((cand.status == Status.BEHIND_CAMERA) |
                               (s.ok0 & ((s.best.status != Status.OK) |
                                         _poor(fr, st, s.best, w))))
        eye = xp.broadcast_to(xp.eye(3), cand.R1.shape)
        # a handful of frames need the search (a narrow 3D field: 1 in 1000) and it costs ~0.6
        # ms a frame there (a refinement round ~11 us): a chunk of 8 for them, not 32
        Rs, ts, oks = fr.apply(functools.partial(_search_batch, st), need,
                               (eye, xp.zeros(cand.t1.shape), xp.zeros(need.shape, bool)),
                               cand.R1, cand.R2, tiny=8)
        need = need & oks
        return start(Rs, ts), need, s.ok0 | need

    def neighbour(s: _Search, by: int):
        b = s.best
        idx = xp.arange(fr.n)
        inside = (idx >= 1) if by > 0 else (idx <= fr.n - 2)
        Rn = _shifted(xp, b.R, by)
        jump = _rotation_angle_deg(xp, b.R, Rn) > opts.neighbour_deg
        need = s.ok0 & (_shifted(xp, b.status, by) == Status.OK) & inside & (
            (b.status != Status.OK) | jump)
        return start(Rn, _shifted(xp, b.t, by), _shifted(xp, b.interior, by)), need, s.ok0

    stages = [first, second]
    if opts.retry and opts.search and not st.has_init:
        stages.append(search)
    if opts.retry and opts.neighbours and fr.n > 1:
        stages += [functools.partial(neighbour, by=1), functools.partial(neighbour, by=-1)]
    return stages


def _search(fr: Frames, stages: list, state: _Search, refine) -> _Search:
    """The stages one after the other, each start refined by ``refine(start, need)`` and kept
    where it wins.  Traced, a ``fori_loop`` over the stages (``lax.switch`` picks the start),
    so the program holds one Levenberg-Marquardt body for all of them, not one per stage (jit's
    first compile of ``jr.resect`` on 3 frames: 30.7 s, against 39.5 s)."""
    xp = fr.xp

    def step(k, s: _Search, fn) -> _Search:
        st0, need, ok0 = fn(s)
        found = refine(st0, need)
        # the first stage's result is the search's first best, converged or not
        best = _better(fr, s.best, found, need, replace=k == 0)
        return _Search(best=best, steps=s.steps + xp.where(need, found.steps, 0),
                       starts=s.starts + need, ok0=ok0)

    if not fr.traced:
        for k, fn in enumerate(stages):
            state = step(k, state, fn)
        return state
    return jax.lax.fori_loop(
        0, len(stages), lambda k, s: step(k, s, lambda s_: jax.lax.switch(k, stages, s_)),
        state)


def _ahead(fr: Frames, st: _Statics) -> None:
    """Eagerly, the kernels every solve runs -- the candidates, Levenberg-Marquardt's round,
    the report -- traced now and compiled side by side in the background
    (:meth:`Frames.ahead`: a first run compiles on every core, not one kernel at a time;
    traced, nothing happens)."""
    n, m = fr.data.weights.shape

    def like(*shape, dtype=np.float64):
        return jax.ShapeDtypeStruct((n,) + shape, dtype)
    i32 = np.int32
    fr.ahead(_candidates_batch, st)
    if not st.at_init:
        fr.ahead(_refine_batch, st.setup,
                 adj.Refined(R=like(3, 3), t=like(3), interior=like(3), status=like(dtype=i32),
                             steps=like(dtype=i32), objective=like()), like(m),
                 like(dtype=i32))
    fr.ahead(_report_batch, st,
             _Solved(R=like(3, 3), t=like(3), interior=like(3), status=like(dtype=i32),
                     steps=like(dtype=i32), planar=like(dtype=bool),
                     outliers=like(m, dtype=bool), weights_fit=like(m), starts=like(dtype=i32)))


def _solve_frames(fr: Frames, st: _Statics, opts, progress=None) -> _Report:
    """The whole-video solve: candidates, the search (refinement in rounds from each stage's
    starts, the best kept), the robust re-adjustment, the report.  One algorithm for eager and
    traced inputs."""
    xp = fr.xp
    setup = st.setup
    budgets = _budgets(int(opts.round_steps), int(opts.max_steps))
    _ahead(fr, st)
    cand = fr.apply(functools.partial(_candidates_batch, st), None, None)
    ok0 = cand.status == Status.OK
    zero = xp.zeros(cand.cost1.shape, np.int32)
    w = fr.data.weights
    report = functools.partial(_report_batch, st)
    if st.at_init:
        # the starts are the minima: only the report (its derivative is the implicit
        # function theorem's there)
        at = _Solved(R=cand.R1, t=cand.t1, interior=xp.zeros(cand.R1.shape[:1] + (3,)),
                     status=cand.status, steps=zero, planar=cand.planar,
                     outliers=xp.zeros(w.shape, bool), weights_fit=w,
                     starts=ok0.astype(np.int32))
        return fr.apply(report, None, None, at, progress=progress)
    stages = _stages(fr, st, opts, cand, w)
    first, _, _ = stages[0](_Search(best=None, steps=zero, starts=zero, ok0=ok0))
    found = _search(fr, stages, _Search(best=first, steps=zero, starts=zero, ok0=ok0),
                    lambda start, need: _refine_rounds(fr, setup, budgets, start, need, w))
    best, steps, starts, ok0 = found.best, found.steps, found.starts, found.ok0
    status = xp.where(ok0, best.status, cand.status)
    w_fit = w
    outliers = xp.zeros(w.shape, bool)
    if setup.robust is not None:
        good = status == Status.OK
        outliers = fr.apply(functools.partial(_outliers_batch, st), good, outliers, best)
        w_fit = xp.where(outliers, 0.0, w)
        plain = _refine_rounds(fr, st.plain, budgets, best, good, w_fit)
        steps = steps + xp.where(good, plain.steps, 0)
        best = fr.where(good, plain, best)
        status = xp.where(good, plain.status, status)
    at = _Solved(R=best.R, t=best.t, interior=best.interior, status=status, steps=steps,
                 planar=cand.planar, outliers=outliers, weights_fit=w_fit, starts=starts)
    return fr.apply(report, None, None, at, progress=progress)


@_compile.filter_jit
def _solve_traced(data: _FrameData, shared: _Shared, st: _Statics, opts, devices: tuple,
                  chunk: int) -> _Report:
    """The traced solve as one jitted function: under ``jax.grad`` or ``jax.jacfwd`` without
    an outer ``jit``, its trace, its derivative's trace and their compilations are cached per
    configuration and shape, so a second gradient costs the computation only (without it,
    every call traced the search again and compiled its loops anew: 18.8 s a call on one
    frame, 37 s at 10,000 frames)."""
    return _solve_frames(Frames(data, shared, traced=True, devices=devices, chunk=chunk), st,
                         opts)


# ------------------------------------------------------------------------- public entry point
def _geometry_host(points, vis, planar_tol):
    """Per-frame 0 general / 1 planar / 2 degenerate from the visible points (NumPy, on the
    host), computing each distinct visibility pattern once."""
    from .starts.dlt import COLLINEAR_TOL

    F, n = vis.shape
    if points.ndim == 2:
        # distinct visibility patterns: rows packed into bytes, sorted as one key each
        packed = np.ascontiguousarray(np.packbits(vis, axis=1))
        keys = packed.view(np.dtype((np.void, packed.shape[1]))).ravel()
        _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
        patterns = vis[first]
        P = np.broadcast_to(points, (len(patterns), n, 3))
    else:
        patterns, inverse, P = vis, np.arange(F), points
    w = patterns.astype(float)
    c = np.einsum("fn,fni->fi", w, P) / np.maximum(w.sum(1), 1)[:, None]
    A = (P - c[:, None]) * w[..., None]
    s = np.sqrt(np.clip(np.linalg.eigvalsh(np.einsum("fni,fnj->fij", A, A)), 0, None))[:, ::-1]
    s1 = np.maximum(s[:, 0], 1e-300)
    geo = np.where(s[:, 1] / s1 < COLLINEAR_TOL, 2, np.where(s[:, 2] / s1 < planar_tol, 1, 0))
    return geo[np.asarray(inverse).ravel()].astype(np.int32)


def resect(camera: Camera, object_points, image_points, visible=None, *,
           interior: str = "fixed", fix: Sequence[str] = (), robust: str | None = None,
           sigma_px: float | None = None, init=None,
           options: AdjustmentOptions | None = None, devices=None,
           progress=None) -> Resection:
    """Space resection of every frame of a video: exterior orientation and its precision.

    Args:
        camera: the :class:`~jaxresect.camera.Camera` (interior orientation and distortion).
        object_points: ``(n, 3)`` target coordinates (m) shared by all frames, or ``(F, n, 3)``.
        image_points: ``(F, n, 2)`` pixels (OpenCV convention), or ``(n, 2)`` for one frame;
            NaN marks a target not visible in that frame.
        visible: optional ``(F, n)`` boolean mask, combined with the NaNs.
        interior: ``"fixed"`` (default: the 6 exterior parameters) or ``"free"``
            (self-calibrating resection: also ``f, x0, y0``, the seeds' nine corrections).
        fix: names from ``PARAMETER_NAMES`` to hold at their approximate values (e.g.
            ``("x0", "y0")``).  Holding an angle fixed switches the rotation to omega-phi-kappa
            corrections (singular at phi = +-90 deg).
        robust: ``None``, ``"huber"`` or ``"cauchy"``: a robust loss for tracking blunders;
            points flagged as outliers are then dropped and the frame re-adjusted.
        sigma_px: a-priori pixel noise; the covariance then uses it instead of sigma0.
        init: optional approximate poses ``(rvecs, tvecs)``, each ``(F, 3)``, instead of the DLT.
        options: :class:`AdjustmentOptions`.
        devices: the JAX devices the chunks of frames are handed to in turn.  Default: every
            local device, each but the first taking chunks once its program is compiled for
            it (in the background, started by a stage of at least 16 chunks, 4,096 frames at
            the default ``chunk_size``; from the persistent cache in a later run) -- see
            :mod:`jaxresect._config` for how many CPU devices jaxresect asks JAX for; inside
            ``jax.jit``/``grad``, the first.  The result is the same whatever the devices.
        progress: a :data:`~jaxresect._progress.Progress` callback, called as
            ``progress("resect", frames reported, F)`` as the report's blocks finish (eager
            calls only).

    Returns:
        A :class:`Resection`.  One bad frame never changes another frame's answer.
    """
    return _resect(camera, object_points, image_points, visible, interior=interior, fix=fix,
                   robust=robust, sigma_px=sigma_px, init=init, options=options,
                   devices=devices, progress=progress)


def report_at(camera: Camera, object_points, image_points, visible, poses) -> Resection:
    """The :class:`Resection` report (pose, sigma0, covariances) at given poses ``(rvecs,
    tvecs)`` that are the per-frame minima of a plain (non-robust) adjustment of these
    observations -- e.g. an eager :func:`resect`'s answer, its outliers left out of
    ``visible``: no search, only the report, differentiable through the implicit function
    theorem at those minima (what :mod:`jaxresect._smooth_gradients` differentiates)."""
    return _resect(camera, object_points, image_points, visible, interior="fixed", fix=(),
                   robust=None, sigma_px=None, init=poses, options=None, devices=None,
                   progress=None, at_init=True)


def _resect(camera, object_points, image_points, visible, *, interior, fix, robust, sigma_px,
            init, options, devices, progress, at_init: bool = False) -> Resection:
    opts = AdjustmentOptions() if options is None else options
    if robust not in (None, "huber", "cauchy"):
        raise ValueError(f"argument 'robust': expected None, 'huber' or 'cauchy', got {robust!r}")
    require_x64("jaxresect.resect")
    ob = check_observations(camera, object_points, image_points, visible, sigma_px=sigma_px,
                            also=(init,))
    free, use_opk = _free_indices(interior, fix)
    # concrete inputs stay NumPy until each block is handed to the devices (no full-size JAX
    # copies of a long video); traced ones (jit / grad / vmap) stay JAX
    traced, xp = ob.traced, ob.xp
    X, x, vis = ob.points, ob.pixels, ob.visible
    F = ob.frames
    Xc = concrete(X)
    if init is not None:
        try:
            rv, tv = init
            rv = jnp.broadcast_to(jnp.asarray(rv, dtype=float), (F, 3))
            tv = jnp.broadcast_to(jnp.asarray(tv, dtype=float), (F, 3))
        except (TypeError, ValueError):
            raise ValueError("argument 'init': expected (rvecs, tvecs), each of shape (F, 3)") \
                from None
    visc = concrete(vis)
    if Xc is not None and visc is not None:
        geo = _geometry_host(Xc, visc, opts.planar_tol)
        mode = "general" if not np.any(geo == 1) else ("planar" if np.all(geo == 1) else "both")
    else:
        geo = np.zeros(F, np.int32)
        mode = "auto"
    # a traced distortion (differentiated: grad / jacfwd w.r.t. the coefficients) keeps the
    # distortion model even at zero, where its derivative is not zero
    distorted = camera.has_distortion
    setup = adj.Setup(free=free, opk=use_opk, distorted=distorted, robust=robust,
                      tol=float(opts.tol), max_steps=int(opts.max_steps))
    k = adj.Constants(f0=camera.fx, aspect=camera.fy / camera.fx, dist=camera.dist,
                      robust_scale=jnp.asarray(float(opts.robust_scale)))
    st = _Statics(setup=setup, mode=mode, has_init=init is not None, at_init=at_init,
                  planar_tol=float(opts.planar_tol),
                  outlier_threshold=float(opts.outlier_threshold),
                  outlier_min_px=float(opts.outlier_min_px),
                  fit_sigma_px=float(opts.fit_sigma_px), fit_quantile_z=float(opts.fit_z))
    chosen = devices is not None
    if not chosen:
        # eagerly, every local device in turn, each but the first once its program is ready
        # (on a CPU, one JAX device per core after jaxresect.configure(): two chunks then run
        # side by side, where one device's program keeps both cores only partly busy; see
        # docs/resection.md); traced, one
        devices = jax.local_devices()[:1] if traced else jax.local_devices()
    sig = None if sigma_px is None else jnp.asarray(sigma_px, dtype=float)
    # a concrete camera's matrix in NumPy (Camera.K's eager stacks cost ~3 ms a call)
    K = camera.K if traced else np.array(
        [[float(camera.fx), 0.0, float(camera.cx)], [0.0, float(camera.fy), float(camera.cy)],
         [0.0, 0.0, 1.0]])
    shared = _Shared(k=k, dist=camera.dist, K=K,
                     points=xp.asarray(X) if X.ndim == 2 else None, sigma_px=sig)
    # per-frame inputs: pixels (0 where not seen), photogrammetric observations relative to the
    # principal point (y up), visibility weights, geometry class, user starts
    x0 = xp.where(vis[..., None], x, 0.0)
    cx, cy = (camera.cx, camera.cy) if traced else (float(camera.cx), float(camera.cy))
    obs = xp.stack([x0[..., 0] - cx, cy - x0[..., 1]], -1)
    if init is not None:
        Ri, ti = so3_exp(rv), tv
        if not traced:
            Ri, ti = np.asarray(Ri), np.asarray(ti)
    else:
        Ri = ti = None
    data = _FrameData(points=None if X.ndim == 2 else X, pixels=x0, obs=obs,
                      weights=vis.astype(float), geometry=xp.asarray(geo), R_init=Ri, t_init=ti)
    chunk = opts.chunk_size or 256
    if traced:
        out = _solve_traced(data, shared, st, opts, tuple(devices), chunk)
    else:
        report = None if progress is None else (
            lambda done, total: progress("resect", done, total))
        out = _solve_frames(Frames(data, shared, traced=False, devices=devices, chunk=chunk,
                                   join_when_ready=not chosen), st, opts, progress=report)
    return out.resection(camera)
