"""The page: its sections (:class:`Section`, what each part of the report returns), its figures
(:class:`Figures`, PNG files beside it) and the self-contained HTML document
(:func:`render_page`)."""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..plots import save_png

__all__ = ["Section", "Figures", "render_page", "not_available"]

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:0;
color:#1b1f24;background:#fafbfc;line-height:1.45}
main{max-width:1180px;margin:0 auto;padding:1.2rem 1.5rem 3rem}
h1{font-size:1.6rem;margin:.4rem 0}h2{font-size:1.25rem;border-bottom:2px solid #1f4e79;
padding-bottom:.2rem;margin-top:2.2rem}h3{font-size:1.05rem;margin-top:1.4rem}
nav a{margin-right:.9rem;color:#1f4e79;text-decoration:none}nav{margin:.5rem 0 1rem}
table{border-collapse:collapse;margin:.6rem 0;font-size:.88rem;background:#fff}
th,td{border:1px solid #d0d7de;padding:.25rem .55rem;text-align:right}
th{background:#eef2f6}td:first-child,th:first-child{text-align:left}
img{max-width:100%;border:1px solid #d0d7de;background:#fff;margin:.4rem 0}
.note{color:#57606a;font-size:.88rem}.warn{color:#9a3412;font-weight:600}
.facts td{text-align:left}code,pre{font-size:.82rem}pre{background:#f3f4f6;padding:.6rem;
overflow:auto}
"""


@dataclass(frozen=True)
class Section:
    """One part of the report: its place on the page and its numbers in ``analysis.json``."""

    key: str
    """The section's anchor on the page (``#key``)."""
    title: str
    """Its heading (and its entry in the page's navigation)."""
    body: str | None
    """Its HTML; ``None`` when it has nothing to show (its ``results`` still count)."""
    results: Mapping[str, object] = field(default_factory=dict)
    """Its entries of ``analysis.json`` (top-level key -> JSON-ready value), in order."""
    failed: str | None = None
    """Why the data did not allow the analysis (``analysis.json``'s ``failed[key]``)."""


def not_available(key: str, title: str, exc: ValueError) -> Section:
    """The section that says why its analysis could not be made, instead of failing."""
    return Section(key, title, f'<p class="warn">Not available: {html.escape(str(exc))}</p>',
                   failed=str(exc))


class Figures:
    """Writes the page's figures as ``figures/NAME.png`` under ``out`` and returns the HTML that
    shows each, linked by its relative path."""

    def __init__(self, out: Path):
        self.fig_dir = out / "figures"

    def __call__(self, fig, name: str, caption: str) -> str:
        self.fig_dir.mkdir(exist_ok=True)
        save_png(fig, self.fig_dir / f"{name}.png")
        return (f'<figure><a href="figures/{name}.png"><img src="figures/{name}.png" '
                f'alt="{html.escape(caption)}"></a><figcaption class="note">'
                f"{html.escape(caption)}</figcaption></figure>")


def render_page(title: str, subtitle: str, sections: Sequence[Section]) -> str:
    """The HTML document: the title, ``subtitle`` (HTML), a navigation bar and the sections that
    have a body, in order."""
    shown = [s for s in sections if s.body is not None]
    nav = "".join(f'<a href="#{s.key}">{html.escape(s.title)}</a>' for s in shown)
    secs = "".join(f'<section id="{s.key}"><h2>{html.escape(s.title)}</h2>{s.body}</section>'
                   for s in shown)
    return (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><meta name="viewport"'
            f' content="width=device-width, initial-scale=1"><title>{html.escape(title)}'
            f"</title><style>{_CSS}</style></head><body><main><h1>{html.escape(title)}</h1>"
            f'<p class="note">{subtitle}</p><nav>{nav}</nav>{secs}</main></body></html>\n')
