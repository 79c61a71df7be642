"""Progress bars for long work (rich), quiet when disabled or not on a terminal."""

from __future__ import annotations

import contextlib
import sys


@contextlib.contextmanager
def progress_bar(label: str, enabled: bool = True, total: int | None = None):
    """Context manager yielding ``update(done, total=None)``; a no-op when disabled.

    The bar is drawn on stderr, so tables printed on stdout stay clean.
    """
    if not enabled:
        yield lambda done, total=None: None
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    console = Console(file=sys.stderr)
    with Progress(TextColumn(f"{label:<24}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), TimeRemainingColumn(), console=console,
                  transient=False) as bar:
        task = bar.add_task(label, total=total)

        def update(done, total=None):
            bar.update(task, completed=done, total=total if total is not None else None)

        yield update
