"""EPnP: a closed-form pose from n >= 6 non-coplanar points and a calibrated camera.

Lepetit, Moreno-Noguer & Fua (2009), *EPnP: An Accurate O(n) Solution to the PnP Problem*,
IJCV 81.  The points are written as barycentric combinations of four control points (the
centroid and the principal axes of the cloud); the camera-frame control points are the null
vector of the ``2n x 12`` system ``M x = 0`` built from the normalised image coordinates, scaled
so that the distances between control points are those of the object; the pose is then the
absolute orientation between the two point sets.

This is EPnP's one-null-vector solution (``N = 1``), an *independent* start beside the DLT: it
uses the known interior orientation (the DLT estimates it), so it is better conditioned with
few points.  The null vector is found by inverse iteration, each step two triangular solves
(written out) with the Cholesky factor of ``M^T M`` (a loop over its columns), with no LAPACK
under ``vmap`` (see :mod:`jaxresect._linalg`).  Forming the inverse first, as before, cost more
than the six steps: the candidates' kernel on the narrow 3D field of 12 targets went from
9.3-10.2 to 8.6-8.8 us a frame (best of 400 chunks of 256 frames), at the same compile time.
Written for ``vmap``; never raises (a degenerate frame gives a non-finite pose that the caller
rejects).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from . import _linalg as _la
from .dlt import _point_cloud_shape

__all__ = ["epnp_pose"]


def _control_points(points, w, shape=None):
    c, s, Vt = _point_cloud_shape(points, w) if shape is None else shape
    n = jnp.maximum(jnp.sum(w), 1.0)
    scale = s / jnp.sqrt(n)                                  # RMS extent along each axis
    scale = jnp.maximum(scale, 1e-9 * jnp.maximum(scale[0], 1e-300))
    C = jnp.concatenate([c[None], c[None] + scale[:, None] * Vt], 0)   # (4, 3)
    return C, c, scale, Vt


def _normal_matrix(alpha, u, v, w):
    """``M^T M`` of EPnP's rows ``(alpha_j, 0, -alpha_j u)`` and ``(0, alpha_j, -alpha_j v)``
    (j = 0..3, 12 columns ordered control point by coordinate), assembled from the four 4x4
    moment matrices of ``alpha`` weighted by ``1, u, v, u^2 + v^2``: 64 products a point
    instead of 288 (0.7 against 3 us a frame on a narrow 3D field of 12 targets)."""
    Cw = jnp.stack([w, w * u, w * v, w * (u * u + v * v)])                 # (4, n)
    AA = alpha.T[:, None, :] * alpha.T[None, :, :]                          # (4, 4, n)
    S0, Su, Sv, S2 = jnp.sum(Cw[:, None, None, :] * AA[None], -1)          # (4, 4) each
    Z = jnp.zeros_like(S0)
    # blocks [j, l, a, b]: (x, x) = (y, y) = S0, (x, z) = -Su, (y, z) = -Sv, (z, z) = S2
    B = jnp.stack([jnp.stack([S0, Z, -Su], -1), jnp.stack([Z, S0, -Sv], -1),
                   jnp.stack([-Su, -Sv, S2], -1)], -2)
    return B.transpose(0, 2, 1, 3).reshape(12, 12)


def epnp_pose(points: Float[Array, "n 3"], xn: Float[Array, "n 2"], w: Float[Array, " n"],
              iterations: int = 6, shape=None):
    """Object -> camera pose ``(R, t)`` of one frame from normalised image points ``xn``;
    ``shape``: the point cloud's ``(centroid, singular values, axes)`` when the caller has them
    (:func:`jaxresect.dlt._point_cloud_shape` of the same points and ``w``)."""
    C, c, scale, Vt = _control_points(points, w, shape)
    beta = ((points - c) @ Vt.T) / scale                    # (n, 3) coordinates on the axes
    alpha = jnp.concatenate([1.0 - jnp.sum(beta, -1, keepdims=True), beta], -1)   # (n, 4)
    u, v = xn[:, 0], xn[:, 1]
    wc = w[:, None]
    MtM = _normal_matrix(alpha, u, v, w)
    mu = 1e-10 * jnp.trace(MtM) / 12.0
    L, _ = _la.cholesky(MtM + mu * jnp.eye(12, dtype=MtM.dtype), loop=True)

    def inverse_iteration(_, x):
        x = _la.cho_solve(L, x)
        return x / jnp.linalg.norm(x)

    x = jax.lax.fori_loop(0, iterations, inverse_iteration,
                          jnp.ones(12, MtM.dtype) / jnp.sqrt(12.0))
    Cc = x.reshape(4, 3)
    # scale: the distances between control points are those of the object
    pairs = [(i, j) for i in range(4) for j in range(i + 1, 4)]
    dc = jnp.stack([jnp.linalg.norm(Cc[i] - Cc[j]) for i, j in pairs])
    dw = jnp.stack([jnp.linalg.norm(C[i] - C[j]) for i, j in pairs])
    b = jnp.sum(dc * dw) / jnp.sum(dc * dc)
    Xc = (alpha @ Cc) * b                                    # camera-frame points
    sign = jnp.where(jnp.sum(w * Xc[:, 2]) < 0, -1.0, 1.0)   # in front of the camera
    Xc = Xc * sign
    # absolute orientation (object -> camera) by the polar factor of the cross-covariance
    n = jnp.maximum(jnp.sum(w), 1.0)
    mc = jnp.sum(Xc * wc, 0) / n
    mw = jnp.sum(points * wc, 0) / n
    S = _la.gram(Xc - mc, w, points - mw)
    R, _ = _la.polar3(S)
    R = jnp.where(_la.det3(R) < 0, jnp.nan, R)               # a reflection: no valid pose
    t = mc - R @ mw
    return R, t
