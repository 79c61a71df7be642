"""Reading and writing the project's files (``docs/conventions.md``).

* Targets: CSV ``id,X,Y,Z`` (id is text; metres).
* Observations: CSV ``frame,id,x,y`` (+ optional ``time``, ``quality``, ...); a target not
  visible in a frame has no row there.
* Seeds: CSV ``id,x,y``.
* Poses / motion table: CSV, one row per frame, columns :data:`MOTION_COLUMNS` (+ extras);
  its pose columns (:func:`pose_columns`).
* Residuals: CSV ``frame,id,res_x,res_y,outlier`` (the run directory's ``residuals.csv``).
* Frame times: CSV ``frame,time`` (:func:`read_times_csv`).
* Other instruments' records: a position sensor's ``time,X,Y,Z`` (:class:`SensorRecord`), a
  wave probe's ``time,elevation`` (:class:`WaveRecord`), both on :func:`read_numeric_csv`.

Every reader names the file, the line and the column of the first problem it finds, in one line
(``ValueError``).  Every writer is atomic.
"""

from __future__ import annotations

import csv
import io as _io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._fs import atomic_write_text

__all__ = [
    "DEFAULT_FPS",
    "MOTION_COLUMNS",
    "Observations",
    "read_targets",
    "read_surveyed_targets",
    "read_target_circles",
    "CIRCLE_COLUMNS",
    "SIGMA_COLUMNS",
    "write_targets",
    "read_observations",
    "write_observations",
    "read_seeds",
    "write_seeds",
    "pose_columns",
    "write_table",
    "read_table",
    "read_times_csv",
    "Residuals",
    "read_residuals",
    "write_residuals",
    "csv_rows",
    "csv_number",
    "read_numeric_csv",
    "SensorRecord",
    "read_sensor",
    "write_sensor",
    "WaveRecord",
    "read_wave_record",
    "write_wave_record",
]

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


def _one_line(text: str) -> str:
    """A cell as it can appear in a one-line message (a quoted cell may hold line breaks)."""
    return text if text.isprintable() else repr(text)


def csv_rows(path: Path, required: tuple[str, ...], kind: str):
    """``(header, [(line number, {column: text}), ...])`` of the CSV file ``path`` of ``kind``
    (for messages) with the ``required`` columns; errors name the file (and the line)."""
    if not path.exists():
        raise ValueError(f"{path}: {kind} file not found")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot be read as text ({exc})") from None
    if "\x00" in text:
        raise ValueError(f"{path}: not a text file (contains NUL bytes); expected a CSV "
                         f"{','.join(required)}")
    lines = [ln for ln in text.splitlines()]
    if not any(ln.strip() for ln in lines):
        raise ValueError(f"{path}: empty {kind} file (expected a header {','.join(required)})")
    reader = csv.reader(_io.StringIO(text))
    header = None
    line_no = 0
    for row in reader:
        line_no = reader.line_num
        if row and any(c.strip() for c in row) and not row[0].lstrip().startswith("#"):
            header = [c.strip() for c in row]
            break
    if header is None:
        raise ValueError(f"{path}: no header line (expected {','.join(required)})")
    missing = [c for c in required if c not in header]
    shown = ",".join(_one_line(c) for c in header)
    if missing:
        raise ValueError(f"{path}, line {line_no}: missing column(s) {', '.join(missing)} "
                         f"(header is {shown}; expected {','.join(required)})")
    dup = sorted({_one_line(c) for c in header if header.count(c) > 1})
    if dup:
        raise ValueError(f"{path}, line {line_no}: duplicate column(s) {', '.join(dup)}")
    rows = []
    for row in reader:
        if not row or not any(c.strip() for c in row) or row[0].lstrip().startswith("#"):
            continue
        if len(row) != len(header):
            raise ValueError(f"{path}, line {reader.line_num}: {len(row)} fields, expected "
                             f"{len(header)} ({','.join(header)})")
        rows.append((reader.line_num, dict(zip(header, (c.strip() for c in row)))))
    return header, rows


def csv_number(path, line, col, text, *, integer=False):
    """The finite number (``integer``: the integer) a cell holds; errors name the file, the
    line and the column."""
    try:
        if integer:
            v = float(text)
            if not v.is_integer():
                raise ValueError
            return int(v)
        v = float(text)
    except ValueError:
        want = "an integer" if integer else "a number"
        raise ValueError(f"{path}, line {line}, column {col!r}: {text!r} is not {want}") from None
    if not math.isfinite(v):
        raise ValueError(f"{path}, line {line}, column {col!r}: {text!r} is not finite")
    return v


SIGMA_COLUMNS = ("sX", "sY", "sZ")
"""Optional columns of a targets file: the survey's standard deviations of ``X, Y, Z`` (m)."""


CIRCLE_COLUMNS = ("nX", "nY", "nZ", "radius")
"""Optional columns of a targets file: a circular target's plane normal (structure
coordinates, either side, any length) and its radius (m), for the eccentricity correction
(:mod:`jaxresect.eccentricity`).  All four columns or none; a row with the four cells empty is
a target that is not a circle."""


