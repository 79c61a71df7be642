"""Chessboards: the physical numbering and the corner checks, on real photographs and on
rendered boards.

Real photographs: OpenCV's 26 calibration samples (tests/data/chessboard, README there), with
OpenCV's published calibration of the left camera.  References, all independent of the
tracker's detector (``findChessboardCornersSB``):

* OpenCV's classic ``findChessboardCorners``, which numbers these boards physically (the
  published extrinsics refer to its numbering), refined by ``cornerSubPix`` with a 5 x 5 px
  half window.  (OpenCV's sample used 11 x 11, which on the oblique views reaches the edges
  of other squares: 4.8 px off at ``c45`` of left02, where the published calibration's
  residual is 1.18 px.)
* the published extrinsics, and a calibration recomputed from the classic corners.

Rendered boards: the simulator's ground truth at several roll angles, upside down included.
"""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from jaxresect.camera import Camera
from jaxresect.synthetic import RegularWaves, RenderOptions, plane_scene, simulate, textures
from jaxresect.tracking import Drop, board_targets, track
from jaxresect.tracking.chessboard import check_corners, is_symmetric, physical_order

DATA = Path(__file__).parent / "data" / "chessboard"
CALIBRATION = DATA / "left_intrinsics.yml"
IDS = [f"c{k}" for k in range(54)]
CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 1e-3)


