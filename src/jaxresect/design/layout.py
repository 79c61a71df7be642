"""Layout optimisation: where to put K targets on the structure's faces.

Targets live on rectangles (:class:`~jaxresect.design.Region`) through a bounded
parametrisation ``(a, b) = lo + (hi - lo) sigmoid(z)``, so they never leave their region.  For a
range of expected poses (the structure at rest and moved by its expected motion), the smooth
version of the :class:`~jaxresect.design.Criterion` (:meth:`Criterion.smooth`) of the predicted
covariance is minimised by Adam over ``z``, with quadratic penalties (weight growing
geometrically over the steps) for the constraints:

* any two targets at least ``min_spacing`` apart (a moved or added target against every other);
* every moved or added target in front of the camera (depth > ``min_depth``) and inside the
  image with ``margin_px`` to spare, in every expected pose;
* a face seen within ``max_view_angle`` of its normal (regions that give one).

New targets (``n_add``) are first placed greedily, one at a time, at the feasible grid cell
(:func:`~jaxresect.design.regions.region_grid`) that lowers the criterion most (with a weak prior
so that the first two or three targets can be compared).  Then exchange rounds (Fedorov's
exchange algorithm on the grid) let every movable target jump to the cell, on any region, that
lowers the criterion most; this is what moves targets between faces, which the descent alone
cannot.  Finally every movable target is refined together by the descent, within its region.
The best feasible iterate is returned (all constraints within ``tolerance``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .._runtime import compile as _compile
from ..camera import Camera
from .criterion import Criterion
from .estimation import Estimation, as_rotations
from .precision import Prediction, _jacobians, _predict_one, predict, visibility
from .regions import Region, region_grid

__all__ = ["LayoutOptions", "Targets", "Layout", "PlacementMap", "optimise_layout",
           "placement_map", "layout_criterion"]

_WEAK_PRIOR = np.diag([1.0, 1.0, 1.0, 1e-2, 1e-2, 1e-2, 1e-6, 1e-6, 1e-6])  # no JAX at import
"""Prior information of the greedy placement: sigma 1 rad, 10 m, 1000 px."""


class LayoutOptions(eqx.Module):
    """Constraints and settings of :func:`optimise_layout` (static: each set compiles once)."""

    min_spacing: float = eqx.field(static=True, default=0.2)
    """Smallest distance between two targets (m)."""
    edge_margin: float = eqx.field(static=True, default=0.0)
    """Smallest distance of a target from its region's edges (m)."""
    margin_px: float = eqx.field(static=True, default=10.0)
    """Targets project at least this far inside the image (px), in every expected pose."""
    min_depth: float = eqx.field(static=True, default=0.5)
    """Targets lie at least this far in front of the camera (m)."""
    max_view_angle: float = eqx.field(static=True, default=75.0)
    """Largest angle between a region's normal and the direction to the camera (deg)."""
    steps: int = eqx.field(static=True, default=300)
    """Adam steps."""
    learning_rate: float = eqx.field(static=True, default=0.08)
    """Adam's step size in the unbounded coordinates ``z`` (a whole region spans ~8 units);
    decayed by a cosine to a tenth of it."""
    smooth_power: float = eqx.field(static=True, default=16.0)
    """Exponent of the smooth max (:meth:`Criterion.smooth`)."""
    penalty: tuple[float, float] = eqx.field(static=True, default=(10.0, 1e4))
    """Penalty weight at the first and at the last step (geometric in between), relative to
    the criterion normalised by its starting value."""
    exchange_rounds: int = eqx.field(static=True, default=2)
    """Rounds of the exchange step before the descent: each movable target in turn jumps to
    the grid cell (on any region) that lowers the criterion most, if that beats its place."""
    grid: int = eqx.field(static=True, default=12)
    """Candidate cells along a region's longer edge for the greedy placement and the map."""
    tolerance: float = eqx.field(static=True, default=0.01)
    """A constraint counts as met when violated by less than this fraction of its scale
    (``min_spacing``, ``max(margin_px, 10) px``, ``min_depth``, 0.1 in the cosine)."""


