"""The collinearity equations of the seeds, as plain JAX functions, and their B matrix.

For an object point ``X`` and a camera with projection centre ``X0`` and rotation
``M = M_kappa M_phi M_omega`` (see :mod:`jaxresect.rotations`)::

    [U, V, W] = M @ (X - X0)
    x = x0 - f U / W
    y = y0 - f a V / W                          (a = fy / fx, 1 for square pixels)

in photogrammetric image coordinates (pixels, ``x_pg = u - cx``, ``y_pg = -(v - cy)``, y up).
With lens distortion, OpenCV's model (:func:`jaxresect.camera.distort`) acts on the normalised
OpenCV coordinates ``(x', y') = (-U / W, V / W)``::

    x = x0 + f x'',   y = y0 - f a y''

The linearised form of the seeds, ``v + B Delta = f``, takes ``B`` — the partial derivatives of
``(x, y)`` with respect to the nine parameters — from ``jax.jacfwd``.  Parameter order
(:data:`PARAMETER_NAMES`): ``X0, Y0, Z0, omega, phi, kappa, f, x0, y0``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .camera import Camera, distort
from .rotations import opk_to_matrix

__all__ = [
    "PARAMETER_NAMES",
    "collinearity",
    "collinearity_points",
    "project_frame",
    "frame_residuals",
    "b_matrix",
    "parameters_from_pose",
    "normalised_cost",
]

PARAMETER_NAMES = ("X0", "Y0", "Z0", "omega", "phi", "kappa", "f", "x0", "y0")
"""Order of the nine parameters of the collinearity model (exterior, then interior)."""


def collinearity_points(M: Float[Array, "3 3"], X0: Float[Array, 3], f, x0, y0,
                        points: Float[Array, "n 3"], aspect=1.0,
                        dist: Float[Array, 12] | None = None) -> Float[Array, "n 2"]:
    """The collinearity equations for the points of one frame, with the rotation as a matrix.

    ``M`` is the photogrammetric rotation (``[U, V, W] = M @ (X - X0)``), ``f, x0, y0`` the
    interior orientation in pixels.  Written element by element (no batched matrix products),
    the form the whole-video adjustment evaluates millions of times.
    """
    return image_of(camera_frame(M, X0, points), f, x0, y0, aspect, dist).T


def camera_frame(M: Float[Array, "3 3"], X0: Float[Array, 3],
                 points: Float[Array, "n 3"]) -> Float[Array, "3 n"]:
    """``[U, V, W] = M @ (X - X0)`` for every point, as three rows (element by element)."""
    d0, d1, d2 = (points[:, i] - X0[i] for i in range(3))
    return jnp.stack([M[j, 0] * d0 + M[j, 1] * d1 + M[j, 2] * d2 for j in range(3)])


def image_of(UVW: Float[Array, "3 n"], f, x0, y0, aspect=1.0,
             dist: Float[Array, 12] | None = None) -> Float[Array, "2 n"]:
    """Photogrammetric image coordinates ``(x, y)`` (two rows) of camera-frame points ``UVW``
    (:func:`camera_frame`): the collinearity equations' perspective division, distortion and
    interior orientation."""
    U, V, W = UVW[0], UVW[1], UVW[2]
    inv_w = 1.0 / W
    if dist is None:
        return jnp.stack([x0 - f * U * inv_w, y0 - f * aspect * V * inv_w])
    xd = distort(dist, jnp.stack([-U * inv_w, V * inv_w], -1))
    return jnp.stack([x0 + f * xd[:, 0], y0 - f * aspect * xd[:, 1]])


def collinearity(params: Float[Array, 9], point: Float[Array, 3], aspect=1.0,
                 dist: Float[Array, 12] | None = None) -> Float[Array, 2]:
    """Photogrammetric image coordinates ``(x, y)`` of one object point.

    Args:
        params: ``(X0, Y0, Z0, omega, phi, kappa, f, x0, y0)``; metres, radians, pixels.
        point: ``(X, Y, Z)`` in object coordinates (metres).
        aspect: ``fy / fx``.
        dist: OpenCV distortion coefficients ``(12,)``, or ``None`` for the ideal camera.
    """
    M = opk_to_matrix(params[3:6])
    return collinearity_points(M, params[0:3], params[6], params[7], params[8], point[None],
                               aspect, dist)[0]


def project_frame(params: Float[Array, 9], points: Float[Array, "n 3"], aspect=1.0,
                  dist=None) -> Float[Array, "n 2"]:
    """:func:`collinearity` for every point of a frame."""
    return jax.vmap(collinearity, in_axes=(None, 0, None, None))(params, points, aspect, dist)


def frame_residuals(params: Float[Array, 9], points: Float[Array, "n 3"],
                    observed: Float[Array, "n 2"], aspect=1.0, dist=None) -> Float[Array, "n 2"]:
    """Residuals ``v = observed - model`` (pixels) of one frame, photogrammetric coordinates."""
    return observed - project_frame(params, points, aspect, dist)


def b_matrix(params: Float[Array, 9], points: Float[Array, "n 3"], aspect=1.0,
             dist=None) -> Float[Array, "n 2 9"]:
    """The seeds' B matrix: ``d(x, y) / d(X0, Y0, Z0, omega, phi, kappa, f, x0, y0)`` per point.

    Computed by forward-mode autodiff of :func:`collinearity`.
    """
    jac = jax.jacfwd(collinearity)
    return jax.vmap(jac, in_axes=(None, 0, None, None))(params, points, aspect, dist)


def parameters_from_pose(camera: Camera, X0: Float[Array, 3],
                         opk: Float[Array, 3]) -> Float[Array, 9]:
    """The nine-parameter vector of a camera (``f = fx``, ``x0 = y0 = 0``) and exterior pose."""
    z = jnp.zeros_like(camera.fx)
    return jnp.concatenate([jnp.asarray(X0), jnp.asarray(opk), jnp.stack([camera.fx, z, z])])


def normalised_cost(Xc: Float[Array, "n 3"], xn: Float[Array, "n 2"], w: Float[Array, " n"],
                    front: bool = False):
    """Sum of squared reprojection errors of camera-frame points ``Xc`` against normalised image
    points ``xn`` (weights ``w``), the closed-form starts' cost.  ``front``: infinite when a
    visible point is not in front of the camera (a pinhole cost cannot tell a pose from its
    mirror twin behind the camera); otherwise depths are clamped away from zero."""
    z = Xc[:, 2]
    if front:
        ok = jnp.all(jnp.where(w > 0, z > 0, True))
        z = jnp.where(z > 0, z, 1.0)
    else:
        z = jnp.where(jnp.abs(z) > 1e-12, z, 1e-12)
    e = xn - Xc[:, :2] / z[:, None]
    c = jnp.sum(w * jnp.sum(e * e, -1))
    return jnp.where(ok, c, jnp.inf) if front else c

