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
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from . import _adjustment as adj
from ._validate import concrete
from .camera import Camera
from .collinearity import PARAMETER_NAMES
from .dlt import PLANAR_TOL, initial_pose_kernel
from .motion import Motion, relative_motion
from .rotations import FLIP_YZ, so3_exp, so3_log
from .status import Status

__all__ = ["AdjustmentOptions", "Resection", "resect"]


class AdjustmentOptions(eqx.Module):
    """Options of the per-frame adjustment (all static: each distinct set compiles once)."""

    tol: float = eqx.field(static=True, default=3e-3)
    """Termination tolerance in pixels: Levenberg-Marquardt stops when its last accepted step
    moved every unknown (scaled to pixels) and every residual by less than this."""
    max_steps: int = eqx.field(static=True, default=100)
    """Iteration limit per frame; a frame that reaches it gets ``Status.NO_CONVERGENCE``."""
    chunk_size: int | None = eqx.field(static=True, default=1024)
    """Frames solved together (``lax.map`` over chunks of a ``vmap``); a slow frame holds up
    only its chunk.  ``None`` solves all frames in one batch."""
    block_size: int = eqx.field(static=True, default=65536)
    """Frames handed to the devices per call: a long video is solved block by block, so the
    working memory does not grow with its length (and a progress callback can report)."""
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
    """Re-solve, from further starts — OpenCV's SQPnP, EPnP and ITERATIVE, or SQPnP and IPPE
    for planar targets — the frames a careful user would not trust: the DLT start failed (no
    convergence, targets behind the camera, a singular adjustment), the pose is ambiguous
    (rotation standard deviation above ``retry_sigma_deg``), the frame fits much worse than
    the others (``retry_sigma0_ratio``), or the targets are planar (two-fold ambiguity); keep
    whichever adjustment ends at the lower cost.  Only for concrete (not traced) inputs;
    costs nothing when no frame qualifies."""
    retry_sigma_deg: float = eqx.field(static=True, default=2.0)
    """Rotation standard deviation (degrees) above which a frame's pose counts as ambiguous."""
    retry_sigma0_ratio: float = eqx.field(static=True, default=1.5)
    """A frame whose sigma0 exceeds this multiple of the median sigma0 of the valid frames is
    retried too (a wrong local minimum fits worse than the noise)."""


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
        iterations: ``(F,)`` Levenberg-Marquardt steps taken.
        planar: ``(F,)`` whether the frame was initialised as planar.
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
    camera: Camera

    @property
    def valid(self) -> Bool[Array, " F"]:
        return self.status == Status.OK

    def to_opencv(self):
        """``(rvecs, tvecs)``, each ``(F, 3)``: object -> camera, as ``cv2.solvePnP`` returns."""
        return _log_batch(self.R), self.t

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
    def sigmas(self) -> Float[Array, "F 9"]:
        """Standard deviations of :attr:`parameters`."""
        return jnp.sqrt(jnp.clip(jnp.diagonal(self.covariance, axis1=-2, axis2=-1), 0.0))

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
        rvec, tvec = np.asarray(_log_batch(self.R)), np.asarray(self.t)
        p = np.asarray(self.parameters)
        cols = {"status": np.asarray(self.status).astype(int), "rms_px": np.asarray(self.rms_px)}
        for i, c in enumerate("xyz"):
            cols[f"rvec_{c}"] = rvec[:, i]
        for i, c in enumerate("xyz"):
            cols[f"tvec_{c}"] = tvec[:, i]
        cols.update(motion.columns())
        for i, name in enumerate(PARAMETER_NAMES):
            cols[name] = np.degrees(p[:, i]) if name in adj.ANGLES else p[:, i]
        cols["n_points"] = np.asarray(self.n_points).astype(int)
        cols["sigma0"] = np.asarray(self.sigma0)
        cols["iterations"] = np.asarray(self.iterations).astype(int)
        return cols


_log_batch = jax.jit(so3_log)