@dataclass(frozen=True, eq=False)
class Targets:
    """A given layout of targets for :func:`optimise_layout` and :func:`placement_map`: where
    they are, what they are called and which may move (checked once, when made).

    >>> design.optimise_layout(cam, regions, R, t, 1.0, targets=design.Targets(X, movable=m))
    """

    points: Float[np.ndarray, "n 3"]
    """``(n, 3)`` target coordinates (structure axes, m); kept as a float array."""
    ids: tuple[str, ...] | None = None
    """Their names (default ``T1, T2, ...``); kept as a tuple of strings."""
    movable: Bool[np.ndarray, " n"] | None = None
    """``(n,)`` booleans: which of them :func:`optimise_layout` may move (default all).  A
    moved target starts from the nearest point of the nearest region; the exchange rounds may
    move it to another region.  (:func:`placement_map` adds to the whole layout.)"""

    def __post_init__(self):
        X = np.asarray(self.points, dtype=float)
        if X.ndim != 2 or X.shape[1] != 3 or not np.all(np.isfinite(X)):
            raise ValueError(f"argument 'points': expected finite coordinates of shape (n, 3), "
                             f"got shape {X.shape}")
        n = X.shape[0]
        ids = tuple(f"T{i + 1}" for i in range(n)) if self.ids is None else \
            tuple(str(i) for i in self.ids)
        if len(ids) != n:
            raise ValueError(f"argument 'ids': expected {n} ids, got {len(ids)}")
        mov = np.ones(n, bool) if self.movable is None else \
            np.asarray(self.movable, bool).reshape(-1)
        if mov.shape != (n,):
            raise ValueError(f"argument 'movable': expected {n} booleans, got shape {mov.shape}")
        object.__setattr__(self, "points", X)
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "movable", mov)


class Layout(eqx.Module):
    """The outcome of :func:`optimise_layout`.

    Attributes:
        points: ``(K, 3)`` the whole layout: the fixed targets, the moved ones, then the added.
        ids: their ids (the given ones, then ``N1, N2, ...``).
        region: ``(K,)`` index of the region of each movable target, -1 for fixed ones.
        start: ``(K, 3)`` the layout the gradient descent started from (after greedy placement).
        before, initial, after: the exact criterion of the given layout (``nan`` when none was
            given or it has too few targets), of ``start`` and of ``points``.
        history: ``(steps,)`` the smooth criterion relative to ``initial``'s, per step.
        violation: the largest remaining constraint violation (fractions of their scales).
        feasible: ``violation <= tolerance``.
    """

    points: Float[Array, "K 3"]
    ids: tuple[str, ...] = eqx.field(static=True)
    region: Int[Array, " K"]
    start: Float[Array, "K 3"]
    before: float = eqx.field(static=True)
    initial: float = eqx.field(static=True)
    after: float = eqx.field(static=True)
    history: Float[Array, " steps"]
    violation: float = eqx.field(static=True)
    feasible: bool = eqx.field(static=True)

    @property
    def improvement(self) -> float:
        """``before / after`` (or ``initial / after`` without a given layout)."""
        ref = self.before if math.isfinite(self.before) else self.initial
        return ref / self.after


class PlacementMap(eqx.Module):
    """Predicted 6DOF sigmas with one more target at each candidate place (worst over poses).

    Attributes:
        points: ``(C, 3)`` candidate places (structure axes, m).
        region: ``(C,)`` region index; ``ab``: ``(C, 2)`` region coordinates.
        sigmas: ``(C, 6)`` worst predicted sigma of each DOF over the poses (m, deg).
        feasible: ``(C,)`` whether a target there meets the visibility constraints.
        base: ``(6,)`` the same without the extra target (``inf`` when the layout alone is
            singular).
    """

    points: Float[Array, "C 3"]
    region: Int[Array, " C"]
    ab: Float[Array, "C 2"]
    sigmas: Float[Array, "C 6"]
    feasible: Bool[Array, " C"]
    base: Float[Array, 6]


