"""Per-frame status codes.

Inside jitted, vmapped code nothing raises: every frame carries one of these codes, and a bad
frame never changes another frame's answer.  In output tables ``status`` is the integer value;
0 means a valid pose, and the numbers of any other row are empty.
"""

from __future__ import annotations

import enum

__all__ = ["Status"]


class Status(enum.IntEnum):
    """Why a frame has, or has not, a valid pose."""

    OK = 0
    TOO_FEW_POINTS = 1
    DEGENERATE_GEOMETRY = 2
    NO_CONVERGENCE = 3
    NONFINITE_INPUT = 4
    BEHIND_CAMERA = 5
    TOO_MANY_OUTLIERS = 6
    NO_OBSERVATIONS = 7
    POOR_FIT = 8

    @property
    def message(self) -> str:
        return _MESSAGES[self]

    @classmethod
    def describe(cls) -> str:
        """A table of every code and its meaning (for ``--help`` and the README)."""
        return "\n".join(f"{int(s)}  {s.name.lower():20s} {s.message}" for s in cls)


_MESSAGES = {
    Status.OK: "valid pose",
    Status.TOO_FEW_POINTS: "too few visible targets (6 non-coplanar or 4 coplanar needed to "
                           "initialise, more than the number of unknowns / 2 to adjust)",
    Status.DEGENERATE_GEOMETRY: "degenerate geometry: the visible targets are collinear or the "
                                "normal equations are singular",
    Status.NO_CONVERGENCE: "the adjustment did not converge within its iteration limit",
    Status.NONFINITE_INPUT: "non-finite input (NaN or inf in the control points or observations)",
    Status.BEHIND_CAMERA: "the solved pose puts the targets behind the camera",
    Status.TOO_MANY_OUTLIERS: "too few targets remain after rejecting outliers",
    Status.NO_OBSERVATIONS: "no observations in this frame",
    Status.POOR_FIT: "the residuals fail the chi-square test against the a-priori pixel sigma "
                     "(a gross misfit: wrong correspondences, random pixels, a bad camera)",
}
