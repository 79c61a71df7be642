"""Tracking against independent truth: the simulator's ground truth on rendered MJPG clips,
and OpenCV's pose for the outlier rejection.

Clips are small (640x360 or less, a few dozen frames) so that the module runs in seconds.
The small demo scene keeps the targets' size in pixels, which doubles their perspective bias
(area centroid vs projected centre, ~0.04 px): accuracy is asserted against the area centroid
tightly and against the projected centre at the issue's bound plus that bias.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from jaxresect.camera import Camera
from jaxresect.cli import main
from jaxresect.io import read_observations
from jaxresect.synthetic import (
    RegularWaves,
    RenderOptions,
    Visibility,
    default_scene,
    plane_scene,
    simulate,
    textures,
)
from jaxresect.synthetic.simulation import drift_out_of_view
from jaxresect.tracking import (
    ConstantVelocity,
    Drop,
    FrameSource,
    Pose,
    TrackOptions,
    detect_circle,
    open_frames,
    parse_pattern,
    track,
)
from jaxresect.tracking.patterns import board_targets
from jaxresect.tracking.pose import project_points, robust_pose
from jaxresect.tracking.prediction import common_motion

OPTS = RenderOptions(noise=2.0, exposure=0.4, defocus=0.5, jpeg_quality=90, lighting=0.12,
                     occlusion_rate=0.08, occlusion_frames=3)


def _score(sim, res):
    """Errors (vs projected centre and vs area centroid), tracked fraction, hidden rows and
    re-acquisition delays of ``res`` against the simulation's truth."""
    n = len(sim.scene.target_ids)
    xy = res.xy[:, [res.ids.index(i) for i in sim.ids[:n]]]
    vis = sim.visibility[:, :n] == Visibility.VISIBLE
    obs = np.isfinite(xy[..., 0])
    both = vis & obs
    e = np.linalg.norm(xy - sim.xy[:, :n], axis=-1)[both]
    ec = np.linalg.norm(xy - sim.xy[:, :n] - sim.bias[:, :n], axis=-1)[both]
    occl = sim.visibility[:, :n] == Visibility.OCCLUDER
    delays = []
    for j in range(n):
        ends = np.flatnonzero(occl[:-1, j] & ~occl[1:, j]) + 1
        for r in ends:
            if vis[r, j]:
                later = np.flatnonzero(obs[r:, j])
                delays.append(int(later[0]) if later.size else 999)
    return dict(rms=np.sqrt(np.mean(e**2)), max=e.max(), rms_c=np.sqrt(np.mean(ec**2)),
                tracked=both.sum() / vis.sum(), hidden_rows=int((obs & ~vis).sum()),
                delays=delays, n_occluded=int(occl.sum()))


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """40 frames of the demo scene at 640x360 with noise, blur, MJPG and passing objects."""
    sim = simulate(default_scene(640, 360), RegularWaves(), seconds=40 / 30, fps=30,
                   options=OPTS, seed=5)
    out = tmp_path_factory.mktemp("clip")
    paths = sim.write(out)
    return sim, paths


@pytest.fixture(scope="module")
def tracked(clip):
    sim, p = clip
    return track(str(p["video"]), seeds=str(p["seeds"]))


@pytest.fixture(scope="module")
def tracked_pose(clip):
    sim, p = clip
    return track(str(p["video"]), seeds=str(p["seeds"]), camera=p["camera"],
                 targets=p["targets"])


# ------------------------------------------------------------------------------- circles
@pytest.mark.parametrize("which", ["tracked", "tracked_pose"])
def test_circles_accuracy_and_occlusion(clip, which, request):
    sim, _ = clip
    res = request.getfixturevalue(which)
    s = _score(sim, res)
    assert s["n_occluded"] >= 2, "the clip must contain an occlusion"
    assert s["rms_c"] < 0.03 and s["rms"] < 0.05 + 0.04 and s["max"] < 0.5
    assert s["tracked"] >= 0.99
    assert s["hidden_rows"] == 0
    assert s["delays"] and max(s["delays"]) <= 3
    assert np.all(res.quality[res.observed] >= 0) and np.all(res.quality[res.observed] <= 1)
    assert np.all(res.reason[res.observed] == Drop.OK)
    assert np.all(res.reason[~res.observed] != Drop.OK)


