"""Motion priors for the smoothing pass: linear stochastic differential equations per DOF.

Every prior models each of the six pose coordinates of the structure — the displacement of a
pivot point (surge, sway, heave; metres) and the rotation vector (roll, pitch, yaw for small
angles; radians), both in the axes of the chart centre (see :mod:`jaxresect.smoothing.chart`) — as
an
independent Gauss-Markov process: a linear time-invariant SDE ``dx = F x dt + L dW`` with a
state of ``m`` numbers per DOF (position and its derivatives, or oscillator states), sampled
**exactly** at the frame interval ``dt`` (no Euler error)::

    x_{k+1} = A x_k + w_k,   w_k ~ N(0, Q),   pose coordinate = c . x_k

Parameters are given in physical units, one value per DOF in the order
``surge, sway, heave, roll, pitch, yaw`` (a scalar is broadcast).  A parameter left ``None``
is learned from the data by :func:`jaxresect.smooth` (the default); a given value is the
starting point of the learning, or held fixed when its name is in ``fixed`` (or when
``smooth(learn=False)``).

* :class:`RandomWalk` — Brownian motion of the pose (``m = 1``): GTSAM's ``BetweenFactor``
  prior.  ``sigma``: m/sqrt(s), rad/sqrt(s).
* :class:`ConstantVelocity` — white-noise acceleration, the Gaussian-process motion prior of
  Barfoot, Tong & Särkkä (RSS 2014) (``m = 2``).  ``sigma``: m s^-3/2, rad s^-3/2.
* :class:`ConstantAcceleration` — white-noise jerk (``m = 3``).  ``sigma``: m s^-5/2, rad s^-5/2.
* :class:`DampedOscillator` — a stochastic damped harmonic oscillator per DOF (the linear
  wave response of a floating body), optionally a sum of several independent components
  (``m = 2 n_components``): natural frequency (Hz), damping ratio, stationary standard
  deviation (m, rad).  Stationary, so its first state starts from the stationary covariance.

The non-stationary priors start from a wide Gaussian (:data:`INITIAL_SIGMA`: 1 m or rad,
1 m/s or rad/s, 10 m/s^2 or rad/s^2) about the chart centre.

References: Särkkä & Solin, *Applied Stochastic Differential Equations* (2019), ch. 6 (exact
discretisation of LTI SDEs) and 12; Barfoot, *State Estimation for Robotics* (2017), 3.4.
"""

from __future__ import annotations

import abc
from typing import ClassVar, final

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._runtime.decisions import values_of
from . import prior_names as _prior_names

__all__ = [
    "AbstractPrior", "Prior", "RandomWalk", "ConstantVelocity", "ConstantAcceleration",
    "DampedOscillator", "PRIOR_NAMES", "prior_from_name", "INITIAL_SIGMA",
]

INITIAL_SIGMA = (1.0, 1.0, 10.0)
"""Standard deviations of the first state of the non-stationary priors: position (m, rad),
velocity (m/s, rad/s), acceleration (m/s^2, rad/s^2), about the chart centre."""


def _param(name: str, value, shape: tuple[int, ...]):
    """``None`` or a float array broadcast to ``shape`` (checked when concrete)."""
    if value is None:
        return None
    v = jnp.asarray(value, dtype=float)
    try:
        v = jnp.broadcast_to(v, shape)
    except ValueError:
        raise ValueError(f"argument {name!r}: expected a scalar or shape {shape} (one value "
                         f"per DOF surge, sway, heave, roll, pitch, yaw), got {v.shape}") from None
    c = values_of(v)
    if c is not None and not (np.all(np.isfinite(c)) and np.all(c > 0)):
        raise ValueError(f"argument {name!r}: every value must be positive and finite, got {c}")
    return v


def _check_fixed(cls, fixed) -> tuple[str, ...]:
    if isinstance(fixed, str):
        fixed = (fixed,)
    fixed = tuple(fixed)
    bad = [f for f in fixed if f not in cls.parameter_names]
    if bad:
        raise ValueError(f"argument 'fixed': unknown parameter(s) {', '.join(map(repr, bad))} of "
                         f"{cls.__name__} (expected some of {', '.join(cls.parameter_names)})")
    return fixed


