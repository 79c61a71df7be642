"""``build_report`` and ``jaxresect report`` on fabricated run directories with known truth."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from jaxresect.analysis import DOFS, write_wave_record
from jaxresect.cli import main
from jaxresect.io import write_table
from jaxresect.report import ReportOptions, build_report, load_run
from jaxresect.synthetic.total_station import (
    TotalStation,
    random_station_frame,
    simulate_total_station,
)

FPS = 30.0
PERIOD = 2.5
WAVE_AMP = 0.04
RAO = np.array([0.5, 0.25, 0.75, 50.0, 37.5, 25.0])  # m/m and deg/m
RAO_PHASE = np.array([10.0, -40.0, 80.0, 120.0, -150.0, 30.0])
SIG = np.array([3e-4] * 3 + [0.01] * 3)


def _truth(t):
    ramp = np.clip(np.asarray(t) / 5.0, 0, 1)[:, None]
    return ramp * WAVE_AMP * RAO * np.cos(2 * np.pi * np.asarray(t)[:, None] / PERIOD
                                          + np.radians(RAO_PHASE))


def _fabricate(run: Path, *, n=900, seed=0, residuals=True, summary=True, raw=True,
               overlay=False) -> Path:
    """A run directory like ``jaxresect run`` writes, from a regular-wave truth + noise."""
    rng = np.random.default_rng(seed)
    run.mkdir(parents=True, exist_ok=True)
    t = np.arange(n) / FPS
    per_frame = _truth(t) + rng.normal(size=(n, 6)) * SIG
    kernel = np.ones(3) / 3
    smooth = np.stack([np.convolve(per_frame[:, i], kernel, "same") for i in range(6)], 1)
    smooth[[0, -1]] = per_frame[[0, -1]]
    status = np.zeros(n, int)
    status[rng.random(n) < 0.01] = 3
    status[400:410] = 7
    cols = {"frame": np.arange(n), "time": t, "status": status,
            "rms_px": np.abs(rng.normal(0.1, 0.02, n))}
    for i, d in enumerate(DOFS):
        cols[d] = smooth[:, i] if raw else per_frame[:, i]
        cols[f"sigma_{d}"] = np.full(n, SIG[i] / (np.sqrt(3) if raw else 1))
        if raw:
            cols[f"raw_{d}"] = per_frame[:, i]
            cols[f"raw_sigma_{d}"] = np.full(n, SIG[i])
    cols["n_points"] = np.full(n, 12)
    write_table(run / "motion.csv", cols)
    if summary:
        (run / "summary.json").write_text(json.dumps({"fps": FPS, "n_frames": n,
                                                      "origin": [0.0, 0.0, 0.0]}))
    if residuals:
        lines = ["frame,id,res_x,res_y,outlier"]
        for f in range(0, n, 15):
            for j in range(8):
                out = rng.random() < 0.02
                r = rng.normal(0, 0.1, 2) * (30 if out else 1)
                lines.append(f"{f},P{j},{r[0]:.4f},{r[1]:.4f},{int(out)}")
        (run / "residuals.csv").write_text("\n".join(lines) + "\n")
    if overlay:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(2, 1))
        fig.savefig(run / "overlay.png")
    return run


def _images(html_path: Path) -> list[str]:
    return re.findall(r'<img src="([^"]+)"', html_path.read_text())


def test_build_report_with_waves_and_sensor(tmp_path):
    run = _fabricate(tmp_path / "run", overlay=True)
    tw = np.arange(0, 31, 0.02)
    write_wave_record(tmp_path / "waves.csv", tw,
                      WAVE_AMP * np.clip(tw / 5, 0, 1) * np.cos(2 * np.pi * tw / PERIOD))
    st = TotalStation(prism=(2.0, 1.0, 0.5), rate=10, jitter=0.004, noise=0.001,
                      clock_offset=4.321, frame=random_station_frame(5), dropout=0.02)
    simulate_total_station(_truth, 0.2, 29.8, st, seed=1).write(tmp_path / "ts.csv")
    html = build_report(run, ReportOptions(waves=tmp_path / "waves.csv", sensor=tmp_path / "ts.csv",
                                           period=PERIOD, prism=(2.0, 1.0, 0.5),
                                           sensor_sigma=0.001, export=("npz", "mat"),
                                           window=(6.0, None)))
    assert html == run / "report.html"
    imgs = _images(html)
    for name in ("timeseries", "spectra", "residuals", "harmonics", "sensor_timeseries",
                 "bland_altman", "clock_offset"):
        assert f"figures/{name}.png" in imgs
    assert "overlay.png" in imgs
    for src in imgs:  # every figure is a PNG next to the page, linked relatively
        assert not Path(src).is_absolute()
        assert (run / src).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (run / "motion.npz").exists() and (run / "motion.mat").exists()
    res = json.loads((run / "analysis.json").read_text())
    for i, d in enumerate(DOFS):
        assert res["rao"][d]["magnitude"] == pytest.approx(RAO[i], rel=0.005)
        assert res["rao"][d]["phase_deg"] == pytest.approx(RAO_PHASE[i], abs=0.5)
        # the smoothed series' sd is inflated for its correlated errors, the raw one's is not
        assert res["harmonics"][d]["variance_inflation"] > 1.5
        assert res["harmonics_raw"][d]["variance_inflation"] == 1.0
    assert res["sensor"]["clock_offset_s"] == pytest.approx(4.321, abs=1 / FPS)
    for a in res["sensor"]["axes"].values():
        assert a["rmse"] == pytest.approx(a["expected_rmse"], rel=0.2)
    assert res["statistics"]["heave"]["n_total"] == 900 - 180  # the window starts at 6 s
    assert "regular" in html.read_text()  # a regular wave: no spectral RAO


def test_report_cli_minimal_run_and_decay(tmp_path, capsys):
    run = _fabricate(tmp_path / "run", n=400, residuals=False, summary=False, raw=False)
    rc = main(["report", str(run), "--period", str(PERIOD), "--out", str(tmp_path / "rep"),
               "--export", "npz"])
    assert rc == 0
    out = tmp_path / "rep"
    assert "report:" in capsys.readouterr().out
    page = (out / "report.html").read_text()
    assert "No residuals.csv" in page and "Harmonic analysis" in page
    assert (out / "motion.npz").exists()
    for src in _images(out / "report.html"):
        assert (out / src).exists()
    # free decay
    t = np.arange(600) / FPS
    wn, z = 2 * np.pi / 3.0, 0.04
    x = 0.05 * np.exp(-z * wn * t) * np.cos(wn * np.sqrt(1 - z * z) * t)
    cols = {"frame": np.arange(600), "time": t, "status": np.zeros(600, int)}
    for d in DOFS:
        cols[d] = x if d == "heave" else np.zeros(600)
    dec = tmp_path / "decay"
    dec.mkdir()
    write_table(dec / "motion.csv", cols)
    assert main(["report", str(dec), "--decay", "heave"]) == 0
    res = json.loads((dec / "analysis.json").read_text())
    assert res["free_decay"]["heave"]["fit_damping_ratio"] == pytest.approx(z, rel=0.01)
    assert "figures/decay_heave.png" in _images(dec / "report.html")


def test_report_cli_errors_are_one_line(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("jaxresect: error:") and "run directory not found" in err
    run = _fabricate(tmp_path / "run", n=200, residuals=False)
    bad = tmp_path / "ts.csv"
    bad.write_text("time,X,Y,Z\n" + "".join(f"{i},0,0,0\n" for i in range(9)) + "9,0,zero,0\n")
    assert main(["report", str(run), "--sensor", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"{bad}, line 11, column 'Y'" in err
    assert main(["report", str(run), "--wave-amplitude", "0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("jaxresect: error: argument --wave-amplitude: a regular wave needs its "
                   "--period too")
    assert main(["report", str(run), "--period", "1", "--prism", "nan,0,0"]) == 2
    assert capsys.readouterr().err.strip() == ("jaxresect: error: argument --prism: must be "
                                               "finite, got nan")
    assert main(["report", str(run), "--window", "1,nan"]) == 2
    assert "argument --window end: must be finite" in capsys.readouterr().err
    assert not (run / "report.html").exists()


def test_load_run_reads_raw_and_residuals(tmp_path):
    run = load_run(_fabricate(tmp_path / "run", n=120))
    assert run.raw is not None and run.series.label == "smoothed"
    assert run.series.valid.sum() < 120 and np.isnan(run.series["heave"][~run.series.valid]).all()
    ids, rms, norms, nout = run.residuals.per_target()
    assert ids[0] == "P0" and rms.shape == (8, 2) and np.all(rms < 0.2)


def test_report_of_a_run_without_valid_frames_still_builds(tmp_path):
    n = 60
    cols = {"frame": np.arange(n), "time": np.arange(n) / FPS, "status": np.full(n, 7)}
    for d in DOFS:
        cols[d] = np.zeros(n)
    run = tmp_path / "run"
    run.mkdir()
    write_table(run / "motion.csv", cols)
    html = build_report(run, ReportOptions(period=PERIOD, decay=("heave",)))
    page = html.read_text()
    assert "0 of 60" in page and "Not available" in page
    res = json.loads((run / "analysis.json").read_text())
    assert "harmonics" in res["failed"]


@pytest.mark.parametrize("kwargs, message", [
    ({"period": 0.0}, "argument 'period': must be greater than 0, got 0.0"),
    ({"period": float("nan")}, "argument 'period': must be finite, got nan"),
    ({"n_harmonics": 51}, "argument 'n_harmonics': must be at most 50, got 51"),
    ({"n_harmonics": 1.5}, "argument 'n_harmonics': must be a whole number, got 1.5"),
    ({"wave_amplitude": 0.1}, "argument 'wave_amplitude': a regular wave needs its 'period' too"),
    ({"waves": "w.csv", "wave_amplitude": 0.1},
     "arguments 'waves' and 'wave_amplitude': give one or the other"),
    ({"decay": ["heave", "bob"]}, "argument 'decay': 'bob' is not one of surge"),
    ({"export": ("xls",)}, "argument 'export': 'xls' is not one of npz, mat, csv"),
    ({"window": (5.0, 1.0)}, "argument 'window': the end 1 s must be after the start 5 s"),
    ({"window": (1.0,)}, "argument 'window': expected (start, end) in seconds"),
    ({"prism": (1.0, 2.0)}, "argument 'prism': expected three numbers X,Y,Z (m)"),
    ({"max_offset": -1.0}, "argument 'max_offset': must be greater than 0, got -1.0"),
    ({"fps": 0}, "argument 'fps': must be greater than 0, got 0"),
])
def test_report_options_are_checked_when_made(kwargs, message):
    with pytest.raises(ValueError) as info:
        ReportOptions(**kwargs)
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


def test_report_options_normalise_and_refuse_the_old_call(tmp_path):
    o = ReportOptions(decay=["heave"], export=["npz"], prism=np.array([1, 2, 3]), period=2)
    assert o.decay == ("heave",) and o.export == ("npz",) and o.prism == (1.0, 2.0, 3.0)
    assert o == ReportOptions(decay=("heave",), export=("npz",), prism=(1, 2, 3), period=2)
    with pytest.raises(TypeError, match="ReportOptions"):
        build_report(_fabricate(tmp_path / "run", n=60), "waves.csv")