# ------------------------------------------------------------------ the problem
class _Problem(eqx.Module):
    camera: Camera
    R: Array
    t: Array
    estimation: Estimation
    """Resolved (:meth:`Estimation.resolve`)."""
    sigma_px: Array
    O: Array
    U: Array
    V: Array
    normal: Array
    lo: Array
    hi: Array
    G: Array
    Js: Array
    criterion: Criterion = eqx.field(static=True)
    options: LayoutOptions = eqx.field(static=True)

    def prediction(self, X, weights=None, prior=None) -> Prediction:
        P = self.R.shape[0]
        w = jnp.ones((P, X.shape[0])) if weights is None else \
            jnp.broadcast_to(weights, (P, X.shape[0]))
        fn = jax.vmap(lambda Ri, ti, wi, G, Js: _predict_one(
            self.camera, X, Ri, ti, self.sigma_px, wi, self.estimation, prior, (G, Js)))
        return fn(self.R, self.t, w, self.G, self.Js)

    def place(self, z, reg):
        ab = self.lo[reg] + (self.hi[reg] - self.lo[reg]) * jax.nn.sigmoid(z)
        return self.O[reg] + ab[:, :1] * self.U[reg] + ab[:, 1:] * self.V[reg]

    def violations(self, X, reg):
        """Per-constraint normalised violations of targets ``X`` (m, 3) on regions ``reg``:
        ``(depth, image, angle)`` each ``(P, m)``."""
        o = self.options
        Xc = jnp.einsum("pij,mj->pmi", self.R, X) + self.t[:, None, :]
        depth = Xc[..., 2]
        v_depth = jax.nn.relu((o.min_depth - depth) / o.min_depth)
        z = jnp.maximum(depth, 1e-3)
        uv = self.camera.project_camera(jnp.concatenate([Xc[..., :2], z[..., None]], -1))
        s = max(o.margin_px, 10.0)
        if self.camera.width is not None:
            w, h = self.camera.width, self.camera.height
            lo = o.margin_px - 0.5
            v_img = jnp.maximum(
                jnp.maximum(jax.nn.relu(lo - uv[..., 0]), jax.nn.relu(uv[..., 0] - (w - 1 - lo))),
                jnp.maximum(jax.nn.relu(lo - uv[..., 1]), jax.nn.relu(uv[..., 1] - (h - 1 - lo))))
            v_img = jnp.where(depth > 0, v_img / s, 0.0)
        else:
            v_img = jnp.zeros_like(depth)
        C = -jnp.einsum("pji,pj->pi", self.R, self.t)                 # camera centres
        d = C[:, None, :] - X[None]
        cosang = jnp.sum(d * self.normal[reg][None], -1) / jnp.sqrt(jnp.sum(d * d, -1) + 1e-12)
        has_n = jnp.sum(self.normal[reg] ** 2, -1) > 0
        cmax = math.cos(math.radians(o.max_view_angle))
        v_ang = jnp.where(has_n[None], jax.nn.relu(cmax - cosang) / 0.1, 0.0)
        return v_depth, v_img, v_ang

    def spacing(self, X_move, X_other):
        """Normalised spacing violations: moved vs moved (upper triangle) and moved vs other."""
        dmin = self.options.min_spacing
        if dmin <= 0:
            return jnp.zeros(1)
        m = X_move.shape[0]

        def dist(a, b):
            d = a[:, None, :] - b[None, :, :]
            return jnp.sqrt(jnp.sum(d * d, -1) + 1e-18)

        vv = jax.nn.relu(1.0 - dist(X_move, X_move) / dmin)
        vv = jnp.where(jnp.triu(jnp.ones((m, m), bool), 1), vv, 0.0).ravel()
        if X_other.shape[0]:
            vv = jnp.concatenate([vv, jax.nn.relu(1.0 - dist(X_move, X_other) / dmin).ravel()])
        return vv


def _loss_parts(problem: _Problem, z, reg, X_fixed):
    X_move = problem.place(z, reg)
    X = jnp.concatenate([X_fixed, X_move])
    # a weak prior keeps a singular start (collinear targets) finite; next to the information
    # of real targets it changes the criterion by ~1e-8 (relative)
    pred = problem.prediction(X, prior=_WEAK_PRIOR)
    smooth = problem.criterion.smooth(problem.options.smooth_power)(pred)
    exact = problem.criterion(pred)
    vd, vi, va = problem.violations(X_move, reg)
    vs = problem.spacing(X_move, X_fixed)
    pen = jnp.sum(vd ** 2) + jnp.sum(vi ** 2) + jnp.sum(va ** 2) + jnp.sum(vs ** 2)
    worst = jnp.maximum(jnp.maximum(jnp.max(vd), jnp.max(vi)),
                        jnp.maximum(jnp.max(va), jnp.max(vs)))
    return smooth, exact, pen, worst


