"""The poses / motion table: CSV, one row per frame, columns :data:`MOTION_COLUMNS` (+ extras),
its pose columns (:func:`pose_columns`); frame times: CSV ``frame,time``."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ._csv import csv_cell, csv_number, csv_rows
from .fs import atomic_write_text

DEFAULT_FPS = 29.97
"""The frame rate assumed when neither the file (a ``time`` column, the container) nor the user
(``--fps``) gives one: NTSC video's 30000/1001 frames/s, rounded."""

MOTION_COLUMNS = (
    "frame", "time", "status", "rms_px",
    "rvec_x", "rvec_y", "rvec_z", "tvec_x", "tvec_y", "tvec_z",
    "surge", "sway", "heave", "roll", "pitch", "yaw",
    "sigma_surge", "sigma_sway", "sigma_heave", "sigma_roll", "sigma_pitch", "sigma_yaw",
)
"""The leading columns of the poses / motion table, in order."""


def pose_columns(status, rms_px, rvecs, tvecs, sixdof: dict[str, np.ndarray], *,
                 hide_invalid: bool = False) -> dict[str, np.ndarray]:
    """The leading columns of the motion table after ``frame, time`` (:data:`MOTION_COLUMNS`):
    ``status, rms_px, rvec_*, tvec_*`` from the per-frame arrays, then the 6DOF and its sigmas
    (``sixdof``, :meth:`jaxresect.motion.Motion.columns`).  ``hide_invalid``: the pose is NaN
    where ``status`` is not 0."""
    status = np.asarray(status).astype(int)
    rvecs, tvecs = np.asarray(rvecs, float), np.asarray(tvecs, float)
    if hide_invalid:
        rvecs = np.where(status[:, None] == 0, rvecs, np.nan)
        tvecs = np.where(status[:, None] == 0, tvecs, np.nan)
    cols = {"status": status, "rms_px": np.asarray(rms_px)}
    cols.update({f"rvec_{c}": rvecs[:, i] for i, c in enumerate("xyz")})
    cols.update({f"tvec_{c}": tvecs[:, i] for i, c in enumerate("xyz")})
    cols.update(sixdof)
    return cols


def write_table(path, columns: dict[str, np.ndarray], order: tuple[str, ...] = MOTION_COLUMNS,
                status_key: str = "status") -> Path:
    """Write a per-frame table atomically: ``order`` first, then any other columns.

    Rows with non-zero ``status`` have every column but ``frame``, ``time`` and ``status`` (and
    integer bookkeeping such as ``n_points``) left empty, as docs/conventions.md requires.
    """
    names = [c for c in order if c in columns] + [c for c in columns if c not in order]
    n = len(next(iter(columns.values())))
    for c in names:
        if len(columns[c]) != n:
            raise ValueError(f"write_table: column {c!r} has {len(columns[c])} rows, expected {n}")
    keep = {"frame", "time", status_key, "n_points", "bridged"}
    status = np.asarray(columns.get(status_key, np.zeros(n, int)))
    out = [",".join(names)]
    for i in range(n):
        bad = int(status[i]) != 0
        row = []
        for c in names:
            v = columns[c][i]
            row.append("" if (bad and c not in keep) else csv_cell(v))
        out.append(",".join(row))
    return atomic_write_text(path, "\n".join(out) + "\n")


def read_table(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a per-frame table (e.g. ``motion.csv``) into float arrays (empty cells are NaN)."""
    path = Path(path)
    header, rows = csv_rows(path, ("frame",), "table")
    out = {c: np.full(len(rows), np.nan) for c in header}
    for i, (line, r) in enumerate(rows):
        for c in header:
            if r[c] != "":
                out[c][i] = csv_number(path, line, c, r[c])
    return out


def read_times_csv(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """``(frames, times)`` from a CSV file with columns ``frame,time`` (0-based frame index,
    seconds), sorted by frame.  One-line ``ValueError`` naming the file, line and column on
    bad input (missing column, non-number, duplicate frame, times not increasing with
    frame)."""
    path = Path(path)
    if path.exists() and not path.is_file():
        raise ValueError(f"{path}: not a file (expected a times CSV frame,time)")
    _, rows = csv_rows(path, ("frame", "time"), "times")
    frames, times, lines = [], [], []
    for line, r in rows:
        f = csv_number(path, line, "frame", r["frame"], integer=True)
        if f < 0:
            raise ValueError(f"{path}, line {line}, column 'frame': {f} is negative")
        frames.append(f)
        times.append(csv_number(path, line, "time", r["time"]))
        lines.append(line)
    if not frames:
        raise ValueError(f"{path}: no rows after the header")
    frames_a, times_a = np.asarray(frames), np.asarray(times, float)
    order = np.argsort(frames_a, kind="stable")
    frames_a, times_a, lines_a = frames_a[order], times_a[order], np.asarray(lines)[order]
    dup = np.flatnonzero(np.diff(frames_a) == 0)
    if dup.size:
        i = dup[0]
        raise ValueError(f"{path}, line {lines_a[i + 1]}, column 'frame': frame "
                         f"{int(frames_a[i])} appears more than once (also on line "
                         f"{lines_a[i]})")
    back = np.flatnonzero(np.diff(times_a) < 0)
    if back.size:
        i = back[0]
        raise ValueError(f"{path}, line {lines_a[i + 1]}, column 'time': time goes backwards at "
                         f"frame {int(frames_a[i + 1])} ({times_a[i + 1]:g} s, after "
                         f"{times_a[i]:g} s for frame {int(frames_a[i])} on line {lines_a[i]})")
    return frames_a, times_a


# ------------------------------------------------------------------------ residuals.csv
