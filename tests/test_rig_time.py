"""Several cameras in time: their frames on one clock, the offsets between their clocks, and
the smoother taking every camera's frame at its own time.

Independent references: hand-counted timelines, the simulator's truth (each camera's frames
rendered at its own times by ``cv2.projectPoints``), the synchronised record of the same
motion, and central differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxresect as jr
from jaxresect.synthetic.rig_scene import rig_scene
from jaxresect.timeline import camera_times, merged, paired

OFFSET = 0.0137


def test_frames_merge_onto_camera_0s_clock_and_pair_to_the_nearest():
    clocks = camera_times([4, 3], fps=[30.0, 25.0])
    line = merged(clocks, [0.0, OFFSET])
    # 0, 1/30, 2/30, 3/30 and 0.0137 + 0, 0.04, 0.08, each its own sample, in time order
    np.testing.assert_allclose(line.times, np.sort(np.r_[np.arange(4) / 30,
                                                         OFFSET + np.arange(3) / 25]))
    assert line.frames.tolist() == [[0, -1], [-1, 0], [1, -1], [-1, 1], [2, -1], [-1, 2],
                                    [3, -1]]
    # synchronised frames share a sample; a frame within 1e-3 of a frame interval too
    line = merged(camera_times([3, 3], fps=30.0), [0.0, 1e-6])
    assert line.frames.tolist() == [[0, 0], [1, 1], [2, 2]]
    # pairing: camera 1's nearest frame within half its interval (20 ms), each used once
    p = paired(clocks, [0.0, OFFSET])
    assert p.frames[:, 1].tolist() == [0, -1, 1, 2]
    np.testing.assert_allclose(p.gap[[0, 2, 3], 1],
                               [OFFSET, OFFSET + 0.04 - 2 / 30, OFFSET + 0.08 - 3 / 30])
    np.testing.assert_allclose(p.pairing_error(), [0.0, OFFSET])


@pytest.fixture(scope="module")
def scene():
    return rig_scene(150, fps=30.0, offsets=(0.0, OFFSET), seed=0)


@pytest.mark.parametrize("kwargs, message", [
    (dict(offsets=[0.0]), "argument 'offsets': expected 2 numbers"),
    (dict(offsets=[0.01, 0.0]), "camera 0 is the clock"),
    (dict(offsets="estimated"), "expected numbers or 'estimate'"),
    (dict(fps=[30.0, 0.0]), "argument 'fps': camera 1's rate"),
    (dict(times=[np.arange(150) / 30, np.arange(10.0)]), "argument 'times': camera 1 has 150"),
    (dict(offset_search=-1.0, offsets="estimate"), "argument 'offset_search'"),
])
def test_bad_input_is_one_line(scene, kwargs, message):
    with pytest.raises(ValueError) as err:
        jr.smooth_rig(scene.rig, scene.targets, scene.image_points, **kwargs)
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.slow
def test_an_offset_of_13_7_ms_is_estimated_within_a_millisecond(scene):
    from jaxresect.smoothing.rig import estimate_offsets

    d, s = estimate_offsets(scene.rig, scene.targets, scene.image_points, scene.clocks)
    assert d[0] == 0.0 and s[0] == 0.0
    assert abs(d[1] - OFFSET) < 1e-3
    assert abs(d[1] - OFFSET) < 3 * s[1]
    # a fraction of a frame: the sigma of 150 frames of 1-2 cm waves at 0.3 px is ~0.4 ms
    assert 1e-4 < s[1] < 1e-3


def _errors(out: jr.RigSmoothed, sc):
    """The smoothed translation's error against the truth at each sample's time (m)."""
    return np.asarray(out.smoothed.t) - sc.pose_at(np.asarray(out.times))[1]


@pytest.mark.slow
def test_two_clocks_smoothed_as_one_record_against_the_truth(scene):
    out = jr.smooth_rig(scene.rig, scene.targets, scene.image_points, fps=30.0,
                        offsets="estimate")
    assert abs(float(out.offsets[1]) - OFFSET) < 1e-3
    sm = out.smoothed
    assert sm.R.shape[0] == 300 and np.all(np.asarray(sm.status) == 0)
    err = _errors(out, scene)
    sig = np.sqrt(np.diagonal(np.asarray(sm.pose_covariance), axis1=1, axis2=2))[:, 3:]
    z = err / sig
    assert 0.4 < np.sqrt(np.mean(z ** 2)) < 1.5, np.sqrt(np.mean(z ** 2, 0))
    # against the same motion filmed synchronised (the same noise level, both cameras at
    # camera 0's times): within 1.2x
    sync = rig_scene(150, fps=30.0, seed=0)
    ref = jr.smooth_rig(sync.rig, sync.targets, sync.image_points, fps=30.0)
    assert ref.smoothed.R.shape[0] == 150
    rms = np.sqrt(np.mean(err ** 2, 0))
    rms_sync = np.sqrt(np.mean(_errors(ref, sync) ** 2, 0))
    assert np.all(rms < 1.2 * rms_sync), (rms, rms_sync)
    cols = out.columns()
    assert {"frame_0", "frame_1", "n_points_0", "n_points_1", "rms_px_1", "heave"} <= set(cols)
    assert np.all((cols["frame_0"] >= 0) != (cols["frame_1"] >= 0))
    assert 0.25 < np.nanmedian(cols["rms_px_1"]) < 0.55


@pytest.mark.slow
def test_25_and_30_fps_smoothed_against_the_truth():
    sc = rig_scene(120, fps=(25.0, 30.0), offsets=(0.0, 0.005), seed=3)
    out = jr.smooth_rig(sc.rig, sc.targets, sc.image_points, fps=(25.0, 30.0),
                        offsets="estimate")
    assert abs(float(out.offsets[1]) - 0.005) < 1e-3
    assert out.smoothed.R.shape[0] == 120 + 144
    err = _errors(out, sc)
    sig = np.sqrt(np.diagonal(np.asarray(out.smoothed.pose_covariance), axis1=1,
                              axis2=2))[:, 3:]
    assert 0.4 < np.sqrt(np.mean((err / sig) ** 2)) < 1.5


@pytest.mark.slow
def test_offset_sigma_is_honest_over_records():
    from jaxresect.smoothing.rig import estimate_offsets

    z = []
    for seed in range(10):
        sc = rig_scene(90, fps=30.0, offsets=(0.0, OFFSET), seed=100 + seed)
        d, s = estimate_offsets(sc.rig, sc.targets, sc.image_points, sc.clocks)
        z.append((d[1] - OFFSET) / s[1])
    assert 0.5 < np.sqrt(np.mean(np.square(z))) < 1.6, z


@pytest.mark.slow
def test_derivative_through_two_clocks_matches_central_differences():
    sc = rig_scene(12, fps=30.0, offsets=(0.0, OFFSET), seed=1)
    prior = jr.priors.ConstantVelocity(sigma=np.full(6, 0.05))

    def heave(X, T):
        rig = jr.Rig(cameras=sc.rig.cameras, rvec=sc.rig.rvec, T=T)
        out = jr.smooth_rig(rig, X, sc.image_points, offsets=[0.0, OFFSET], prior=prior,
                            options=jr.SmoothOptions(learn=False))
        return out.smoothed.t[5, 2]

    X, T = jnp.asarray(sc.targets), jnp.asarray(sc.rig.T)
    gX, gT = jax.grad(heave, argnums=(0, 1))(X, T)
    h = 1e-6
    for arr, g, idx, which in ((X, gX, (3, 1), 0), (T, gT, (1, 0), 1)):
        e = jnp.zeros_like(arr).at[idx].set(h)
        args = [X, T]
        plus, minus = list(args), list(args)
        plus[which], minus[which] = arr + e, arr - e
        fd = (heave(*plus) - heave(*minus)) / (2 * h)
        np.testing.assert_allclose(float(g[idx]), float(fd), rtol=1e-4)


@pytest.mark.slow
def test_simulate_with_clocks_apart_track_and_resect_with_offsets(tmp_path, capsys):
    """simulate --cameras 2 --offsets (rendered videos), track per camera, resect --rig
    --offsets estimate: paired to the nearest time with the pairing error stated, and with
    --smooth each frame at its own time; camera 0's samples against the simulator's truth."""
    from jaxresect import io
    from jaxresect.cli import main
    from jaxresect.commands.demo import truth_errors

    out = tmp_path / "sim"
    assert main(["simulate", "--out", str(out), "--cameras", "2", "--seconds", "2",
                 "--size", "640x360", "--offsets", f"0,{OFFSET}", "--no-progress"]) == 0
    obs = []
    for i in range(2):
        o = tmp_path / f"obs_{i}.csv"
        assert main(["track", str(out / f"camera_{i}" / "video.avi"), "--seeds",
                     str(out / f"camera_{i}" / "seeds.csv"), "--out", str(o),
                     "--no-progress"]) == 0
        obs.append(str(o))
    common = ["resect", "--rig", str(out / "rig.yml"), "--observations", *obs, "--targets",
              str(out / "camera_0" / "targets.csv"), "--offsets", "estimate", "--no-progress"]
    capsys.readouterr()
    assert main([*common, "--out", str(tmp_path / "paired.csv")]) == 0
    text = capsys.readouterr().out
    line = next(t for t in text.splitlines() if t.startswith("offset of camera 1"))
    assert abs(float(line.split()[4]) - 1e3 * OFFSET) < 1.0, line
    assert "pairing: camera 1's frames" in text
    paired = io.read_table(tmp_path / "paired.csv")
    assert np.all(np.abs(paired["pair_dt_1"][1:] - OFFSET) < 1e-3)
    assert main([*common, "--smooth", "--out", str(tmp_path / "smoothed.csv")]) == 0
    sm = io.read_table(tmp_path / "smoothed.csv")
    assert len(sm["frame"]) == 120 and np.all(sm["status"] == 0)
    mine = sm["frame_0"] >= 0
    cam0 = {k: np.asarray(v)[mine] for k, v in sm.items()}
    cam0["frame"] = cam0["frame_0"]
    truth = io.read_table(out / "camera_0" / "truth.csv")
    e = truth_errors(cam0, truth, 0, [0.0, 0.0, 0.0])["per-frame"]
    sig = np.array([np.nanmean(cam0[f"sigma_{d}"]) for d in jr.DOF_NAMES])
    # the render has no pixel noise: the errors are the tracker's, about half a sigma
    assert np.all(e["rms"] < 2 * sig), (e["rms"], sig)
    # the whole job on the two videos: each camera tracked, smoothed together, the report's
    # per-camera section
    run = tmp_path / "run"
    assert main(["run", str(out / "camera_0" / "video.avi"), str(out / "camera_1" / "video.avi"),
                 "--rig", str(out / "rig.yml"), "--targets", str(out / "camera_0" / "targets.csv"),
                 "--seeds", str(out / "camera_0" / "seeds.csv"),
                 str(out / "camera_1" / "seeds.csv"), "--offsets", f"0,{OFFSET}", "--out",
                 str(run), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "camera 1: 60 frames" in text and "120 samples" in text
    for f in ("motion.csv", "summary.json", "report.html", "camera_1/observations.csv",
              "camera_1/overlay.png", "camera_1/residuals.csv", "figures/cameras.png"):
        assert (run / f).exists(), f
    import json

    summary = json.loads((run / "summary.json").read_text())
    assert [c["offset_s"] for c in summary["cameras"]] == [0.0, OFFSET]
    assert summary["cameras"][1]["coverage"] > 0.9
    assert 'id="cameras"' in (run / "report.html").read_text()


def test_offsets_on_the_command_line_are_checked(tmp_path, capsys, scene):
    from jaxresect.cli import main

    rig = tmp_path / "rig.yml"
    scene.rig.save(rig)
    obs = []
    for i, x in enumerate(scene.image_points):
        p = tmp_path / f"obs_{i}.csv"
        rows = ["frame,id,x,y"] + [f"{f},T{j},{x[f, j, 0]},{x[f, j, 1]}"
                                   for f in range(3) for j in range(x.shape[1])
                                   if np.isfinite(x[f, j, 0])]
        p.write_text("\n".join(rows) + "\n")
        obs.append(str(p))
    t = tmp_path / "targets.csv"
    t.write_text("id,X,Y,Z\n" + "".join(f"T{j},{a},{b},{c}\n"
                                        for j, (a, b, c) in enumerate(scene.targets)))
    for value, message in (("0.1,0", "argument --offsets: camera 0 is the clock"),
                           ("0,x", "argument --offsets: expected 2 numbers"),
                           ("0,0.1,0.2", "argument --offsets: expected 2 numbers")):
        assert main(["resect", "--rig", str(rig), "--targets", str(t), "--observations", *obs,
                     "--offsets", value, "--out", str(tmp_path / "p.csv")]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "p.csv").exists()
