"""Hostile inputs (issue 18): every case must end with exit status 2 and one line
``jaxresect: error: ...`` naming the problem, no traceback, no output created and no old output
changed.  The CLI runs in-process (``jaxresect.cli.main``); every case here is refused before
any solving, so the table stays fast."""

import hashlib
import json
import math
import os
import stat
from pathlib import Path

import cv2
import numpy as np
import pytest

from jaxresect import io
from jaxresect.cli import main

W, H = 640, 480


def _snapshot(root: Path) -> dict:
    """Every file under ``root``: type, size and content hash (mtime-independent)."""
    out = {}
    for p in sorted(root.rglob("*")):
        st = p.lstat()
        if stat.S_ISREG(st.st_mode):
            out[str(p.relative_to(root))] = ("f", hashlib.sha1(p.read_bytes()).hexdigest())
        else:
            out[str(p.relative_to(root))] = (stat.S_IFMT(st.st_mode),)
    return out


def _write(path: Path, text: str) -> str:
    path.write_text(text)
    return str(path)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A small consistent scene: camera, 8 targets, 4 frames of observations, a tiny video,
    a run directory with a motion table, and an old output of each kind (to check that a
    refused command leaves it alone)."""
    root = tmp_path_factory.mktemp("fuzz")
    cam = {"fx": 800.0, "fy": 800.0, "cx": 320.0, "cy": 240.0, "dist": [0, 0, 0, 0, 0],
           "width": W, "height": H}
    (root / "camera.json").write_text(json.dumps(cam))
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (8, 3))
    ids = [f"P{i}" for i in range(8)]
    io.write_targets(root / "targets.csv", ids, X)
    K = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    lines = ["frame,id,x,y,time"]
    for f in range(4):
        uv, _ = cv2.projectPoints(X, np.array([0.01 * f, 0, 0]), np.array([0, 0, 6.0]), K,
                                  np.zeros(5))
        lines += [f"{f},{i},{u:.4f},{v:.4f},{f / 30:.6f}" for i, (u, v) in
                  zip(ids, uv.reshape(-1, 2))]
    (root / "obs.csv").write_text("\n".join(lines) + "\n")
    io.write_seeds(root / "seeds.csv", ids, uv.reshape(-1, 2))
    vw = cv2.VideoWriter(str(root / "video.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30, (W, H))
    for _ in range(3):
        vw.write(np.zeros((H, W, 3), np.uint8))
    vw.release()
    run = root / "run"
    run.mkdir()
    t = np.arange(60) / 30
    table = {"frame": np.arange(60), "time": t, "status": np.zeros(60, int),
             "heave": 0.1 * np.sin(2 * np.pi * t)}
    for d in ("surge", "sway", "roll", "pitch", "yaw"):
        table[d] = np.zeros(60)
    io.write_table(run / "motion.csv", table)
    (run / "summary.json").write_text(json.dumps({"fps": 30}))
    (root / "old.csv").write_text("old poses\n")
    old_dir = root / "oldrun"
    old_dir.mkdir()
    (old_dir / "motion.csv").write_text("old run\n")
    return root


def _camera(root, name, **fields):
    doc = {"fx": 800.0, "fy": 800.0, "cx": 320.0, "cy": 240.0, "dist": [0] * 5,
           "width": W, "height": H}
    doc.update(fields)
    doc = {k: v for k, v in doc.items() if v is not None}
    p = root / "bad" / name
    p.parent.mkdir(exist_ok=True)
    p.write_text(json.dumps(doc))
    return str(p)


def _file(root, name, text):
    p = root / "bad" / name
    p.parent.mkdir(exist_ok=True)
    p.write_text(text)
    return str(p)


def _targets(root, name, X):
    return _file(root, name, "id,X,Y,Z\n" + "".join(
        f"P{i},{float(x)!r},{float(y)!r},{float(z)!r}\n" for i, (x, y, z) in enumerate(X)))


def _circle_targets(root, name, cells, header=",nX,nY,nZ,radius", other="0,0,1,0.05"):
    """The fixture's targets with circle columns: ``cells`` for the first row, ``other`` (a
    valid circle) for the others."""
    lines = (root / "targets.csv").read_text().splitlines()
    rows = [lines[0] + header] + [ln + "," + (cells if k == 0 else other)
                                  for k, ln in enumerate(lines[1:])]
    return _file(root, name, "\n".join(rows) + "\n")


def _obs_with(root, name, extra_rows, header="frame,id,x,y,time"):
    base = (root / "obs.csv").read_text().splitlines()[1:]
    return _file(root, name, "\n".join([header, *base, *extra_rows]) + "\n")


YAML_OK = """%YAML:1.0
---
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 800., 0., 320., 0., 800., 240., 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
"""


def _odd_folder(root) -> str:
    """The video's first frames as images, the third of another size."""
    folder = root / "odd_folder"
    folder.mkdir(exist_ok=True)
    cap = cv2.VideoCapture(str(root / "video.avi"))
    _, frame = cap.read()
    cap.release()
    for k in range(4):
        cv2.imwrite(str(folder / f"f{k}.png"), cv2.resize(frame, (80, 60)) if k == 2 else frame)
    return str(folder)


