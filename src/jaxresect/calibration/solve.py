"""``calibrate``: intrinsics from board corners seen in several views.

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
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import jax.numpy as jnp
import numpy as np

from .._runtime.config import require_x64
from ..camera import Camera
from .adjustment import adjust
from .model import Model
from .result import Calibration, RejectedView

__all__ = ["calibrate", "MIN_VIEWS", "MIN_CORNERS"]

MIN_VIEWS = 3
MIN_CORNERS = 6
BLUNDER_MIN_PX = 2.0


def _bucket(n: int, step: int = 8) -> int:
    return max(step, -(-n // step) * step)


def _check_views(object_points, image_points, view_names):
    if len(object_points) != len(image_points):
        raise ValueError(f"argument 'image_points': {len(image_points)} views, but "
                         f"'object_points' has {len(object_points)}")
    objs, imgs = [], []
    for v, (o, i) in enumerate(zip(object_points, image_points)):
        name = view_names[v]
        o = np.asarray(o, float).reshape(-1, 3)
        i = np.asarray(i, float).reshape(-1, 2)
        if o.shape[0] != i.shape[0]:
            raise ValueError(f"view {name}: {o.shape[0]} board points but {i.shape[0]} corners")
        if o.shape[0] < MIN_CORNERS:
            raise ValueError(f"view {name}: {o.shape[0]} corners, at least {MIN_CORNERS} needed")
        if not (np.all(np.isfinite(o)) and np.all(np.isfinite(i))):
            raise ValueError(f"view {name}: non-finite board points or corners")
        if np.any(np.abs(o[:, 2]) > 1e-9 * max(1.0, np.abs(o).max())):
            raise ValueError(f"view {name}: board points must lie on the plane Z = 0")
        sv = np.linalg.svd(o[:, :2] - o[:, :2].mean(0), compute_uv=False)
        if sv[1] <= 1e-9 * sv[0]:
            raise ValueError(f"view {name}: the corners lie on one line (no homography)")
        objs.append(o)
        imgs.append(i)
    return objs, imgs


def calibrate(object_points: Sequence[np.ndarray], image_points: Sequence[np.ndarray],
              image_size: tuple[int, int], *, fix_aspect: bool = False,
              zero_tangent: bool = False, rational: bool = False,
              reject: float | None = 3.0, blunder: float | None = 5.0, max_rounds: int = 5,
              view_names: Sequence[str] | None = None, max_steps: int = 100) -> Calibration:
    """Calibrate a camera from board corners.

    Args:
        object_points: per view, the board points ``(n_v, 3)`` (metres, on ``Z = 0``).
        image_points: per view, the detected corners ``(n_v, 2)`` (pixels), same order.
        image_size: ``(width, height)`` of the images.
        fix_aspect, zero_tangent, rational: see :class:`.model.Model`.
        reject: views whose RMS exceeds ``reject`` times the median view RMS are rejected
            (``None`` or 0: keep every view).
        blunder: corners whose residual norm exceeds ``blunder * sigma0`` (and 2 px) are left out
            (``None`` or 0: keep every corner).
        view_names: names for messages and the camera file (default ``view0 ...``).

    Returns a :class:`Calibration`.  Raises ``ValueError`` (one line) for bad input.

    **Derivatives.**  With traced board points or corners (:func:`jax.grad`,
    :func:`jax.jacfwd`, :func:`jax.jvp`) the intrinsics, their covariance and standard
    deviations, ``rms``, ``sigma0``, the per-view RMS and the board poses carry derivatives:
    the implicit function theorem at the adjustment's minimum, the rejected views and the
    blunders held (:mod:`.gradients`).
    """
    require_x64("jaxresect.calibrate")
    from .._eager_derivative import is_traced

    if is_traced(object_points, image_points):
        from .gradients import calibrate_traced

        return calibrate_traced(object_points, image_points, image_size, dict(
            fix_aspect=fix_aspect, zero_tangent=zero_tangent, rational=rational, reject=reject,
            blunder=blunder, max_rounds=max_rounds, view_names=view_names,
            max_steps=max_steps))
    n_views = len(image_points)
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
    if reject is not None and reject and not reject > 1:
        raise ValueError(f"argument 'reject': must be > 1 (times the median RMS), got {reject}")
    if blunder is not None and blunder and not blunder > 2:
        raise ValueError(f"argument 'blunder': must be > 2 (times sigma0), got {blunder}")
    objs, imgs = _check_views(object_points, image_points, names)

    # -- start: Zhang / initCameraMatrix2D and one PnP per view
    o32 = [o.astype(np.float32) for o in objs]
    i32 = [i.astype(np.float32).reshape(-1, 1, 2) for i in imgs]
    try:
        K0 = cv2.initCameraMatrix2D(o32, i32, (W, H), 1.0)
    except cv2.error as exc:
        raise ValueError(f"no initial camera matrix from these views ({exc.err})") from None
    if not (np.all(np.isfinite(K0)) and K0[0, 0] > 0 and K0[1, 1] > 0):
        raise ValueError("no initial camera matrix from these views (degenerate board poses: "
                         "tilt the board in more directions)")
    model = Model(fix_aspect=bool(fix_aspect), zero_tangent=bool(zero_tangent),
                  rational=bool(rational), aspect=float(K0[1, 1] / K0[0, 0]))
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

    # -- padded arrays: corners to a multiple of 8, views to a multiple of 8
    Vp, Np = _bucket(n_views), _bucket(max(o.shape[0] for o in objs))
    P = np.zeros((Vp, Np, 3))
    O = np.zeros((Vp, Np, 2))
    w = np.zeros((Vp, Np))
    for v in range(Vp):
        src = v if v < n_views else 0
        n = objs[src].shape[0]
        P[v, :] = objs[src][0]
        P[v, :n] = objs[src]
        O[v, :n] = imgs[src]
        w[v, :n] = 1.0 if v < n_views else 0.0
    poses = np.concatenate([poses0, np.repeat(poses0[:1], Vp - n_views, 0)])
    active = np.arange(Vp) < n_views
    z = model.pack(full0, scale)

    rejected: list[RejectedView] = []
    blunders: list[tuple[int, int]] = []
    last_rms = np.full(n_views, np.nan)
    rounds = 0
    while True:
        res = adjust(model, jnp.asarray(z), jnp.asarray(poses), jnp.asarray(P), jnp.asarray(O),
                     jnp.asarray(w), jnp.asarray(active), scale, length, max_steps=max_steps)
        z, poses = np.asarray(res.z), np.asarray(res.poses)
        r = np.asarray(res.residuals)
        counts = w.sum(1)
        view_rms = np.sqrt(np.sum(r ** 2, axis=(1, 2)) / np.maximum(counts, 1))[:n_views]
        used = active[:n_views]
        last_rms[used] = view_rms[used]
        rounds += 1
        if rounds > max_rounds or not (reject or blunder):
            break
        med = float(np.median(view_rms[used]))
        bad = used & (view_rms > reject * med) if reject else np.zeros(n_views, bool)
        if bad.any() and used.sum() - bad.sum() >= MIN_VIEWS:
            for v in np.flatnonzero(bad):
                rejected.append(RejectedView(int(v), names[v], float(view_rms[v]), reject * med))
            active[:n_views] &= ~bad
            continue
        if not blunder:
            break
        norm = np.sqrt(np.sum(r ** 2, -1)) * active[:, None]
        out = norm > max(blunder * float(res.sigma0), BLUNDER_MIN_PX)
        # never below MIN_CORNERS in a view
        out &= (counts - out.sum(1) >= MIN_CORNERS)[:, None]
        if not out.any():
            break
        blunders.extend((int(v), int(k)) for v, k in zip(*np.nonzero(out)))
        w[out] = 0.0

    used = active[:n_views]
    if not np.all(np.isfinite(z)) or not bool(res.converged):
        raise ValueError(f"the calibration did not converge in {max_steps} steps (views too "
                         "few or too alike: tilt the board, cover the image)")
    full = np.asarray(model.expand(jnp.asarray(z), scale))
    cov = model.full_covariance(np.asarray(res.cov_z), scale)
    dist = full[4:]
    camera = Camera(full[0], full[1], full[2], full[3], dist, W, H, n_dist=model.n_dist)
    counts = w.sum(1)
    n_used = int(counts[:n_views][used].sum())
    rms = float(np.sqrt(np.sum(r[:n_views][used] ** 2) / n_used))
    return Calibration(
        camera=camera, model=model, names=model.names, values=full, covariance=cov,
        std=np.sqrt(np.clip(np.diag(cov), 0, None)), rms=rms, sigma0=float(res.sigma0),
        view_names=tuple(names), per_view_rms=last_rms, used=used.copy(),
        rejected=tuple(rejected), blunders=tuple(blunders), rvecs=poses[:n_views, :3].copy(),
        tvecs=poses[:n_views, 3:] * length, image_points=tuple(imgs), object_points=tuple(objs),
        steps=int(res.steps), image_size=(W, H))