def test_pose_result_matches_truth(clip, tracked_pose):
    sim, _ = clip
    ok = np.isfinite(tracked_pose.rvec[:, 0])
    assert ok.mean() > 0.95
    np.testing.assert_allclose(tracked_pose.tvec[ok], sim.tvec[ok], atol=5e-3)


def test_observations_file_round_trip(tmp_path, clip, tracked):
    sim, _ = clip
    path = tracked.write(tmp_path / "obs.csv")
    obs = read_observations(path, list(tracked.ids))
    np.testing.assert_allclose(obs.xy, tracked.xy, atol=1e-4, equal_nan=True)
    np.testing.assert_allclose(obs.time, sim.time, atol=1e-6)
    assert "quality" in obs.extra


def test_pose_aided_acquisition_of_unseeded_targets(clip):
    """Targets without a seed are found where the pose of the others projects them."""
    sim, p = clip
    ids, xy = sim.seed_ids, sim.seed_xy
    keep = [k for k, t in enumerate(ids) if t not in ("P2", "H1", "F2")]
    res = track(open_frames(str(p["video"]), stop=12), seeds=([ids[k] for k in keep], xy[keep]),
                camera=p["camera"], targets=p["targets"])
    assert {"P2", "H1", "F2"} <= set(res.ids)
    sim12 = dataclasses.replace(sim, xy=sim.xy[:12], bias=sim.bias[:12],
                                visibility=sim.visibility[:12])
    s = _score(sim12, res)
    assert s["tracked"] >= 0.99 and s["rms_c"] < 0.03 and s["hidden_rows"] == 0
    without = track(open_frames(str(p["video"]), stop=12), seeds=([ids[k] for k in keep],
                                                                 xy[keep]))
    assert "P2" not in without.ids


def test_dark_targets_and_leaving_the_image(tmp_path):
    sc = default_scene(480, 270, polarity="dark")
    drift = drift_out_of_view(sc, 1.2, fraction=0.5)  # ~7 px per frame: fast
    motion = dataclasses.replace(RegularWaves(), drift=tuple(drift))
    sim = simulate(sc, motion, seconds=1.2, fps=30,
                   options=dataclasses.replace(OPTS, occlusion_rate=0), seed=1)
    paths = sim.write(tmp_path / "d")
    n = len(sc.target_ids)
    assert (sim.visibility[-1, :n] == Visibility.OUTSIDE).sum() >= 3
    for kw in ({}, {"camera": paths["camera"], "targets": paths["targets"]}):
        res = track(str(paths["video"]), seeds=str(paths["seeds"]), **kw)
        s = _score(sim, res)
        assert s["hidden_rows"] == 0 and s["rms_c"] < 0.03 and s["max"] < 0.5
        assert s["tracked"] >= 0.97  # near the edge the tracker needs its window inside
    assert np.any(res.reason == Drop.EDGE)


def test_constant_velocity_keeps_fast_targets():
    """A target moving 7 px per frame with a 4 px search radius: the constant-velocity
    prediction keeps it, a "stays where it was" prediction could not."""
    frames, truth = [], []
    for k in range(12):
        img = np.full((120, 200), 40, np.uint8)
        cx, cy = 30.0 + 7.0 * k + 0.37, 60.0 + 2.0 * np.sin(k / 3)
        cv2.rectangle(img, (int(cx) - 16, int(cy) - 16), (int(cx) + 16, int(cy) + 16), 25, -1)
        canvas = np.zeros((120 * 8, 200 * 8), np.float32)  # 8x supersampled, 4 fraction bits
        centre = (int(round(((cx + 0.5) * 8 - 0.5) * 16)), int(round(((cy + 0.5) * 8 - 0.5) * 16)))
        cv2.circle(canvas, centre, 6 * 8 * 16, 1.0, -1, cv2.LINE_8, 4)
        cov = cv2.resize(canvas, (200, 120), interpolation=cv2.INTER_AREA)
        frames.append(np.clip(img + cov * 200, 0, 255).astype(np.uint8))
        truth.append((cx, cy))
    truth = np.array(truth)
    res = track(frames, seeds=(["T"], truth[:1] + 1.5), options=TrackOptions(search=4.0))
    assert res.observed.all()
    np.testing.assert_allclose(res.xy[:, 0], truth, atol=0.1)
    cvp = ConstantVelocity(2, search=4.0)
    both = np.array([True, True])
    cvp.seed(0, truth[0])
    cvp.seed(1, truth[0] + 50)
    cvp.update(np.array([truth[0], truth[0] + 50]), both)  # the seeding frame
    assert cvp.predict()[1][0] == 8.0  # velocity not known yet: twice the search radius
    cvp.update(np.array([truth[1], truth[1] + 50]), both)
    np.testing.assert_allclose(cvp.predict()[0][0], 2 * truth[1] - truth[0])
    # a lost point is carried along with the common motion of the others (a translation here:
    # one point measured; one step to where it is now and one to the next frame)
    cvp.update(np.array([truth[2], [np.nan, np.nan]]), np.array([True, False]))
    np.testing.assert_allclose(cvp.predict()[0][1], truth[1] + 50 + 2 * (truth[2] - truth[1]),
                               atol=1e-9)
    # with three or more points the common motion is affine: a rotation is followed exactly
    th = np.deg2rad(2.0)
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    p = np.array([[0.0, 0], [100, 0], [0, 80], [90, 70], [40, 30.0]])
    A = common_motion(p, p @ R.T + (3.0, -2.0))
    np.testing.assert_allclose(A, np.c_[R, [3.0, -2.0]], atol=1e-9)


