"""The whole job end to end on a second of simulated video, and the CLI's one-line errors."""

import json

import numpy as np
import pytest

from jaxresect import io
from jaxresect.cli import main
from jaxresect.commands.demo import truth_errors


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "d"
    rc = main(["demo", "--out", str(out), "--seconds", "1", "--no-progress", "--smooth",
               "none"])
    assert rc == 0
    return out


def test_demo_writes_every_file_and_meets_the_accuracy(demo_run):
    run = demo_run / "run"
    for name in ("observations.csv", "motion.csv", "residuals.csv", "summary.json",
                 "overlay.png", "report.html"):
        assert (run / name).is_file(), name
    assert list((run / "figures").glob("*.png"))
    table = io.read_table(run / "motion.csv")
    truth = io.read_table(demo_run / "input" / "truth.csv")
    summary = json.loads((run / "summary.json").read_text())
    assert summary["n_frames"] == 30 and summary["valid_fraction"] >= 0.99
    errs = truth_errors(table, truth, summary["reference_frame"], summary["origin"])
    e = errs["per-frame"]
    assert e["valid"] >= 0.99
    np.testing.assert_array_less(e["rms"][:3], 1.0e-3)   # metres: <= 1 mm
    np.testing.assert_array_less(e["rms"][3:], 0.04)     # degrees
    # the motion table has the docs/conventions.md columns first, in order
    header = (run / "motion.csv").read_text().splitlines()[0].split(",")
    assert tuple(header[:len(io.MOTION_COLUMNS)]) == io.MOTION_COLUMNS
    obs_header = (run / "observations.csv").read_text().splitlines()[0]
    assert obs_header.startswith("frame,id,x,y")


def resect_on_demo(demo_run, out, *extra):
    """``jaxresect resect`` on the demo run's observations, writing ``out``; its exit code."""
    inp = demo_run / "input"
    return main(["resect", "--camera", str(inp / "camera.json"), "--targets",
                 str(inp / "targets.csv"), "--observations",
                 str(demo_run / "run" / "observations.csv"), "--out", str(out),
                 "--no-progress", *extra])


def test_resect_command_on_the_demo_observations(demo_run, tmp_path, capsys):
    out = tmp_path / "poses.csv"
    rc = resect_on_demo(demo_run, out)
    assert rc == 0
    assert "30 frames, 30 valid" in capsys.readouterr().out
    a = io.read_table(out)
    b = io.read_table(demo_run / "run" / "motion.csv")
    np.testing.assert_allclose(a["heave"], b["heave"], atol=1e-12)
    # an existing output is not overwritten silently
    assert resect_on_demo(demo_run, out) == 2
    assert "exists (use --force" in capsys.readouterr().err


def test_cli_errors_are_one_line(demo_run, tmp_path, capsys):
    inp = demo_run / "input"
    bad_targets = tmp_path / "t.csv"
    bad_targets.write_text("id,X,Y,Z\nP1,0,0,0\nP2,1,x,0\n")
    cases = [
        (["run", str(tmp_path / "missing.avi"), "--camera", str(inp / "camera.json"),
          "--targets", str(inp / "targets.csv"), "--seeds", str(inp / "seeds.csv"), "--out",
          str(tmp_path / "r1")], "missing.avi: video not found"),
        (["run", str(inp / "video.avi"), "--camera", str(tmp_path / "nocam.json"),
          "--targets", str(inp / "targets.csv"), "--seeds", str(inp / "seeds.csv"), "--out",
          str(tmp_path / "r2")], "nocam.json: camera file not found"),
        (["resect", "--camera", str(inp / "camera.json"), "--targets", str(bad_targets),
          "--observations", str(demo_run / "run" / "observations.csv"), "--out",
          str(tmp_path / "p.csv")], "line 3, column 'Y': 'x' is not a number"),
        (["resect", "--camera", str(inp / "camera.json"), "--targets",
          str(inp / "targets.csv"), "--observations", str(tmp_path / "none.csv"), "--out",
          str(tmp_path / "p.csv")], "none.csv: observations file not found"),
        (["run", str(inp / "video.avi"), "--camera", str(inp / "camera.json"),
          "--targets", str(inp / "targets.csv"), "--seeds", str(inp / "seeds.csv"), "--out",
          str(demo_run / "run")], "directory exists and is not empty"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert message in err, (argv, err)
        assert len(err.splitlines()) == 1 and "Traceback" not in err


def test_resect_command_smooths_with_a_learned_prior(demo_run, tmp_path, capsys):
    out = tmp_path / "smoothed.csv"
    rc = resect_on_demo(demo_run, out, "--smooth", "constant-velocity")
    assert rc == 0
    assert "ConstantVelocity prior learned" in capsys.readouterr().out
    a = io.read_table(out)
    truth = io.read_table(demo_run / "input" / "truth.csv")
    header = out.read_text().splitlines()[0].split(",")
    assert tuple(header[:len(io.MOTION_COLUMNS)]) == io.MOTION_COLUMNS
    for name in ("bridged", "raw_status", "raw_heave", "raw_sigma_heave"):
        assert name in a
    assert np.all(a["status"] == 0) and np.all(a["sigma_heave"][1:] > 0)
    errs = truth_errors(a, truth, 0, [0.0, 0.0, 0.0])
    np.testing.assert_array_less(errs["smoothed"]["rms"][:3], 1.0e-3)
    np.testing.assert_array_less(errs["smoothed"]["rms"][3:], 0.04)


def test_resect_command_keeps_a_stray_frame_sparse(demo_run, tmp_path, capsys):
    """A stray row numbered 10^9 is one more row of the table, not 10^9 (issue 18); the other
    frames' answers do not change; with --smooth it is refused, naming the line."""
    inp = demo_run / "input"
    text = (demo_run / "run" / "observations.csv").read_text()
    first = text.splitlines()[1].split(",")
    stray = ",".join(["1000000000", *first[1:4], "", *first[5:]])   # no time stamp
    obs = tmp_path / "obs.csv"
    obs.write_text(text + stray + "\n")
    argv = ["resect", "--camera", str(inp / "camera.json"), "--targets",
            str(inp / "targets.csv"), "--observations", str(obs), "--no-progress"]
    assert main([*argv, "--out", str(tmp_path / "p.csv")]) == 0
    a = io.read_table(tmp_path / "p.csv")
    b = io.read_table(demo_run / "run" / "motion.csv")
    assert a["frame"][-1] == 1e9 and len(a["frame"]) == len(b["frame"]) + 1
    np.testing.assert_allclose(a["heave"][:-1], b["heave"], atol=1e-12)
    capsys.readouterr()
    assert main([*argv, "--out", str(tmp_path / "s.csv"), "--smooth"]) == 2
    n_lines = len(text.splitlines()) + 1
    assert f"obs.csv, line {n_lines}: frame 1000000000 follows frame 29" in capsys.readouterr().err
    assert not (tmp_path / "s.csv").exists()
