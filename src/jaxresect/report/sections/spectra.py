"""Welch spectra of each degree of freedom and their dominant periods."""

from __future__ import annotations

import html

from ...analysis import DOF_UNITS, DOFS, dominant_periods, welch_spectrum
from ...plots import plot_spectra
from ..markup import number, table
from ..page import Figures, Section
from ..run import RunData

__all__ = ["spectra_section"]


def spectra_section(figures: Figures, run: RunData) -> Section:
    """The spectra (figure) and the three dominant periods per DOF (table); ``analysis.json``'s
    ``spectra``.  A DOF whose record allows no spectrum is noted and left out."""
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
        return Section("spectra", "Spectra",
                       f'<p class="note">No spectra: {html.escape("; ".join(notes))}</p>')
    results = {"spectra": {d: {"nperseg": sp.nperseg, "n_segments": sp.n_segments,
                               "resolution_hz": sp.resolution, "m0": sp.moment(0),
                               "peaks": [p.__dict__ for p in peaks[d]]}
                           for d, sp in spectra.items()}}
    body = figures(plot_spectra(spectra, raw_spectra or None, peaks), "spectra",
                   "Welch power spectral densities (Hann, 50 % overlap; short gaps "
                   "interpolated, long gaps split the record).")
    rows = []
    for d in DOFS:
        if d not in spectra:
            continue
        ps = peaks[d]
        cells = ([f"{number(p.period)} s ({100 * p.fraction:.0f} %)" for p in ps]
                 + [""] * (3 - len(ps)))
        rows.append([d, *cells, number(spectra[d].resolution)])
    body += table(["DOF", "1st peak period", "2nd", "3rd", "resolution [Hz]"], rows)
    body += ('<p class="note">In brackets: the share of the variance within ±2 frequency bins '
             "of the peak.</p>")
    if notes:
        body += f'<p class="note">{html.escape("; ".join(notes))}</p>'
    return Section("spectra", "Spectra and dominant periods", body, results)
