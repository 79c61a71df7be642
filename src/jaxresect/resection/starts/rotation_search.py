"""A global start for few non-coplanar points: the object-space error minimised over SO(3)
from many rotations at once.

The DLT and EPnP are closed forms that degrade with few points and much noise: at six to ten
points with pixels of noise either can put the targets behind the camera (EPnP's one-null-vector
pose turns into a reflection, the DLT's into a camera looking away), and the frame is then lost.
This module is the fallback that does not depend on a closed form.  It follows SQPnP
(Terzakis & Lourakis, *A Consistently Fast and Globally Optimal Solution to the
Perspective-n-Point Problem*, ECCV 2020) in its objective and OpenCV's ``SOLVEPNP_SQPNP`` in
nothing else:

* the **object-space error** ``sum_i |(I - q_i q_i^T / q_i^T q_i)(R X_i + t)|^2`` (``q_i`` the
  normalised ray of point ``i``) is quadratic in ``t``; eliminating ``t`` leaves
  ``r^T Omega r`` with ``r = vec(R)`` and ``Omega`` a 9 x 9 positive semi-definite matrix built
  once per frame in O(n);
* that quadratic form is minimised over SO(3) by damped Gauss-Newton in the rotation's tangent
  space, **from the 24 rotations of the cube and any further starts given** (the DLT's and
  EPnP's rotations), all in one batch: no start is more than 62.8 degrees from any rotation;
* each local minimum gets ``t`` back in closed form and its **reprojection cost**; a pose that
  puts a visible point behind the camera is rejected (the object-space error cannot see which
  side of the camera a point lies on), and the lowest-cost pose is the start.

Written for ``vmap`` (no LAPACK, fixed iteration count); never raises: a frame with no valid
pose returns an infinite cost.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..._numerics import linalg as _la
from ...collinearity import normalised_cost
from ...rotations import hat, so3_exp

__all__ = ["CUBE_ROTATIONS", "object_space_matrix", "search_pose"]


def _cube_rotations() -> np.ndarray:
    """The 24 proper rotations of the cube (signed permutation matrices of determinant 1)."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            M = np.zeros((3, 3))
            M[range(3), perm] = signs
            if np.linalg.det(M) > 0:
                out.append(M)
    return np.stack(out)


CUBE_ROTATIONS = _cube_rotations()
"""``(24, 3, 3)``: the starts of the search."""


def object_space_matrix(points: Float[Array, "n 3"], xn: Float[Array, "n 2"],
                        w: Float[Array, " n"]):
    """``(Omega (9, 9), T (3, 9))`` of one frame: the object-space error of the pose
    ``(R, t = T r)`` is ``r^T Omega r`` with ``r = R.reshape(9)`` (row-major), and ``T r`` is
    the translation that minimises it for that rotation.  ``points`` should be centred."""
    q = jnp.concatenate([xn, jnp.ones_like(xn[:, :1])], -1)                  # (n, 3)
    P = jnp.eye(3, dtype=q.dtype) - q[:, :, None] * q[:, None, :] / jnp.sum(q * q, -1)[:, None,
                                                                                      None]
    P = P * w[:, None, None]                                                 # (n, 3, 3)
    # A_i r = R X_i with A_i[a, 3 a + b] = X_i[b]
    eye = jnp.eye(3, dtype=q.dtype)
    A = (eye[None, :, :, None] * points[:, None, None, :]).reshape(-1, 3, 9)  # (n, 3, 9)
    S = jnp.sum(P, 0)                                                        # (3, 3)
    B = jnp.einsum("nac,ncj->aj", P, A)                                      # (3, 9)
    T = -_la.inv3(S) @ B
    AtPA = jnp.einsum("nai,nac,ncj->ij", A, P, A)
    Omega = AtPA + B.T @ T
    return 0.5 * (Omega + Omega.T), T


def _descend(Omega, R, iterations):
    """Damped Gauss-Newton on ``vec(R)^T Omega vec(R)`` over SO(3), from ``R``."""
    gens = hat(jnp.eye(3, dtype=R.dtype))                                    # (3, 3, 3)

    def step(_, R):
        r = R.reshape(9)
        J = jnp.einsum("kab,bc->kac", gens, R).reshape(3, 9).T                # (9, 3)
        g = J.T @ (Omega @ r)
        H = J.T @ Omega @ J
        H = H + (1e-9 * jnp.trace(H) + 1e-300) * jnp.eye(3, dtype=R.dtype)
        dw = -_la.inv3(H) @ g
        # a step of at most 0.5 rad (the quadratic model holds near R only)
        n = jnp.linalg.norm(dw)
        dw = dw * jnp.minimum(1.0, 0.5 / jnp.maximum(n, 1e-300))
        f0 = r @ Omega @ r
        R1 = so3_exp(dw) @ R
        r1 = R1.reshape(9)
        # keep the step only where it does not increase the error
        return jnp.where(r1 @ Omega @ r1 <= f0, R1, R)

    return jax.lax.fori_loop(0, iterations, step, R)


def search_pose(points: Float[Array, "n 3"], xn: Float[Array, "n 2"], w: Float[Array, " n"],
                extra_starts: Float[Array, "k 3 3"] | None = None, iterations: int = 12):
    """The object -> camera pose ``(R, t, cost)`` of one frame: the lowest-reprojection-cost
    local minimum of the object-space error with every visible point in front of the camera
    (``cost`` in normalised image units squared; inf where none)."""
    dtype = xn.dtype
    wsum = jnp.maximum(jnp.sum(w), 1.0)
    c = jnp.sum(points * w[:, None], 0) / wsum
    Xc = jnp.where(w[:, None] > 0, points - c, 0.0)
    Omega, T = object_space_matrix(Xc, xn, w)
    starts = jnp.asarray(CUBE_ROTATIONS, dtype)
    if extra_starts is not None:
        ok = jnp.all(jnp.isfinite(extra_starts), axis=(1, 2))
        extra = jnp.where(ok[:, None, None], extra_starts, starts[:1])
        starts = jnp.concatenate([starts, extra], 0)
    Rs = jax.vmap(lambda R: _descend(Omega, R, iterations))(starts)

    def reprojection(R):
        t = T @ R.reshape(9)
        cost = normalised_cost(Xc @ R.T + t, xn, w, front=True)
        return jnp.where(jnp.isfinite(cost), cost, jnp.inf), t - R @ c

    costs, ts = jax.vmap(reprojection)(Rs)
    k = jnp.argmin(costs)
    return Rs[k], ts[k], costs[k]
