"""Per-degree-of-freedom motion statistics: mean, std, significant amplitude, extremes.

Definitions (the signal is ``x(t)`` with its gaps left out):

* ``mean``, ``std`` (sample standard deviation, ``ddof=1``), ``min``/``max`` and their times.
* ``significant_double_amplitude = 4 * std`` -- the spectral estimate of the significant
  double amplitude (crest-to-trough), ``4 sqrt(m0)`` as for the significant wave height
  ``H_m0``.  For a narrow-band Gaussian response it equals ``h13`` below; for a pure sinusoid of
  amplitude ``A`` it is ``2 sqrt(2) A`` (and ``h13`` is ``2 A``).
* ``h13`` -- the mean of the highest third of the zero-up-crossing double amplitudes
  (``H_1/3``): the record minus its mean is cut at its zero up-crossings; every complete cycle
  with no gap gives one double amplitude ``max - min``.  NaN when fewer than 3 cycles.
* ``significant_amplitude = h13 / 2`` (single amplitude), and ``zero_crossing_period`` is the
  mean duration of those cycles (``T_z``), crossing instants interpolated linearly.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ._series import DOF_UNITS, DOFS, MotionSeries

__all__ = ["DofStatistics", "dof_statistics", "motion_statistics", "zero_crossing_cycles"]


@dataclass(frozen=True)
class DofStatistics:
    """Statistics of one degree of freedom (units of the series: m or deg; times in s)."""

    name: str
    unit: str
    n_valid: int
    n_total: int
    mean: float
    std: float
    min: float
    max: float
    time_of_min: float
    time_of_max: float
    significant_double_amplitude: float
    h13: float
    significant_amplitude: float
    zero_crossing_period: float
    n_cycles: int

    def as_dict(self) -> dict:
        return asdict(self)


def zero_crossing_cycles(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Zero-up-crossing cycles of ``x - mean(x)``: ``(double_amplitudes, periods)``.

    A cycle runs from one up-crossing to the next; a cycle that contains a gap (NaN) is dropped.
    Crossing instants are interpolated linearly between the two samples around them.
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    y = x - np.nanmean(x)
    ok = np.isfinite(y[:-1]) & np.isfinite(y[1:])
    up = np.flatnonzero(ok & (y[:-1] < 0) & (y[1:] >= 0))
    heights, periods = [], []
    tc = t[up] + (t[up + 1] - t[up]) * (-y[up]) / (y[up + 1] - y[up])
    for k in range(len(up) - 1):
        seg = y[up[k] + 1: up[k + 1] + 1]
        if not np.all(np.isfinite(seg)):
            continue
        heights.append(seg.max() - seg.min())
        periods.append(tc[k + 1] - tc[k])
    return np.asarray(heights), np.asarray(periods)


def dof_statistics(t: np.ndarray, x: np.ndarray, name: str = "", unit: str = "") -> DofStatistics:
    """Statistics of one series ``x(t)`` (NaN samples are gaps); see the module docstring."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    ok = np.isfinite(x)
    n = int(ok.sum())
    nan = float("nan")
    if n == 0:
        return DofStatistics(name, unit, 0, len(x), *([nan] * 10), 0)
    xv, tv = x[ok], t[ok]
    std = float(np.std(xv, ddof=1)) if n > 1 else nan
    heights, periods = zero_crossing_cycles(t, x)
    if len(heights) >= 3:
        top = np.sort(heights)[::-1][: max(1, len(heights) // 3)]
        h13 = float(top.mean())
        tz = float(periods.mean())
    else:
        h13 = tz = nan
    return DofStatistics(
        name=name, unit=unit, n_valid=n, n_total=len(x), mean=float(xv.mean()), std=std,
        min=float(xv.min()), max=float(xv.max()), time_of_min=float(tv[np.argmin(xv)]),
        time_of_max=float(tv[np.argmax(xv)]), significant_double_amplitude=4 * std, h13=h13,
        significant_amplitude=h13 / 2, zero_crossing_period=tz, n_cycles=int(len(heights)))


def motion_statistics(series: MotionSeries) -> dict[str, DofStatistics]:
    """:func:`dof_statistics` of each of the six degrees of freedom, keyed by name."""
    return {d: dof_statistics(series.time, series[d], d, DOF_UNITS[d]) for d in DOFS}
