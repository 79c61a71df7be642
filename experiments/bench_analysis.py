"""Accuracy of jaxresect.analysis on simulated data with known truth (issue 8).

Three experiments, each Monte Carlo over noise, gaps and (for the sensor) clock offsets and
instrument frames, each with its peer measured in the same run:

A. Harmonic fit on the demo scene's motion (``jaxresect.synthetic.RegularWaves()`` defaults:
   one period per degree of freedom, 2.7-4.6 s; 5 s at 30 fps as ``jaxresect demo``), per-frame
   white noise 0.3 mm / 0.01 deg, 1 % invalid frames and a 10-frame occlusion gap.
   Target: amplitude within 1 %, phase within 1 deg.  Peer: the FFT bin of the gap-filled record.
B. The same on a 60 s regular-wave basin test (all six at T = 2.5 s), with white noise and with
   noise correlated over 5 frames (as a smoother leaves it), to see whether the propagated
   sigmas stay honest.
C. Total-station comparison: a prism at (1.5, 0.8, 0.6) m tracked at 10 Hz (5 ms jitter, 1 mm
   noise, 2 % lost samples) in a random survey frame, with a random clock offset in +-100 s,
   against the 6DOF of A (5 s) and of a 60 s record.  Target: offset within one video frame
   (33.3 ms); RMSE consistent with the two noises.  Peer: the integer-lag cross-correlation peak.

Run:  python experiments/bench_analysis.py [--trials N] [--json experiments/results/bench.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from datetime import datetime, timezone

import numpy as np

import jaxresect
from jaxresect.analysis import (
    DOFS,
    SensorRecord,
    compare_with_sensor,
    harmonic_fit,
    motion_series,
)
from jaxresect.synthetic import RegularWaves
from jaxresect.synthetic.total_station import (
    TotalStation,
    random_station_frame,
    simulate_total_station,
)

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _machine  # noqa: E402  (experiments/_machine.py)

jaxresect.configure()  # float64, one CPU device per core, the compilation cache

FPS = 30.0
SIG = np.array([3e-4] * 3 + [0.01] * 3)  # per-frame noise: m and deg
PRISM = np.array([1.5, 0.8, 0.6])
TS_NOISE = 1e-3


def machine() -> str:
    return _machine.machine("scipy")


def table(t, dof_deg, status):
    cols = {"frame": np.arange(len(t)), "time": t, "status": status}
    for i, d in enumerate(DOFS):
        cols[d] = np.where(status == 0, dof_deg[:, i], np.nan)
        cols[f"sigma_{d}"] = np.where(status == 0, SIG[i], np.nan)
    return cols


def gaps(rng, n):
    status = np.where(rng.random(n) < 0.01, 3, 0)
    k = rng.integers(0, n - 10)
    status[k:k + 10] = 7
    return status


def truth_deg(motion, t):
    s = np.asarray(motion.sixdof(t), float).copy()
    s[:, 3:] = np.degrees(s[:, 3:])
    return s


def noise(rng, n, correlated):
    e = rng.normal(size=(n, 6))
    if correlated:  # a 5-frame moving average, rescaled to the same per-frame sd
        k = np.ones(5) / np.sqrt(5)
        e = np.stack([np.convolve(e[:, i], k, "same") for i in range(6)], 1)
    return e * SIG


def fft_peer(t, x, f):
    """Amplitude and phase of the FFT bin nearest ``f`` of the gap-filled, de-meaned record."""
    ok = np.isfinite(x)
    y = np.interp(t, t[ok], x[ok])
    y = y - y.mean()
    X = np.fft.rfft(y)
    fr = np.fft.rfftfreq(len(y), t[1] - t[0])
    k = int(np.argmin(np.abs(fr - f)))
    return 2 * np.abs(X[k]) / len(y), np.degrees(np.angle(X[k]))


def wrap(d):
    return (np.asarray(d) + 180.0) % 360.0 - 180.0


def harmonic_experiment(rng, motion, seconds, trials, correlated=False):
    t = np.arange(int(round(seconds * FPS))) / FPS
    true = truth_deg(motion, t)
    amp = np.asarray(motion.amplitude, float)
    per = np.broadcast_to(np.asarray(motion.period, float), (6,))
    # RegularWaves is A sin(w t + phase): its cosine phase (the analysis' convention) is 90 deg
    # less
    ph = np.broadcast_to(np.asarray(motion.phase, float), (6,)) - 90.0
    rel, dph, z_a, z_p, rel_fft, dph_fft, t_fit, z_ai = [], [], [], [], [], [], [], []
    for _ in range(trials):
        series = motion_series(table(t, true + noise(rng, len(t), correlated), gaps(rng, len(t))))
        r, p, za, zp, rf, pf, zai = [], [], [], [], [], [], []
        for i, d in enumerate(DOFS):
            t0 = time.perf_counter()
            h = harmonic_fit(series.time, series[d], 1 / per[i], sigma=series.sigma(d))
            t_fit.append(time.perf_counter() - t0)
            r.append(h.amplitude / amp[i] - 1)
            p.append(wrap(h.phase_deg - ph[i]))
            za.append((h.amplitude - amp[i]) / h.amplitude_std)
            zp.append(wrap(h.phase_deg - ph[i]) / h.phase_std_deg)
            hc = harmonic_fit(series.time, series[d], 1 / per[i], sigma=series.sigma(d),
                              correlated=True)
            zai.append((hc.amplitude - amp[i]) / hc.amplitude_std)
            a_f, p_f = fft_peer(series.time, series[d], 1 / per[i])
            # a cosine's FFT phase at t = 0 is its cosine phase
            rf.append(a_f / amp[i] - 1)
            pf.append(wrap(p_f - ph[i]))
        rel.append(r), dph.append(p), z_a.append(za), z_p.append(zp), z_ai.append(zai)
        rel_fft.append(rf), dph_fft.append(pf)
    rel, dph, z_a, z_p = map(np.asarray, (rel, dph, z_a, z_p))
    rel_fft, dph_fft = np.asarray(rel_fft), np.asarray(dph_fft)
    return {
        "seconds": seconds, "trials": trials, "correlated_noise": correlated,
        "amp_rel_err_max": np.abs(rel).max(0).tolist(),
        "amp_rel_err_p99": np.percentile(np.abs(rel), 99, axis=0).tolist(),
        "phase_err_max_deg": np.abs(dph).max(0).tolist(),
        "phase_err_p99_deg": np.percentile(np.abs(dph), 99, axis=0).tolist(),
        "z_amp_sd": z_a.std(0).tolist(), "z_phase_sd": z_p.std(0).tolist(),
        "z_amp_sd_correlated_option": np.asarray(z_ai).std(0).tolist(),
        "fft_amp_rel_err_max": np.abs(rel_fft).max(0).tolist(),
        "fft_phase_err_max_deg": np.abs(dph_fft).max(0).tolist(),
        "ms_per_fit": 1000 * float(np.median(t_fit)),
    }


def expected_rmse_axis():
    """Closed form: sqrt(sigma_ts^2 + 2/3 (sigma_t^2 + sigma_r^2 (|L|^2 - L_axis^2))), the 2/3
    being the mean of (1-u)^2 + u^2 over the interpolation weight u ~ U(0, 1)."""
    L2 = PRISM ** 2
    s_r = np.radians(SIG[3])
    video = SIG[0] ** 2 + s_r ** 2 * (L2.sum() - L2)
    return np.sqrt(TS_NOISE ** 2 + 2 / 3 * video)


def sensor_experiment(rng, motion, seconds, trials):
    t = np.arange(int(round(seconds * FPS))) / FPS
    true = truth_deg(motion, t)
    errs, coarse_errs, int_errs, rmse, exp_code, amb, t_cmp = [], [], [], [], [], [], []
    for k in range(trials):
        series = motion_series(table(t, true + noise(rng, len(t), False), gaps(rng, len(t))))
        offset = rng.uniform(-100, 100)
        st = TotalStation(prism=tuple(PRISM), rate=10.0, jitter=0.005, noise=TS_NOISE,
                          clock_offset=offset, frame=random_station_frame(rng), dropout=0.02)
        rec = simulate_total_station(motion.sixdof, -2.0, seconds + 2.0, st, angles="rad",
                                     seed=rng)
        t0 = time.perf_counter()
        c = compare_with_sensor(series, SensorRecord(rec.time, rec.xyz), prism=PRISM,
                                sensor_sigma=TS_NOISE)
        t_cmp.append(time.perf_counter() - t0)
        errs.append(c.clock_offset - offset)
        coarse_errs.append(c.clock.coarse_offset - offset)
        m = np.isfinite(c.clock.scores)
        int_errs.append(c.clock.trial_offsets[m][np.argmax(c.clock.scores[m])] - offset)
        rmse.append([c.axes[a].rmse for a in "XYZ"])
        exp_code.append([c.axes[a].expected_rmse for a in "XYZ"])
        amb.append(c.clock.ambiguous)
    errs, coarse_errs, int_errs = map(np.abs, map(np.asarray, (errs, coarse_errs, int_errs)))
    rmse = np.asarray(rmse)
    return {
        "seconds": seconds, "trials": trials,
        "offset_err_max_ms": 1000 * float(errs.max()),
        "offset_err_rms_ms": 1000 * float(np.sqrt(np.mean(errs ** 2))),
        "coarse_offset_err_max_ms": 1000 * float(coarse_errs.max()),
        "integer_lag_offset_err_max_ms": 1000 * float(int_errs.max()),
        "ambiguous_count": int(np.sum(amb)),
        "rmse_mean_mm": (1000 * rmse.mean(0)).tolist(),
        "rmse_sd_mm": (1000 * rmse.std(0)).tolist(),
        "expected_rmse_closed_form_mm": (1000 * expected_rmse_axis()).tolist(),
        "expected_rmse_reported_mm": (1000 * np.mean(exp_code, 0)).tolist(),
        "ms_per_comparison": 1000 * float(np.median(t_cmp)),
    }


def fmt(v, scale=1.0, digits=3):
    return " / ".join(f"{x * scale:.{digits}g}" for x in v)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=300, help="Monte Carlo trials (harmonics)")
    ap.add_argument("--sensor-trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--json", help="write the numbers here")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    demo = RegularWaves()
    basin = RegularWaves(amplitude=(0.02, 0.01, 0.03, 2.0, 1.5, 1.0), period=(2.5,) * 6,
                         phase=(10.0, -40.0, 80.0, 120.0, -150.0, 30.0))
    t0 = time.perf_counter()
    res = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
           "machine": machine(), "seed": args.seed}
    res["A_demo_5s"] = harmonic_experiment(rng, demo, 5.0, args.trials)
    res["B_basin_60s_white"] = harmonic_experiment(rng, basin, 60.0, args.trials // 3)
    res["B_basin_60s_correlated"] = harmonic_experiment(rng, basin, 60.0, args.trials // 3, True)
    res["C_sensor_demo_5s"] = sensor_experiment(rng, demo, 5.0, args.sensor_trials)
    res["C_sensor_60s"] = sensor_experiment(rng, demo, 60.0, max(args.sensor_trials // 4, 5))
    res["wall_s"] = time.perf_counter() - t0

    print(f"# bench_analysis  {res['date']}\n# {res['machine']}\n")
    print("DOF order: " + " / ".join(DOFS))
    for key in ("A_demo_5s", "B_basin_60s_white", "B_basin_60s_correlated"):
        r = res[key]
        print(f"\n[{key}] {r['trials']} trials, {r['seconds']:g} s at {FPS:g} fps, "
              f"{r['ms_per_fit']:.2f} ms per fit")
        print(f"  harmonic fit: max |amp err| [%]   {fmt(r['amp_rel_err_max'], 100)}  (target 1)")
        print(f"                max |phase err| [deg] {fmt(r['phase_err_max_deg'])}  (target 1)")
        print(f"  sd of (err / propagated sd), amp   {fmt(r['z_amp_sd'])}  (1 = honest sigmas)")
        print(f"                             phase {fmt(r['z_phase_sd'])}")
        print(f"  the same, amp, with correlated=True {fmt(r['z_amp_sd_correlated_option'])}")
        print(f"  peer FFT bin: max |amp err| [%]   {fmt(r['fft_amp_rel_err_max'], 100)}")
        print(f"                max |phase err| [deg] {fmt(r['fft_phase_err_max_deg'])}")
        ratio = np.max(r["fft_amp_rel_err_max"]) / np.max(r["amp_rel_err_max"])
        print(f"  ratio worst amp error FFT / least squares: {ratio:.3g}")
    for key in ("C_sensor_demo_5s", "C_sensor_60s"):
        r = res[key]
        print(f"\n[{key}] {r['trials']} trials, {r['seconds']:g} s video, total station 10 Hz, "
              f"{r['ms_per_comparison']:.0f} ms per comparison")
        print(f"  clock offset: max |err| {r['offset_err_max_ms']:.3g} ms, RMS "
              f"{r['offset_err_rms_ms']:.3g} ms (target {1000 / FPS:.1f} ms); ambiguous flagged "
              f"{r['ambiguous_count']}")
        print(f"  peer: integer-lag peak max |err| {r['integer_lag_offset_err_max_ms']:.3g} ms, "
              f"parabola {r['coarse_offset_err_max_ms']:.3g} ms; ratio integer / refined "
              f"{r['integer_lag_offset_err_max_ms'] / r['offset_err_max_ms']:.3g}")
        print(f"  RMSE X/Y/Z measured {fmt(r['rmse_mean_mm'])} mm (sd over trials "
              f"{fmt(r['rmse_sd_mm'], digits=2)})")
        print(f"       expected (closed form) {fmt(r['expected_rmse_closed_form_mm'])} mm, "
              f"as reported {fmt(r['expected_rmse_reported_mm'])} mm")
    print(f"\nwall time {res['wall_s']:.1f} s")
    if args.json:
        from jaxresect.io.fs import atomic_write_text

        atomic_write_text(args.json, json.dumps(res, indent=1) + "\n")


if __name__ == "__main__":
    main()
