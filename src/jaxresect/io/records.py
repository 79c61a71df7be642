"""Other instruments' records: a position sensor's ``time,X,Y,Z`` (:class:`SensorRecord`), a
wave probe's ``time,elevation`` (:class:`WaveRecord`), both on :func:`read_numeric_csv`."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._csv import csv_number, csv_rows
from .fs import atomic_write_text


def read_numeric_csv(path, required: tuple[str, ...], kind: str, *,
                     optional: tuple[str, ...] = (), min_rows: int = 2):
    """Read the numeric columns ``required`` (+ ``optional`` ones when present) of a CSV file.

    The first of ``required`` is the time column: it must be a number on every row and strictly
    increasing.  Any other cell may be empty (NaN: the instrument lost the target), but a row
    must give all of its ``required`` values or none of them.

    Returns
    -------
    dict
        Column name -> ``(N,)`` float array, plus ``"_line"``: the line number of each row.

    Raises
    ------
    ValueError
        ``"<file>, line <n>, column '<c>': ..."`` for the first problem.
    """
    path = Path(path)
    _, rows = csv_rows(path, required, kind)
    header_cols = list(required) + [c for c in optional if rows and c in rows[0][1]]
    out = {c: np.full(len(rows), np.nan) for c in header_cols}
    lines = np.zeros(len(rows), dtype=int)
    tcol = required[0]
    prev_t, prev_line = -math.inf, 0
    for i, (line, r) in enumerate(rows):
        lines[i] = line
        if r[tcol] == "":
            raise ValueError(f"{path}, line {line}, column {tcol!r}: empty (every row needs a "
                             "time)")
        t = csv_number(path, line, tcol, r[tcol])
        if t <= prev_t:
            raise ValueError(f"{path}, line {line}, column {tcol!r}: time {r[tcol]} is not after "
                             f"the previous row's (line {prev_line}); times must increase")
        prev_t, prev_line = t, line
        out[tcol][i] = t
        vals = [c for c in required[1:]]
        empty = [c for c in vals if r[c] == ""]
        if empty and len(empty) != len(vals):
            raise ValueError(f"{path}, line {line}, column {empty[0]!r}: empty while "
                             f"{', '.join(c for c in vals if c not in empty)} are given (leave "
                             "all empty for a lost sample)")
        for c in header_cols[1:]:
            if r[c] != "":
                out[c][i] = csv_number(path, line, c, r[c])
    if len(rows) < min_rows:
        raise ValueError(f"{path}: {len(rows)} data row(s); a {kind} record needs at least "
                         f"{min_rows}")
    n_ok = int(np.isfinite(np.stack([out[c] for c in required], 1)).all(1).sum())
    if n_ok < min_rows:
        raise ValueError(f"{path}: only {n_ok} complete row(s); a {kind} record needs at least "
                         f"{min_rows}")
    out["_line"] = lines
    return out


# a position sensor (the seeds' total station): time,X,Y,Z -- ``time`` in seconds on the
# sensor's own clock, ``X, Y, Z`` metres in the sensor's own frame (e.g. the total station's
# local survey axes), of one point on the structure (the prism); a row with X, Y, Z all empty
# is a lost sample (the instrument lost lock), one with some of them empty an error
@dataclass(frozen=True)
class SensorRecord:
    """A sensor record: ``time`` ``(N,)`` s (sensor clock), ``xyz`` ``(N, 3)`` m (sensor frame;
    NaN rows are lost samples) and the file it came from."""

    time: np.ndarray
    xyz: np.ndarray
    path: str | None = None

    @property
    def rate(self) -> float:
        """Median sampling rate (Hz)."""
        return float(1.0 / np.median(np.diff(self.time)))

    @property
    def name(self) -> str:
        return self.path or "sensor record"


def read_sensor(path: str | os.PathLike) -> SensorRecord:
    """Read a total-station CSV ``time,X,Y,Z`` (seconds on its clock, metres in its frame).

    Raises
    ------
    ValueError
        One line naming the file, the line and the column: a missing column, a cell that is not
        a number, a partly empty row, times that do not increase, fewer than 8 complete rows.
    """
    cols = read_numeric_csv(path, ("time", "X", "Y", "Z"), "total-station", min_rows=8)
    return SensorRecord(time=cols["time"], xyz=np.stack([cols["X"], cols["Y"], cols["Z"]], 1),
                        path=str(path))


def write_sensor(path: str | os.PathLike, time, xyz) -> Path:
    """Write a sensor record CSV ``time,X,Y,Z`` atomically (a NaN row becomes empty cells).

    Times are written to the microsecond and positions to the micrometre.
    """
    time = np.asarray(time, float)
    xyz = np.asarray(xyz, float)
    if xyz.shape != (len(time), 3):
        raise ValueError(f"argument 'xyz': expected shape ({len(time)}, 3), got {xyz.shape}")
    lines = ["time,X,Y,Z"]
    for t, p in zip(time, xyz):
        cells = ",".join(f"{v:.6f}" for v in p) if np.all(np.isfinite(p)) else ",,"
        lines.append(f"{t:.6f},{cells}")
    return atomic_write_text(path, "\n".join(lines) + "\n")


# a wave probe: time,elevation (seconds on the video's clock, metres)
@dataclass(frozen=True)
class WaveRecord:
    """A wave-elevation record: ``time`` (s, video clock) and ``elevation`` (m; NaN gaps)."""

    time: np.ndarray
    elevation: np.ndarray
    path: str | None = None


def read_wave_record(path: str | os.PathLike) -> WaveRecord:
    """Read a wave record CSV ``time,elevation`` (seconds, metres).

    Raises ``ValueError`` naming the file, line and column of the first problem (missing column,
    a cell that is not a number, times that do not increase, fewer than 8 rows).
    """
    cols = read_numeric_csv(path, ("time", "elevation"), "wave record", min_rows=8)
    return WaveRecord(time=cols["time"], elevation=cols["elevation"], path=str(path))


def write_wave_record(path: str | os.PathLike, time, elevation) -> Path:
    """Write a wave record CSV ``time,elevation`` atomically (NaN elevation -> empty cell)."""
    lines = ["time,elevation"]
    for t, e in zip(np.asarray(time, float), np.asarray(elevation, float)):
        lines.append(f"{t:.6f}," + (f"{e:.7g}" if np.isfinite(e) else ""))
    return atomic_write_text(path, "\n".join(lines) + "\n")