def dof_blockdiag(B: Float[Array, "*b 6 m m"]) -> Float[Array, "*b D D"]:
    """The ``(D, D)`` block-diagonal matrix (``D = 6 m``, DOF-major) of six per-DOF blocks."""
    m = B.shape[-1]
    eye = jnp.eye(6, dtype=B.dtype)
    return jnp.einsum("ij,...iab->...iajb", eye, B).reshape(B.shape[:-3] + (6 * m, 6 * m))


class AbstractPrior(eqx.Module):
    """Abstract base: an independent linear SDE per DOF, sampled exactly at the frame rate.

    As in equinox's abstract/final pattern, the priors below are its final subclasses; a new
    prior subclasses this one.  Subclasses define :attr:`parameter_names` (all positive,
    physical units), the states per DOF :attr:`order`, the number of unit roots
    :attr:`differences` (how many times the sampled process must be differenced to become
    stationary), and :meth:`discretise`.
    """

    fixed: tuple[str, ...] = eqx.field(static=True)
    """Names of parameters held at their given values when the prior is learned."""

    parameter_names: ClassVar[tuple[str, ...]] = ()
    differences: ClassVar[int] = 0

    @property
    @abc.abstractmethod
    def order(self) -> int:
        """States per DOF ``m``."""

    @abc.abstractmethod
    def discretise(self, dt) -> tuple[Float[Array, "6 m m"], Float[Array, "6 m m"]]:
        """``(A, Q)`` per DOF for a frame interval ``dt`` (seconds)."""

    @abc.abstractmethod
    def initial_covariance(self, dt) -> Float[Array, "6 m m"]:
        """Covariance of the first state, per DOF."""

    @abc.abstractmethod
    def emission(self) -> np.ndarray:
        """``c (m,)``: the pose coordinate is ``c . x`` (the same for every DOF; static)."""

    def state_space(self, dt):
        """``(A, Q, P0, C)`` of the six DOFs stacked into one state of ``D = 6 m`` numbers,
        DOF-major (state ``i * m + j`` is component ``j`` of DOF ``i``): ``(D, D)`` block
        diagonal ``A, Q, P0`` and ``C (6, D)`` with the pose coordinates ``z = C x``.

        ``dt`` is one interval (seconds), or ``(F,)`` intervals, one per step (``dt[k]`` from
        sample ``k`` to ``k + 1``: a record with dropped frames or a variable rate); then
        ``A`` and ``Q`` are ``(F, D, D)`` (:meth:`steps`)."""
        A, Q, P0 = self.per_dof(dt)
        C = jnp.asarray(np.kron(np.eye(6), self.emission()[None, :]), dtype=A.dtype)
        return dof_blockdiag(A), dof_blockdiag(Q), dof_blockdiag(P0), C

    def per_dof(self, dt):
        """``(A, Q, P0)`` per DOF (``(6, m, m)`` each) for one interval ``dt``, or for ``(F,)``
        intervals ``A, Q`` of ``(F, 6, m, m)`` (:meth:`steps`): the blocks of
        :meth:`state_space`."""
        if jnp.ndim(dt) == 1:
            A, Q = self.steps(dt)
            return A, Q, self.initial_covariance(jnp.asarray(dt)[0])
        A, Q = self.discretise(dt)
        return A, Q, self.initial_covariance(dt)

    def steps(self, dt) -> tuple[Float[Array, "F 6 m m"], Float[Array, "F 6 m m"]]:
        """``(A, Q)`` per step and DOF for the intervals ``dt (F,)``: each step's exact
        discretisation, except over a gap so long that the process noise alone would make a
        DOF's pose coordinate (``c . x``) more uncertain than its first state's
        (:meth:`initial_covariance`; for the integrators :data:`INITIAL_SIGMA`, 1 m or
        1 rad).  The pose after such a gap is known no better than at the start, so that
        DOF's prior restarts there (``A = 0``, ``Q = P0``): a stray frame hours later costs
        nothing and its filter stays well conditioned.  A stationary prior
        (:class:`DampedOscillator`) never restarts: its ``Q`` tends to ``P0`` by itself."""
        dt = jnp.asarray(dt, dtype=float)
        A, Q = jax.vmap(self.discretise)(dt)
        P0 = self.initial_covariance(dt[0])
        c = jnp.asarray(self.emission(), dtype=Q.dtype)
        over = jnp.einsum("i,...ij,j->...", c, Q, c) > jnp.einsum("i,dij,j->d", c, P0, c)
        A = jnp.where(over[..., None, None], 0.0, A)
        Q = jnp.where(over[..., None, None], jnp.broadcast_to(P0, Q.shape), Q)
        return A, Q

    def parameter_shape(self, name: str) -> tuple[int, ...]:
        """The shape of parameter ``name`` (one value per DOF)."""
        return (6,)

    @property
    def is_complete(self) -> bool:
        """Whether every parameter has a value."""
        return all(getattr(self, n) is not None for n in self.parameter_names)

    @property
    def free(self) -> tuple[str, ...]:
        """The parameters that learning adjusts."""
        return tuple(n for n in self.parameter_names if n not in self.fixed)

    def describe(self) -> str:
        """One line per parameter with values per DOF (for logs and reports)."""
        lines = [type(self).__name__]
        for n in self.parameter_names:
            v = getattr(self, n)
            text = "learned from the data" if v is None else np.array2string(
                np.asarray(v), precision=4)
            lines.append(f"  {n}{' (fixed)' if n in self.fixed else ''}: {text}")
        return "\n".join(lines)


