"""The 6DOF uncertainty budget by source (``summary.json``'s ``uncertainty_budget``)."""

from __future__ import annotations

import html

from ...analysis import DOFS
from ...motion import display_scale
from ...plots import plot_budget
from ..markup import number, table
from ..page import Figures, Section
from ..run import RunData

__all__ = ["budget_section"]


def budget_section(figures: Figures, run: RunData) -> Section | None:
    """The budget (table and figure), written to ``summary.json`` when the camera file has an
    intrinsics covariance or the targets have ``sX,sY,sZ``; ``analysis.json``'s
    ``uncertainty_budget``.  ``None`` without one."""
    b = run.summary.get("uncertainty_budget")
    if not isinstance(b, dict) or not isinstance(b.get("per_dof"), dict):
        return None
    per = b["per_dof"]
    rows = []
    for d in DOFS:
        scale, unit = display_scale(d)
        v = per.get(d, {})
        rows.append([f"{d} [{unit}]"] + [number(scale * v[k], 3)
                                         if isinstance(v.get(k), (int, float)) else "—"
                                         for k in ("pixels", "intrinsics", "targets",
                                                   "systematic", "total")])
    src = ", ".join(html.escape(str(x)) for x in b.get("sources", []))
    body = (f"<p>Standard deviations of the 6DOF relative to the reference frame (frame "
            f"{number(b.get('reference_frame'))}), RMS over the valid frames, by source: the "
            "frame's own pixel noise (random), and the errors common to every frame of the "
            "video (systematic): the camera's intrinsics and the surveyed targets. Inputs: "
            f"{src}.</p>")
    body += table(["DOF", "pixels", "intrinsics", "targets", "systematic", "total"], rows)
    body += figures(plot_budget(per), "budget", "Uncertainty budget per DOF and source.")
    body += ('<p class="note">Per frame: the motion table\'s sigma_sys_*, sigma_intr_*, '
             "sigma_targ_* and sigma_total_* columns.</p>")
    return Section("budget", "Uncertainty budget", body, {"uncertainty_budget": b})
