"""Progress bars for long work (rich), quiet when disabled or not on a terminal, and the one
progress callback every long call takes (:data:`Progress`)."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.progress import Progress as _Bars

Progress = Callable[[str, int, "int | None"], None]
"""``progress(stage, done, total)``: the callback of every long call (``jr.resect``,
``jr.smooth``, tracking, the simulator, calibration's view search): ``stage`` names the work
(``"resect"``, ``"smooth"``, ``"track"``, ``"render"``, ...), ``done`` counts what is finished
of ``total`` (``None`` when not known ahead)."""


@contextlib.contextmanager
def progress_bar(label: str, enabled: bool = True, total: int | None = None):
    """Context manager yielding a :data:`Progress` callback ``update(stage, done,
    total=None)`` that draws one bar (the ``stage`` is not shown: the bar has its ``label``);
    a no-op when disabled.

    The bar is drawn on stderr, so tables printed on stdout stay clean.
    """
    if not enabled:
        yield lambda stage, done, total=None: None
        return

    console = Console(file=sys.stderr)
    with _Bars(TextColumn(f"{label:<24}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), TimeRemainingColumn(), console=console,
                  transient=False) as bar:
        task = bar.add_task(label, total=total)

        def update(stage, done, total=None):
            bar.update(task, completed=done, total=total if total is not None else None)

        yield update