@_compile.filter_jit
def _place_and_check(problem: _Problem, z, reg, X_fixed):
    """The whole layout for ``z`` and its worst constraint violation (no prediction)."""
    X_move = problem.place(z, reg)
    vd, vi, va = problem.violations(X_move, reg)
    vs = problem.spacing(X_move, X_fixed)
    worst = jnp.maximum(jnp.maximum(jnp.max(vd), jnp.max(vi)),
                        jnp.maximum(jnp.max(va), jnp.max(vs)))
    return jnp.concatenate([X_fixed, X_move]), worst


@_compile.filter_jit
def _descend(problem: _Problem, z0, reg, X_fixed):
    o = problem.options
    steps = o.steps
    s0 = jax.lax.stop_gradient(_loss_parts(problem, z0, reg, X_fixed)[0])
    mu0, mu1 = o.penalty
    b1, b2, eps = 0.9, 0.999, 1e-8

    def loss(z, mu):
        s, e, pen, worst = _loss_parts(problem, z, reg, X_fixed)
        return s / s0 + mu * pen, (s, e, worst)

    grad = jax.value_and_grad(loss, has_aux=True)

    def step(carry, k):
        z, m, v, best_z, best_e = carry
        frac = k / max(steps - 1, 1)
        mu = mu0 * (mu1 / mu0) ** frac
        lr = o.learning_rate * (0.1 + 0.45 * (1 + jnp.cos(jnp.pi * frac)))
        (_, (s, e, worst)), g = grad(z, mu)
        g = jnp.where(jnp.isfinite(g), g, 0.0)
        ok = (worst <= o.tolerance) & jnp.isfinite(e) & (e < best_e)
        best_z = jnp.where(ok, z, best_z)
        best_e = jnp.where(ok, e, best_e)
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g * g
        kk = k + 1.0
        mh, vh = m / (1 - b1 ** kk), v / (1 - b2 ** kk)
        z = z - lr * mh / (jnp.sqrt(vh) + eps)
        return (z, m, v, best_z, best_e), s / s0

    init = (z0, jnp.zeros_like(z0), jnp.zeros_like(z0), z0, jnp.asarray(jnp.inf))
    # every iterate but the one after the last step is evaluated (and may be returned)
    (z, _, _, best_z, best_e), hist = jax.lax.scan(step, init, jnp.arange(steps, dtype=float))
    return jnp.where(jnp.isfinite(best_e), best_z, z), hist


@_compile.filter_jit
def _slot_scores(problem: _Problem, X, weights, cands, prior):
    """The layout ``X`` (targets with ``weights`` 0 left out) plus each candidate in turn:
    ``(criterion (C,), worst sigma of each DOF over the poses (C, 6), regular (C,))``.

    One function for the greedy placement, the exchange rounds (a target's own weight set to
    0) and the placement map, so that they share one compilation."""
    Xp = jnp.concatenate([X, jnp.zeros((1, 3), X.dtype)])
    wp = jnp.concatenate([weights, jnp.ones(1, X.dtype)])

    def one(c):
        pred = problem.prediction(Xp.at[-1].set(c), wp, prior)
        return problem.criterion(pred), jnp.max(pred.sigmas, axis=0), jnp.all(pred.regular)

    return jax.lax.map(one, cands, batch_size=256)


@_compile.filter_jit
def _layout_value(problem: _Problem, X, weights):
    """Exact criterion (``inf`` when singular in a pose) and the worst sigmas over the poses."""
    pred = problem.prediction(X, weights)
    ok = jnp.all(pred.regular)
    return jnp.where(ok, problem.criterion(pred), jnp.inf), \
        jnp.where(ok, jnp.max(pred.sigmas, axis=0), jnp.inf)


@_compile.filter_jit
def _pose_jacobians(R, t, estimation: Estimation):
    return jax.vmap(lambda Ri, ti: _jacobians(Ri, ti, estimation))(R, t)


