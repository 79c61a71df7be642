"""The run report: figures (PNG) and a self-contained HTML page from a run directory.

A run directory (written by ``jaxresect run``) holds ``motion.csv`` (the motion table; with
smoothing also the per-frame ``raw_*`` columns), and optionally ``residuals.csv``
(``frame,id,res_x,res_y,outlier``, pixels, observed minus model), ``summary.json``,
``observations.csv`` and ``overlay.png`` (tracking contact sheet).  :func:`build_report` writes
into the output directory (default: the run directory)

* ``report.html`` -- the page, linking the figures by relative paths;
* ``figures/*.png`` -- every figure;
* ``analysis.json`` -- every number on the page (statistics, spectral peaks, harmonic fits and
  RAOs, free decay, sensor comparison), NaN as ``null``;
* ``motion.npz`` / ``motion.mat`` when asked (``export``).

Everything is written atomically, the page last.
"""

from __future__ import annotations

import contextlib
import html
import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from . import io as _io
from ._rows import direction
from .analysis import (
    DOF_UNITS,
    DOFS,
    MotionSeries,
    compare_with_sensor,
    dominant_periods,
    export_motion,
    free_decay,
    harmonic_fit,
    has_raw,
    motion_series,
    motion_statistics,
    read_sensor,
    read_transform,
    read_wave_record,
    regular_wave_rao,
    spectral_rao,
    wave_record_rao,
    welch_spectrum,
)
from .io.fs import OutputError, atomic_write_text
from .io.json import write_json
from .motion import display_scale

__all__ = ["build_report", "load_run", "RunData", "Residuals", "read_residuals"]

Residuals = _io.Residuals
read_residuals = _io.read_residuals
"""``residuals.csv``'s type and reader live in :mod:`jaxresect.io`; these names stay."""


@dataclass(frozen=True)
class RunData:
    """The contents of a run directory (see the module docstring)."""

    run_dir: Path
    table: dict
    series: MotionSeries
    raw: MotionSeries | None
    summary: dict
    residuals: _io.Residuals | None
    overlay: Path | None


def load_run(run_dir: str | os.PathLike, *, fps: float | None = None) -> RunData:
    """Read a run directory; ``motion.csv`` is required, the rest optional."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ValueError(f"{run_dir}: run directory not found")
    motion = run_dir / "motion.csv"
    if not motion.exists():
        raise ValueError(f"{run_dir}: no motion.csv (is this a run directory of 'jaxresect run'?)")
    summary = {}
    sj = run_dir / "summary.json"
    if sj.exists():
        try:
            summary = json.loads(sj.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"{sj}: not valid JSON ({exc})") from None
        if not isinstance(summary, dict):
            raise ValueError(f"{sj}: expected a JSON object")
    if fps is None and isinstance(summary.get("fps"), (int, float)):
        fps = float(summary["fps"])
    table = _io.read_table(motion)
    if len(table["frame"]) == 0:
        raise ValueError(f"{motion}: no rows (only a header); nothing to report")
    series = motion_series(table, fps=fps)
    raw = motion_series(table, raw=True, fps=fps) if has_raw(table) else None
    rp = run_dir / "residuals.csv"
    residuals = _io.read_residuals(rp) if rp.exists() else None
    ov = run_dir / "overlay.png"
    return RunData(run_dir=run_dir, table=table, series=series, raw=raw, summary=summary,
                   residuals=residuals, overlay=ov if ov.exists() else None)


def _origin(summary: dict) -> np.ndarray:
    o = summary.get("origin")
    if isinstance(o, dict):
        o = [o.get(k, o.get(k.lower())) for k in ("X", "Y", "Z")]
    try:
        a = np.asarray(o, float).reshape(3)
        if np.all(np.isfinite(a)):
            return a
    except (TypeError, ValueError):
        pass
    return np.zeros(3)


# ----------------------------------------------------------------------------- formatting

def _f(v, digits: int = 4) -> str:
    if v is None:
        return "—"
    try:
        v = float(v)
    except (TypeError, ValueError):
        return html.escape(str(v))
    if not math.isfinite(v):
        return "—"
    return f"{v:.{digits}g}"


def _table(header: list[str] | None, rows: list[list[str]], cls: str = "") -> str:
    head = ("<thead><tr>" + "".join(f"<th>{h}</th>" for h in header) + "</tr></thead>"
            if header else "")
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f'<table class="{cls}">{head}<tbody>{body}</tbody></table>'


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:0;
color:#1b1f24;background:#fafbfc;line-height:1.45}
main{max-width:1180px;margin:0 auto;padding:1.2rem 1.5rem 3rem}
h1{font-size:1.6rem;margin:.4rem 0}h2{font-size:1.25rem;border-bottom:2px solid #1f4e79;
padding-bottom:.2rem;margin-top:2.2rem}h3{font-size:1.05rem;margin-top:1.4rem}
nav a{margin-right:.9rem;color:#1f4e79;text-decoration:none}nav{margin:.5rem 0 1rem}
table{border-collapse:collapse;margin:.6rem 0;font-size:.88rem;background:#fff}
th,td{border:1px solid #d0d7de;padding:.25rem .55rem;text-align:right}
th{background:#eef2f6}td:first-child,th:first-child{text-align:left}
img{max-width:100%;border:1px solid #d0d7de;background:#fff;margin:.4rem 0}
.note{color:#57606a;font-size:.88rem}.warn{color:#9a3412;font-weight:600}
.facts td{text-align:left}code,pre{font-size:.82rem}pre{background:#f3f4f6;padding:.6rem;
overflow:auto}
"""


