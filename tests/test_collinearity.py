"""Collinearity equations and their B matrix: OpenCV, finite differences, the textbook partials."""

import cv2
import jax.numpy as jnp
import numpy as np

from jaxresect import Camera
from jaxresect.collinearity import b_matrix, collinearity, frame_residuals, project_frame
from jaxresect.rotations import opencv_to_pg

from conftest import central_difference, random_frame


def params_of(cam, rvec, tvec):
    X0, opk = opencv_to_pg(jnp.asarray(rvec), jnp.asarray(tvec))
    return jnp.concatenate([X0, opk, jnp.array([float(cam.fx), 0.0, 0.0])])


def test_collinearity_equals_opencv_projection_with_distortion(rng):
    cam = Camera.from_opencv(np.array([[1400.0, 0, 640], [0, 1390.0, 360], [0, 0, 1]]),
                             [-0.25, 0.1, 0.002, -0.001, -0.02, 0.01, 0.0, 0.003])
    for _ in range(5):
        X, rvec, tvec = random_frame(rng)
        p = params_of(cam, rvec, tvec)
        xy = np.asarray(project_frame(p, jnp.asarray(X), float(cam.fy / cam.fx), cam.dist))
        uv = cv2.projectPoints(X, rvec, tvec, np.asarray(cam.K), cam.dist_opencv())[0][:, 0]
        np.testing.assert_allclose(np.asarray(cam.from_photo(xy)), uv, atol=1e-9)
        r = frame_residuals(p, jnp.asarray(X), cam.to_photo(uv), float(cam.fy / cam.fx), cam.dist)
        assert np.abs(np.asarray(r)).max() < 1e-9


def test_b_matrix_against_finite_differences(rng):
    dist = jnp.asarray([-0.2, 0.05, 0.001, 0.002, 0.01, 0, 0, 0, 0, 0, 0, 0])
    cam = Camera(1000.0, 1000.0, 320.0, 240.0, dist)
    X, rvec, tvec = random_frame(rng, n=6)
    p = params_of(cam, rvec, tvec).at[7:].set(jnp.array([1.5, -2.0]))
    B = np.asarray(b_matrix(p, jnp.asarray(X), 1.0, cam.dist))
    assert B.shape == (6, 2, 9)
    fd = central_difference(lambda v: np.asarray(project_frame(jnp.asarray(v), jnp.asarray(X),
                                                               1.0, cam.dist)),
                            np.asarray(p), 1e-6)
    np.testing.assert_allclose(B, fd, rtol=1e-6, atol=1e-5)


def textbook_partials(params, point):
    """Closed-form partials of x = x0 - f r/q, y = y0 - f s/q (Wolf, Elements of Photogrammetry).

    Returns d(x, y)/d(X0, Y0, Z0, omega, phi, kappa, f, x0, y0) written out term by term
    (b11..b16, b21..b26), independent of jaxresect's rotation code.
    """
    XL, YL, ZL, w, p, k, f = (float(v) for v in params[:7])
    sw, cw, sp, cp, sk, ck = np.sin(w), np.cos(w), np.sin(p), np.cos(p), np.sin(k), np.cos(k)
    m11, m12, m13 = cp * ck, sw * sp * ck + cw * sk, -cw * sp * ck + sw * sk
    m21, m22, m23 = -cp * sk, -sw * sp * sk + cw * ck, cw * sp * sk + sw * ck
    m31, m32, m33 = sp, -sw * cp, cw * cp
    dX, dY, dZ = point[0] - XL, point[1] - YL, point[2] - ZL
    r = m11 * dX + m12 * dY + m13 * dZ
    s = m21 * dX + m22 * dY + m23 * dZ
    q = m31 * dX + m32 * dY + m33 * dZ
    b11 = f / q**2 * (r * (-m33 * dY + m32 * dZ) - q * (-m13 * dY + m12 * dZ))
    b12 = f / q**2 * (r * (cp * dX + sw * sp * dY - cw * sp * dZ)
                      - q * (-sp * ck * dX + sw * cp * ck * dY - cw * cp * ck * dZ))
    b13 = -f / q * (m21 * dX + m22 * dY + m23 * dZ)
    b14 = f / q**2 * (r * m31 - q * m11)
    b15 = f / q**2 * (r * m32 - q * m12)
    b16 = f / q**2 * (r * m33 - q * m13)
    b21 = f / q**2 * (s * (-m33 * dY + m32 * dZ) - q * (-m23 * dY + m22 * dZ))
    b22 = f / q**2 * (s * (cp * dX + sw * sp * dY - cw * sp * dZ)
                      - q * (sp * sk * dX - sw * cp * sk * dY + cw * cp * sk * dZ))
    b23 = f / q * (m11 * dX + m12 * dY + m13 * dZ)
    b24 = f / q**2 * (s * m31 - q * m21)
    b25 = f / q**2 * (s * m32 - q * m22)
    b26 = f / q**2 * (s * m33 - q * m23)
    # Wolf linearises x - x0 + f r/q; in his sign convention the camera-position partials are
    # -b14..-b16 and the angle partials are b11..b13 for (x0 - f r/q); see the textbook's (D-17).
    row_x = [-b14, -b15, -b16, b11, b12, b13, -r / q, 1.0, 0.0]
    row_y = [-b24, -b25, -b26, b21, b22, b23, -s / q, 0.0, 1.0]
    return np.array([row_x, row_y])


def test_b_matrix_against_textbook_closed_form(rng):
    for _ in range(5):
        X, rvec, tvec = random_frame(rng, n=5)
        cam = Camera(1200.0, 1200.0, 0.0, 0.0)
        p = params_of(cam, rvec, tvec)
        B = np.asarray(b_matrix(p, jnp.asarray(X)))
        for i in range(len(X)):
            np.testing.assert_allclose(B[i], textbook_partials(np.asarray(p), X[i]),
                                       rtol=1e-9, atol=1e-7)


def test_collinearity_single_point_is_plain_function():
    p = jnp.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0, 1000.0, 1.0, 2.0])
    # camera at Z=10 looking down (photogrammetric -W axis): point below is at the principal point
    xy = np.asarray(collinearity(p, jnp.array([0.0, 0.0, 0.0])))
    np.testing.assert_allclose(xy, [1.0, 2.0])
    xy = np.asarray(collinearity(p, jnp.array([1.0, 0.5, 0.0])))
    np.testing.assert_allclose(xy, [1.0 + 100.0, 2.0 + 50.0])
