"""Reprojection residuals (``residuals.csv``): overall and per target."""

from __future__ import annotations

import html

import numpy as np

from ...plots import plot_residuals
from ..markup import number, table
from ..page import Figures, Section
from ..run import RunData

__all__ = ["residuals_section"]


def residuals_section(figures: Figures, run: RunData) -> Section:
    """The residuals per target (figure and table); ``analysis.json``'s ``residuals``."""
    r = run.residuals
    if r is None or len(r.frame) == 0:
        return Section("residuals", "Reprojection residuals",
                       '<p class="note">No residuals.csv in the run directory.</p>')
    ids, rms, norms, nout = r.per_target()
    good = ~r.outlier
    tot = float(np.sqrt(np.mean(np.sum(r.res[good] ** 2, 1)))) if good.any() else float("nan")
    body = (f"<p>{len(r.frame)} observations of {len(ids)} targets, {int(r.outlier.sum())} "
            f"flagged as outliers; RMS of the residual norm (outliers excluded) "
            f"{number(tot)} px.</p>")
    body += figures(plot_residuals(ids, rms, norms, r.res, r.outlier), "residuals",
                    "Reprojection residuals (observed − model, pixels) per target.")
    rows = [[html.escape(t), number(rms[i, 0], 3), number(rms[i, 1], 3),
             number(np.sqrt(np.mean(norms[i] ** 2)) if len(norms[i]) else np.nan, 3),
             number(np.max(norms[i]) if len(norms[i]) else np.nan, 3), str(len(norms[i])),
             str(nout[i])] for i, t in enumerate(ids)]
    body += ("<details><summary>per-target table</summary>"
             + table(["target", "RMS x [px]", "RMS y [px]", "RMS [px]", "max [px]", "n",
                      "outliers"], rows) + "</details>")
    results = {"residuals": {"rms_px": tot, "n": int(len(r.frame)),
                             "n_outliers": int(r.outlier.sum()),
                             "per_target": {t: {"rms_x": rms[i, 0], "rms_y": rms[i, 1],
                                                "n": len(norms[i]), "outliers": int(nout[i])}
                                            for i, t in enumerate(ids)}}}
    return Section("residuals", "Reprojection residuals", body, results)
