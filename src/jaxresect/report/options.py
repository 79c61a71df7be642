"""What a report analyses, :class:`ReportOptions`: checked once, when it is made.

Every number is checked before anything is read or written; a mistake raises a one-line
``ValueError`` that names the field as written here (``argument 'period': ...``), which the
command line turns into its option's name (``--period``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from .._runtime.numbers import option_number
from ..analysis import DOFS, RigidTransform

__all__ = ["ReportOptions", "MAX_HARMONICS", "EXPORTS", "as_options"]

MAX_HARMONICS = 50
"""The most harmonics a report fits."""

EXPORTS = ("npz", "mat", "csv")
"""The motion-table formats a report can write besides the page (``export``)."""

@dataclass(frozen=True)
class ReportOptions:
    """The analyses of :func:`~jaxresect.report.build_report` and their inputs.

    >>> build_report("runs/test07", ReportOptions(waves="probe.csv", window=(20.0, None)))
    """

    waves: str | os.PathLike | None = None
    """Wave record CSV ``time,elevation`` (s on the video clock, m): harmonic RAOs at the wave
    frequency (``period``, or the record's peak) and the spectral RAO."""
    sensor: str | os.PathLike | None = None
    """Total-station CSV ``time,X,Y,Z`` (its clock, its frame, m): the sensor comparison."""
    period: float | None = None
    """Wave / excitation period (s, > 0): harmonic fits at ``1/period`` even without waves."""
    wave_amplitude: float | None = None
    """Regular-wave amplitude (m, half the height, > 0) for RAOs without a wave record; needs
    ``period``; not with ``waves``."""
    wave_phase_deg: float = 0.0
    """Phase of the regular wave (``wave_amplitude``) at ``t_ref`` (deg; 0: a crest)."""
    t_ref: float = 0.0
    """Time origin of the phases (s)."""
    n_harmonics: int = 1
    """Harmonics fitted (1: the wave frequency only; at most :data:`MAX_HARMONICS`)."""
    prism: tuple[float, float, float] | None = None
    """Structure coordinates of the sensor's prism (m, three finite numbers); default: the run's
    ``origin`` (``summary.json``).  See :func:`jaxresect.analysis.compare_with_sensor`."""
    sensor_transform: str | os.PathLike | RigidTransform | None = None
    """Structure reference -> sensor frame, or the path of a transform JSON; default: fitted to
    the data."""
    clock_offset: float | None = None
    """Given clock offset ``t_sensor - t_video`` (s); default: by cross-correlation."""
    max_offset: float | None = None
    """Search the clock offset within ``+-max_offset`` seconds (> 0)."""
    fit_prism: bool = False
    """Also fit the prism's structure coordinates."""
    sensor_sigma: float | None = None
    """The sensor's noise per axis (m, > 0), for the expected RMSE."""
    decay: tuple[str, ...] = ()
    """Degrees of freedom (names of :data:`~jaxresect.analysis.DOFS`) to analyse as free-decay
    tests."""
    decay_start: float | None = None
    """Release time of the decay tests (s); default: detected."""
    export: tuple[str, ...] = ()
    """Extra motion-table formats written into the output directory (:data:`EXPORTS`)."""
    window: tuple[float | None, float | None] | None = None
    """``(t_start, t_end)`` seconds (either may be ``None``): the part of the record that the
    statistics, spectra, harmonic fits and RAOs use, e.g. the steady state of a regular-wave
    test.  The time series, the residuals and the sensor comparison (whose clock offset is
    best found with the transients in) use the whole record."""
    fps: float | None = None
    """Frame rate (> 0) when ``motion.csv`` has no time column and ``summary.json`` no
    ``fps``."""
    title: str | None = None
    """The page's title; default ``jaxresect report — RUN``."""

    def __post_init__(self):
        object.__setattr__(self, "decay", tuple(self.decay))
        object.__setattr__(self, "export", tuple(self.export))
        if self.window is not None:
            object.__setattr__(self, "window", _window(self.window))
        option_number("'period'", self.period, minimum=0, strict=True)
        option_number("'wave_amplitude'", self.wave_amplitude, minimum=0, strict=True)
        option_number("'wave_phase_deg'", self.wave_phase_deg)
        option_number("'t_ref'", self.t_ref)
        option_number("'n_harmonics'", self.n_harmonics, minimum=1, maximum=MAX_HARMONICS,
                      integer=True)
        option_number("'clock_offset'", self.clock_offset)
        option_number("'max_offset'", self.max_offset, minimum=0, strict=True)
        option_number("'sensor_sigma'", self.sensor_sigma, minimum=0, strict=True)
        option_number("'decay_start'", self.decay_start)
        option_number("'fps'", self.fps, minimum=0, strict=True)
        if self.window is not None:
            lo, hi = self.window
            option_number("'window' start", lo)
            option_number("'window' end", hi)
            if lo is not None and hi is not None and not hi > lo:
                raise ValueError(f"argument 'window': the end {hi:g} s must be after the start "
                                 f"{lo:g} s")
        if self.prism is not None:
            object.__setattr__(self, "prism", _prism(self.prism))
        if self.wave_amplitude is not None and self.period is None and self.waves is None:
            raise ValueError("argument 'wave_amplitude': a regular wave needs its 'period' too")
        if self.waves is not None and self.wave_amplitude is not None:
            raise ValueError("arguments 'waves' and 'wave_amplitude': give one or the other")
        for d in self.decay:
            if d not in DOFS:
                raise ValueError(f"argument 'decay': {d!r} is not one of {', '.join(DOFS)}")
        for fmt in self.export:
            if fmt not in EXPORTS:
                raise ValueError(f"argument 'export': {fmt!r} is not one of "
                                 f"{', '.join(EXPORTS)}")


def as_options(options: ReportOptions | None) -> ReportOptions:
    """``options``, or the defaults for ``None``; ``TypeError`` for anything else (the report's
    former keyword arguments are the fields of :class:`ReportOptions`)."""
    if options is None:
        return ReportOptions()
    if not isinstance(options, ReportOptions):
        raise TypeError(f"argument 'options': expected a ReportOptions, got "
                        f"{type(options).__name__} (the report's keyword arguments are the "
                        "fields of jaxresect.ReportOptions)")
    return options


def _prism(prism) -> tuple[float, float, float]:
    try:
        p = tuple(float(v) for v in prism)
    except (TypeError, ValueError):
        p = ()
    if len(p) != 3:
        raise ValueError(f"argument 'prism': expected three numbers X,Y,Z (m), got {prism!r}")
    for v in p:
        option_number("'prism'", v)
    return p


def _window(window) -> tuple:
    try:
        lo, hi = window
    except (TypeError, ValueError):
        raise ValueError(f"argument 'window': expected (start, end) in seconds, got "
                         f"{window!r}") from None
    return lo, hi