Prior = AbstractPrior
"""The name :class:`AbstractPrior` had before (``isinstance(p, Prior)`` still answers)."""


def _integrator(m: int, dt, sigma):
    """``A, Q`` of an ``m``-fold integrated white noise of intensity ``sigma^2`` (per DOF)."""
    dt = jnp.asarray(dt, dtype=float)
    fact = [1.0, 1.0, 2.0, 6.0, 24.0, 120.0]
    A = jnp.stack([jnp.stack([dt ** (j - i) / fact[j - i] if j >= i else jnp.zeros_like(dt)
                              for j in range(m)]) for i in range(m)])
    # Q_ij = dt^(2m - 1 - i - j) / ((m-1-i)! (m-1-j)! (2m - 1 - i - j))
    rows = []
    for i in range(m):
        row = []
        for j in range(m):
            p = 2 * m - 1 - i - j
            row.append(dt ** p / (fact[m - 1 - i] * fact[m - 1 - j] * p))
        rows.append(jnp.stack(row))
    Q1 = jnp.stack(rows)
    s2 = jnp.asarray(sigma) ** 2
    return jnp.broadcast_to(A, (6, m, m)), s2[:, None, None] * Q1


def _initial_diffuse(m: int):
    s = jnp.asarray(INITIAL_SIGMA[:m]) ** 2
    return jnp.broadcast_to(jnp.diag(s), (6, m, m))


@final
class RandomWalk(AbstractPrior):
    """Brownian motion of each pose coordinate: ``x(t + dt) - x(t) ~ N(0, sigma^2 dt)``.

    Attributes:
        sigma: ``(6,)`` diffusion per DOF: m/sqrt(s) (surge, sway, heave), rad/sqrt(s)
            (roll, pitch, yaw).  ``None``: learned.
    """

    sigma: Float[Array, " 6"] | None
    parameter_names: ClassVar[tuple[str, ...]] = ("sigma",)
    differences: ClassVar[int] = 1

    def __init__(self, sigma=None, *, fixed=()):
        self.sigma = _param("sigma", sigma, (6,))
        self.fixed = _check_fixed(type(self), fixed)

    @property
    def order(self) -> int:
        return 1

    def discretise(self, dt):
        return _integrator(1, dt, self.sigma)

    def initial_covariance(self, dt):
        return _initial_diffuse(1)

    def emission(self):
        return np.ones(1)


@final
class ConstantVelocity(AbstractPrior):
    """White-noise acceleration (the "constant velocity" Gaussian-process prior).

    ``d^2 x / dt^2 = w(t)`` with ``E[w(t) w(s)] = sigma^2 delta(t - s)``; the state per DOF is
    ``(x, dx/dt)``, and over one frame ``Q = sigma^2 [[dt^3/3, dt^2/2], [dt^2/2, dt]]``
    (Barfoot, Tong & Särkkä 2014).

    Attributes:
        sigma: ``(6,)`` square root of the acceleration noise's power spectral density:
            m s^-3/2 (surge, sway, heave), rad s^-3/2 (roll, pitch, yaw).  ``None``: learned.
    """

    sigma: Float[Array, " 6"] | None
    parameter_names: ClassVar[tuple[str, ...]] = ("sigma",)
    differences: ClassVar[int] = 2

    def __init__(self, sigma=None, *, fixed=()):
        self.sigma = _param("sigma", sigma, (6,))
        self.fixed = _check_fixed(type(self), fixed)

    @property
    def order(self) -> int:
        return 2

    def discretise(self, dt):
        return _integrator(2, dt, self.sigma)

    def initial_covariance(self, dt):
        return _initial_diffuse(2)

    def emission(self):
        return np.array([1.0, 0.0])


