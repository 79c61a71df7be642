"""Export of the motion table: CSV (default), NumPy ``.npz`` and MATLAB ``.mat``.

All three hold the same columns (docs/conventions.md; see ``docs/analysis.md`` for each column and
its unit); invalid frames (``status != 0``) have empty cells in CSV and NaN in NPZ / MAT.

* ``.csv``: exactly :func:`jaxresect.io.write_table`.
* ``.npz``: one array per column (``np.load(f)["heave"]``), plus ``columns`` (the names in
  order) and ``units`` (their units, same order).
* ``.mat`` (needs SciPy, the ``mat`` extra): a struct ``motion`` with one column vector per
  column (``motion.heave``), a struct ``units`` with the unit of each (``units.heave = 'm'``),
  and a cell array ``columns`` of the names in order.  MATLAB 5 format (``load`` in MATLAB and
  Octave, ``scipy.io.loadmat``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .fs import atomic_write
from .tables import MOTION_COLUMNS, read_table, write_table

__all__ = ["COLUMN_UNITS", "column_unit", "export_motion", "read_motion", "EXPORT_FORMATS"]

EXPORT_FORMATS = ("csv", "npz", "mat")

COLUMN_UNITS = {
    "frame": "1", "time": "s", "status": "1", "rms_px": "px",
    "rvec_x": "rad", "rvec_y": "rad", "rvec_z": "rad",
    "tvec_x": "m", "tvec_y": "m", "tvec_z": "m",
    "surge": "m", "sway": "m", "heave": "m", "roll": "deg", "pitch": "deg", "yaw": "deg",
    "X0": "m", "Y0": "m", "Z0": "m", "n_points": "1",
}
"""Units of the known columns (``1``: a count, index or code)."""


def column_unit(name: str) -> str:
    """Unit of a motion-table column (``sigma_<c>`` and ``raw_<c>`` have the unit of ``c``;
    ``""`` when unknown)."""
    for prefix in ("raw_", "sigma_"):
        if name.startswith(prefix):
            return column_unit(name[len(prefix):])
    return COLUMN_UNITS.get(name, "")


def _columns(table) -> dict[str, np.ndarray]:
    if isinstance(table, (str, os.PathLike)):
        table = read_table(table)
    if not isinstance(table, dict) or "frame" not in table:
        raise ValueError("argument 'table': expected a motion table (a dict of columns with "
                         "'frame') or the path of motion.csv")
    n = len(table["frame"])
    out = {}
    for k, v in table.items():
        a = np.asarray(v, dtype=float)
        if a.shape != (n,):
            raise ValueError(f"argument 'table': column {k!r} has shape {a.shape}, expected ({n},)")
        out[k] = a
    status = out.get("status")
    if status is not None:  # invalid frames carry no numbers, as in the CSV
        keep = {"frame", "time", "status", "n_points", "bridged"}
        for k in out:
            if k not in keep:
                out[k] = np.where(status == 0, out[k], np.nan)
    names = [c for c in MOTION_COLUMNS if c in out] + [c for c in out if c not in MOTION_COLUMNS]
    return {k: out[k] for k in names}


def _format(path: Path, format: str | None) -> str:
    """``format``, else the suffix of ``path`` (CSV when it is none of :data:`EXPORT_FORMATS`)."""
    fmt = (format or path.suffix.lstrip(".") or "csv").lower()
    if format is None and fmt not in EXPORT_FORMATS:
        fmt = "csv"
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"argument 'format': {format!r} is not one of {', '.join(EXPORT_FORMATS)}")
    return fmt


def export_motion(table, path: str | os.PathLike, format: str | None = None) -> Path:
    """Write a motion table as CSV, NPZ or MAT, atomically.

    Parameters
    ----------
    table
        A dict of ``(F,)`` columns (as :func:`jaxresect.io.read_table` returns) or the path of a
        ``motion.csv``.
    path
        Output file.
    format
        ``"csv"``, ``"npz"`` or ``"mat"``; default from the suffix of ``path`` (CSV when it has
        none of these).
    """
    path = Path(path)
    fmt = _format(path, format)
    cols = _columns(table)
    names = list(cols)
    units = [column_unit(c) for c in names]
    if fmt == "csv":
        return write_table(path, cols)
    if fmt == "npz":
        for reserved in ("columns", "units"):
            if reserved in cols:
                raise ValueError(f"argument 'table': a column may not be named {reserved!r} in "
                                 "NPZ export")

        def write(tmp: Path):
            with open(tmp, "wb") as fh:
                np.savez(fh, columns=np.array(names), units=np.array(units), **cols)

        return atomic_write(path, write)
    try:
        from scipy.io import savemat
    except ImportError:  # pragma: no cover - scipy is installed with the 'mat' extra
        raise ValueError("MATLAB export needs SciPy: pip install 'jaxresect[mat]'") from None
    bad = [c for c in names if not (c.isidentifier() and c[0].isalpha() and len(c) <= 63)]
    if bad:
        raise ValueError(f"argument 'table': column name(s) {', '.join(bad)} are not valid "
                         "MATLAB field names")
    data = {
        "motion": {c: cols[c].reshape(-1, 1) for c in names},
        "units": {c: u for c, u in zip(names, units)},
        "columns": np.array(names, dtype=object).reshape(1, -1),
    }

    def write_mat(tmp: Path):
        with open(tmp, "wb") as fh:
            savemat(fh, data, do_compression=True, oned_as="column")

    return atomic_write(path, write_mat)


def read_motion(path: str | os.PathLike, format: str | None = None) -> dict[str, np.ndarray]:
    """Read a motion table written by :func:`export_motion` (CSV, NPZ or MAT): its columns in
    order, as float arrays (NaN where a frame is invalid), ``frame`` as int.  One-line
    ``ValueError`` naming the file otherwise."""
    path = Path(path)
    fmt = _format(path, format)
    if fmt == "csv":
        cols = read_table(path)
        if "frame" in cols:
            cols["frame"] = cols["frame"].astype(int)
        return cols
    if not path.exists():
        raise ValueError(f"{path}: motion table not found")
    try:
        if fmt == "npz":
            with np.load(path, allow_pickle=False) as z:
                names = [str(c) for c in z["columns"]]
                cols = {c: np.asarray(z[c]) for c in names}
        else:
            try:
                from scipy.io import loadmat
            except ImportError:  # pragma: no cover - scipy is installed with the 'mat' extra
                raise _NeedsScipy("MATLAB import needs SciPy: pip install 'jaxresect[mat]'") \
                    from None
            m = loadmat(path, simplify_cells=True)
            names = [str(c) for c in np.atleast_1d(m["columns"])]
            cols = {c: np.atleast_1d(np.asarray(m["motion"][c], float)) for c in names}
    except _NeedsScipy:
        raise
    except Exception as e:  # noqa: BLE001 - numpy's and scipy's errors of a bad file vary
        raise ValueError(f"{path}: not a motion table in {fmt.upper()} format "
                         f"({type(e).__name__}: {_first_line(e)})") from None
    n = {a.shape for a in cols.values()}
    if len(n) != 1 or len(next(iter(n))) != 1:
        raise ValueError(f"{path}: the columns are not one length")
    if "frame" in cols:
        cols["frame"] = cols["frame"].astype(int)
    return cols


class _NeedsScipy(ValueError):
    pass


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__
