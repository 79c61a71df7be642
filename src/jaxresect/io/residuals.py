"""Residuals: CSV ``frame,id,res_x,res_y,outlier`` (the run directory's ``residuals.csv``)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._csv import csv_number, csv_rows
from .fs import atomic_write_text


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