# ------------------------------------------------------------------------- the batched solve
def _frame_from_pose(R0, t0, pts, obs, w):
    M0 = FLIP_YZ @ R0
    X00 = -R0.T @ t0
    wsum = jnp.maximum(jnp.sum(w), 1.0)
    depth = jnp.sum(w * (pts @ R0[2] + t0[2])) / wsum
    depth = jnp.where(jnp.isfinite(depth) & (depth > 0), depth, 1.0)
    return adj.Frame(points=pts, observed=obs, weights=w, M0=M0, X00=X00, depth=depth)


def _one_frame(setup, k, opts, mode, has_init, sigma_px, dist, K, pts, obs_px, obs, w, Ri, ti,
               geo):
    """Everything for one frame: start, candidates, adjustment, outliers, precision."""
    n = pts.shape[0]
    if has_init:
        R0, t0 = Ri, ti
        planar = geo == 1
        n_vis = jnp.sum(w)
        st0 = jnp.where(n_vis < 3, Status.TOO_FEW_POINTS, Status.OK).astype(jnp.int32)
    else:
        R0, t0, st0, planar = initial_pose_kernel(
            dist, K, pts, obs_px, w, opts.planar_tol, setup.distorted, "normal",
            geometry=None if mode == "auto" else geo,
            branches="both" if mode == "auto" else mode)
    R0 = jax.lax.stop_gradient(R0)
    t0 = jax.lax.stop_gradient(t0)

    plain = dataclasses.replace(setup, robust=None)

    def run(R_start, t_start, weights, robust=True):
        frame = _frame_from_pose(R_start, t_start, pts, obs, weights)
        return frame, adj.solve(setup if robust else plain, frame, k)

    frame, sol = run(R0, t0, w)
    if mode != "general":
        R1, t1 = jax.lax.stop_gradient(adj.planar_flip(R0, t0, pts, w))
        frame1, sol1 = run(R1, t1, w)
        take1 = planar & (sol1.status == Status.OK) & (
            (sol1.cost < sol.cost) | (sol.status != Status.OK))
        frame = jax.tree_util.tree_map(lambda a, b: jnp.where(take1, b, a), frame, frame1)
        sol = jax.tree_util.tree_map(lambda a, b: jnp.where(take1, b, a), sol, sol1)

    # outliers: residual norms against a robust scale (Rayleigh median of 2D residual norms)
    r, J = adj.linearise(plain, sol.y, frame, k)
    res2 = r.reshape(2, n).T
    norms = jnp.sqrt(jnp.sum(res2 * res2, -1))
    scale = jnp.nanmedian(jnp.where(w > 0, norms, jnp.nan)) / 1.1774
    outliers = (w > 0) & (norms > jnp.maximum(opts.outlier_threshold * scale,
                                               opts.outlier_min_px))
    res_all = res2
    if setup.robust is not None:
        w_all, w = w, w * (~outliers)
        R_s, t_s = adj.pose_opencv(setup, sol.y, frame, k)
        frame, sol2 = run(R_s, t_s, w, robust=False)
        sol = eqx.tree_at(lambda z: z.steps, sol2, sol.steps + sol2.steps)
        r, J = adj.linearise(plain, sol.y, frame, k)
        # residuals of every visible target, the rejected outliers included
        res_all = adj.residuals(plain, sol.y, eqx.tree_at(lambda z: z.weights, frame, w_all),
                                k).reshape(2, n).T
        res2 = r.reshape(2, n).T
    else:
        w_all = w
    cov_y, sigma0, redundancy, ok, gn_step = adj.precision(J, r, w, sigma_px)
    # Levenberg-Marquardt can run out of steps at the rounding floor when asked for a tolerance
    # below it (every further step is rejected as noise): a frame whose Gauss-Newton step is
    # already below max(tol, 1e-6 px) is converged whatever the iteration count says.
    stationary = gn_step <= max(setup.tol, 1e-6)
    sol = eqx.tree_at(lambda z: z.status, sol, jnp.where(
        (sol.status == Status.NO_CONVERGENCE) & stationary, Status.OK, sol.status).astype(
        jnp.int32))
    R, t = adj.pose_opencv(setup, sol.y, frame, k)
    p9, G = adj.parameters_jacobian(setup, sol.y, frame, k)
    E = adj.pose_tangent_jacobian(setup, sol.y, frame, k)
    n_vis = jnp.sum(w)
    need = (len(setup.free) + 1) // 2 + 1  # at least one redundant observation
    status = jnp.where(st0 != Status.OK, st0, sol.status)
    status = jnp.where((status == Status.OK) & ~adj.depth_ok(setup, sol.y, frame, k),
                       Status.BEHIND_CAMERA, status)
    status = jnp.where((status == Status.OK) & (n_vis < need),
                       jnp.where(jnp.sum(outliers) > 0, Status.TOO_MANY_OUTLIERS,
                                 Status.TOO_FEW_POINTS), status)
    status = jnp.where((status == Status.OK) & ~ok, Status.DEGENERATE_GEOMETRY, status)
    # observed - model in image pixels: (du, dv) = (dx_pg, -dy_pg)
    res_px = jnp.where(w_all[:, None] > 0, jnp.stack([res_all[:, 0], -res_all[:, 1]], -1),
                       jnp.nan)
    res_pg = res2
    rms = jnp.sqrt(jnp.sum(jnp.where(w > 0, jnp.sum(res_pg ** 2, -1), 0.0)) /
                   jnp.maximum(n_vis, 1.0))
    # covariance of the nine parameters (zeros for the fixed ones), and of the OpenCV tangent
    cov9 = G @ cov_y @ G.T
    cov_eps = E @ cov_y @ E.T
    return dict(R=R, t=t, status=status.astype(jnp.int32), rms_px=rms, sigma0=sigma0,
                redundancy=redundancy, residuals=res_px, outliers=outliers,
                n_points=n_vis.astype(jnp.int32), parameters=p9, covariance=cov9,
                pose_covariance=cov_eps, iterations=sol.steps, planar=planar)