def test_detect_circle_polarity_auto(clip):
    sim, _ = clip
    frame = sim.render(0)
    j = 3
    x, y, model = detect_circle(frame, *(sim.xy[0, j] + (2.0, -1.5)), polarity="auto")
    assert model.sign == 1.0
    assert np.hypot(x - sim.xy[0, j, 0] - sim.bias[0, j, 0],
                    y - sim.xy[0, j, 1] - sim.bias[0, j, 1]) < 0.03
    assert detect_circle(frame, *(sim.xy[0, j]), polarity="dark") is None


# ------------------------------------------------------------------------------- pose
def test_robust_pose_rejects_a_gross_outlier(rng):
    cam = Camera(900, 900, 330, 250, [-0.1, 0.02, 0, 0, 0], 640, 480)
    X = rng.uniform([-1, -1, -0.5], [1, 1, 0.5], (12, 3))
    true = Pose(np.array([0.1, -0.2, 0.05]), np.array([0.2, -0.1, 6.0]), 0.0)
    x = project_points(cam, X, true) + rng.normal(0, 0.05, (12, 2))
    x[4] += (9.0, -6.0)
    pose, keep = robust_pose(cam, X, x, max_residual=1.0)
    assert not keep[4] and keep.sum() == 11
    K, d = np.asarray(cam.K), cam.dist_opencv()
    ok, rv, tv = cv2.solvePnP(X[keep], x[keep], K, d, flags=cv2.SOLVEPNP_ITERATIVE)
    np.testing.assert_allclose(pose.rvec, rv.ravel(), atol=1e-6)
    np.testing.assert_allclose(pose.tvec, tv.ravel(), atol=1e-6)


# ------------------------------------------------------------------------------- patterns
def _board_clip(texture, size_m, points_texel, ids, frames=10, size=(480, 360), f=520.0):
    cam = Camera(f, f, size[0] / 2 - 3.2, size[1] / 2 + 2.1, [-0.12, 0.03, 0, 0, 0], *size)
    sc = plane_scene(texture, size_m, cam, distance=1.3, tilt_deg=(15.0, -12.0),
                     point_ids=ids, points_texel=points_texel)
    motion = RegularWaves(amplitude=(0.03, 0.02, 0.03, 3.0, 3.0, 4.0))
    opts = RenderOptions(noise=1.5, defocus=0.5, jpeg_quality=95, occlusion_rate=0,
                         lighting=0.05)
    sim = simulate(sc, motion, seconds=frames / 30, fps=30, options=opts)
    return sim, [sim.render(k) for k in range(sim.n_frames)]


def _compare(sim, res, ids, truth_ids=None):
    """Distances between tracked ``ids`` and the truth of ``truth_ids`` (default the same)."""
    truth_ids = ids if truth_ids is None else truth_ids
    pairs = [(res.ids.index(i), sim.ids.index(t)) for i, t in zip(ids, truth_ids)
             if i in res.ids]
    cols, tj = [p[0] for p in pairs], [p[1] for p in pairs]
    d = np.linalg.norm(res.xy[:, cols] - sim.xy[:, tj], axis=-1)
    return d[np.isfinite(d)], np.isfinite(res.xy[:, cols, 0]).mean()