class _Page:
    def __init__(self, out: Path):
        self.out = out
        self.fig_dir = out / "figures"
        self.sections: list[tuple[str, str, str]] = []
        self.figures: list[str] = []

    def figure(self, fig, name: str, caption: str) -> str:
        from .plots import save_png

        self.fig_dir.mkdir(exist_ok=True)
        save_png(fig, self.fig_dir / f"{name}.png")
        self.figures.append(f"figures/{name}.png")
        return (f'<figure><a href="figures/{name}.png"><img src="figures/{name}.png" '
                f'alt="{html.escape(caption)}"></a><figcaption class="note">'
                f"{html.escape(caption)}</figcaption></figure>")

    def section(self, key: str, title: str, body: str):
        self.sections.append((key, title, body))

    def render(self, title: str, subtitle: str) -> str:
        nav = "".join(f'<a href="#{k}">{html.escape(t)}</a>' for k, t, _ in self.sections)
        secs = "".join(f'<section id="{k}"><h2>{html.escape(t)}</h2>{b}</section>'
                       for k, t, b in self.sections)
        return (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><meta name="viewport"'
                f' content="width=device-width, initial-scale=1"><title>{html.escape(title)}'
                f"</title><style>{_CSS}</style></head><body><main><h1>{html.escape(title)}</h1>"
                f'<p class="note">{subtitle}</p><nav>{nav}</nav>{secs}</main></body></html>\n')


# ----------------------------------------------------------------------------- sections

def _summary_section(page: _Page, run: RunData, results: dict, window=None, shown=None):
    s, summ = run.series, run.summary
    facts = [
        ("run directory", html.escape(str(shown or run.run_dir))),
        ("frames", f"{len(s)} ({_f(s.time[0])} s to {_f(s.time[-1])} s)"),
        ("frame rate", f"{_f(1 / s.dt)} fps" if s.dt > 0 else "—"),
        ("valid poses", f"{int(s.valid.sum())} of {len(s)} ({100 * s.valid_fraction:.2f} %)"),
        ("motion columns", "smoothed, with per-frame raw columns" if run.raw is not None
         else "per frame"),
    ]
    if window is not None:
        lo, hi = window
        facts.append(("analysis window", f"{_f(lo) if lo is not None else 'start'} s to "
                                         f"{_f(hi) if hi is not None else 'end'} s (statistics, "
                                         "spectra, harmonics, RAO; the sensor comparison uses "
                                         "the whole record)"))
        results["window"] = list(window)
    if "rms_px" in run.table:
        r = run.table["rms_px"]
        if np.isfinite(r).any():
            facts.append(("reprojection RMS per frame", f"median {_f(np.nanmedian(r))} px, max "
                                                        f"{_f(np.nanmax(r))} px"))
    ecc = summ.get("eccentricity")
    if isinstance(ecc, dict) and isinstance(ecc.get("rms_px"), (int, float)):
        facts.append(("eccentricity of circular targets",
                      f"{_count(ecc.get('targets'))} target(s) corrected: the imaged centroid "
                      f"{_f(ecc['rms_px'], 3)} px RMS (at most {_f(ecc.get('max_px'), 3)} px) "
                      f"from the image of the centre"))
    for key in ("reference", "reference_frame", "origin", "prior", "smooth", "timings", "rms"):
        if key in summ:
            v = summ[key]
            txt = json.dumps(v) if not isinstance(v, str) else v
            facts.append((key.replace("_", " "), f"<code>{html.escape(txt[:300])}</code>"))
    body = _table(None, [[k, v] for k, v in facts], "facts")
    if summ:
        body += ("<details><summary>summary.json</summary><pre>"
                 f"{html.escape(json.dumps(summ, indent=2))}</pre></details>")
    results["run"] = {"frames": len(s), "valid_fraction": s.valid_fraction, "dt": s.dt}
    page.section("summary", "Run", body)


def _motion_section(page: _Page, run: RunData, results: dict, window=None):
    from .plots import plot_sigmas, plot_timeseries

    body = page.figure(plot_timeseries(run.series, run.raw, window=window), "timeseries",
                       "6DOF against time: translations in mm, rotations in degrees; the band is "
                       "±2σ from the table's sigma columns; red ticks mark invalid frames."
                       + (" Grey: the per-frame (unsmoothed) solution." if run.raw else ""))
    if np.isfinite(run.series.sigmas).any():
        body += page.figure(plot_sigmas(run.series, run.raw), "sigmas",
                            "Per-frame standard deviations of the 6DOF.")
    page.section("motion", "6DOF time series", body)


def _stats_rows(stats) -> list[list[str]]:
    rows = []
    for d in DOFS:
        st = stats[d]
        k, u = display_scale(d)
        rows.append([d, u, f"{st.n_valid}/{st.n_total}", _f(st.mean * k), _f(st.std * k),
                     _f(st.min * k), _f(st.max * k), _f(st.significant_double_amplitude * k),
                     _f(st.h13 * k), _f(st.significant_amplitude * k),
                     _f(st.zero_crossing_period)])
    return rows


_STATS_HEADER = ["DOF", "unit", "valid", "mean", "std", "min", "max", "4σ", "H1/3", "A1/3",
                 "Tz [s]"]


def _statistics_section(page: _Page, run: RunData, results: dict):
    stats = motion_statistics(run.series)
    results["statistics"] = {d: v.as_dict() for d, v in stats.items()}
    body = _table(_STATS_HEADER, _stats_rows(stats))
    if run.raw is not None:
        rs = motion_statistics(run.raw)
        results["statistics_raw"] = {d: v.as_dict() for d, v in rs.items()}
        body += ("<details><summary>the same for the per-frame (raw) solution</summary>"
                 + _table(_STATS_HEADER, _stats_rows(rs)) + "</details>")
    body += ('<p class="note">4σ: spectral significant double amplitude (4 × standard deviation);'
             " H1/3: mean of the highest third of the zero-up-crossing double amplitudes; "
             "A1/3 = H1/3 / 2 (significant single amplitude); Tz: mean zero-up-crossing period. "
             "Gaps (invalid frames) are left out; a cycle containing a gap is not counted.</p>")
    page.section("statistics", "Statistics", body)