def _resect_local(setup, k, opts, mode, has_init, sigma_px, dist, K, shared_points, pts,
                  obs_px, obs, w, Ri, ti, geo):
    """All frames of one device: ``lax.map`` over chunks of a ``vmap`` of :func:`_one_frame`."""
    def body(xs):
        p, o_px, o, wi, r, tt, g = xs
        p = shared_points if p is None else p
        return _one_frame(setup, k, opts, mode, has_init, sigma_px, dist, K, p, o_px, o, wi,
                          r, tt, g)

    xs = (pts, obs_px, obs, w, Ri, ti, geo)
    if opts.chunk_size is None or opts.chunk_size >= obs.shape[0]:
        return jax.vmap(body)(xs)
    return jax.lax.map(body, xs, batch_size=opts.chunk_size)


_resect_batch = eqx.filter_jit(_resect_local)


@eqx.filter_jit
def _resect_sharded(mesh, setup, k, opts, mode, has_init, sigma_px, dist, K, shared_points,
                    pts, obs_px, obs, w, Ri, ti, geo):
    """:func:`_resect_local` with the frame axis sharded over the devices of ``mesh``: each
    device solves its own frames (no communication; the answer does not depend on the number
    of devices)."""
    from jax.sharding import PartitionSpec as P

    frames, rep = P("frames"), P()

    def local(k, dist, K, shared_points, pts, obs_px, obs, w, Ri, ti, geo):
        return _resect_local(setup, k, opts, mode, has_init, sigma_px, dist, K, shared_points,
                             pts, obs_px, obs, w, Ri, ti, geo)

    in_specs = (rep, rep, rep, None if shared_points is None else rep,
                None if pts is None else frames, frames, frames, frames, frames, frames, frames)
    fn = jax.shard_map(local, mesh=mesh, in_specs=in_specs, out_specs=frames, check_vma=False)
    return fn(k, dist, K, shared_points, pts, obs_px, obs, w, Ri, ti, geo)