def read_target_circles(path: str | os.PathLike):
    """The optional ``nX,nY,nZ,radius`` columns of a targets file as
    :class:`~jaxresect.eccentricity.TargetCircles` (in the file's order, NaN rows for targets
    that are not circles), or ``None`` when the file has none.  One-line ``ValueError``
    naming the line and column: some of the columns without the others, a row with some of
    the four cells, a radius not positive, a zero normal."""
    from .eccentricity import TargetCircles

    path = Path(path)
    header, rows = csv_rows(path, ("id", "X", "Y", "Z"), "targets")
    have = [c for c in CIRCLE_COLUMNS if c in header]
    if not have:
        return None
    if len(have) < 4:
        missing = [c for c in CIRCLE_COLUMNS if c not in header]
        raise ValueError(f"{path}: column(s) {', '.join(have)} without {', '.join(missing)} "
                         "(a circular target's normal and radius are nX,nY,nZ,radius, all four "
                         "or none)")
    normals, radii = [], []
    for line, r in rows:
        cells = [r[c] for c in CIRCLE_COLUMNS]
        if not any(cells):
            normals.append([np.nan] * 3)
            radii.append(np.nan)
            continue
        empty = [c for c, v in zip(CIRCLE_COLUMNS, cells) if not v]
        if empty:
            raise ValueError(f"{path}, line {line}, column {empty[0]!r}: empty (give all of "
                             f"nX,nY,nZ,radius for a circular target, or none)")
        n = np.array([csv_number(path, line, c, r[c]) for c in CIRCLE_COLUMNS[:3]])
        rad = csv_number(path, line, "radius", r["radius"])
        if not rad > 0:
            raise ValueError(f"{path}, line {line}, column 'radius': {r['radius']!r} is not a "
                             f"positive radius in metres")
        if not np.linalg.norm(n) > 0:
            raise ValueError(f"{path}, line {line}, column 'nX': the normal (0, 0, 0) has no "
                             f"direction")
        normals.append(n / np.linalg.norm(n))
        radii.append(rad)
    return TargetCircles(normals=np.asarray(normals, float), radii=np.asarray(radii, float))


def read_targets(path: str | os.PathLike) -> tuple[list[str], np.ndarray]:
    """Read a targets file ``id,X,Y,Z[,sX,sY,sZ]``: returns ``(ids, XYZ (n, 3) metres)``."""
    ids, xyz, _ = _read_targets(Path(path))
    return ids, xyz


def read_surveyed_targets(path: str | os.PathLike):
    """:func:`read_targets` with the optional ``sX,sY,sZ`` columns: ``(ids, XYZ, sigmas)``,
    ``sigmas`` ``(n, 3)`` metres or ``None`` when the file has none.  All three or none; each
    value a finite number at least 0 (one-line ``ValueError`` naming the line and column)."""
    return _read_targets(Path(path))


def _read_targets(path: Path):
    header, rows = csv_rows(path, ("id", "X", "Y", "Z"), "targets")
    have = [c for c in SIGMA_COLUMNS if c in header]
    if have and len(have) < 3:
        missing = [c for c in SIGMA_COLUMNS if c not in header]
        raise ValueError(f"{path}: column(s) {', '.join(have)} without {', '.join(missing)} "
                         "(the survey's standard deviations are sX,sY,sZ, all three or none)")
    sig = []
    ids, pts, seen = [], [], {}
    for line, r in rows:
        tid = r["id"]
        if not tid:
            raise ValueError(f"{path}, line {line}, column 'id': empty target id")
        if tid in seen:
            raise ValueError(f"{path}, line {line}, column 'id': duplicate target id {tid!r} "
                             f"(first on line {seen[tid]})")
        seen[tid] = line
        ids.append(tid)
        pts.append([csv_number(path, line, c, r[c]) for c in ("X", "Y", "Z")])
        if have:
            row = []
            for c in SIGMA_COLUMNS:
                if r[c] == "":
                    raise ValueError(f"{path}, line {line}, column {c!r}: empty (give the "
                                     "standard deviation in metres, 0 for an exact target)")
                v = csv_number(path, line, c, r[c])
                if v < 0:
                    raise ValueError(f"{path}, line {line}, column {c!r}: {r[c]!r} is negative "
                                     "(a standard deviation in metres)")
                row.append(v)
            sig.append(row)
    if not ids:
        raise ValueError(f"{path}: no targets (only a header)")
    return ids, np.asarray(pts, dtype=np.float64), \
        (np.asarray(sig, dtype=np.float64) if have else None)