def test_chessboard_corners():
    tex, corners = textures.chessboard_texture(9, 6, 24)
    ids = [f"c{k}" for k in range(54)]
    sim, frames = _board_clip(tex, (0.5, 0.5 * tex.shape[0] / tex.shape[1]), corners, ids)
    res = track(frames, pattern="chessboard:9x6")
    # numbered physically (10 x 7 squares: the colours say which end is c0; see test_boards.py)
    d, seen = _compare(sim, res, ids)
    assert seen > 0.95
    assert np.sqrt(np.mean(d**2)) < 0.05 and d.max() < 0.15


def test_aruco_corners():
    tex, corners = textures.aruco_texture("DICT_4X4_50", [3, 7, 11, 19], (2, 2), 90, 30)
    ids = [f"{m}:{k}" for m in (3, 7, 11, 19) for k in range(4)]
    pts = np.concatenate([corners[m] for m in (3, 7, 11, 19)])
    sim, frames = _board_clip(tex, (0.4, 0.4), pts, ids)
    res = track(frames, pattern="aruco:DICT_4X4_50")
    d, seen = _compare(sim, res, ids)
    # a marker's outer corners are L-corners, which blur pulls cornerSubPix inwards by ~0.3 px;
    # the border-line refinement removes that
    assert seen > 0.95 and np.sqrt(np.mean(d**2)) < 0.12 and d.max() < 0.4


def test_charuco_corners():
    tex, corners, _ = textures.charuco_texture("DICT_4X4_50", (5, 7), 60, margin_px=30)
    ids = [f"c{k}" for k in range(len(corners))]
    sim, frames = _board_clip(tex, (0.4, 0.4 * tex.shape[0] / tex.shape[1]), corners, ids)
    res = track(frames, pattern="charuco:DICT_4X4_50:5x7")
    d, seen = _compare(sim, res, ids)
    assert seen > 0.9 and np.sqrt(np.mean(d**2)) < 0.1 and d.max() < 0.5
    # the board's own layout as targets: a pose in every frame, the same observations
    square = 0.4 / tex.shape[1] * 60
    t_ids, X = board_targets("charuco:DICT_4X4_50:5x7", square)
    assert t_ids == ids
    res2 = track(frames, pattern="charuco:DICT_4X4_50:5x7", camera=sim.scene.camera,
                 targets=(t_ids, X))
    assert np.isfinite(res2.rvec[:, 0]).all()
    np.testing.assert_allclose(res2.xy, res.xy, equal_nan=True)


def test_natural_features():
    tex = textures.natural_texture(400, 600, seed=3, scale=2.0)
    pts = np.array([[150.5, 120.0], [300.0, 200.5], [450.2, 100.3], [220.0, 300.0],
                    [500.0, 320.7]])
    ids = [f"N{k}" for k in range(len(pts))]
    sim, frames = _board_clip(tex, (0.6, 0.4), pts, ids, frames=16)
    assert sim.seed_ids == ids  # truth points are seeded exactly: a feature is its click
    np.testing.assert_array_equal(sim.seed_xy, sim.xy[0, :len(ids)])
    res = track(frames, seeds=(sim.seed_ids, sim.seed_xy), options=TrackOptions(kind="natural"))
    d, seen = _compare(sim, res, ids)
    assert seen > 0.95
    assert np.sqrt(np.mean(d**2)) < 0.15 and d.max() < 0.5


def test_parse_pattern_errors():
    assert parse_pattern("chessboard:9x6").ids[:2] == ["c0", "c1"]
    for bad, msg in (("chessboard:9", "size like 9x6"), ("hex:3x3", "unknown pattern kind"),
                     ("aruco:DICT_NOPE", "unknown ArUco dictionary"), ("nothing", "expected")):
        with pytest.raises(ValueError, match=msg):
            parse_pattern(bad)