def _spectra_section(page: _Page, run: RunData, results: dict):
    from .plots import plot_spectra

    spectra, peaks, raw_spectra, notes = {}, {}, {}, []
    for d in DOFS:
        try:
            spectra[d] = welch_spectrum(run.series.time, run.series[d], name=d,
                                        unit=DOF_UNITS[d])
            peaks[d] = dominant_periods(spectra[d], 3)
            if run.raw is not None:
                raw_spectra[d] = welch_spectrum(run.raw.time, run.raw[d],
                                                nperseg=spectra[d].nperseg, name=d)
        except ValueError as exc:
            notes.append(f"{d}: {exc}")
    if not spectra:
        page.section("spectra", "Spectra", f'<p class="note">No spectra: '
                     f'{html.escape("; ".join(notes))}</p>')
        return
    results["spectra"] = {d: {"nperseg": sp.nperseg, "n_segments": sp.n_segments,
                              "resolution_hz": sp.resolution, "m0": sp.moment(0),
                              "peaks": [p.__dict__ for p in peaks[d]]}
                          for d, sp in spectra.items()}
    body = page.figure(plot_spectra(spectra, raw_spectra or None, peaks), "spectra",
                       "Welch power spectral densities (Hann, 50 % overlap; short gaps "
                       "interpolated, long gaps split the record).")
    rows = []
    for d in DOFS:
        if d not in spectra:
            continue
        ps = peaks[d]
        cells = [f"{_f(p.period)} s ({100 * p.fraction:.0f} %)" for p in ps] + [""] * (3 - len(ps))
        rows.append([d, *cells, _f(spectra[d].resolution)])
    body += _table(["DOF", "1st peak period", "2nd", "3rd", "resolution [Hz]"], rows)
    body += ('<p class="note">In brackets: the share of the variance within ±2 frequency bins '
             "of the peak.</p>")
    if notes:
        body += f'<p class="note">{html.escape("; ".join(notes))}</p>'
    page.section("spectra", "Spectra and dominant periods", body)


def _harmonic_section(page: _Page, run: RunData, results: dict, *, waves, period,
                      wave_amplitude, wave_phase_deg, t_ref, n_harmonics):
    from .plots import plot_harmonics

    body, rao, fits = "", None, None
    correlated = run.raw is not None  # a smoothed series: errors correlated between frames
    wave = waves
    if wave is not None:
        rao = wave_record_rao(run.series, wave, period=period, t_ref=t_ref,
                              n_harmonics=n_harmonics, correlated=correlated)
        w = next(iter(rao.values())).wave
        body += (f"<p>Wave record <code>{html.escape(str(wave.path))}</code>: harmonic fit at "
                 f"{_f(w.frequency)} Hz (T = {_f(w.period)} s{'' if period else ', fitted'}), "
                 f"amplitude {_f(w.amplitude * 1000)} ± {_f(w.amplitude_std * 1000, 2)} mm, phase "
                 f"{_f(w.phase_deg)} ± {_f(w.phase_std_deg, 2)}° (at t = {_f(t_ref)} s).</p>")
    elif wave_amplitude is not None:
        rao = regular_wave_rao(run.series, amplitude=wave_amplitude, period=period,
                               wave_phase_deg=wave_phase_deg, t_ref=t_ref,
                               n_harmonics=n_harmonics, correlated=correlated)
        body += (f"<p>Regular wave: amplitude {_f(wave_amplitude * 1000)} mm, period "
                 f"{_f(period)} s, phase {_f(wave_phase_deg)}° at t = {_f(t_ref)} s (given, "
                 "taken as exact).</p>")
    if rao is not None:
        fits = {d: r.response for d, r in rao.items()}
        frequency = next(iter(fits.values())).frequency
    else:
        frequency = 1.0 / period
        fits = _fits(run.series, frequency, t_ref, n_harmonics, correlated)
        body += (f"<p>Harmonic fit at the given period T = {_f(period)} s (phase of "
                 f"<code>A cos(2π (t − {_f(t_ref)})/T + φ)</code>).</p>")
    raw_fits = (_fits(run.raw, frequency, t_ref, n_harmonics, False) if run.raw is not None
                else None)
    rows = []
    for d in DOFS:
        h = fits[d]
        k, u = display_scale(d)
        row = [d, f"{_f(h.amplitude * k)} ± {_f(h.amplitude_std * k, 2)} {u}",
               f"{_f(h.phase_deg)} ± {_f(h.phase_std_deg, 2)}", _f(h.offset * k),
               _f(h.residual_rms * k), _f(h.chi2_reduced, 3)]
        if raw_fits is not None:
            hr = raw_fits[d]
            row.append(f"{_f(hr.amplitude * k)} ± {_f(hr.amplitude_std * k, 2)}, "
                       f"{_f(hr.phase_deg)}°")
        if rao is not None:
            r = rao[d]
            row += [f"{_f(r.magnitude)} ± {_f(r.magnitude_std, 2)} {r.unit}",
                    f"{_f(r.phase_deg)} ± {_f(r.phase_std_deg, 2)}"]
        rows.append(row)
    hdr = ["DOF", "amplitude", "phase [deg]", "mean", "residual RMS", "χ²/dof"]
    if raw_fits is not None:
        hdr.append("per-frame (raw) amplitude, phase")
    if rao is not None:
        hdr += ["|RAO|", "RAO phase [deg]"]
    body += _table(hdr, rows)
    body += ('<p class="note">± one standard deviation, propagated from the table\'s sigma '
             "columns (χ²/dof ≈ 1 when those sigmas explain the scatter about the fit; larger "
             "values mean unmodelled motion or optimistic sigmas)"
             + ("; for the smoothed series inflated by the residuals' integrated "
                "autocorrelation, as smoothing correlates the errors between frames (factor "
                + ", ".join(f"{d} {fits[d].variance_inflation:.2g}" for d in DOFS)
                + "). The per-frame column fits the unsmoothed solution: a difference beyond "
                  "the uncertainties is the smoother's bias" if correlated else "")
             + ". RAO phase: motion phase minus wave phase (positive: the motion leads the "
               "wave).</p>")
    body += page.figure(plot_harmonics(fits, rao), "harmonics",
                        "First-harmonic amplitude" + (" and RAO" if rao else "")
                        + " per degree of freedom, ± 1 sd.")
    results["harmonics"] = {d: h.as_dict() for d, h in fits.items()}
    if raw_fits is not None:
        results["harmonics_raw"] = {d: h.as_dict() for d, h in raw_fits.items()}
    if rao is not None:
        results["rao"] = {d: {k: v for k, v in r.as_dict().items() if k not in ("response",
                                                                                 "wave")}
                          for d, r in rao.items()}
    if wave is not None:
        body += _spectral_rao_html(page, run, wave, results)
    page.section("harmonics", "Harmonic analysis and RAO" if rao else "Harmonic analysis", body)


