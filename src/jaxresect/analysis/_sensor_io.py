"""Records of an independent position sensor (the seeds' total station): CSV ``time,X,Y,Z``.

``time`` is in seconds on the *sensor's own clock*; ``X, Y, Z`` are metres in the sensor's own
frame (e.g. the total station's local survey axes), of one point on the structure (the prism).
A row with ``X, Y, Z`` all empty is a lost sample (the instrument lost lock); a row with some of
them empty is an error.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._fs import atomic_write_text
from ._csv import read_numeric_csv

__all__ = ["SensorRecord", "read_sensor", "write_sensor"]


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
