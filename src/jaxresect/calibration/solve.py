"""``calibrate``: intrinsics from board corners seen in several views.

One solve in two parts, the rule of every solve that makes host decisions
(:mod:`jaxresect._runtime.decisions`):

**The decision step** (:func:`_rounds`, on the host):

1. Start: :func:`cv2.initCameraMatrix2D` (Zhang's closed form for the focal lengths from the
   views' homographies, the principal point at the image centre) and one
   :func:`cv2.solvePnP` (IPPE, the planar case) per view -- the start ``cv2.calibrateCamera``
   takes, up to its PnP method.
2. The JAX bundle adjustment of :mod:`.adjustment` (shared intrinsics, a pose per view).
3. Views whose RMS is far above the others (``reject`` times the median RMS) are taken out
   and the adjustment is repeated, until none is (at most ``max_rounds`` rounds, never below
   three views).  They are reported in :attr:`Calibration.rejected`.
4. Then single corners whose residual exceeds ``blunder`` times ``sigma0`` and at least
   ``BLUNDER_MIN_PX`` = 2 px (a blunder of the detector) are taken out and the adjustment
   repeated; they are listed in :attr:`Calibration.blunders`.  For Gaussian corner noise a
   5-sigma residual norm has probability 4e-6, but real corner errors have heavier tails (on
   OpenCV's sample photos 1 % of the corners lie beyond 5 sigma0, all below 1 px): the floor
   keeps those, so a calibration of good photos equals ``cv2.calibrateCamera``'s.

**The solve given those decisions** (:func:`_at_minimum`, JAX): the unknowns ``u = (z,
poses)`` at the adjustment's minimum carry its derivative -- the implicit function theorem,
``grad_u Phi(u, theta) = 0`` for the sum of squared reprojection errors ``Phi``
(:func:`jaxresect._numerics.implicit.at_minimum`, its Hessian the exact one, assembled per
view) -- and the intrinsics, their covariance (``sigma0^2`` times the intrinsics block of the
inverse normal matrix), ``sigma0``, the RMS and the board poses are computed from ``u``.  So
``calibrate`` is differentiable with respect to the board points and the corners
(``jax.grad``, ``jacfwd``, ``jvp``, ``hessian``), eagerly and inside ``jax.jit`` /
``jax.vmap``, the rejected views and the blunders held.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import cv2
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._numerics.implicit import at_minimum
from .._runtime import compile as _compile
from .._runtime.config import require_x64
from .._runtime.decisions import decide, values_of
from ..camera import Camera
from ..resection.adjustment import safe_sqrt
from .adjustment import BoardViews, adjust, normal_blocks, precision, residuals_all
from .model import Model, view_residuals
from .options import CalibrationOptions
from .result import Calibration, RejectedView

__all__ = ["calibrate", "MIN_VIEWS", "MIN_CORNERS"]

MIN_VIEWS = 3
MIN_CORNERS = 6
BLUNDER_MIN_PX = 2.0


def _bucket(n: int, step: int = 8) -> int:
    return max(step, -(-n // step) * step)


def _check_views(objs, imgs, view_names):
    """Each view's board points and corners (concrete), checked: one-line ``ValueError``
    naming the view."""
    for v, (o, i) in enumerate(zip(objs, imgs)):
        name = view_names[v]
        if not (np.all(np.isfinite(o)) and np.all(np.isfinite(i))):
            raise ValueError(f"view {name}: non-finite board points or corners")
        if np.any(np.abs(o[:, 2]) > 1e-9 * max(1.0, np.abs(o).max())):
            raise ValueError(f"view {name}: board points must lie on the plane Z = 0")
        sv = np.linalg.svd(o[:, :2] - o[:, :2].mean(0), compute_uv=False)
        if sv[1] <= 1e-9 * sv[0]:
            raise ValueError(f"view {name}: the corners lie on one line (no homography)")


class Rounds(eqx.Module):
    """The decisions of a calibration (padded views and corners): the adjustment's minimum,
    which views took part, which corners, and the units of the unknowns."""

    z: jax.Array
    """``(m,)`` the scaled free intrinsics at the minimum."""
    poses: jax.Array
    """``(V, 6)`` each view's ``(rvec, tvec / length)``."""
    active: jax.Array
    """``(V,)`` the views that took part (not padding, not rejected)."""
    weights: jax.Array
    """``(V, N)`` 1 for a corner used, 0 for padding or a blunder."""
    scale: jax.Array
    """The units of ``z`` (the start's focal length)."""
    length: jax.Array
    """The units of the board translations (the board's extent)."""
    last_rms: jax.Array
    """``(V,)`` each view's RMS in the last adjustment it took part in (px)."""
    rejected_round: jax.Array
    """``(V,)`` the order in which views were rejected (-1: not rejected)."""
    rejected_rms: jax.Array
    """``(V,)`` a rejected view's RMS and (:attr:`rejected_threshold`) the threshold it
    exceeded (px)."""
    rejected_threshold: jax.Array
    steps: jax.Array
    converged: jax.Array

    @classmethod
    def like(cls, m: int, V: int, N: int) -> Rounds:
        def s(*shape, dtype=np.float64):
            return jax.ShapeDtypeStruct(shape, dtype)
        return cls(z=s(m), poses=s(V, 6), active=s(V, dtype=bool), weights=s(V, N),
                   scale=s(), length=s(), last_rms=s(V), rejected_round=s(V, dtype=np.int32),
                   rejected_rms=s(V), rejected_threshold=s(V), steps=s(dtype=np.int32),
                   converged=s(dtype=bool))