def _classic(gray, window):
    ok, c = cv2.findChessboardCorners(
        gray, (9, 6), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    assert ok
    return cv2.cornerSubPix(gray, c, (window, window), (-1, -1), CRITERIA).reshape(-1, 2)


@pytest.fixture(scope="module")
def photos():
    """Per camera: the photos, the classic corners (5 x 5 and OpenCV's 11 x 11 window) and the
    tracker's result on the photo sequence."""
    out = {}
    for cam in ("left", "right"):
        files = sorted(DATA.glob(f"{cam}*.jpg"))
        grays = [cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in files]
        out[cam] = dict(files=files, grays=grays,
                        c5=[_classic(g, 5) for g in grays], c11=[_classic(g, 11) for g in grays],
                        res=track(str(DATA / f"{cam}*.jpg"), pattern="chessboard:9x6"))
    return out


def _corners(res, i):
    return res.xy[i, [res.ids.index(t) for t in IDS]]


# ------------------------------------------------------------------------ real photographs
@pytest.mark.parametrize("cam", ["left", "right"])
def test_photos_numbered_physically_no_corner_missing(photos, cam):
    p = photos[cam]
    assert len(p["files"]) == 13
    assert p["res"].stats["drops"] == {}
    for i, (gray, ref) in enumerate(zip(p["grays"], p["c5"])):
        xy = _corners(p["res"], i)
        assert np.isfinite(xy).all(), p["files"][i].name  # classic finds the board: all 54
        d = np.linalg.norm(xy - ref, axis=1)
        # the numbers (measured: medians 0.08-0.17 px, at most 0.44 px)
        assert np.median(d) <= 0.2 and d.max() <= 2.0, (p["files"][i].name, d.max())
        # the first inner square (c0, c1, c10, c9) is black: darker than its neighbour
        def level(a, b, c, e):
            x, y = (xy[a] + xy[b] + xy[c] + xy[e]) / 4
            return float(gray[int(round(y)), int(round(x))])
        assert level(0, 1, 10, 9) + 40 < level(1, 2, 11, 10), p["files"][i].name


def test_detector_blunders_on_a_real_photo_are_repaired(photos):
    """On left02 ``findChessboardCornersSB`` (``CALIB_CB_ACCURACY``) puts corners more than
    1 px off (the issue's 7.6 px was against an 11 x 11 ``cornerSubPix``): the cross-check
    repairs them."""
    p = photos["left"]
    gray, ref = p["grays"][1], p["c5"][1]
    ok, sb = cv2.findChessboardCornersSB(gray, (9, 6),
                                         flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
    sb, how = physical_order(gray, sb.reshape(-1, 2), 9, 6)
    assert how == "colours"
    off = np.linalg.norm(sb - ref, axis=1) > 1.0
    assert off.any()
    chk = check_corners(gray, sb, 9, 6)
    assert not chk.dropped.any() and chk.repaired[off].all()
    assert np.linalg.norm(chk.xy - ref, axis=1).max() < 0.5
    np.testing.assert_allclose(chk.xy, _corners(p["res"], 1), atol=0.02)


def test_photos_poses_against_the_calibrations(photos):
    """Poses with the published camera and ``board_targets``: none turned; within 0.1 deg of
    the published extrinsics wherever the published calibration's own corners were sound,
    and of a calibration recomputed from the classic corners on every photo."""
    p = photos["left"]
    fs = cv2.FileStorage(str(CALIBRATION), cv2.FILE_STORAGE_READ)
    extrinsics = fs.getNode("extrinsic_parameters").mat()
    per_view = fs.getNode("per_view_reprojection_errors").mat().ravel()
    fs.release()
    t_ids, X = board_targets("chessboard:9x6", 0.025)
    assert t_ids == IDS
    res = track(str(DATA / "left*.jpg"), pattern="chessboard:9x6", camera=str(CALIBRATION),
                targets=(t_ids, X))

    def angle(r1, r2):
        R = cv2.Rodrigues(np.asarray(r1, float))[0].T @ cv2.Rodrigues(np.asarray(r2, float))[0]
        return np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))

    published = np.array([angle(res.rvec[i], extrinsics[i, :3]) for i in range(13)])
    # the published calibration fits its own corners of left02, left09 and left13 poorly
    # (per-view residuals 1.18, 0.30, 0.38 px; there its 11 x 11 cornerSubPix corners are
    # 4.8, 1.2 and 2.8 px from the 5 x 5 ones), and its poses of them are off by as much
    sound = per_view <= 0.25
    assert sound.sum() == 10
    assert np.linalg.norm(p["c11"][1] - p["c5"][1], axis=1).max() > 4.0
    assert published.max() < 1.0  # no pose turned (the issue: 7 of 13 were 179.9 deg off)
    assert published[sound].max() <= 0.1
    np.testing.assert_allclose(res.tvec[sound], extrinsics[sound, 3:], atol=5e-4)
    # the board faces the camera in board_targets' axes: its z axis points away
    for rv, tv in zip(res.rvec, res.tvec):
        assert cv2.Rodrigues(rv)[0][2, 2] > 0 and tv[2] > 0
    # an independent calibration from the classic corners: every pose within 0.1 deg
    obj = X.astype(np.float32)
    _, K, dist, rvecs, _ = cv2.calibrateCamera(
        [obj] * 13, [c.reshape(-1, 1, 2).astype(np.float32) for c in p["c5"]], (640, 480),
        None, None, flags=cv2.CALIB_FIX_ASPECT_RATIO)
    for i in range(13):
        ok, rv, tv = cv2.solvePnP(X, _corners(p["res"], i), K, dist)
        assert angle(rv.ravel(), rvecs[i].ravel()) <= 0.1


# ------------------------------------------------------------------------ rendered boards
def _rolled_clip(cols, rows, roll_deg, frames=2, size=(480, 360), f=520.0):
    """A chessboard texture (first inner square black) seen with the camera rolled by
    ``roll_deg`` about its axis; truth ids ``c{k}`` in the physical numbering."""
    tex, corners = textures.chessboard_texture(cols, rows, 24)
    ids = [f"c{k}" for k in range(cols * rows)]
    cam = Camera(f, f, size[0] / 2 - 3.2, size[1] / 2 + 2.1, [-0.12, 0.03, 0, 0, 0], *size)
    sc = plane_scene(tex, (0.5, 0.5 * tex.shape[0] / tex.shape[1]), cam, distance=1.3,
                     tilt_deg=(15.0, -12.0), point_ids=ids, points_texel=corners)
    th = np.deg2rad(roll_deg)
    Rz = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1.0]])
    sc = dataclasses.replace(sc, rvec=cv2.Rodrigues(Rz @ cv2.Rodrigues(sc.rvec)[0])[0].ravel(),
                             tvec=Rz @ sc.tvec)
    opts = RenderOptions(noise=1.5, defocus=0.5, jpeg_quality=95, occlusion_rate=0,
                         lighting=0.05)
    sim = simulate(sc, RegularWaves(amplitude=(0.03, 0.02, 0.03, 3.0, 3.0, 4.0)),
                   seconds=frames / 30, fps=30, options=opts)
    return sim, [sim.render(k) for k in range(sim.n_frames)], ids


