"""Matplotlib figures of the report (Agg canvas; never touches pyplot or the global backend).

Every function returns a :class:`matplotlib.figure.Figure`; :func:`save_png` writes one
atomically.  Units: translations in millimetres and rotations in degrees on the axes (the motion
table is in metres and degrees), times in seconds, frequencies in Hz.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .analysis import DOF_UNITS, DOFS
from .io.fs import atomic_write
from .motion import display_scale

__all__ = [
    "save_png",
    "plot_timeseries",
    "plot_sigmas",
    "plot_residuals",
    "plot_spectra",
    "plot_harmonics",
    "plot_spectral_rao",
    "plot_decay",
    "plot_sensor_timeseries",
    "plot_bland_altman",
    "plot_clock_offset",
]

_C_MAIN = "#1f4e79"
_C_RAW = "#9aa5b1"
_C_SENSOR = "#c55a11"
_C_BAD = "#c00000"


def _fig(w: float, h: float) -> Figure:
    fig = Figure(figsize=(w, h), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Figure, path: str | os.PathLike, dpi: int = 110) -> Path:
    """Write ``fig`` as a PNG atomically."""
    return atomic_write(path, lambda p: fig.savefig(p, format="png", dpi=dpi))


def plot_timeseries(series, raw=None, *, n_sigma: float = 2.0, window=None) -> Figure:
    """The six degrees of freedom against time with ``+- n_sigma`` bands; the unsmoothed
    ``raw`` series (when given) in grey underneath; invalid frames ticked in red; the analysis
    ``window`` ``(t0, t1)`` (when given) shaded."""
    fig = _fig(11, 11)
    axs = fig.subplots(6, 1, sharex=True)
    bad = series.time[~series.valid]
    for ax, d in zip(axs, DOFS):
        k, u = display_scale(d)
        if raw is not None:
            ax.plot(raw.time, raw[d] * k, color=_C_RAW, lw=0.8, label="per frame (raw)")
        x, s = series[d] * k, series.sigma(d) * k
        if np.isfinite(s).any():
            ax.fill_between(series.time, x - n_sigma * s, x + n_sigma * s, color=_C_MAIN,
                            alpha=0.25, lw=0, label=f"±{n_sigma:g}σ")
        ax.plot(series.time, x, color=_C_MAIN, lw=1.0,
                label=series.label if raw is not None else d)
        if len(bad):
            lo = np.nanmin(x) if np.isfinite(x).any() else 0.0
            ax.plot(bad, np.full(len(bad), lo), "|", color=_C_BAD, ms=6, label="invalid frame")
        if window is not None:
            lo = series.time[0] if window[0] is None else window[0]
            hi = series.time[-1] if window[1] is None else window[1]
            ax.axvspan(lo, hi, color="#f2c14e", alpha=0.12, lw=0,
                       label="analysis window" if d == DOFS[0] else None)
        ax.set_ylabel(f"{d} [{u}]")
        ax.grid(alpha=0.3)
    handles, labels = axs[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside upper center", fontsize=8, ncol=len(labels),
               frameon=False)
    axs[-1].set_xlabel("time [s]")
    return fig


def plot_sigmas(series, raw=None) -> Figure:
    """The per-frame standard deviations ``sigma_<dof>`` against time (raw and smoothed)."""
    fig = _fig(11, 5)
    axs = fig.subplots(1, 2, sharex=True)
    for d in DOFS:
        k, u = display_scale(d)
        ax = axs[0] if u == "mm" else axs[1]
        (line,) = ax.plot(series.time, series.sigma(d) * k, lw=1.0, label=d)
        if raw is not None:
            ax.plot(raw.time, raw.sigma(d) * k, lw=0.6, ls=":", color=line.get_color())
    axs[0].set_ylabel("σ [mm]")
    axs[1].set_ylabel("σ [deg]")
    for ax in axs:
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    title = "per-frame standard deviations"
    fig.suptitle(title + (" (solid: smoothed, dotted: raw)" if raw is not None else ""))
    return fig


def plot_residuals(ids, rms_xy, per_target, all_xy, outlier) -> Figure:
    """Reprojection residuals: RMS per target (x, y), a box plot of the residual norm per
    target, and the scatter of all residuals (outliers in red).

    ``rms_xy`` is ``(n, 2)`` px, ``per_target`` a list of ``(k_i,)`` norms, ``all_xy`` ``(m, 2)``
    and ``outlier`` ``(m,)`` bool.
    """
    n = len(ids)
    fig = _fig(max(11, 0.35 * n + 5), 4.5)
    gs = fig.add_gridspec(1, 3, width_ratios=[2, 2, 1.3])
    ax0, ax1, ax2 = fig.add_subplot(gs[0]), fig.add_subplot(gs[1]), fig.add_subplot(gs[2])
    x = np.arange(n)
    ax0.bar(x - 0.2, rms_xy[:, 0], 0.4, label="x", color=_C_MAIN)
    ax0.bar(x + 0.2, rms_xy[:, 1], 0.4, label="y", color=_C_SENSOR)
    ax0.set_xticks(x, ids, rotation=90, fontsize=7)
    ax0.set_ylabel("RMS residual [px]")
    ax0.legend(fontsize=8)
    ax0.set_title("RMS per target")
    ax1.boxplot([p if len(p) else [np.nan] for p in per_target], positions=x, widths=0.6,
                showfliers=True, flierprops={"markersize": 2})
    ax1.set_xticks(x, ids, rotation=90, fontsize=7)
    ax1.set_ylabel("|residual| [px]")
    ax1.set_title("residual norm per target")
    good = ~outlier
    ax2.plot(all_xy[good, 0], all_xy[good, 1], ".", ms=2, color=_C_MAIN, alpha=0.4,
             label="used")
    if outlier.any():
        ax2.plot(all_xy[outlier, 0], all_xy[outlier, 1], "x", ms=4, color=_C_BAD,
                 label="outlier")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.set_xlabel("res x [px]")
    ax2.set_ylabel("res y [px]")
    ax2.set_title("all residuals")
    ax2.legend(fontsize=8)
    for ax in (ax0, ax1, ax2):
        ax.grid(alpha=0.3)
    fig.suptitle("reprojection residuals (observed − model)")
    return fig


def plot_cameras(time, points: list, rms: list) -> Figure:
    """Several cameras: each camera's targets seen and its RMS reprojection error per row of
    the motion table (``points``, ``rms``: one ``(F,)`` array per camera; NaN where the camera
    has no frame in the row)."""
    fig = _fig(11, 5.0)
    ax0, ax1 = fig.subplots(2, 1, sharex=True)
    for i, (n, r) in enumerate(zip(points, rms)):
        have = np.isfinite(np.asarray(n, float))
        ax0.plot(np.asarray(time)[have], np.asarray(n, float)[have], ".", ms=3,
                 label=f"camera {i}")
        ax1.plot(np.asarray(time), np.asarray(r, float), ".", ms=3, label=f"camera {i}")
    ax0.axhline(4, color=_C_BAD, lw=0.8, ls="--", label="4 targets")
    ax0.set_ylabel("targets seen")
    ax1.set_ylabel("RMS residual [px]")
    ax1.set_xlabel("time [s]")
    for ax in (ax0, ax1):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=4)
    fig.suptitle("each camera's coverage and reprojection residuals")
    return fig


def plot_spectra(spectra: dict, raw_spectra: dict | None = None, peaks: dict | None = None
                 ) -> Figure:
    """Welch power spectral densities per degree of freedom (log scale), with the dominant
    peak marked; ``raw_spectra`` in grey when given."""
    fig = _fig(11, 6.5)
    axs = fig.subplots(2, 3).ravel()
    for ax, d in zip(axs, DOFS):
        k, u = display_scale(d)
        if raw_spectra and d in raw_spectra and np.any(raw_spectra[d].psd[1:] > 0):
            sp = raw_spectra[d]
            ax.loglog(sp.frequency[1:], sp.psd[1:] * k * k, color=_C_RAW, lw=0.8, label="raw")
        if d in spectra and not np.any(spectra[d].psd[1:] > 0):
            ax.text(0.5, 0.5, "no motion", ha="center", va="center", transform=ax.transAxes)
            ax.set_title(d, fontsize=10)
        elif d in spectra:
            sp = spectra[d]
            ax.loglog(sp.frequency[1:], sp.psd[1:] * k * k, color=_C_MAIN, lw=1.0, label="smoothed"
                        if raw_spectra else None)
            if peaks and peaks.get(d):
                p = peaks[d][0]
                ax.axvline(p.frequency, color=_C_SENSOR, lw=0.8, ls="--")
                ax.set_title(f"{d}: Tp = {p.period:.3g} s", fontsize=10)
            else:
                ax.set_title(d, fontsize=10)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel(f"PSD [{u}²/Hz]")
        ax.grid(alpha=0.3, which="both")
    if raw_spectra:
        axs[0].legend(fontsize=8)
    fig.suptitle("power spectral densities (Welch)")
    return fig


def plot_harmonics(fits: dict, rao: dict | None = None) -> Figure:
    """First-harmonic amplitude (or RAO magnitude) and phase per degree of freedom, with
    +- 1 sd error bars."""
    fig = _fig(11, 4.5)
    axs = fig.subplots(1, 3)
    tr = [d for d in DOFS if d in fits and DOF_UNITS[d] == "m"]
    ro = [d for d in DOFS if d in fits and DOF_UNITS[d] == "deg"]
    for ax, group in ((axs[0], tr), (axs[1], ro)):
        if rao:
            vals = [rao[d].magnitude for d in group]
            errs = [rao[d].magnitude_std for d in group]
            unit = "m/m" if group is tr else "deg/m"
            ax.set_ylabel(f"|RAO| [{unit}]")
        else:
            k = 1000.0 if group is tr else 1.0
            vals = [fits[d].amplitude * k for d in group]
            errs = [fits[d].amplitude_std * k for d in group]
            ax.set_ylabel("amplitude [mm]" if group is tr else "amplitude [deg]")
        ax.bar(group, vals, yerr=errs, capsize=4, color=_C_MAIN)
        ax.grid(alpha=0.3, axis="y")
    ph = [(rao[d].phase_deg, rao[d].phase_std_deg) if rao else
          (fits[d].phase_deg, fits[d].phase_std_deg) for d in tr + ro]
    axs[2].errorbar(tr + ro, [p[0] for p in ph], yerr=[p[1] for p in ph], fmt="o",
                    color=_C_SENSOR, capsize=4)
    axs[2].set_ylim(-190, 190)
    axs[2].set_yticks([-180, -90, 0, 90, 180])
    axs[2].set_ylabel("phase re wave [deg]" if rao else "phase [deg]")
    axs[2].grid(alpha=0.3)
    f = next(iter(fits.values())).frequency
    fig.suptitle(("RAO" if rao else "harmonic fit") + f" at {f:.4g} Hz (T = {1 / f:.4g} s)")
    return fig


def plot_spectral_rao(srao: dict, *, min_coherence: float = 0.5,
                      energy: float = 0.01) -> Figure:
    """Spectral RAO magnitude, phase and coherence against frequency (translations left,
    rotations right), over the band where the wave spectrum exceeds ``energy`` times its peak;
    frequencies with coherence below ``min_coherence`` are drawn faint."""
    fig = _fig(11, 8)
    axs = fig.subplots(3, 2, sharex=True)
    any_r = next(iter(srao.values()))
    band = any_r.frequency[any_r.wave_psd >= energy * np.nanmax(any_r.wave_psd)]
    f_lo, f_hi = (band.min(), band.max()) if len(band) else (0.0, any_r.frequency[-1])
    pad = 0.25 * (f_hi - f_lo) + any_r.frequency[1]
    for col, unit in enumerate(("m", "deg")):
        for d in DOFS:
            if d not in srao or DOF_UNITS[d] != unit:
                continue
            r = srao[d]
            good = r.coherence >= min_coherence
            (line,) = axs[0, col].plot(r.frequency, np.where(good, r.magnitude, np.nan), lw=1.2,
                                       label=d)
            c = line.get_color()
            axs[0, col].plot(r.frequency, r.magnitude, lw=0.6, color=c, alpha=0.3)
            axs[0, col].fill_between(r.frequency, np.where(good, r.magnitude - r.magnitude_std,
                                                           np.nan),
                                     np.where(good, r.magnitude + r.magnitude_std, np.nan),
                                     color=c, alpha=0.2, lw=0)
            axs[1, col].plot(r.frequency[good], r.phase_deg[good], ".", ms=4, color=c)
            axs[2, col].plot(r.frequency, r.coherence, lw=1.0, color=c)
        axs[0, col].set_ylabel("|RAO| [m/m]" if unit == "m" else "|RAO| [deg/m]")
        axs[1, col].set_ylabel("phase [deg]")
        axs[1, col].set_ylim(-190, 190)
        axs[2, col].set_ylabel("coherence γ²")
        axs[2, col].set_ylim(0, 1.05)
        axs[2, col].axhline(min_coherence, color="k", lw=0.6, ls=":")
        axs[2, col].set_xlabel("frequency [Hz]")
        axs[2, col].set_xlim(max(f_lo - pad, 0.0), f_hi + pad)
        axs[0, col].legend(fontsize=8)
        for ax in axs[:, col]:
            ax.grid(alpha=0.3)
    fig.suptitle(f"spectral RAO (H1 estimate, ±1 sd band; faint where γ² < {min_coherence:g})")
    return fig


def plot_decay(t, x, result, dof: str) -> Figure:
    """A free-decay record with the fitted damped sinusoid and the extrema used, and the
    log-decrement regression of the half-cycle double amplitudes."""
    k, u = display_scale(dof)
    fig = _fig(11, 4)
    ax0, ax1 = fig.subplots(1, 2, width_ratios=[2.2, 1])
    ax0.plot(t, x * k, color=_C_RAW, lw=0.8, label="record")
    ax0.plot(t, result.evaluate(t) * k, color=_C_MAIN, lw=1.0, label="damped-sinusoid fit")
    ax0.plot(result.extrema_time, result.extrema_value * k, "o", ms=3, color=_C_SENSOR,
             label="extrema")
    ax0.set_xlabel("time [s]")
    ax0.set_ylabel(f"{dof} [{u}]")
    ax0.legend(fontsize=8)
    ax0.grid(alpha=0.3)
    h = np.abs(np.diff(result.extrema_value)) * k
    kk = np.arange(len(h))
    ax1.semilogy(kk, h, "o", color=_C_SENSOR, ms=4)
    if len(h):
        ax1.semilogy(kk, h[0] * np.exp(-result.log_decrement / 2 * kk), color=_C_MAIN, lw=1.0)
    ax1.set_xlabel("half cycle k")
    ax1.set_ylabel(f"double amplitude h_k [{u}]")
    ax1.grid(alpha=0.3, which="both")
    fig.suptitle(f"free decay of {dof}: Tn = {result.fit_natural_period:.4g} s, "
                 f"ζ = {result.fit_damping_ratio:.4f} (fit); Tn = {result.natural_period:.4g} s, "
                 f"ζ = {result.damping_ratio:.4f} (log decrement)")
    return fig


def plot_sensor_timeseries(comp) -> Figure:
    """Video vs sensor displacement of the prism per structure axis, and their difference."""
    fig = _fig(11, 8)
    axs = fig.subplots(3, 2, sharex=True, width_ratios=[2, 1])
    for j, ax_name in enumerate(("X", "Y", "Z")):
        v = (comp.video[:, j] - comp.rest[j]) * 1000
        s = (comp.sensor[:, j] - comp.rest[j]) * 1000
        axs[j, 0].plot(comp.time, s, ".", ms=2.5, color=_C_SENSOR, label="sensor")
        axs[j, 0].plot(comp.time, v, lw=0.9, color=_C_MAIN, label="video")
        axs[j, 0].set_ylabel(f"{ax_name} displacement [mm]")
        axs[j, 1].plot(comp.time, v - s, ".", ms=2.5, color=_C_MAIN)
        a = comp.axes[ax_name]
        axs[j, 1].axhline(a.bias * 1000, color="k", lw=0.8)
        axs[j, 1].set_ylabel("video − sensor [mm]")
        axs[j, 1].set_title(f"RMSE {a.rmse * 1000:.3g} mm", fontsize=9)
        for ax in axs[j]:
            ax.grid(alpha=0.3)
    axs[0, 0].legend(fontsize=8)
    axs[-1, 0].set_xlabel("time (video clock) [s]")
    axs[-1, 1].set_xlabel("time (video clock) [s]")
    fig.suptitle("prism track: video vs independent sensor (structure reference axes)")
    return fig


def plot_bland_altman(comp) -> Figure:
    """Bland-Altman plots per structure axis: difference against mean, bias and the 95 %
    limits of agreement."""
    fig = _fig(11, 3.8)
    axs = fig.subplots(1, 3)
    for ax, ax_name, j in zip(axs, ("X", "Y", "Z"), range(3)):
        a = comp.axes[ax_name]
        mean = ((comp.video[:, j] + comp.sensor[:, j]) / 2 - comp.rest[j]) * 1000
        diff = (comp.video[:, j] - comp.sensor[:, j]) * 1000
        ax.plot(mean, diff, ".", ms=2.5, color=_C_MAIN, alpha=0.6)
        ax.axhline(a.bias * 1000, color="k", lw=1.0, label=f"bias {a.bias * 1000:.3g} mm")
        for v in (a.loa_low, a.loa_high):
            ax.axhline(v * 1000, color=_C_BAD, lw=0.9, ls="--")
        ax.axhline(a.loa_high * 1000, color=_C_BAD, lw=0.9, ls="--",
                   label=f"95 % LoA ±{(a.loa_high - a.bias) * 1000:.3g} mm")
        ax.set_xlabel(f"mean {ax_name} displacement [mm]")
        ax.set_ylabel("video − sensor [mm]")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle("Bland-Altman")
    return fig


def plot_clock_offset(clock) -> Figure:
    """Cross-correlation score against the trial clock offset, the chosen offset marked."""
    fig = _fig(8, 3.2)
    ax0, ax1 = fig.subplots(1, 2)
    ax0.plot(clock.trial_offsets, clock.scores, color=_C_MAIN, lw=0.9)
    ax0.axvline(clock.offset, color=_C_SENSOR, ls="--", lw=0.8)
    ax0.set_xlabel("offset t_sensor − t_video [s]")
    ax0.set_ylabel("correlation")
    ax0.grid(alpha=0.3)
    m = np.abs(clock.trial_offsets - clock.offset) <= 20 * clock.grid_dt
    ax1.plot(clock.trial_offsets[m], clock.scores[m], ".-", color=_C_MAIN, lw=0.9)
    ax1.axvline(clock.offset, color=_C_SENSOR, ls="--", lw=0.8,
                label=f"{clock.offset:.4f} s")
    ax1.set_xlabel("offset [s] (zoom)")
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    fig.suptitle("clock offset by cross-correlation")
    return fig


def plot_budget(per_dof: dict) -> Figure:
    """The 6DOF uncertainty budget: per DOF, the RMS sigma of each source (pixels, intrinsics,
    targets) and the total (mm for translations, degrees for rotations)."""
    fig = _fig(9.0, 3.4)
    sources = (("pixels", "#1f77b4"), ("intrinsics", "#ff7f0e"), ("targets", "#2ca02c"),
               ("total", "#444444"))
    groups = (DOFS[:3], DOFS[3:])
    for j, dofs in enumerate(groups):
        ax = fig.add_subplot(1, 2, j + 1)
        x = np.arange(len(dofs))
        width = 0.8 / len(sources)
        for i, (src, color) in enumerate(sources):
            vals = []
            for d in dofs:
                scale, _ = display_scale(d)
                v = per_dof.get(d, {}).get(src)
                vals.append(scale * v if isinstance(v, (int, float)) else np.nan)
            ax.bar(x + (i - 1.5) * width, vals, width, label=src, color=color)
        ax.set_xticks(x, dofs)
        ax.set_ylabel("sigma [" + display_scale(dofs[0])[1] + "]")
        ax.grid(axis="y", alpha=0.3)
        if j == 0:
            ax.legend(fontsize=8)
    fig.suptitle("Uncertainty budget (RMS over the valid frames, relative to the reference)",
                 fontsize=10)
    return fig

