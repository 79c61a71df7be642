"""The simulator's own records (``jaxresect simulate``): ``hidden.csv``, one row
``frame,id,reason`` for every target-frame that is not visible (``reason``: why, in lower case:
``occluded``, ``outside``, ``behind``, ...), and ``scene.json``, the scene's metadata (fps,
reference point, rest pose, motion, render options, occluders)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._csv import csv_number, csv_rows
from .fs import atomic_write_text
from .json import read_json_object, write_json

HIDDEN_COLUMNS = ("frame", "id", "reason")


@dataclass(frozen=True)
class Hidden:
    """``hidden.csv``: the target-frames that are not visible, one entry each."""

    frames: np.ndarray
    """``(m,)`` int frame numbers."""
    ids: list[str]
    reasons: list[str]


def write_hidden(path: str | os.PathLike, frames, ids, reasons) -> Path:
    """Write ``hidden.csv`` (``frame,id,reason``), atomically."""
    lines = [",".join(HIDDEN_COLUMNS)]
    lines += [f"{int(k)},{i},{r}" for k, i, r in zip(frames, ids, reasons)]
    return atomic_write_text(path, "\n".join(lines) + "\n")


def read_hidden(path: str | os.PathLike) -> Hidden:
    """Read ``hidden.csv``; one-line errors name the file, line and column."""
    path = Path(path)
    frames, ids, reasons = [], [], []
    _, rows = csv_rows(path, HIDDEN_COLUMNS, "hidden-targets")
    for line, row in rows:
        frames.append(csv_number(path, line, "frame", row["frame"], integer=True))
        for col, into in (("id", ids), ("reason", reasons)):
            text = row[col]   # csv_rows strips the cells
            if not text:
                raise ValueError(f"{path}, line {line}, column {col!r}: empty")
            into.append(text)
    return Hidden(frames=np.asarray(frames, int), ids=ids, reasons=reasons)


def write_scene(path: str | os.PathLike, metadata: dict) -> Path:
    """Write ``scene.json`` (:meth:`jaxresect.synthetic.Simulation.metadata`), atomically."""
    return write_json(path, metadata)


def read_scene(path: str | os.PathLike) -> dict:
    """Read ``scene.json``: a JSON object with at least ``fps`` and ``n_frames``."""
    return read_json_object(path, "scene file", ("fps", "n_frames"))