@pytest.mark.parametrize("cols,rows", [(9, 6), (6, 5)])
def test_rendered_boards_numbered_physically_at_every_roll(cols, rows):
    assert not is_symmetric(cols, rows)
    for roll in (0, 60, 135, 180, 250):
        sim, frames, ids = _rolled_clip(cols, rows, roll)
        res = track(frames, pattern=f"chessboard:{cols}x{rows}")
        xy = res.xy[:, [res.ids.index(t) for t in ids]]
        e = np.linalg.norm(xy - sim.xy[:, :len(ids)], axis=-1)
        assert np.isfinite(e).all(), roll
        # measured: 0.005-0.035 px RMS, at most 0.07 px
        assert np.sqrt(np.mean(e**2)) < 0.05 and e.max() < 0.15, (roll, e.max())


def test_board_lost_and_found_turned_keeps_its_physical_ids():
    """One video: the board, then a blank frame (lost), then the board upside down (the
    camera rolled by 180 degrees): the ids stay physical throughout."""
    sim0, frames0, ids = _rolled_clip(9, 6, 10)
    sim1, frames1, _ = _rolled_clip(9, 6, 190)
    blank = np.full_like(frames0[0], 128)
    res = track(frames0 + [blank] + frames1, pattern="chessboard:9x6")
    xy = res.xy[:, [res.ids.index(t) for t in ids]]
    truth = np.concatenate([sim0.xy[:, :54], np.full((1, 54, 2), np.nan), sim1.xy[:, :54]])
    assert not np.isfinite(xy[2]).any()
    e = np.linalg.norm(np.delete(xy - truth, 2, axis=0), axis=-1)
    assert np.isfinite(e).all() and e.max() < 0.15


def test_symmetric_board_warns_and_keeps_its_relative_ids():
    assert is_symmetric(8, 6) and is_symmetric(7, 7) and not is_symmetric(9, 6)
    for roll in (0, 180):
        sim, frames, ids = _rolled_clip(8, 6, roll, frames=3)
        with pytest.warns(UserWarning, match="relative"):
            res = track(frames, pattern="chessboard:8x6")
        assert "ChArUco" in res.stats["warnings"][0]
        xy = res.xy[:, [res.ids.index(t) for t in ids]]
        truth = sim.xy[:, :len(ids)]
        e = np.linalg.norm(xy - truth, axis=-1)
        e_turned = np.linalg.norm(xy - truth[:, ::-1], axis=-1)
        # one numbering or the other, the same in every frame, to the rendered accuracy
        best = e if np.median(e) < np.median(e_turned) else e_turned
        assert np.sqrt(np.mean(best**2)) < 0.05


def test_corner_blunders_are_dropped_by_reason():
    """A speck or a smear on one corner in one frame: that corner is dropped (reason
    ``corner``), never reported off its place, and the others are untouched."""
    sim, frames, ids = _rolled_clip(9, 6, 30)
    for j, mark in ((0, "speck"), (31, "smear")):
        fr = [f.copy() for f in frames]
        x, y = sim.xy[1, j]
        if mark == "speck":
            cv2.circle(fr[1], (int(x + 3), int(y - 2)), 3, (60, 60, 60), -1, cv2.LINE_AA)
        else:
            cv2.line(fr[1], (int(x - 6), int(y + 3)), (int(x + 6), int(y + 1)), (200, 200, 200),
                     2, cv2.LINE_AA)
        res = track(fr, pattern="chessboard:9x6")
        col = res.ids.index(ids[j])
        assert res.reason[1, col] == Drop.CORNER and not res.observed[1, col]
        assert res.stats["drops"] == {"corner": 1}
        xy = res.xy[:, [res.ids.index(t) for t in ids]]
        e = np.linalg.norm(xy - sim.xy[:, :54], axis=-1)
        assert np.nanmax(e) < 0.15