@final
class ConstantAcceleration(AbstractPrior):
    """White-noise jerk: ``d^3 x / dt^3 = w(t)``; the state per DOF is ``(x, x', x'')``.

    Attributes:
        sigma: ``(6,)`` square root of the jerk noise's power spectral density:
            m s^-5/2 (surge, sway, heave), rad s^-5/2 (roll, pitch, yaw).  ``None``: learned.
    """

    sigma: Float[Array, " 6"] | None
    parameter_names: ClassVar[tuple[str, ...]] = ("sigma",)
    differences: ClassVar[int] = 3

    def __init__(self, sigma=None, *, fixed=()):
        self.sigma = _param("sigma", sigma, (6,))
        self.fixed = _check_fixed(type(self), fixed)

    @property
    def order(self) -> int:
        return 3

    def discretise(self, dt):
        return _integrator(3, dt, self.sigma)

    def initial_covariance(self, dt):
        return _initial_diffuse(3)

    def emission(self):
        return np.array([1.0, 0.0, 0.0])


def _exp_ch_shc(mu, s2):
    """``e^mu cosh(sqrt(s2))`` and ``e^mu sinh(sqrt(s2)) / sqrt(s2)`` for real ``s2`` of either
    sign (``cos``/``sin`` for negative ``s2``), smooth through ``s2 = 0``.  Overdamped, the
    exponentials are combined first (``mu + sqrt(s2) <= 0``): over a long step ``e^mu``
    underflows while ``cosh`` would overflow, and every branch stays finite (no NaN in the
    derivative of the branch not taken)."""
    small = jnp.abs(s2) < 1e-4
    a = jnp.sqrt(jnp.abs(jnp.where(small, 1.0, s2)))
    pos = (s2 > 0) & ~small
    neg = (s2 < 0) & ~small
    ap = jnp.where(pos, a, 0.0)
    ep, em = jnp.exp(mu + ap), jnp.exp(mu - ap)
    e = jnp.exp(mu)
    an = jnp.where(neg, a, 0.0)
    ch_t = 1.0 + s2 / 2.0 + s2 * s2 / 24.0 + s2 ** 3 / 720.0
    shc_t = 1.0 + s2 / 6.0 + s2 * s2 / 120.0 + s2 ** 3 / 5040.0
    ech = jnp.where(pos, 0.5 * (ep + em), jnp.where(neg, e * jnp.cos(an), e * ch_t))
    eshc = jnp.where(pos, 0.5 * (ep - em) / jnp.where(pos, a, 1.0),
                     jnp.where(neg, e * jnp.sin(an) / jnp.where(neg, a, 1.0), e * shc_t))
    return ech, eshc


def oscillator_transition(frequency, damping, dt):
    """``A = expm(F dt)`` of ``x'' + 2 zeta w x' + w^2 x = noise`` (``w = 2 pi frequency``),
    state ``(x, x')``, in closed form for any damping ratio; arrays broadcast.  Returns
    ``(..., 2, 2)``."""
    w = 2.0 * jnp.pi * jnp.asarray(frequency)
    z = jnp.asarray(damping)
    mu = -z * w * dt                      # half the trace of F dt
    s2 = (w * dt) ** 2 * (z * z - 1.0)    # (trace/2)^2 - det
    ech, eshc = _exp_ch_shc(mu, s2)
    # M = F dt = [[0, dt], [-w^2 dt, -2 z w dt]];  expm(M) = e^mu (ch I + shc (M - mu I))
    a11 = ech + eshc * (0.0 - mu)
    a12 = eshc * dt
    a21 = eshc * (-(w * w) * dt)
    a22 = ech + eshc * (-2.0 * z * w * dt - mu)
    return jnp.stack([jnp.stack([a11, a12], -1), jnp.stack([a21, a22], -1)], -2)