def _fits(series: MotionSeries, frequency, t_ref, n_harmonics, correlated) -> dict:
    out = {}
    for d in DOFS:
        s = series.sigma(d)
        sig = s if series.valid.any() and np.isfinite(s[series.valid]).all() else None
        out[d] = harmonic_fit(series.time, series[d], frequency, sigma=sig, t_ref=t_ref,
                              n_harmonics=n_harmonics, correlated=correlated)
    return out


def _spectral_rao_html(page: _Page, run: RunData, wave, results: dict) -> str:
    from .plots import plot_spectral_rao

    try:
        t, eta = wave.time, wave.elevation
        m = (t >= run.series.time[0]) & (t <= run.series.time[-1])
        peak = dominant_periods(welch_spectrum(t[m], eta[m], name="wave record"), 1)
        if peak and peak[0].fraction > 0.7:
            return (f'<p class="note">The wave record is regular ({100 * peak[0].fraction:.0f} % '
                    "of its variance at its peak): the harmonic RAO above is the estimate; no "
                    "spectral RAO.</p>")
        srao = spectral_rao(run.series, wave)
    except ValueError as exc:
        return f'<p class="note">No spectral RAO: {html.escape(str(exc))}</p>'
    r0 = next(iter(srao.values()))
    results["spectral_rao"] = {d: {"frequency": r.frequency, "magnitude": r.magnitude,
                                   "phase_deg": r.phase_deg, "coherence": r.coherence,
                                   "magnitude_std": r.magnitude_std}
                               for d, r in srao.items()}
    return "<h3>Spectral RAO</h3>" + page.figure(
        plot_spectral_rao(srao), "spectral_rao",
        f"H1 transfer function wave elevation → motion ({r0.n_segments} Welch segments) with "
        "±1 sd (Bendat & Piersol) and the coherence, over the band where the wave has energy.")


def _decay_section(page: _Page, run: RunData, results: dict, dofs, t_start):
    from .plots import plot_decay

    body, rows, res = "", [], {}
    for d in dofs:
        try:
            r = free_decay(run.series.time, run.series[d], t_start=t_start)
        except ValueError as exc:
            body += f'<p class="warn">{d}: {html.escape(str(exc))}</p>'
            continue
        res[d] = r.as_dict()
        rows.append([d, _f(r.t_start), _f(r.natural_period), _f(r.damping_ratio, 3),
                     f"{_f(r.fit_natural_period)} ± {_f(r.fit_natural_period_std, 2)}",
                     f"{_f(r.fit_damping_ratio, 3)} ± {_f(r.fit_damping_ratio_std, 2)}",
                     str(len(r.extrema_time))])
        body += page.figure(plot_decay(run.series.time, run.series[d], r, d), f"decay_{d}",
                            f"Free decay of {d}.")
    if rows:
        body = _table(["DOF", "start [s]", "Tn (log dec) [s]", "ζ (log dec)", "Tn (fit) [s]",
                       "ζ (fit)", "extrema"], rows) + body
    results["free_decay"] = res
    page.section("decay", "Free decay", body)


def _residuals_section(page: _Page, run: RunData, results: dict):
    from .plots import plot_residuals

    r = run.residuals
    if r is None or len(r.frame) == 0:
        page.section("residuals", "Reprojection residuals",
                     '<p class="note">No residuals.csv in the run directory.</p>')
        return
    ids, rms, norms, nout = r.per_target()
    good = ~r.outlier
    tot = float(np.sqrt(np.mean(np.sum(r.res[good] ** 2, 1)))) if good.any() else float("nan")
    body = (f"<p>{len(r.frame)} observations of {len(ids)} targets, {int(r.outlier.sum())} "
            f"flagged as outliers; RMS of the residual norm (outliers excluded) {_f(tot)} px.</p>")
    body += page.figure(plot_residuals(ids, rms, norms, r.res, r.outlier), "residuals",
                        "Reprojection residuals (observed − model, pixels) per target.")
    rows = [[html.escape(t), _f(rms[i, 0], 3), _f(rms[i, 1], 3),
             _f(np.sqrt(np.mean(norms[i] ** 2)) if len(norms[i]) else np.nan, 3),
             _f(np.max(norms[i]) if len(norms[i]) else np.nan, 3), str(len(norms[i])),
             str(nout[i])] for i, t in enumerate(ids)]
    body += ("<details><summary>per-target table</summary>"
             + _table(["target", "RMS x [px]", "RMS y [px]", "RMS [px]", "max [px]", "n",
                       "outliers"], rows) + "</details>")
    results["residuals"] = {"rms_px": tot, "n": int(len(r.frame)),
                            "n_outliers": int(r.outlier.sum()),
                            "per_target": {t: {"rms_x": rms[i, 0], "rms_y": rms[i, 1],
                                               "n": len(norms[i]), "outliers": int(nout[i])}
                                           for i, t in enumerate(ids)}}
    page.section("residuals", "Reprojection residuals", body)


