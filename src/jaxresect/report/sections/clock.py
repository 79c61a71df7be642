"""The recording's clock: the container's time stamps (``frame_times``), the sync LED
(``sync_led``) and the rolling shutter (``rolling_shutter``) of ``summary.json``."""

from __future__ import annotations

import html

from ..._rows import direction
from ..markup import count, number, table
from ..page import Section
from ..run import RunData

__all__ = ["frame_times_section"]

_KEY, _TITLE = "frame_times", "The recording's clock"


def frame_times_section(run: RunData) -> Section | None:
    """Shown when frames were dropped or duplicated, the rate varies, the file is truncated, a
    sync LED was looked for, or the poses were solved with a rolling shutter;
    ``analysis.json``'s ``frame_times`` whenever ``summary.json`` has them (``None``
    without)."""
    t = run.summary.get("frame_times")
    if not isinstance(t, dict):
        return None
    results = {"frame_times": t}
    led = run.summary.get("sync_led")
    led = led if isinstance(led, dict) else None
    shutter = _shutter_paragraph(run.summary.get("rolling_shutter"),
                                 bool(run.summary.get("smoothing")))
    irregular = bool(t.get("n_dropped") or t.get("n_duplicated") or t.get("variable_frame_rate")
                     or t.get("truncated"))
    if not irregular and led is None and not shutter:
        return Section(_KEY, _TITLE, None, results)
    if not irregular:
        return Section(_KEY, _TITLE, shutter + (_led_table(led) if led is not None else ""),
                       results)
    iv = t.get("interval_ms") or [None, None, None]
    rows = [["time source", html.escape(str(t.get("source")))],
            ["frames", count(t.get("n_frames"))],
            ["nominal / median rate (frames/s)",
             f"{number(t.get('nominal_fps'), 3)} / {number(t.get('median_fps'), 3)}"],
            ["frame interval min / median / max (ms)",
             " / ".join(number(v, 2) for v in iv)],
            ["jitter (ms)", number(t.get("jitter_ms"), 3)],
            ["dropped frames", count(t.get("n_dropped"))],
            ["duplicated time stamps", count(t.get("n_duplicated"))],
            ["variable frame rate", "yes" if t.get("variable_frame_rate") else "no"],
            ["truncated", "yes" if t.get("truncated") else "no"]]
    gaps = t.get("dropped") or []
    body = ("<p>The video's own time stamps disagree with a constant frame rate. The motion "
            "table's time column carries each frame's time stamp, and the smoother's prior "
            "steps through each true interval (a dropped frame is a missing sample).</p>")
    body += table(None, rows)
    if gaps:
        body += ("<p>Gaps: " + ", ".join(
            f"{count(g.get('missing'))} missing before frame {count(g.get('before_frame'))}"
            for g in gaps[:20]) + (" …" if len(gaps) > 20 else "") + "</p>")
    if led is not None:
        body += _led_table(led)
    return Section(_KEY, _TITLE, shutter + body, results)


def _shutter_paragraph(rs, smoothed: bool) -> str:
    """summary.json's ``rolling_shutter`` as a paragraph ('' without one)."""
    if not isinstance(rs, dict) or not isinstance(rs.get("readout_s"), (int, float)):
        return ""
    ro = number(1e3 * rs["readout_s"], 2)
    sig = rs.get("sigma_s")
    est = rs.get("estimate_s")
    if rs.get("estimated") and not rs["readout_s"]:
        told = (f", {number(1e3 * est, 2)} ± {number(1e3 * sig, 2)} ms, is not told apart "
                "from 0" if isinstance(est, (int, float)) and isinstance(sig, (int, float)) else
                " could not be estimated (no motion across the rows)")
        return (f"<p>Rolling shutter: the readout time estimated from the record{told}; a "
                f"global shutter was assumed.</p>")
    how = (f"estimated from the record: {ro} ± {number(1e3 * sig, 2)} ms"
           if rs.get("estimated") and isinstance(sig, (int, float)) else f"{ro} ms, as given")
    moved = (f"the smoother saw the pixels moved to their frame's time, by up to "
             f"{number(rs.get('max_shift_px'), 2)} px" if smoothed else
             f"the pixels moved to their frame's time by up to "
             f"{number(rs.get('max_shift_px'), 2)} px")
    return (f"<p>Rolling shutter: the rows are read {direction(rs['readout_s'])} in {how}. "
            f"Each observation was solved at its own row's time "
            f"({html.escape(str(rs.get('model', '')))}); {moved}.</p>")


def _led_table(led: dict) -> str:
    """The sync LED's switches (summary.json's ``sync_led``) as a paragraph and a table."""
    pos = led.get("led") or {}
    where = f"({number(pos.get('x'))}, {number(pos.get('y'))}) px, radius {number(pos.get('r'))} px"
    switches = led.get("switches") or []
    if not switches:
        return f"<p>Sync LED at {html.escape(where)}: no switch found.</p>"
    rows = [[html.escape(str(s.get("direction"))), number(s.get("time"), 4),
             number(1e3 * s["sigma"] if isinstance(s.get("sigma"), (int, float)) else None, 2),
             count(s.get("frame"))] for s in switches]
    return (f"<p>Sync LED at {html.escape(where)}: {len(switches)} switch(es), each timed to a "
            f"fraction of a frame from its intensity ramp (readout "
            f"{number(1e3 * (led.get('readout_s') or 0.0), 2)} ms). Use them to align the "
            f"video's clock with the total station or the wave gauges.</p>"
            + table(["switch", "time (s)", "sigma (ms)", "frame"], rows))