def resect_argv(root, *extra, camera=None, targets=None, obs=None, out=None):
    return ["resect", "--camera", camera or str(root / "camera.json"),
            "--targets", targets or str(root / "targets.csv"),
            "--observations", obs or str(root / "obs.csv"),
            "--out", out or str(root / "old.csv"), "--force", "--no-progress", *extra]


def run_argv(root, *extra, camera=None, targets=None, seeds=None):
    return ["run", str(root / "video.avi"), "--camera", camera or str(root / "camera.json"),
            "--targets", targets or str(root / "targets.csv"),
            "--seeds", seeds or str(root / "seeds.csv"), "--out", str(root / "oldrun"),
            "--force", "--no-progress", *extra]


def design_argv(root, *extra, pose="0,0,0,0,0,6", targets=None):
    return ["design", "--camera", str(root / "camera.json"),
            "--targets", targets or str(root / "targets.csv"), "--pose", pose,
            "--sigma-px", "0.3", "--out", str(root / "oldrun"), "--force", *extra]


def report_argv(root, *extra, run=None):
    return ["report", run or str(root / "run"), *extra]


# (case id, argv builder(root), expected part of the message)
CASES = [
    # resect: option values
    *[(f"resect-fps-{v}", lambda r, v=v: resect_argv(r, "--fps", v), "argument --fps")
      for v in ("0", "-1", "nan", "inf")],
    *[(f"resect-sigma-{v}", lambda r, v=v: resect_argv(r, "--sigma-px", v),
       "argument --sigma-px") for v in ("0", "-1", "nan")],
    ("resect-readout-nan", lambda r: resect_argv(r, "--readout", "nan"),
     "argument --readout: seconds in (-1, 1)"),
    ("resect-readout-fix", lambda r: resect_argv(r, "--readout", "0.02", "--fix", "f"),
     "argument --readout: the rolling-shutter model solves the six pose parameters"),
    ("resect-readout-no-size", lambda r: resect_argv(
        r, "--readout", "estimate", camera=_camera(r, "nosize.json", width=None, height=None)),
     "argument --readout: the camera"),
    ("targets-circle-columns", lambda r: resect_argv(
        r, targets=_circle_targets(r, "c1.csv", "0,1", header=",nX,nY", other="0,1")),
     "column(s) nX, nY without nZ, radius"),
    ("targets-circle-radius-0", lambda r: resect_argv(
        r, targets=_circle_targets(r, "c2.csv", "0,0,1,0")),
     "line 2, column 'radius': '0' is not a positive radius"),
    ("targets-circle-normal-0", lambda r: resect_argv(
        r, targets=_circle_targets(r, "c3.csv", "0,0,0,0.05")),
     "line 2, column 'nX': the normal (0, 0, 0) has no direction"),
    ("targets-circle-partial-row", lambda r: resect_argv(
        r, targets=_circle_targets(r, "c4.csv", "0,0,1,")),
     "line 2, column 'radius': empty (give all of nX,nY,nZ,radius"),
    ("resect-origin-nan", lambda r: resect_argv(r, "--origin", "nan,0,0"), "argument --origin"),
    ("resect-origin-2", lambda r: resect_argv(r, "--origin", "1,2"), "argument --origin"),
    ("resect-reference-neg", lambda r: resect_argv(r, "--reference", "-1"),
     "argument --reference"),
    ("resect-reference-999", lambda r: resect_argv(r, "--reference", "999"),
     "frame 999 is not in the observations"),
    # resect: observations
    ("obs-frame-1e23", lambda r: resect_argv(r, obs=_obs_with(r, "o1.csv", ["1e23,P0,1,2,"])),
     "o1.csv, line 34, column 'frame': frame number '1e23' is too large"),
    ("obs-frame-neg", lambda r: resect_argv(r, obs=_obs_with(r, "o2.csv", ["-3,P0,1,2,"])),
     "o2.csv, line 34, column 'frame': negative frame"),
    ("obs-time-backwards", lambda r: resect_argv(r, obs=_obs_with(
        r, "o3.csv", ["4,P0,1,2,0.05"])), "o3.csv, line 34, column 'time'"),
    ("obs-time-constant", lambda r: resect_argv(r, obs=_file(
        r, "o4.csv", "frame,id,x,y,time\n0,P0,1,2,0\n1,P0,1,2,0\n")), "is the same as"),
    ("obs-time-inconsistent", lambda r: resect_argv(r, obs=_file(
        r, "o5.csv", "frame,id,x,y,time\n0,P0,1,2,0\n0,P1,1,2,0.5\n")),
     "differs from frame 0's time"),
    # resect: camera files
    ("cam-fx-bool", lambda r: resect_argv(r, camera=_camera(r, "c1.json", fx=True)),
     "field 'fx' must be a number, got True"),
    *[(f"cam-width-{w}", lambda r, w=w: resect_argv(r, camera=_camera(r, f"cw{w}.json", width=w)),
       "field 'width' must be a whole number of pixels") for w in (-640, 1e12, 640.9)],
    ("cam-height-0", lambda r: resect_argv(r, camera=_camera(r, "c2.json", height=0)),
     "field 'height' must be a whole number of pixels"),
    ("cam-width-abc", lambda r: resect_argv(r, camera=_camera(r, "c3.json", width="abc")),
     "field 'width' must be a number"),
    ("cam-cx-far", lambda r: resect_argv(r, camera=_camera(r, "c4.json", cx=-5000)),
     "principal point (-5000, 240) px is far outside the 640x480 image"),
    ("cam-fx-tiny", lambda r: resect_argv(r, camera=_camera(r, "c5.json", fx=1e-300)),
     "fx = 1e-300 px is not a plausible focal length"),
    *[(f"cam-dist-{k}", lambda r, k=k: resect_argv(r, camera=_camera(
        r, f"cd{k}.json", dist=[k, 0, 0, 0, 0])), "are not a lens inside the image")
      for k in (1e6, 1e9, -20.0)],
    ("yaml-width-abc", lambda r: resect_argv(r, camera=_file(
        r, "c6.yml", YAML_OK.replace("image_width: 640", "image_width: abc"))),
     "field 'image_width' must be a number"),
    ("yaml-truncated", lambda r: resect_argv(r, camera=_file(r, "c7.yml", YAML_OK[:230])),
     "c7.yml: field 'distortion_coefficients': no 'data' list (truncated file?)"),
    ("yaml-truncated-in-list", lambda r: resect_argv(r, camera=_file(
        r, "c7b.yml", YAML_OK[:140])), "c7b.yml"),
    ("yaml-no-matrix", lambda r: resect_argv(r, camera=_file(
        r, "c8.yml", "%YAML:1.0\n---\ncamera_matrix: 5\n")), "c8.yml: field 'camera_matrix'"),
    ("yaml-garbage", lambda r: resect_argv(r, camera=_file(r, "c9.yml", "{{{ : : [\n")),
     "c9.yml"),
    # resect: target geometry
    ("targets-3", lambda r: resect_argv(r, targets=_targets(r, "t1.csv", np.eye(3))),
     "3 target(s); a space resection needs at least 4"),
    ("targets-4-interior-free", lambda r: resect_argv(r, "--interior", "free", targets=_targets(
        r, "t6.csv", np.r_[np.eye(3), np.ones((1, 3))])), "needs at least 5 targets"),
    ("targets-collinear", lambda r: resect_argv(r, targets=_targets(
        r, "t2.csv", np.c_[np.arange(8.0), np.zeros(8), np.zeros(8)])), "lie on one line"),
    ("targets-coincident", lambda r: resect_argv(r, targets=_targets(
        r, "t3.csv", np.ones((8, 3)))), "are at the same point"),
    ("targets-huge", lambda r: resect_argv(r, targets=_targets(
        r, "t4.csv", np.random.default_rng(1).uniform(-1, 1, (8, 3)) * 1e30)),
     "expected metres"),
    # resect: the output
    ("out-device", lambda r: resect_argv(r, out="/dev/full"), "/dev/full: is a device"),
    ("out-directory", lambda r: resect_argv(r, out=str(r / "oldrun")), "is a directory"),
    ("out-no-parent", lambda r: resect_argv(r, out=str(r / "nowhere" / "p.csv")),
     "does not exist"),
    ("out-exists", lambda r: resect_argv(r)[:-2] + ["--no-progress"],
     "exists (use --force to overwrite)"),
    ("out-trailing-slash", lambda r: resect_argv(r, out=f"{r}/p.csv/"),
     "p.csv/: ends with '/', a directory's name"),
    ("out-name-300", lambda r: resect_argv(r, out=str(r / ("x" * 300 + ".csv"))),
     "cannot be written (File name too long)"),
    ("out-path-5000", lambda r: resect_argv(r, out=str(r / (("d" * 200 + "/") * 25) / "p.csv")),
     "cannot be written (File name too long)"),
    ("run-out-name-300", lambda r: run_argv(r)[:-3] + [str(r / ("x" * 300)), "--force"],
     "cannot be written (File name too long)"),
    ("resect-fps-tiny", lambda r: resect_argv(r, "--fps", "1e-320"),
     "argument --fps: must be at least 0.001"),
    ("obs-cell-1mb", lambda r: resect_argv(r, obs=_obs_with(
        r, "o6.csv", ['0,P0,"' + "1" * 1_000_000 + '",2,'])),
     "o6.csv, line 34: not a CSV row (field larger than field limit"),
    ("cam-json-nested", lambda r: resect_argv(r, camera=_file(
        r, "c12.json", "[" * 100_000 + "]" * 100_000)), "c12.json: not a camera file: JSON nested"),
    ("cam-fx-negative", lambda r: resect_argv(r, camera=_camera(r, "c11.json", fx=-800.0)),
     "c11.json: field 'fx' (a focal length in pixels) must be positive, got -800"),
    # report
    *[(f"report-period-{v}", lambda r, v=v: report_argv(r, "--period", v), "argument --period")
      for v in ("0", "-2", "nan")],
    *[(f"report-harmonics-{v}", lambda r, v=v: report_argv(r, "--period", "1", "--harmonics", v),
       "argument --harmonics") for v in ("-1", "0", "100000")],
    ("report-wave-amplitude-nan", lambda r: report_argv(r, "--period", "1", "--wave-amplitude",
                                                        "nan"), "argument --wave-amplitude"),
    ("report-window-backwards", lambda r: report_argv(r, "--window", "5,1"),
     "argument --window"),
    ("report-empty-motion", lambda r: report_argv(r, run=str(_empty_run(r))),
     "motion.csv: no rows (only a header)"),
    # design
    ("design-monte-carlo-1e9", lambda r: design_argv(r, "--monte-carlo", "1000000000"),
     "argument '--monte-carlo'"),
    ("design-pose-behind", lambda r: design_argv(r, pose="0,0,0,0,0,-5"),
     "every target is behind the camera"),
    ("design-collinear", lambda r: design_argv(r, targets=_targets(
        r, "t5.csv", np.c_[np.arange(8.0), np.zeros(8), np.zeros(8)])), "lie on one line"),
    ("design-motion-huge", lambda r: design_argv(r, "--motion", "heave=1e9"),
     "heave amplitude 1e+09 m is beyond 1000 m"),
    # track
    *[(f"track-{'-'.join(a)}", lambda r, a=a: ["track", str(r / "video.avi"), "--seeds",
                                               str(r / "seeds.csv"), "--out", str(r / "old.csv"),
                                               "--force", "--no-progress", *a], m)
      for a, m in ((("--start", "-1"), "argument --start"), (("--fps", "nan"), "argument --fps"),
                   (("--min-quality", "2"), "argument --min-quality"),
                   (("--search", "nan"), "argument --search"),
                   (("--overlay", "/dev/full"), "/dev/full: is a device"),
                   (("--fps", "1e-320"), "argument --fps: must be at least 0.001"))],
    ("track-folder-odd-size", lambda r: ["track", _odd_folder(r), "--seeds",
                                         str(r / "seeds.csv"), "--out", str(r / "o.csv"),
                                         "--force", "--no-progress"],
     "f2.png: image is 80x60, the others are"),
    ("track-out-exists", lambda r: ["track", str(r / "video.avi"), "--seeds",
                                    str(r / "seeds.csv"), "--out", str(r / "old.csv"),
                                    "--no-progress"], "old.csv: exists (use --force to overwrite)"),
    # simulate / demo: recordings that cannot be rendered
    *[(f"simulate-{'-'.join(a)}", lambda r, a=a: ["simulate", "--out", str(r / "oldrun"),
                                                  "--force", "--no-progress", *a], m)
      for a, m in ((("--seconds", "nan"), "argument --seconds: must be finite"),
                   (("--seconds", "1e9"), "at most 216000 are simulated"),
                   (("--fps", "1e9"), "argument --fps: must be at most 1000"),
                   (("--size", "100000x100000"), "argument '--size'"),
                   (("--jpeg-quality", "0"), "argument --jpeg-quality"),
                   (("--reference-point", "nan,0,0"), "argument '--reference-point'"),
                   (("--occlusion-rate", "2"), "argument --occlusion-rate: must be at most 1"),
                   (("--fps", "1e-320"), "argument --fps: must be at least 0.001"))],
    ("demo-seconds-nan", lambda r: ["demo", "--out", str(r / "oldrun"), "--seconds", "nan",
                                    "--no-progress"], "argument --seconds: must be finite"),
    # run: everything checked before tracking
    ("run-reference-neg", lambda r: run_argv(r, "--reference", "-1"), "argument --reference"),
    ("run-reference-999", lambda r: run_argv(r, "--reference", "999"),
     "frame 999 is not in the video"),
    ("run-fps-0", lambda r: run_argv(r, "--fps", "0"), "argument --fps"),
    ("run-readout-word", lambda r: run_argv(r, "--readout", "fast"),
     "argument --readout: seconds (e.g. 0.025) or 'estimate'"),
    ("run-readout-2", lambda r: run_argv(r, "--sync-led", "5,5,3", "--readout", "2"),
     "argument --readout: seconds in (-1, 1)"),
    ("run-readout-free", lambda r: run_argv(r, "--readout", "estimate", "--interior", "free"),
     "argument --readout: the rolling-shutter model solves the six pose parameters"),
    ("run-sync-led-bad", lambda r: run_argv(r, "--sync-led", "5,5"), "argument '--sync-led'"),
    ("run-sync-led-huge", lambda r: run_argv(r, "--sync-led", "32,24,1e9"),
     "the disc's radius 1e+09 px is larger than the 640x480 image"),
    ("run-origin-nan", lambda r: run_argv(r, "--origin", "nan,0,0"), "argument --origin"),
    ("run-period-0", lambda r: run_argv(r, "--period", "0"), "argument --period"),
    ("run-bad-sensor", lambda r: run_argv(r, "--sensor", _file(r, "ts.csv", "time,X,Y\n1,2,3\n")),
     "ts.csv"),
    ("run-bad-seeds", lambda r: run_argv(r, seeds=_file(r, "s.csv", "id,x,y\nQ9,1,2\n")),
     "unknown target id 'Q9'"),
    ("run-bad-camera", lambda r: run_argv(r, camera=_camera(r, "c10.json", cx=1e9)),
     "principal point"),
    ("run-not-empty", lambda r: run_argv(r)[:-2] + ["--no-progress"],
     "directory exists and is not empty"),
    ("run-force-over-user-files", lambda r: run_argv(r)[:-3] + [str(r / "bad"), "--force"],
     "that this command does not write"),
    ("run-force-over-cwd", lambda r: run_argv(r)[:-3] + [".", "--force"],
     "is the current directory"),
    ("design-force-over-user-files", lambda r: design_argv(r)[:-2] + [str(r / "bad"),
                                                                     "--force"],
     "that this command does not write"),
]


