"""The options of the whole-video resection, :class:`AdjustmentOptions` (static: each distinct
set compiles once; checked once, when it is made), and the parameters it adjusts."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Literal

import equinox as eqx
import jax

from .._numerics.robust import AbstractRobustLoss, robust_loss
from ..collinearity import PARAMETER_NAMES
from . import adjustment as adj
from .starts.dlt import PLANAR_TOL

__all__ = ["AdjustmentOptions", "free_parameters"]

_BLOCK_SIZE = 65536


def _fix(value) -> tuple[str, ...]:
    return (value,) if isinstance(value, str) else tuple(value)


def _devices(value):
    return None if value is None else tuple(value)


class AdjustmentOptions(eqx.Module):
    """Options of the per-frame adjustment (all static: each distinct set compiles once).

    >>> jr.resect(cam, X, x, options=jr.AdjustmentOptions(robust="huber", interior="free"))
    """

    interior: Literal["fixed", "free"] = eqx.field(static=True, default="fixed")
    """``"fixed"`` (the six exterior parameters) or ``"free"`` (the self-calibrating
    resection: also ``f, x0, y0``, the seeds' nine corrections)."""
    fix: tuple[str, ...] = eqx.field(static=True, default=(), converter=_fix)
    """Names from :data:`~jaxresect.PARAMETER_NAMES` held at their approximate values (e.g.
    ``("x0", "y0")``).  Holding an angle fixed switches the rotation to omega-phi-kappa
    corrections (singular at phi = +-90 deg)."""
    robust: AbstractRobustLoss | None = eqx.field(static=True, default=None,
                                                  converter=robust_loss)
    """``None`` (least squares), ``"huber"``, ``"cauchy"`` or a loss with its scale
    (:class:`~jaxresect.Huber`, :class:`~jaxresect.Cauchy`; 2 px by default): a robust loss
    for tracking blunders; points flagged as outliers are then dropped and the frame
    re-adjusted."""
    devices: tuple | None = eqx.field(static=True, default=None, converter=_devices)
    """The JAX devices the chunks of frames are handed to in turn.  Default: every local device,
    each but the first taking chunks once its program is compiled for it (in the background,
    started by a stage of at least 16 chunks, 4,096 frames at the default ``chunk_size``; from
    the persistent cache in a later run) -- see :mod:`jaxresect._runtime.config` for how many
    CPU devices jaxresect asks JAX for.  The answer is the same whatever the devices."""
    tol: float = eqx.field(static=True, default=1e-3)
    """Termination tolerance in pixels: a frame has converged when the Gauss-Newton step still
    open would move its residuals by less than this (``|J s|``)."""
    max_steps: int = eqx.field(static=True, default=100)
    """Evaluations of the residuals and their Jacobian allowed per start (every round's start
    counts as one); a frame that reaches it gets ``Status.NO_CONVERGENCE``."""
    chunk_size: int | None = eqx.field(static=True, default=256)
    """Frames per compiled batch (eager inputs); a stage that only some frames need runs on
    those frames alone, in batches of this size (or one batch of 32 when fewer)."""
    round_steps: int = eqx.field(static=True, default=4)
    """Levenberg-Marquardt evaluations in the first round: every frame gets this many, then
    only the frames still unconverged go on from where they stopped, in rounds of twice the
    last round's evaluations, up to ``max_steps`` in all.  A batch pays for its typical frame,
    not its slowest: a closed-form start converges in two (a board) to three (a narrow 3D
    field) evaluations, and every round's start is evaluated again."""
    block_size: int = eqx.field(static=True, default=_BLOCK_SIZE)
    """Deprecated, without effect (a warning when set): results are written to host buffers
    chunk by chunk, so the working memory does not grow with the video's length."""
    planar_tol: float = eqx.field(static=True, default=PLANAR_TOL)
    """Targets whose centred point cloud has ``s3 / s1`` below this are treated as planar."""
    outlier_threshold: float = eqx.field(static=True, default=4.0)
    """A point is an outlier when its residual exceeds this many robust standard deviations
    (``sigma = median |v| / 1.1774``, the Rayleigh median) ..."""
    outlier_min_px: float = eqx.field(static=True, default=1.0)
    """... and this many pixels."""
    retry: bool = eqx.field(static=True, default=True)
    """Refine the further candidates too: the second closed-form start (the other IPPE pose of
    a planar target; EPnP or the DLT, whichever came second) where it can win, and the
    neighbouring frames' solutions where a frame failed or its rotation jumps by more than
    ``neighbour_deg`` from a neighbour's.  Each frame keeps its lowest-cost valid solution.
    All in JAX, the same eagerly and under ``jit``."""
    second_ratio: float = eqx.field(static=True, default=4.0)
    """The second closed-form start is refined when its closed-form cost is within this factor
    of the first's (or the first failed): otherwise it cannot end lower."""
    same_deg: float = eqx.field(static=True, default=2.0)
    """Two closed-form starts closer than this (degrees of rotation, and the same fraction of a
    radian in translation relative to the range) lie in one basin: the second is skipped."""
    near_deg: float = eqx.field(static=True, default=5.0)
    """Non-coplanar targets: the second closed-form start (EPnP or the DLT) is skipped where it
    lies this close (as for ``same_deg``) to the minimum refined from the first: both closed
    forms estimate the one pose, and a start that near it ends there (0: never skipped)."""
    search: bool = eqx.field(static=True, default=True)
    """The rotation search (:mod:`jaxresect.resection.starts.rotation_search`) for non-coplanar
    frames whose
    closed-form starts all end behind the camera, unconverged, or at a fit that fails the
    poor-fit test (few points, much noise: the DLT and EPnP degrade there).  It costs only the
    frames that need it, eagerly and under ``jit``."""
    neighbours: bool = eqx.field(static=True, default=True)
    """The neighbours' sweep (see ``retry``)."""
    neighbour_deg: float = eqx.field(static=True, default=10.0)
    """Rotation jump (degrees) from a neighbour's solution that makes it a candidate."""
    fit_sigma_px: float = eqx.field(static=True, default=2.0)
    """A-priori pixel sigma of the poor-fit test when ``sigma_px`` is not given: a frame whose
    residuals fail the chi-square test against it (at ``fit_z`` standard normal quantiles,
    p = 1e-6) gets ``Status.POOR_FIT``.  Decided per frame, from that frame alone."""
    fit_z: float = eqx.field(static=True, default=4.753)
    """Normal quantile of the poor-fit test (4.753: one false alarm in a million frames)."""

    def __check_init__(self):
        if self.block_size != _BLOCK_SIZE:
            warnings.warn("AdjustmentOptions.block_size is deprecated and has no effect (the "
                          "results go to host buffers chunk by chunk); it will be removed",
                          DeprecationWarning, stacklevel=3)
        if self.interior not in ("fixed", "free"):
            raise ValueError(f"argument 'interior': expected 'fixed' or 'free', got "
                             f"{self.interior!r}")
        free_parameters(self.interior, self.fix)
        if self.devices is not None:
            if not self.devices:
                raise ValueError("argument 'devices': no device given")
            bad = [d for d in self.devices if not isinstance(d, jax.Device)]
            if bad:
                raise ValueError(f"argument 'devices': expected JAX devices, got {bad[0]!r}")
        for name in ("max_steps", "round_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"argument {name!r}: expected a positive integer, got {v!r}")

    @property
    def free(self) -> tuple[tuple[int, ...], bool]:
        """The adjusted unknowns' slots and whether an angle is held
        (:func:`free_parameters`)."""
        return free_parameters(self.interior, self.fix)


def free_parameters(interior: str, fix: Sequence[str]) -> tuple[tuple[int, ...], bool]:
    """The adjusted unknowns' slots ``(rotation, translation, interior)`` for ``interior``
    (``"fixed"``/``"free"``) and ``fix`` (names of :data:`~jaxresect.PARAMETER_NAMES`), and
    whether an angle is held (the rotation then by omega-phi-kappa corrections); one-line
    ``ValueError`` naming the argument."""
    if interior not in ("fixed", "free"):
        raise ValueError(f"argument 'interior': expected 'fixed' or 'free', got {interior!r}")
    if isinstance(fix, str):
        fix = (fix,)
    unknown = [p for p in fix if p not in PARAMETER_NAMES]
    if unknown:
        raise ValueError(f"argument 'fix': unknown parameter(s) {', '.join(map(repr, unknown))} "
                         f"(expected some of {', '.join(PARAMETER_NAMES)})")
    names = list(adj.EXTERIOR) + (list(adj.INTERIOR) if interior == "free" else [])
    free = [PARAMETER_NAMES.index(p) for p in names if p not in fix]
    if not free:
        raise ValueError("argument 'fix': every parameter is fixed; nothing to adjust")
    # unknowns are ordered (rotation, translation, interior) inside the adjustment
    order = {3: 0, 4: 1, 5: 2, 0: 3, 1: 4, 2: 5, 6: 6, 7: 7, 8: 8}
    slots = tuple(sorted(order[i] for i in free))
    return slots, any(a in fix for a in adj.ANGLES)