def calibrate(object_points: Sequence, image_points: Sequence, image_size: tuple[int, int], *,
              options: CalibrationOptions | None = None,
              view_names: Sequence[str] | None = None) -> Calibration:
    """Calibrate a camera from board corners.

    Args:
        object_points: per view, the board points ``(n_v, 3)`` (metres, on ``Z = 0``).
        image_points: per view, the detected corners ``(n_v, 2)`` (pixels), same order.
        image_size: ``(width, height)`` of the images.
        options: :class:`CalibrationOptions` (which intrinsics are free, OpenCV's flags;
            the rejection rules; the adjustment's step budget).
        view_names: names for messages and the camera file (default ``view0 ...``).

    Returns a :class:`Calibration`.  Raises ``ValueError`` (one line) for bad input.

    **Derivatives.**  With traced board points or corners (``jax.grad``, ``jacfwd``,
    ``jvp``, ``hessian``; inside ``jax.jit`` and ``jax.vmap`` too) the intrinsics, their
    covariance and standard deviations, ``rms``, ``sigma0``, the per-view RMS and the board
    poses carry derivatives: the implicit function theorem at the adjustment's minimum, the
    rejected views and the blunders held (module docstring).
    """
    require_x64("jaxresect.calibration.calibrate")
    opts = CalibrationOptions() if options is None else options
    if not isinstance(opts, CalibrationOptions):
        raise ValueError(f"argument 'options': expected jaxresect.calibration."
                         f"CalibrationOptions, got {type(opts).__name__}")
    try:
        n_views = len(image_points)
        if len(object_points) != n_views:
            raise ValueError(f"argument 'image_points': {n_views} views, but 'object_points' "
                             f"has {len(object_points)}")
    except TypeError:
        raise ValueError("arguments 'object_points', 'image_points': expected one array per "
                         "view") from None
    names = [f"view{v}" for v in range(n_views)] if view_names is None else list(view_names)
    if len(names) != n_views:
        raise ValueError(f"argument 'view_names': {len(names)} names for {n_views} views")
    try:
        W, H = (int(v) for v in image_size)
    except (TypeError, ValueError):
        raise ValueError("argument 'image_size': expected (width, height)") from None
    if W <= 0 or H <= 0:
        raise ValueError(f"argument 'image_size': must be positive, got {image_size!r}")
    if n_views < MIN_VIEWS:
        raise ValueError(f"{n_views} views with a board; at least {MIN_VIEWS} are needed")
    objs = [jnp.reshape(jnp.asarray(o, float), (-1, 3)) for o in object_points]
    imgs = [jnp.reshape(jnp.asarray(i, float), (-1, 2)) for i in image_points]
    counts = [o.shape[0] for o in objs]
    for v, (o, i) in enumerate(zip(objs, imgs)):
        if o.shape[0] != i.shape[0]:
            raise ValueError(f"view {names[v]}: {o.shape[0]} board points but {i.shape[0]} "
                             f"corners")
        if o.shape[0] < MIN_CORNERS:
            raise ValueError(f"view {names[v]}: {o.shape[0]} corners, at least {MIN_CORNERS} "
                             f"needed")
    given = values_of((objs, imgs))
    if given is not None:
        _check_views(*given, names)
    model = Model(fix_aspect=opts.fix_aspect, zero_tangent=opts.zero_tangent,
                  rational=opts.rational)
    # padded arrays: corners to a multiple of 8, views to a multiple of 8 (calibrations of
    # similar size share one compiled solver); a padding view repeats the first
    Vp, Np = _bucket(n_views), _bucket(max(counts))
    P = jnp.stack([_pad(objs[v if v < n_views else 0], Np) for v in range(Vp)])
    O = jnp.stack([_pad(imgs[v if v < n_views else 0], Np) for v in range(Vp)])
    plan = _Plan(model=model, options=opts, counts=tuple(counts), size=(W, H),
                 names=tuple(names))
    rounds = decide(plan.rounds, Rounds.like(len(model.free), Vp, Np), P, O)
    out = _at_minimum(model, rounds, P, O)
    values = values_of(out)
    concrete = values is not None and values_of(rounds) is not None
    if concrete:
        out, rounds = values, values_of(rounds)
    used = rounds.active[:n_views]
    if concrete and not (np.all(np.isfinite(out["values"])) and bool(rounds.converged)):
        raise ValueError(f"the calibration did not converge in {opts.max_steps} steps (views too "
                         "few or too alike: tilt the board, cover the image)")
    v = out["values"]
    camera = Camera(v[0], v[1], v[2], v[3], v[4:], W, H, n_dist=model.n_dist)
    rejected, blunders = (), ()
    if concrete:
        order = np.argsort(np.where(rounds.rejected_round >= 0, rounds.rejected_round, Vp))
        rejected = tuple(RejectedView(int(k), names[k], float(rounds.rejected_rms[k]),
                                      float(rounds.rejected_threshold[k]))
                         for k in order if k < n_views and rounds.rejected_round[k] >= 0)
        wl = np.asarray(rounds.weights)
        blunders = tuple((int(k), int(c)) for k in range(n_views) for c in range(counts[k])
                         if wl[k, c] == 0)
    return Calibration(
        camera=camera, model=model, names=model.names, values=v, covariance=out["covariance"],
        std=out["std"], rms=float(out["rms"]) if concrete else out["rms"],
        sigma0=float(out["sigma0"]) if concrete else out["sigma0"], view_names=tuple(names),
        per_view_rms=out["per_view_rms"][:n_views], used=used, rejected=rejected,
        blunders=blunders, rvecs=out["rvecs"][:n_views], tvecs=out["tvecs"][:n_views],
        image_points=tuple(given[1]) if given is not None else tuple(imgs),
        object_points=tuple(given[0]) if given is not None else tuple(objs),
        steps=int(rounds.steps) if concrete else rounds.steps, image_size=(W, H))


