"""Derivatives of :func:`jaxresect.calibration.calibrate` with respect to its corners.

``calibrate`` makes discrete choices on the host (the start from OpenCV, the rejected views,
the blunder corners), so a call whose board points or image corners are traced
(:func:`jax.grad`, :func:`jax.jacfwd`, :func:`jax.jvp`) goes through one
:func:`jax.custom_jvp`, as :mod:`jaxresect._smooth_gradients` does for the smoother:

* the **answer** is the eager call's, on the inputs' values;
* the **tangent** is the implicit function theorem at the bundle adjustment's minimum, with
  the host's choices held: the unknowns ``u = (z, poses)`` (free intrinsics, one pose per used
  view) satisfy ``grad_u Phi(u, theta) = 0`` for the sum of squared reprojection errors
  ``Phi``, so ``du = -H^-1 d(grad_u Phi)`` with ``H`` its exact Hessian.  Written as one
  Newton step from ``u*`` whose primal change is removed, so the value stays the eager
  call's; then the intrinsics, their covariance and standard deviations (``sigma0^2`` times
  the intrinsics block of the inverse normal matrix), ``sigma0``, the RMS and the board poses
  are computed from ``u`` in JAX.

Not under :func:`jax.jit` or :func:`jax.vmap` (the choices need the inputs' values).
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._eager_derivative import at_eager_answer
from .._runtime import compile as _compile
from ..camera import Camera
from ..resection.adjustment import safe_sqrt
from .adjustment import _residuals_all, normal_blocks, precision
from .model import view_residuals

__all__ = ["calibrate_traced"]

_FIELDS = ("values", "covariance", "std", "rms", "sigma0", "per_view_rms", "rvecs", "tvecs")

_NOT_EAGER = ("jaxresect.calibration.calibrate: derivatives are taken at the eager solution, "
              "outside jax.jit and jax.vmap (its rejected views and blunders are host "
              "decisions); call jax.grad / jax.jacfwd / jax.jvp on it directly")


def calibrate_traced(object_points, image_points, image_size, kw: dict):
    """:func:`~jaxresect.calibration.calibrate` (keyword arguments ``kw``) on traced corners."""
    from .solve import calibrate

    theta = (list(object_points), list(image_points))

    def host(values):
        objs, imgs = values
        return calibrate([np.asarray(o, float) for o in objs],
                         [np.asarray(i, float) for i in imgs], image_size, **kw)

    def tangent(cal, values, dvalues):
        return _tangent(values, dvalues, *_held(cal))

    cal, out = at_eager_answer(theta, host, None, _FIELDS, _NOT_EAGER, tangent=tangent)
    v = out["values"]
    W, H = cal.image_size
    camera = Camera(v[0], v[1], v[2], v[3], v[4:], W, H, n_dist=cal.model.n_dist)
    return dataclasses.replace(cal, camera=camera, **out)


def _layout(cal, n_views: int):
    """Corner weights ``(V, N)`` (0: padding or a blunder) and the corner counts."""
    counts = [len(p) for p in cal.image_points]
    N = max(counts)
    w = np.zeros((n_views, N))
    for v, c in enumerate(counts):
        w[v, :c] = 1.0
    for v, k in cal.blunders:
        w[v, k] = 0.0
    return w, N


def _padded(arrays, N):
    return jnp.stack([jnp.concatenate([a, jnp.broadcast_to(a[:1], (N - a.shape[0],) + a.shape[1:])])
                      for a in arrays])


class _Held(eqx.Module):
    """The eager minimum (arrays: a new call with new values reuses the compiled program)."""

    values: jax.Array
    rvecs: jax.Array
    tvecs: jax.Array
    per_view_rms: jax.Array
    weights: np.ndarray
    scale: jax.Array
    """The units of ``z`` (any positive constant: the eager focal length)."""
    length: jax.Array
    """The units of the board translations (any positive constant: the board's extent)."""


class _Config(eqx.Module):
    """The eager answer's choices that shape the program (static)."""

    model: object = eqx.field(static=True)
    used: tuple = eqx.field(static=True)


@_compile.filter_jit
def _tangent(theta, dtheta, held: _Held, cfg: _Config) -> dict:
    """The tangents of :func:`_resolve_core`'s outputs along ``dtheta``: one compiled function (its
    linearisation and transpose are cached between calls), checkpointed so that under
    :func:`jax.grad` the linear program keeps only the inputs, not the hundreds of
    intermediates of the Hessian and the covariance (each a constant staged into it)."""
    f = jax.checkpoint(lambda th: _resolve_core(th, held, cfg))
    return jax.jvp(f, (theta,), (dtheta,))[1]


def _held(cal) -> tuple[_Held, _Config]:
    """The eager answer's minimum and choices, as :func:`_resolve_core` takes them."""
    V = len(cal.image_points)
    w_np, _ = _layout(cal, V)
    length = float(max(np.ptp(np.concatenate([np.asarray(o) for o in cal.object_points])[:, :2],
                              axis=0).max(), 1e-9))
    held = _Held(values=jnp.asarray(cal.values), rvecs=jnp.asarray(cal.rvecs),
                 tvecs=jnp.asarray(cal.tvecs), per_view_rms=jnp.asarray(cal.per_view_rms),
                 weights=w_np, scale=jnp.asarray(float(cal.values[0])),
                 length=jnp.asarray(length))
    cfg = _Config(model=cal.model, used=tuple(bool(u) for u in cal.used))
    return held, cfg


def _hessian(model, z, poses, P, O, w, scale, length):
    """The exact Hessian ``(m + 6 V, m + 6 V)`` of the summed squared reprojection errors in
    ``u = (z, poses)``, assembled from each view's ``(m + 6) x (m + 6)`` Hessian: a view's
    residuals depend on the shared ``z`` and its own pose only, so the pose blocks are block
    diagonal (second-derivative passes: 15 per view, where the whole problem's took 129 over
    every view, on 20 views with 9 intrinsics)."""
    m, V = z.shape[0], poses.shape[0]

    def view_cost(x, Pv, Ov, wv):
        r = view_residuals(model.expand(x[:m], scale), x[m:], Pv, Ov, wv, length)
        return 0.5 * jnp.sum(r * r)

    x = jnp.concatenate([jnp.broadcast_to(z, (V, m)), poses], 1)
    Hv = jax.vmap(jax.hessian(view_cost))(x, P, O, w)  # (V, m + 6, m + 6)
    Hzz = Hv[:, :m, :m].sum(0)
    Hzp = jnp.transpose(Hv[:, :m, m:], (1, 0, 2)).reshape(m, 6 * V)
    Hpp = jnp.einsum("vij,vw->viwj", Hv[:, m:, m:], jnp.eye(V)).reshape(6 * V, 6 * V)
    return jnp.block([[Hzz, Hzp], [Hzp.T, Hpp]])


@_compile.filter_jit
def _resolve_core(theta, held: _Held, cfg: _Config) -> dict:
    objs, imgs = theta
    objs = [jnp.asarray(o, dtype=float) for o in objs]
    imgs = [jnp.asarray(i, dtype=float) for i in imgs]
    model = cfg.model
    scale, length = jax.lax.stop_gradient((held.scale, held.length))
    V = len(imgs)
    N = held.weights.shape[1]
    used = np.asarray(cfg.used, bool)
    w = held.weights * jnp.asarray(used, float)[:, None]
    P, O = _padded(objs, N), _padded(imgs, N)
    sel = np.array(model.free)
    z0 = held.values[sel] / jnp.where(sel < 4, scale, 1.0)
    poses0 = jnp.concatenate([held.rvecs, held.tvecs / length], 1)
    m = z0.shape[0]
    u0 = jnp.concatenate([z0, poses0.ravel()])
    fixed = jnp.asarray(np.r_[np.zeros(m, bool), np.repeat(~used, 6)])  # unused views' poses

    def cost(u, P, O):
        r = _residuals_all(model, u[:m], u[m:].reshape(V, 6), P, O, w, scale, length)
        return 0.5 * jnp.sum(r * r)

    g = jax.grad(cost)(u0, P, O)
    Hm = _hessian(model, z0, poses0, jax.lax.stop_gradient(P), jax.lax.stop_gradient(O), w,
                  scale, length)
    Hm = jnp.where(fixed[:, None] | fixed[None, :], 0.0, Hm) + jnp.diag(fixed.astype(float))
    g = jnp.where(fixed, 0.0, g)
    du = -jnp.linalg.solve(jax.lax.stop_gradient(Hm), g - jax.lax.stop_gradient(g))
    u = u0 + du
    z, poses = u[:m], u[m:].reshape(V, 6)

    # what adjust() reports at its minimum, as functions of u and the corners
    r, U, Wb, Vb, _, _ = normal_blocks(model, z, poses, P, O, w, scale, length)
    act = jnp.asarray(used)
    cov_z, sigma0 = precision(r, U, Wb, Vb, w, act)
    r2 = jnp.sum(r * r, axis=(1, 2))
    rows = jnp.concatenate([jnp.full(4, scale), jnp.ones(model.n_full - 4)])
    A = rows[:, None] * jnp.asarray(model.design(1.0))
    cov = A @ cov_z @ A.T
    std = safe_sqrt(jnp.diagonal(cov))
    counts = jnp.sum(held.weights, 1)
    rms = jnp.sqrt(jnp.sum(jnp.where(act, r2, 0.0)) / jnp.sum(jnp.where(act, counts, 0.0)))
    view_rms = jnp.sqrt(r2 / jnp.maximum(counts, 1))
    per_view = jnp.where(act, view_rms, held.per_view_rms)
    full = model.expand(z, scale)
    return {"values": full, "covariance": cov, "std": std, "rms": rms, "sigma0": sigma0,
            "per_view_rms": per_view, "rvecs": poses[:, :3], "tvecs": poses[:, 3:] * length}
