"""Camera model against OpenCV: projection, undistortion, files."""

import json

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxresect import Camera
from jaxresect.camera import distort, undistort

from conftest import central_difference


def strong_camera(rng, n_dist):
    """A random camera with strong distortion (barrel/pincushion, tangential, rational, prism)."""
    K = np.array([[rng.uniform(600, 1600), 0, rng.uniform(300, 340)],
                  [0, 0, rng.uniform(220, 260)], [0, 0, 1.0]])
    K[1, 1] = K[0, 0] * rng.uniform(0.95, 1.05)
    d = np.array([rng.uniform(-0.45, 0.45), rng.uniform(-0.25, 0.25), rng.uniform(-0.01, 0.01),
                  rng.uniform(-0.01, 0.01), rng.uniform(-0.1, 0.1), rng.uniform(-0.2, 0.2),
                  rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.05), rng.uniform(-0.01, 0.01),
                  rng.uniform(-0.005, 0.005), rng.uniform(-0.01, 0.01),
                  rng.uniform(-0.005, 0.005)])[:n_dist]
    return Camera.from_opencv(K, d, (640, 480))


@pytest.mark.parametrize("n_dist", [4, 5, 8, 12])
def test_project_matches_opencv(rng, n_dist):
    for _ in range(8):
        cam = strong_camera(rng, n_dist)
        X = rng.uniform([-2, -1.5, 3], [2, 1.5, 8], (40, 3))
        rvec = rng.normal(size=3) * 0.3
        tvec = rng.normal(size=3) * 0.3
        ours = np.asarray(cam.project(X, rvec, tvec))
        ref = cv2.projectPoints(X, rvec, tvec, np.asarray(cam.K), cam.dist_opencv())[0][:, 0]
        assert np.abs(ours - ref).max() < 1e-9


@pytest.mark.parametrize("n_dist", [5, 8, 12])
def test_undistort_matches_opencv(rng, n_dist):
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 500, 1e-30)
    for _ in range(8):
        cam = strong_camera(rng, n_dist)
        xn = rng.uniform(-0.4, 0.4, (60, 2))
        uv = np.asarray(cam.normalised_to_pixels(distort(cam.dist, jnp.asarray(xn))))
        ours = np.asarray(cam.undistort_points(uv))
        ref = cv2.undistortPoints(uv[:, None], np.asarray(cam.K), cam.dist_opencv(), None, None,
                                  None, crit)[:, 0]
        assert np.abs(ours - ref).max() < 1e-12
        assert np.abs(ours - xn).max() < 1e-12  # and it is the true inverse


def test_undistort_pixels_roundtrip(rng):
    cam = strong_camera(rng, 5)
    uv = rng.uniform([0, 0], [639, 479], (50, 2))
    ideal = np.asarray(cam.undistort_pixels(uv))
    xn = np.asarray(cam.pixels_to_normalised(ideal))
    back = np.asarray(cam.normalised_to_pixels(distort(cam.dist, jnp.asarray(xn))))
    assert np.abs(back - uv).max() < 1e-9


@pytest.mark.slow
def test_undistort_gradient_is_implicit_inverse(rng):
    cam = strong_camera(rng, 8)
    xd = jnp.asarray(rng.uniform(-0.3, 0.3, 2))
    J = np.asarray(jax.jacfwd(lambda p: undistort(cam.dist, p))(xd))
    Jd = np.asarray(jax.jacfwd(lambda p: distort(cam.dist, p))(undistort(cam.dist, xd)))
    np.testing.assert_allclose(J @ Jd, np.eye(2), atol=1e-10)
    # with respect to the distortion coefficients, against central differences
    g = np.asarray(jax.jacfwd(lambda d: undistort(d, xd))(cam.dist))
    fd = central_difference(lambda d: np.asarray(undistort(jnp.asarray(d), xd)),
                            np.asarray(cam.dist), 1e-6)
    np.testing.assert_allclose(g, fd, atol=1e-7)
    assert np.all(np.isfinite(np.asarray(jax.jacrev(lambda d: undistort(d, xd))(cam.dist))))


def test_projection_gradient_wrt_intrinsics(rng):
    cam = strong_camera(rng, 5)
    X = rng.uniform([-1, -1, 4], [1, 1, 6], (5, 3))
    r, t = np.zeros(3), np.zeros(3)

    def f(fx):
        c = Camera(fx, cam.fy, cam.cx, cam.cy, cam.dist)
        return c.project(X, r, t)

    g = np.asarray(jax.jacfwd(f)(cam.fx))
    fd = central_difference(lambda v: np.asarray(f(float(v))), np.asarray(cam.fx), 1e-4)
    np.testing.assert_allclose(g, fd, rtol=1e-7, atol=1e-8)


