"""Infinitesimal Plane-based Pose Estimation (IPPE): both poses of a planar target, in closed form.

Collins & Bartoli (2014), *Infinitesimal Plane-Based Pose Estimation*, IJCV 109.  A plane seen
by a calibrated camera has (up to noise) two poses that explain the image almost equally well
when the plane is small or seen head-on: they mirror the plane's normal about the line of sight.
IPPE computes both exactly from the homography ``H`` (plane -> normalised image):

* the image ``v = (p, q)`` of the plane origin and the Jacobian ``J`` (2 x 2) of ``H`` there;
* ``R_v``, a rotation taking the optical axis onto the ray through ``v``;
* ``B = ([I | -v] R_v)[:, :2]`` and ``A = B^-1 J``; the largest singular value ``gamma`` of
  ``A`` is ``1 / depth`` of the origin, and ``A / gamma`` is the upper-left 2 x 2 block of
  ``R_v^T R``, completed to a rotation in exactly two ways (the sign of its third row/column);
* each rotation's translation is the linear least-squares solution over all points.

Everything is a fixed-size kernel with a visibility mask (``vmap`` over the frames of a video);
it never raises.  ``cv2.solvePnPGeneric(..., SOLVEPNP_IPPE)`` is the independent reference in the
tests.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ..._numerics import linalg as _la
from ...collinearity import normalised_cost

__all__ = ["ippe_plane", "ippe_poses"]


def _axis_to_ray(p, q):
    """A rotation ``R_v`` with ``R_v e_z = (p, q, 1) / |(p, q, 1)|`` (Rodrigues, never singular:
    the angle is below 90 degrees)."""
    s = jnp.sqrt(p * p + q * q + 1.0)
    c = 1.0 / s                                # cos of the angle
    kx, ky = -q / s, p / s                     # e_z x v (sine times the unit axis), kz = 0
    f = 1.0 / (1.0 + c)
    return jnp.array([[1.0 - f * ky * ky, f * kx * ky, ky],
                      [f * kx * ky, 1.0 - f * kx * kx, -kx],
                      [-ky, kx, c]])


def _moments(ab, xn, w):
    """The weighted sums over the visible points that both poses' translations are built from:
    ``_translation`` is linear in the rotation's first two columns, so one pass over the points
    serves both IPPE poses (two passes cost 2.5 us a frame each on a 9x6 board)."""
    a, b = ab[:, 0], ab[:, 1]
    u, v = xn[:, 0], xn[:, 1]
    # the outer product of (w, w a, w b) and (1, u, v, u^2 + v^2), summed over the points (as
    # _linalg.gram: 0.7 us a frame against 1.7 for the same sums as a matrix product)
    P = jnp.stack([w, w * a, w * b], 0)
    Q = jnp.stack([jnp.ones_like(u), u, v, u * u + v * v], 0)
    return jnp.sum(P[:, None, :] * Q[None, :, :], -1).reshape(-1)


def _translation(R, m):
    """Least-squares ``t`` of ``x_n ~ R (a, b, 0) + t`` over the visible points (linear), from
    their :func:`_moments` ``m``: the normal equations of the residuals
    ``(t_x - u t_z - (u P_z - P_x), t_y - v t_z - (v P_z - P_y))`` with ``P = R (a, b, 0)``."""
    s1, su, sv, sr2, sa, sua, sva, sr2a, sb, sub, svb, sr2b = (m[i] for i in range(12))
    zero = jnp.zeros_like(s1)
    N = jnp.array([[s1, zero, -su], [zero, s1, -sv], [-su, -sv, sr2]])
    # g = sum(A^T b): rows A1 = (1, 0, -u), A2 = (0, 1, -v); b1 = u P_z - P_x, b2 = v P_z - P_y
    g = jnp.stack([
        R[2, 0] * sua + R[2, 1] * sub - R[0, 0] * sa - R[0, 1] * sb,
        R[2, 0] * sva + R[2, 1] * svb - R[1, 0] * sa - R[1, 1] * sb,
        -(R[2, 0] * sr2a + R[2, 1] * sr2b) + R[0, 0] * sua + R[0, 1] * sub
        + R[1, 0] * sva + R[1, 1] * svb])
    return _la.inv3(N) @ g


def _cost(R, t, ab, xn, w):
    """Sum of squared reprojection errors in normalised image units."""
    X = ab[:, 0:1] * R[:, 0][None] + ab[:, 1:2] * R[:, 1][None] + t[None]
    return normalised_cost(X, xn, w)


def ippe_plane(H: Float[Array, "3 3"], ab: Float[Array, "n 2"], xn: Float[Array, "n 2"],
               w: Float[Array, " n"]):
    """Both IPPE poses of the plane ``z = 0`` (coordinates ``ab``, centred on the origin) from the
    homography ``H`` taking ``(a, b, 1)`` to normalised image points ``xn``.

    Returns ``(R1, t1, R2, t2, c1, c2)``: the two poses (plane -> camera) sorted by their
    reprojection cost ``c1 <= c2`` (normalised units, squared, summed over visible points).
    """
    H = H / H[2, 2]
    p, q = H[0, 2], H[1, 2]
    J = jnp.array([[H[0, 0] - p * H[2, 0], H[0, 1] - p * H[2, 1]],
                   [H[1, 0] - q * H[2, 0], H[1, 1] - q * H[2, 1]]])
    Rv = _axis_to_ray(p, q)
    B = jnp.array([[Rv[0, 0] - p * Rv[2, 0], Rv[0, 1] - p * Rv[2, 1]],
                   [Rv[1, 0] - q * Rv[2, 0], Rv[1, 1] - q * Rv[2, 1]]])
    det = B[0, 0] * B[1, 1] - B[0, 1] * B[1, 0]
    Binv = jnp.array([[B[1, 1], -B[0, 1]], [-B[1, 0], B[0, 0]]]) / det
    A = Binv @ J
    ata00 = A[0, 0] ** 2 + A[1, 0] ** 2
    ata01 = A[0, 0] * A[0, 1] + A[1, 0] * A[1, 1]
    ata11 = A[0, 1] ** 2 + A[1, 1] ** 2
    gamma = jnp.sqrt(0.5 * (ata00 + ata11 + jnp.sqrt((ata00 - ata11) ** 2 + 4 * ata01 ** 2)))
    Rt = A / gamma
    b0 = jnp.sqrt(jnp.maximum(1.0 - Rt[0, 0] ** 2 - Rt[1, 0] ** 2, 0.0))
    b1 = jnp.sqrt(jnp.maximum(1.0 - Rt[0, 1] ** 2 - Rt[1, 1] ** 2, 0.0))
    b1 = jnp.where(Rt[0, 0] * Rt[0, 1] + Rt[1, 0] * Rt[1, 1] > 0, -b1, b1)

    def completed(sign):
        c1 = jnp.array([Rt[0, 0], Rt[1, 0], sign * b0])
        c2 = jnp.array([Rt[0, 1], Rt[1, 1], sign * b1])
        Rtil = jnp.stack([c1, c2, jnp.cross(c1, c2)], -1)
        R, _ = _la.polar3(Rv @ Rtil)          # re-orthonormalise (rounding only)
        return R, _translation(R, m)

    m = _moments(ab, xn, w)
    R1, t1 = completed(1.0)
    R2, t2 = completed(-1.0)
    c1, c2 = _cost(R1, t1, ab, xn, w), _cost(R2, t2, ab, xn, w)
    swap = c2 < c1
    pick = lambda a, b: jnp.where(swap, b, a)  # noqa: E731
    return pick(R1, R2), pick(t1, t2), pick(R2, R1), pick(t2, t1), jnp.minimum(c1, c2), \
        jnp.maximum(c1, c2)


def ippe_poses(H: Float[Array, "3 3"], ab: Float[Array, "n 2"], xn: Float[Array, "n 2"],
               w: Float[Array, " n"], c: Float[Array, 3], Vt: Float[Array, "3 3"]):
    """:func:`ippe_plane` for object points on a plane with origin ``c`` and basis rows ``Vt``
    (``ab = ((X - c) . e1, (X - c) . e2)``): both object -> camera poses ``X_c = R X + t`` and
    their costs, ``(R1, t1, R2, t2, c1, c2)`` with ``c1 <= c2``."""
    e1, e2 = Vt[0], Vt[1]
    Bm = jnp.stack([e1, e2, jnp.cross(e1, e2)], 0)  # rows: plane axes in object coordinates
    R1p, t1p, R2p, t2p, c1, c2 = ippe_plane(H, ab, xn, w)
    R1, R2 = R1p @ Bm, R2p @ Bm
    return R1, t1p - R1 @ c, R2, t2p - R2 @ c, c1, c2
