"""Rotations in the jaxlie manner: round trips on three kinds of samples, OpenCV, derivatives."""

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxresect import rotations as rot

from conftest import central_difference, random_rotation


def samples(rng, kind, n=25):
    """Rotation vectors: uniform rotations, exp(randn), near identity, near 180 degrees."""
    if kind == "uniform":
        return np.stack([cv2.Rodrigues(random_rotation(rng))[0].ravel() for _ in range(n)])
    if kind == "randn":
        return rng.normal(size=(n, 3))
    if kind == "identity":
        return rng.normal(size=(n, 3)) * 1e-7
    if kind == "pi":
        axis = rng.normal(size=(n, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        return axis * (np.pi - rng.uniform(0, 1e-6, (n, 1)))
    raise AssertionError(kind)


KINDS = ["uniform", "randn", "identity", "pi"]


@pytest.mark.parametrize("kind", KINDS)
def test_exp_matches_cv2_and_is_a_rotation(rng, kind):
    for w in samples(rng, kind):
        R = np.asarray(rot.so3_exp(jnp.asarray(w)))
        np.testing.assert_allclose(R, cv2.Rodrigues(w)[0], atol=1e-12)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("kind", KINDS)
def test_log_roundtrip_and_cv2(rng, kind):
    for w in samples(rng, kind):
        R = cv2.Rodrigues(w)[0]
        v = np.asarray(rot.so3_log(jnp.asarray(R)))
        # same rotation (the vector itself is unique for angles < pi)
        np.testing.assert_allclose(cv2.Rodrigues(v)[0], R, atol=1e-12)
        assert np.linalg.norm(v) <= np.pi + 1e-12
        if kind == "identity":  # cv2.Rodrigues rounds angles below ~1e-5 to zero; we do not
            np.testing.assert_allclose(v, w, rtol=1e-9, atol=1e-22)
        elif kind != "pi":
            np.testing.assert_allclose(v, cv2.Rodrigues(R)[0].ravel(), atol=1e-9)


@pytest.mark.parametrize("kind", KINDS)
def test_quaternion_roundtrips(rng, kind):
    for w in samples(rng, kind):
        q = rot.rodrigues_to_quaternion(jnp.asarray(w))
        np.testing.assert_allclose(np.asarray(rot.quaternion_to_matrix(q)), cv2.Rodrigues(w)[0],
                                   atol=1e-12)
        q2 = rot.matrix_to_quaternion(rot.quaternion_to_matrix(q))
        assert min(np.abs(q2 - q).max(), np.abs(q2 + q).max()) < 1e-12
        w2 = rot.quaternion_to_rodrigues(q)
        np.testing.assert_allclose(np.asarray(rot.so3_exp(w2)), cv2.Rodrigues(w)[0], atol=1e-12)


@pytest.mark.parametrize("kind", ["uniform", "randn", "identity"])
def test_opk_and_rpy_roundtrips(rng, kind):
    for w in samples(rng, kind):
        R = jnp.asarray(cv2.Rodrigues(w)[0])
        opk = rot.matrix_to_opk(R)
        np.testing.assert_allclose(np.asarray(rot.opk_to_matrix(opk)), R, atol=1e-12)
        rpy = rot.matrix_to_rpy(R)
        np.testing.assert_allclose(np.asarray(rot.rpy_to_matrix(rpy)), R, atol=1e-12)
    angles = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi], (25, 3))
    for a in angles:
        np.testing.assert_allclose(np.asarray(rot.matrix_to_opk(rot.opk_to_matrix(a))), a,
                                   atol=1e-12)
        np.testing.assert_allclose(np.asarray(rot.matrix_to_rpy(rot.rpy_to_matrix(a))), a,
                                   atol=1e-12)


def test_opk_is_the_seeds_sequence():
    w, p, k = 0.1, -0.2, 0.3
    Mo = np.array([[1, 0, 0], [0, np.cos(w), np.sin(w)], [0, -np.sin(w), np.cos(w)]])
    Mp = np.array([[np.cos(p), 0, -np.sin(p)], [0, 1, 0], [np.sin(p), 0, np.cos(p)]])
    Mk = np.array([[np.cos(k), np.sin(k), 0], [-np.sin(k), np.cos(k), 0], [0, 0, 1]])
    np.testing.assert_allclose(np.asarray(rot.opk_to_matrix(jnp.array([w, p, k]))), Mk @ Mp @ Mo,
                               atol=1e-15)
    # marine ZYX: small roll is a rotation about x
    R = np.asarray(rot.rpy_to_matrix(jnp.array([0.01, 0.0, 0.0])))
    np.testing.assert_allclose(R, cv2.Rodrigues(np.array([0.01, 0.0, 0.0]))[0], atol=1e-15)
    R = np.asarray(rot.rpy_to_matrix(jnp.array([0.1, 0.2, 0.3])))
    np.testing.assert_allclose(
        R, cv2.Rodrigues(np.array([0, 0, 0.3]))[0] @ cv2.Rodrigues(np.array([0, 0.2, 0]))[0]
        @ cv2.Rodrigues(np.array([0.1, 0, 0]))[0], atol=1e-15)