def _budget_section(page: _Page, run: RunData, results: dict):
    """The 6DOF uncertainty budget from summary.json (written when the camera file has an
    intrinsics covariance or the targets have sX,sY,sZ)."""
    from .plots import plot_budget

    b = run.summary.get("uncertainty_budget")
    if not isinstance(b, dict) or not isinstance(b.get("per_dof"), dict):
        return
    per = b["per_dof"]
    rows = []
    for d in DOFS:
        scale, unit = display_scale(d)
        v = per.get(d, {})
        rows.append([f"{d} [{unit}]"] + [_f(scale * v[k], 3) if isinstance(v.get(k), (int, float))
                                         else "—" for k in ("pixels", "intrinsics", "targets",
                                                            "systematic", "total")])
    src = ", ".join(html.escape(str(x)) for x in b.get("sources", []))
    body = (f"<p>Standard deviations of the 6DOF relative to the reference frame (frame "
            f"{_f(b.get('reference_frame'))}), RMS over the valid frames, by source: the "
            "frame's own pixel noise (random), and the errors common to every frame of the "
            "video (systematic): the camera's intrinsics and the surveyed targets. Inputs: "
            f"{src}.</p>")
    body += _table(["DOF", "pixels", "intrinsics", "targets", "systematic", "total"], rows)
    body += page.figure(plot_budget(per), "budget", "Uncertainty budget per DOF and source.")
    body += ('<p class="note">Per frame: the motion table\'s sigma_sys_*, sigma_intr_*, '
             "sigma_targ_* and sigma_total_* columns.</p>")
    results["uncertainty_budget"] = b
    page.section("budget", "Uncertainty budget", body)


def _count(v) -> str:
    """A whole number as written (``_f`` would put 12345 in exponent form)."""
    return str(int(v)) if isinstance(v, (int, float)) and math.isfinite(v) else _f(v)


def _frame_times_section(page: _Page, run: RunData, results: dict):
    """The recording's clock from summary.json's ``frame_times`` (the container's time stamps)
    and ``sync_led``, and the rolling shutter (``rolling_shutter``): shown when frames were
    dropped or duplicated, the rate varies, the file is truncated, a sync LED was looked for,
    or the poses were solved with a rolling shutter."""
    t = run.summary.get("frame_times")
    if not isinstance(t, dict):
        return
    results["frame_times"] = t
    led = run.summary.get("sync_led")
    led = led if isinstance(led, dict) else None
    shutter = _shutter_paragraph(run.summary.get("rolling_shutter"),
                                 bool(run.summary.get("smoothing")))
    irregular = bool(t.get("n_dropped") or t.get("n_duplicated") or t.get("variable_frame_rate")
                     or t.get("truncated"))
    if not irregular and led is None and not shutter:
        return
    if not irregular:
        page.section("frame_times", "The recording's clock",
                     shutter + (_led_table(led) if led is not None else ""))
        return
    iv = t.get("interval_ms") or [None, None, None]
    rows = [["time source", html.escape(str(t.get("source")))],
            ["frames", _count(t.get("n_frames"))],
            ["nominal / median rate (frames/s)",
             f"{_f(t.get('nominal_fps'), 3)} / {_f(t.get('median_fps'), 3)}"],
            ["frame interval min / median / max (ms)",
             " / ".join(_f(v, 2) for v in iv)],
            ["jitter (ms)", _f(t.get("jitter_ms"), 3)],
            ["dropped frames", _count(t.get("n_dropped"))],
            ["duplicated time stamps", _count(t.get("n_duplicated"))],
            ["variable frame rate", "yes" if t.get("variable_frame_rate") else "no"],
            ["truncated", "yes" if t.get("truncated") else "no"]]
    gaps = t.get("dropped") or []
    body = ("<p>The video's own time stamps disagree with a constant frame rate. The motion "
            "table's time column carries each frame's time stamp, and the smoother's prior "
            "steps through each true interval (a dropped frame is a missing sample).</p>")
    body += _table(None, rows)
    if gaps:
        body += ("<p>Gaps: " + ", ".join(
            f"{_count(g.get('missing'))} missing before frame {_count(g.get('before_frame'))}"
            for g in gaps[:20]) + (" …" if len(gaps) > 20 else "") + "</p>")
    if led is not None:
        body += _led_table(led)
    page.section("frame_times", "The recording's clock", shutter + body)