def _empty_run(root):
    d = root / "bad" / "emptyrun"
    d.mkdir(parents=True, exist_ok=True)
    (d / "motion.csv").write_text(",".join(io.MOTION_COLUMNS) + "\n")
    return d


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_hostile_input_is_refused_in_one_line(world, case, capsys):
    name, build, message = case
    argv = build(world)                       # writes the case's bad input file first
    before = _snapshot(world)
    dev_full = os.stat("/dev/full").st_mode if os.path.exists("/dev/full") else None
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, (name, err)
    assert len(err.splitlines()) == 1 and err.startswith("jaxresect: error: "), (name, err)
    assert "Traceback" not in err
    assert message in err, (name, err)
    assert _snapshot(world) == before, name   # nothing created, nothing changed
    if dev_full is not None:
        assert stat.S_ISCHR(os.stat("/dev/full").st_mode)


def test_plain_yaml_camera_is_read(tmp_path):
    """A hand-written YAML camera without ``!!opencv-matrix`` (rows of numbers, or
    rows/cols/data without the tag) reads as the tagged one does."""
    from jaxresect import Camera

    ref = Camera.load(_write(tmp_path / "ok.yml", YAML_OK))
    plain = ("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n"
             "camera_matrix: [[800, 0, 320], [0, 800, 240], [0, 0, 1]]\n"
             "distortion_coefficients: [0, 0, 0, 0, 0]\n")
    untagged = YAML_OK.replace(" !!opencv-matrix", "").replace("   dt: d\n", "")
    for text in (plain, untagged):
        cam = Camera.load(_write(tmp_path / "c.yml", text))
        np.testing.assert_array_equal(np.asarray(cam.K), np.asarray(ref.K))
        assert cam.image_size == (640, 480)


