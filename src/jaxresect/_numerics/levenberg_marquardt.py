"""Levenberg-Marquardt for one small least-squares problem, written for ``vmap`` over a video.

The per-frame adjustment has k <= 9 unknowns and a few hundred residuals, and the whole video
runs it in one batch.  Under ``vmap`` a ``while_loop`` carries every frame's state through
every step, and optimistix's Gauss-Newton family carries the residuals and the Jacobian (twice:
the function information and the descent's copy) and evaluates both branches of each
accept/reject ``cond``: measured on a 9x6 board (2048 frames, 54 points, 2-core CPU) a step
cost ~15 us per frame where the Jacobian itself costs ~4 us.  This loop carries only the
normal equations ``N = J^T J``, ``g = J^T r`` and the objective (k^2 + k + 1 numbers), and it
ends when the Gauss-Newton step still open closes the problem, without evaluating that last
step: a frame started by a closed form (IPPE, the DLT) typically needs two evaluations of the
system where the Cauchy test on the last accepted step needs four.  Each step is tested right
after its evaluation, so a batch whose frames have all converged runs no further evaluation.

The algorithm (Madsen, Nielsen & Tingleff, *Methods for non-linear least squares problems*,
2004, section 3.2; the damping is ``lambda I`` on unknowns scaled to comparable units):

* at ``y`` with ``N, g``: the Gauss-Newton step ``s = -N^-1 g`` moves the residuals by
  ``|J s| = sqrt(s^T N s)``; the frame has converged at ``y + s`` when that is below ``tol``
  (no residual would move by ``tol``; a weakly determined direction -- a narrow field's
  rotation against translation -- may still move far in the unknowns, well inside its standard
  deviation), or when Gauss-Newton's local convergence shows -- ``|J s|`` at most ``RATE``
  (0.1) of the previous point's -- and the step after ``s`` predicted at that rate is below
  ``tol / SAFETY`` (1e-4 px).  The second test saves the evaluation that only confirms a
  converging frame: on a 9x6 board 86 % of the frames stop after two evaluations, against 68 %
  with the first test alone, and on a narrow 3D field 11 % need a second round, against 24 %;
  the minimum moves by less than 2e-8 of its objective (tests/test_adjustment.py checks it
  against optimistix);
* otherwise the damped step ``d = -(N + lambda I)^-1 g`` is evaluated; the gain ratio
  ``rho = (F(y) - F(y + d)) / (L(0) - L(d))`` (``F`` half the objective, ``L`` its
  Gauss-Newton model) accepts it when ``rho > 0`` and scales ``lambda`` by
  ``max(1/3, 1 - (2 rho - 1)^3)``; a rejected step multiplies ``lambda`` by ``nu`` (at least
  to ``tau_rejected`` of ``N``'s largest diagonal element) and doubles ``nu``.

Every frame keeps its own result: ``converged``, the evaluations it took, and whether the
objective stayed finite.  ``tests/test_adjustment.py`` checks the minimum against
``optimistix.LevenbergMarquardt`` and against OpenCV's ``solvePnPRefineLM``.
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from . import linalg as _la


class Normal(eqx.Module):
    """A least-squares system at one point: the objective ``|r|^2`` and the normal equations
    ``N = J^T J``, ``g = J^T r`` of the residuals ``r`` and their Jacobian ``J``, given as
    ``J^T`` (the unknowns leading: the sums over the residuals run along contiguous memory,
    2.5 times faster under ``vmap`` on a CPU than over ``J``'s short rows, ``_linalg.gram``).

    The loop asks a system for its damped step (:meth:`step`), the quadratic form ``d^T N d``
    (:meth:`quadratic`) and the scale its damping starts from (:meth:`scale`); a problem with
    structure (a bundle adjustment's Schur complement) subclasses this one and answers them
    from its blocks."""

    objective: Array
    N: Array
    g: Array

    @classmethod
    def of(cls, r, JT) -> Normal:
        return cls(objective=jnp.sum(r * r), N=_la.gram(JT.T), g=_la.gram(JT.T, None, r))

    def step(self, lam):
        """``(d, ok)``: the damped step ``d = -(N + lam I)^-1 g`` (unknowns scaled to comparable
        units) and whether the damped matrix factored."""
        k = self.N.shape[0]
        L, ok = _la.cholesky(self.N + lam * jnp.eye(k, dtype=self.N.dtype))
        return -_la.cho_solve(L, self.g), ok

    def quadratic(self, d):
        """``d^T N d``."""
        return jnp.dot(d, self.N @ d)

    def scale(self):
        """What the damping is relative to: ``N``'s largest diagonal element."""
        return jnp.max(jnp.diagonal(self.N))


class Result(eqx.Module):
    y: Array
    """The unknowns reached."""
    converged: Array
    """The Gauss-Newton step still open at ``y`` was below the tolerance."""
    steps: Array
    """Evaluations of the system (the start included)."""
    finite: Array
    """Every evaluation accepted was finite."""


class _State(eqx.Module):
    y: Array
    at: Normal
    open: Array
    lam: Array
    nu: Array
    steps: Array
    done: Array
    floor: Array


def _open_step(at: Normal):
    """The Gauss-Newton step still open and how far it would move the residuals, ``|J s|``."""
    gn, ok = at.step(jnp.zeros((), at.objective.dtype))
    js = jnp.sqrt(jnp.maximum(at.quadratic(gn), 0.0))
    return gn, jnp.where(ok, js, jnp.inf)


RATE = 0.1
"""Gauss-Newton's local convergence is seen when the open step moves the residuals by at most
this fraction of the previous point's open step."""
SAFETY = 10.0
"""... and the step after the open one, predicted from that rate, is below ``tol / SAFETY``."""


def _converged(js, previous, tol):
    """The open step ``s`` (``|J s| = js``) closes the problem: it is below ``tol``, or the
    contraction from the previous point (``previous``) shows Gauss-Newton's local convergence
    and predicts the step after ``s`` far below ``tol`` (no contraction is seen from a point
    whose open step did not exist: its system was not positive definite)."""
    seen = (previous > 0) & jnp.isfinite(previous)
    rate = js / jnp.where(seen, previous, 1.0)
    return (js < tol) | (seen & (rate <= RATE) & (SAFETY * rate * js < tol))


def levenberg_marquardt(system: Callable[[Array], Normal], y0, *, tol: float,
                        max_steps: int, tau: float = 1e-6,
                        tau_rejected: float = 1e-3, flat: float | None = None) -> Result:
    """Minimise ``system(y).objective`` from ``y0``.

    Args:
        system: ``y -> Normal`` at ``y``.
        tol: the frame has converged when the Gauss-Newton step ``s`` still open would change
            the residuals by ``|J s| = sqrt(s^T N s)`` less than this (the residuals' units),
            or when the contraction seen predicts the next step below ``tol / SAFETY``.
        max_steps: at most this many evaluations of ``system`` (the start's included).
        tau: the initial damping relative to the largest diagonal element of ``N`` (small:
            a start from a closed form is close, so the first step is nearly Gauss-Newton).
        tau_rejected: after a rejected step the damping is at least this much of that element
            (the usual start of Madsen et al.), so that a far start -- a neighbour's pose, a
            mirrored plane -- is not spent doubling a tiny damping until it bites.
        flat: also converged where a step's actual or predicted decrease is below this
            fraction of the objective (the rounding floor of a large, ill-conditioned problem
            -- a calibration's rational model -- reached before ``tol``); ``None``: never.
    """
    at0 = system(y0)
    dtype = y0.dtype
    gn0, js0 = _open_step(at0)
    small0 = js0 < tol
    state = _State(y=jnp.where(small0, y0 + gn0, y0), at=at0, open=js0,
                   lam=tau * at0.scale(), nu=jnp.asarray(2.0, dtype),
                   steps=jnp.asarray(1, jnp.int32), done=small0,
                   floor=tau_rejected * at0.scale())

    def cond(s: _State):
        return ~s.done & (s.steps < max_steps) & jnp.isfinite(s.at.objective)

    def body(s: _State) -> _State:
        # every frame in the loop is open (not converged): one damped step, evaluated, then
        # the test of the step open at the point kept, so that a frame stops at the
        # evaluation that shows it has converged (a batch runs no evaluation beyond it)
        at = s.at
        d, _ = at.step(s.lam)
        new = system(s.y + d)
        predicted = -(jnp.dot(at.g, d) + 0.5 * at.quadratic(d))
        actual = 0.5 * (at.objective - new.objective)
        rho = actual / jnp.where(predicted > 0, predicted, jnp.inf)
        accept = jnp.isfinite(new.objective) & (actual > 0) & (rho > 0)
        lam_ok = s.lam * jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
        keep = lambda a, b: jax.tree_util.tree_map(  # noqa: E731
            lambda u, v: jnp.where(accept, u, v), a, b)
        y = jnp.where(accept, s.y + d, s.y)
        # a rejected step leaves the point, whose open step was not small
        gn, js = _open_step(new)
        small = accept & _converged(js, s.open, tol)
        done = small
        if flat is not None:
            floor = flat * at.objective
            done = done | (accept & (2.0 * actual <= floor)) | (2.0 * predicted <= floor)
        return _State(y=jnp.where(small, y + gn, y), at=keep(new, at),
                      open=jnp.where(accept, js, s.open),
                      lam=jnp.where(accept, lam_ok, jnp.maximum(s.lam * s.nu, s.floor)),
                      nu=jnp.where(accept, 2.0, 2.0 * s.nu),
                      steps=s.steps + 1, done=done, floor=s.floor)

    out = jax.lax.while_loop(cond, body, state)
    return Result(y=out.y, converged=out.done, steps=out.steps,
                  finite=jnp.isfinite(out.at.objective))