def _shutter_paragraph(rs, smoothed: bool) -> str:
    """summary.json's ``rolling_shutter`` as a paragraph ('' without one)."""
    if not isinstance(rs, dict) or not isinstance(rs.get("readout_s"), (int, float)):
        return ""
    ro = _f(1e3 * rs["readout_s"], 2)
    sig = rs.get("sigma_s")
    est = rs.get("estimate_s")
    if rs.get("estimated") and not rs["readout_s"]:
        told = (f", {_f(1e3 * est, 2)} ± {_f(1e3 * sig, 2)} ms, is not told apart from 0"
                if isinstance(est, (int, float)) and isinstance(sig, (int, float)) else
                " could not be estimated (no motion across the rows)")
        return (f"<p>Rolling shutter: the readout time estimated from the record{told}; a "
                f"global shutter was assumed.</p>")
    how = (f"estimated from the record: {ro} ± {_f(1e3 * sig, 2)} ms"
           if rs.get("estimated") and isinstance(sig, (int, float)) else f"{ro} ms, as given")
    moved = (f"the smoother saw the pixels moved to their frame's time, by up to "
             f"{_f(rs.get('max_shift_px'), 2)} px" if smoothed else
             f"the pixels moved to their frame's time by up to "
             f"{_f(rs.get('max_shift_px'), 2)} px")
    return (f"<p>Rolling shutter: the rows are read {direction(rs['readout_s'])} in {how}. "
            f"Each observation was solved at its own row's time "
            f"({html.escape(str(rs.get('model', '')))}); {moved}.</p>")


def _led_table(led: dict) -> str:
    """The sync LED's switches (summary.json's ``sync_led``) as a paragraph and a table."""
    pos = led.get("led") or {}
    where = f"({_f(pos.get('x'))}, {_f(pos.get('y'))}) px, radius {_f(pos.get('r'))} px"
    switches = led.get("switches") or []
    if not switches:
        return f"<p>Sync LED at {html.escape(where)}: no switch found.</p>"
    rows = [[html.escape(str(s.get("direction"))), _f(s.get("time"), 4),
             _f(1e3 * s["sigma"] if isinstance(s.get("sigma"), (int, float)) else None, 2),
             _count(s.get("frame"))] for s in switches]
    return (f"<p>Sync LED at {html.escape(where)}: {len(switches)} switch(es), each timed to a "
            f"fraction of a frame from its intensity ramp (readout "
            f"{_f(1e3 * (led.get('readout_s') or 0.0), 2)} ms). Use them to align the video's "
            f"clock with the total station or the wave gauges.</p>"
            + _table(["switch", "time (s)", "sigma (ms)", "frame"], rows))


def _overlay_section(page: _Page, run: RunData, out: Path):
    rel = os.path.relpath(run.overlay, out).replace(os.sep, "/")
    page.section("overlay", "Tracking overlay",
                 f'<a href="{html.escape(rel)}"><img src="{html.escape(rel)}" '
                 'alt="tracking overlay"></a>')


def _sensor_section(page: _Page, run: RunData, results: dict, rec, *, prism, transform,
                    clock_offset, max_offset, fit_prism, sensor_sigma):
    from .plots import plot_bland_altman, plot_clock_offset, plot_sensor_timeseries

    sensor, T = rec.path, transform
    origin = _origin(run.summary)
    prism_given = prism is not None
    comp = compare_with_sensor(run.series, rec, prism=prism if prism_given else origin,
                               origin=origin, transform=T, clock_offset=clock_offset,
                               max_offset=max_offset, fit_prism=fit_prism,
                               sensor_sigma=sensor_sigma)
    results["sensor"] = comp.as_dict()
    body = (f"<p>Sensor record <code>{html.escape(str(sensor))}</code>: {len(rec.time)} samples "
            f"at {_f(rec.rate)} Hz; {len(comp.time)} compared. Prism at structure coordinates "
            f"({', '.join(_f(v) for v in comp.prism)}) m"
            + ("" if prism_given else " (not given: the reference point was used)")
            + (" (fitted)" if fit_prism else "") + ".</p>")
    c = comp.clock
    if c is not None:
        body += (f"<p>Clock offset (t_sensor − t_video) by cross-correlation: "
                 f"<b>{c.offset:.4f} s</b> ± {_f(c.offset_std, 2)} s (peak correlation "
                 f"{c.peak_correlation:.4f}; coarse {c.coarse_offset:.4f} s).</p>")
        if c.ambiguous:
            body += (f'<p class="warn">The offset is ambiguous: {c.second_offset:.3f} s fits '
                     "almost as well (periodic motion?). Give --max-offset or --clock-offset.</p>")
    else:
        body += f"<p>Clock offset (given): {comp.clock_offset:.4f} s.</p>"
    Tm = comp.transform
    body += (f"<p>Transformation structure reference → sensor frame "
             f"({'fitted to these data' if comp.transform_fitted else 'given'}): rotation "
             f"{_f(Tm.angle_deg)}°, translation ({', '.join(_f(v, 6) for v in Tm.translation)})"
             " m.</p>")
    rows = []
    for ax, a in comp.axes.items():
        rows.append([ax, str(a.n), _f(a.bias * 1000, 3), _f(a.sd * 1000, 3), _f(a.rmse * 1000, 3),
                     _f(a.expected_rmse * 1000, 3), _f(a.correlation, 5),
                     f"{_f(a.loa_low * 1000, 3)} … {_f(a.loa_high * 1000, 3)}"])
    body += _table(["axis", "n", "bias [mm]", "sd [mm]", "RMSE [mm]", "expected RMSE [mm]",
                    "correlation", "95 % LoA [mm]"], rows)
    exp_note = ("the video's sigmas" + (f" and the sensor noise {_f(sensor_sigma * 1000)} mm"
                                        if sensor_sigma is not None else
                                        " only (give --sensor-sigma for the sensor's part)"))
    body += (f'<p class="note">3D RMSE {_f(comp.rmse_3d * 1000, 3)} mm. Expected RMSE: from '
             f"{exp_note}. Axes are those of the structure reference (X surge, Y sway, Z heave)"
             + ("; with a fitted transformation the biases are zero by construction." if
                comp.transform_fitted else ".") + "</p>")
    body += page.figure(plot_sensor_timeseries(comp), "sensor_timeseries",
                        "Prism displacement from the video and from the sensor, and their "
                        "difference.")
    body += page.figure(plot_bland_altman(comp), "bland_altman",
                        "Bland-Altman: difference against mean, bias and 95 % limits of "
                        "agreement per axis.")
    if c is not None:
        body += page.figure(plot_clock_offset(c), "clock_offset",
                            "Cross-correlation score against the trial clock offset.")
    page.section("sensor", "Comparison with the independent sensor", body)