def test_physical_order_any_detector_numbering():
    """Whichever of the board's numberings a detector reports (either end, mirrored), the
    same physical one comes back; a board whose colours do not show is left undecided."""
    sim, frames, ids = _rolled_clip(9, 6, 100, frames=1)
    gray = cv2.cvtColor(frames[0], cv2.COLOR_BGR2GRAY)
    truth = sim.xy[0, :54]
    G = truth.reshape(6, 9, 2)
    for given in (truth, truth[::-1], G[:, ::-1].reshape(-1, 2), G[::-1].reshape(-1, 2)):
        xy, how = physical_order(gray, given, 9, 6)
        assert how == "colours"
        np.testing.assert_array_equal(xy, truth)
    flat = np.full_like(gray, 128)
    assert physical_order(flat, truth, 9, 6)[1] == "undecided"
    assert physical_order(flat, truth, 9, 6)[0] is None
    xy, how = physical_order(flat, truth[::-1], 9, 6, previous=truth + 0.5)
    assert how == "previous"
    np.testing.assert_array_equal(xy, truth)


def test_track_command_prints_the_symmetric_board_warning(tmp_path, capsys):
    from jaxresect.cli import main

    sim, frames, _ = _rolled_clip(8, 6, 0, frames=1)
    cv2.imwrite(str(tmp_path / "f0.png"), frames[0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the command prints it, it does not raise it
        rc = main(["track", str(tmp_path / "*.png"), "--pattern", "chessboard:8x6", "--out",
                   str(tmp_path / "obs.csv"), "--no-progress"])
    assert rc == 0
    assert "warning: chessboard 8x6" in capsys.readouterr().out


# ------------------------------------------------------------------------ ChArUco photographs
CHARUCO = Path(__file__).parent / "data" / "charuco"
CHARUCO_SPEC = "charuco:DICT_6X6_250:5x7:0.5"


@pytest.mark.parametrize("name,expect", [("choriginal.jpg", 24),
                                         ("chocclusion_original.jpg", 16)])
def test_charuco_photos_ids_from_the_markers_refined_and_checked(name, expect):
    """Every corner OpenCV's ChArUco detector finds is kept, under the id its markers give
    (the pose from the tutorial camera's calibration fits them all to 0.32 px, where a wrong
    id would be a square off), and refined: the corners fit that pose better than the
    detector's own (RMS 0.14-0.16 px against 0.17-0.22)."""
    img = cv2.imread(str(CHARUCO / name))
    fs = cv2.FileStorage(str(CHARUCO / "tutorial_camera_charuco.yml"), cv2.FILE_STORAGE_READ)
    K, dist = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    fs.release()
    board = cv2.aruco.CharucoBoard((5, 7), 0.04, 0.02,
                                   cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250))
    cc, cid, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(img)
    raw = {f"c{int(i)}": p for i, p in zip(cid.ravel(), cc.reshape(-1, 2))}
    res = track([img], pattern=CHARUCO_SPEC)
    assert len(raw) == expect and res.observed.sum() == expect
    assert res.stats["drops"] == {}
    t_ids, X = board_targets(CHARUCO_SPEC, 0.04)
    seen = [t for j, t in enumerate(res.ids) if res.observed[0, j]]
    assert set(seen) == set(raw)
    P = np.array([X[t_ids.index(t)] for t in seen])

    def fit(x):
        ok, rv, tv = cv2.solvePnP(P, x, K, dist)
        r = np.linalg.norm(cv2.projectPoints(P, rv, tv, K, dist)[0].reshape(-1, 2) - x, axis=1)
        return np.sqrt(np.mean(r**2)), r.max()

    ours = np.array([res.xy[0, res.ids.index(t)] for t in seen])
    theirs = np.array([raw[t] for t in seen])
    (rms, worst), (rms_raw, _) = fit(ours), fit(theirs)
    assert worst < 0.4 and rms < rms_raw
    assert np.linalg.norm(ours - theirs, axis=1).max() < 0.5


def test_charuco_corner_blunder_dropped():
    """A smear across one ChArUco corner of the real photo: that corner is dropped (reason
    ``corner``), the others stay where they were."""
    img = cv2.imread(str(CHARUCO / "choriginal.jpg"))
    base = track([img], pattern=CHARUCO_SPEC)
    j = base.ids.index("c10")
    x, y = base.xy[0, j]
    cv2.line(img, (int(x - 5), int(y + 2)), (int(x + 5), int(y + 1)), (220, 220, 220), 2,
             cv2.LINE_AA)
    res = track([img], pattern=CHARUCO_SPEC)
    assert res.reason[0, res.ids.index("c10")] == Drop.CORNER
    assert res.stats["drops"] == {"corner": 1}
    others = [t for t in base.ids if t != "c10"]
    a = res.xy[0, [res.ids.index(t) for t in others]]
    b = base.xy[0, [base.ids.index(t) for t in others]]
    np.testing.assert_allclose(a, b, atol=0.05)


def test_pose_residual_check_applies_to_board_corners():
    """With ``--camera --targets``, a board corner whose target is wrong (c20 moved by 10 mm)
    is dropped in every photo as an outlier of the pose; nothing else is."""
    t_ids, X = board_targets("chessboard:9x6", 0.025)
    X = X.copy()
    X[20, 0] += 0.010
    res = track(str(DATA / "left*.jpg"), pattern="chessboard:9x6", camera=str(CALIBRATION),
                targets=(t_ids, X))
    j = res.ids.index("c20")
    assert (res.reason[:, j] == Drop.OUTLIER).all()
    assert res.stats["drops"] == {"outlier": 13}


# ------------------------------------------------------------------------ ArUco photographs
ARUCO = Path(__file__).parent / "data" / "aruco"
DICT = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250)


