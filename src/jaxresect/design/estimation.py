"""What a design study predicts: the 6DOF's reference and origin, and what the resection estimates.

One :class:`Estimation` is shared by :func:`~jaxresect.design.predict`,
:func:`~jaxresect.design.sensitivity`, :func:`~jaxresect.design.layout_criterion`,
:func:`~jaxresect.design.optimise_layout`, :func:`~jaxresect.design.placement_map` and
:func:`~jaxresect.design.monte_carlo`, so that a study states once which 6DOF it means and
whether the interior orientation is estimated too.
"""

from __future__ import annotations

from typing import Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..rotations import so3_exp

__all__ = ["Estimation"]


class Estimation(eqx.Module):
    """The 6DOF a prediction is of, and the unknowns of the resection behind it.

    >>> design.predict(cam, X, rvec, tvec, 0.5, estimation=design.Estimation(interior="free"))

    Validated once, when made (also under a trace: only shapes are checked); the arrays may be
    traced, so a criterion can be differentiated with respect to the reference pose.
    """

    reference: tuple[Array, Array] | None = None
    """The pose the 6DOF are relative to, ``(rvec, tvec)`` (object -> camera, OpenCV: a
    Rodrigues vector ``(3,)`` or a rotation matrix ``(3, 3)``, and a translation ``(3,)`` in
    metres); it counts as exact.  Default: the first of the poses studied."""
    origin: Float[Array, 3] | None = None
    """``(3,)`` the reference point of the 6DOF (structure axes, m); default the origin."""
    interior: Literal["fixed", "free"] = eqx.field(static=True, default="fixed")
    """``"fixed"`` (the six exterior parameters) or ``"free"`` (also ``f, x0, y0``, the
    self-calibrating resection of ``jr.AdjustmentOptions(interior="free")``)."""

    def __check_init__(self):
        if self.interior not in ("fixed", "free"):
            raise ValueError(f"argument 'interior': expected 'fixed' or 'free', got "
                             f"{self.interior!r}")
        if self.reference is not None:
            ok = isinstance(self.reference, (tuple, list)) and len(self.reference) == 2
            if ok:
                r, t = self.reference
                ok = 1 <= np.ndim(r) <= 3 and np.shape(r)[-1] == 3 and np.size(t) == 3
            if not ok:
                raise ValueError("argument 'reference': expected a pose (rvec, tvec)")
        if self.origin is not None and np.size(self.origin) != 3:
            raise ValueError(f"argument 'origin': expected a point (3,), got shape "
                             f"{np.shape(self.origin)}")

    @property
    def interior_free(self) -> bool:
        """Whether ``f, x0, y0`` are estimated too."""
        return self.interior == "free"

    def resolve(self, R: Float[Array, "P 3 3"], t: Float[Array, "P 3"]) -> Estimation:
        """The same with every default made explicit for the poses ``(R, t)``: ``reference``
        as ``(R_ref (3, 3), t_ref (3,))`` (the first pose when none was given) and ``origin``
        as a ``(3,)`` array."""
        if self.reference is None:
            R_ref, t_ref = R[0], t[0]
        else:
            R_ref = as_rotations(self.reference[0], "reference")[0]
            t_ref = jnp.asarray(self.reference[1], dtype=float).reshape(3)
        p0 = jnp.zeros(3) if self.origin is None else \
            jnp.asarray(self.origin, dtype=float).reshape(3)
        return Estimation(reference=(R_ref, t_ref), origin=p0, interior=self.interior)


def as_rotations(rvec, name: str) -> Float[Array, "P 3 3"]:
    """Rodrigues vectors ``(3,)`` / ``(P, 3)`` or rotation matrices ``(3, 3)`` / ``(P, 3, 3)``
    as ``(P, 3, 3)`` matrices; a ``ValueError`` naming argument ``name`` otherwise."""
    r = jnp.asarray(rvec, dtype=float)
    if r.shape[-2:] == (3, 3):
        return r.reshape(-1, 3, 3)
    if r.shape[-1:] != (3,) or r.ndim > 2:
        raise ValueError(f"argument {name!r}: expected Rodrigues vectors (3,) or (P, 3), or "
                         f"rotation matrices (3, 3) or (P, 3, 3); got shape {r.shape}")
    return so3_exp(r.reshape(-1, 3))
