"""Free-decay tests: natural period and damping ratio of one degree of freedom.

Two estimates from the same record, after ``t_start`` (default: the release, see
:func:`free_decay`):

* **Logarithmic decrement.**  Successive extrema ``e_k`` (maxima and minima, alternating, each
  refined by the vertex of a least-squares parabola over +-1/12 of a period) are differenced,
  ``h_k = |e_{k+1} - e_k|`` (the double amplitudes of the half cycles), which removes the
  unknown equilibrium; a straight line through ``ln h_k`` against ``k`` (weighted by ``h_k``, as
  ``sd(ln h_k) ~ sd(h_k) / h_k``) has slope ``-delta / 2``, where ``delta`` is the decrement per
  full cycle.  ``zeta = delta / sqrt(4 pi^2 + delta^2)``; the damped period ``T_d`` is twice the
  slope of the extremum times against ``k``; ``T_n = T_d sqrt(1 - zeta^2)``.  Extrema closer
  than ``noise_floor`` (default 5 x the noise estimated from the second differences) to their
  predecessor end the series.
* **Damped-sinusoid fit.**  Non-linear least squares (:func:`scipy.optimize.least_squares`) of
  ``x = c + exp(-zeta omega_n tau) (a cos(omega_d tau) + b sin(omega_d tau))``, ``tau = t -
  t_start``, ``omega_d = omega_n sqrt(1 - zeta^2)``, started from the decrement estimate; standard
  deviations from the Jacobian, scaled by the residual variance (or from ``sigma``).

Both assume linear damping; a decrement that changes with amplitude (quadratic damping) shows up
as curvature of ``ln h_k`` and in ``decrement_residual``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import optimize, signal

__all__ = ["FreeDecay", "free_decay"]


@dataclass(frozen=True)
class FreeDecay:
    """Result of :func:`free_decay` (periods in s, damping ratios dimensionless).

    Attributes
    ----------
    t_start : float
        Start of the analysed part (s).
    extrema_time, extrema_value : ndarray
        The alternating extrema used by the decrement.
    log_decrement, log_decrement_std : float
        ``delta`` per full cycle, from the regression of ``ln h_k``.
    damping_ratio, damped_period, natural_period : float
        From the decrement.
    decrement_residual : float
        RMS of the (unweighted) regression residuals of ``ln h_k`` (0 for perfectly linear
        damping without noise).
    fit_damping_ratio, fit_damping_ratio_std, fit_natural_period, fit_natural_period_std,
    fit_damped_period, fit_amplitude, fit_offset, fit_residual_rms, fit_phase_deg : float
        From the damped-sinusoid fit: ``x = fit_offset + fit_amplitude exp(-zeta omega_n tau)
        cos(omega_d tau + fit_phase)``; ``fit_offset`` is the equilibrium.
    """

    t_start: float
    extrema_time: np.ndarray
    extrema_value: np.ndarray
    log_decrement: float
    log_decrement_std: float
    damping_ratio: float
    damped_period: float
    natural_period: float
    decrement_residual: float
    fit_damping_ratio: float
    fit_damping_ratio_std: float
    fit_natural_period: float
    fit_natural_period_std: float
    fit_damped_period: float
    fit_amplitude: float
    fit_offset: float
    fit_residual_rms: float
    fit_phase_deg: float

    def as_dict(self) -> dict:
        d = asdict(self)
        d["extrema_time"] = self.extrema_time.tolist()
        d["extrema_value"] = self.extrema_value.tolist()
        return d

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """The fitted damped sinusoid at ``t`` (s); NaN before ``t_start``."""
        tau = np.asarray(t, float) - self.t_start
        wn = 2 * np.pi / self.fit_natural_period
        z = self.fit_damping_ratio
        x = self.fit_offset + self.fit_amplitude * np.exp(-z * wn * tau) * np.cos(
            wn * np.sqrt(1 - z ** 2) * tau + np.radians(self.fit_phase_deg))
        return np.where(tau >= 0, x, np.nan)


def _vertex(t, x, i, hw):
    """Extremum near sample ``i``: vertex of a least-squares parabola through the samples
    ``i - hw .. i + hw`` (fewer noise-induced bias than the raw sample); the sample itself when
    the vertex falls outside that window."""
    a, b = max(i - hw, 0), min(i + hw + 1, len(x))
    tt, xx = t[a:b], x[a:b]
    m = np.isfinite(xx)
    if m.sum() < 3:
        return t[i], x[i]
    c2, c1, c0 = np.polyfit(tt[m] - t[i], xx[m], 2)
    if c2 == 0:
        return t[i], x[i]
    dv = -c1 / (2 * c2)
    if not (tt[0] - t[i] <= dv <= tt[-1] - t[i]):
        return t[i], x[i]
    return t[i] + dv, c0 - c1 * c1 / (4 * c2)


def _noise(x):
    d2 = np.diff(x[np.isfinite(x)], 2)
    if len(d2) < 3:
        return 0.0
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))


def free_decay(t: np.ndarray, x: np.ndarray, *, t_start: float | None = None,
               t_end: float | None = None, sigma: np.ndarray | None = None,
               noise_floor: float | None = None, min_extrema: int = 4) -> FreeDecay:
    """Natural period and damping ratio of a free-decay record (see the module docstring).

    Parameters
    ----------
    t, x : (N,) ndarray
        Seconds and the decaying degree of freedom (any unit; NaN gaps).
    t_start, t_end
        The part analysed (s).  Default start: the release, taken as the last sample within 6
        noise sd of the largest ``|x - median|`` before the record swings back to half of it
        (so a record that begins with the structure held starts where it lets go).
    sigma : (N,) ndarray, optional
        Per-sample standard deviations for the fit's weights and uncertainty.
    noise_floor
        Extrema closer than this to their neighbours (``h_k``, unit of ``x``) are not used.
    min_extrema
        At least this many extrema are needed (``ValueError`` otherwise).
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    if t.shape != x.shape or t.ndim != 1:
        raise ValueError(f"arguments 't', 'x': expected two 1-D arrays of the same length, got "
                         f"{t.shape} and {x.shape}")
    ok = np.isfinite(x) & np.isfinite(t)
    if ok.sum() < 16:
        raise ValueError(f"free decay: {int(ok.sum())} valid samples; too few")
    if t_start is None:
        # the release: the last sample within 6 noise sd of the largest excursion before the
        # record first swings back to half of it (a structure held before release gives a
        # plateau, whose end is the release)
        dev = np.where(ok, np.abs(x - np.nanmedian(x)), -np.inf)
        i = int(np.argmax(dev))
        later = np.flatnonzero(ok[i:] & (dev[i:] < 0.5 * dev[i]))
        k = i + int(later[0]) if len(later) else len(x)
        near = np.flatnonzero(dev[i:k] >= dev[i] - 6 * _noise(x))
        j = i + int(near[-1])
        t_start = float(t[j])
    sel = (t >= t_start) & (t <= (t_end if t_end is not None else np.inf))
    ts, xs = t[sel], x[sel]
    ss = None if sigma is None else np.broadcast_to(np.asarray(sigma, float), x.shape)[sel]
    if np.isfinite(xs).sum() < 16:
        raise ValueError(f"argument 't_start': fewer than 16 valid samples after {t_start:.3f} s")
    dt = float(np.median(np.diff(ts)))
    # A first period from the spectrum of the analysed part.
    xf = np.where(np.isfinite(xs), xs, np.nanmean(xs))
    nfft = int(2 ** np.ceil(np.log2(len(xf) * 8)))
    f, p = signal.periodogram(xf - xf.mean(), fs=1 / dt, nfft=nfft, detrend="linear")
    f0 = f[1:][np.argmax(p[1:])]
    noise = _noise(xs)
    floor = noise_floor if noise_floor is not None else 5 * noise
    dist = max(1, int(0.35 / f0 / dt))
    prom = max(2 * noise, 1e-300)
    imax, _ = signal.find_peaks(xf, distance=dist, prominence=prom)
    imin, _ = signal.find_peaks(-xf, distance=dist, prominence=prom)
    idx = sorted([(i, 1) for i in imax] + [(i, -1) for i in imin])
    # keep alternating extrema (the most extreme of a same-sign run)
    alt: list[tuple[int, int]] = []
    for i, s in idx:
        if alt and alt[-1][1] == s:
            if s * xf[i] > s * xf[alt[-1][0]]:
                alt[-1] = (i, s)
        else:
            alt.append((i, s))
    # the first sample itself is an extremum when the record starts at the release
    if alt and alt[0][0] > 0 and np.isfinite(xs[0]):
        s0 = -alt[0][1]
        if s0 * (xs[0] - xf[alt[0][0]]) > floor:
            alt.insert(0, (0, s0))
    hw = max(1, int(round(1.0 / (12 * f0 * dt))))
    ext = [_vertex(ts, xs, i, hw) for i, _ in alt]
    te = np.array([e[0] for e in ext])
    xe = np.array([e[1] for e in ext])
    h = np.abs(np.diff(xe))
    n_use = len(h)
    below = np.flatnonzero(h < floor)
    if len(below):
        n_use = int(below[0])
    if n_use + 1 < min_extrema:
        raise ValueError(f"free decay: only {n_use + 1} usable extrema after {t_start:.3f} s "
                         f"(need {min_extrema}; is this a decay record?)")
    te, xe, h = te[: n_use + 1], xe[: n_use + 1], h[:n_use]
    k = np.arange(n_use)
    A = np.column_stack([np.ones(n_use), k])
    wk = h / h[0]  # sd(ln h) ~ sd(h) / h: weight the large half cycles more
    coef, *_ = np.linalg.lstsq(A * wk[:, None], np.log(h) * wk, rcond=None)
    r = np.log(h) - A @ coef
    dof = max(n_use - 2, 1)
    cov = np.linalg.pinv((A * wk[:, None]).T @ (A * wk[:, None])) * ((r * wk) @ (r * wk) / dof)
    delta = -2 * coef[1]
    delta_std = 2 * float(np.sqrt(max(cov[1, 1], 0.0))) if n_use > 2 else float("nan")
    zeta = delta / np.sqrt(4 * np.pi ** 2 + delta ** 2)
    kt = np.arange(len(te))
    td = 2 * np.polyfit(kt, te, 1)[0]
    tn = td * np.sqrt(max(1 - zeta ** 2, 0.0))

    # Damped-sinusoid fit, started from the decrement estimate.
    m = np.isfinite(xs)
    tau = ts[m] - t_start
    xv = xs[m]
    w = 1.0 / ss[m] if ss is not None and np.all(np.isfinite(ss[m]) & (ss[m] > 0)) else None
    c0 = float(np.mean(xe[-2:]))  # the last maximum and minimum straddle the equilibrium

    def model(p):
        c, a, b, tn_, z = p
        wn = 2 * np.pi / tn_
        wd = wn * np.sqrt(1 - z ** 2)
        return c + np.exp(-z * wn * tau) * (a * np.cos(wd * tau) + b * np.sin(wd * tau))

    def res(p):
        r_ = model(p) - xv
        return r_ * w if w is not None else r_

    p0 = np.array([c0, xv[0] - c0, 0.0, max(tn, 2 * dt), float(np.clip(zeta, 1e-4, 0.9))])
    sol = optimize.least_squares(res, p0, bounds=([-np.inf, -np.inf, -np.inf, 2 * dt, 0.0],
                                                  [np.inf, np.inf, np.inf, np.inf, 0.999]),
                                 x_scale="jac")
    J = sol.jac
    rr = sol.fun
    dof_f = max(len(xv) - 5, 1)
    covf = np.linalg.pinv(J.T @ J)
    if w is None:
        covf = covf * (rr @ rr / dof_f)
    c, a, b, tnf, zf = sol.x
    amp = float(np.hypot(a, b))
    resid = model(sol.x) - xv
    out = FreeDecay(
        t_start=float(t_start), extrema_time=te, extrema_value=xe, log_decrement=float(delta),
        log_decrement_std=delta_std, damping_ratio=float(zeta), damped_period=float(td),
        natural_period=float(tn), decrement_residual=float(np.sqrt(np.mean(r ** 2))),
        fit_damping_ratio=float(zf), fit_damping_ratio_std=float(np.sqrt(max(covf[4, 4], 0.0))),
        fit_natural_period=float(tnf),
        fit_natural_period_std=float(np.sqrt(max(covf[3, 3], 0.0))),
        fit_damped_period=float(tnf / np.sqrt(1 - zf ** 2)), fit_amplitude=amp,
        fit_offset=float(c), fit_residual_rms=float(np.sqrt(np.mean(resid ** 2))),
        fit_phase_deg=float(np.degrees(np.arctan2(-b, a))))
    return out
