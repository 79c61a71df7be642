"""A rig's calibration on OpenCV's stereo samples (left/right 9x6 chessboards) against
``cv2.stereoCalibrate`` on the same corners, and the command line's rig file."""

import cv2
import numpy as np
import pytest

import jaxresect as jr
from jaxresect.calibration import CalibrationOptions, calibrate_rig
from jaxresect.calibration.views import detect_views
from jaxresect.cli import main

DATA = "tests/data/chessboard"


@pytest.fixture(scope="module")
def corners():
    left, size, _ = detect_views(f"{DATA}/left*.jpg", "chessboard:9x6", 0.025)
    right, _, _ = detect_views(f"{DATA}/right*.jpg", "chessboard:9x6", 0.025)
    assert [v.position for v in left] == [v.position for v in right]
    return left, right, size


def _opencv(left, right, size):
    obj = [v.object_points.astype(np.float32) for v in left]
    i0 = [v.image_points.astype(np.float32) for v in left]
    i1 = [v.image_points.astype(np.float32) for v in right]
    _, K0, d0, _, _ = cv2.calibrateCamera(obj, i0, size, None, None)
    _, K1, d1, _, _ = cv2.calibrateCamera(obj, i1, size, None, None)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 300, 1e-12)
    return cv2.stereoCalibrate(obj, i0, i1, K0, d0, K1, d1, size,
                               flags=cv2.CALIB_USE_INTRINSIC_GUESS, criteria=crit)


def _angle_deg(Ra, Rb):
    return np.degrees(np.arccos(np.clip((np.trace(Ra @ Rb.T) - 1) / 2, -1, 1)))


def test_rig_against_stereo_calibrate_on_the_same_corners(corners, tmp_path):
    left, right, size = corners
    rms, K0, d0, K1, d1, R, T, E, F = _opencv(left, right, size)
    cal = calibrate_rig([[v.object_points for v in left], [v.object_points for v in right]],
                        [[v.image_points for v in left], [v.image_points for v in right]],
                        [size, size], options=CalibrationOptions(reject=None, blunder=None))
    rig = cal.rig
    # the same minimum: 1.4e-5 deg and 1.1e-7 of the baseline measured
    assert _angle_deg(np.asarray(rig.R[1]), R) < 1.5e-4
    assert np.linalg.norm(np.asarray(rig.T[1]) - T.ravel()) / np.linalg.norm(T) < 1e-6
    for cam, K, d in zip(rig.cameras, (K0, K1), (d0, d1)):
        np.testing.assert_allclose(np.asarray(cam.K), K, atol=1e-3)
        np.testing.assert_allclose(cam.dist_opencv()[:5], d.ravel(), atol=1e-5)
    assert cal.rms == pytest.approx(rms, rel=1e-6)
    # the sigmas: the baseline to a fraction of a millimetre, the rotation to 0.1 degree
    assert 1e-5 < float(np.max(rig.T_std[1])) < 5e-4
    assert 1e-3 < float(np.degrees(np.max(rig.rvec_std[1]))) < 0.2
    path = cal.save(tmp_path / "rig.yml")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    E2, F2 = fs.getNode("E").mat(), fs.getNode("F").mat()
    fs.release()
    np.testing.assert_allclose(E2, E, atol=1e-7)
    np.testing.assert_allclose(F2, F, rtol=1e-4, atol=1e-9)
    back = jr.Rig.load(path)
    np.testing.assert_allclose(np.asarray(back.T_std), np.asarray(rig.T_std), rtol=1e-12)


def test_a_view_one_camera_misses_still_serves_the_other(corners):
    left, right, size = corners
    img1 = [v.image_points for v in right]
    obj1 = [v.object_points for v in right]
    img1[3] = obj1[3] = None
    cal = calibrate_rig([[v.object_points for v in left], obj1],
                        [[v.image_points for v in left], img1], [size, size])
    assert cal.seen[3].tolist() == [True, False]
    _, _, _, _, _, R, T, _, _ = _opencv(left, right, size)
    # within three of its own sigmas of the full set's answer
    dT = np.abs(np.asarray(cal.rig.T[1]) - T.ravel())
    assert np.all(dT < 3 * np.asarray(cal.rig.T_std[1]))


def test_command_line_writes_a_rig_file(tmp_path, capsys):
    out = tmp_path / "rig.yml"
    rc = main(["calibrate", "--rig", f"{DATA}/left*.jpg", f"{DATA}/right*.jpg", "--pattern",
               "chessboard:9x6", "--square", "0.025", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "13 views, 13 seen by two cameras" in err
    rig = jr.Rig.load(out)
    assert rig.n == 2 and 0.08 < rig.baseline() < 0.09
    rc = main(["calibrate", "--rig", f"{DATA}/left*.jpg", "--pattern", "chessboard:9x6",
               "--square", "0.025", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.strip().splitlines()[-1].endswith(
        "argument '--rig': one input per camera, 2 to 8 cameras; got 1")
