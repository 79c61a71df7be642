"""Free-decay tests: natural period and damping of the degrees of freedom asked for."""

from __future__ import annotations

import html

from ...analysis import free_decay
from ...plots import plot_decay
from ..markup import number, table
from ..options import ReportOptions
from ..page import Figures, Section
from ..run import RunData

__all__ = ["decay_section"]


def decay_section(figures: Figures, run: RunData, options: ReportOptions) -> Section:
    """The decay of each DOF of ``options.decay`` released at ``options.decay_start``
    (default: detected); ``analysis.json``'s ``free_decay``.  A DOF without a decay is noted."""
    body, rows, res = "", [], {}
    for d in options.decay:
        try:
            r = free_decay(run.series.time, run.series[d], t_start=options.decay_start)
        except ValueError as exc:
            body += f'<p class="warn">{d}: {html.escape(str(exc))}</p>'
            continue
        res[d] = r.as_dict()
        rows.append([d, number(r.t_start), number(r.natural_period),
                     number(r.damping_ratio, 3),
                     f"{number(r.fit_natural_period)} ± {number(r.fit_natural_period_std, 2)}",
                     f"{number(r.fit_damping_ratio, 3)} ± {number(r.fit_damping_ratio_std, 2)}",
                     str(len(r.extrema_time))])
        body += figures(plot_decay(run.series.time, run.series[d], r, d), f"decay_{d}",
                        f"Free decay of {d}.")
    if rows:
        body = table(["DOF", "start [s]", "Tn (log dec) [s]", "ζ (log dec)", "Tn (fit) [s]",
                      "ζ (fit)", "extrema"], rows) + body
    return Section("decay", "Free decay", body, {"free_decay": res})