def _pad(a, n: int):
    """``a (k, d)`` padded to ``n`` rows with its first row."""
    return jnp.concatenate([a, jnp.broadcast_to(a[:1], (n - a.shape[0],) + a.shape[1:])])


class _Plan:
    """The static choices of one calibration and its decision step (hashable)."""

    def __init__(self, *, model, options, counts, size, names):
        self.model, self.options, self.counts = model, options, counts
        self.size, self.names = size, names
        self._key = (model, options, counts, size, names)

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, _Plan) and self._key == other._key

    def rounds(self, P, O) -> Rounds:
        """The decision step (NumPy in, on the host): OpenCV's start, then the adjustment in
        rounds, rejected views and blunder corners taken out (module docstring)."""
        opts, model, counts, names = self.options, self.model, self.counts, self.names
        reject, blunder = opts.reject, opts.blunder
        n_views, (W, H) = len(counts), self.size
        Vp, Np = P.shape[:2]
        objs = [np.asarray(P[v, :c]) for v, c in enumerate(counts)]
        imgs = [np.asarray(O[v, :c]) for v, c in enumerate(counts)]
        # -- start: Zhang / initCameraMatrix2D and one PnP per view
        o32 = [o.astype(np.float32) for o in objs]
        i32 = [i.astype(np.float32).reshape(-1, 1, 2) for i in imgs]
        try:
            K0 = cv2.initCameraMatrix2D(o32, i32, (W, H), 1.0)
        except cv2.error as exc:
            raise ValueError(f"no initial camera matrix from these views ({exc.err})") from None
        if not (np.all(np.isfinite(K0)) and K0[0, 0] > 0 and K0[1, 1] > 0):
            raise ValueError("no initial camera matrix from these views (degenerate board "
                             "poses: tilt the board in more directions)")
        scale = float(K0[0, 0])
        length = float(max(np.ptp(np.concatenate(objs)[:, :2], axis=0).max(), 1e-9))
        full0 = np.zeros(model.n_full)
        full0[:4] = K0[0, 0], K0[1, 1], K0[0, 2], K0[1, 2]
        poses0 = np.zeros((n_views, 6))
        for v in range(n_views):
            ok, rv, tv = cv2.solvePnP(objs[v], imgs[v], K0, None, flags=cv2.SOLVEPNP_IPPE)
            if not ok or not np.all(np.isfinite(tv)):
                raise ValueError(f"view {names[v]}: no initial pose of the board")
            poses0[v] = np.r_[rv.ravel(), tv.ravel() / length]
        w = np.zeros((Vp, Np))
        for v, c in enumerate(counts):
            w[v, :c] = 1.0
        poses = np.concatenate([poses0, np.repeat(poses0[:1], Vp - n_views, 0)])
        active = np.arange(Vp) < n_views
        z = model.pack(full0, scale)
        last_rms = np.full(Vp, np.nan)
        order = np.full(Vp, -1, np.int32)
        rej_rms, rej_thr = np.full(Vp, np.nan), np.full(Vp, np.nan)
        n_rejected, rounds = 0, 0
        while True:
            views = BoardViews(points=jnp.asarray(P), observed=jnp.asarray(O),
                               weights=jnp.asarray(w), active=jnp.asarray(active),
                               scale=jnp.asarray(scale), length=jnp.asarray(length))
            res = adjust(model, jnp.asarray(z), jnp.asarray(poses), views,
                         max_steps=opts.max_steps)
            z, poses = np.asarray(res.z), np.asarray(res.poses)
            r = np.asarray(res.residuals)
            view_rms = np.sqrt(np.sum(r ** 2, axis=(1, 2)) / np.maximum(w.sum(1), 1))
            used = active[:n_views]
            last_rms[:n_views][used] = view_rms[:n_views][used]
            rounds += 1
            if rounds > opts.max_rounds or not (reject or blunder):
                break
            med = float(np.median(view_rms[:n_views][used]))
            bad = used & (view_rms[:n_views] > reject * med) if reject else \
                np.zeros(n_views, bool)
            if bad.any() and used.sum() - bad.sum() >= MIN_VIEWS:
                for v in np.flatnonzero(bad):
                    order[v], rej_rms[v], rej_thr[v] = n_rejected, view_rms[v], reject * med
                    n_rejected += 1
                active[:n_views] &= ~bad
                continue
            if not blunder:
                break
            norm = np.sqrt(np.sum(r ** 2, -1)) * active[:, None]
            out = norm > max(blunder * float(res.sigma0), BLUNDER_MIN_PX)
            # never below MIN_CORNERS in a view
            out &= (w.sum(1) - out.sum(1) >= MIN_CORNERS)[:, None]
            if not out.any():
                break
            w[out] = 0.0
        return Rounds(z=z, poses=poses, active=active, weights=w, scale=np.float64(scale),
                      length=np.float64(length), last_rms=last_rms, rejected_round=order,
                      rejected_rms=rej_rms, rejected_threshold=rej_thr,
                      steps=np.int32(res.steps), converged=np.bool_(res.converged))


