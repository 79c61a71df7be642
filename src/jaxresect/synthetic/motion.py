"""Wave-driven 6DOF motion of a floating structure, and 6DOF <-> camera-pose conversions.

Conventions (``docs/conventions.md``, stated once here and used everywhere in the simulator):

* The camera's object -> camera pose at time ``t`` is ``T_co(t) = [R_co | t_co]`` (OpenCV form,
  ``X_cam = R_co X + t_co``); the reference pose is ``T_co(ref)`` (the structure at rest).
* ``T_rel(t) = T_co(ref)^-1 @ T_co(t)``, i.e. ``R_rel = R_ref^T R_co`` and
  ``d = R_ref^T (t_co - t_ref)``.  A structure point with coordinates ``p`` is, at time t, at
  ``R_rel p + d`` in the reference structure axes.  Conversely ``R_co = R_ref R_rel`` and
  ``t_co = R_ref d + t_ref``.
* ``R_rel = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (marine ZYX,
  :func:`jaxresect.rotations.rpy_to_matrix`).
* The translation reported about a reference point ``p0`` (e.g. the centre of gravity) is the
  displacement of that point, ``d + (R_rel - I) p0``; about the structure origin it is ``d``.

Arrays called ``sixdof`` are ``(..., 6)`` in the order :data:`DOF_NAMES` with translations in
metres and rotations in **radians**; tables (``truth.csv``) carry degrees.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._runtime import compile as _compile
from ..rotations import matrix_to_rpy as _matrix_to_rpy
from ..rotations import rpy_to_matrix as _rpy_to_matrix
from ..rotations import so3_exp as _so3_exp
from ..rotations import so3_log_compiled as so3_log

__all__ = [
    "DOF_NAMES",
    "RegularWaves",
    "JonswapWaves",
    "jonswap_spectrum",
    "sixdof_to_pose",
    "pose_to_sixdof",
    "sixdof_about_point",
    "sixdof_relative_to",
]

DOF_NAMES = ("surge", "sway", "heave", "roll", "pitch", "yaw")
"""The six degrees of freedom, in the order of every ``(..., 6)`` array."""

GRAVITY = 9.80665  # m / s^2


def _vec6(name: str, value) -> np.ndarray:
    v = np.asarray(value, dtype=float).ravel()
    if v.shape != (6,):
        raise ValueError(f"argument {name!r}: expected 6 values ({', '.join(DOF_NAMES)}), "
                         f"got {v.size}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"argument {name!r}: contains non-finite values")
    return v


def _to_si(v: np.ndarray) -> np.ndarray:
    """(surge, sway, heave in m, roll, pitch, yaw in degrees) -> metres and radians."""
    return np.concatenate([v[:3], np.deg2rad(v[3:])])


@dataclass(frozen=True)
class RegularWaves:
    """Regular-wave motion: each degree of freedom is a sinusoid about the reference point.

    ``x_k(t) = A_k sin(2 pi t / T_k + phi_k) + drift_k t``

    Attributes
    ----------
    amplitude : (6,) surge, sway, heave in metres; roll, pitch, yaw in degrees.
    period : (6,) seconds, each > 0.
    phase : (6,) degrees.
    drift : (6,) a steady drift per second (m/s and deg/s), e.g. to take targets out of the image.
    """

    amplitude: tuple = (0.03, 0.04, 0.05, 2.0, 1.5, 1.0)
    period: tuple = (4.1, 3.6, 3.0, 3.3, 2.7, 4.6)
    phase: tuple = (0.0, 40.0, 80.0, 120.0, 160.0, 200.0)
    drift: tuple = (0.0,) * 6

    def __post_init__(self):
        if np.any(_vec6("period", self.period) <= 0):
            raise ValueError("argument 'period': every period must be positive (seconds)")
        _vec6("amplitude", self.amplitude)
        _vec6("phase", self.phase)
        _vec6("drift", self.drift)

    def sixdof(self, t) -> np.ndarray:
        """Motion at times ``t`` (seconds, ``(F,)``): ``(F, 6)`` in metres and radians."""
        t = np.asarray(t, dtype=float)[..., None]
        A = _to_si(_vec6("amplitude", self.amplitude))
        w = 2 * np.pi / _vec6("period", self.period)
        ph = np.deg2rad(_vec6("phase", self.phase))
        return A * np.sin(w * t + ph) + _to_si(_vec6("drift", self.drift)) * t


@dataclass(frozen=True)
class Shifted:
    """A motion seen by a camera whose clock is ``offset`` seconds behind camera 0's: its frame
    at its own time ``t`` shows ``motion`` at ``t + offset``."""

    motion: object
    offset: float = 0.0

    def sixdof(self, t) -> np.ndarray:
        return self.motion.sixdof(np.asarray(t, dtype=float) + self.offset)


def jonswap_spectrum(omega, hs: float, tp: float, gamma: float = 3.3) -> np.ndarray:
    """The JONSWAP wave spectrum ``S(omega)`` in m^2 s / rad.

    ``S(w) = alpha g^2 w^-5 exp(-5/4 (wp / w)^4) gamma^r``,
    ``r = exp(-(w - wp)^2 / (2 sigma^2 wp^2))``, ``sigma = 0.07`` for ``w <= wp`` else ``0.09``,
    with ``wp = 2 pi / tp`` and ``alpha`` chosen (numerically) so that the zeroth moment is
    ``m0 = (hs / 4)^2``, i.e. the significant wave height ``Hs = 4 sqrt(m0)`` is exactly ``hs``.

    Parameters
    ----------
    omega : (...,) angular frequencies, rad/s (> 0).
    hs : significant wave height, metres.
    tp : peak period, seconds.
    gamma : peak enhancement factor (1 gives Pierson-Moskowitz; 3.3 is the JONSWAP mean).
    """
    if not (hs > 0 and tp > 0 and gamma >= 1):
        raise ValueError(f"jonswap_spectrum: need hs > 0, tp > 0 and gamma >= 1, got "
                         f"hs={hs}, tp={tp}, gamma={gamma}")
    wp = 2 * np.pi / tp

    def shape(w):
        w = np.asarray(w, dtype=float)
        ws = np.where(w > 0, w, 1.0)
        sigma = np.where(ws <= wp, 0.07, 0.09)
        r = np.exp(-((ws - wp) ** 2) / (2 * sigma**2 * wp**2))
        s = GRAVITY**2 * ws**-5.0 * np.exp(-1.25 * (wp / ws) ** 4) * gamma**r
        return np.where(w > 0, s, 0.0)

    grid = np.linspace(0.2 * wp, 12 * wp, 40001)
    s = shape(grid)
    m0 = float(np.sum((s[1:] + s[:-1]) * np.diff(grid)) / 2)
    return shape(omega) * (hs**2 / 16) / m0


@dataclass(frozen=True)
class JonswapWaves:
    """Irregular-wave motion from a JONSWAP spectrum, through a simple linear response.

    The elevation is ``eta(t) = sum_i a_i cos(w_i t + e_i)`` with ``a_i = sqrt(2 S(w_i) dw)``
    (:func:`jonswap_spectrum`) and random phases ``e_i`` (seeded).  Each degree of freedom
    responds linearly with a constant gain and phase lag (a deliberately simple response
    amplitude operator, not a hydrodynamic model): translations follow the elevation
    (``response_k`` metres per metre), rotations the wave slope ``k_i a_i`` with
    ``k_i = w_i^2 / g`` (deep water; ``response_k`` radians per radian of slope).

    Attributes
    ----------
    hs : significant wave height, metres.
    tp : peak period, seconds.
    gamma : JONSWAP peak enhancement factor.
    response : (6,) gains per degree of freedom (see above).
    lag : (6,) phase lags in degrees.
    n_components : number of frequency components, spread over ``[0.5, 3.5] * 2 pi / tp``.
    seed : seed of the random phases and frequency jitter.
    drift : (6,) steady drift per second (m/s and deg/s).
    """

    hs: float = 0.12
    tp: float = 3.0
    gamma: float = 3.3
    response: tuple = (0.3, 0.4, 0.9, 0.9, 0.7, 0.25)
    lag: tuple = (90.0, 0.0, 10.0, 60.0, 100.0, 30.0)
    n_components: int = 200
    seed: int = 0
    drift: tuple = (0.0,) * 6
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        jonswap_spectrum(1.0, self.hs, self.tp, self.gamma)  # validates
        _vec6("response", self.response)
        _vec6("lag", self.lag)
        _vec6("drift", self.drift)
        if int(self.n_components) < 1:
            raise ValueError("argument 'n_components': must be at least 1")

    def components(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(omega (n,), amplitude (n,) metres, phase (n,) rad)`` of the elevation."""
        if "c" not in self._cache:
            rng = np.random.default_rng([int(self.seed), 6306])
            n = int(self.n_components)
            wp = 2 * np.pi / self.tp
            edges = np.linspace(0.5 * wp, 3.5 * wp, n + 1)
            dw = np.diff(edges)
            w = edges[:-1] + dw * rng.uniform(0.0, 1.0, n)  # jitter: no exact repeat period
            a = np.sqrt(2 * jonswap_spectrum(w, self.hs, self.tp, self.gamma) * dw)
            e = rng.uniform(0, 2 * np.pi, n)
            self._cache["c"] = (w, a, e)
        return self._cache["c"]

    def elevation(self, t) -> np.ndarray:
        """Wave elevation ``eta(t)`` in metres at times ``t`` ``(F,)``."""
        w, a, e = self.components()
        t = np.asarray(t, dtype=float)[..., None]
        return np.sum(a * np.cos(w * t + e), -1)

    def sixdof(self, t) -> np.ndarray:
        """Motion at times ``t`` (seconds, ``(F,)``): ``(F, 6)`` in metres and radians."""
        w, a, e = self.components()
        t = np.asarray(t, dtype=float)[..., None, None]  # (F, 1, 1)
        gain = _vec6("response", self.response)
        lag = np.deg2rad(_vec6("lag", self.lag))
        k = w**2 / GRAVITY
        amp = np.where(np.arange(6)[:, None] < 3, a[None, :], (k * a)[None, :])  # (6, n)
        x = np.sum(amp * np.cos(w * t + e - lag[:, None]), -1) * gain  # (F, 6)
        return x + _to_si(_vec6("drift", self.drift)) * t[..., 0]


