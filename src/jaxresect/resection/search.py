"""The decision step of the whole-video solve: each frame's minimum, found on the host.

For every frame, the closed-form candidates (:mod:`.starts`), then Levenberg-Marquardt in
rounds from each stage's starts, the best kept (:func:`stages`); with a robust loss, the
outliers flagged and the frame re-adjusted without them.  The outcome is a
:class:`~jaxresect.resection.data.Minimum` per frame: the pose reached, its status, the
targets the final fit used.  These are decisions (which start won, which targets are
outliers): they carry no derivative; the report at the minimum does
(:mod:`jaxresect.resection.report`).

The kernels run over the frames a stage needs only (:class:`~jaxresect.resection.frames.Frames`:
gathered on the host, in chunks of a few fixed sizes, handed to the devices in turn), so a
stage that a few frames need costs only those frames, and a batch never waits for its slowest
frame.  The same host code serves every call: an eager one runs it directly, a traced one
(``jit``, ``vmap``, ``grad``) through :func:`jaxresect._runtime.decisions.decide`.
"""

from __future__ import annotations

import dataclasses
import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from ..status import Status
from . import adjustment as adj
from .data import FrameData, Minimum, Shared, points_of
from .frames import Frames, batched
from .report import Tests, fit_fails, flagged
from .starts.candidates import Candidates, frame_candidates, normalised
from .starts.dlt import COLLINEAR_TOL
from .starts.rotation_search import search_pose

__all__ = ["Statics", "search", "geometry"]


class Statics(eqx.Module):
    """Everything static about one search (one compiled kernel set per distinct value)."""

    setup: adj.Setup = eqx.field(static=True)
    mode: str = eqx.field(static=True)
    """The closed forms built: ``"general"``, ``"planar"`` or ``"both"`` (the frames'
    geometry decides; :func:`geometry`)."""
    has_init: bool = eqx.field(static=True)
    planar_tol: float = eqx.field(static=True)
    tests: Tests = eqx.field(static=True)

    @property
    def plain(self) -> adj.Setup:
        return dataclasses.replace(self.setup, robust=None)


def geometry(points, vis, planar_tol):
    """Per frame 0 general / 1 planar / 2 degenerate from the visible points (NumPy),
    computing each distinct visibility pattern once."""
    F, n = vis.shape
    if points.ndim == 2:
        # distinct visibility patterns: rows packed into bytes, sorted as one key each
        packed = np.ascontiguousarray(np.packbits(vis, axis=1))
        keys = packed.view(np.dtype((np.void, packed.shape[1]))).ravel()
        _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
        patterns = vis[first]
        P = np.broadcast_to(points, (len(patterns), n, 3))
    else:
        patterns, inverse, P = vis, np.arange(F), points
    w = patterns.astype(float)
    c = np.einsum("fn,fni->fi", w, P) / np.maximum(w.sum(1), 1)[:, None]
    A = (P - c[:, None]) * w[..., None]
    s = np.sqrt(np.clip(np.linalg.eigvalsh(np.einsum("fni,fnj->fij", A, A)), 0, None))[:, ::-1]
    s1 = np.maximum(s[:, 0], 1e-300)
    geo = np.where(s[:, 1] / s1 < COLLINEAR_TOL, 2, np.where(s[:, 2] / s1 < planar_tol, 1, 0))
    return geo[np.asarray(inverse).ravel()].astype(np.int32)


class _Geometry(eqx.Module):
    """The frames' geometry class, a per-frame input of the candidates' kernel."""

    geometry: Array


# ------------------------------------------------------------------------- per-frame kernels
def _k_candidates(st: Statics, sh: Shared, fd: FrameData, geo: _Geometry) -> Candidates:
    mode = st.mode
    return frame_candidates(
        sh.dist, sh.K, points_of(sh, fd), fd.pixels, fd.weights, planar_tol=st.planar_tol,
        distorted=st.setup.distorted, geometry=geo.geometry, branches=mode,
        init=(fd.R_init, fd.t_init) if st.has_init else None)


