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


@pytest.mark.slow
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


@pytest.mark.slow
def test_resect_command_keeps_a_stray_frame_sparse(demo_run, tmp_path, capsys):
    """A stray row numbered 10^9 is one more row of the table, not 10^9 (issue 18); the other
    frames' answers do not change; with --smooth the smoother bridges it (its prior
    restarting over the gap), every number finite."""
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
    assert main([*argv, "--out", str(tmp_path / "s.csv"), "--smooth"]) == 0
    assert "Traceback" not in capsys.readouterr().err
    sm = io.read_table(tmp_path / "s.csv")
    assert sm["frame"][-1] == 1e9 and sm["bridged"][-1] == 1 and np.all(sm["status"] == 0)
    for c in ("heave", "sigma_heave", "roll", "sigma_roll"):
        assert np.all(np.isfinite(sm[c])), c


def _budget_inputs(demo_run, tmp_path):
    """The demo's camera as an OpenCV YAML file with an intrinsics covariance (as written by
    ``jaxresect calibrate``) and its targets with sX,sY,sZ of 2 mm."""
    import cv2

    import jaxresect as jr

    inp = demo_run / "input"
    cam = jr.Camera.load(inp / "camera.json")
    yml = tmp_path / "camera.yml"
    cam.save(yml)
    sd = np.array([0.8, 0.8, 0.6, 0.6, 0.004, 0.01, 2e-4, 2e-4, 0.02])   # fx..k3
    fs = cv2.FileStorage(str(yml), cv2.FILE_STORAGE_APPEND)
    fs.write("intrinsics_covariance", np.diag(sd ** 2))
    fs.write("intrinsics_names", "fx fy cx cy k1 k2 p1 p2 k3")
    fs.release()
    ids, X = io.read_targets(inp / "targets.csv")
    tgt = tmp_path / "targets.csv"
    io.write_targets(tgt, ids, X, sigmas=np.full((len(ids), 3), 0.002))
    return cam, yml, ids, X, tgt, np.diag(sd ** 2)


def test_resect_command_writes_the_uncertainty_budget(demo_run, tmp_path, capsys):
    """A camera file with an intrinsics covariance and targets with sX,sY,sZ: the motion table
    gets the budget's columns (the same as jaxresect.budget on the same resection) and the
    total combines the table's own sigma with the systematic part; a targets file with only
    some of the columns is a one-line error."""
    import jaxresect as jr
    from jaxresect.budget import uncertainty_budget

    cam, yml, ids, X, tgt, cov = _budget_inputs(demo_run, tmp_path)
    out = tmp_path / "poses.csv"
    obs = demo_run / "run" / "observations.csv"
    rc = main(["resect", "--camera", str(yml), "--targets", str(tgt), "--observations",
               str(obs), "--out", str(out), "--no-progress"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "uncertainty budget from intrinsics" in printed and "sX,sY,sZ" in printed
    table = io.read_table(out)
    o = io.read_observations(obs, ids=ids)
    res = jr.resect(cam, X, o.xy)
    b = uncertainty_budget(cam, X, o.xy, res, intrinsics_cov=cov,
                           target_sigmas=np.full((len(ids), 3), 0.002))
    for i, d in enumerate(("surge", "sway", "heave", "roll", "pitch", "yaw")):
        ok = np.isfinite(table[f"sigma_sys_{d}"])
        assert ok.sum() >= 29
        np.testing.assert_allclose(table[f"sigma_sys_{d}"][ok], b.sigma_systematic[ok, i],
                                   rtol=1e-9)
        np.testing.assert_allclose(table[f"sigma_intr_{d}"][ok], b.sigma_intrinsics[ok, i],
                                   rtol=1e-9)
        np.testing.assert_allclose(table[f"sigma_total_{d}"][ok], np.hypot(
            table[f"sigma_{d}"][ok], table[f"sigma_sys_{d}"][ok]), rtol=1e-9)
    # the reference frame: exact by definition
    assert table["sigma_sys_heave"][0] == 0.0 and np.nanmax(table["sigma_sys_heave"]) > 1e-5

    bad = tmp_path / "bad_targets.csv"
    bad.write_text("id,X,Y,Z,sX\n" + "\n".join(f"{i},{p[0]},{p[1]},{p[2]},0.001"
                                               for i, p in zip(ids, X)) + "\n")
    rc = main(["resect", "--camera", str(yml), "--targets", str(bad), "--observations",
               str(obs), "--out", str(tmp_path / "p2.csv"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc != 0 and "sX without sY, sZ" in err and len(err.strip().splitlines()) == 1


def test_run_pipeline_writes_the_budget_to_summary_and_report(demo_run, tmp_path):
    """`jaxresect run` with the budget's inputs: summary.json carries the per-DOF budget, the
    motion table its columns, and the report a budget section with its figure."""
    from jaxresect.pipeline import RunOptions, SolveOptions, run_pipeline

    _, yml, _, _, tgt, _ = _budget_inputs(demo_run, tmp_path)
    inp = demo_run / "input"
    out = tmp_path / "run"
    run_pipeline(inp / "video.avi", yml, tgt, out, progress=False,
                 options=RunOptions(seeds=inp / "seeds.csv", solve=SolveOptions()))
    summary = json.loads((out / "summary.json").read_text())
    b = summary["uncertainty_budget"]
    assert len(b["sources"]) == 2 and b["reference_frame"] == summary["reference_frame"]
    heave = b["per_dof"]["heave"]
    assert heave["systematic"] > 0 and heave["total"] >= heave["systematic"]
    np.testing.assert_allclose(heave["systematic"] ** 2,
                               heave["intrinsics"] ** 2 + heave["targets"] ** 2, rtol=1e-6)
    assert "sigma_sys_heave" in (out / "motion.csv").read_text().splitlines()[0]
    page = (out / "report.html").read_text()
    assert 'id="budget"' in page and (out / "figures" / "budget.png").is_file()


@pytest.mark.slow
def test_run_takes_the_solver_options_of_resect(demo_run, tmp_path, capsys):
    """`jaxresect run` has resect's --fix and --sigma-px (issue 17: one set of solver
    options): a-priori sigmas scale the 6DOF's sigmas exactly, the held parameter is recorded,
    and an unknown parameter is refused in one line before tracking starts."""
    inp = demo_run / "input"
    base = ["run", str(inp / "video.avi"), "--camera", str(inp / "camera.json"), "--targets",
            str(inp / "targets.csv"), "--seeds", str(inp / "seeds.csv"), "--smooth", "none",
            "--no-report", "--no-progress", "--fix", "kappa"]
    sig = {}
    for s in (0.5, 1.0):
        out = tmp_path / f"run{s}"
        assert main([*base, "--sigma-px", str(s), "--out", str(out)]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["fix"] == ["kappa"] and summary["sigma_px"] == s
        sig[s] = io.read_table(out / "motion.csv")["sigma_heave"]
    ok = np.isfinite(sig[1.0]) & (sig[1.0] > 0)
    assert ok.sum() > 20
    # exact to the table's 10 significant digits (each value rounded to 5e-10 relative)
    np.testing.assert_allclose(sig[1.0][ok], 2.0 * sig[0.5][ok], rtol=1.5e-9)
    capsys.readouterr()
    assert main([*base[:-1], "omega,bogus", "--out", str(tmp_path / "bad")]) != 0
    err = capsys.readouterr().err
    assert "--fix" in err and "'bogus'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "bad").exists()
