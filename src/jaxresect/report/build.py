"""The report of a run directory, :func:`build_report`: the sections in the page's order, their
numbers gathered into ``analysis.json``, the page written aside and moved into place."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from datetime import datetime, timezone
from pathlib import Path

from .. import __version__
from ..analysis import export_motion
from ..io.fs import atomic_write_text
from ..io.json import write_json
from . import sections
from .inputs import ReportInputs, read_inputs
from .options import ReportOptions, as_options
from .page import Figures, Section, not_available, render_page
from .publish import staged
from .run import RunData, load_run

__all__ = ["build_report"]


def build_report(run_dir: str | os.PathLike, options: ReportOptions | None = None, *,
                 out: str | os.PathLike | None = None,
                 shown_as: str | os.PathLike | None = None) -> Path:
    """Build ``report.html`` (+ ``figures/*.png``, ``analysis.json``) for a run directory.

    Every input file is read (and any problem reported) before anything is written; the report
    is written aside and moved into place, ``report.html`` last.

    Parameters
    ----------
    run_dir
        The run directory (``motion.csv`` required; see :mod:`jaxresect.report`).
    options
        What to analyse (:class:`ReportOptions`; default ``ReportOptions()``: statistics,
        spectra, residuals and what ``summary.json`` holds).
    out
        Output directory (default: ``run_dir``).
    shown_as
        The run directory's name on the page when it is built aside (the pipeline's staging
        directory; default ``run_dir``).

    Returns
    -------
    Path
        The written ``report.html``.
    """
    options = as_options(options)
    full = load_run(run_dir, fps=options.fps)
    inputs = read_inputs(options)
    run = full.windowed(options.window)
    out = Path(out) if out is not None else run.run_dir
    with staged(out) as stage:
        figures = Figures(stage)
        generated = datetime.now(timezone.utc).isoformat(timespec="seconds")
        found = _sections(figures, full, run, options, inputs, out, shown_as)
        exported = [export_motion(run.table, stage / f"motion.{fmt}", fmt).name
                    for fmt in options.export]
        write_json(stage / "analysis.json", _analysis(generated, found), indent=1)
        found.append(sections.files_section(run, out, exported))
        name = Path(shown_as).name if shown_as is not None else run.run_dir.name
        html_text = render_page(options.title or f"jaxresect report — {name}",
                                f"jaxresect {__version__}, generated {generated}", found)
        atomic_write_text(stage / "report.html", html_text)
    return out / "report.html"


def _sections(figures: Figures, full: RunData, run: RunData, options: ReportOptions,
              inputs: ReportInputs, out: Path,
              shown_as: str | os.PathLike | None) -> list[Section]:
    """The sections in the page's order: ``full`` the whole record, ``run`` the analysis
    window of it (the time series and the sensor comparison use the whole record)."""
    window = options.window
    found = [
        sections.summary_section(full, window, shown_as),
        sections.motion_section(figures, full, window),
        _guarded("statistics", "Statistics", sections.statistics_section, run),
        _guarded("spectra", "Spectra and dominant periods", sections.spectra_section,
                 figures, run),
    ]
    if inputs.wave is not None or options.period is not None:
        found.append(_guarded("harmonics", "Harmonic analysis", sections.harmonics_section,
                              figures, run, options, inputs.wave))
    if options.decay:
        found.append(_guarded("decay", "Free decay", sections.decay_section,
                              figures, run, options))
    if inputs.sensor is not None:
        found.append(_guarded("sensor", "Comparison with the independent sensor",
                              sections.sensor_section, figures, full, options, inputs.sensor,
                              inputs.transform))
    found += [sections.cameras_section(figures, run),
              sections.residuals_section(figures, run), sections.budget_section(figures, run),
              sections.frame_times_section(run), sections.overlay_section(run, out)]
    return [s for s in found if s is not None]


def _guarded(key: str, title: str, make: Callable[..., Section], *args) -> Section:
    """A section whose data do not allow the analysis says so instead of failing."""
    try:
        return make(*args)
    except ValueError as exc:
        return not_available(key, title, exc)


def _analysis(generated: str, found: Sequence[Section]) -> dict:
    """``analysis.json``: when it was generated, then each section's numbers in the page's
    order, ``failed`` (section key -> why) where the first section failed."""
    results: dict = {"generated": generated}
    for s in found:
        if s.failed is not None:
            results.setdefault("failed", {})[s.key] = s.failed
        results.update(s.results)
    return results
