"""Scalar design criteria on a predicted covariance: what a layout optimisation minimises.

The criteria work on *normalised* standard deviations, so that metres and degrees can share one
number: translations in **millimetres**, angles in **milliradians** (1 mrad is 1 mm of motion at
1 m from the axis; 0.0573 deg), interior orientation in pixels.  Over several poses (a range of
expected poses) and several degrees of freedom:

* ``"max"``: the largest normalised sigma (e.g. the worst of heave and roll over the poses);
  with a finite ``power`` p, the generalised mean ``(mean s^p)^(1/p)`` instead, a smooth stand-in
  that approaches the max as p grows (what :func:`~jaxresect.design.optimise_layout` descends);
* ``"rms"``: the root mean square of the normalised sigmas;
* ``"trace"``: the mean over the poses of the trace of the normalised covariance (A-optimality,
  mm^2 / mrad^2);
* ``"logdet"``: the mean over the poses of its log-determinant (D-optimality).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp

from .._numerics import linalg as _la
from ..collinearity import PARAMETER_NAMES
from ..motion import DOF_NAMES

__all__ = ["Criterion", "KINDS", "normalised_covariance"]

KINDS = ("max", "rms", "trace", "logdet")

_MOTION_UNITS = (1e-3, 1e-3, 1e-3, math.degrees(1e-3), math.degrees(1e-3), math.degrees(1e-3))
"""One normalised unit of surge, sway, heave (m) and roll, pitch, yaw (deg): 1 mm, 1 mrad."""
_PARAMETER_UNITS = (1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1.0, 1.0, 1.0)
"""... and of X0, Y0, Z0 (m), omega, phi, kappa (rad), f, x0, y0 (px): 1 mm, 1 mrad, 1 px."""


def normalised_covariance(prediction, dofs) -> jnp.ndarray:
    """``(P, d, d)`` covariance of ``dofs`` (names from :data:`jaxresect.DOF_NAMES` or from
    :data:`jaxresect.PARAMETER_NAMES`, not mixed) in mm, mrad and px."""
    dofs = tuple(dofs)
    if all(d in DOF_NAMES for d in dofs):
        idx = [DOF_NAMES.index(d) for d in dofs]
        C, units = prediction.motion_covariance, _MOTION_UNITS
    elif all(d in PARAMETER_NAMES for d in dofs):
        idx = [PARAMETER_NAMES.index(d) for d in dofs]
        C, units = prediction.covariance, _PARAMETER_UNITS
    else:
        raise ValueError(f"argument 'dofs': expected names among {', '.join(DOF_NAMES)} or "
                         f"among {', '.join(PARAMETER_NAMES)}, got {dofs!r}")
    s = jnp.asarray([1.0 / units[i] for i in idx])
    ix = jnp.asarray(idx)
    return C[:, ix[:, None], ix[None, :]] * s[:, None] * s[None, :]


class Criterion(eqx.Module):
    """A scalar criterion of a :class:`~jaxresect.design.Prediction` (smaller is better).

    ``Criterion()`` is the worst predicted sigma of heave and roll (mm / mrad) over the poses.
    """

    kind: str = eqx.field(static=True, default="max")
    """One of :data:`KINDS`."""
    dofs: tuple[str, ...] = eqx.field(static=True, default=("heave", "roll"))
    """The degrees of freedom (or photogrammetric parameters) it looks at."""
    power: float = eqx.field(static=True, default=math.inf)
    """For ``"max"``: exponent of the generalised mean over poses and dofs (``inf``: the max)."""

    def __check_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"argument 'kind': expected one of {', '.join(KINDS)}, got "
                             f"{self.kind!r}")
        if not self.dofs:
            raise ValueError("argument 'dofs': at least one degree of freedom is needed")
        bad = [d for d in self.dofs if d not in DOF_NAMES and d not in PARAMETER_NAMES]
        mixed = (any(d in DOF_NAMES for d in self.dofs) and
                 any(d in PARAMETER_NAMES for d in self.dofs))
        if bad or mixed:
            raise ValueError(f"argument 'dofs': expected names among {', '.join(DOF_NAMES)} or "
                             f"among {', '.join(PARAMETER_NAMES)} (not mixed), got {self.dofs!r}")
        if not (self.power >= 1):
            raise ValueError(f"argument 'power': expected a number >= 1, got {self.power!r}")

    @property
    def units(self) -> str:
        return {"max": "mm|mrad", "rms": "mm|mrad", "trace": "mm^2|mrad^2",
                "logdet": "log(mm|mrad)^2"}[self.kind]

    def smooth(self, power: float = 16.0) -> Criterion:
        """The same criterion with a finite ``power`` (a differentiable max) when it is
        ``"max"`` with ``power = inf``; otherwise itself."""
        if self.kind == "max" and math.isinf(self.power):
            return Criterion(kind="max", dofs=self.dofs, power=power)
        return self

    def __call__(self, prediction) -> jnp.ndarray:
        C = normalised_covariance(prediction, self.dofs)
        if self.kind in ("max", "rms"):
            s = jnp.sqrt(jnp.clip(jnp.diagonal(C, axis1=-2, axis2=-1), 1e-300))
            if self.kind == "rms":
                return jnp.sqrt(jnp.mean(s * s))
            if math.isinf(self.power):
                return jnp.max(s)
            # (mean s^p)^(1/p), scaled by the (constant) largest value against overflow; the
            # scaled form is the same function, so its gradient is exact
            top = jax.lax.stop_gradient(jnp.max(s))
            p = float(self.power)
            return top * jnp.mean((s / top) ** p) ** (1.0 / p)
        if self.kind == "trace":
            return jnp.mean(jnp.trace(C, axis1=-2, axis2=-1))
        L, _ = jax.vmap(_la.cholesky)(C)
        return jnp.mean(2.0 * jnp.sum(jnp.log(jnp.diagonal(L, axis1=-2, axis2=-1)), -1))