def _camera_file(path):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    K, dist = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    fs.release()
    return K, dist


def _markers(res):
    """The tracked frame's markers: ``{marker id: corners (4, 2)}``."""
    out = {}
    for j, t in enumerate(res.ids):
        if res.observed[0, j]:
            m, k = t.split(":")
            out.setdefault(int(m), np.full((4, 2), np.nan))[int(k)] = res.xy[0, j]
    return out


def _opencv_markers(gray, method):
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = method
    corners, ids, _ = cv2.aruco.ArucoDetector(DICT, params).detectMarkers(gray)
    return {int(i): np.asarray(c, float).reshape(4, 2) for i, c in zip(ids.ravel(), corners)}


OPENCV_REFINEMENTS = (cv2.aruco.CORNER_REFINE_SUBPIX, cv2.aruco.CORNER_REFINE_CONTOUR)


def test_aruco_photo_markers_are_squares():
    """OpenCV's single-marker tutorial photo (6 ``DICT_6X6_250`` markers, tutorial camera):
    every marker OpenCV finds is found, under its id, with its four corners; each marker's
    corners fit the pose of a square (IPPE + LM, 2 degrees of freedom to spare) to RMS
    0.150 px, against OpenCV's 0.114 (``CORNER_REFINE_SUBPIX``) and 0.210 px (``CONTOUR``).
    (A square fit does not see a marker shrunk by blur; the known board below does.)"""
    img = cv2.imread(str(ARUCO / "singlemarkersoriginal.jpg"))
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    K, dist = _camera_file(ARUCO / "tutorial_camera_params.yml")
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)

    def square_fit(markers):
        r = []
        for x in markers.values():
            ok, rv, tv = cv2.solvePnP(square, x, K, dist, flags=cv2.SOLVEPNP_IPPE)
            rv, tv = cv2.solvePnPRefineLM(square, x, K, dist, rv, tv)
            r.append(np.linalg.norm(cv2.projectPoints(square, rv, tv, K, dist)[0].reshape(4, 2)
                                    - x, axis=1))
        return np.sqrt(np.mean(np.concatenate(r) ** 2))

    ours = _markers(track([img], pattern="aruco:DICT_6X6_250"))
    theirs = [_opencv_markers(gray, m) for m in OPENCV_REFINEMENTS]
    assert set(ours) == set(theirs[0]) == {23, 40, 62, 98, 124, 203}
    assert all(np.isfinite(x).all() for x in ours.values())
    for m, x in ours.items():  # the same corner, in the same order
        assert np.linalg.norm(x - theirs[1][m], axis=1).max() < 1.5
    rms = square_fit(ours)
    assert rms < 0.17 and rms < 1.5 * min(square_fit(t) for t in theirs)