# ----------------------------------------------------------------------------- entry point

MAX_HARMONICS = 50
"""The most harmonics :func:`build_report` fits."""


def check_report_inputs(waves=None, sensor=None, *, sensor_transform=None, **kwargs) -> None:
    """What :func:`build_report` would refuse, checked before a run starts (the pipeline calls
    this before tracking): the numeric arguments and the wave, sensor and transform files."""
    known = ("period", "wave_amplitude", "wave_phase_deg", "t_ref", "n_harmonics",
             "clock_offset", "max_offset", "sensor_sigma", "decay_start", "window", "fps")
    _check_report_arguments(**{k: kwargs.get(k) for k in known})
    if waves is not None:
        read_wave_record(waves)
    if sensor is not None:
        read_sensor(sensor)
    if isinstance(sensor_transform, (str, os.PathLike)):
        read_transform(sensor_transform)


def _check_report_arguments(*, period=None, wave_amplitude=None, wave_phase_deg=None,
                            t_ref=None, n_harmonics=None, clock_offset=None, max_offset=None,
                            sensor_sigma=None, decay_start=None, window=None, fps=None):
    """Every numeric argument of :func:`build_report`, checked before anything is read or
    written (one-line ``ValueError`` naming the argument)."""
    from ._runtime.validate import option_number

    option_number("'period'", period, minimum=0, strict=True)
    option_number("'wave_amplitude'", wave_amplitude, minimum=0, strict=True)
    option_number("'wave_phase_deg'", wave_phase_deg)
    option_number("'t_ref'", t_ref)
    option_number("'n_harmonics'", n_harmonics, minimum=1, maximum=MAX_HARMONICS, integer=True)
    option_number("'clock_offset'", clock_offset)
    option_number("'max_offset'", max_offset, minimum=0, strict=True)
    option_number("'sensor_sigma'", sensor_sigma, minimum=0, strict=True)
    option_number("'decay_start'", decay_start)
    option_number("'fps'", fps, minimum=0, strict=True)
    if window is not None:
        lo, hi = window
        option_number("'window' start", lo)
        option_number("'window' end", hi)
        if lo is not None and hi is not None and not hi > lo:
            raise ValueError(f"argument 'window': the end {hi:g} s must be after the start "
                             f"{lo:g} s")