@_compile.filter_jit
def _candidate_violation(problem: _Problem, cands, creg):
    vd, vi, va = problem.violations(cands, creg)
    return jnp.max(jnp.maximum(jnp.maximum(vd, vi), va), axis=0)


# ------------------------------------------------------------------ public functions
def _problem(camera, regions, rvec, tvec, sigma_px, criterion, options, estimation):
    if not isinstance(camera, Camera):
        raise ValueError(f"argument 'camera': expected a jaxresect.Camera, got "
                         f"{type(camera).__name__}")
    regions = list(regions)
    if not regions or not all(isinstance(r, Region) for r in regions):
        raise ValueError("argument 'regions': expected a non-empty list of design.Region")
    est = Estimation() if estimation is None else estimation
    if not isinstance(est, Estimation):
        raise ValueError(f"argument 'estimation': expected a design.Estimation, got "
                         f"{type(est).__name__}")
    s = float(sigma_px)
    if not (np.isfinite(s) and s > 0):
        raise ValueError(f"argument 'sigma_px': expected a positive number, got {sigma_px!r}")
    R = as_rotations(rvec, "rvec")
    t = jnp.asarray(tvec, dtype=float).reshape(-1, 3)
    if t.shape[0] != R.shape[0]:
        raise ValueError(f"argument 'tvec': expected {R.shape[0]} translations, got "
                         f"{t.shape[0]}")
    est = est.resolve(R, t)
    lo, hi = [], []
    for r in regions:
        lu, lv = r.size
        ma = min(options.edge_margin / lu, 0.49)
        mb = min(options.edge_margin / lv, 0.49)
        lo.append([ma, mb])
        hi.append([1 - ma, 1 - mb])
    crit = Criterion() if criterion is None else criterion
    # the parameters' and the 6DOF's Jacobians depend on the poses only: computed once
    G, Js = _pose_jacobians(R, t, est)
    return _Problem(camera=camera, R=R, t=t, estimation=est, G=G, Js=Js,
                    sigma_px=jnp.asarray(s),
                    O=jnp.stack([r.origin for r in regions]),
                    U=jnp.stack([r.u for r in regions]), V=jnp.stack([r.v for r in regions]),
                    normal=jnp.stack([r.normal for r in regions]),
                    lo=jnp.asarray(lo), hi=jnp.asarray(hi), criterion=crit, options=options)


def _candidates(problem, regions):
    pts, reg, abs_ = [], [], []
    for i, r in enumerate(regions):
        ab = region_grid(r, problem.options.grid, problem.options.edge_margin)
        pts.append(np.asarray(r.point(ab)))
        reg.append(np.full(len(ab), i))
        abs_.append(ab)
    P, G, A = np.concatenate(pts), np.concatenate(reg), np.concatenate(abs_)
    viol = np.asarray(_candidate_violation(problem, jnp.asarray(P), jnp.asarray(G)))
    return P, G, A, viol <= 0


def _nearest_region(regions, x):
    best = (np.inf, 0, None)
    for i, r in enumerate(regions):
        ab = np.clip(r.project(x), 0.0, 1.0)
        d = np.linalg.norm(np.asarray(r.point(ab)) - x)
        if d < best[0]:
            best = (d, i, ab)
    return best[1], best[2]


def layout_criterion(camera: Camera, points, rvec, tvec, sigma_px=1.0,
                     criterion: Criterion | None = None, *,
                     estimation: Estimation | None = None, visible=None) -> float:
    """The exact criterion of a layout over the poses (``inf`` when its information matrix is
    singular in any pose); arguments as :func:`~jaxresect.design.predict`."""
    pred = predict(camera, points, rvec, tvec, sigma_px, estimation=estimation, visible=visible)
    crit = Criterion() if criterion is None else criterion
    v = float(crit(pred))
    return v if bool(np.all(np.asarray(pred.regular))) and np.isfinite(v) else math.inf


