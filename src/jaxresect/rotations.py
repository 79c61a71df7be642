"""Rotations and poses: Rodrigues (OpenCV), quaternions, omega-phi-kappa, roll-pitch-yaw.

Every conversion comes as a round-trip pair and is safe (no NaN value or gradient) at zero angle
and near 180 degrees.  Functions take a single item (``(3,)`` vector, ``(3, 3)`` matrix, ``(4,)``
quaternion) and broadcast over any leading axes.  Angles are radians.

Conventions (``docs/conventions.md``):

* **Rodrigues / axis-angle** ``rvec``: ``R = exp([rvec]x)``, exactly ``cv2.Rodrigues``.
* **Quaternion** ``q = (w, x, y, z)``, scalar first, unit norm; ``q`` and ``-q`` are the same
  rotation; conversions return ``w >= 0``.
* **Omega-phi-kappa** (the seeds' photogrammetric rotation): ``M = M_kappa @ M_phi @ M_omega`` with
  the *axis* (passive) rotations of Wolf, *Elements of Photogrammetry*::

      M_omega = [[1, 0, 0], [0, cos w, sin w], [0, -sin w, cos w]]
      M_phi   = [[cos p, 0, -sin p], [0, 1, 0], [sin p, 0, cos p]]
      M_kappa = [[cos k, sin k, 0], [-sin k, cos k, 0], [0, 0, 1]]

  so that ``[U, V, W] = M @ (X - X0)``.  The inverse is singular at ``phi = +-90 deg`` (gimbal
  lock); the resection itself never parametrises by these angles.
* **Roll-pitch-yaw** (marine ZYX): ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` with active rotations.
* **Photogrammetric pose** ``(X0, omega, phi, kappa)`` <-> **OpenCV pose** ``(rvec, tvec)``:
  ``R_cv = diag(1, -1, -1) @ M``, ``t_cv = -R_cv @ X0``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._runtime import compile as _compile

__all__ = [
    "hat",
    "so3_exp",
    "so3_log",
    "rodrigues_to_matrix",
    "matrix_to_rodrigues",
    "quaternion_to_matrix",
    "matrix_to_quaternion",
    "quaternion_to_rodrigues",
    "rodrigues_to_quaternion",
    "opk_to_matrix",
    "matrix_to_opk",
    "rpy_to_matrix",
    "matrix_to_rpy",
    "pg_to_opencv",
    "opencv_to_pg",
    "project_to_so3",
    "FLIP_YZ",
]

FLIP_YZ = np.diag([1.0, -1.0, -1.0])  # NumPy: no JAX array (or backend) at import
"""``diag(1, -1, -1)``: photogrammetric camera axes (y up, looking along -W) -> OpenCV axes
(y down, looking along +z)."""


def _eps(x):
    return jnp.finfo(jnp.result_type(x)).eps


def hat(w: Float[Array, "*b 3"]) -> Float[Array, "*b 3 3"]:
    """Skew-symmetric matrix ``[w]x`` with ``hat(w) @ v == cross(w, v)``."""
    w = jnp.asarray(w)
    z = jnp.zeros_like(w[..., 0])
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    return jnp.stack(
        [
            jnp.stack([z, -wz, wy], -1),
            jnp.stack([wz, z, -wx], -1),
            jnp.stack([-wy, wx, z], -1),
        ],
        -2,
    )


def so3_exp(w: Float[Array, "*b 3"]) -> Float[Array, "*b 3 3"]:
    """Exponential map ``R = exp([w]x)`` (Rodrigues' formula), Taylor-expanded near zero."""
    w = jnp.asarray(w)
    theta2 = jnp.sum(w * w, axis=-1)
    small = theta2 < 1e-8
    safe2 = jnp.where(small, 1.0, theta2)
    theta = jnp.sqrt(safe2)
    a = jnp.where(small, 1.0 - theta2 / 6.0 + theta2 * theta2 / 120.0, jnp.sin(theta) / theta)
    b = jnp.where(small, 0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0,
                  (1.0 - jnp.cos(theta)) / safe2)
    K = hat(w)
    eye = jnp.broadcast_to(jnp.eye(3, dtype=K.dtype), K.shape)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def matrix_to_quaternion(R: Float[Array, "*b 3 3"]) -> Float[Array, "*b 4"]:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix (Shepperd's method).

    The branch with the largest pivot is chosen, so the result is accurate at every angle,
    180 degrees included; unchosen branches are evaluated on safe arguments so that gradients
    stay finite.
    """
    R = jnp.asarray(R)
    m00, m01, m02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    m10, m11, m12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    m20, m21, m22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    pivots = jnp.stack([tr, m00, m11, m22], -1)
    choice = jnp.argmax(pivots, axis=-1)

    def branch(k, arg):
        chosen = choice == k
        s = 2.0 * jnp.sqrt(jnp.where(chosen, jnp.maximum(arg, 0.0) + 1.0, 1.0))  # s = 4 * |q_k|
        return chosen, s

    c0, s0 = branch(0, tr)
    q0 = jnp.stack([0.25 * s0, (m21 - m12) / s0, (m02 - m20) / s0, (m10 - m01) / s0], -1)
    c1, s1 = branch(1, m00 - m11 - m22)
    q1 = jnp.stack([(m21 - m12) / s1, 0.25 * s1, (m01 + m10) / s1, (m02 + m20) / s1], -1)
    c2, s2 = branch(2, m11 - m00 - m22)
    q2 = jnp.stack([(m02 - m20) / s2, (m01 + m10) / s2, 0.25 * s2, (m12 + m21) / s2], -1)
    c3, s3 = branch(3, m22 - m00 - m11)
    q3 = jnp.stack([(m10 - m01) / s3, (m02 + m20) / s3, (m12 + m21) / s3, 0.25 * s3], -1)
    q = jnp.where(c0[..., None], q0,
                  jnp.where(c1[..., None], q1, jnp.where(c2[..., None], q2, q3)))
    q = q * jnp.where(q[..., :1] < 0, -1.0, 1.0)
    return q / jnp.linalg.norm(q, axis=-1, keepdims=True)


def quaternion_to_matrix(q: Float[Array, "*b 4"]) -> Float[Array, "*b 3 3"]:
    """Rotation matrix of a quaternion ``(w, x, y, z)`` (normalised first)."""
    q = jnp.asarray(q)
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quaternion_to_rodrigues(q: Float[Array, "*b 4"]) -> Float[Array, "*b 3"]:
    """Rotation vector of a unit quaternion: ``theta * axis`` with ``theta`` in ``[0, pi]``."""
    q = jnp.asarray(q)
    q = q * jnp.where(q[..., :1] < 0, -1.0, 1.0)
    w = q[..., 0]
    v = q[..., 1:]
    n2 = jnp.sum(v * v, axis=-1)
    small = n2 < 1e-12
    n = jnp.sqrt(jnp.where(small, 1.0, n2))
    # 2 atan2(n, w) / n, and its Taylor series 2/w (1 - n^2 / (3 w^2)) near n = 0.
    w_safe = jnp.where(small, w, 1.0)
    scale = jnp.where(small, 2.0 / w_safe * (1.0 - n2 / (3.0 * w_safe * w_safe)),
                      2.0 * jnp.arctan2(n, w) / n)
    return scale[..., None] * v


def rodrigues_to_quaternion(w: Float[Array, "*b 3"]) -> Float[Array, "*b 4"]:
    """Unit quaternion of a rotation vector (``w >= 0`` for angles up to 180 degrees)."""
    w = jnp.asarray(w)
    theta2 = jnp.sum(w * w, axis=-1)
    small = theta2 < 1e-8
    theta = jnp.sqrt(jnp.where(small, 1.0, theta2))
    half_sinc = jnp.where(small, 0.5 - theta2 / 48.0, jnp.sin(theta / 2) / theta)
    c = jnp.where(small, 1.0 - theta2 / 8.0, jnp.cos(theta / 2))
    return jnp.concatenate([c[..., None], half_sinc[..., None] * w], -1)


def so3_log(R: Float[Array, "*b 3 3"]) -> Float[Array, "*b 3"]:
    """Logarithm map: the rotation vector of ``R``, with angle in ``[0, pi]``."""
    return quaternion_to_rodrigues(matrix_to_quaternion(R))


so3_log_compiled = _compile.jit(so3_log)
""":func:`so3_log` as one compiled program (for concrete arrays: no eager operations)."""

rodrigues_to_matrix = so3_exp
"""Alias of :func:`so3_exp`: ``cv2.Rodrigues(rvec)``."""
matrix_to_rodrigues = so3_log
"""Alias of :func:`so3_log`: ``cv2.Rodrigues(R)``."""


def opk_to_matrix(opk: Float[Array, "*b 3"]) -> Float[Array, "*b 3 3"]:
    """Photogrammetric rotation ``M = M_kappa @ M_phi @ M_omega`` from ``(omega, phi, kappa)``."""
    opk = jnp.asarray(opk)
    so, co = jnp.sin(opk[..., 0]), jnp.cos(opk[..., 0])
    sp, cp = jnp.sin(opk[..., 1]), jnp.cos(opk[..., 1])
    sk, ck = jnp.sin(opk[..., 2]), jnp.cos(opk[..., 2])
    return jnp.stack(
        [
            jnp.stack([cp * ck, so * sp * ck + co * sk, -co * sp * ck + so * sk], -1),
            jnp.stack([-cp * sk, -so * sp * sk + co * ck, co * sp * sk + so * ck], -1),
            jnp.stack([sp, -so * cp, co * cp], -1),
        ],
        -2,
    )


def matrix_to_opk(M: Float[Array, "*b 3 3"]) -> Float[Array, "*b 3"]:
    """``(omega, phi, kappa)`` of ``M = M_kappa @ M_phi @ M_omega``; ``phi`` in ``[-pi/2, pi/2]``.

    ``phi = asin(m31)`` is computed as ``atan2(m31, hypot(m32, m33))`` for accuracy near
    ``+-90 deg``, where omega and kappa are no longer separately defined (gimbal lock).
    """
    M = jnp.asarray(M)
    m31, m32, m33 = M[..., 2, 0], M[..., 2, 1], M[..., 2, 2]
    c2 = m32 * m32 + m33 * m33
    cphi = jnp.sqrt(jnp.where(c2 > 0, c2, 1.0)) * (c2 > 0)
    phi = jnp.arctan2(m31, cphi)
    omega = jnp.arctan2(-m32, m33)
    kappa = jnp.arctan2(-M[..., 1, 0], M[..., 0, 0])
    return jnp.stack([omega, phi, kappa], -1)


def _rx(a):
    c, s, o, z = jnp.cos(a), jnp.sin(a), jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([o, z, z], -1), jnp.stack([z, c, -s], -1),
                      jnp.stack([z, s, c], -1)], -2)


def _ry(a):
    c, s, o, z = jnp.cos(a), jnp.sin(a), jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, z, s], -1), jnp.stack([z, o, z], -1),
                      jnp.stack([-s, z, c], -1)], -2)


def _rz(a):
    c, s, o, z = jnp.cos(a), jnp.sin(a), jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, -s, z], -1), jnp.stack([s, c, z], -1),
                      jnp.stack([z, z, o], -1)], -2)


def rpy_to_matrix(rpy: Float[Array, "*b 3"]) -> Float[Array, "*b 3 3"]:
    """``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` from ``(roll, pitch, yaw)`` (marine ZYX, active)."""
    rpy = jnp.asarray(rpy)
    return _rz(rpy[..., 2]) @ _ry(rpy[..., 1]) @ _rx(rpy[..., 0])


def matrix_to_rpy(R: Float[Array, "*b 3 3"]) -> Float[Array, "*b 3"]:
    """``(roll, pitch, yaw)`` of ``R = Rz(yaw) Ry(pitch) Rx(roll)``; pitch in ``[-pi/2, pi/2]``."""
    R = jnp.asarray(R)
    r31, r32, r33 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    c2 = r32 * r32 + r33 * r33
    cp = jnp.sqrt(jnp.where(c2 > 0, c2, 1.0)) * (c2 > 0)
    pitch = jnp.arctan2(-r31, cp)
    roll = jnp.arctan2(r32, r33)
    yaw = jnp.arctan2(R[..., 1, 0], R[..., 0, 0])
    return jnp.stack([roll, pitch, yaw], -1)


def pg_to_opencv(X0: Float[Array, "*b 3"], opk: Float[Array, "*b 3"]):
    """Photogrammetric pose ``(X0, (omega, phi, kappa))`` -> OpenCV ``(rvec, tvec)``.

    ``R_cv = diag(1, -1, -1) @ M``, ``t_cv = -R_cv @ X0``; ``X_cam = R_cv @ X + t_cv``.
    """
    R = FLIP_YZ @ opk_to_matrix(opk)
    t = -jnp.einsum("...ij,...j->...i", R, jnp.asarray(X0))
    return so3_log(R), t


def opencv_to_pg(rvec: Float[Array, "*b 3"], tvec: Float[Array, "*b 3"]):
    """OpenCV ``(rvec, tvec)`` -> photogrammetric ``(X0, (omega, phi, kappa))``.

    ``X0 = -R_cv^T t_cv`` (the projection centre), ``M = diag(1, -1, -1) @ R_cv``.
    """
    R = so3_exp(rvec)
    X0 = -jnp.einsum("...ji,...j->...i", R, jnp.asarray(tvec))
    return X0, matrix_to_opk(FLIP_YZ @ R)


def project_to_so3(A: Float[Array, "*b 3 3"]) -> Float[Array, "*b 3 3"]:
    """Nearest rotation matrix (Frobenius norm) to ``A``: ``U diag(1, 1, det(U V^T)) V^T``."""
    U, _, Vt = jnp.linalg.svd(A)
    d = jnp.sign(jnp.linalg.det(U @ Vt))
    d = jnp.where(d == 0, 1.0, d)
    D = jnp.concatenate([jnp.ones(d.shape + (2,), A.dtype), d[..., None]], -1)
    return (U * D[..., None, :]) @ Vt

