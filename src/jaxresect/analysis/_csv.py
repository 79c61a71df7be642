"""Reading the numeric CSV records of other instruments (wave probes, total stations).

Built on the project's CSV reader (:mod:`jaxresect.io`), so that every problem is one line
naming the file, the line and the column.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import io as _io

__all__ = ["read_numeric_csv"]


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
    _, rows = _io.csv_rows(path, required, kind)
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
        t = _io.csv_number(path, line, tcol, r[tcol])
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
                out[c][i] = _io.csv_number(path, line, c, r[c])
    if len(rows) < min_rows:
        raise ValueError(f"{path}: {len(rows)} data row(s); a {kind} record needs at least "
                         f"{min_rows}")
    n_ok = int(np.isfinite(np.stack([out[c] for c in required], 1)).all(1).sum())
    if n_ok < min_rows:
        raise ValueError(f"{path}: only {n_ok} complete row(s); a {kind} record needs at least "
                         f"{min_rows}")
    out["_line"] = lines
    return out