def _k_search(st: Statics, sh: Shared, fd: FrameData, R1, R2):
    """The rotation search's start (:mod:`.starts.rotation_search`), the closed forms'
    rotations among its starts: ``(R, t, ok)``."""
    xn = normalised(sh.dist, sh.K, fd.pixels, fd.weights, st.setup.distorted)
    R, t, cost = search_pose(points_of(sh, fd), xn, fd.weights, extra_starts=jnp.stack([R1, R2]))
    return R, t, jnp.isfinite(cost)


def _k_refine(setup: adj.Setup, sh: Shared, fd: FrameData, start: adj.Refined,
              weights, budget) -> adj.Refined:
    """Levenberg-Marquardt from ``start`` with these point ``weights``, for at most ``budget``
    evaluations (a per-frame number: one program serves every round)."""
    return adj.refine(setup, sh.k, points_of(sh, fd), fd.obs, weights, start.R, start.t,
                      start.interior, max_steps=budget)


def _k_outliers(st: Statics, sh: Shared, fd: FrameData, at: adj.Refined):
    """Outliers at a pose: residual norms against a robust scale (Rayleigh median)."""
    w = fd.weights
    n = w.shape[0]
    frame = adj.frame_at(at.R, at.t, points_of(sh, fd), fd.obs, w, at.interior)
    r = adj.residuals(st.plain, jnp.zeros(len(st.setup.free), fd.obs.dtype), frame, sh.k)
    return flagged(st.tests, jnp.sqrt(jnp.sum(r.reshape(2, n).T ** 2, -1)), w)


_candidates_batch = batched(_k_candidates, out=Candidates)
_search_batch = batched(_k_search, out=tuple)
_refine_batch = batched(_k_refine, out=adj.Refined)
_outliers_batch = batched(_k_outliers)


# ------------------------------------------------------------------------- the staged search
def _budgets(first: int, total: int) -> list[int]:
    """The evaluations allowed in each round: ``first``, then twice the last round's, until
    ``total`` are spent."""
    out, b = [], max(1, first)
    while sum(out) < total:
        out.append(min(b, total - sum(out)))
        b *= 2
    return out


def _refine_rounds(fr: Frames, setup: adj.Setup, budgets: list[int], start: adj.Refined, mask,
                   weights) -> adj.Refined:
    """Levenberg-Marquardt from ``start`` on the frames of ``mask``, in rounds of ``budgets``
    evaluations (:func:`_budgets`): after each round only the frames still unconverged go on,
    from where they stopped, so a batch never waits for its slowest frame."""
    kernel = functools.partial(_refine_batch, setup)
    n = start.status.shape[0]
    cur = eqx.tree_at(lambda z: z.status, start,
                      np.full(start.status.shape, int(Status.NO_CONVERGENCE), np.int32))
    cur = eqx.tree_at(lambda z: z.steps, cur, np.zeros(start.steps.shape, np.int32))
    pending = mask
    for budget in budgets:
        if not np.any(pending):
            break
        out = fr.apply(kernel, pending, cur, cur, weights, np.full((n,), budget, np.int32))
        out = eqx.tree_at(lambda z: z.steps, out,
                          np.where(pending, cur.steps + out.steps, cur.steps))
        cur, pending = out, pending & (out.status == Status.NO_CONVERGENCE)
    return cur


def _better(fr: Frames, a: adj.Refined, b: adj.Refined, consider, replace=False):
    """Per frame: ``b`` where it is valid and lower in objective than ``a`` (or ``a`` failed);
    ``b`` everywhere when ``replace``."""
    ok_a, ok_b = a.status == Status.OK, b.status == Status.OK
    take = consider & ok_b & (~ok_a | (b.objective < a.objective * (1 - 1e-12)))
    return fr.where(np.logical_or(replace, take), b, a)