def _hessian(model, z, poses, views: BoardViews):
    """The exact Hessian ``(m + 6 V, m + 6 V)`` of the summed squared reprojection errors in
    ``u = (z, poses)``, assembled from each view's ``(m + 6) x (m + 6)`` Hessian: a view's
    residuals depend on the shared ``z`` and its own pose only, so the pose blocks are block
    diagonal (second-derivative passes: 15 per view, where the whole problem's took 129 over
    every view, on 20 views with 9 intrinsics)."""
    m, V = z.shape[0], poses.shape[0]

    def view_cost(x, Pv, Ov, wv):
        r = view_residuals(model.expand(x[:m], views.scale), x[m:], Pv, Ov, wv, views.length)
        return 0.5 * jnp.sum(r * r)

    x = jnp.concatenate([jnp.broadcast_to(z, (V, m)), poses], 1)
    # (V, m + 6, m + 6)
    Hv = jax.vmap(jax.hessian(view_cost))(x, views.points, views.observed, views.used)
    Hzz = Hv[:, :m, :m].sum(0)
    Hzp = jnp.transpose(Hv[:, :m, m:], (1, 0, 2)).reshape(m, 6 * V)
    Hpp = jnp.einsum("vij,vw->viwj", Hv[:, m:, m:], jnp.eye(V)).reshape(6 * V, 6 * V)
    return jnp.block([[Hzz, Hzp], [Hzp.T, Hpp]])