@final
class DampedOscillator(AbstractPrior):
    """A stochastic damped harmonic oscillator per DOF, or a sum of independent ones.

    Each component obeys ``x'' + 2 zeta w x' + w^2 x = q w(t)`` (``w = 2 pi frequency``,
    white noise of intensity ``q^2 = 4 zeta w^3 sigma^2``, so that ``sigma`` is the stationary
    standard deviation of ``x``); the DOF is the sum of the components' ``x``.  Sampled at
    ``dt``: ``A = expm(F dt)`` in closed form, ``Q = P_inf - A P_inf A^T`` with the stationary
    covariance ``P_inf = diag(sigma^2, w^2 sigma^2)``, which is also the first state's
    covariance.  The motion is about the chart centre (the mean pose), the equilibrium.

    Attributes:
        frequency: ``(n_components, 6)`` undamped natural frequencies, Hz.
        damping: ``(n_components, 6)`` damping ratios ``zeta`` (dimensionless; 1 = critical).
        sigma: ``(n_components, 6)`` stationary standard deviations: m (surge, sway, heave),
            rad (roll, pitch, yaw).
        n_components: the number of components (static).
        Each parameter may be ``None`` (learned); a scalar or a ``(6,)`` row is broadcast.
    """

    frequency: Float[Array, "c 6"] | None
    damping: Float[Array, "c 6"] | None
    sigma: Float[Array, "c 6"] | None
    n_components: int = eqx.field(static=True)
    parameter_names: ClassVar[tuple[str, ...]] = ("frequency", "damping", "sigma")
    differences: ClassVar[int] = 0

    def __init__(self, frequency=None, damping=None, sigma=None, *, n_components: int = 1,
                 fixed=()):
        if int(n_components) != n_components or n_components < 1:
            raise ValueError(f"argument 'n_components': expected a positive integer, got "
                             f"{n_components!r}")
        c = int(n_components)
        self.n_components = c
        self.frequency = _param("frequency", frequency, (c, 6))
        self.damping = _param("damping", damping, (c, 6))
        self.sigma = _param("sigma", sigma, (c, 6))
        self.fixed = _check_fixed(type(self), fixed)

    def parameter_shape(self, name: str) -> tuple[int, ...]:
        return (self.n_components, 6)

    @property
    def order(self) -> int:
        return 2 * self.n_components

    def _blocks(self, dt):
        A = oscillator_transition(self.frequency, self.damping, dt)          # (c, 6, 2, 2)
        w = 2.0 * jnp.pi * self.frequency
        s2 = self.sigma ** 2
        zero = jnp.zeros_like(s2)
        P = jnp.stack([jnp.stack([s2, zero], -1), jnp.stack([zero, w * w * s2], -1)], -2)
        Q = P - jnp.einsum("...ij,...jk,...lk->...il", A, P, A)
        return A, 0.5 * (Q + jnp.swapaxes(Q, -1, -2)), P

    @staticmethod
    def _per_dof(blocks):
        """``(c, 6, 2, 2)`` component blocks -> ``(6, 2c, 2c)`` block-diagonal per DOF."""
        c = blocks.shape[0]
        out = jnp.zeros((6, 2 * c, 2 * c), blocks.dtype)
        for j in range(c):
            out = out.at[:, 2 * j:2 * j + 2, 2 * j:2 * j + 2].set(blocks[j])
        return out

    def discretise(self, dt):
        A, Q, _ = self._blocks(dt)
        return self._per_dof(A), self._per_dof(Q)

    def initial_covariance(self, dt):
        return self._per_dof(self._blocks(dt)[2])

    def emission(self):
        return np.tile(np.array([1.0, 0.0]), self.n_components)


PRIOR_NAMES = _prior_names.PRIOR_NAMES
"""The names :func:`prior_from_name` accepts (the CLI's ``--smooth`` choices)."""


def prior_from_name(name: str, **parameters) -> AbstractPrior:
    """The prior a command-line name stands for, with its parameters to be learned.

    ``"random-walk"`` -> :class:`RandomWalk`, ``"constant-velocity"`` ->
    :class:`ConstantVelocity`, ``"constant-acceleration"`` -> :class:`ConstantAcceleration`,
    ``"oscillator"`` -> :class:`DampedOscillator`; keyword arguments go to its constructor
    (e.g. ``n_components=2``).
    """
    classes = dict(zip(PRIOR_NAMES, (RandomWalk, ConstantVelocity, ConstantAcceleration,
                                     DampedOscillator)))
    if name not in classes:
        raise ValueError(f"argument 'name': unknown prior {name!r} (expected one of "
                         f"{', '.join(PRIOR_NAMES)})")
    return classes[name](**parameters)
