"""The calibration figure: where the corners lie in the image, and each view's error."""

from __future__ import annotations

import matplotlib
import numpy as np
from matplotlib.patches import Rectangle

from ..plots import _fig

__all__ = ["plot_calibration"]


def plot_calibration(cal):
    """Left: every used corner in the image (one colour per view; rejected views' corners as
    red crosses) and Right: the RMS of each view, the
    rejected ones in red, with the overall RMS."""
    W, H = cal.image_size
    fig = _fig(12.0, 4.6)
    ax, bx = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.35, 1.0]})
    cmap = matplotlib.colormaps["viridis"]
    n = len(cal.view_names)
    for v in range(n):
        xy = cal.image_points[v]
        if cal.used[v]:
            ax.plot(xy[:, 0], xy[:, 1], ".", ms=2.5, color=cmap(v / max(n - 1, 1)))
        else:
            ax.plot(xy[:, 0], xy[:, 1], "x", ms=3.5, color="#c00000")
    ax.set_xlim(0, W)
    ax.set_ylim(H, 0)
    ax.set_aspect("equal")
    ax.add_patch(Rectangle((0, 0), W, H, fill=False, lw=1.0))
    ax.set_title(f"corner coverage: {int(cal.used.sum())} views, {W}x{H} px")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    idx = np.arange(n)
    rms = np.nan_to_num(np.asarray(cal.per_view_rms, float))
    colours = np.where(cal.used, "#1f4e79", "#c00000")
    bx.bar(idx, rms, color=colours)
    bx.axhline(cal.rms, color="#9aa5b1", lw=1.0, ls="--", label=f"RMS {cal.rms:.3f} px")
    for r in cal.rejected:
        bx.axhline(r.threshold, color="#c00000", lw=0.8, ls=":")
    bx.set_xlabel("view")
    bx.set_ylabel("RMS reprojection error [px]")
    bx.set_title(f"per-view errors ({len(cal.rejected)} rejected, red)")
    bx.legend(loc="upper right", fontsize=8)
    return fig