# ------------------------------------------------------------------------------- inputs, CLI
def test_image_sequence_and_frame_range(tmp_path, clip, tracked):
    sim, p = clip
    folder = tmp_path / "frames"
    folder.mkdir()
    cap = cv2.VideoCapture(str(p["video"]))
    for k in range(12):
        ok, f = cap.read()
        cv2.imwrite(str(folder / f"img_{k}.png"), f)  # natural order: img_2 before img_10
    src = FrameSource(folder, start=2, stop=9, fps=30)
    assert src.count == 7 and src.size == (640, 360)
    assert [k for k, _ in src] == list(range(2, 9))
    res = track(open_frames(str(folder), stop=12, fps=30), seeds=str(p["seeds"]))
    np.testing.assert_allclose(res.xy, tracked.xy[:12], atol=1e-9, equal_nan=True)
    res2 = track(open_frames(str(folder / "img_*.png"), stop=12), seeds=str(p["seeds"]))
    assert res2.time is None
    sub = track(open_frames(str(p["video"]), start=0, stop=5, fps=10), seeds=str(p["seeds"]))
    assert list(sub.frames) == [0, 1, 2, 3, 4]
    np.testing.assert_allclose(sub.time, np.arange(5) / 10)


def test_track_cli_and_overlays(tmp_path, clip, capsys):
    sim, p = clip
    out = tmp_path / "obs.csv"
    rc = main(["track", str(p["video"]), "--seeds", str(p["seeds"]), "--camera", str(p["camera"]),
               "--targets", str(p["targets"]), "--out", str(out), "--overlay",
               str(tmp_path / "sheet.png"), "--no-progress", "--stop", "20"])
    assert rc == 0
    obs = read_observations(out)
    assert obs.frames[-1] == 19 and "quality" in obs.extra
    sheet = cv2.imread(str(tmp_path / "sheet.png"))
    assert sheet is not None and sheet.shape[1] > 600
    # an existing output is refused without --force (as by every command), kept as it was
    before = out.read_bytes()
    rc = main(["track", str(p["video"]), "--seeds", str(p["seeds"]), "--out", str(out),
               "--no-progress", "--stop", "8"])
    assert rc == 2 and "exists (use --force to overwrite)" in capsys.readouterr().err
    assert out.read_bytes() == before
    rc = main(["track", str(p["video"]), "--seeds", str(p["seeds"]), "--out", str(out),
               "--overlay", str(tmp_path / "ov.avi"), "--no-progress", "--stop", "8", "--force"])
    assert rc == 0
    cap = cv2.VideoCapture(str(tmp_path / "ov.avi"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 8
    assert "observations written" in capsys.readouterr().out


def _one_line_error(capsys, argv, expect):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("jaxresect: error: ") and err.count("\n") == 1, err
    assert expect in err, err


def test_track_cli_errors(tmp_path, clip, capsys):
    sim, p = clip
    out = str(tmp_path / "o.csv")
    seeds = str(p["seeds"])
    _one_line_error(capsys, ["track", str(tmp_path / "none.avi"), "--seeds", seeds, "--out", out,
                             "--no-progress"], "video file not found")
    junk = tmp_path / "junk.avi"
    junk.write_text("not a video")
    _one_line_error(capsys, ["track", str(junk), "--seeds", seeds, "--out", out,
                             "--no-progress"], "cannot open video")
    outside = tmp_path / "outside.csv"
    outside.write_text("id,x,y\nP1,700,20\n")
    _one_line_error(capsys, ["track", str(p["video"]), "--seeds", str(outside), "--out", out,
                             "--no-progress"], "seed 'P1' at (700.0, 20.0) is outside")
    far = tmp_path / "far.csv"
    far.write_text("id,x,y\nP1,5,5\n")
    _one_line_error(capsys, ["track", str(p["video"]), "--seeds", str(far), "--out", out,
                             "--no-progress"], "no circular target found")
    _one_line_error(capsys, ["track", str(p["video"]), "--pattern", "chessboard:9x6", "--out",
                             out, "--no-progress", "--stop", "3"], "empty result")
    _one_line_error(capsys, ["track", str(p["video"]), "--seeds", seeds, "--camera",
                             str(p["camera"]), "--out", out, "--no-progress"], "go together")
    _one_line_error(capsys, ["track", str(p["video"]), "--pattern", "hex:2x2", "--out", out,
                             "--no-progress"], "unknown pattern kind")
    _one_line_error(capsys, ["track", str(p["video"]), "--seeds", seeds, "--out", out,
                             "--start", "500", "--no-progress"], "beyond the last frame")
    _one_line_error(capsys, ["track", str(p["video"]), "--seeds", seeds, "--out",
                             str(tmp_path / "no" / "o.csv"), "--no-progress"],
                    "does not exist")
