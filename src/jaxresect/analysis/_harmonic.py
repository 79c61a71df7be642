"""Least-squares harmonic fit: amplitude and phase of a record at a given frequency.

Model (``tau = t - t_ref``, ``omega = 2 pi f``)::

    x(t) = c0 [+ c1 tau] + sum_k A_k cos(k omega tau + phi_k)
         = c0 [+ c1 tau] + sum_k (a_k cos(k omega tau) + b_k sin(k omega tau)),

so ``A_k = hypot(a_k, b_k)`` and ``phi_k = atan2(-b_k, a_k)``.  The phase is that of a cosine:
a response that peaks *later* than ``t_ref`` has a negative phase.  This is the Fourier analysis
of regular-wave model tests (ITTC 7.5-02-07-02.1) done by least squares, which needs neither a
whole number of periods nor gap-free data: gaps (NaN) are simply left out.

Uncertainty: with per-sample standard deviations ``sigma`` (the table's ``sigma_<dof>``), the
weighted least-squares covariance ``(A^T W A)^-1``, ``W = diag(1/sigma^2)``, propagated to
amplitude and phase to first order.  ``chi2_reduced`` says whether those sigmas explain the
scatter about the fit (about 1 if they do).  Without sigmas (or with ``uncertainty="residuals"``)
the covariance is scaled by the residual variance instead.

Both assume independent errors from frame to frame.  A smoothed series (the motion prior's
posterior) has errors correlated over several frames, which makes that covariance optimistic by
about the square root of the correlation length.  ``correlated=True`` multiplies it by the
integrated autocorrelation ``1 + 2 sum_l rho_l`` of the standardised residuals (summed over
lags ``l`` until the first ``rho_l <= 0``; Geyer's initial positive sequence), the variance
inflation of a mean of correlated samples; it stays close to 1 for independent errors.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from scipy import optimize

__all__ = ["HarmonicFit", "harmonic_fit"]


@dataclass(frozen=True)
class HarmonicFit:
    """Result of :func:`harmonic_fit` (units of the series; phases in degrees; times in s).

    Attributes
    ----------
    frequency, frequency_std : float
        Hz (``frequency_std`` is 0 unless the frequency was fitted too).
    amplitude, amplitude_std : float
        First-harmonic amplitude ``A_1`` and its standard deviation.
    phase_deg, phase_std_deg : float
        ``phi_1`` in ``(-180, 180]`` and its standard deviation.
    offset, trend : float
        ``c0`` (value at ``t_ref``) and ``c1`` (unit/s; 0 unless ``trend=True``).
    amplitudes, phases_deg, amplitude_stds, phase_stds_deg : tuple
        All harmonics ``k = 1 .. n_harmonics``.
    residual_rms : float
        RMS of the (unweighted) residuals.
    chi2_reduced : float
        ``sum(r^2 / sigma^2) / (n - p)`` (NaN without sigmas).
    n, n_params : int
        Samples used and parameters fitted.
    t_ref : float
        Time origin of the phase.
    uncertainty : str
        ``"sigmas"`` or ``"residuals"``: what the standard deviations come from.
    variance_inflation : float
        The factor applied to the covariance for correlated errors (1 unless ``correlated``).
    """

    frequency: float
    amplitude: float
    phase_deg: float
    amplitude_std: float
    phase_std_deg: float
    offset: float
    trend: float
    frequency_std: float
    residual_rms: float
    chi2_reduced: float
    n: int
    n_params: int
    t_ref: float
    uncertainty: str
    variance_inflation: float = 1.0
    amplitudes: tuple = field(default=())
    phases_deg: tuple = field(default=())
    amplitude_stds: tuple = field(default=())
    phase_stds_deg: tuple = field(default=())

    @property
    def period(self) -> float:
        return 1.0 / self.frequency

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """The fitted model at times ``t`` (s)."""
        tau = np.asarray(t, float) - self.t_ref
        w = 2 * np.pi * self.frequency
        x = self.offset + self.trend * tau
        for k, (a, p) in enumerate(zip(self.amplitudes, self.phases_deg), start=1):
            x = x + a * np.cos(k * w * tau + np.radians(p))
        return x

    def as_dict(self) -> dict:
        return asdict(self)


def _integrated_autocorrelation(z: np.ndarray, max_lag: int = 200) -> float:
    """``max(1, 1 + 2 sum_l rho_l)`` over lags until the first ``rho_l <= 0`` (NaN are gaps)."""
    ok = np.isfinite(z)
    z = np.where(ok, z - np.nanmean(z), 0.0)
    var = np.sum(z * z) / max(ok.sum(), 1)
    if var <= 0:
        return 1.0
    total = 0.0
    for lag in range(1, min(max_lag, len(z) // 4) + 1):
        pairs = ok[:-lag] & ok[lag:]
        if pairs.sum() < 10:
            break
        rho = np.sum(z[:-lag] * z[lag:]) / pairs.sum() / var
        if rho <= 0:
            break
        total += rho
    return max(1.0, 1.0 + 2.0 * total)


def _design(tau, f, n_harmonics, trend):
    w = 2 * np.pi * f
    cols = [np.ones_like(tau)] + ([tau] if trend else [])
    for k in range(1, n_harmonics + 1):
        cols += [np.cos(k * w * tau), np.sin(k * w * tau)]
    return np.stack(cols, axis=1)


def harmonic_fit(t: np.ndarray, x: np.ndarray, frequency: float, *,
                 sigma: np.ndarray | None = None, n_harmonics: int = 1, trend: bool = False,
                 t_ref: float = 0.0, fit_frequency: bool = False,
                 uncertainty: str | None = None, correlated: bool = False) -> HarmonicFit:
    """Fit ``x(t)`` by a constant (+ trend) and harmonics of ``frequency`` (see module docstring).

    Parameters
    ----------
    t : (N,) ndarray
        Seconds.
    x : (N,) ndarray
        Values (any unit); NaN samples are gaps and are left out.
    frequency
        Hz; the starting value when ``fit_frequency``.
    sigma : (N,) ndarray, optional
        Standard deviation of each sample (same unit as ``x``); used as weights and for the
        uncertainty.  Samples with non-finite or non-positive sigma are left out.
    n_harmonics
        Number of harmonics ``k omega`` fitted (1 = the wave frequency only).
    trend
        Also fit a linear drift ``c1 tau``.
    t_ref
        Time origin of the phase (s).
    fit_frequency
        Also adjust the frequency (non-linear least squares from ``frequency``).
    uncertainty
        ``"sigmas"`` (default when ``sigma`` is given) or ``"residuals"``.
    correlated
        Inflate the covariance by the residuals' integrated autocorrelation (for smoothed
        series; assumes uniform sampling, gaps allowed).
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    if t.shape != x.shape or t.ndim != 1:
        raise ValueError(f"arguments 't', 'x': expected two 1-D arrays of the same length, got "
                         f"{t.shape} and {x.shape}")
    if not (np.isfinite(frequency) and frequency > 0):
        raise ValueError(f"argument 'frequency': must be a positive number of Hz, got "
                         f"{frequency!r}")
    if int(n_harmonics) < 1:
        raise ValueError(f"argument 'n_harmonics': must be at least 1, got {n_harmonics!r}")
    ok = np.isfinite(t) & np.isfinite(x)
    if sigma is not None:
        sigma = np.broadcast_to(np.asarray(sigma, float), x.shape)
        ok &= np.isfinite(sigma) & (sigma > 0)
    if uncertainty is None:
        uncertainty = "sigmas" if sigma is not None else "residuals"
    if uncertainty not in ("sigmas", "residuals"):
        raise ValueError(f"argument 'uncertainty': expected 'sigmas' or 'residuals', got "
                         f"{uncertainty!r}")
    if uncertainty == "sigmas" and sigma is None:
        raise ValueError("argument 'uncertainty': 'sigmas' needs the argument 'sigma'")
    tau = t[ok] - t_ref
    xv = x[ok]
    wts = 1.0 / sigma[ok] if sigma is not None else np.ones_like(xv)
    nh = int(n_harmonics)
    p_lin = 1 + int(trend) + 2 * nh
    n_par = p_lin + int(fit_frequency)
    if len(xv) <= n_par:
        raise ValueError(f"harmonic fit: {len(xv)} valid samples for {n_par} parameters")

    def lin(f):
        A = _design(tau, f, nh, trend)
        coef, *_ = np.linalg.lstsq(A * wts[:, None], xv * wts, rcond=None)
        return A, coef

    f = float(frequency)
    A, coef = lin(f)
    if fit_frequency:
        def res(p):
            return (_design(tau, p[0], nh, trend) @ p[1:] - xv) * wts

        def jac(p):
            Am = _design(tau, p[0], nh, trend)
            c = p[2 + int(trend):]  # skip f and c0 (and c1)
            w = 2 * np.pi * p[0]
            dfc = np.zeros_like(tau)
            for k in range(1, nh + 1):
                a, b = c[2 * (k - 1)], c[2 * (k - 1) + 1]
                dfc += 2 * np.pi * k * tau * (-a * np.sin(k * w * tau) + b * np.cos(k * w * tau))
            return np.column_stack([dfc, Am]) * wts[:, None]

        sol = optimize.least_squares(res, np.concatenate([[f], coef]), jac=jac, method="lm",
                                     x_scale="jac")
        f, coef = float(sol.x[0]), sol.x[1:]
        A = _design(tau, f, nh, trend)
        J = jac(sol.x)
    else:
        J = A * wts[:, None]
    r = A @ coef - xv
    dof = len(xv) - n_par
    chi2 = float(np.sum((r * wts) ** 2) / dof) if sigma is not None else float("nan")
    cov = np.linalg.pinv(J.T @ J)
    if uncertainty == "residuals":
        cov = cov * (np.sum((r * wts) ** 2) / dof)
    inflation = 1.0
    if correlated:
        z = np.full(len(x), np.nan)
        z[ok] = r * wts
        inflation = _integrated_autocorrelation(z)
        cov = cov * inflation
    off = int(fit_frequency)
    cc = coef
    amps, phs, astd, pstd = [], [], [], []
    base = 1 + int(trend)
    for k in range(nh):
        i = base + 2 * k
        a, b = cc[i], cc[i + 1]
        amp = float(np.hypot(a, b))
        C = cov[off + i: off + i + 2, off + i: off + i + 2]
        # d amp / d(a, b) and d phi / d(a, b) for phi = atan2(-b, a)
        ga = np.array([a, b]) / amp if amp > 0 else np.zeros(2)
        gp = np.array([b, -a]) / amp ** 2 if amp > 0 else np.zeros(2)
        amps.append(amp)
        phs.append(float(np.degrees(np.arctan2(-b, a))))
        astd.append(float(np.sqrt(max(ga @ C @ ga, 0.0))))
        pstd.append(float(np.degrees(np.sqrt(max(gp @ C @ gp, 0.0)))))
    return HarmonicFit(
        frequency=f, amplitude=amps[0], phase_deg=phs[0], amplitude_std=astd[0],
        phase_std_deg=pstd[0], offset=float(cc[0]), trend=float(cc[1]) if trend else 0.0,
        frequency_std=float(np.sqrt(max(cov[0, 0], 0.0))) if fit_frequency else 0.0,
        residual_rms=float(np.sqrt(np.mean(r ** 2))), chi2_reduced=chi2, n=int(len(xv)),
        n_params=n_par, t_ref=float(t_ref), uncertainty=uncertainty,
        variance_inflation=float(inflation), amplitudes=tuple(amps),
        phases_deg=tuple(phs), amplitude_stds=tuple(astd), phase_stds_deg=tuple(pstd))