@pytest.mark.parametrize("name", ["choriginal.jpg", "chocclusion_original.jpg"])
def test_aruco_photo_markers_on_a_known_board(name):
    """The markers of the ChArUco tutorial photos, as plain ArUco markers: the board's
    chessboard corners fix its pose (tutorial camera), which places every marker corner.
    Against those places the tracker's marker corners are off by RMS 0.59 / 0.51 px (the
    print's own placement error included), OpenCV's refinements by 0.91-0.99 px at best; their
    sides measure 19.7-19.8 mm of the 20 mm printed, OpenCV's 19.0-19.5 mm (the blur pulls
    a marker's L-corners inwards)."""
    img = cv2.imread(str(CHARUCO / name))
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    K, dist = _camera_file(CHARUCO / "tutorial_camera_charuco.yml")
    board = cv2.aruco.CharucoBoard((5, 7), 0.04, 0.02, DICT)
    places = {int(i): np.asarray(p, float).reshape(4, 3)
              for i, p in zip(board.getIds().ravel(), board.getObjPoints())}
    res = track([img], pattern=CHARUCO_SPEC)
    t_ids, X = board_targets(CHARUCO_SPEC, 0.04)
    seen = [j for j in range(len(res.ids)) if res.observed[0, j]]
    P = np.array([X[t_ids.index(res.ids[j])] for j in seen])
    ok, rv, tv = cv2.solvePnP(P, res.xy[0, seen], K, dist, flags=cv2.SOLVEPNP_IPPE)
    rv, tv = cv2.solvePnPRefineLM(P, res.xy[0, seen], K, dist, rv, tv)
    R = cv2.Rodrigues(rv)[0]

    def errors(markers):
        r = [np.linalg.norm(cv2.projectPoints(places[m], rv, tv, K, dist)[0].reshape(4, 2) - x,
                            axis=1) for m, x in markers.items()]
        return np.sqrt(np.mean(np.concatenate(r) ** 2))

    def side_mm(markers):
        # corners back onto the board plane (z = 0), then the mean side length
        out = []
        for x in markers.values():
            u = cv2.undistortPoints(x.reshape(-1, 1, 2), K, dist).reshape(-1, 2)
            rays = np.c_[u, np.ones(4)]
            s = (R[:, 2] @ tv.ravel()) / (rays @ R[:, 2])
            Y = (rays * s[:, None] - tv.ravel()) @ R
            out.append(np.linalg.norm(np.roll(Y, -1, 0) - Y, axis=1).mean())
        return 1000 * np.mean(out)

    ours = _markers(track([img], pattern="aruco:DICT_6X6_250"))
    theirs = [_opencv_markers(gray, m) for m in OPENCV_REFINEMENTS]
    assert set(ours) == set(theirs[0])
    rms, rms_cv = errors(ours), min(errors(t) for t in theirs)
    assert rms < 0.65 and rms < 0.65 * rms_cv
    assert abs(side_mm(ours) - 20.0) < 0.3
    assert abs(side_mm(ours) - 20.0) < 0.6 * min(abs(side_mm(t) - 20.0) for t in theirs)