def optimise_layout(camera: Camera, regions, rvec, tvec, sigma_px=1.0, *,
                    targets: Targets | None = None, n_add: int = 0,
                    criterion: Criterion | None = None, options: LayoutOptions | None = None,
                    estimation: Estimation | None = None) -> Layout:
    """Place ``n_add`` new targets and move the movable ones to minimise ``criterion``.

    Args:
        camera: the camera.
        regions: list of :class:`~jaxresect.design.Region` where targets may go.
        rvec, tvec: the expected poses of the structure, ``(P, 3)`` each (OpenCV object ->
            camera; e.g. :func:`~jaxresect.design.pose_from_sixdof` of
            :func:`~jaxresect.design.motion_poses`); the first is the reference unless
            ``estimation.reference`` is given.
        sigma_px: pixel noise (px); the criterion scales with it, the layout does not.
        targets: :class:`Targets`: the current targets, their ids and which of them may move
            (optional: without, every target is added).
        n_add: new targets to place (greedily on the grid, then refined with the others).
        criterion: :class:`~jaxresect.design.Criterion` (default: worst sigma of heave, roll).
        options: :class:`LayoutOptions`.
        estimation: :class:`~jaxresect.design.Estimation`, as :func:`~jaxresect.design.predict`.

    Returns:
        A :class:`Layout`.
    """
    opts = LayoutOptions() if options is None else options
    problem = _problem(camera, regions, rvec, tvec, sigma_px, criterion, opts, estimation)
    regions = list(regions)
    given = Targets(np.zeros((0, 3))) if targets is None else targets
    if not isinstance(given, Targets):
        raise ValueError(f"argument 'targets': expected a design.Targets, got "
                         f"{type(given).__name__}")
    X0, ids, mov = given.points, given.ids, given.movable
    n = X0.shape[0]
    n_add = int(n_add)
    if n_add < 0:
        raise ValueError(f"argument 'n_add': expected a non-negative integer, got {n_add}")
    if n_add == 0 and not mov.any():
        raise ValueError("nothing to optimise: no target may move and none is to be added")
    if n + n_add < 3:
        raise ValueError(f"a layout needs at least 3 targets, got {n + n_add}")

    # before: the given layout, counting only the targets it would see
    before = math.nan
    if n >= 3:
        vis = np.asarray(visibility(camera, X0, problem.R, problem.t), float)
        before = float(_layout_value(problem, jnp.asarray(X0), jnp.asarray(vis))[0])

    fixed = X0[~mov]
    reg_move, ab_move = [], []
    for x in X0[mov]:
        i, ab = _nearest_region(regions, x)
        lo, hi = np.asarray(problem.lo[i]), np.asarray(problem.hi[i])
        ab = np.clip(ab, lo + 1e-3 * (hi - lo), hi - 1e-3 * (hi - lo))
        reg_move.append(i)
        ab_move.append(ab)
    start_moved = np.array([np.asarray(regions[i].point(ab)) for i, ab in
                            zip(reg_move, ab_move)]).reshape(-1, 3)

    # greedy placement of the added targets, then exchange rounds over every movable one
    cand, creg, cab, cfeas = _candidates(problem, regions)
    n_fixed, n_move = len(fixed), len(start_moved)
    slots = np.concatenate([fixed, start_moved, np.zeros((n_add, 3))])
    weights = np.concatenate([np.ones(n_fixed + n_move), np.zeros(n_add)])
    dmin = opts.min_spacing

    prior = _WEAK_PRIOR

    def scores(slot):
        """Criterion with target ``slot`` at each candidate instead (inf where not allowed)."""
        others = slots[(weights > 0) & (np.arange(len(slots)) != slot)]
        ok = cfeas.copy()
        if len(others) and dmin > 0:
            ok &= np.linalg.norm(cand[:, None] - others[None], axis=-1).min(1) >= dmin
        w = weights.copy()
        w[slot] = 0.0
        # the last row is the target's current place (one shape, one compilation)
        sc = np.asarray(_slot_scores(problem, jnp.asarray(slots), jnp.asarray(w),
                                     jnp.asarray(np.concatenate([cand, slots[slot][None]])),
                                     prior)[0])
        here = float(sc[-1]) if weights[slot] > 0 else np.inf
        return np.where(ok & np.isfinite(sc[:-1]), sc[:-1], np.inf), here

    for j in range(n_add):
        slot = n_fixed + n_move + j
        sc, _ = scores(slot)
        if not np.isfinite(sc).any():
            raise ValueError(f"cannot place target {j + 1} of {n_add}: no place on the regions "
                             f"is visible in every pose and {dmin:g} m from the others")
        best = int(np.argmin(sc))
        slots[slot], weights[slot] = cand[best], 1.0
        reg_move.append(int(creg[best]))
        ab_move.append(cab[best])
    movable_slots = range(n_fixed, n_fixed + n_move + n_add)
    for _ in range(opts.exchange_rounds):
        changed = False
        for slot in movable_slots:
            sc, current = scores(slot)
            best = int(np.argmin(sc))
            if sc[best] < current * (1 - 1e-6):
                slots[slot] = cand[best]
                reg_move[slot - n_fixed] = int(creg[best])
                ab_move[slot - n_fixed] = cab[best]
                changed = True
        if not changed:
            break
    reg = jnp.asarray(np.asarray(reg_move, int))
    ab0 = np.asarray(ab_move, float).reshape(-1, 2)
    lo, hi = np.asarray(problem.lo)[np.asarray(reg)], np.asarray(problem.hi)[np.asarray(reg)]
    frac = np.clip((ab0 - lo) / (hi - lo), 1e-3, 1 - 1e-3)
    z0 = jnp.asarray(np.log(frac / (1 - frac)))
    Xf = jnp.asarray(fixed)
    start, _ = _place_and_check(problem, z0, reg, Xf)
    ones = jnp.ones((problem.R.shape[0], start.shape[0]))
    e_init = _layout_value(problem, start, ones)[0]
    if opts.steps > 0:
        z, hist = _descend(problem, z0, reg, Xf)
    else:
        z, hist = z0, jnp.zeros(0)
    X_after, worst = _place_and_check(problem, z, reg, Xf)
    e_after = _layout_value(problem, X_after, ones)[0]
    ids_arr = np.asarray(ids, dtype=object)
    ids_all = tuple(ids_arr[~mov]) + tuple(ids_arr[mov]) + tuple(
        f"N{j + 1}" for j in range(n_add))
    region = np.concatenate([np.full(n_fixed, -1), np.asarray(reg)])
    worst = float(worst)
    return Layout(points=X_after, ids=tuple(str(i) for i in ids_all),
                  region=jnp.asarray(region), start=start, before=before,
                  initial=float(e_init), after=float(e_after), history=hist,
                  violation=worst, feasible=worst <= opts.tolerance)


