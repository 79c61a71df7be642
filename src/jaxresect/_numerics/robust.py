"""The robust losses of the per-frame adjustment and the smoother: values, written once.

A loss is a small Module (:class:`Huber`, :class:`Cauchy`: equinox's abstract/final pattern
under :class:`AbstractRobustLoss`) holding its scale ``c`` (px, static); ``rho(s)`` of a
squared residual norm ``s`` (px^2) is Huber's (``s`` up to ``c^2``, then
``2 c sqrt(s) - c^2``) or Cauchy's (``c^2 log(1 + s / c^2)``); least squares is ``None``.
Both branches stay finite at ``s = 0`` and so do their derivatives (no square root of zero is
differentiated).  :func:`robust_loss` turns what a user writes (``None``, ``"huber"``,
``"cauchy"`` or a loss) into one, with a one-line error naming the argument.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp

__all__ = ["AbstractRobustLoss", "Huber", "Cauchy", "robust_loss", "rho", "ROBUST_NAMES"]


class AbstractRobustLoss(eqx.Module):
    """A robust loss of a squared residual norm, with its scale (static: one compiled program
    per loss)."""

    scale: float = eqx.field(static=True, default=2.0)
    """``c`` (pixels): residuals beyond it are down-weighted."""
    name: ClassVar[str] = ""

    def __check_init__(self):
        if not (isinstance(self.scale, (int, float)) and self.scale > 0
                and self.scale < float("inf")):
            raise ValueError(f"argument 'scale': a robust loss's scale must be a positive "
                             f"number of pixels, got {self.scale!r}")

    @abc.abstractmethod
    def rho(self, s):
        """``(rho(s), drho/ds)`` elementwise."""


class Huber(AbstractRobustLoss):
    """Huber's loss: quadratic up to ``scale``, linear beyond."""

    name: ClassVar[str] = "huber"

    def rho(self, s):
        c = self.scale
        c2 = c * c
        root = jnp.sqrt(jnp.where(s > c2, s, c2))
        return jnp.where(s <= c2, s, 2.0 * c * root - c2), jnp.where(s <= c2, 1.0, c / root)


class Cauchy(AbstractRobustLoss):
    """Cauchy's loss: ``c^2 log(1 + s / c^2)``, a blunder's weight falling as ``1 / s``."""

    name: ClassVar[str] = "cauchy"

    def rho(self, s):
        c2 = self.scale * self.scale
        return c2 * jnp.log1p(s / c2), 1.0 / (1.0 + s / c2)


ROBUST_NAMES = {"huber": Huber, "cauchy": Cauchy}
"""The losses by the names the command line and the library take."""


def robust_loss(value, argument: str = "'robust'") -> AbstractRobustLoss | None:
    """``None`` (least squares), a loss, or its name (``"huber"``, ``"cauchy"``: the default
    scale of 2 px) as a loss; one-line ``ValueError`` naming ``argument`` otherwise."""
    if value is None or isinstance(value, AbstractRobustLoss):
        return value
    if isinstance(value, str) and value.strip().lower() in ROBUST_NAMES:
        return ROBUST_NAMES[value.strip().lower()]()
    raise ValueError(f"argument {argument}: expected None, 'huber', 'cauchy' or a robust loss "
                     f"(jaxresect.Huber(scale=...), jaxresect.Cauchy(...)), got {value!r}")


def rho(loss: AbstractRobustLoss | None, s):
    """``(rho(s), drho/ds)`` elementwise: least squares when ``loss`` is ``None``."""
    if loss is None:
        return s, jnp.ones_like(s)
    return loss.rho(s)
