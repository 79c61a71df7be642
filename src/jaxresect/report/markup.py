"""The page's small pieces of HTML: numbers as text and tables."""

from __future__ import annotations

import html
import math

__all__ = ["number", "count", "table"]


def number(v, digits: int = 4) -> str:
    """``v`` to ``digits`` significant digits; ``—`` for ``None``, NaN and infinities."""
    if v is None:
        return "—"
    try:
        v = float(v)
    except (TypeError, ValueError):
        return html.escape(str(v))
    if not math.isfinite(v):
        return "—"
    return f"{v:.{digits}g}"


def count(v) -> str:
    """A whole number as written (:func:`number` would put 12345 in exponent form)."""
    return str(int(v)) if isinstance(v, (int, float)) and math.isfinite(v) else number(v)


def table(header: list[str] | None, rows: list[list[str]], cls: str = "") -> str:
    """An HTML table of cells already escaped (``header``: the column titles, or none)."""
    head = ("<thead><tr>" + "".join(f"<th>{h}</th>" for h in header) + "</tr></thead>"
            if header else "")
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f'<table class="{cls}">{head}<tbody>{body}</tbody></table>'