def _split(u, m, V):
    return u[:m], u[m:].reshape(V, 6)


def _gradient(model, m, V, u, theta):
    """The gradient of the summed squared reprojection errors in ``u``; zero in the poses of
    the views that took no part (their rows of the theorem are the identity's)."""
    g = jax.grad(lambda uu: 0.5 * jnp.sum(residuals_all(model, *_split(uu, m, V), theta)
                                          ** 2))(u)
    fixed = jnp.concatenate([jnp.zeros(m, bool), jnp.repeat(~theta.active, 6)])
    return jnp.where(fixed, 0.0, g)


def _solve(model, m, V, u, theta, b):
    """``H^-1 b`` with ``H`` the exact Hessian (:func:`_hessian`), the inactive views' pose
    rows replaced by the identity's."""
    z, poses = _split(u, m, V)
    H = _hessian(model, z, poses, theta)
    fixed = jnp.concatenate([jnp.zeros(m, bool), jnp.repeat(~theta.active, 6)])
    H = jnp.where(fixed[:, None] | fixed[None, :], 0.0, H) + jnp.diag(fixed.astype(H.dtype))
    return jnp.linalg.solve(H, jnp.where(fixed, 0.0, b))


@functools.partial(_compile.jit, static_argnums=(0,))
def _at_minimum(model: Model, rounds: Rounds, P, O) -> dict:
    """The calibration's outputs at the decided minimum, carrying its derivative with respect
    to the board points ``P`` and the corners ``O`` (module docstring)."""
    m, V = rounds.z.shape[0], rounds.poses.shape[0]
    w, active = rounds.weights, rounds.active
    scale, length = rounds.scale, rounds.length
    theta = BoardViews(points=P, observed=O, weights=w, active=active, scale=scale,
                       length=length)
    u = at_minimum(functools.partial(_gradient, model, m, V),
                   functools.partial(_solve, model, m, V),
                   jnp.concatenate([rounds.z, rounds.poses.ravel()]), theta)
    z, poses = _split(u, m, V)
    # what adjust() reports at its minimum, as functions of u and the corners
    r, U, Wb, Vb, _, _ = normal_blocks(model, z, poses, theta)
    cov_z, sigma0 = precision(r, U, Wb, Vb, theta.used, active)
    r2 = jnp.sum(r * r, axis=(1, 2))
    rows = jnp.concatenate([jnp.full(4, scale), jnp.ones(model.n_full - 4)])
    A = rows[:, None] * jnp.asarray(model.design(1.0))
    cov = A @ cov_z @ A.T
    counts = jnp.sum(w, 1)
    rms = jnp.sqrt(jnp.sum(jnp.where(active, r2, 0.0)) / jnp.sum(jnp.where(active, counts, 0.0)))
    view_rms = jnp.sqrt(r2 / jnp.maximum(counts, 1))
    per_view = jnp.where(active, view_rms, rounds.last_rms)
    return {"values": model.expand(z, scale), "covariance": cov,
            "std": safe_sqrt(jnp.diagonal(cov)), "rms": rms, "sigma0": sigma0,
            "per_view_rms": per_view, "rvecs": poses[:, :3], "tvecs": poses[:, 3:] * length}