def test_file_roundtrips(tmp_path, rng):
    cam = strong_camera(rng, 5)
    for name in ("cam.json", "cam.yml", "cam.xml"):
        p = tmp_path / name
        cam.save(p)
        back = Camera.load(p)
        np.testing.assert_allclose(np.asarray(back.K), np.asarray(cam.K), rtol=0, atol=1e-9)
        np.testing.assert_allclose(back.dist_opencv(), cam.dist_opencv(), atol=1e-12)
        assert back.image_size == (640, 480)


def test_reads_opencv_calibration_sample_format(tmp_path):
    # Written by OpenCV itself, as the calibration sample does (distortion as a 1x5 row).
    p = tmp_path / "out_camera_data.yml"
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    fs.write("calibration_time", "today")
    fs.write("image_width", 1280)
    fs.write("image_height", 720)
    fs.write("camera_matrix", np.array([[1400.0, 0, 640.5], [0, 1401.0, 360.25], [0, 0, 1]]))
    fs.write("distortion_coefficients", np.array([[-0.1, 0.02, 0.001, -0.0005, 0.0]]))
    fs.write("avg_reprojection_error", 0.2)
    fs.release()
    cam = Camera.load(p)
    assert cam.image_size == (1280, 720)
    assert float(cam.fy) == 1401.0 and float(cam.cx) == 640.5
    np.testing.assert_allclose(cam.dist_opencv(), [-0.1, 0.02, 0.001, -0.0005, 0.0])


def test_camera_file_errors(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        Camera.load(tmp_path / "nope.json")
    p = tmp_path / "c.json"
    p.write_text(json.dumps({"fx": 800, "fy": 800, "cx": 320}))
    with pytest.raises(ValueError, match=r"c\.json: missing field 'cy'"):
        Camera.load(p)
    p.write_text(json.dumps({"fx": "abc", "fy": 800, "cx": 320, "cy": 240}))
    with pytest.raises(ValueError, match=r"field 'fx' must be a number"):
        Camera.load(p)
    p.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        Camera.load(p)
    p.write_text(json.dumps({"fx": 800, "fy": 800, "cx": 320, "cy": 240, "dist": [0.1, 0.2, 0.3]}))
    with pytest.raises(ValueError, match="distortion coefficients"):
        Camera.load(p)
    y = tmp_path / "c.yml"
    fs = cv2.FileStorage(str(y), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", np.eye(3))
    fs.release()
    with pytest.raises(ValueError, match=r"c\.yml: missing field 'distortion_coefficients'"):
        Camera.load(y)
    bad = tmp_path / "garbage.xml"
    bad.write_text("<<<this is not xml")
    with pytest.raises(ValueError, match="garbage.xml"):
        Camera.load(bad)
    with pytest.raises(ValueError, match="skew"):
        Camera.from_opencv(np.array([[800.0, 2.0, 320], [0, 800, 240], [0, 0, 1]]))
    with pytest.raises(ValueError, match="tau"):
        Camera.from_opencv(np.diag([800.0, 800, 1]), np.r_[np.zeros(12), 0.1, 0.0])


def test_photogrammetric_view():
    cam = Camera.from_opencv(np.array([[1400.0, 0, 650.0], [0, 1400.0, 350.0], [0, 0, 1]]),
                             None, (1280, 720))
    pg = cam.photogrammetric()
    assert pg == {"f": 1400.0, "x0": 0.0, "y0": 0.0, "aspect": 1.0}
    pc = cam.photogrammetric("image_centre")
    assert pc["x0"] == pytest.approx(650.0 - 639.5) and pc["y0"] == pytest.approx(359.5 - 350.0)
    uv = jnp.array([[700.0, 300.0]])
    np.testing.assert_allclose(np.asarray(cam.to_photo(uv)), [[50.0, 50.0]])
    np.testing.assert_allclose(np.asarray(cam.from_photo(cam.to_photo(uv))), uv)
    c2 = cam.with_interior(1500.0, 2.0, 3.0)
    assert float(c2.fx) == 1500.0 and float(c2.cx) == 652.0 and float(c2.cy) == 347.0
