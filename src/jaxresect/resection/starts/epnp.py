"""EPnP: a closed-form pose from n >= 6 non-coplanar points and a calibrated camera.

Lepetit, Moreno-Noguer & Fua (2009), *EPnP: An Accurate O(n) Solution to the PnP Problem*,
IJCV 81.  The points are written as barycentric combinations of four control points (the
centroid and the principal axes of the cloud); the camera-frame control points are the null
vector of the ``2n x 12`` system ``M x = 0`` built from the normalised image coordinates, scaled
so that the distances between control points are those of the object; the pose is then the
absolute orientation between the two point sets.

This is EPnP's one-null-vector solution (``N = 1``), an *independent* start beside the DLT: it
uses the known interior orientation (the DLT estimates it), so it is better conditioned with
few points.  The null vector is found by six steps of inverse iteration with ``M^T M`` solved by
its blocks (:func:`_block_inverse`: two 4x4 inverses, then sums written out element by
element), with no LAPACK under ``vmap`` (see :mod:`jaxresect._numerics.linalg`).  Before, each step
was two triangular solves with a 12x12 Cholesky factor computed in a loop over its columns.
On the narrow 3D field of 12 targets (256 frames, best of 300, both in one process) EPnP went
from 8.9 to 7.7 us a frame and the candidates' kernel from 14.0 to 12.6; the whole solve
was 1.04x as fast in an in-process A/B.  The small products are written as sums of element-wise
products, not ``jnp.sum`` over a short axis: under ``vmap`` on a CPU each such reduction
ends a fused kernel, and at 256 frames a chunk the kernels' number, not their arithmetic,
sets the time.
Written for ``vmap``; never raises (a degenerate frame gives a non-finite pose that the caller
rejects).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ..._numerics import linalg as _la
from .dlt import _point_cloud_shape

__all__ = ["epnp_pose"]


def _control_points(points, w, shape=None):
    c, s, Vt = _point_cloud_shape(points, w) if shape is None else shape
    n = jnp.maximum(jnp.sum(w), 1.0)
    scale = s / jnp.sqrt(n)                                  # RMS extent along each axis
    scale = jnp.maximum(scale, 1e-9 * jnp.maximum(scale[0], 1e-300))
    C = jnp.concatenate([c[None], c[None] + scale[:, None] * Vt], 0)   # (4, 3)
    return C, c, scale, Vt


def _moments(alpha, u, v, w):
    """The four 4x4 moment matrices ``S0, Su, Sv, S2`` of ``alpha`` weighted by ``1, u, v,
    u^2 + v^2``, of which EPnP's ``M^T M`` is made (:func:`_normal_matrix`): 64 products a
    point instead of the 288 of ``M^T M`` from its rows (0.7 against 3 us a frame on a narrow
    3D field of 12 targets)."""
    Cw = jnp.stack([w, w * u, w * v, w * (u * u + v * v)])                 # (4, n)
    AA = alpha.T[:, None, :] * alpha.T[None, :, :]                          # (4, 4, n)
    return jnp.sum(Cw[:, None, None, :] * AA[None], -1)                    # (4, 4, 4)


def _normal_matrix(alpha, u, v, w):
    """``M^T M`` of EPnP's rows ``(alpha_j, 0, -alpha_j u)`` and ``(0, alpha_j, -alpha_j v)``
    (j = 0..3, 12 columns ordered control point by coordinate) from :func:`_moments` (the
    solve uses its blocks, :func:`_block_inverse`; this dense form is for tests)."""
    S0, Su, Sv, S2 = _moments(alpha, u, v, w)
    Z = jnp.zeros_like(S0)
    # blocks [j, l, a, b]: (x, x) = (y, y) = S0, (x, z) = -Su, (y, z) = -Sv, (z, z) = S2
    B = jnp.stack([jnp.stack([S0, Z, -Su], -1), jnp.stack([Z, S0, -Sv], -1),
                   jnp.stack([-Su, -Sv, S2], -1)], -2)
    return B.transpose(0, 2, 1, 3).reshape(12, 12)


def _mm(A, B):
    """``A @ B`` of small matrices as a sum of element-wise products (see the module)."""
    return sum(A[:, k, None] * B[None, k, :] for k in range(A.shape[1]))


def _mv(A, x):
    """``A @ x`` as a sum of element-wise products."""
    return sum(A[:, k] * x[k] for k in range(A.shape[1]))


def _block_inverse(S, mu):
    """``b -> (M^T M + mu I)^-1 b`` for ``b`` of shape ``(4, 3)`` (control point by
    coordinate), by the blocks of ``M^T M = [[S0, 0, -Su], [0, S0, -Sv], [-Su, -Sv, S2]]``
    (coordinate by coordinate, :func:`_normal_matrix`): ``x_x = S0^-1 (b_x + Su x_z)``, the
    same for ``y``, and ``x_z`` from the 4x4 Schur complement ``S2 - Su S0^-1 Su - Sv S0^-1 Sv``.
    That is the elimination a Cholesky factorisation of the 12x12 matrix performs, with its
    zero blocks skipped: two unrolled 4x4 factors and their inverses, then ~110 products a
    step, instead of a 12x12 factor in a loop over its columns and two triangular solves of
    it a step."""
    S0, Su, Sv, S2 = S
    eye = jnp.eye(4, dtype=S0.dtype)
    S0inv = _la.spd_inverse(S0 + mu * eye)[0]
    Au, Av = _mm(S0inv, Su), _mm(S0inv, Sv)
    Sinv = _la.spd_inverse(S2 + mu * eye - _mm(Su, Au) - _mm(Sv, Av))[0]

    def solve(b):
        cx, cy = _mv(S0inv, b[:, 0]), _mv(S0inv, b[:, 1])
        z = _mv(Sinv, b[:, 2] + _mv(Su, cx) + _mv(Sv, cy))
        return jnp.stack([cx + _mv(Au, z), cy + _mv(Av, z), z], -1)
    return solve


def epnp_pose(points: Float[Array, "n 3"], xn: Float[Array, "n 2"], w: Float[Array, " n"],
              iterations: int = 6, shape=None):
    """Object -> camera pose ``(R, t)`` of one frame from normalised image points ``xn``;
    ``shape``: the point cloud's ``(centroid, singular values, axes)`` when the caller has them
    (:func:`jaxresect.resection.starts.dlt._point_cloud_shape` of the same points and ``w``)."""
    C, c, scale, Vt = _control_points(points, w, shape)
    beta = ((points - c) @ Vt.T) / scale                    # (n, 3) coordinates on the axes
    alpha = jnp.concatenate([1.0 - jnp.sum(beta, -1, keepdims=True), beta], -1)   # (n, 4)
    u, v = xn[:, 0], xn[:, 1]
    wc = w[:, None]
    moments = _moments(alpha, u, v, w)
    # the jitter: 1e-10 of the mean diagonal of M^T M
    mu = 1e-10 * (2.0 * jnp.trace(moments[0]) + jnp.trace(moments[3])) / 12.0
    solve = _block_inverse(moments, mu)

    Cc = jnp.full((4, 3), 1.0 / jnp.sqrt(12.0), moments.dtype)
    for _ in range(iterations):             # unrolled (a fori_loop measured the same)
        Cc = solve(Cc)
        Cc = Cc / jnp.linalg.norm(Cc)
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
