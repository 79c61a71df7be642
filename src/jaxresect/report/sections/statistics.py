"""Statistics of each degree of freedom: mean, extremes, significant amplitudes, periods."""

from __future__ import annotations

from ...analysis import DOFS, DofStatistics, motion_statistics
from ...motion import display_scale
from ..markup import number, table
from ..page import Section
from ..run import RunData

__all__ = ["statistics_section"]

_HEADER = ["DOF", "unit", "valid", "mean", "std", "min", "max", "4σ", "H1/3", "A1/3", "Tz [s]"]


def statistics_section(run: RunData) -> Section:
    """The statistics table of the series (and of the raw one); ``analysis.json``'s
    ``statistics`` and ``statistics_raw``."""
    stats = motion_statistics(run.series)
    results = {"statistics": {d: v.as_dict() for d, v in stats.items()}}
    body = table(_HEADER, _rows(stats))
    if run.raw is not None:
        rs = motion_statistics(run.raw)
        results["statistics_raw"] = {d: v.as_dict() for d, v in rs.items()}
        body += ("<details><summary>the same for the per-frame (raw) solution</summary>"
                 + table(_HEADER, _rows(rs)) + "</details>")
    body += ('<p class="note">4σ: spectral significant double amplitude (4 × standard deviation);'
             " H1/3: mean of the highest third of the zero-up-crossing double amplitudes; "
             "A1/3 = H1/3 / 2 (significant single amplitude); Tz: mean zero-up-crossing period. "
             "Gaps (invalid frames) are left out; a cycle containing a gap is not counted.</p>")
    return Section("statistics", "Statistics", body, results)


def _rows(stats: dict[str, DofStatistics]) -> list[list[str]]:
    rows = []
    for d in DOFS:
        st = stats[d]
        k, u = display_scale(d)
        rows.append([d, u, f"{st.n_valid}/{st.n_total}", number(st.mean * k),
                     number(st.std * k), number(st.min * k), number(st.max * k),
                     number(st.significant_double_amplitude * k), number(st.h13 * k),
                     number(st.significant_amplitude * k), number(st.zero_crossing_period)])
    return rows
