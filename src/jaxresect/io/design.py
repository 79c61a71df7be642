"""The design study's records (``jaxresect design``): ``sigmas.csv``, one row per layout and
pose (``layout,pose``, the pose's offsets ``surge..yaw``, ``n_visible``, the predicted
``sigma_<dof>`` of the 6DOF and ``sigma_<parameter>`` of the adjustment's parameters, angles in
degrees), and ``design.json``, the study's summary."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ._csv import csv_number, csv_rows
from .fs import atomic_write_text
from .json import read_json_object, write_json

TEXT_COLUMNS = ("layout",)
"""The columns of ``sigmas.csv`` that hold text (the others are numbers)."""


def write_sigmas(path: str | os.PathLike, rows: list[dict]) -> Path:
    """Write ``sigmas.csv`` from one dict per row (the same keys in every row, in order),
    atomically."""
    if not rows:
        raise ValueError("argument 'rows': no rows to write")
    keys = list(rows[0])
    lines = [",".join(keys)]
    for r in rows:
        lines.append(",".join(str(r[k]) if k in TEXT_COLUMNS else _cell(r[k]) for k in keys))
    return atomic_write_text(path, "\n".join(lines) + "\n")


def _cell(v) -> str:
    """A number of ``sigmas.csv``: an int as is, a float to 10 digits, ``inf`` for a sigma of
    an unobservable direction (a singular pose) and ``nan`` kept as written."""
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(int(v))
    return f"{float(v):.10g}"


def read_sigmas(path: str | os.PathLike) -> dict[str, np.ndarray | list[str]]:
    """Read ``sigmas.csv``: its columns by name (``layout`` a list of text, the others float
    arrays; ``inf``, ``nan`` and an empty cell (NaN) are read as written)."""
    path = Path(path)
    header, rows = csv_rows(path, ("layout", "pose"), "design sigmas")
    cols: dict[str, list] = {c: [] for c in header}
    for line, row in rows:
        for c in header:
            text = row[c]
            if c in TEXT_COLUMNS:
                cols[c].append(text)
            else:
                cols[c].append(csv_number(path, line, c, text, finite=False) if text
                               else np.nan)
    return {c: (v if c in TEXT_COLUMNS else np.asarray(v, float)) for c, v in cols.items()}


def write_design_summary(path: str | os.PathLike, summary: dict) -> Path:
    """Write ``design.json``, atomically (``null`` where a number is not finite)."""
    return write_json(path, summary)


def read_design_summary(path: str | os.PathLike) -> dict:
    """Read ``design.json`` (a JSON object)."""
    return read_json_object(path, "design summary")
