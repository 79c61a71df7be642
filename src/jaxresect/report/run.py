"""A run directory as the report reads it, :class:`RunData` (:func:`load_run`)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, replace
from pathlib import Path

from .. import io as _io
from ..analysis import MotionSeries, has_raw, motion_series

__all__ = ["RunData", "load_run"]


@dataclass(frozen=True)
class RunData:
    """The contents of a run directory (see :mod:`jaxresect.report`)."""

    run_dir: Path
    """The run directory."""
    table: dict
    """``motion.csv``, column name -> values."""
    series: MotionSeries
    """The 6DOF of the table (smoothed when the run was smoothed)."""
    raw: MotionSeries | None
    """The per-frame (unsmoothed) 6DOF of the ``raw_*`` columns; ``None`` without them."""
    summary: dict
    """``summary.json`` (empty without one)."""
    residuals: _io.Residuals | None
    """``residuals.csv``; ``None`` without one."""
    overlay: Path | None
    """``overlay.png`` (the tracking contact sheet); ``None`` without one."""

    def windowed(self, window: tuple[float | None, float | None] | None) -> RunData:
        """The run with its series cut to ``window`` (``(t_start, t_end)`` s; ``None``: whole);
        the table, the residuals and the rest stay whole."""
        if window is None:
            return self
        return replace(self, series=self.series.window(*window),
                       raw=self.raw.window(*window) if self.raw is not None else None)


def load_run(run_dir: str | os.PathLike, *, fps: float | None = None) -> RunData:
    """Read a run directory; ``motion.csv`` is required, the rest optional."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ValueError(f"{run_dir}: run directory not found")
    motion = run_dir / "motion.csv"
    if not motion.exists():
        raise ValueError(f"{run_dir}: no motion.csv (is this a run directory of 'jaxresect run'?)")
    summary = {}
    sj = run_dir / "summary.json"
    if sj.exists():
        try:
            summary = json.loads(sj.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"{sj}: not valid JSON ({exc})") from None
        if not isinstance(summary, dict):
            raise ValueError(f"{sj}: expected a JSON object")
    if fps is None and isinstance(summary.get("fps"), (int, float)):
        fps = float(summary["fps"])
    table = _io.read_table(motion)
    if len(table["frame"]) == 0:
        raise ValueError(f"{motion}: no rows (only a header); nothing to report")
    series = motion_series(table, fps=fps, name=str(motion))
    raw = motion_series(table, raw=True, fps=fps, name=str(motion)) if has_raw(table) else None
    rp = run_dir / "residuals.csv"
    residuals = _io.read_residuals(rp) if rp.exists() else None
    ov = run_dir / "overlay.png"
    return RunData(run_dir=run_dir, table=table, series=series, raw=raw, summary=summary,
                   residuals=residuals, overlay=ov if ov.exists() else None)
