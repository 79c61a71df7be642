"""Observations: CSV ``frame,id,x,y`` (+ optional ``time``, ``quality``, ...), a target not
visible in a frame having no row there; seeds: CSV ``id,x,y``."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._csv import csv_number, csv_rows, unique_id
from .fs import atomic_write_text

MAX_FRAME = 2**53
"""The largest frame number the readers accept (exactly representable as a float)."""

FILL_GAPS_UP_TO = 10_000
"""Frames missing between observed ones are given empty rows (so the smoother sees a regular
grid and bridges them) as long as that adds at most ``max(n_frames, FILL_GAPS_UP_TO)`` rows;
beyond that the observations stay sparse and a gap costs nothing."""


@dataclass
class Observations:
    """Observations as arrays in the order of a target list, one row per stored frame.

    Only frames that exist are stored: ``frames`` holds their (increasing) video frame numbers,
    so a stray frame number of 10^9 costs one row, not 10^9.  Short gaps are filled with empty
    rows by :func:`read_observations` (see :data:`FILL_GAPS_UP_TO`); :meth:`gaps` lists the
    ones that are not.

    Attributes:
        frames: ``(F,)`` increasing frame numbers (int64) of the rows.
        ids: the target ids (columns of ``xy``).
        xy: ``(F, n, 2)`` pixels; NaN where a target has no row in that frame.
        time: ``(F,)`` seconds from the ``time`` column, or ``None`` when the file has none
            (NaN for frames without rows).
        extra: other numeric columns as ``(F, n)`` arrays (e.g. ``quality``).
        lines: ``(F,)`` the file line of each frame's first row (0 for filled rows), or
            ``None``; used to name the line in errors.
        path: the file read, or ``None``.
    """

    frames: np.ndarray
    ids: list[str]
    xy: np.ndarray
    time: np.ndarray | None = None
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    lines: np.ndarray | None = None
    path: str | None = None

    @property
    def visible(self) -> np.ndarray:
        return np.isfinite(self.xy).all(-1)

    def row_of(self, frame: int | None) -> int | None:
        """The row of video frame ``frame`` (``None`` stays ``None``): the ``--reference``
        option's frame number as an index."""
        if frame is None:
            return None
        idx = np.flatnonzero(self.frames == frame)
        if idx.size == 0:
            raise ValueError(f"argument --reference: frame {frame} is not in the observations "
                             f"(frames {self.frames[0]}..{self.frames[-1]})")
        return int(idx[0])

    def gaps(self) -> list[tuple[int, int]]:
        """``(row, missing)`` for every place where ``frames`` jumps: ``missing`` frames are
        absent between row ``row - 1`` and row ``row``."""
        step = np.diff(self.frames)
        where = np.flatnonzero(step > 1)
        return [(int(i + 1), int(step[i] - 1)) for i in where]

    def times(self, fps: float) -> np.ndarray:
        """``(F,)`` seconds per frame: the ``time`` column, frames without a time stamp
        interpolated between the others (extrapolated at ``fps`` beyond them); ``frames / fps``
        when the file has no (finite) time stamps."""
        if self.time is None or not np.isfinite(self.time).any():
            return self.frames / fps
        ok = np.isfinite(self.time)
        if ok.all():
            return self.time
        # between time stamps: interpolated; before the first and after the last: from the
        # nearest one at the frame rate
        f, t = self.frames[ok], self.time[ok]
        out = np.interp(self.frames, f, t)
        before, after = self.frames < f[0], self.frames > f[-1]
        out[before] = t[0] + (self.frames[before] - f[0]) / fps
        out[after] = t[-1] + (self.frames[after] - f[-1]) / fps
        return out


def _frame_number(path, line, text) -> int:
    fr = csv_number(path, line, "frame", text, integer=True)
    if fr < 0:
        raise ValueError(f"{path}, line {line}, column 'frame': negative frame {fr}")
    if fr > MAX_FRAME:
        raise ValueError(f"{path}, line {line}, column 'frame': frame number {text!r} is too "
                         f"large (at most 2^53)")
    return fr