def _bucket(F: int, chunk: int | None, n_dev: int) -> int:
    """Padded frame count: a power of two up to one chunk per device, then a whole number of
    chunks per device, so that calls with similar sizes share one compiled solver and
    ``lax.map`` needs no remainder (which would compile the solver twice)."""
    per_dev = -(-F // n_dev)
    if chunk is None or per_dev <= chunk:
        size = 1 << max(per_dev - 1, 0).bit_length()
        if chunk is not None:
            size = min(size, chunk)
        size = max(size, per_dev)
    else:
        size = -(-per_dev // chunk) * chunk
    return size * n_dev


def _run(devices, setup, k, opts, mode, has_init, sigma_px, dist, K, shared, pts, obs_px, obs,
         w, Ri, ti, geo):
    """Solve on one device, or shard the frames over several; frames are padded (weight 0,
    status ``TOO_FEW_POINTS``, dropped afterwards) to a bucketed size (see :func:`_bucket`)."""
    if devices is None:
        devices = jax.local_devices()
    devices = list(devices)
    if not devices:
        raise ValueError("argument 'devices': no device given")
    F = obs.shape[0]
    n_dev = len(devices)
    pad = _bucket(F, opts.chunk_size, n_dev) - F

    def padded(a):
        if a is None or pad == 0:
            return a
        return jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)], axis=0)

    w_p = padded(w)
    if pad:
        w_p = w_p.at[F:].set(0.0)
    args = (padded(pts), padded(obs_px), padded(obs), w_p, padded(Ri), padded(ti), padded(geo))
    if n_dev == 1:
        with jax.default_device(devices[0]):
            out = _resect_batch(setup, k, opts, mode, has_init, sigma_px, dist, K, shared, *args)
    else:
        from jax.sharding import Mesh

        mesh = Mesh(np.array(devices), ("frames",))
        out = _resect_sharded(mesh, setup, k, opts, mode, has_init, sigma_px, dist, K, shared,
                              *args)
    if pad == 0:
        return out

    def first(a):
        if isinstance(a, jax.core.Tracer):
            return a[:F]
        # concrete: slice on the host (an eager slice of a sharded array is one gather per
        # field, ~2 ms each)
        return np.asarray(a)[:F]

    return jax.tree_util.tree_map(first, out)