# ---------------------------------------------------------------------------- poses and 6DOF
# The project's rotation conventions, compiled once per shape (op-by-op dispatch of these on
# long (F, 3, 3) batches costs seconds of compilation per call).
rpy_to_matrix = _compile.jit(_rpy_to_matrix)
matrix_to_rpy = _compile.jit(_matrix_to_rpy)
so3_exp = _compile.jit(_so3_exp)
# so3_log: rotations.so3_log_compiled


def _np(x) -> np.ndarray:
    return np.array(x, dtype=float)  # a writable copy (JAX arrays convert read-only)


def sixdof_about_point(sixdof, point, from_point=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Re-express 6DOF given about ``from_point`` as 6DOF about ``point``.

    The rotation is the same about any point; the translation of a point ``p`` is
    ``d + (R_rel - I) p``, so moving the reference from ``p1`` to ``p2`` adds
    ``(R_rel - I) (p2 - p1)``.  With ``from_point`` the origin this is docs/conventions.md's
    ``d + (R_rel - I) p0``.

    Parameters
    ----------
    sixdof : (..., 6) metres and radians.
    point, from_point : (3,) structure coordinates, metres.
    """
    s = _np(sixdof)
    R = _np(rpy_to_matrix(s[..., 3:]))
    dp = _np(point) - _np(from_point)
    trans = s[..., :3] + np.einsum("...ij,j->...i", R, dp) - dp
    return np.concatenate([trans, s[..., 3:]], -1)


def sixdof_to_pose(sixdof, rvec_ref, tvec_ref, point=(0.0, 0.0, 0.0)):
    """6DOF about ``point`` -> the camera's object -> camera pose (OpenCV form).

    ``R_rel = Rz(yaw) Ry(pitch) Rx(roll)``; ``d = a - (R_rel - I) p0`` where ``a`` is the
    translation of ``p0 = point``; then ``R_co = R_ref R_rel``, ``t_co = R_ref d + t_ref``.

    Parameters
    ----------
    sixdof : (..., 6) surge, sway, heave (m) and roll, pitch, yaw (rad).
    rvec_ref, tvec_ref : (3,) the reference (rest) pose, Rodrigues vector and metres.
    point : (3,) the reference point the 6DOF are given about (structure coordinates, m).

    Returns
    -------
    rvec, tvec : (..., 3) each.
    """
    s0 = sixdof_about_point(sixdof, (0.0, 0.0, 0.0), point)
    R_rel = _np(rpy_to_matrix(s0[..., 3:]))
    R_ref = _np(so3_exp(_np(rvec_ref)))
    R_co = np.einsum("ij,...jk->...ik", R_ref, R_rel)
    t_co = np.einsum("ij,...j->...i", R_ref, s0[..., :3]) + _np(tvec_ref)
    return _np(so3_log(R_co)), t_co


def pose_to_sixdof(rvec, tvec, rvec_ref, tvec_ref, point=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The camera's object -> camera pose -> 6DOF about ``point`` (inverse of
    :func:`sixdof_to_pose`): ``R_rel = R_ref^T R_co``, ``d = R_ref^T (t_co - t_ref)``.

    Returns ``(..., 6)`` metres and radians (``pitch`` in ``[-pi/2, pi/2]``).
    """
    R_ref = _np(so3_exp(_np(rvec_ref)))
    R_co = _np(so3_exp(_np(rvec)))
    R_rel = np.einsum("ji,...jk->...ik", R_ref, R_co)
    d = np.einsum("ji,...j->...i", R_ref, _np(tvec) - _np(tvec_ref))
    s0 = np.concatenate([d, _np(matrix_to_rpy(R_rel))], -1)
    return sixdof_about_point(s0, point)


def sixdof_relative_to(sixdof, ref_index: int, point=(0.0, 0.0, 0.0)) -> np.ndarray:
    """6DOF re-referenced to the pose of frame ``ref_index`` instead of the rest pose.

    ``T_rel'(t) = T_rel(ref)^-1 T_rel(t)``: what a pipeline that takes frame ``ref_index`` as
    its reference (docs/conventions.md's default: the first valid frame) reports, expressed in the
    structure axes at that frame.  ``sixdof`` is ``(F, 6)`` about ``point``.
    """
    s = _np(sixdof)
    if not -s.shape[0] <= ref_index < s.shape[0]:
        raise ValueError(f"argument 'ref_index': {ref_index} is outside 0..{s.shape[0] - 1}")
    rv, tv = sixdof_to_pose(s, np.zeros(3), np.zeros(3), point)
    return pose_to_sixdof(rv, tv, rv[ref_index], tv[ref_index], point)

