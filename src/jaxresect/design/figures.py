"""Figures of a design study (matplotlib, Agg): the placement map and before / after layouts.

Both are drawn in the image of the reference pose (pixels, OpenCV: x right, y down), where a
reader recognises the structure; region outlines are the projected rectangles.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..motion import DOF_NAMES

__all__ = ["plot_placement_map", "plot_layouts"]

_UNIT_SCALE = (1e3, 1e3, 1e3, math.radians(1.0) * 1e3, math.radians(1.0) * 1e3,
               math.radians(1.0) * 1e3)
"""m -> mm and deg -> mrad."""


def _figure(w, h):
    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _project(camera, R, t, X):
    X = np.asarray(X, float).reshape(-1, 3)
    Xc = X @ np.asarray(R).T + np.asarray(t)
    uv = np.array(camera.project_camera(Xc))
    uv[Xc[:, 2] <= 0] = np.nan
    return uv


def _frame(ax, camera, R, t, regions):
    if camera.width is not None:
        ax.set_xlim(-0.5, camera.width - 0.5)
        ax.set_ylim(camera.height - 0.5, -0.5)
        ax.add_patch(_rect(camera))
    else:
        ax.invert_yaxis()
    for r in regions or ():
        # the outline, sampled along the edges (distortion bends them)
        s = np.linspace(0, 1, 25)
        ab = np.concatenate([np.c_[s, 0 * s], np.c_[1 + 0 * s, s], np.c_[1 - s, 1 + 0 * s],
                             np.c_[0 * s, 1 - s]])
        uv = _project(camera, R, t, np.asarray(r.point(ab)))
        ax.plot(uv[:, 0], uv[:, 1], color="#7f7f7f", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")


def _rect(camera):
    return Rectangle((-0.5, -0.5), camera.width, camera.height, fill=False, ec="k", lw=0.8)


def plot_placement_map(camera, R, t, pmap, points=None, regions=None, dofs=("heave", "roll")):
    """Per DOF in ``dofs``: the predicted sigma (worst over the poses) with one more target at
    each candidate place, drawn at its image position in the reference pose ``(R, t)``.

    ``pmap`` is a :class:`~jaxresect.design.PlacementMap`; candidates that fail the
    visibility constraints are grey crosses; ``points`` (the current layout) black rings.
    """
    fig = _figure(5.6 * len(dofs), 4.4)
    uv = _project(camera, R, t, np.asarray(pmap.points))
    feas = np.asarray(pmap.feasible)
    base = np.asarray(pmap.base)
    for k, dof in enumerate(dofs):
        i = DOF_NAMES.index(dof)
        ax = fig.add_subplot(1, len(dofs), k + 1)
        _frame(ax, camera, R, t, regions)
        vals = np.asarray(pmap.sigmas)[:, i] * _UNIT_SCALE[i]
        ok = feas & np.isfinite(vals)
        if ok.any():
            sc = ax.scatter(uv[ok, 0], uv[ok, 1], c=vals[ok], s=22, marker="s", cmap="viridis_r",
                            linewidths=0)
            cb = fig.colorbar(sc, ax=ax, shrink=0.8)
            cb.set_label(f"sigma {dof} ({'mm' if i < 3 else 'mrad'})")
        if (~ok).any():
            ax.scatter(uv[~ok, 0], uv[~ok, 1], s=8, marker="x", color="#bfbfbf", linewidths=0.6)
        if points is not None and len(points):
            p = _project(camera, R, t, points)
            ax.scatter(p[:, 0], p[:, 1], s=40, facecolors="none", edgecolors="k", linewidths=1.2)
        b = base[i] * _UNIT_SCALE[i]
        now = f"now {b:.3g} {'mm' if i < 3 else 'mrad'}" if np.isfinite(b) else "now singular"
        ax.set_title(f"sigma {dof} with one more target there ({now})", fontsize=9)
    fig.tight_layout()
    return fig


def plot_layouts(camera, R, t, before, after, sig_before, sig_after, regions=None,
                 labels=("given", "optimised")):
    """Two layouts in the image of the reference pose and their worst predicted sigmas
    (``(6,)`` each, m and deg; drawn in mm and mrad).  ``before`` may be ``None``."""
    fig = _figure(15, 4.4)
    for k, (pts, lab) in enumerate(((before, labels[0]), (after, labels[1]))):
        ax = fig.add_subplot(1, 3, k + 1)
        _frame(ax, camera, R, t, regions)
        if pts is not None and len(pts):
            p = _project(camera, R, t, pts)
            ax.scatter(p[:, 0], p[:, 1], s=36, color="#c55a11" if k == 0 else "#1f4e79",
                       edgecolors="k", linewidths=0.5, zorder=3)
        ax.set_title(f"{lab} layout ({0 if pts is None else len(pts)} targets)", fontsize=9)
    ax = fig.add_subplot(1, 3, 3)
    x = np.arange(6)
    scale = np.asarray(_UNIT_SCALE)
    for off, sig, lab, col in ((-0.2, sig_before, labels[0], "#c55a11"),
                               (0.2, sig_after, labels[1], "#1f4e79")):
        if sig is None:
            continue
        v = np.asarray(sig, float) * scale
        ax.bar(x + off, np.where(np.isfinite(v), v, np.nan), width=0.4, label=lab, color=col)
    ax.set_xticks(x)
    ax.set_xticklabels([f"{d}\n({'mm' if i < 3 else 'mrad'})" for i, d in enumerate(DOF_NAMES)],
                       fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("worst predicted sigma")
    ax.grid(alpha=0.3, axis="y", which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_rig_sigmas(names, sigmas):
    """Each solve's worst predicted 6DOF sigmas (``sigmas``: one ``(6,)`` per name, m and deg;
    drawn in mm and mrad): the rig's joint solve beside each camera alone."""
    fig = _figure(9, 4.2)
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(6)
    w = 0.8 / max(len(names), 1)
    scale = np.asarray(_UNIT_SCALE)
    for k, (name, sig) in enumerate(zip(names, sigmas)):
        ax.bar(x - 0.4 + (k + 0.5) * w, np.asarray(sig) * scale, w, label=name)
    ax.set_xticks(x, [f"{d}\n[{'mm' if i < 3 else 'mrad'}]" for i, d in enumerate(DOF_NAMES)])
    ax.set_yscale("log")
    ax.set_ylabel("worst predicted sigma")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    ax.set_title("predicted precision: the rig against each camera alone", fontsize=10)
    return fig


def plot_camera_placement(placement, camera: int, dofs):
    """:func:`~jaxresect.design.place_camera`'s criterion over the azimuths searched, the
    camera's position (0) and the best one marked."""
    fig = _figure(8, 3.8)
    ax = fig.add_subplot(1, 1, 1)
    a = (np.asarray(placement.azimuths_deg) + 180.0) % 360.0 - 180.0
    order = np.argsort(a)
    ax.plot(a[order], np.asarray(placement.scores)[order], "-", color="#1f4e79")
    ax.axvline(0.0, color="#7f7f7f", ls="--", lw=1, label=f"camera {camera} now")
    ax.axvline(placement.azimuth_deg, color="#c55a11", lw=1.5,
               label=f"best: {placement.azimuth_deg:+.1f} deg")
    ax.set_xlabel(f"azimuth of camera {camera} about the centre [deg]")
    ax.set_ylabel(f"mean sum of log variances ({', '.join(dofs)})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig
