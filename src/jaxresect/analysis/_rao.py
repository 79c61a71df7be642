"""Response amplitude operators (RAO) of the six degrees of freedom.

Two estimates:

* **Harmonic** (regular-wave tests): the first-harmonic amplitude and phase of each degree of
  freedom (:func:`~jaxresect.analysis.harmonic_fit`) divided by those of the wave, at the wave
  frequency.  ``|RAO| = A_dof / A_wave`` (m/m for surge, sway, heave; deg/m for roll, pitch,
  yaw) and ``phase = phi_dof - phi_wave`` in degrees (positive: the motion leads the wave), in
  ``(-180, 180]``.  The wave is either given (amplitude and period; its phase at ``t_ref``
  defaults to 0, i.e. a crest at ``t_ref``) or fitted to a wave record.  The standard deviations
  combine the motion fit's (from the 6DOF sigmas) and the wave fit's (from its residuals; 0 for
  a given wave) to first order.
* **Spectral** (irregular waves): the H1 transfer-function estimate
  ``H(f) = S_eta,x(f) / S_eta,eta(f)`` from Welch cross spectra of the wave record resampled on
  the video clock, with the coherence ``gamma^2`` and the random errors of Bendat & Piersol
  (*Random Data*, 4th ed., eq. 9.90, 9.91) ``sd|H| / |H| = sqrt(1 - gamma^2) /
  (|gamma| sqrt(2 n_d))`` and ``sd(phase) = the same in radians``, ``n_d`` the number of averaged
  segments.  Measurement noise of the 6DOF (their sigmas) enters through the coherence.

The wave record and the video must share a clock (the table's ``time`` column); the elevation is
wherever the wave probe is, and a phase is only meaningful relative to that point.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..io import WaveRecord, read_wave_record, write_wave_record
from ._harmonic import HarmonicFit, harmonic_fit
from ._series import DOF_UNITS, DOFS, MotionSeries, resample
from ._spectra import cross_spectrum, welch_spectrum

__all__ = ["WaveRecord", "read_wave_record", "write_wave_record", "RaoEstimate",
           "regular_wave_rao", "wave_record_rao", "SpectralRao", "spectral_rao",
           "transfer_function"]


@dataclass(frozen=True)
class RaoEstimate:
    """Harmonic RAO of one degree of freedom at one wave frequency.

    ``magnitude`` in m/m (translations) or deg/m (rotations), ``phase_deg`` = motion phase minus
    wave phase (cosine phases, degrees); ``*_std`` their standard deviations.  ``response`` is
    the motion's :class:`HarmonicFit`, ``wave`` the wave's (``None`` for a given regular wave).
    """

    dof: str
    unit: str
    frequency: float
    magnitude: float
    magnitude_std: float
    phase_deg: float
    phase_std_deg: float
    wave_amplitude: float
    wave_amplitude_std: float
    wave_phase_deg: float
    wave_phase_std_deg: float
    response: HarmonicFit
    wave: HarmonicFit | None = None

    @property
    def period(self) -> float:
        return 1.0 / self.frequency

    def as_dict(self) -> dict:
        d = asdict(self)
        d["period"] = self.period
        return d


def _wrap(deg: float) -> float:
    w = (deg + 180.0) % 360.0 - 180.0
    return 180.0 if w == -180.0 else float(w)


def _rao(dof, fit: HarmonicFit, a_w, sa_w, p_w, sp_w, wave_fit=None) -> RaoEstimate:
    unit = "m/m" if DOF_UNITS[dof] == "m" else "deg/m"
    mag = fit.amplitude / a_w
    rel = np.hypot(fit.amplitude_std / fit.amplitude if fit.amplitude > 0 else np.inf,
                   sa_w / a_w)
    return RaoEstimate(
        dof=dof, unit=unit, frequency=fit.frequency, magnitude=float(mag),
        magnitude_std=float(mag * rel) if fit.amplitude > 0 else float(fit.amplitude_std / a_w),
        phase_deg=_wrap(fit.phase_deg - p_w),
        phase_std_deg=float(np.hypot(fit.phase_std_deg, sp_w)),
        wave_amplitude=float(a_w), wave_amplitude_std=float(sa_w), wave_phase_deg=float(p_w),
        wave_phase_std_deg=float(sp_w), response=fit, wave=wave_fit)


def _fit_dofs(series: MotionSeries, frequency, dofs, **kw) -> dict[str, HarmonicFit]:
    out = {}
    for d in dofs:
        s = series.sigma(d)
        sigma = s if np.isfinite(s[series.valid]).all() and series.valid.any() else None
        out[d] = harmonic_fit(series.time, series[d], frequency, sigma=sigma, **kw)
    return out


def regular_wave_rao(series: MotionSeries, *, amplitude: float, period: float,
                     wave_phase_deg: float = 0.0, t_ref: float = 0.0, dofs=DOFS,
                     n_harmonics: int = 1, trend: bool = False,
                     correlated: bool = False) -> dict[str, RaoEstimate]:
    """Harmonic RAOs for a regular wave of given ``amplitude`` (m, half the wave height) and
    ``period`` (s), the wave being ``amplitude cos(2 pi (t - t_ref) / period + wave_phase)``.

    The wave is taken as exact; the RAO standard deviations come from the 6DOF sigmas
    (``correlated``: inflated for errors correlated between frames, as after smoothing; see
    :func:`~jaxresect.analysis.harmonic_fit`).
    """
    if not (np.isfinite(amplitude) and amplitude > 0):
        raise ValueError(f"argument 'amplitude': must be a positive number of metres, got "
                         f"{amplitude!r}")
    if not (np.isfinite(period) and period > 0):
        raise ValueError(f"argument 'period': must be a positive number of seconds, got {period!r}")
    fits = _fit_dofs(series, 1.0 / period, dofs, t_ref=t_ref, n_harmonics=n_harmonics,
                     trend=trend, correlated=correlated)
    return {d: _rao(d, f, amplitude, 0.0, wave_phase_deg, 0.0) for d, f in fits.items()}


def wave_record_rao(series: MotionSeries, waves: WaveRecord, *, period: float | None = None,
                    t_ref: float = 0.0, dofs=DOFS, n_harmonics: int = 1,
                    trend: bool = False, correlated: bool = False) -> dict[str, RaoEstimate]:
    """Harmonic RAOs against a (regular) wave record.

    The wave's frequency is ``1/period`` when given, otherwise the record's spectral peak refined
    by a non-linear harmonic fit.  Only the part of the wave record that overlaps the video is
    used.  The wave's amplitude and phase come from a harmonic fit of the record (uncertainty
    from its residuals); each degree of freedom is fitted at the same frequency (``correlated``
    as in :func:`regular_wave_rao`).
    """
    t, eta = _overlap(series, waves)
    if period is not None:
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"argument 'period': must be a positive number of seconds, got "
                             f"{period!r}")
        wfit = harmonic_fit(t, eta, 1.0 / period, t_ref=t_ref, n_harmonics=n_harmonics,
                            trend=trend)
    else:
        f0 = welch_spectrum(t, eta, name=waves.path or "wave record").peak_frequency()
        wfit = harmonic_fit(t, eta, f0, t_ref=t_ref, n_harmonics=n_harmonics, trend=trend,
                            fit_frequency=True)
    fits = _fit_dofs(series, wfit.frequency, dofs, t_ref=t_ref, n_harmonics=n_harmonics,
                     trend=trend, correlated=correlated)
    return {d: _rao(d, f, wfit.amplitude, wfit.amplitude_std, wfit.phase_deg, wfit.phase_std_deg,
                    wfit) for d, f in fits.items()}


def _overlap(series: MotionSeries, waves: WaveRecord):
    t0, t1 = series.time[0], series.time[-1]
    m = (waves.time >= t0) & (waves.time <= t1)
    src = waves.path or "wave record"
    if m.sum() < 8:
        raise ValueError(f"{src}: only {int(m.sum())} samples between {t0:.3f} s and {t1:.3f} s, "
                         "the span of the video (do the clocks agree?)")
    return waves.time[m], waves.elevation[m]


@dataclass(frozen=True)
class SpectralRao:
    """Spectral (H1) RAO of one degree of freedom: arrays over ``frequency`` (Hz).

    ``magnitude`` (m/m or deg/m), ``phase_deg``, ``coherence`` (``gamma^2``, 0..1), the
    Bendat & Piersol random errors ``magnitude_std``, ``phase_std_deg``, and the wave's own
    spectral density ``wave_psd`` (m^2/Hz; the RAO means little where it is small).
    """

    dof: str
    unit: str
    frequency: np.ndarray
    magnitude: np.ndarray
    phase_deg: np.ndarray
    coherence: np.ndarray
    magnitude_std: np.ndarray
    phase_std_deg: np.ndarray
    wave_psd: np.ndarray
    n_segments: int


def transfer_function(t: np.ndarray, x: np.ndarray, y: np.ndarray, **welch_kw):
    """H1 estimate of the transfer function from ``x`` to ``y`` (both sampled at ``t``).

    Returns ``(frequency, H, coherence, magnitude_rel_std, n_segments)``, ``H`` complex with the
    convention that ``x = cos(2 pi f t)`` gives ``y = |H| cos(2 pi f t + angle(H))``.
    """
    f, H, coh, rel, cs = _h1(t, x, y, **welch_kw)
    return f, H, coh, rel, cs.n_segments


def _h1(t, x, y, **welch_kw):
    cs = cross_spectrum(t, x, y, **welch_kw)
    with np.errstate(divide="ignore", invalid="ignore"):
        H = cs.pxy / cs.pxx
        coh = np.clip(np.abs(cs.pxy) ** 2 / (cs.pxx * cs.pyy), 0.0, 1.0)
        rel = np.sqrt(1.0 - coh) / (np.sqrt(coh) * np.sqrt(2.0 * cs.n_segments))
    return cs.frequency, H, coh, rel, cs


def spectral_rao(series: MotionSeries, waves: WaveRecord, *, dofs=DOFS, nperseg: int | None = None,
                 segments: int = 8) -> dict[str, SpectralRao]:
    """Spectral (H1) RAOs of an irregular-wave test; the wave record is interpolated linearly
    at the video's frame times (see the module docstring)."""
    eta = resample(waves.time, waves.elevation, series.time)
    if np.isfinite(eta).sum() < 16:
        raise ValueError(f"{waves.path or 'wave record'}: fewer than 16 samples overlap the video")
    out = {}
    for d in dofs:
        f, H, coh, rel, cs = _h1(series.time, eta, series[d], nperseg=nperseg,
                                 segments=segments, name=d)
        unit = "m/m" if DOF_UNITS[d] == "m" else "deg/m"
        out[d] = SpectralRao(dof=d, unit=unit, frequency=f, magnitude=np.abs(H),
                             phase_deg=np.degrees(np.angle(H)), coherence=coh,
                             magnitude_std=np.abs(H) * rel, phase_std_deg=np.degrees(rel),
                             wave_psd=cs.pxx, n_segments=cs.n_segments)
    return out
