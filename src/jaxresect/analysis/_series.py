"""A motion table as time series: the six degrees of freedom, their sigmas, and the gaps.

The motion table (``docs/conventions.md``) has one row per video frame; rows whose ``status`` is
not 0 have empty numbers, which :func:`jaxresect.io.read_table` reads as NaN.  Every analysis in
this package takes those NaN samples as *gaps*: least-squares fits simply leave them out, and the
spectral estimates fill short gaps by linear interpolation and split the record at long ones.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..io import read_table
from ..motion import DOF_NAMES, DOF_UNITS  # noqa: F401  (re-exported by analysis)

__all__ = [
    "DOFS",
    "TRANSLATIONS",
    "ROTATIONS",
    "DOF_UNITS",
    "MotionSeries",
    "motion_series",
    "has_raw",
    "fill_gaps",
    "contiguous_runs",
    "resample",
    "uniform_time",
]

DOFS = DOF_NAMES
"""The six degrees of freedom, in the order of the motion table (``motion.DOF_NAMES``)."""
TRANSLATIONS = DOFS[:3]
ROTATIONS = DOFS[3:]


@dataclass(frozen=True)
class MotionSeries:
    """The 6DOF of a motion table as arrays, one row per video frame.

    Attributes
    ----------
    time : (F,) ndarray
        Seconds on the video clock (the table's ``time`` column).
    frame : (F,) ndarray
        Video frame indices.
    valid : (F,) bool ndarray
        ``status == 0`` (and all six values finite).
    values : (F, 6) ndarray
        ``surge, sway, heave`` in metres and ``roll, pitch, yaw`` in degrees; NaN where invalid.
    sigmas : (F, 6) ndarray
        The per-frame standard deviations ``sigma_<dof>`` in the same units; NaN where the table
        has none.
    label : str
        ``"smoothed"`` / ``"raw"`` / ``"motion"``: which columns were read (for plots).
    """

    time: np.ndarray
    frame: np.ndarray
    valid: np.ndarray
    values: np.ndarray
    sigmas: np.ndarray
    label: str = "motion"

    def __getitem__(self, dof: str) -> np.ndarray:
        """The ``(F,)`` series of one degree of freedom (NaN in gaps)."""
        return self.values[:, _dof_index(dof)]

    def sigma(self, dof: str) -> np.ndarray:
        """The ``(F,)`` standard deviations of one degree of freedom (NaN where unknown)."""
        return self.sigmas[:, _dof_index(dof)]

    @property
    def dt(self) -> float:
        """The median frame interval in seconds."""
        return float(np.median(np.diff(self.time))) if len(self.time) > 1 else float("nan")

    @property
    def valid_fraction(self) -> float:
        return float(np.mean(self.valid)) if len(self.valid) else 0.0

    def __len__(self) -> int:
        return len(self.time)

    def window(self, t_start: float | None = None, t_end: float | None = None) -> MotionSeries:
        """The frames with ``t_start <= time <= t_end`` (seconds; ``None``: open end), e.g. the
        steady state of a regular-wave test.  ``ValueError`` if fewer than 2 frames remain."""
        lo = -np.inf if t_start is None else float(t_start)
        hi = np.inf if t_end is None else float(t_end)
        m = (self.time >= lo) & (self.time <= hi)
        if m.sum() < 2:
            raise ValueError(f"argument 'window': {int(m.sum())} frame(s) between {lo} s and "
                             f"{hi} s (the record spans {self.time[0]:.3f} s to "
                             f"{self.time[-1]:.3f} s)")
        return MotionSeries(time=self.time[m], frame=self.frame[m], valid=self.valid[m],
                            values=self.values[m], sigmas=self.sigmas[m], label=self.label)


def _dof_index(dof: str) -> int:
    try:
        return DOFS.index(dof)
    except ValueError:
        raise ValueError(f"argument 'dof': {dof!r} is not one of {', '.join(DOFS)}") from None


def has_raw(table: dict[str, np.ndarray]) -> bool:
    """Whether a motion table also carries the unsmoothed ``raw_<dof>`` columns."""
    return all(f"raw_{d}" in table for d in DOFS)


def motion_series(source: str | os.PathLike | dict, *, raw: bool = False,
                  fps: float | None = None, name: str | None = None) -> MotionSeries:
    """Read the 6DOF of a motion table (a path to ``motion.csv`` or a dict from ``read_table``).

    Parameters
    ----------
    source
        ``motion.csv`` or the dict of columns :func:`jaxresect.io.read_table` returns.
    raw
        Read the per-frame unsmoothed columns ``raw_<dof>`` / ``raw_sigma_<dof>`` instead of
        the (smoothed) ``<dof>`` / ``sigma_<dof>``.
    fps
        Frame rate used for the time axis when the table has no ``time`` column (``frame / fps``).
    name
        What errors call a dict ``source`` (the file it was read from; default ``'table'``).

    Raises
    ------
    ValueError
        Naming the file (or ``'table'``) and the missing column.
    """
    if name is None:
        name = str(source) if not isinstance(source, dict) else "table"
    table = read_table(source) if not isinstance(source, dict) else source
    prefix = "raw_" if raw else ""
    cols = [prefix + d for d in DOFS]
    missing = [c for c in ["frame", *cols] if c not in table]
    if missing:
        raise ValueError(f"{name}: missing column(s) {', '.join(missing)}")
    frame = np.asarray(table["frame"], dtype=float)
    n = len(frame)
    status = np.asarray(table.get("status", np.zeros(n)), dtype=float)
    values = np.stack([np.asarray(table[c], dtype=float) for c in cols], axis=1)
    sig_cols = [f"{prefix}sigma_{d}" for d in DOFS]
    sigmas = np.stack([np.asarray(table[c], dtype=float) if c in table else np.full(n, np.nan)
                       for c in sig_cols], axis=1)
    valid = (status == 0) & np.isfinite(values).all(axis=1)
    values = np.where(valid[:, None], values, np.nan)
    sigmas = np.where(valid[:, None], sigmas, np.nan)
    time = _time_axis(table, frame, fps, name)
    order = np.argsort(time, kind="stable")
    if np.any(np.diff(time[order]) <= 0):
        raise ValueError(f"{name}, column 'time': times are not strictly increasing")
    return MotionSeries(time=time[order], frame=frame[order], valid=valid[order],
                        values=values[order], sigmas=sigmas[order],
                        label="raw" if raw else ("smoothed" if has_raw(table) else "motion"))


def _time_axis(table, frame, fps, name) -> np.ndarray:
    t = np.asarray(table["time"], dtype=float) if "time" in table else np.full(len(frame), np.nan)
    ok = np.isfinite(t)
    if ok.all():
        return t
    if fps is not None:
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"argument 'fps': must be a positive number, got {fps!r}")
        if ok.any():  # keep the table's clock, fill the holes from the frame rate
            t0 = np.median(t[ok] - frame[ok] / fps)
            return np.where(ok, t, t0 + frame / fps)
        return frame / fps
    if ok.sum() >= 2:
        return np.where(ok, t, np.interp(frame, frame[ok], t[ok]))
    raise ValueError(f"{name}: no usable 'time' column; give the frame rate (fps)")


def contiguous_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` half-open index ranges where ``mask`` is true."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def fill_gaps(x: np.ndarray, max_gap: int) -> np.ndarray:
    """Linearly interpolate interior runs of at most ``max_gap`` NaN samples (index spacing).

    Longer gaps and NaN at either end stay NaN.  ``x`` may be ``(N,)`` or ``(N, k)``.
    """
    x = np.array(x, dtype=float, copy=True)
    if x.ndim == 2:
        for j in range(x.shape[1]):
            x[:, j] = fill_gaps(x[:, j], max_gap)
        return x
    finite = np.isfinite(x)
    if finite.all() or not finite.any() or max_gap <= 0:
        return x
    idx = np.arange(len(x))
    for a, b in contiguous_runs(~finite):
        if a == 0 or b == len(x) or b - a > max_gap:
            continue
        x[a:b] = np.interp(idx[a:b], [a - 1, b], [x[a - 1], x[b]])
    return x


def _bracket(t_src: np.ndarray, t_dst: np.ndarray):
    """Indices ``i`` and weights ``u`` with ``t_dst = (1-u) t_src[i] + u t_src[i+1]``."""
    t_src = np.asarray(t_src, float)
    t_dst = np.asarray(t_dst, float)
    i = np.searchsorted(t_src, t_dst, side="right") - 1
    inside = (t_dst >= t_src[0]) & (t_dst <= t_src[-1])
    i = np.clip(i, 0, len(t_src) - 2)
    u = (t_dst - t_src[i]) / (t_src[i + 1] - t_src[i])
    return i, u, inside


def resample(t_src: np.ndarray, x_src: np.ndarray, t_dst: np.ndarray,
             sigma_src: np.ndarray | None = None):
    """Linear interpolation of a gappy series at new instants.

    Parameters
    ----------
    t_src : (N,) ndarray
        Increasing sample times (seconds).
    x_src : (N,) or (N, k) ndarray
        Samples; NaN marks a gap.
    t_dst : (M,) ndarray
        Where to interpolate.
    sigma_src : same shape as ``x_src``, optional
        Independent per-sample standard deviations, propagated through the interpolation
        weights: ``sigma^2 = (1-u)^2 sigma_i^2 + u^2 sigma_{i+1}^2``.

    Returns
    -------
    x_dst : (M,) or (M, k) ndarray
        NaN outside ``[t_src[0], t_src[-1]]`` and wherever a bracketing sample is a gap.
    sigma_dst : same shape, only when ``sigma_src`` is given.
    """
    t_src = np.asarray(t_src, float)
    x_src = np.asarray(x_src, float)
    if len(t_src) < 2:
        raise ValueError("argument 't_src': at least two samples are needed to interpolate")
    i, u, inside = _bracket(t_src, t_dst)
    if x_src.ndim == 2:
        u = u[:, None]
        inside = inside[:, None]
    x = (1 - u) * x_src[i] + u * x_src[i + 1]
    x = np.where(inside, x, np.nan)
    if sigma_src is None:
        return x
    s2 = (1 - u) ** 2 * np.asarray(sigma_src, float)[i] ** 2 \
        + u ** 2 * np.asarray(sigma_src, float)[i + 1] ** 2
    return x, np.where(inside & np.isfinite(x), np.sqrt(s2), np.nan)


LONG_GAP = 1000
"""Sample intervals: a gap longer than this splits a series into stretches put on a grid
apart (one missing sample between them, not the gap's length: a stray frame numbered 10^9
stays one row)."""


def longest_stretch(t: np.ndarray, dt: float) -> slice:
    """The samples of the longest stretch of ``t`` without a gap over :data:`LONG_GAP`
    intervals ``dt``."""
    edges = np.r_[0, np.flatnonzero(np.diff(t) > LONG_GAP * dt) + 1, len(t)]
    k = int(np.argmax(np.diff(edges)))
    return slice(int(edges[k]), int(edges[k + 1]))


def uniform_time(t: np.ndarray, *, rtol: float = 0.05) -> tuple[float, bool]:
    """``(dt, uniform)``: the median sample interval and whether every interval is within
    ``rtol`` of it."""
    d = np.diff(np.asarray(t, float))
    if len(d) == 0:
        raise ValueError("argument 't': at least two samples are needed")
    dt = float(np.median(d))
    if not dt > 0:
        raise ValueError("argument 't': times must be strictly increasing")
    return dt, bool(np.all(np.abs(d - dt) <= rtol * dt))
