"""jaxresect.analysis against closed forms: spectra, harmonics, RAOs, decay, clock offset, files."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal
from scipy.spatial.transform import Rotation

from jaxresect.analysis import (
    DOFS,
    SensorRecord,
    WaveRecord,
    compare_with_sensor,
    dof_statistics,
    dominant_periods,
    export_motion,
    fill_gaps,
    fit_rigid_transform,
    free_decay,
    harmonic_fit,
    motion_series,
    point_track,
    read_sensor,
    read_transform,
    read_wave_record,
    regular_wave_rao,
    resample,
    spectral_rao,
    wave_record_rao,
    welch_spectrum,
    write_sensor,
)
from jaxresect.io import read_motion, read_table
from jaxresect.synthetic.total_station import (
    TotalStation,
    random_station_frame,
    simulate_total_station,
)

FS = 30.0


def _table(t, dof, sigma, status=None):
    """A motion-table dict from (F, 6) values and (6,) sigmas."""
    n = len(t)
    status = np.zeros(n, int) if status is None else status
    cols = {"frame": np.arange(n), "time": t, "status": status}
    for i, d in enumerate(DOFS):
        cols[d] = np.where(status == 0, dof[:, i], np.nan)
        cols[f"sigma_{d}"] = np.where(status == 0, sigma[i], np.nan)
    return cols


# ----------------------------------------------------------------------------- spectra

def test_welch_sinusoid_peak_and_power():
    rng = np.random.default_rng(0)
    t = np.arange(6000) / FS
    A, f0 = 0.02, 0.4
    x = A * np.sin(2 * np.pi * f0 * t + 0.3) + rng.normal(0, 1e-5, t.size)
    sp = welch_spectrum(t, x)
    assert abs(sp.peak_frequency() - f0) < 0.25 * sp.resolution
    # a sinusoid's power A^2/2 sits within a few bins of its peak (Hann main lobe)
    p = sp.band_power(f0 - 3 * sp.resolution, f0 + 3 * sp.resolution)
    assert p == pytest.approx(A ** 2 / 2, rel=0.02)
    assert sp.moment(0) == pytest.approx(np.var(x), rel=0.02)
    (peak, *_) = dominant_periods(sp)
    assert peak.period == pytest.approx(1 / f0, rel=0.01)
    assert peak.fraction > 0.85


def test_welch_white_noise_level_and_gaps():
    rng = np.random.default_rng(1)
    sigma, n = 0.5, 24000
    t = np.arange(n) / FS
    x = rng.normal(0, sigma, n)
    level = 2 * sigma ** 2 / FS  # one-sided white-noise PSD
    sp = welch_spectrum(t, x, nperseg=256, detrend="constant")
    band = (sp.frequency > 0.5) & (sp.frequency < FS / 2 - 0.5)
    assert np.mean(sp.psd[band]) == pytest.approx(level, rel=0.03)
    # gaps: single samples (filled) and a long stretch (split); the level does not move
    xg = x.copy()
    xg[rng.choice(n, 200, replace=False)] = np.nan
    xg[10000:12000] = np.nan
    spg = welch_spectrum(t, xg, nperseg=256, detrend="constant")
    assert np.mean(spg.psd[band]) == pytest.approx(level, rel=0.05)
    assert spg.n_segments < sp.n_segments


def test_welch_rejects_too_long_segments():
    t = np.arange(100) / FS
    x = np.sin(t)
    x[50] = np.nan
    with pytest.raises(ValueError, match="nperseg"):
        welch_spectrum(t, x, nperseg=80, max_gap=0)


# ----------------------------------------------------------------------------- harmonics

def test_harmonic_fit_closed_form_and_calibrated_sigma():
    rng = np.random.default_rng(2)
    t = np.arange(400) / FS
    A, f0, phi, s = 0.02, 0.37, np.radians(40.0), 3e-4
    amps, phases, sds = [], [], []
    for _ in range(200):
        x = 0.1 + A * np.cos(2 * np.pi * f0 * t + phi) + rng.normal(0, s, t.size)
        x[rng.random(t.size) < 0.05] = np.nan
        h = harmonic_fit(t, x, f0, sigma=np.full(t.size, s))
        amps.append(h.amplitude)
        phases.append(h.phase_deg)
        sds.append((h.amplitude_std, h.phase_std_deg))
    amps, phases, sds = np.array(amps), np.array(phases), np.array(sds)
    assert np.mean(amps) == pytest.approx(A, rel=2e-3)
    assert np.mean(phases) == pytest.approx(40.0, abs=0.05)
    # the propagated sd matches the scatter over trials
    assert np.std(amps) == pytest.approx(np.mean(sds[:, 0]), rel=0.15)
    assert np.std(phases) == pytest.approx(np.mean(sds[:, 1]), rel=0.15)
    assert h.offset == pytest.approx(0.1, abs=1e-4)
    assert 0.7 < h.chi2_reduced < 1.3


def test_harmonic_phase_reference_and_frequency_fit():
    t = np.arange(600) / FS
    f0 = 0.5
    x = 0.03 * np.cos(2 * np.pi * f0 * t + 0.5)
    h0 = harmonic_fit(t, x, f0)
    h1 = harmonic_fit(t, x, f0, t_ref=0.25)  # phase at t_ref = phi + omega t_ref
    assert h0.phase_deg == pytest.approx(np.degrees(0.5), abs=1e-8)
    assert h1.phase_deg == pytest.approx(np.degrees(0.5 + 2 * np.pi * f0 * 0.25), abs=1e-8)
    np.testing.assert_allclose(h1.evaluate(t), x, atol=1e-12)
    rng = np.random.default_rng(3)
    xn = x + 0.002 * np.cos(2 * 2 * np.pi * f0 * t) + rng.normal(0, 3e-4, t.size)
    hf = harmonic_fit(t, xn, 0.51, fit_frequency=True, n_harmonics=2)
    assert abs(hf.frequency - f0) < 4 * hf.frequency_std
    assert hf.amplitudes[1] == pytest.approx(0.002, rel=0.05)


def test_harmonic_fit_argument_errors():
    t = np.arange(10.0)
    with pytest.raises(ValueError, match="'frequency'"):
        harmonic_fit(t, t, -1.0)
    with pytest.raises(ValueError, match="'t', 'x'"):
        harmonic_fit(t, t[:5], 1.0)


# ----------------------------------------------------------------------------- RAO

def test_spectral_rao_of_a_known_linear_system():
    rng = np.random.default_rng(4)
    n = 18000
    t = np.arange(n) / FS
    # irregular wave: white noise band-passed to 0.2-1 Hz
    bw, aw = signal.butter(4, [0.2, 1.0], btype="band", fs=FS)
    eta = signal.lfilter(bw, aw, rng.normal(size=n))
    eta *= 0.05 / eta.std()
    # heave: a second-order low-pass (known H), roll: 30 deg/m with a 0.2 s delay
    bh, ah = signal.butter(2, 0.7, fs=FS)
    heave = signal.lfilter(bh, ah, eta) + rng.normal(0, 3e-4, n)
    roll = 30 * np.concatenate([np.zeros(6), eta[:-6]]) + rng.normal(0, 0.01, n)
    dof = np.zeros((n, 6))
    dof[:, 2], dof[:, 3] = heave, roll
    dof[:, [0, 1, 4, 5]] = rng.normal(0, 1e-4, (n, 4))
    series = motion_series(_table(t, dof, [3e-4] * 3 + [0.01] * 3))
    srao = spectral_rao(series, WaveRecord(t, eta), dofs=("heave", "roll"), nperseg=512)
    r = srao["heave"]
    band = (r.frequency > 0.3) & (r.frequency < 0.9)
    _, Htrue = signal.freqz(bh, ah, worN=r.frequency[band], fs=FS)
    np.testing.assert_allclose(r.magnitude[band], np.abs(Htrue), rtol=0.05)
    np.testing.assert_allclose(np.radians(r.phase_deg[band]), np.angle(Htrue), atol=0.05)
    assert np.all(r.coherence[band] > 0.9)
    # the Bendat-Piersol sd is the right size: the errors are of its order, not far larger
    assert np.median(np.abs(r.magnitude[band] - np.abs(Htrue)) / r.magnitude_std[band]) < 3
    rr = srao["roll"]
    ph_true = -2 * np.pi * rr.frequency[band] * 6 / FS
    np.testing.assert_allclose(rr.magnitude[band], 30, rtol=0.05)
    np.testing.assert_allclose(np.angle(np.exp(1j * (np.radians(rr.phase_deg[band]) - ph_true))),
                               0, atol=0.05)


def test_regular_wave_rao_given_and_from_record():
    rng = np.random.default_rng(5)
    t = np.arange(900) / FS
    a, T, pw = 0.04, 2.5, np.radians(-30)
    w = 2 * np.pi / T
    H = {"surge": (0.5, 20.0), "heave": (0.9, -10.0), "pitch": (25.0, 95.0)}
    dof = np.zeros((t.size, 6))
    for d, (m, p) in H.items():
        dof[:, DOFS.index(d)] = m * a * np.cos(w * t + pw + np.radians(p))
    sig = np.array([3e-4] * 3 + [0.01] * 3)
    dof += rng.normal(size=dof.shape) * sig
    status = np.where(rng.random(t.size) < 0.02, 3, 0)
    series = motion_series(_table(t, dof, sig, status))
    rao = regular_wave_rao(series, amplitude=a, period=T, wave_phase_deg=np.degrees(pw))
    for d, (m, p) in H.items():
        assert rao[d].magnitude == pytest.approx(m, rel=0.01)
        assert rao[d].phase_deg == pytest.approx(p, abs=0.5)
        assert abs(rao[d].magnitude - m) < 5 * rao[d].magnitude_std
    assert rao["heave"].unit == "m/m" and rao["pitch"].unit == "deg/m"
    # a wave probe at 50 Hz on the same clock, period found from the record
    tw = np.arange(0, 31, 0.02)
    eta = a * np.cos(w * tw + pw) + rng.normal(0, 5e-4, tw.size)
    rec = wave_record_rao(series, WaveRecord(tw, eta))
    for d, (m, p) in H.items():
        assert rec[d].magnitude == pytest.approx(m, rel=0.01)
        assert rec[d].phase_deg == pytest.approx(p, abs=0.5)
        assert rec[d].magnitude_std > rao[d].magnitude_std  # the wave's own uncertainty adds
    assert rec["heave"].frequency == pytest.approx(1 / T, rel=1e-3)


# ----------------------------------------------------------------------------- statistics, decay

def test_statistics_of_a_sinusoid_with_gaps():
    t = np.arange(3000) / FS
    A, T = 0.05, 2.0
    x = 0.01 + A * np.sin(2 * np.pi * t / T)
    x[500:520] = np.nan
    st = dof_statistics(t, x, "heave", "m")
    assert st.mean == pytest.approx(0.01, abs=2e-4)
    assert st.std == pytest.approx(A / np.sqrt(2), rel=3e-3)  # the gap cuts a cycle
    assert st.significant_double_amplitude == pytest.approx(2 * np.sqrt(2) * A, rel=3e-3)
    assert st.h13 == pytest.approx(2 * A, rel=1e-3)
    assert st.zero_crossing_period == pytest.approx(T, rel=1e-3)
    # up-crossings at 2, 4, ..., 98 s: 48 cycles, less the one with the gap
    assert st.n_cycles == 47
    assert st.max == pytest.approx(0.01 + A, rel=1e-4)
    assert st.n_valid == 2980


@pytest.mark.parametrize("held", [False, True])
def test_free_decay_known_damping(held):
    rng = np.random.default_rng(6)
    t = np.arange(0, 40, 1 / FS)
    Tn, z, t0 = 3.0, 0.05, 2.0
    wn = 2 * np.pi / Tn
    wd = wn * np.sqrt(1 - z * z)
    x = 0.1 + 0.05 * np.exp(-z * wn * (t - t0)) * np.cos(wd * (t - t0))
    if held:
        x[t < t0] = 0.15
    else:
        x, t = x[t >= t0], t[t >= t0]
    x = x + rng.normal(0, 3e-4, x.size)
    x[200:210] = np.nan
    r = free_decay(t, x)
    assert r.t_start == pytest.approx(t0, abs=0.15)
    assert r.damping_ratio == pytest.approx(z, rel=0.03)
    assert r.natural_period == pytest.approx(Tn, rel=0.005)
    assert r.fit_damping_ratio == pytest.approx(z, rel=0.01)
    assert r.fit_natural_period == pytest.approx(Tn, rel=1e-3)
    assert r.fit_offset == pytest.approx(0.1, abs=1e-4)


def test_free_decay_rejects_noise():
    rng = np.random.default_rng(7)
    t = np.arange(300) / FS
    with pytest.raises(ValueError, match="extrema"):
        free_decay(t, rng.normal(0, 1e-4, t.size) + 1e-3 * (t > 5))


# ----------------------------------------------------------------------------- geometry helpers

def test_point_track_matches_scipy_rotation():
    rng = np.random.default_rng(8)
    n = 50
    dof = np.column_stack([rng.normal(0, 0.02, (n, 3)), rng.normal(0, 3, (n, 3))])
    series = motion_series(_table(np.arange(n) / FS, dof, [1e-3] * 3 + [0.01] * 3))
    p, p0 = np.array([2.0, 1.0, 0.5]), np.array([0.3, -0.2, 0.1])
    P, cov = point_track(series, p, p0)
    R = Rotation.from_euler("ZYX", dof[:, [5, 4, 3]], degrees=True).as_matrix()
    np.testing.assert_allclose(P, p0 + dof[:, :3] + (R @ (p - p0)), atol=1e-12)
    assert np.all(np.sqrt(np.diagonal(cov, axis1=1, axis2=2)) >= 1e-3 - 1e-12)


def test_rigid_transform_and_resample():
    rng = np.random.default_rng(9)
    T = random_station_frame(rng)
    src = rng.normal(size=(20, 3))
    fit = fit_rigid_transform(src, T.apply(src))
    np.testing.assert_allclose(fit.rotation, T.rotation, atol=1e-10)
    np.testing.assert_allclose(fit.translation, T.translation, atol=1e-9)
    ts = np.arange(10.0)
    x = 2 * ts
    x[4] = np.nan
    y = resample(ts, x, np.array([0.5, 3.5, 4.5, 9.0, 9.5]))
    np.testing.assert_allclose(y, [1.0, np.nan, np.nan, 18.0, np.nan])
    np.testing.assert_allclose(fill_gaps(x, 1), 2 * ts)


# ----------------------------------------------------------------------------- total station

def _wave_motion(t):
    amps = np.array([0.02, 0.01, 0.03, 2.0, 1.5, 1.0])
    ph = np.radians([10, -40, 80, 120, -150, 30])
    ramp = np.clip(t / 6, 0, 1)[:, None]
    return amps * ramp * np.cos(2 * np.pi * t[:, None] / 2.5 + ph)


def test_total_station_simulation_geometry_and_clock(tmp_path):
    frame = random_station_frame(3)
    st = TotalStation(prism=(2.0, 1.0, 0.5), rate=12.0, jitter=0.004, noise=0.0,
                      clock_offset=5.0, frame=frame, dropout=0.1, origin=(0.1, 0.0, 0.0))
    rec = simulate_total_station(_wave_motion, 0.0, 20.0, st, seed=1)
    assert np.median(np.diff(rec.true_time)) == pytest.approx(1 / 12, rel=0.05)
    np.testing.assert_allclose(rec.time - rec.true_time, 5.0)
    dof = _wave_motion(rec.true_time)
    R = Rotation.from_euler("ZYX", dof[:, [5, 4, 3]], degrees=True).as_matrix()
    ref = np.array([0.1, 0, 0]) + dof[:, :3] + R @ np.array([1.9, 1.0, 0.5])
    np.testing.assert_allclose(rec.true_reference, ref, atol=1e-12)
    ok = np.isfinite(rec.xyz).all(1)
    assert 0.8 < ok.mean() < 0.97
    np.testing.assert_allclose(rec.xyz[ok], frame.apply(ref)[ok], atol=1e-12)
    back = read_sensor(rec.write(tmp_path / "ts.csv"))
    np.testing.assert_allclose(back.time, rec.time, atol=1e-6)
    np.testing.assert_allclose(back.xyz[ok], rec.xyz[ok], atol=1e-6)
    assert np.isnan(back.xyz[~ok]).all()


def test_clock_offset_transform_and_rmse_from_simulated_sensors(tmp_path):
    rng = np.random.default_rng(10)
    t = np.arange(int(30 * FS)) / FS
    sig = np.array([3e-4] * 3 + [0.01] * 3)
    dof = _wave_motion(t) + rng.normal(size=(t.size, 6)) * sig
    status = np.where(rng.random(t.size) < 0.02, 3, 0)
    series = motion_series(_table(t, dof, sig, status))
    frame = random_station_frame(4)
    prism = (2.0, 1.0, 0.5)
    st = TotalStation(prism=prism, rate=10.0, jitter=0.005, noise=0.001, clock_offset=-7.3456,
                      frame=frame)
    rec = simulate_total_station(_wave_motion, 0.5, 29.5, st, seed=2)
    sensor = SensorRecord(rec.time, rec.xyz)
    comp = compare_with_sensor(series, sensor, prism=prism, sensor_sigma=0.001)
    assert abs(comp.clock_offset - (-7.3456)) < 1 / FS / 5
    assert abs(comp.clock_offset - (-7.3456)) < 4 * comp.clock.offset_std + 1e-4
    assert not comp.clock.ambiguous
    assert comp.transform.angle_deg == pytest.approx(frame.angle_deg, abs=0.2)
    for a in comp.axes.values():  # noise alone: about sqrt(1 mm^2 + video part)
        assert a.rmse == pytest.approx(a.expected_rmse, rel=0.15)
        assert abs(a.bias) < 1e-9  # fitted transformation: zero by construction
        assert a.correlation > 0.99
    # with the true transformation given, biases are measured and stay at noise level
    frame.write(tmp_path / "T.json")
    comp2 = compare_with_sensor(series, sensor, prism=prism,
                                transform=read_transform(tmp_path / "T.json"))
    assert abs(comp2.clock_offset - (-7.3456)) < 1 / FS / 5
    for a in comp2.axes.values():
        assert abs(a.bias) < 3e-4


# ----------------------------------------------------------------------------- files

@pytest.mark.parametrize("text, where", [
    ("time,X,Y\n0,1,2\n", "line 1: missing column(s) Z"),
    ("time,X,Y,Z\n" + "".join(f"{i},1,2,3\n" for i in range(3)) + "3,1,abc,3\n",
     "line 5, column 'Y': 'abc' is not a number"),
    ("time,X,Y,Z\n0,1,2,3\n1,1,2,3\n1,1,2,3\n", "line 4, column 'time'"),
    ("time,X,Y,Z\n0,1,2,3\n1,1,,3\n", "line 3, column 'Y': empty"),
    ("time,X,Y,Z\n0,1,2,3\n1,1,2,3\n", "2 data row(s)"),
    ("time,X,Y,Z\n0,1,2,3,4\n", "line 2: 5 fields"),
])
def test_malformed_sensor_file_one_clear_line(tmp_path, text, where):
    p = tmp_path / "ts.csv"
    p.write_text(text)
    with pytest.raises(ValueError) as exc:
        read_sensor(p)
    msg = str(exc.value)
    assert "\n" not in msg and str(p) in msg and where in msg


def test_sensor_lost_samples_and_wave_record(tmp_path):
    p = tmp_path / "ts.csv"
    write_sensor(p, np.arange(10.0), np.where(np.arange(10)[:, None] == 3, np.nan,
                                               np.ones((10, 3))))
    rec = read_sensor(p)
    assert np.isnan(rec.xyz[3]).all() and np.isfinite(rec.xyz[[0, 4]]).all()
    w = tmp_path / "w.csv"
    w.write_text("time,elevation\n" + "".join(f"{i},0.{i}\n" for i in range(7)) + "7,x\n")
    with pytest.raises(ValueError, match=r"w.csv, line 9, column 'elevation'"):
        read_wave_record(w)


def test_export_csv_npz_mat_round_trip(tmp_path):
    scipy_io = pytest.importorskip("scipy.io")
    rng = np.random.default_rng(11)
    t = np.arange(20) / FS
    status = np.zeros(20, int)
    status[5] = 3
    cols = _table(t, rng.normal(size=(20, 6)), [1e-3] * 6, status)
    cols["raw_heave"] = rng.normal(size=20)
    export_motion(cols, tmp_path / "m.csv")
    back = read_table(tmp_path / "m.csv")
    np.testing.assert_allclose(back["heave"], cols["heave"], rtol=1e-9)
    assert np.isnan(back["raw_heave"][5])
    export_motion(cols, tmp_path / "m.npz")
    z = np.load(tmp_path / "m.npz")
    np.testing.assert_array_equal(z["heave"], cols["heave"])
    names = list(z["columns"])
    assert names[:3] == ["frame", "time", "status"] and "raw_heave" in names
    assert dict(zip(names, z["units"]))["roll"] == "deg"
    assert dict(zip(names, z["units"]))["raw_heave"] == "m"
    export_motion(cols, tmp_path / "m.mat")
    m = scipy_io.loadmat(tmp_path / "m.mat", simplify_cells=True)
    np.testing.assert_array_equal(m["motion"]["heave"], cols["heave"])
    assert m["units"]["sigma_heave"] == "m" and list(m["columns"])[:2] == ["frame", "time"]
    # jaxresect's own reader gives back the CSV's table from every format
    for name in ("m.npz", "m.mat"):
        got = read_motion(tmp_path / name)
        assert list(got) == names and set(got) == set(back)
        for c in names:
            np.testing.assert_array_equal(got[c], z[c])
            np.testing.assert_allclose(got[c], back[c], rtol=1e-9, atol=0)
    # a torn copy, another NumPy file under the name, garbage: one line each, no traceback
    whole = (tmp_path / "m.npz").read_bytes()
    (tmp_path / "torn.npz").write_bytes(whole[:len(whole) // 2])
    np.save(tmp_path / "array.npy", np.zeros(3))
    (tmp_path / "array.npy").rename(tmp_path / "array.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    (tmp_path / "bad.mat").write_bytes(b"garbage")
    for name in ("torn.npz", "array.npz", "bad.npz", "bad.mat"):
        with pytest.raises(ValueError, match=rf"{name}: not a motion table in") as e:
            read_motion(tmp_path / name)
        assert "\n" not in str(e.value)
    assert read_motion(tmp_path / "m.csv")["frame"].dtype.kind == "i"
    with pytest.raises(ValueError, match="'format'"):
        export_motion(cols, tmp_path / "m.xyz", "xlsx")


def test_clock_offset_of_strictly_periodic_motion_is_flagged_ambiguous():
    t = np.arange(900) / FS
    amps = np.array([0.02, 0.01, 0.03, 2.0, 1.5, 1.0])

    def periodic(tt):
        return amps * np.cos(2 * np.pi * np.asarray(tt)[:, None] / 2.5 + np.arange(6))

    rng = np.random.default_rng(12)
    sig = np.array([3e-4] * 3 + [0.01] * 3)
    series = motion_series(_table(t, periodic(t) + rng.normal(size=(t.size, 6)) * sig, sig))
    st = TotalStation(prism=(1.0, 1.0, 1.0), clock_offset=0.7, frame=random_station_frame(1))
    rec = simulate_total_station(periodic, 0.0, 30.0, st, seed=1)
    comp = compare_with_sensor(series, SensorRecord(rec.time, rec.xyz), prism=(1.0, 1.0, 1.0))
    assert comp.clock.ambiguous
    # tie broken by the largest overlap: here the records span the same time, offset 0.7 s
    assert comp.clock_offset == pytest.approx(0.7, abs=1 / FS)


def test_harmonic_fit_inflates_sigma_for_correlated_errors():
    rng = np.random.default_rng(13)
    t = np.arange(3000) / FS
    x = 0.02 * np.cos(2 * np.pi * 0.4 * t)
    white = rng.normal(0, 3e-4, t.size)
    ma5 = np.convolve(rng.normal(0, 3e-4, t.size), np.ones(5) / np.sqrt(5), "same")
    s = np.full(t.size, 3e-4)
    hw = harmonic_fit(t, x + white, 0.4, sigma=s, correlated=True)
    hc = harmonic_fit(t, x + ma5, 0.4, sigma=s, correlated=True)
    assert hw.variance_inflation < 1.3
    # a 5-frame moving average: integrated autocorrelation 1 + 2 (4 + 3 + 2 + 1) / 5 = 5
    assert hc.variance_inflation == pytest.approx(5.0, rel=0.2)
    h0 = harmonic_fit(t, x + ma5, 0.4, sigma=s)
    assert hc.amplitude_std == pytest.approx(h0.amplitude_std * np.sqrt(hc.variance_inflation))


def test_compare_fits_the_prism_position():
    rng = np.random.default_rng(14)
    t = np.arange(int(20 * FS)) / FS
    sig = np.array([3e-4] * 3 + [0.01] * 3)
    series = motion_series(_table(t, _wave_motion(t) + rng.normal(size=(t.size, 6)) * sig, sig))
    prism = np.array([1.5, 0.8, 0.6])
    st = TotalStation(prism=tuple(prism), clock_offset=3.3, frame=random_station_frame(3))
    rec = simulate_total_station(_wave_motion, 0.0, 20.0, st, seed=1)
    sensor = SensorRecord(rec.time, rec.xyz)
    wrong = compare_with_sensor(series, sensor, prism=(1.0, 0.5, 0.3))
    comp = compare_with_sensor(series, sensor, prism=(1.0, 0.5, 0.3), fit_prism=True)
    assert np.max(np.abs(comp.prism - prism)) < 0.01
    assert abs(comp.clock_offset - 3.3) < 2e-3
    assert max(a.rmse for a in comp.axes.values()) < 1.5e-3
    assert max(a.rmse for a in wrong.axes.values()) > 4e-3  # a wrong lever arm shows
    # with the true frame given, only the prism is fitted and the frame stays as given
    given = compare_with_sensor(series, sensor, prism=(1.0, 0.5, 0.3), transform=st.frame,
                                fit_prism=True)
    np.testing.assert_array_equal(given.transform.rotation, st.frame.rotation)
    assert np.max(np.abs(given.prism - prism)) < 0.01
