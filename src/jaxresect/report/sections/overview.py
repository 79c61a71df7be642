"""The run at a glance: its facts ("Run") and the 6DOF against time."""

from __future__ import annotations

import html
import json
import os

import numpy as np

from ...plots import plot_sigmas, plot_timeseries
from ..markup import count, number, table
from ..page import Figures, Section
from ..run import RunData

__all__ = ["summary_section", "motion_section"]


def summary_section(run: RunData, window, shown_as: str | os.PathLike | None = None) -> Section:
    """The run's facts (frames, rate, valid poses, reprojection RMS, eccentricity, the keys of
    ``summary.json``) and ``summary.json`` itself; ``analysis.json``'s ``window`` and ``run``."""
    s, summ = run.series, run.summary
    results: dict = {}
    facts = [
        ("run directory", html.escape(str(shown_as or run.run_dir))),
        ("frames", f"{len(s)} ({number(s.time[0])} s to {number(s.time[-1])} s)"),
        ("frame rate", f"{number(1 / s.dt)} fps" if s.dt > 0 else "—"),
        ("valid poses", f"{int(s.valid.sum())} of {len(s)} ({100 * s.valid_fraction:.2f} %)"),
        ("motion columns", "smoothed, with per-frame raw columns" if run.raw is not None
         else "per frame"),
    ]
    if window is not None:
        lo, hi = window
        facts.append(("analysis window", f"{number(lo) if lo is not None else 'start'} s to "
                                         f"{number(hi) if hi is not None else 'end'} s "
                                         "(statistics, spectra, harmonics, RAO; the sensor "
                                         "comparison uses the whole record)"))
        results["window"] = list(window)
    if "rms_px" in run.table:
        r = run.table["rms_px"]
        if np.isfinite(r).any():
            facts.append(("reprojection RMS per frame", f"median {number(np.nanmedian(r))} px, "
                                                        f"max {number(np.nanmax(r))} px"))
    ecc = summ.get("eccentricity")
    if isinstance(ecc, dict) and isinstance(ecc.get("rms_px"), (int, float)):
        facts.append(("eccentricity of circular targets",
                      f"{count(ecc.get('targets'))} target(s) corrected: the imaged centroid "
                      f"{number(ecc['rms_px'], 3)} px RMS (at most "
                      f"{number(ecc.get('max_px'), 3)} px) from the image of the centre"))
    for key in ("reference", "reference_frame", "origin", "prior", "smooth", "timings", "rms"):
        if key in summ:
            v = summ[key]
            txt = json.dumps(v) if not isinstance(v, str) else v
            facts.append((key.replace("_", " "), f"<code>{html.escape(txt[:300])}</code>"))
    body = table(None, [[k, v] for k, v in facts], "facts")
    if summ:
        body += ("<details><summary>summary.json</summary><pre>"
                 f"{html.escape(json.dumps(summ, indent=2))}</pre></details>")
    results["run"] = {"frames": len(s), "valid_fraction": s.valid_fraction, "dt": s.dt}
    return Section("summary", "Run", body, results)


def motion_section(figures: Figures, run: RunData, window) -> Section:
    """The 6DOF and their sigmas against time (the whole record, ``window`` marked)."""
    body = figures(plot_timeseries(run.series, run.raw, window=window), "timeseries",
                   "6DOF against time: translations in mm, rotations in degrees; the band is "
                   "±2σ from the table's sigma columns; red ticks mark invalid frames."
                   + (" Grey: the per-frame (unsmoothed) solution." if run.raw else ""))
    if np.isfinite(run.series.sigmas).any():
        body += figures(plot_sigmas(run.series, run.raw), "sigmas",
                        "Per-frame standard deviations of the 6DOF.")
    return Section("motion", "6DOF time series", body)