def test_sparse_frames_cost_rows_not_memory(tmp_path):
    """A stray frame number of 10^9 is one row; the reader runs under a 300 MB address-space
    allowance (the dense array over the frame range would need 16 GB)."""
    import subprocess
    import sys
    import textwrap

    obs = tmp_path / "o.csv"
    obs.write_text("frame,id,x,y,time\n0,A,1,2,0\n0,B,3,4,0\n1,A,1,2,0.04\n"
                   "3000000,B,5,6,100000\n1000000000,A,7,8,\n")
    huge = tmp_path / "h.csv"
    huge.write_text("frame,id,x,y\n0,A,1,2\n1e23,A,1,2\n")
    code = textwrap.dedent(f"""
        import json, resource
        from jaxresect import io
        def vm():
            for line in open("/proc/self/status"):
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
        allowance = vm() + 300 * 2**20
        resource.setrlimit(resource.RLIMIT_AS, (allowance, allowance))
        obs = io.read_observations({str(obs)!r})
        print(json.dumps([obs.frames.tolist(), obs.xy.shape, obs.times(25.0).tolist(),
                          obs.gaps()]))
        try:
            io.read_observations({str(huge)!r})
        except ValueError as exc:
            print(exc)
    """)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1] / "src"),
           "JAX_PLATFORMS": "cpu"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.splitlines()
    frames, shape, times, gaps = json.loads(lines[0])
    assert frames == [0, 1, 3_000_000, 1_000_000_000] and shape == [4, 2, 2]
    # the time stamps as given; beyond the last one, extrapolated at the frame rate
    np.testing.assert_allclose(times, [0, 0.04, 1e5, 1e5 + (1e9 - 3e6) / 25.0])
    assert gaps == [[2, 2_999_998], [3, 996_999_999]]
    assert lines[1] == f"{huge}, line 3, column 'frame': frame number '1e23' is too large " \
                       f"(at most 2^53)"


