"""The CSV layer every reader and writer of :mod:`jaxresect.io` uses: rows with their line
numbers checked against the required columns, cells parsed with one-line errors naming the
file, the line and the column, numbers written with enough digits to read back exactly."""

from __future__ import annotations

import csv
import io as _io
import math
from pathlib import Path

import numpy as np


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
    for row in _checked(reader, path):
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
    for row in _checked(reader, path):
        if not row or not any(c.strip() for c in row) or row[0].lstrip().startswith("#"):
            continue
        if len(row) != len(header):
            raise ValueError(f"{path}, line {reader.line_num}: {len(row)} fields, expected "
                             f"{len(header)} ({','.join(header)})")
        rows.append((reader.line_num, dict(zip(header, (c.strip() for c in row)))))
    return header, rows


def _checked(reader, path):
    """The rows of ``reader``; the csv module's own errors (a cell over its field limit of
    131,072 characters) as one line naming the file and the line."""
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            raise ValueError(f"{path}, line {reader.line_num}: not a CSV row ({exc})") from None
        yield row


def csv_number(path, line, col, text, *, integer=False, finite=True):
    """The finite number (``integer``: the integer; ``finite=False``: also ``inf``/``nan``) a
    cell holds; errors name the file, the line and the column."""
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
    if finite and not math.isfinite(v):
        raise ValueError(f"{path}, line {line}, column {col!r}: {text!r} is not finite")
    return v


def csv_cell(v) -> str:
    """A number as a CSV cell: an int as is, a float to 10 significant digits, empty for
    ``None`` or a number that is not finite."""
    if v is None:
        return ""
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    if not math.isfinite(v):
        return ""
    return f"{v:.10g}"


def unique_id(path, line: int, tid: str, seen: dict[str, int]) -> str:
    """``tid``, recorded in ``seen`` (id -> line); a one-line error when it is empty or was
    seen on an earlier line."""
    if not tid:
        raise ValueError(f"{path}, line {line}, column 'id': empty target id")
    if tid in seen:
        raise ValueError(f"{path}, line {line}, column 'id': duplicate target id {tid!r} "
                         f"(first on line {seen[tid]})")
    seen[tid] = line
    return tid
