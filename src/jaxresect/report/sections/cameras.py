"""Several cameras (a run of ``jaxresect run --rig``): each camera's coverage, residuals and
clock offset, from ``motion.csv``'s ``n_points_<i>``/``rms_px_<i>`` and ``summary.json``'s
``cameras``."""

from __future__ import annotations

import html

import numpy as np

from ...plots import plot_cameras
from ..markup import number, table
from ..page import Figures, Section
from ..run import RunData

__all__ = ["cameras_section"]


def cameras_section(figures: Figures, run: RunData) -> Section | None:
    """The per-camera table and figure; ``analysis.json``'s ``cameras``.  None for one
    camera."""
    t = run.table
    n = 0
    while f"n_points_{n}" in t:
        n += 1
    if n < 2:
        return None
    info = run.summary.get("cameras") or [{} for _ in range(n)]
    points, rms, rows, results = [], [], [], []
    for i in range(n):
        k = np.asarray(t[f"n_points_{i}"], float)
        r = np.asarray(t[f"rms_px_{i}"], float)
        present = (np.asarray(t[f"frame_{i}"]) >= 0) if f"frame_{i}" in t else np.ones(len(k),
                                                                                      bool)
        k = np.where(present, k, np.nan)
        points.append(k)
        rms.append(r)
        c = info[i] if i < len(info) else {}
        cover = float(np.mean(k[present] >= 4)) if present.any() else float("nan")
        med = float(np.nanmedian(r)) if np.isfinite(r).any() else float("nan")
        p95 = float(np.nanpercentile(r, 95)) if np.isfinite(r).any() else float("nan")
        off, sd = c.get("offset_s"), c.get("offset_sigma_s")
        rows.append([str(i), html.escape(str(c.get("video", "-"))), str(int(present.sum())),
                     number(100 * cover, 1), number(med, 3), number(p95, 3),
                     "-" if off is None else number(1e3 * off, 3),
                     "-" if sd is None else number(1e3 * sd, 3)])
        results.append({"rows": int(present.sum()), "coverage": cover, "rms_px_median": med,
                        "rms_px_p95": p95, "offset_s": off, "offset_sigma_s": sd})
    body = ("<p>The rows of the motion table per camera: the targets it saw and its RMS "
            "reprojection error at the solved pose (coverage: rows with 4 targets or more, "
            "enough for the camera to resect alone).</p>")
    body += table(["camera", "video", "rows", "coverage [%]", "median RMS [px]",
                   "95 % RMS [px]", "offset [ms]", "offset sigma [ms]"], rows)
    body += figures(plot_cameras(np.asarray(t["time"], float), points, rms), "cameras",
                    "Targets seen and RMS reprojection error per camera.")
    return Section("cameras", "Cameras", body, {"cameras": results})