def read_observations(path: str | os.PathLike, ids: list[str] | None = None,
                      targets_path: str | os.PathLike | None = None,
                      fill_gaps: bool = True) -> Observations:
    """Read an observations file ``frame,id,x,y[,time,...]``.

    ``ids`` (from the targets file, named by ``targets_path`` in errors) fixes the column order;
    a row whose id is not among them is an error.  Without ``ids`` the targets are those in the
    file, in order of first appearance.  Memory is proportional to the frames present: missing
    frames get empty rows only when ``fill_gaps`` and that stays cheap
    (:data:`FILL_GAPS_UP_TO`).  A ``time`` column must increase with the frame number.
    """
    path = Path(path)
    header, rows = csv_rows(path, ("frame", "id", "x", "y"), "observations")
    if not rows:
        raise ValueError(f"{path}: no observations (only a header)")
    known = None if ids is None else {t: j for j, t in enumerate(ids)}
    order: dict[str, int] = {} if known is None else dict(known)
    extra_cols = [c for c in header if c not in ("frame", "id", "x", "y", "time")]
    recs = []
    seen: dict[tuple[int, str], int] = {}
    times: dict[int, tuple[float, int]] = {}
    first_line: dict[int, int] = {}
    for line, r in rows:
        fr = _frame_number(path, line, r["frame"])
        first_line.setdefault(fr, line)
        tid = r["id"]
        if known is not None and tid not in known:
            src = f" (not in {targets_path})" if targets_path else ""
            raise ValueError(f"{path}, line {line}, column 'id': unknown target id {tid!r}{src}")
        if known is None and tid not in order:
            order[tid] = len(order)
        key = (fr, tid)
        if key in seen:
            raise ValueError(f"{path}, line {line}: duplicate observation of target {tid!r} in "
                             f"frame {fr} (first on line {seen[key]})")
        seen[key] = line
        x = csv_number(path, line, "x", r["x"])
        y = csv_number(path, line, "y", r["y"])
        if "time" in r and r["time"] != "":
            t = csv_number(path, line, "time", r["time"])
            t0, l0 = times.setdefault(fr, (t, line))
            if abs(t - t0) > 1e-9 * max(1.0, abs(t0)):
                raise ValueError(f"{path}, line {line}, column 'time': {r['time']!r} differs from "
                                 f"frame {fr}'s time {t0:g} on line {l0}")
        ex = {}
        for c in extra_cols:
            if r[c] != "":
                try:
                    ex[c] = float(r[c])
                except ValueError:
                    ex[c] = math.nan
        recs.append((fr, order[tid], x, y, ex))
    ids_out = list(ids) if ids is not None else list(order)
    present = np.array(sorted(first_line), dtype=np.int64)
    _check_time_increases(path, present, times)
    span = int(present[-1] - present[0]) + 1
    if fill_gaps and span - len(present) <= max(len(present), FILL_GAPS_UP_TO):
        frames = np.arange(present[0], present[-1] + 1, dtype=np.int64)
    else:
        frames = present
    row = {int(f): i for i, f in enumerate(frames)} if frames is present else None
    f0 = int(frames[0])

    def index(fr):
        return fr - f0 if row is None else row[fr]

    n = len(ids_out)
    xy = np.full((len(frames), n, 2), np.nan)
    extra = {c: np.full((len(frames), n), np.nan) for c in extra_cols}
    for fr, j, x, y, ex in recs:
        i = index(fr)
        xy[i, j] = (x, y)
        for c, v in ex.items():
            extra[c][i, j] = v
    extra = {c: a for c, a in extra.items() if np.isfinite(a).any()}
    time = None
    if times:
        time = np.full(len(frames), np.nan)
        for fr, (t, _) in times.items():
            time[index(fr)] = t
    lines = np.zeros(len(frames), dtype=np.int64)
    for fr, ln in first_line.items():
        lines[index(fr)] = ln
    return Observations(frames=frames, ids=ids_out, xy=xy, time=time, extra=extra,
                        lines=lines, path=str(path))


def _check_time_increases(path, frames, times):
    """The time stamps must increase strictly with the frame number."""
    stamped = [(int(f), *times[int(f)]) for f in frames if int(f) in times]
    for (f0, t0, l0), (f1, t1, l1) in zip(stamped, stamped[1:]):
        if not t1 > t0:
            how = "the same as" if t1 == t0 else "earlier than"
            raise ValueError(f"{path}, line {l1}, column 'time': frame {f1}'s time {t1:g} is "
                             f"{how} frame {f0}'s ({t0:g}, line {l0}); the time column must "
                             f"increase with the frame number")


def write_observations(path, frames, ids, xy, time=None, extra: dict | None = None) -> Path:
    """Write an observations file: one row per visible (finite) target and frame, atomically.

    ``xy`` is ``(F, n, 2)``; ``time`` ``(F,)`` seconds; ``extra`` maps a column name to an
    ``(F, n)`` array (e.g. ``quality``).
    """
    xy = np.asarray(xy, dtype=float)
    extra = extra or {}
    cols = ["frame", "id", "x", "y"] + (["time"] if time is not None else []) + list(extra)
    out = [",".join(cols)]
    for fi, fr in enumerate(np.asarray(frames)):
        for j, tid in enumerate(ids):
            x, y = xy[fi, j]
            if not (np.isfinite(x) and np.isfinite(y)):
                continue
            row = [str(int(fr)), str(tid), f"{x:.4f}", f"{y:.4f}"]
            if time is not None:
                row.append(f"{float(time[fi]):.6f}")
            row += [f"{float(extra[c][fi, j]):.4g}" for c in extra]
            out.append(",".join(row))
    return atomic_write_text(path, "\n".join(out) + "\n")


def read_seeds(path: str | os.PathLike, ids: list[str] | None = None,
               targets_path=None) -> tuple[list[str], np.ndarray]:
    """Read a seeds file ``id,x,y`` (first-frame clicks): returns ``(ids, xy (k, 2))``."""
    path = Path(path)
    _, rows = csv_rows(path, ("id", "x", "y"), "seeds")
    out_ids, pts, seen = [], [], {}
    known = None if ids is None else set(ids)
    for line, r in rows:
        tid = r["id"]
        if known is not None and tid not in known:
            src = f" (not in {targets_path})" if targets_path else ""
            raise ValueError(f"{path}, line {line}, column 'id': unknown target id {tid!r}{src}")
        out_ids.append(unique_id(path, line, tid, seen))
        pts.append([csv_number(path, line, "x", r["x"]), csv_number(path, line, "y", r["y"])])
    if not out_ids:
        raise ValueError(f"{path}: no seeds (only a header)")
    return out_ids, np.asarray(pts, dtype=np.float64)


def write_seeds(path, ids, xy) -> Path:
    """Write a seeds file ``id,x,y`` atomically."""
    xy = np.asarray(xy, dtype=float)
    out = ["id,x,y"] + [f"{i},{p[0]:.3f},{p[1]:.3f}" for i, p in zip(ids, xy)]
    return atomic_write_text(path, "\n".join(out) + "\n")
