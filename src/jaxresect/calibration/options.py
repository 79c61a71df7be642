"""The options of a calibration (:class:`CalibrationOptions`), checked once."""

from __future__ import annotations

import equinox as eqx

__all__ = ["CalibrationOptions"]


class CalibrationOptions(eqx.Module):
    """Which intrinsics are estimated (OpenCV's flags), the rules that take views and corners
    out, and the adjustment's step budget (static: each distinct set compiles once)."""

    fix_aspect: bool = eqx.field(static=True, default=False)
    """``CALIB_FIX_ASPECT_RATIO``: ``fy = fx`` (the start's aspect ratio, 1)."""
    zero_tangent: bool = eqx.field(static=True, default=False)
    """``CALIB_ZERO_TANGENT_DIST``: ``p1 = p2 = 0``."""
    rational: bool = eqx.field(static=True, default=False)
    """``CALIB_RATIONAL_MODEL``: ``k4, k5, k6`` are estimated too."""
    reject: float | None = eqx.field(static=True, default=3.0)
    """Views whose RMS exceeds this many times the median view RMS are rejected (``None`` or
    0: keep every view)."""
    blunder: float | None = eqx.field(static=True, default=5.0)
    """Corners whose residual norm exceeds this many times ``sigma0`` (and 2 px) are left out
    (``None`` or 0: keep every corner)."""
    max_rounds: int = eqx.field(static=True, default=5)
    """Adjustments repeated after taking views or corners out, at most."""
    max_steps: int = eqx.field(static=True, default=100)
    """Levenberg-Marquardt evaluations of one adjustment, at most."""

    def __check_init__(self):
        if self.reject is not None and self.reject and not self.reject > 1:
            raise ValueError(f"argument 'reject': must be > 1 (times the median RMS), got "
                             f"{self.reject}")
        if self.blunder is not None and self.blunder and not self.blunder > 2:
            raise ValueError(f"argument 'blunder': must be > 2 (times sigma0), got "
                             f"{self.blunder}")
        for name in ("max_rounds", "max_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (0 if name == "max_rounds"
                                                                     else 1):
                raise ValueError(f"argument {name!r}: expected a positive integer, got {v!r}")
