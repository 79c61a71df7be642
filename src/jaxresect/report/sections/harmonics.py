"""Harmonic fits at the wave frequency, the RAOs (a wave record, or a given regular wave) and
the spectral RAO of an irregular wave record."""

from __future__ import annotations

import html

import numpy as np

from ...analysis import (
    DOFS,
    HarmonicFit,
    MotionSeries,
    WaveRecord,
    dominant_periods,
    harmonic_fit,
    regular_wave_rao,
    spectral_rao,
    wave_record_rao,
    welch_spectrum,
)
from ...motion import display_scale
from ...plots import plot_harmonics, plot_spectral_rao
from ..markup import number, table
from ..options import ReportOptions
from ..page import Figures, Section
from ..run import RunData

__all__ = ["harmonics_section"]


def harmonics_section(figures: Figures, run: RunData, options: ReportOptions,
                      wave: WaveRecord | None) -> Section:
    """Harmonic fits at ``1/options.period`` (or the wave record's frequency), with the RAOs
    when the wave is known (``wave``, or ``options.wave_amplitude``); ``analysis.json``'s
    ``harmonics``, ``harmonics_raw``, ``rao`` and ``spectral_rao``."""
    period, t_ref, n_harmonics = options.period, options.t_ref, options.n_harmonics
    body, rao, fits = "", None, None
    results: dict = {}
    correlated = run.raw is not None  # a smoothed series: errors correlated between frames
    if wave is not None:
        rao = wave_record_rao(run.series, wave, period=period, t_ref=t_ref,
                              n_harmonics=n_harmonics, correlated=correlated)
        w = next(iter(rao.values())).wave
        body += (f"<p>Wave record <code>{html.escape(str(wave.path))}</code>: harmonic fit at "
                 f"{number(w.frequency)} Hz (T = {number(w.period)} s"
                 f"{'' if period else ', fitted'}), amplitude {number(w.amplitude * 1000)} ± "
                 f"{number(w.amplitude_std * 1000, 2)} mm, phase {number(w.phase_deg)} ± "
                 f"{number(w.phase_std_deg, 2)}° (at t = {number(t_ref)} s).</p>")
    elif options.wave_amplitude is not None:
        rao = regular_wave_rao(run.series, amplitude=options.wave_amplitude, period=period,
                               wave_phase_deg=options.wave_phase_deg, t_ref=t_ref,
                               n_harmonics=n_harmonics, correlated=correlated)
        body += (f"<p>Regular wave: amplitude {number(options.wave_amplitude * 1000)} mm, "
                 f"period {number(period)} s, phase {number(options.wave_phase_deg)}° at "
                 f"t = {number(t_ref)} s (given, taken as exact).</p>")
    if rao is not None:
        fits = {d: r.response for d, r in rao.items()}
        frequency = next(iter(fits.values())).frequency
    else:
        frequency = 1.0 / period
        fits = _fits(run.series, frequency, options, correlated)
        body += (f"<p>Harmonic fit at the given period T = {number(period)} s (phase of "
                 f"<code>A cos(2π (t − {number(t_ref)})/T + φ)</code>).</p>")
    raw_fits = _fits(run.raw, frequency, options, False) if run.raw is not None else None
    rows = []
    for d in DOFS:
        h = fits[d]
        k, u = display_scale(d)
        row = [d, f"{number(h.amplitude * k)} ± {number(h.amplitude_std * k, 2)} {u}",
               f"{number(h.phase_deg)} ± {number(h.phase_std_deg, 2)}", number(h.offset * k),
               number(h.residual_rms * k), number(h.chi2_reduced, 3)]
        if raw_fits is not None:
            hr = raw_fits[d]
            row.append(f"{number(hr.amplitude * k)} ± {number(hr.amplitude_std * k, 2)}, "
                       f"{number(hr.phase_deg)}°")
        if rao is not None:
            r = rao[d]
            row += [f"{number(r.magnitude)} ± {number(r.magnitude_std, 2)} {r.unit}",
                    f"{number(r.phase_deg)} ± {number(r.phase_std_deg, 2)}"]
        rows.append(row)
    hdr = ["DOF", "amplitude", "phase [deg]", "mean", "residual RMS", "χ²/dof"]
    if raw_fits is not None:
        hdr.append("per-frame (raw) amplitude, phase")
    if rao is not None:
        hdr += ["|RAO|", "RAO phase [deg]"]
    body += table(hdr, rows)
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
    body += figures(plot_harmonics(fits, rao), "harmonics",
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
        html_, srao = _spectral_rao(figures, run, wave)
        body += html_
        if srao is not None:
            results["spectral_rao"] = srao
    return Section("harmonics", "Harmonic analysis and RAO" if rao else "Harmonic analysis",
                   body, results)


def _fits(series: MotionSeries, frequency: float, options: ReportOptions,
          correlated: bool) -> dict[str, HarmonicFit]:
    out = {}
    for d in DOFS:
        s = series.sigma(d)
        sig = s if series.valid.any() and np.isfinite(s[series.valid]).all() else None
        out[d] = harmonic_fit(series.time, series[d], frequency, sigma=sig, t_ref=options.t_ref,
                              n_harmonics=options.n_harmonics, correlated=correlated)
    return out


def _spectral_rao(figures: Figures, run: RunData, wave: WaveRecord) -> tuple[str, dict | None]:
    """The spectral RAO of an irregular wave record: its HTML and ``analysis.json``'s
    ``spectral_rao`` (``None`` when the record is regular or allows none)."""
    try:
        t, eta = wave.time, wave.elevation
        m = (t >= run.series.time[0]) & (t <= run.series.time[-1])
        peak = dominant_periods(welch_spectrum(t[m], eta[m], name="wave record"), 1)
        if peak and peak[0].fraction > 0.7:
            return (f'<p class="note">The wave record is regular ({100 * peak[0].fraction:.0f} % '
                    "of its variance at its peak): the harmonic RAO above is the estimate; no "
                    "spectral RAO.</p>"), None
        srao = spectral_rao(run.series, wave)
    except ValueError as exc:
        return f'<p class="note">No spectral RAO: {html.escape(str(exc))}</p>', None
    r0 = next(iter(srao.values()))
    results = {d: {"frequency": r.frequency, "magnitude": r.magnitude, "phase_deg": r.phase_deg,
                   "coherence": r.coherence, "magnitude_std": r.magnitude_std}
               for d, r in srao.items()}
    return "<h3>Spectral RAO</h3>" + figures(
        plot_spectral_rao(srao), "spectral_rao",
        f"H1 transfer function wave elevation → motion ({r0.n_segments} Welch segments) with "
        "±1 sd (Bendat & Piersol) and the coherence, over the band where the wave has energy."
    ), results
