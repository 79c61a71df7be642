"""A rolling shutter's row times: when, after its frame's time, each image row was read.

``readout`` is signed: ``>= 0`` reads the rows top to bottom in ``readout`` seconds, the frame
time being the top row's; ``< 0`` reads them bottom to top in ``|readout|`` seconds, the frame
time being the bottom row's (a sensor mounted upside down, or one that says so).  Either way
the frame time is when the first row was read, and the image's shear per row is
``readout / height``.  Written with ``abs`` and arithmetic only, so NumPy and JAX (traced,
differentiated with respect to ``readout``) both take it.
"""

from __future__ import annotations

__all__ = ["row_delay", "direction"]


def row_delay(y, height, readout):
    """Seconds after the frame time at which row ``y`` (pixels, 0 at the top) was read."""
    f = y / height
    return 0.5 * (readout + abs(readout)) * f + 0.5 * (abs(readout) - readout) * (1.0 - f)


def direction(readout: float) -> str:
    """``"top to bottom"`` or ``"bottom to top"`` (words for reports)."""
    return "bottom to top" if readout < 0 else "top to bottom"