def _rotation_angle_deg(Ra, Rb):
    c = (np.einsum("fij,fij->f", Ra, Rb) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def _shifted(a, by):
    """``a`` moved ``by`` frames along its first axis (edge frames repeat)."""
    if by > 0:
        return np.concatenate([a[:1]] * by + [a[:-by]], 0)
    return np.concatenate([a[-by:]] + [a[-1:]] * (-by), 0)


def _poor(fr: Frames, st: Statics, sol: adj.Refined, w):
    """Per frame: the report's poor-fit test fails at ``sol`` (a local minimum far above the
    pixel noise; the robust objective, when robust, is a lower bound)."""
    sig = fr.shared.sigma_px
    sig = None if sig is None else np.asarray(sig)
    return fit_fails(st.tests, sol.objective, 2.0 * np.sum(w, -1) - len(st.setup.free), sig,
                     np)


class _Search(eqx.Module):
    """The search's state between its stages, per frame: the best solution so far, the
    Levenberg-Marquardt steps and the starts spent, and whether the frame has a start."""

    best: adj.Refined
    steps: Array
    starts: Array
    ok0: Array


def stages(fr: Frames, st: Statics, opts, cand, w) -> list:
    """The search's stages in order, each ``state -> (start, need, ok0)``: the start it refines,
    the frames that need it, and which frames have a start afterwards.

    1. the first candidate (every frame that has one);
    2. the second candidate, where it can win: the other IPPE pose or EPnP/DLT (two starts in
       the same basin -- DLT and EPnP usually agree -- are refined once);
    3. few points and much noise: where the closed forms' starts end behind the camera, never
       converge or fit far worse than the noise, the rotation search from the cube's rotations;
    4. a video is smooth: a neighbour's solution (the one before, then the one after), where
       the frame failed or its rotation jumps from that neighbour's.
    """
    zero = np.zeros(cand.cost1.shape, np.int32)
    inf = np.full(cand.cost1.shape, np.inf)

    def start(R, t, interior=None):
        interior = np.zeros(R.shape[:1] + (3,)) if interior is None else interior
        return adj.Refined(R=R, t=t, interior=interior, status=zero, steps=zero, objective=inf)

    def first(s: _Search):
        return start(cand.R1, cand.t1), s.ok0, s.ok0

    def close(R, t, deg):
        return (_rotation_angle_deg(R, cand.R2) < deg) & (
            np.linalg.norm(t - cand.t2, axis=-1) < deg * np.pi / 180 * np.linalg.norm(t, axis=-1))

    def second(s: _Search):
        same = close(cand.R1, cand.t1, opts.same_deg)
        # non-coplanar: both closed forms estimate the one pose; the second start within
        # near_deg of the first one's minimum ends there (the narrow 3D field: 22 % of its
        # frames refined it, 11 % now)
        same = same | (~cand.planar & (s.best.status == Status.OK) &
                       close(s.best.R, s.best.t, opts.near_deg))
        need = s.ok0 & opts.retry & (cand.cost2 < np.inf) & (
            ((cand.cost2 <= opts.second_ratio * cand.cost1) & ~same) |
            (s.best.status != Status.OK))
        return start(cand.R2, cand.t2), need, s.ok0

    def rotations(s: _Search):
        need = ~cand.planar & ((cand.status == Status.BEHIND_CAMERA) |
                               (s.ok0 & ((s.best.status != Status.OK) |
                                         _poor(fr, st, s.best, w))))
        eye = np.broadcast_to(np.eye(3), cand.R1.shape)
        # a handful of frames need the search (a narrow 3D field: 1 in 1000) and it costs ~0.6
        # ms a frame there (a refinement round ~11 us): a chunk of 8 for them, not 32
        Rs, ts, oks = fr.apply(functools.partial(_search_batch, st), need,
                               (eye, np.zeros(cand.t1.shape), np.zeros(need.shape, bool)),
                               cand.R1, cand.R2, tiny=8)
        need = need & oks
        return start(Rs, ts), need, s.ok0 | need

    def neighbour(s: _Search, by: int):
        b = s.best
        idx = np.arange(fr.n)
        inside = (idx >= 1) if by > 0 else (idx <= fr.n - 2)
        Rn = _shifted(b.R, by)
        jump = _rotation_angle_deg(b.R, Rn) > opts.neighbour_deg
        need = s.ok0 & (_shifted(b.status, by) == Status.OK) & inside & (
            (b.status != Status.OK) | jump)
        return start(Rn, _shifted(b.t, by), _shifted(b.interior, by)), need, s.ok0

    out = [first, second]
    if opts.retry and opts.search and not st.has_init:
        out.append(rotations)
    if opts.retry and opts.neighbours and fr.n > 1:
        out += [functools.partial(neighbour, by=1), functools.partial(neighbour, by=-1)]
    return out


def _ahead(fr: Frames, st: Statics) -> None:
    """The kernels every search runs -- the candidates and Levenberg-Marquardt's round -- traced
    now and compiled side by side in the background (:meth:`Frames.ahead`: a first run
    compiles on every core, not one kernel at a time)."""
    n, m = fr.data.weights.shape

    def like(*shape, dtype=np.float64):
        return jax.ShapeDtypeStruct((n,) + shape, dtype)
    i32 = np.int32
    fr.ahead(_candidates_batch, st, _Geometry(geometry=like(dtype=i32)))
    fr.ahead(_refine_batch, st.setup,
             adj.Refined(R=like(3, 3), t=like(3), interior=like(3), status=like(dtype=i32),
                         steps=like(dtype=i32), objective=like()), like(m), like(dtype=i32))


def search(fr: Frames, st: Statics, opts, geo) -> Minimum:
    """Each frame's minimum (NumPy, on the host): the candidates, the stages' refinements in
    rounds (the best kept), and with a robust loss the outliers left out and the frame
    re-adjusted."""
    setup = st.setup
    budgets = _budgets(int(opts.round_steps), int(opts.max_steps))
    _ahead(fr, st)
    cand = fr.apply(functools.partial(_candidates_batch, st), None, None,
                    _Geometry(geometry=geo))
    ok0 = cand.status == Status.OK
    zero = np.zeros(cand.cost1.shape, np.int32)
    w = fr.data.weights
    steps_of = stages(fr, st, opts, cand, w)
    first, _, _ = steps_of[0](_Search(best=None, steps=zero, starts=zero, ok0=ok0))
    state = _Search(best=first, steps=zero, starts=zero, ok0=ok0)
    for k, fn in enumerate(steps_of):
        start, need, ok_after = fn(state)
        found = _refine_rounds(fr, setup, budgets, start, need, w)
        # the first stage's result is the search's first best, converged or not
        best = _better(fr, state.best, found, need, replace=k == 0)
        state = _Search(best=best, steps=state.steps + np.where(need, found.steps, 0),
                        starts=state.starts + need, ok0=ok_after)
    best, steps, starts, ok0 = state.best, state.steps, state.starts, state.ok0
    status = np.where(ok0, best.status, cand.status)
    w_fit = w
    outliers = np.zeros(w.shape, bool)
    if setup.robust is not None:
        good = status == Status.OK
        outliers = fr.apply(functools.partial(_outliers_batch, st), good, outliers, best)
        w_fit = np.where(outliers, 0.0, w)
        plain = _refine_rounds(fr, st.plain, budgets, best, good, w_fit)
        steps = steps + np.where(good, plain.steps, 0)
        best = fr.where(good, plain, best)
        status = np.where(good, plain.status, status)
    return Minimum(R=best.R, t=best.t, interior=best.interior, status=status, steps=steps,
                   planar=cand.planar, outliers=outliers, weights_fit=w_fit, starts=starts)
