"""Power spectra of gappy motion records (Welch), spectral moments and dominant periods.

The spectra are :func:`scipy.signal.welch` / :func:`scipy.signal.csd` estimates, one-sided, as
power spectral densities (``unit^2 / Hz``; integrating over frequency gives the variance).
Gaps: runs of at most ``max_gap`` missing samples are filled by linear interpolation; the record
is then split at the remaining gaps and every gap-free stretch long enough for one segment
contributes its Welch segments; the spectra of the stretches are averaged with weights equal to
their number of segments.  Non-uniform time stamps are first interpolated onto a uniform grid at
the median interval.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal
from scipy.integrate import trapezoid

from ._series import LONG_GAP, contiguous_runs, fill_gaps, resample, uniform_time

__all__ = ["Spectrum", "CrossSpectrum", "welch_spectrum", "cross_spectrum", "DominantPeak",
           "dominant_periods"]


@dataclass(frozen=True)
class Spectrum:
    """A one-sided power spectral density.

    Attributes
    ----------
    frequency : (K,) ndarray
        Hz.
    psd : (K,) ndarray
        ``unit^2 / Hz`` (m^2/Hz or deg^2/Hz for the motion table).
    fs : float
        Sampling frequency (Hz).
    nperseg : int
        Samples per Welch segment (frequency resolution ``fs / nperseg``).
    n_segments : int
        Number of (50 % overlapping) segments averaged.
    name, unit : str
        What was analysed, and its unit (of the signal, not of the density).
    """

    frequency: np.ndarray
    psd: np.ndarray
    fs: float
    nperseg: int
    n_segments: int
    name: str = ""
    unit: str = ""

    @property
    def resolution(self) -> float:
        """The frequency resolution ``fs / nperseg`` (Hz)."""
        return self.fs / self.nperseg

    def moment(self, k: int) -> float:
        """Spectral moment ``m_k = integral f^k S(f) df`` (``f`` in Hz)."""
        return float(trapezoid(self.frequency ** k * self.psd, self.frequency))

    def band_power(self, f_low: float, f_high: float) -> float:
        """Variance in ``[f_low, f_high]`` Hz (``integral S(f) df``, unit^2)."""
        m = (self.frequency >= f_low) & (self.frequency <= f_high)
        if m.sum() < 2:
            return float(self.psd[m].sum() * self.resolution)
        return float(trapezoid(self.psd[m], self.frequency[m]))

    def peak_frequency(self) -> float:
        """Frequency of the highest peak (f > 0), refined by a parabola through the log-PSD of
        the three bins around it (Hz)."""
        return _refine_peak(self.frequency, self.psd, int(np.argmax(self._psd_no_dc())))

    def _psd_no_dc(self) -> np.ndarray:
        p = self.psd.copy()
        p[self.frequency <= 0] = -np.inf
        return p


@dataclass(frozen=True)
class CrossSpectrum:
    """Auto and cross spectral densities of an input ``x`` and an output ``y``.

    ``pxy`` is :func:`scipy.signal.csd`'s ``conj(X) Y`` form, so that ``pxy / pxx`` is the
    transfer function ``H(f)`` of ``y = h * x`` with ``H = sum h[n] exp(-2 pi i f n dt)``.
    """

    frequency: np.ndarray
    pxx: np.ndarray
    pyy: np.ndarray
    pxy: np.ndarray
    fs: float
    nperseg: int
    n_segments: int


def _refine_peak(f: np.ndarray, p: np.ndarray, i: int) -> float:
    if i <= 0 or i >= len(p) - 1:
        return float(f[i])
    y0, y1, y2 = np.log(np.maximum(p[i - 1: i + 2], np.finfo(float).tiny))
    den = y0 - 2 * y1 + y2
    if den >= 0:
        return float(f[i])
    delta = 0.5 * (y0 - y2) / den
    return float(f[i] + np.clip(delta, -0.5, 0.5) * (f[1] - f[0]))


def _uniform(t, cols):
    """The series on a uniform grid of the median interval: each stretch between gaps longer
    than :data:`LONG_GAP` intervals resampled on its own, a NaN sample between stretches;
    memory for the samples present."""
    t = np.asarray(t, float)
    dt, ok = uniform_time(t)
    if ok:
        return t, cols, 1.0 / dt
    cut = np.flatnonzero(np.diff(t) > LONG_GAP * dt) + 1
    grids, parts = [], [[] for _ in cols]
    for k, (a, b) in enumerate(zip(np.r_[0, cut], np.r_[cut, len(t)])):
        if k:                                   # the gap: one missing sample
            grids.append(grids[-1][-1:] + dt)
            for p in parts:
                p.append(np.array([np.nan]))
        tu = t[a] + dt * np.arange(int(np.floor((t[b - 1] - t[a]) / dt)) + 1)
        grids.append(tu)
        for p, c in zip(parts, cols):
            p.append(resample(t[a:b], np.asarray(c, float)[a:b], tu))
    return np.concatenate(grids), [np.concatenate(p) for p in parts], 1.0 / dt


def _segments(n: int, nperseg: int) -> int:
    step = nperseg - nperseg // 2
    return 0 if n < nperseg else 1 + (n - nperseg) // step


def _welch_runs(t, x, y=None, *, nperseg, max_gap, segments, window, detrend, name):
    cols = [np.asarray(x, float)] + ([np.asarray(y, float)] if y is not None else [])
    if len(cols[0]) != len(np.asarray(t)):
        raise ValueError(f"{name}: time and values have different lengths")
    t, cols, fs = _uniform(t, cols)
    cols = [fill_gaps(c, max_gap) for c in cols]
    mask = np.logical_and.reduce([np.isfinite(c) for c in cols])
    runs = contiguous_runs(mask)
    if not runs:
        raise ValueError(f"{name}: no valid samples")
    longest = max(b - a for a, b in runs)
    n_valid = int(mask.sum())
    if nperseg is None:
        if longest < 16:
            raise ValueError(f"{name}: the longest gap-free stretch has {longest} samples; "
                             "too short for a spectrum (16 needed)")
        nperseg = min(longest, max(16, int(2 * n_valid / (segments + 1))))
    nperseg = int(nperseg)
    if nperseg < 4:
        raise ValueError(f"{name}: the longest gap-free stretch has {longest} samples; "
                         "too short for a spectrum")
    if nperseg > longest:
        raise ValueError(f"argument 'nperseg': {nperseg} samples is longer than the longest "
                         f"gap-free stretch of {name} ({longest} samples)")
    acc = None
    total = 0
    for a, b in runs:
        k = _segments(b - a, nperseg)
        if k == 0:
            continue
        seg = [c[a:b] for c in cols]
        kw = dict(fs=fs, window=window, nperseg=nperseg, noverlap=nperseg // 2,
                  detrend=detrend)
        f, pxx = signal.welch(seg[0], **kw)
        parts = [pxx]
        if y is not None:
            _, pyy = signal.welch(seg[1], **kw)
            _, pxy = signal.csd(seg[0], seg[1], **kw)
            parts += [pyy, pxy]
        acc = [k * p for p in parts] if acc is None else [s + k * p for s, p in zip(acc, parts)]
        total += k
    return f, [s / total for s in acc], fs, nperseg, total


def welch_spectrum(t: np.ndarray, x: np.ndarray, *, nperseg: int | None = None,
                   max_gap: int = 10, segments: int = 4, window: str = "hann",
                   detrend: str | bool = "linear", name: str = "", unit: str = "") -> Spectrum:
    """Welch power spectral density of a gappy series.

    Parameters
    ----------
    t : (N,) ndarray
        Sample times in seconds (increasing; ideally uniform).
    x : (N,) ndarray
        Values; NaN are gaps.
    nperseg
        Samples per segment.  Default: as long as gives about ``segments`` 50 %-overlapping
        segments over the valid samples, capped by the longest gap-free stretch.
    max_gap
        Gaps of at most this many samples are filled by linear interpolation.
    window, detrend
        As :func:`scipy.signal.welch` (default Hann, linear detrend per segment).

    Returns
    -------
    Spectrum
        One-sided PSD in ``unit^2 / Hz``.
    """
    f, (pxx,), fs, nps, k = _welch_runs(t, x, nperseg=nperseg, max_gap=max_gap,
                                        segments=segments, window=window, detrend=detrend,
                                        name=name or "series")
    return Spectrum(frequency=f, psd=pxx, fs=fs, nperseg=nps, n_segments=k, name=name, unit=unit)


def cross_spectrum(t: np.ndarray, x: np.ndarray, y: np.ndarray, *, nperseg: int | None = None,
                   max_gap: int = 10, segments: int = 8, window: str = "hann",
                   detrend: str | bool = "linear", name: str = "") -> CrossSpectrum:
    """Auto and cross spectra of an input ``x`` and an output ``y`` sampled at the same ``t``
    (gaps of either leave both out); see :func:`welch_spectrum` for the parameters."""
    f, (pxx, pyy, pxy), fs, nps, k = _welch_runs(
        t, x, y, nperseg=nperseg, max_gap=max_gap, segments=segments, window=window,
        detrend=detrend, name=name or "series")
    return CrossSpectrum(frequency=f, pxx=pxx, pyy=pyy, pxy=pxy, fs=fs, nperseg=nps, n_segments=k)


@dataclass(frozen=True)
class DominantPeak:
    """A spectral peak: ``frequency`` (Hz, parabola-refined), ``period`` (s), ``psd`` at the
    peak bin (unit^2/Hz) and ``fraction`` of the total variance within +-2 bins (the Hann main
    lobe; about 0.9 for a pure sinusoid)."""

    frequency: float
    period: float
    psd: float
    fraction: float


def dominant_periods(spectrum: Spectrum, n: int = 3, *,
                     min_relative_height: float = 0.05) -> list[DominantPeak]:
    """The ``n`` highest local maxima of a spectrum (excluding f = 0), highest first.

    Peaks lower than ``min_relative_height`` times the highest are ignored.
    """
    p = spectrum._psd_no_dc()
    finite = np.where(np.isfinite(p), p, 0.0)
    peaks, _ = signal.find_peaks(np.concatenate([[0.0], finite, [0.0]]))
    peaks = peaks - 1
    peaks = peaks[(spectrum.frequency[peaks] > 0)]
    if len(peaks) == 0:
        return []
    top = finite[peaks].max()
    peaks = peaks[finite[peaks] >= min_relative_height * top]
    peaks = peaks[np.argsort(finite[peaks])[::-1]][:n]
    m0 = spectrum.moment(0)
    df = spectrum.resolution
    out = []
    for i in peaks:
        f = _refine_peak(spectrum.frequency, spectrum.psd, int(i))
        frac = spectrum.band_power(f - 2 * df, f + 2 * df) / m0 if m0 > 0 else float("nan")
        out.append(DominantPeak(frequency=f, period=1.0 / f if f > 0 else float("inf"),
                                psd=float(spectrum.psd[i]), fraction=float(frac)))
    return out