def write_targets(path, ids, xyz, sigmas=None, circles=None) -> Path:
    """Write a targets file ``id,X,Y,Z`` atomically; with ``sigmas (n, 3)`` also ``sX,sY,sZ``,
    with ``circles`` (:class:`~jaxresect.eccentricity.TargetCircles`) ``nX,nY,nZ,radius``
    (empty cells for a target that is not a circle)."""
    xyz = np.asarray(xyz, dtype=float)
    head = "id,X,Y,Z" + (",sX,sY,sZ" if sigmas is not None else "") + \
        (",nX,nY,nZ,radius" if circles is not None else "")
    sg = None if sigmas is None else np.asarray(sigmas, dtype=float)
    out = [head]
    for k, (i, p) in enumerate(zip(ids, xyz)):
        row = f"{i},{p[0]:.9g},{p[1]:.9g},{p[2]:.9g}"
        if sg is not None:
            row += f",{sg[k, 0]:.9g},{sg[k, 1]:.9g},{sg[k, 2]:.9g}"
        if circles is not None:
            nrm, rad = np.asarray(circles.normals[k], float), float(circles.radii[k])
            row += (f",{nrm[0]:.9g},{nrm[1]:.9g},{nrm[2]:.9g},{rad:.9g}"
                    if np.isfinite(rad) and np.all(np.isfinite(nrm)) else ",,,,")
        out.append(row)
    return atomic_write_text(path, "\n".join(out) + "\n")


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
        if tid in seen:
            raise ValueError(f"{path}, line {line}, column 'id': duplicate target id {tid!r} "
                             f"(first on line {seen[tid]})")
        seen[tid] = line
        out_ids.append(tid)
        pts.append([csv_number(path, line, "x", r["x"]), csv_number(path, line, "y", r["y"])])
    if not out_ids:
        raise ValueError(f"{path}: no seeds (only a header)")
    return out_ids, np.asarray(pts, dtype=np.float64)


def write_seeds(path, ids, xy) -> Path:
    """Write a seeds file ``id,x,y`` atomically."""
    xy = np.asarray(xy, dtype=float)
    out = ["id,x,y"] + [f"{i},{p[0]:.3f},{p[1]:.3f}" for i, p in zip(ids, xy)]
    return atomic_write_text(path, "\n".join(out) + "\n")


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    if not math.isfinite(v):
        return ""
    return f"{v:.10g}"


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
            row.append("" if (bad and c not in keep) else _fmt(v))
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
@dataclass(frozen=True)
class Residuals:
    """Reprojection residuals of a run: one row per (frame, target) observation.

    ``frame`` ``(m,)``, ``ids`` ``(m,)`` target ids, ``res`` ``(m, 2)`` pixels (observed minus
    model), ``outlier`` ``(m,)`` bool.
    """

    frame: np.ndarray
    ids: np.ndarray
    res: np.ndarray
    outlier: np.ndarray

    def per_target(self):
        """``(ids, rms_xy (n, 2), norms per target, n_outliers (n,))`` in first-seen order."""
        order = list(dict.fromkeys(self.ids.tolist()))
        rms, norms, nout = [], [], []
        for t in order:
            m = (self.ids == t) & ~self.outlier
            r = self.res[m]
            rms.append(np.sqrt(np.mean(r ** 2, axis=0)) if len(r) else [np.nan, np.nan])
            norms.append(np.hypot(r[:, 0], r[:, 1]))
            nout.append(int(((self.ids == t) & self.outlier).sum()))
        return order, np.asarray(rms, float).reshape(-1, 2), norms, np.asarray(nout)


def _flag(path, line, text: str) -> bool:
    v = text.strip().lower()
    if v in ("true", "yes"):
        return True
    if v in ("false", "no"):
        return False
    try:
        return float(v) != 0
    except ValueError:
        raise ValueError(f"{path}, line {line}, column 'outlier': {text!r} is not 0/1") from None


def read_residuals(path: str | os.PathLike) -> Residuals:
    """Read ``residuals.csv`` (``frame,id,res_x,res_y[,outlier]``); errors name file, line and
    column."""
    path = Path(path)
    header, rows = csv_rows(path, ("frame", "id", "res_x", "res_y"), "residuals")
    n = len(rows)
    frame = np.zeros(n, int)
    ids = np.empty(n, dtype=object)
    res = np.full((n, 2), np.nan)
    out = np.zeros(n, bool)
    for i, (line, r) in enumerate(rows):
        frame[i] = csv_number(path, line, "frame", r["frame"], integer=True)
        ids[i] = r["id"]
        for j, c in enumerate(("res_x", "res_y")):
            if r[c] != "":
                res[i, j] = csv_number(path, line, c, r[c])
        if "outlier" in r and r["outlier"] != "":
            out[i] = _flag(path, line, r["outlier"])
    ok = np.isfinite(res).all(1)
    return Residuals(frame=frame[ok], ids=ids[ok].astype(str), res=res[ok], outlier=out[ok])


def write_residuals(path, frames, ids, residuals, outliers):
    """Write ``frame,id,res_x,res_y,outlier`` for every visible target-frame, atomically."""
    res = np.asarray(residuals, float)
    out = np.asarray(outliers, bool)
    lines = ["frame,id,res_x,res_y,outlier"]
    for fi, fr in enumerate(np.asarray(frames)):
        for j, tid in enumerate(ids):
            dx, dy = res[fi, j]
            if np.isfinite(dx) and np.isfinite(dy):
                lines.append(f"{int(fr)},{tid},{dx:.5f},{dy:.5f},{int(out[fi, j])}")
    return atomic_write_text(path, "\n".join(lines) + "\n")


# ------------------------------------------------ other instruments' records (analysis/)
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