def test_pose_forms_roundtrip_and_project_identically(rng):
    from jaxresect import Camera

    cam = Camera.from_opencv(np.array([[900.0, 0, 320], [0, 900, 240], [0, 0, 1]]))
    for _ in range(10):
        rvec = cv2.Rodrigues(random_rotation(rng))[0].ravel()
        tvec = rng.normal(size=3) * 3
        X0, opk = rot.opencv_to_pg(jnp.asarray(rvec), jnp.asarray(tvec))
        r2, t2 = rot.pg_to_opencv(X0, opk)
        np.testing.assert_allclose(cv2.Rodrigues(np.asarray(r2))[0], cv2.Rodrigues(rvec)[0],
                                   atol=1e-12)
        np.testing.assert_allclose(np.asarray(t2), tvec, atol=1e-12)
        # X0 is the projection centre: it maps to the camera origin
        R = cv2.Rodrigues(rvec)[0]
        np.testing.assert_allclose(R @ np.asarray(X0) + tvec, 0, atol=1e-12)
        # and the photogrammetric collinearity equals OpenCV's projection
        X = np.asarray(X0) + R.T @ np.array([0.3, -0.2, 5.0])
        M = np.asarray(rot.opk_to_matrix(opk))
        U, V, W = M @ (X - np.asarray(X0))
        uv = np.asarray(cam.project(X[None], rvec, tvec))[0]
        np.testing.assert_allclose([uv[0] - 320, -(uv[1] - 240)], [-900 * U / W, -900 * V / W],
                                   atol=1e-9)


FUNCS = {
    "so3_exp": (rot.so3_exp, lambda w: w),
    "so3_log": (lambda R: rot.so3_log(R), lambda w: cv2.Rodrigues(w)[0]),
    "rodrigues_to_quaternion": (rot.rodrigues_to_quaternion, lambda w: w),
    "quaternion_to_rodrigues": (rot.quaternion_to_rodrigues,
                                lambda w: np.asarray(rot.rodrigues_to_quaternion(jnp.asarray(w)))),
    "matrix_to_rpy": (rot.matrix_to_rpy, lambda w: cv2.Rodrigues(w)[0]),
    "matrix_to_opk": (rot.matrix_to_opk, lambda w: cv2.Rodrigues(w)[0]),
}


@pytest.mark.parametrize("name", list(FUNCS))
@pytest.mark.parametrize("kind", ["uniform", "randn", "identity", "pi"])
def test_jacfwd_jacrev_finite_differences(rng, name, kind):
    f, make = FUNCS[name]
    if name in ("matrix_to_rpy", "matrix_to_opk") and kind == "pi":
        pytest.skip("Euler angles are not smooth at arbitrary 180-degree rotations")
    for w in samples(rng, kind, n=4):
        x = jnp.asarray(make(w))
        Jf = np.asarray(jax.jacfwd(f)(x))
        Jr = np.asarray(jax.jacrev(f)(x))
        assert np.all(np.isfinite(Jf)) and np.all(np.isfinite(Jr))
        np.testing.assert_allclose(Jf, Jr, atol=1e-10)
        if kind == "pi" and name in ("so3_log", "quaternion_to_rodrigues"):
            continue  # the log jumps at exactly pi (antipodal axis); finite derivative still finite
        h = 1e-9 if kind == "identity" else 1e-6
        fd = central_difference(lambda v: np.asarray(f(jnp.asarray(v))), np.asarray(x), h)
        np.testing.assert_allclose(Jf, fd, atol=2e-6)


def test_no_nan_gradients_at_exact_zero_and_pi():
    z = jnp.zeros(3)
    for f in (lambda w: rot.so3_exp(w).sum(), lambda w: rot.rodrigues_to_quaternion(w).sum(),
              lambda w: rot.so3_log(rot.so3_exp(w)).sum()):
        assert np.all(np.isfinite(np.asarray(jax.grad(f)(z))))
    I = jnp.eye(3)
    assert np.all(np.isfinite(np.asarray(jax.grad(lambda R: rot.so3_log(R).sum())(I))))
    Rpi = jnp.asarray(cv2.Rodrigues(np.array([np.pi, 0, 0]))[0])
    assert np.all(np.isfinite(np.asarray(jax.jacfwd(rot.so3_log)(Rpi))))
    assert np.all(np.isfinite(np.asarray(jax.jacrev(rot.matrix_to_quaternion)(Rpi))))
    q = jnp.array([1.0, 0, 0, 0])
    assert np.all(np.isfinite(np.asarray(jax.jacfwd(rot.quaternion_to_rodrigues)(q))))


def test_project_to_so3():
    A = np.asarray(rot.so3_exp(jnp.array([0.3, -0.1, 0.2]))) + 1e-3 * np.arange(9).reshape(3, 3)
    R = np.asarray(rot.project_to_so3(jnp.asarray(A)))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    U, _, Vt = np.linalg.svd(A)
    np.testing.assert_allclose(R, U @ Vt, atol=1e-12)
