"""The files beside the page: the tracking overlay and the links to the data."""

from __future__ import annotations

import html
import os
from collections.abc import Sequence
from pathlib import Path

from ..page import Section
from ..run import RunData

__all__ = ["overlay_section", "files_section"]


def overlay_section(run: RunData, out: Path) -> Section | None:
    """The run's ``overlay.png`` (the tracking contact sheet), linked from ``out``; ``None``
    without one."""
    if run.overlay is None:
        return None
    rel = os.path.relpath(run.overlay, out).replace(os.sep, "/")
    return Section("overlay", "Tracking overlay",
                   f'<a href="{html.escape(rel)}"><img src="{html.escape(rel)}" '
                   'alt="tracking overlay"></a>')


def files_section(run: RunData, out: Path, exported: Sequence[str]) -> Section:
    """Links from ``out`` to ``analysis.json``, the run's ``motion.csv`` and the ``exported``
    files (names in ``out``)."""
    links = ['<a href="analysis.json">analysis.json</a> (every number on this page)']
    mrel = os.path.relpath(run.run_dir / "motion.csv", out).replace(os.sep, "/")
    links.append(f'<a href="{html.escape(mrel)}">motion.csv</a>')
    links += [f'<a href="{html.escape(f)}">{html.escape(f)}</a>' for f in exported]
    return Section("files", "Files", "<ul>" + "".join(f"<li>{x}</li>" for x in links) + "</ul>"
                   '<p class="note">Column documentation: docs/analysis.md.</p>')