# ------------------------------------------------------------------------- public entry point
def _geometry_host(points, vis, planar_tol):
    """Per-frame 0 general / 1 planar / 2 degenerate from the visible points (NumPy, on the
    host), computing each distinct visibility pattern once."""
    from .dlt import COLLINEAR_TOL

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
        devices: the JAX devices to shard the frames over (default: all local devices; see
            :mod:`jaxresect._config` for how many CPU devices jaxresect asks JAX for; inside
            ``jax.jit``/``grad``, one device).  The result is the same whatever the number of
            devices.

    Returns:
        A :class:`Resection`.  One bad frame never changes another frame's answer.
    """
    opts = AdjustmentOptions() if options is None else options
    if not isinstance(camera, Camera):
        raise ValueError(f"argument 'camera': expected a jaxresect.Camera, got "
                         f"{type(camera).__name__}")
    if robust not in (None, "huber", "cauchy"):
        raise ValueError(f"argument 'robust': expected None, 'huber' or 'cauchy', got {robust!r}")
    free, use_opk = _free_indices(interior, fix)
    traced = any(isinstance(a, jax.core.Tracer) for a in
                 jax.tree_util.tree_leaves((object_points, image_points, camera, visible, init)))
    # concrete inputs stay NumPy until each block is handed to the devices (no full-size JAX
    # copies of a long video); traced ones (jit / grad / vmap) stay JAX
    xp = jnp if traced else np
    X = xp.asarray(object_points, dtype=float)
    x = xp.asarray(image_points, dtype=float)
    if X.ndim not in (2, 3) or X.shape[-1] != 3:
        raise ValueError(f"argument 'object_points': expected shape (n, 3) or (F, n, 3), got "
                         f"{X.shape}")
    if x.ndim == 2:
        x = x[None]
    if x.ndim != 3 or x.shape[-1] != 2:
        raise ValueError(f"argument 'image_points': expected shape (F, n, 2) or (n, 2), got "
                         f"{x.shape}")
    F, n = x.shape[:2]
    if X.shape[-2] != n or (X.ndim == 3 and X.shape[0] != F):
        raise ValueError(f"argument 'object_points': shape {X.shape} does not match "
                         f"image_points {x.shape} (expected ({n}, 3) or ({F}, {n}, 3))")
    vis = xp.all(xp.isfinite(x), -1)
    if visible is not None:
        v = xp.asarray(visible)
        if v.dtype != bool or v.shape not in ((F, n), (n,)):
            raise ValueError(f"argument 'visible': expected a boolean array of shape {(F, n)}")
        vis = vis & xp.broadcast_to(v, (F, n))
    Xc = concrete(X)
    if Xc is not None and not np.all(np.isfinite(Xc)):
        bad = np.argwhere(~np.isfinite(Xc))[0]
        raise ValueError(f"argument 'object_points': non-finite value at index "
                         f"{tuple(int(i) for i in bad)}")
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
    distorted = camera.has_distortion if concrete(camera.dist) is not None else True
    setup = adj.Setup(free=free, opk=use_opk, distorted=distorted, robust=robust,
                      tol=float(opts.tol), max_steps=int(opts.max_steps))
    k = adj.Constants(f0=camera.fx, aspect=camera.fy / camera.fx, dist=camera.dist,
                      robust_scale=jnp.asarray(float(opts.robust_scale)))
    shared = jnp.asarray(X) if X.ndim == 2 else None
    if devices is None and traced:
        # inside jit / grad / vmap: one device (differentiating through shard_map around
        # optimistix's solve is not supported by this JAX)
        devices = jax.local_devices()[:1]

    def block_inputs(sl):
        xb = jnp.asarray(x[sl])
        vb = jnp.asarray(vis[sl])
        x0 = jnp.where(vb[..., None], xb, 0.0)
        # photogrammetric observations relative to the principal point, y up
        obs = jnp.stack([x0[..., 0] - camera.cx, camera.cy - x0[..., 1]], -1)
        m = xb.shape[0]
        if init is not None:
            Ri, ti = so3_exp(rv[sl]), tv[sl]
        else:
            Ri, ti = jnp.broadcast_to(jnp.eye(3), (m, 3, 3)), jnp.zeros((m, 3))
        pts = None if X.ndim == 2 else jnp.asarray(X[sl])
        return pts, x0, obs, vb.astype(float), Ri, ti, jnp.asarray(geo[sl])

    block = max(int(opts.block_size), 1)
    out = None
    for start in range(0, F, block):
        sl = slice(start, min(start + block, F))
        part = _run(devices, setup, k, opts, mode, init is not None, sigma_px, camera.dist,
                    camera.K, shared, *block_inputs(sl))
        if F <= block:
            out = part
        else:  # fill host buffers block by block: memory = the result + one block
            if out is None:
                out = {key: np.empty((F,) + np.shape(a)[1:], np.asarray(a).dtype)
                       for key, a in part.items()}
            for key, a in part.items():
                out[key][sl] = np.asarray(a)
            del part
        if progress is not None:
            progress(sl.stop, F)
    if opts.retry and not traced and init is None:
        out = _retry_ambiguous(out, camera, X, x, vis, geo, opts, sigma_px, devices, setup, k,
                               shared, mode)
    if F > block or not isinstance(next(iter(out.values())), jax.Array):
        out = {key: jnp.asarray(out.pop(key)) for key in list(out)}
    return Resection(camera=camera, **out)


def _retry_ambiguous(out, camera, X, x, vis, geo, opts, sigma_px, devices, setup, k, shared,
                     mode):
    """Second pass over the frames a careful user would not trust (see
    ``AdjustmentOptions.retry``): adjust them again from OpenCV's starts (SQPnP, EPnP and
    ITERATIVE; SQPnP and IPPE's best solution for planar targets, each taken to the bottom of
    its basin by ``cv2.solvePnPRefineLM``) and keep the lower-cost valid adjustment of each
    frame."""
    import cv2

    status = np.asarray(out["status"])
    retry_codes = (Status.NO_CONVERGENCE, Status.BEHIND_CAMERA, Status.DEGENERATE_GEOMETRY)
    need = np.isin(status, retry_codes) & (geo != 2)
    ok = status == Status.OK
    if np.any(ok):
        # ambiguous poses (local minima exist where the rotation is poorly determined), and
        # frames fitting much worse than the video's typical frame (a wrong minimum)
        pc = np.asarray(out["pose_covariance"])[:, :3, :3]
        ev = np.linalg.eigvalsh(np.where(np.isfinite(pc), pc, 0.0))[:, -1]
        sig = np.degrees(np.sqrt(np.clip(ev, 0.0, None)))
        s0 = np.asarray(out["sigma0"])
        need |= ok & ((sig > opts.retry_sigma_deg) |
                      (s0 > opts.retry_sigma0_ratio * np.median(s0[ok])))
    # planar targets: the two-fold ambiguity is resolved exactly by IPPE's two solutions
    need |= (geo == 1) & np.isin(status, (Status.OK,) + retry_codes)
    idx = np.flatnonzero(need)
    if idx.size == 0:
        return out
    Kc = np.asarray(camera.K, dtype=np.float64)
    dist = camera.dist_opencv()
    flags = [cv2.SOLVEPNP_SQPNP, cv2.SOLVEPNP_EPNP, cv2.SOLVEPNP_ITERATIVE, cv2.SOLVEPNP_IPPE]
    cost = np.where(status == Status.OK, np.asarray(out["rms_px"]) ** 2 *
                    np.asarray(out["n_points"]), np.inf)
    rows, rv, tv = [], [], []
    for flag in flags:
        for i in idx:
            if (flag == cv2.SOLVEPNP_IPPE) != (geo[i] == 1) and flag != cv2.SOLVEPNP_SQPNP:
                continue  # planar frames: SQPnP and IPPE; the others: SQPnP, EPnP, ITERATIVE
            v = np.asarray(vis[i])
            Xi = np.asarray(X if X.ndim == 2 else X[i], np.float64)[v]
            xi = np.asarray(x[i], np.float64)[v]
            if len(xi) < 4:
                continue
            try:
                ok, r, t = cv2.solvePnP(Xi, xi, Kc, dist, flags=flag)
                if ok:  # start from the bottom of that start's basin
                    r, t = cv2.solvePnPRefineLM(Xi, xi, Kc, dist, r, t)
            except cv2.error:
                ok = False
            if ok and np.all(np.isfinite(r)) and np.all(np.isfinite(t)):
                rows.append(i)
                rv.append(np.ravel(r))
                tv.append(np.ravel(t))
    if not rows:
        return out
    # every start of every frame in one batch (one compiled solver, one call)
    rows = np.asarray(rows)
    sub = jnp.asarray(np.asarray(x)[rows])
    vb = jnp.asarray(np.asarray(vis)[rows])
    x0 = jnp.where(vb[..., None], sub, 0.0)
    obs = jnp.stack([x0[..., 0] - camera.cx, camera.cy - x0[..., 1]], -1)
    pts = None if X.ndim == 2 else jnp.asarray(np.asarray(X)[rows])
    part = _run(devices, setup, k, opts, mode, True, sigma_px, camera.dist, camera.K,
                shared, pts, x0, obs, vb.astype(float), so3_exp(jnp.asarray(np.stack(rv))),
                jnp.asarray(np.stack(tv)), jnp.asarray(geo[rows]))
    part = {key: np.asarray(a) for key, a in part.items()}
    c_new = np.where(part["status"] == Status.OK, part["rms_px"] ** 2 * part["n_points"],
                     np.inf)
    best = {}
    for j, i in enumerate(rows):
        if c_new[j] < cost[i] * (1 - 1e-12):
            best[i] = j
            cost[i] = c_new[j]
    if best:
        take_i = np.fromiter(best.keys(), int)
        take_j = np.fromiter(best.values(), int)
        for key, a in list(out.items()):
            if isinstance(a, np.ndarray) and a.flags.writeable:
                a[take_i] = part[key][take_j]     # the long video's host buffers, in place
            else:  # on the device: no host round trip of the whole result
                out[key] = jnp.asarray(a).at[take_i].set(jnp.asarray(part[key][take_j]))
    return out