@pytest.mark.slow
def test_smoothing_bridges_a_huge_gap(world, tmp_path, capsys):
    """``resect --smooth`` over sparse frames: 40 frames, then two frames a billion frames
    later (one seen, one with a single target).  The smoother steps through the true
    intervals, its prior restarting over a gap that long (``AbstractPrior.steps``): every frame's
    answer is finite, the far frame's from its own observations."""
    X = io.read_targets(world / "targets.csv")[1]
    K = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    rng = np.random.default_rng(1)
    far = 1_000_000_000
    frames = [*range(40), far, far + 1]
    lines = ["frame,id,x,y"]
    for f in frames:
        tt = f / 30 if f < far else 0.5
        uv = cv2.projectPoints(X, np.array([0.02 * np.sin(tt), 0, 0]),
                               np.array([0, 0.05 * np.sin(2 * tt), 6.0]), K, np.zeros(5))[0]
        uv = uv.reshape(-1, 2) + rng.normal(0, 0.2, (len(X), 2))
        seen = range(1) if f == far + 1 else range(len(X))
        lines += [f"{f},P{i},{uv[i, 0]:.4f},{uv[i, 1]:.4f}" for i in seen]
    obs = _file(world, "sparse.csv", "\n".join(lines) + "\n")
    near = _file(world, "near.csv", "\n".join(lines[:1 + 40 * len(X)]) + "\n")
    out, ref = tmp_path / "sparse_out.csv", tmp_path / "near_out.csv"
    assert main(resect_argv(world, "--smooth", "constant-velocity", obs=obs, out=str(out))) == 0
    assert main(resect_argv(world, "--smooth", "constant-velocity", obs=near,
                            out=str(ref))) == 0
    assert "Traceback" not in capsys.readouterr().err
    t, r = io.read_table(out), io.read_table(ref)
    assert list(t["frame"]) == frames and np.all(t["status"] == 0)
    assert list(t["bridged"]) == [0] * 41 + [1]
    for c in ("heave", "roll", "sigma_heave", "sigma_roll"):
        assert np.all(np.isfinite(t[c])), c
    # the far frame: from its own observations (the restarted prior is a metre wide)
    assert abs(t["heave"][40] - t["raw_heave"][40]) < 0.01 * t["raw_sigma_heave"][40]
    # the next one, 1/30 s later and unseen: the restarted velocity's 1 m/s times 1/30 s
    assert 0.02 < t["sigma_heave"][41] < 0.05
    # the near frames: the same smoother as without the far ones, to the learned prior (which
    # the far frames move on a record this short) and the chart
    assert np.max(np.abs(t["heave"][:40] - r["heave"])) < 5 * np.median(r["sigma_heave"])


