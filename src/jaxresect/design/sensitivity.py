"""Gradients of a design criterion: which way to move the targets, the camera, the lens.

The predicted covariance (:func:`~jaxresect.design.predict`) is plain JAX, so any scalar
criterion of it (:class:`~jaxresect.design.Criterion`, or your own function) can be
differentiated with ``jax.grad``.  :func:`sensitivity` does the common ones at once:

* target coordinates ``(n, 3)`` (structure axes, per metre);
* the intrinsics ``fx, fy, cx, cy`` (per pixel);
* the camera's placement, holding the structure's expected motion fixed: its position in the
  structure's rest axes (per metre) and its orientation about its own centre (per radian, camera
  axes).  Moving the camera by ``c`` (orientation kept) maps every pose to
  ``(R, t - R_ref c)``; turning it by ``w`` maps it to ``(exp(w) R, exp(w) t)``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._runtime import compile as _compile
from ..camera import Camera
from ..rotations import so3_exp
from .criterion import Criterion
from .estimation import Estimation, as_rotations
from .precision import predict

__all__ = ["Sensitivity", "sensitivity", "move_camera"]


class Sensitivity(eqx.Module):
    """A criterion's value and its gradients (units: the criterion's per metre / pixel / rad)."""

    value: Float[Array, ""]
    points: Float[Array, "n 3"]
    intrinsics: Float[Array, 4]
    """``d / d (fx, fy, cx, cy)``."""
    camera_position: Float[Array, 3]
    camera_rotation: Float[Array, 3]


def move_camera(R: Float[Array, "P 3 3"], t: Float[Array, "P 3"], R_ref: Float[Array, "3 3"],
                position=None, rotation=None):
    """The poses seen from a camera moved by ``position`` (structure rest axes, m; orientation
    kept) and then turned by ``rotation`` (Rodrigues, camera axes, about its centre)."""
    if position is not None:
        t = t - R_ref @ jnp.asarray(position, dtype=float)
    if rotation is not None:
        Q = so3_exp(jnp.asarray(rotation, dtype=float))
        R = jnp.einsum("ij,...jk->...ik", Q, R)
        t = jnp.einsum("ij,...j->...i", Q, t)
    return R, t


def sensitivity(camera: Camera, points: Float[Array, "n 3"], rvec, tvec, sigma_px=1.0,
                criterion: Criterion | None = None, *, estimation: Estimation | None = None,
                visible=None) -> Sensitivity:
    """The value of ``criterion`` (default :class:`Criterion`: worst sigma of heave and roll)
    and its gradients with respect to the targets, the intrinsics and the camera's placement.

    Arguments as :func:`~jaxresect.design.predict`; the :class:`Estimation`'s ``reference``
    defaults to the first pose (it moves with the camera).
    """
    crit = Criterion() if criterion is None else criterion
    est = Estimation() if estimation is None else estimation
    R = as_rotations(rvec, "rvec")
    t = jnp.asarray(tvec, dtype=float).reshape(-1, 3)
    X = jnp.asarray(points, dtype=float)
    vis = None if visible is None else jnp.asarray(visible, dtype=float)
    return _sensitivity(camera, X, R, t, jnp.asarray(sigma_px, dtype=float), vis, crit,
                        est.resolve(R, t))


@_compile.filter_jit
def _sensitivity(camera, X, R, t, sigma_px, visible, crit, estimation: Estimation):
    """``estimation`` resolved (:meth:`Estimation.resolve`): its reference moves with the
    camera."""
    intr = jnp.stack([camera.fx, camera.fy, camera.cx, camera.cy])
    R_ref, t_ref = estimation.reference

    def value(X, intr, c, w):
        cam = eqx.tree_at(lambda k: (k.fx, k.fy, k.cx, k.cy), camera,
                          (intr[0], intr[1], intr[2], intr[3]))
        Rm, tm = move_camera(R, t, R_ref, c, w)
        Rr, tr = move_camera(R_ref[None], t_ref[None], R_ref, c, w)
        moved = Estimation(reference=(Rr[0], tr[0]), origin=estimation.origin,
                           interior=estimation.interior)
        pred = predict(cam, X, Rm, tm, sigma_px, estimation=moved, visible=visible)
        return crit(pred)

    z = jnp.zeros(3)
    v, grads = jax.value_and_grad(value, argnums=(0, 1, 2, 3))(X, intr, z, z)
    return Sensitivity(value=v, points=grads[0], intrinsics=grads[1], camera_position=grads[2],
                       camera_rotation=grads[3])