def build_report(run_dir: str | os.PathLike, waves: str | os.PathLike | None = None,
                 sensor: str | os.PathLike | None = None, *, period: float | None = None,
                 wave_amplitude: float | None = None, wave_phase_deg: float = 0.0,
                 t_ref: float = 0.0, n_harmonics: int = 1, prism=None, sensor_transform=None,
                 clock_offset: float | None = None, max_offset: float | None = None,
                 fit_prism: bool = False, sensor_sigma: float | None = None,
                 decay=(), decay_start: float | None = None, export=(),
                 window: tuple[float | None, float | None] | None = None,
                 out: str | os.PathLike | None = None, fps: float | None = None,
                 title: str | None = None, shown_as: str | os.PathLike | None = None) -> Path:
    """Build ``report.html`` (+ ``figures/*.png``, ``analysis.json``) for a run directory.

    Parameters
    ----------
    run_dir
        The run directory (``motion.csv`` required; see the module docstring).
    waves
        Wave record CSV ``time,elevation`` (s on the video clock, m): harmonic RAOs at the wave
        frequency (``period``, or the record's peak) and the spectral RAO.
    sensor
        Total-station CSV ``time,X,Y,Z`` (its clock, its frame, m): the sensor comparison.
    period
        Wave / excitation period (s): harmonic fits at ``1/period`` even without waves.
    wave_amplitude
        Regular-wave amplitude (m, half the height) for RAOs without a wave record (needs
        ``period``); ``wave_phase_deg`` its phase at ``t_ref``.
    t_ref
        Time origin of the phases (s).
    n_harmonics
        Harmonics fitted (1: the wave frequency only).
    prism, sensor_transform, clock_offset, max_offset, fit_prism, sensor_sigma
        See :func:`jaxresect.analysis.compare_with_sensor`; ``sensor_transform`` may be a path
        of a transform JSON.  Default prism: the run's ``origin`` (``summary.json``).
    decay, decay_start
        Degrees of freedom to analyse as free-decay tests, and the release time (s).
    export
        Extra motion-table formats to write into the output directory (``"npz"``, ``"mat"``).
    window
        ``(t_start, t_end)`` seconds (either may be ``None``): the part of the record that the
        statistics, spectra, harmonic fits and RAOs use, e.g. the steady state of a regular-wave
        test.  The time series, the residuals and the sensor comparison (whose clock offset is
        best found with the transients in) use the whole record.
    out
        Output directory (default: ``run_dir``).
    fps
        Frame rate when ``motion.csv`` has no time column and ``summary.json`` no ``fps``.
    shown_as
        The run directory's name on the page when it is built aside (the pipeline's staging
        directory; default ``run_dir``).

    Returns
    -------
    Path
        The written ``report.html``.
    """
    _check_report_arguments(period=period, wave_amplitude=wave_amplitude,
                            wave_phase_deg=wave_phase_deg, t_ref=t_ref, n_harmonics=n_harmonics,
                            clock_offset=clock_offset, max_offset=max_offset,
                            sensor_sigma=sensor_sigma, decay_start=decay_start, window=window,
                            fps=fps)
    if wave_amplitude is not None and period is None and waves is None:
        raise ValueError("argument 'wave_amplitude': a regular wave needs its 'period' too")
    if waves is not None and wave_amplitude is not None:
        raise ValueError("arguments 'waves' and 'wave_amplitude': give one or the other")
    for d in decay:
        if d not in DOFS:
            raise ValueError(f"argument 'decay': {d!r} is not one of {', '.join(DOFS)}")
    for fmt in export:
        if fmt not in ("npz", "mat", "csv"):
            raise ValueError(f"argument 'export': {fmt!r} is not one of npz, mat, csv")
    # every input file is read (and any problem reported) before anything is written
    full = load_run(run_dir, fps=fps)
    wave = read_wave_record(waves) if waves is not None else None
    rec = read_sensor(sensor) if sensor is not None else None
    T = (read_transform(sensor_transform) if isinstance(sensor_transform, (str, os.PathLike))
         else sensor_transform)
    run = full
    if window is not None:
        w = full.series.window(*window)
        run = RunData(run_dir=full.run_dir, table=full.table, series=w,
                      raw=full.raw.window(*window) if full.raw is not None else None,
                      summary=full.summary, residuals=full.residuals, overlay=full.overlay)
    out = Path(out) if out is not None else run.run_dir
    made = [] if out.exists() else [p for p in (out, *out.parents) if not p.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=".report.new-", dir=out))
    except OSError as exc:
        raise OutputError(f"{out}: cannot write the report here ({exc.strerror})") from None
    # everything is written aside and moved into place at the end: a failure or an interrupt
    # leaves the previous report (or nothing), never a mixture
    try:
        page = _Page(stage)
        results: dict = {"generated": datetime.now(timezone.utc).isoformat(timespec="seconds")}

        def guarded(key, title, fn, *a, **kw):
            """A section whose data do not allow the analysis says so instead of failing."""
            try:
                fn(*a, **kw)
            except ValueError as exc:
                results.setdefault("failed", {})[key] = str(exc)
                page.section(key, title, f'<p class="warn">Not available: '
                                         f"{html.escape(str(exc))}</p>")

        _summary_section(page, full, results, window, shown=shown_as)
        _motion_section(page, full, results, window)
        guarded("statistics", "Statistics", _statistics_section, page, run, results)
        guarded("spectra", "Spectra and dominant periods", _spectra_section, page, run, results)
        if wave is not None or period is not None:
            guarded("harmonics", "Harmonic analysis", _harmonic_section, page, run, results,
                    waves=wave, period=period, wave_amplitude=wave_amplitude,
                    wave_phase_deg=wave_phase_deg, t_ref=t_ref, n_harmonics=n_harmonics)
        if decay:
            guarded("decay", "Free decay", _decay_section, page, run, results, list(decay),
                    decay_start)
        if rec is not None:
            guarded("sensor", "Comparison with the independent sensor", _sensor_section, page, full,
                    results, rec, prism=prism, transform=T, clock_offset=clock_offset,
                    max_offset=max_offset, fit_prism=fit_prism, sensor_sigma=sensor_sigma)
        _residuals_section(page, run, results)
        _budget_section(page, run, results)
        _frame_times_section(page, run, results)
        if run.overlay is not None:
            _overlay_section(page, run, out)
        files = []
        for fmt in export:
            p = export_motion(run.table, stage / f"motion.{fmt}", fmt)
            files.append(p.name)
        write_json(stage / "analysis.json", results, indent=1)
        links = ['<a href="analysis.json">analysis.json</a> (every number on this page)']
        mrel = os.path.relpath(run.run_dir / "motion.csv", out).replace(os.sep, "/")
        links.append(f'<a href="{html.escape(mrel)}">motion.csv</a>')
        links += [f'<a href="{html.escape(f)}">{html.escape(f)}</a>' for f in files]
        page.section("files", "Files", "<ul>" + "".join(f"<li>{x}</li>" for x in links) + "</ul>"
                     '<p class="note">Column documentation: docs/analysis.md.</p>')
        stamp = results["generated"]
        from . import __version__

        name = Path(shown_as).name if shown_as is not None else run.run_dir.name
        html_text = page.render(title or f"jaxresect report — {name}",
                                f"jaxresect {__version__}, generated {stamp}")
        atomic_write_text(stage / "report.html", html_text)
        _publish(stage, out)
        return out / "report.html"
    except BaseException:
        for d in made:
            with contextlib.suppress(OSError):
                d.rmdir()
        raise
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _publish(stage: Path, out: Path) -> None:
    """Move a report built in ``stage`` into ``out``: ``figures/`` replaced whole when it holds
    only PNG figures (no stale figures of an earlier report; otherwise figure by figure), then
    the files, ``report.html`` last."""
    figs = stage / "figures"
    old = out / "figures"
    ours = old.is_dir() and all(p.is_file() and p.suffix == ".png" for p in old.iterdir())
    if old.is_dir() and ours:          # an earlier report's figures only: replaced whole
        trash = Path(tempfile.mkdtemp(prefix=".figures.old-", dir=out))
        os.replace(old, trash / "figures")
        shutil.rmtree(trash, ignore_errors=True)
    if figs.is_dir() and not old.exists():
        os.replace(figs, old)
    elif figs.is_dir():                # the user keeps other things there: figure by figure
        for f in figs.iterdir():
            os.replace(f, old / f.name)
    names = sorted(p.name for p in stage.iterdir() if p.is_file())
    for name in sorted(names, key=lambda n: n == "report.html"):
        os.replace(stage / name, out / name)