def test_report_on_a_stray_frame_costs_rows_not_memory(world, tmp_path):
    """``jaxresect report`` on a motion table with one more row at frame 10^9 (issue 44: killed
    past 6 GB before): the report is written, in memory for the rows present (peak resident
    memory under 1.5 GB, run under a 6 GB address-space allowance so a regression fails
    rather than exhausts the machine)."""
    import shutil
    import subprocess
    import sys

    run = tmp_path / "run"
    shutil.copytree(world / "run", run)
    lines = (run / "motion.csv").read_text().splitlines()
    header = lines[0].split(",")
    last = dict(zip(header, lines[-1].split(",")))
    last.update(frame="1000000000", time=f"{1e9 / 30:.10g}")
    (run / "motion.csv").write_text("\n".join([*lines, ",".join(last[c] for c in header)])
                                    + "\n")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1] / "src")}

    code = ("import resource, sys\n"
            "resource.setrlimit(resource.RLIMIT_AS, (6 * 2**30, 6 * 2**30))\n"
            "from jaxresect.cli import main\n"
            f"rc = main(['report', {str(run)!r}])\n"
            "print('peak', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\nsys.exit(rc)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (run / "report.html").is_file()
    peak_kb = int(proc.stdout.split("peak")[-1])
    assert peak_kb < 1.5 * 2**20, peak_kb


def test_short_gaps_are_filled_and_times_interpolated(tmp_path):
    p = tmp_path / "o.csv"
    p.write_text("frame,id,x,y,time\n10,A,1,2,1.0\n13,A,1,2,1.3\n")
    obs = io.read_observations(p)
    assert list(obs.frames) == [10, 11, 12, 13] and obs.gaps() == []
    np.testing.assert_allclose(obs.times(30.0), [1.0, 1.1, 1.2, 1.3])
    assert np.isnan(obs.xy[1:3]).all()
    assert obs.row_of(13) == 3
    # one time stamp only: the others from the frame rate
    p.write_text("frame,id,x,y,time\n10,A,1,2,1.0\n12,A,1,2,\n")
    np.testing.assert_allclose(io.read_observations(p).times(10.0), [1.0, 1.1, 1.2])
    assert math.isclose(io.read_observations(p).times(10.0)[-1], 1.2)


# ----------------------------------------------------------------------------- readers
READERS = [("targets", lambda p: io.read_targets(p)), ("observations", io.read_observations),
           ("seeds", io.read_seeds), ("table", io.read_table)]
GARBAGE = [("binary", bytes(range(256)) * 4, "cannot be read as text"),
           ("empty", b"", "empty"), ("nul", b"\x00" * 64, "not a text file .contains NUL bytes."),
           ("header-only-spaces", b"   \n  \n", "empty"),
           ("bom-and-junk", "\ufeffa,b\n1,2\n".encode(), "missing column")]


@pytest.mark.parametrize("reader", READERS, ids=[r[0] for r in READERS])
@pytest.mark.parametrize("garbage", GARBAGE, ids=[g[0] for g in GARBAGE])
def test_readers_refuse_garbage_in_one_line(tmp_path, reader, garbage):
    _, read = reader
    name, data, message = garbage
    p = tmp_path / "f.csv"
    p.write_bytes(data)
    with pytest.raises(ValueError, match=message) as info:
        read(p)
    assert str(p) in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(ValueError, match="cannot be read|not found"):
        read(tmp_path)                                    # a directory


# ------------------------------------------------------------------- library entry points
def _resect_inputs():
    from jaxresect import Camera

    cam = Camera(800.0, 800.0, 320.0, 240.0, width=W, height=H)
    X = np.random.default_rng(2).uniform(-1, 1, (6, 3))
    uv = np.full((3, 6, 2), 100.0)
    return cam, X, uv


LIBRARY_CASES = [
    ("no-frames", lambda c, X, uv: (c, X, uv[:0]), {}, r"'image_points': no frames"),
    ("no-points", lambda c, X, uv: (c, X[:0], uv[:, :0]), {}, r"'object_points': 0 point"),
    ("three-points", lambda c, X, uv: (c, X[:3], uv[:, :3]), {}, r"'object_points': 3 point"),
    ("inf-pixel", lambda c, X, uv: (c, X, np.where(np.arange(6)[:, None] == 2, np.inf, uv)), {},
     r"'image_points': infinite value at index \(0, 2, 0\)"),
    ("nan-target", lambda c, X, uv: (c, np.where(X > 0.9, np.nan, X), uv), {},
     r"'object_points': non-finite value"),
    ("complex", lambda c, X, uv: (c, X, uv + 1j), {}, r"'image_points': complex values"),
    ("mismatch", lambda c, X, uv: (c, X, uv[:, :5]), {}, r"5 points per frame but"),
    ("shape", lambda c, X, uv: (c, X, uv[..., :1]), {}, r"last axis must have length 2"),
    ("sigma-negative", lambda c, X, uv: (c, X, uv), {"sigma_px": -1.0},
     r"'sigma_px': must be a positive number"),
    ("sigma-nan", lambda c, X, uv: (c, X, uv), {"sigma_px": float("nan")}, r"'sigma_px'"),
    ("camera", lambda c, X, uv: ("cam.json", X, uv), {}, r"'camera': expected a jaxresect"),
    ("strings", lambda c, X, uv: (c, X, uv.astype(str)), {}, r"'image_points': holds text"),
    ("objects", lambda c, X, uv: (c, X, np.where(uv > 0, None, uv).astype(object)), {},
     r"'image_points': holds Python objects"),
    ("string-targets", lambda c, X, uv: (c, X.astype(str), uv), {},
     r"'object_points': holds text"),
]


@pytest.mark.parametrize("case", LIBRARY_CASES, ids=[c[0] for c in LIBRARY_CASES])
def test_check_resect_inputs_names_the_argument(case):
    """The checks :func:`jaxresect.resect` is to make first (``_validate.check_resect_inputs``),
    on each bad input; the good input passes."""
    from jaxresect._runtime.validate import check_resect_inputs

    _, make, kw, message = case
    cam, X, uv = _resect_inputs()
    check_resect_inputs(cam, X, uv)
    check_resect_inputs(cam, X, np.where(np.eye(6, dtype=bool)[:3, :, None], np.nan, uv))
    with pytest.raises(ValueError, match=message):
        check_resect_inputs(*make(cam, X, uv), **kw)


def test_relative_motion_checks_origin_and_reference():
    import jax.numpy as jnp

    from jaxresect.motion import relative_motion

    R = jnp.broadcast_to(jnp.eye(3), (3, 3, 3))
    t = jnp.zeros((3, 3)) + jnp.arange(3.0)[:, None]
    cov = jnp.zeros((3, 6, 6))
    status = jnp.zeros(3, int)
    m = relative_motion(R, t, cov, status, reference=2, origin=[0.0, 0.0, 1.0])
    np.testing.assert_allclose(np.asarray(m.values)[0, :3], [-2, -2, -2])
    for origin, message in (([1, 2], r"'origin': expected shape \(3,\)"),
                            ([np.nan, 0, 0], r"'origin': non-finite"),
                            ("abc", r"'origin'")):
        with pytest.raises(ValueError, match=message):
            relative_motion(R, t, cov, status, origin=origin)
    with pytest.raises(ValueError, match=r"no frame has a valid pose: there is no reference for "
                                         r"the 6DOF \(3 frames: 2 x too_few_points, 1 x "
                                         r"behind_camera; mostly too few visible targets"):
        relative_motion(R, t, cov, jnp.array([1, 5, 1]))
    for ref in (-1, 3):
        with pytest.raises(ValueError, match=rf"'reference': frame index {ref} is out of range"):
            relative_motion(R, t, cov, status, reference=ref)


# ------------------------------------------------------------------- random files (seeded)
CELLS = ["0", "1", "-1", "1e23", "nan", "inf", "", "1.5", "abc", "9007199254740993", "P0", "P1",
         " ", "#", '"', "1e-300", "-0", "1e308", "\u00e9", "0x10", "1_0", "3.", ".5", ";"]
HEADERS = ["frame,id,x,y", "frame,id,x,y,time", "frame,id,x,y,time,quality", "id,X,Y,Z",
           "id,x,y", "frame", "frame,frame", ""]


def _random_csv(rng) -> str:
    rows = [HEADERS[rng.integers(len(HEADERS))]]
    for _ in range(rng.integers(0, 9)):
        rows.append(",".join(CELLS[k] for k in rng.integers(0, len(CELLS), rng.integers(0, 7))))
    return "\n".join(rows) + ("\n" if rng.random() < 0.8 else "")


def test_readers_raise_only_one_line_value_errors(tmp_path):
    """300 random small CSV files (seeded): a reader returns or raises a one-line
    ``ValueError`` naming the file; never an IndexError, OverflowError, MemoryError..."""
    rng = np.random.default_rng(18)
    p = tmp_path / "f.csv"
    for _ in range(300):
        text = _random_csv(rng)
        p.write_text(text)
        for read in (io.read_observations, io.read_targets, io.read_seeds, io.read_table):
            try:
                read(p)
            except ValueError as exc:
                assert str(p) in str(exc) and "\n" not in str(exc), (text, exc)


JSON_VALUES = [None, True, False, 0, 1, -640, 640, 640.9, 1e12, -1e-300, 1e300, "abc", "640",
               float("nan"), float("inf"), [], [0.1, 0.0, 0.0, 0.0], [0.0] * 5, [1e9] * 5,
               [0.0] * 7, {"a": 1}]


def test_camera_json_raises_only_one_line_value_errors(tmp_path):
    """300 random camera JSON files (seeded): loaded with finite numbers and a sane size, or
    refused in one line naming the file."""
    from jaxresect import Camera

    rng = np.random.default_rng(18)
    keys = ["fx", "fy", "cx", "cy", "dist", "width", "height"]
    p = tmp_path / "cam.json"
    for _ in range(300):
        doc = {"fx": 800.0, "fy": 800.0, "cx": 320.0, "cy": 240.0}
        for k in rng.choice(keys, rng.integers(0, 4), replace=False):
            doc[str(k)] = JSON_VALUES[rng.integers(len(JSON_VALUES))]
        p.write_text(json.dumps(doc))
        try:
            cam = Camera.load(p)
        except ValueError as exc:
            assert str(p) in str(exc) and "\n" not in str(exc), (doc, exc)
            continue
        assert all(math.isfinite(float(v)) for v in (cam.fx, cam.fy, cam.cx, cam.cy)), doc
        assert cam.image_size is None or all(isinstance(v, int) and v >= 1
                                             for v in cam.image_size), doc


def test_a_video_without_its_header_warns_that_its_rate_is_a_guess(world, tmp_path):
    """An AVI whose first 4 KB are zeroed: FFmpeg reads the bare MJPEG stream at its default
    25 fps (the file's is 30): the times are then a guess, and the warning says so."""
    from jaxresect.tracking import open_frames

    bad = tmp_path / "headless.avi"
    data = bytearray((world / "video.avi").read_bytes())
    data[:4096] = bytes(4096)
    bad.write_bytes(bytes(data))
    src = open_frames(str(bad))
    assert src.fps == 25.0          # FFmpeg's guess: the file says 30
    warned = src.timing().warnings()
    assert any("no container header (FFmpeg reads a bare mjpeg stream)" in w
               and "give --fps" in w for w in warned), warned
    assert not any("container header" in w for w in open_frames(str(world / "video.avi"))
                   .timing().warnings())
    # --fps: the user's rate, no guess
    assert not any("container header" in w for w in open_frames(str(bad), fps=30.0)
                   .timing().warnings())


@pytest.mark.parametrize("k1, moved, expected", [
    (0.0, False, None),
    (0.06, False, "radial/tangential signature, as a wrong distortion leaves"),
    (-0.06, False, "radial/tangential signature, as a wrong distortion leaves"),
    (0.0, True, "not a distortion signature; check the targets' coordinates"),
])
def test_a_wrong_camera_model_does_not_pass_as_valid(tmp_path, capsys, k1, moved, expected):
    """Undistorted observations (OpenCV's projections, 0.3 px noise) resected with a wrong k1,
    or with one target's coordinates 2 cm off: every frame is valid at about a pixel RMS, under
    the default sigma_px; the residuals' pattern common to every frame gives the warning, and
    the right model gives none."""
    rng = np.random.default_rng(3)
    X = np.c_[rng.uniform(-2.0, 2.0, (12, 2)), rng.uniform(-0.3, 0.3, 12)]
    K = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    ids = [f"T{i}" for i in range(12)]
    lines = ["frame,id,x,y"]
    for f in range(30):
        rv = np.array([0.01 * np.sin(f / 5), 0.008 * np.cos(f / 7), 0.0])
        uv = cv2.projectPoints(X, rv, np.array([0.0, 0.0, 8.0]), K, np.zeros(5))[0].reshape(-1, 2)
        uv += rng.normal(0, 0.3, uv.shape)
        lines += [f"{f},{i},{u:.4f},{v:.4f}" for i, (u, v) in zip(ids, uv)]
    (tmp_path / "obs.csv").write_text("\n".join(lines) + "\n")
    Xs = X.copy()
    if moved:
        Xs[4] += [0.02, 0.0, 0.0]
    io.write_targets(tmp_path / "targets.csv", ids, Xs)
    cam = {"fx": 800.0, "fy": 800.0, "cx": 320.0, "cy": 240.0, "dist": [k1, 0, 0, 0, 0],
           "width": W, "height": H}
    (tmp_path / "camera.json").write_text(json.dumps(cam))
    assert main(["resect", "--camera", str(tmp_path / "camera.json"), "--targets",
                 str(tmp_path / "targets.csv"), "--observations", str(tmp_path / "obs.csv"),
                 "--out", str(tmp_path / "p.csv"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    table = io.read_table(tmp_path / "p.csv")
    assert np.all(table["status"] == 0)
    warned = [t for t in out.splitlines() if "pattern common to every frame" in t]
    if expected is None:
        assert not warned, out
    else:
        assert len(warned) == 1 and expected in warned[0], out
        assert np.median(table["rms_px"]) < 2.0       # under the default sigma_px of 2 px


def test_a_stray_row_in_a_times_file_costs_nothing(world, tmp_path):
    """A times CSV (``--times``) with one extra row at frame 10^9: the frame table holds the
    video's frames only (not 8 GB), and the frames keep their own times."""
    from jaxresect.tracking import open_frames

    p = tmp_path / "times.csv"
    p.write_text("frame,time\n0,0.0\n1,0.04\n2,0.08\n1000000000,99.0\n")
    import tracemalloc

    tracemalloc.start()
    src = open_frames(str(world / "video.avi"), times=str(p))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 50e6, peak
    assert [src.time(k) for k in range(3)] == [0.0, 0.04, 0.08]