def placement_map(camera: Camera, regions, rvec, tvec, sigma_px=1.0, *,
                  targets: Targets | None = None, criterion: Criterion | None = None,
                  options: LayoutOptions | None = None,
                  estimation: Estimation | None = None) -> PlacementMap:
    """Predicted 6DOF sigmas of the layout ``targets`` (all of them; ``movable`` plays no part)
    plus one target at each cell of a grid over the regions (``options.grid`` cells along a
    region's longer edge), worst over the poses: the map of where one more target helps most.
    Arguments as :func:`optimise_layout` (``criterion`` only lets the map share its
    compilation with :func:`optimise_layout` called with the same one)."""
    opts = LayoutOptions() if options is None else options
    problem = _problem(camera, regions, rvec, tvec, sigma_px, criterion, opts, estimation)
    regions = list(regions)
    if targets is not None and not isinstance(targets, Targets):
        raise ValueError(f"argument 'targets': expected a design.Targets, got "
                         f"{type(targets).__name__}")
    cand, creg, cab, cfeas = _candidates(problem, regions)
    X = jnp.zeros((0, 3)) if targets is None else jnp.asarray(targets.points, dtype=float)
    # one padding row, as optimise_layout's exchange passes (a shared compilation)
    _, sig, regular = _slot_scores(problem, X, jnp.ones(X.shape[0]),
                                   jnp.asarray(np.concatenate([cand, cand[:1]])),
                                   jnp.zeros((9, 9)))
    sig = jnp.where(regular[:-1, None], sig[:-1], jnp.inf)
    if X.shape[0] >= 3:
        base = _layout_value(problem, X, jnp.ones((problem.R.shape[0], X.shape[0])))[1]
    else:
        base = jnp.full(6, jnp.inf)
    return PlacementMap(points=jnp.asarray(cand), region=jnp.asarray(creg), ab=jnp.asarray(cab),
                        sigmas=sig, feasible=jnp.asarray(cfeas), base=base)
