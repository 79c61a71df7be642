"""The per-frame least-squares adjustment of the collinearity equations (one frame, for vmap).

The unknowns are the seeds' corrections to the approximate values, scaled so that one unit
moves the image by about ``UNIT`` pixels:

* rotation: ``M = C(c) @ M0`` with ``C`` the Cayley retraction of the small rotation
  ``delta = UNIT * y[0:3] / f`` (radians, about the photogrammetric image axes) — or, when an
  angle is held fixed, the seeds' own ``omega, phi, kappa`` corrections (same scale);
* projection centre: ``X0 = X0_start + UNIT * y[3:6] * depth / f`` (metres);
* interior orientation (self-calibrating mode): ``f, x0, y0`` corrections of ``UNIT * y`` px.

Residuals ``v = observed - model`` are photogrammetric image coordinates in pixels.  The B
matrix comes from forward-mode autodiff, by the chain rule through the camera frame
(:func:`jacobian_t`).  The solver is the Levenberg-Marquardt loop of
:mod:`jaxresect._numerics.levenberg_marquardt` on the normal equations (its initial damping 1e-6 of
the
normal matrix's largest diagonal element: the first steps are nearly Gauss-Newton steps); a
frame has converged when the Gauss-Newton step still open would move the residuals by less
than ``tol`` pixels (``|J s|``).  Every frame keeps its own result code.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._numerics import levenberg_marquardt as _lm
from .._numerics import linalg as _la
from .._numerics import robust as _robust
from .._numerics.implicit import at_minimum
from ..collinearity import camera_frame, collinearity_points, image_of
from ..rotations import FLIP_YZ, matrix_to_opk, opk_to_matrix, so3_exp
from ..status import Status

EXTERIOR = ("X0", "Y0", "Z0", "omega", "phi", "kappa")
INTERIOR = ("f", "x0", "y0")
ANGLES = ("omega", "phi", "kappa")


class Setup(eqx.Module):
    """Static configuration of the adjustment (one compiled solver per distinct setup)."""

    free: tuple[int, ...] = eqx.field(static=True)
    """Indices into ``(X0, Y0, Z0, omega, phi, kappa, f, x0, y0)`` of the estimated parameters."""
    opk: bool = eqx.field(static=True, default=False)
    """Parametrise the rotation by omega-phi-kappa corrections (needed to hold an angle fixed)."""
    distorted: bool = eqx.field(static=True, default=True)
    """Apply the camera's distortion model (``False`` for an ideal camera: cheaper)."""
    robust: _robust.AbstractRobustLoss | None = eqx.field(static=True, default=None)
    """``None`` (least squares) or a robust loss (:mod:`jaxresect._numerics.robust`)."""
    tol: float = eqx.field(static=True, default=1e-3)
    """Converged when the Gauss-Newton step still open would move the residuals by less than
    this (``|J s|``, pixels)."""
    max_steps: int = eqx.field(static=True, default=50)
    """Evaluations of the residuals and their Jacobian allowed (the start's included)."""


class Frame(eqx.Module):
    """One frame's data and approximate values (leading frame axis when batched)."""

    points: Float[Array, "n 3"]
    observed: Float[Array, "n 2"]
    weights: Float[Array, " n"]
    M0: Float[Array, "3 3"]
    X00: Float[Array, 3]
    depth: Float[Array, ""]
    interior0: Float[Array, 3] | None = None
    """Approximate interior corrections ``(df, dx0, dy0)`` (px) the unknowns start from."""


class Constants(eqx.Module):
    """Camera constants shared by all frames."""

    f0: Float[Array, ""]
    aspect: Float[Array, ""]
    dist: Float[Array, 12]


def _cayley(c):
    c0, c1, c2 = c[0], c[1], c[2]
    cc = c0 * c0 + c1 * c1 + c2 * c2
    s = 1.0 / (1.0 + cc)
    a = 1.0 - cc
    return s * jnp.stack([
        jnp.stack([a + 2 * c0 * c0, 2 * (c0 * c1 - c2), 2 * (c0 * c2 + c1)]),
        jnp.stack([2 * (c1 * c0 + c2), a + 2 * c1 * c1, 2 * (c1 * c2 - c0)]),
        jnp.stack([2 * (c2 * c0 - c1), 2 * (c2 * c1 + c0), a + 2 * c2 * c2]),
    ])


UNIT = 32.0
"""Pixels per unit of the unknowns."""


def corrections(setup: Setup, y, frame: Frame, k: Constants):
    """Physical corrections ``(dX0 (m), drot (rad), df, dx0, dy0 (px))`` from the unknowns."""
    full = jnp.zeros(9, y.dtype).at[jnp.asarray(setup.free)].set(y * UNIT)
    dX0 = full[3:6] * (frame.depth / k.f0)
    drot = full[0:3] / k.f0
    return dX0, drot, full[6:9]


def orientation(setup: Setup, y, frame: Frame, k: Constants):
    """Rotation ``M``, projection centre ``X0`` and interior ``(f, x0, y0)`` for unknowns ``y``."""
    dX0, drot, dint = corrections(setup, y, frame, k)
    if setup.opk:
        M = opk_to_matrix(matrix_to_opk(frame.M0) + drot)
    else:
        M = _cayley(0.5 * drot) @ frame.M0
    i0 = jnp.zeros(3) if frame.interior0 is None else frame.interior0
    return M, frame.X00 + dX0, (k.f0 + i0[0] + dint[0], i0[1] + dint[1], i0[2] + dint[2])


def _robust_rescale(loss, r, w):
    """Scale each point's 2D residual so that its square is the robust loss rho(|r|^2)."""
    s = jnp.sum(r * r, -1)
    pos = s > 0
    s_safe = jnp.where(pos, s, 1.0)
    rho, _ = _robust.rho(loss, s)
    factor = jnp.where(pos, jnp.sqrt(rho / s_safe), 1.0)
    return r * factor[:, None]


def residuals(setup: Setup, y, frame: Frame, k: Constants, robust: bool = True):
    """Weighted residuals ``observed - model`` (pixels), ``(2n,)``; robust-rescaled if asked."""
    M, X0, (f, x0, y0) = orientation(setup, y, frame, k)
    model = collinearity_points(M, X0, f, x0, y0, frame.points, k.aspect,
                                k.dist if setup.distorted else None)
    r = (frame.observed - model) * frame.weights[:, None]
    if robust and setup.robust is not None:
        r = _robust_rescale(setup.robust, r, frame.weights)
    return r.T.reshape(-1)


def jacobian_t(setup: Setup, y, frame: Frame, k: Constants):
    """Non-robust residuals ``r (2n,)`` and the transposed Jacobian ``J^T (k, 2n)`` at ``y``, by
    the chain rule through the camera frame.

    Forward-mode autodiff runs twice on small pieces instead of once through the whole model:
    through :func:`orientation` (per frame: ``dM/dy``, ``dX0/dy``, ``d(f, x0, y0)/dy``) and,
    one tangent per unknown, through the image formation of each point
    (:func:`~jaxresect.collinearity.image_of`); between them the camera-frame coordinates'
    derivative ``d(M (X - X0)) = dM (X - X0) - M dX0`` is formed directly.  Equal to
    :func:`jax.jacfwd` of :func:`residuals` (tests/test_adjustment.py) at two thirds of its
    cost; the unknowns as the leading axis keep the normal equations' sums over the points
    contiguous.
    """
    ny = y.shape[0]

    def orient(yy):
        M, X0, (f, x0, y0) = orientation(setup, yy, frame, k)
        return M, X0, jnp.stack([f, x0, y0])

    (M, X0, interior), lin = jax.linearize(orient, y)
    dM, dX0, dI = jax.vmap(lin)(jnp.eye(ny, dtype=y.dtype))  # (k, 3, 3), (k, 3), (k, 3)
    d = frame.points - X0
    UVW = camera_frame(M, X0, frame.points)
    MdX0 = dX0 @ M.T  # (k, 3)
    dUVW = jnp.stack([dM[:, i, 0, None] * d[:, 0] + dM[:, i, 1, None] * d[:, 1]
                      + dM[:, i, 2, None] * d[:, 2] - MdX0[:, i, None]
                      for i in range(3)], 1)  # (k, 3, n)
    dist = k.dist if setup.distorted else None
    model, lin_img = jax.linearize(
        lambda uvw, ii: image_of(uvw, ii[0], ii[1], ii[2], k.aspect, dist), UVW, interior)
    dmodel = jax.vmap(lin_img)(dUVW, dI)  # (k, 2, n)
    w = frame.weights
    r = (frame.observed.T - model) * w
    return r.reshape(-1), (-dmodel * w).reshape(ny, -1)


class Solved(eqx.Module):
    """The outcome of one frame's adjustment."""

    y: Array
    """The unknowns at the solution (scaled, see the module docstring)."""
    status: Array
    """``Status.OK``, ``NO_CONVERGENCE`` (step budget spent) or ``DEGENERATE_GEOMETRY``."""
    steps: Array
    """Levenberg-Marquardt steps taken."""
    cost: Array
    """Sum of squared (non-robust) residuals, pixels squared; inf when not finite."""
    objective: Array
    """The minimised objective: ``cost``, or the sum of the robust losses."""


def system(setup: Setup, y, frame: Frame, k: Constants) -> _lm.Normal:
    """The minimised objective at ``y`` and its normal equations: the residuals and the B
    matrix of :func:`jacobian_t`, robust-rescaled (their exact derivative) when robust."""
    r, JT = jacobian_t(setup, y, frame, k)
    if setup.robust is not None:
        n = frame.weights.shape[0]
        rescale = lambda rr: _robust_rescale(  # noqa: E731
            setup.robust, rr.reshape(2, n).T, frame.weights).T.reshape(-1)
        r, lin = jax.linearize(rescale, r)
        JT = jax.vmap(lin)(JT)
    return _lm.Normal.of(r, JT)


def solve(setup: Setup, frame: Frame, k: Constants, y0=None, max_steps=None) -> Solved:
    """Levenberg-Marquardt on one frame (:mod:`jaxresect._numerics.levenberg_marquardt`), from
    ``y0``
    (default: the approximate values), for at most ``max_steps`` evaluations (default
    ``setup.max_steps``; may be traced)."""
    n_unknown = len(setup.free)
    y0 = jnp.zeros(n_unknown, frame.points.dtype) if y0 is None else y0
    sol = _lm.levenberg_marquardt(lambda yy: system(setup, yy, frame, k), y0, tol=setup.tol,
                                  max_steps=setup.max_steps if max_steps is None else max_steps)
    y = sol.y
    r = residuals(setup, y, frame, k, robust=False)
    finite = sol.finite & jnp.all(jnp.isfinite(y)) & jnp.all(jnp.isfinite(r))
    status = jnp.where(~finite, Status.DEGENERATE_GEOMETRY,
                       jnp.where(sol.converged, Status.OK, Status.NO_CONVERGENCE))
    y = jnp.where(finite, y, 0.0)
    if setup.robust is None:
        objective = jnp.sum(r * r)
    else:
        rr = residuals(setup, y, frame, k, robust=True)
        objective = jnp.sum(rr * rr)
    return Solved(y=y, status=status.astype(jnp.int32), steps=sol.steps,
                  cost=jnp.where(finite, jnp.sum(r * r), jnp.inf),
                  objective=jnp.where(finite & jnp.isfinite(objective), objective, jnp.inf))


def frame_at(R0, t0, points, observed, weights, interior0=None) -> Frame:
    """The adjustment's frame linearised about the OpenCV pose ``(R0, t0)`` (the approximate
    values; no derivative flows through them: the solution's derivative comes from
    :func:`at_optimum`)."""
    R0 = jax.lax.stop_gradient(R0)
    t0 = jax.lax.stop_gradient(t0)
    ok = jnp.all(jnp.isfinite(R0)) & jnp.all(jnp.isfinite(t0))
    R0 = jnp.where(ok, R0, jnp.eye(3, dtype=R0.dtype))
    t0 = jnp.where(ok, t0, jnp.array([0.0, 0.0, 1.0], t0.dtype))
    wsum = jnp.maximum(jnp.sum(weights), 1.0)
    depth = jax.lax.stop_gradient(
        jnp.sum(weights * (points @ R0[2] + t0[2])) / wsum)
    depth = jnp.where(jnp.isfinite(depth) & (depth > 0), depth, 1.0)
    if interior0 is None:
        interior0 = jnp.zeros(3, points.dtype)
    interior0 = jax.lax.stop_gradient(jnp.where(jnp.isfinite(interior0), interior0, 0.0))
    return Frame(points=points, observed=observed, weights=weights, M0=FLIP_YZ @ R0,
                 X00=-R0.T @ t0, depth=depth, interior0=interior0)


class Refined(eqx.Module):
    """One round of :func:`refine`: the pose reached and how."""

    R: Array
    t: Array
    interior: Array
    """Interior corrections ``(df, dx0, dy0)`` (px; zero unless the interior is free)."""
    status: Array
    steps: Array
    objective: Array


def refine(setup: Setup, k: Constants, points, observed, weights, R0, t0,
           interior0=None, max_steps=None) -> Refined:
    """Levenberg-Marquardt for at most ``max_steps`` evaluations (default ``setup.max_steps``)
    from the OpenCV pose ``(R0, t0)``; returns the OpenCV pose reached.  Called again from
    that pose, it continues (the whole-video solve runs every frame in short rounds, so a
    batch never waits for its slowest frame)."""
    frame = frame_at(R0, t0, points, observed, weights, interior0)
    sol = solve(setup, frame, k, max_steps=max_steps)
    R, t = pose_opencv(setup, sol.y, frame, k)
    _, _, (f, x0, y0) = orientation(setup, sol.y, frame, k)
    status = jnp.where((sol.status == Status.OK) & ~depth_ok(setup, sol.y, frame, k),
                       Status.BEHIND_CAMERA, sol.status).astype(jnp.int32)
    return Refined(R=R, t=t, interior=jnp.stack([f - k.f0, x0, y0]), status=status,
                   steps=sol.steps.astype(jnp.int32),
                   objective=sol.objective)


def _gradient(setup, y, frame, k):
    """``J^T r``: the gradient of half the sum of squared (non-robust) residuals."""
    return jax.grad(lambda yy: 0.5 * jnp.sum(residuals(setup, yy, frame, k, robust=False) ** 2)
                    )(y)


def _hessian_solve(setup: Setup, y, theta, b):
    """``H^-1 b`` with ``H`` the exact Hessian of half the sum of squares at ``y`` (zero where
    the frame is not valid or ``H`` is not positive definite: never NaN)."""
    frame, k, valid = theta
    H = jax.jacfwd(lambda yy: _gradient(setup, yy, frame, k))(y)
    # in loops: only derivative programs run this, and their compile time is what counts
    # (jaxresect._numerics.linalg)
    L, ok = _la.cholesky(H, loop=True)
    use = ok & (valid > 0) & jnp.all(jnp.isfinite(L))
    L = jnp.where(use, L, jnp.eye(L.shape[0], dtype=L.dtype))
    return _la.cho_solve(L, jnp.where(use, b, 0.0), loop=True)


def _stationarity(setup: Setup, y, theta):
    frame, k, _ = theta
    return _gradient(setup, y, frame, k)


def at_optimum(setup: Setup, frame: Frame, k: Constants, valid):
    """The unknowns at a frame's solution, ``y = 0`` about the solved pose (``frame`` is built
    by :func:`frame_at` at the solution), carrying the derivative of the minimum.

    The value is always zero; its derivative with respect to the observations, the targets and
    the camera constants is the implicit function theorem at the optimum,
    ``dy = -H^-1 d(J^T r)`` with ``H`` the exact Hessian of half the sum of squares
    (:func:`jaxresect._numerics.implicit.at_minimum`: every order, so ``jax.hessian`` of a
    result is exact too).  Frames that are not ``valid`` (or whose Hessian is not positive
    definite) contribute an exact zero, never NaN.
    """
    # zero, batched like the frame (a vmapped custom_jvp needs its primal and tangent outputs
    # batched alike)
    y0 = jnp.zeros(len(setup.free), frame.points.dtype) * frame.depth
    valid = jnp.asarray(valid, frame.points.dtype)
    return at_minimum(functools.partial(_stationarity, setup),
                      functools.partial(_hessian_solve, setup), y0, (frame, k, valid))


def safe_sqrt(x):
    """``sqrt(max(x, 0))`` whose derivative is finite at 0 (zero there)."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def precision(JT, r, weights, sigma_px=None):
    """The adjustment report of one frame from its linearisation at the solution (``JT``: the
    transposed Jacobian, :func:`jacobian_t`).

    Returns ``(cov_y, sigma0, redundancy, ok, gn_step)``: the covariance of the unknowns
    (units of ``UNIT`` px, squared), the a-posteriori standard deviation of unit weight
    ``sigma0`` (pixels), the redundancy ``2 n_visible - n_unknowns``, whether the normal matrix
    was regular, and how far the Gauss-Newton step still open at ``y`` would move the
    residuals, ``|J s|`` (pixels; the stationarity test).  With ``sigma_px`` (a-priori pixel
    noise) the covariance is scaled by ``sigma_px^2`` instead of ``sigma0^2``.
    """
    normal = _lm.Normal.of(r, JT)
    N = normal.N
    redundancy = 2 * jnp.sum(weights) - JT.shape[0]
    sigma0 = safe_sqrt(normal.objective / jnp.maximum(redundancy, 1))
    # a singular system (too few points, a frame that failed) is replaced by the identity before
    # the inversion, so that no derivative through it is ever NaN; ``ok`` reports it
    eye = jnp.eye(N.shape[0], dtype=N.dtype)
    fin = jnp.all(jnp.isfinite(N))
    L, regular = _la.cholesky(jnp.where(fin, N, eye))
    ok = regular & fin
    # one factorisation serves the test and the inverse (the identity's where it failed)
    Ninv = _la.cho_solve(jnp.where(ok, L, eye), eye)
    s2 = sigma0 ** 2 if sigma_px is None else jnp.asarray(sigma_px) ** 2
    # the Gauss-Newton step still open at y moves the residuals by |J s| = sqrt(g^T N^-1 g)
    # pixels (0 at an exact minimum)
    gn_step = safe_sqrt(jnp.dot(normal.g, Ninv @ normal.g))
    return Ninv * s2, sigma0, redundancy, ok & (redundancy > 0), gn_step


def pose_opencv(setup: Setup, y, frame: Frame, k: Constants):
    """OpenCV pose ``(R_cv, t_cv)`` of the unknowns: ``R_cv = diag(1,-1,-1) M``, ``t = -R X0``."""
    M, X0, _ = orientation(setup, y, frame, k)
    R = FLIP_YZ @ M
    return R, -R @ X0


def pose_tangent_jacobian(setup: Setup, y, frame: Frame, k: Constants):
    """``d(eps_r, eps_t) / dy`` at ``y``: the OpenCV pose perturbation ``R = exp(eps_r) R^``,
    ``t = t^ + eps_t`` (camera axes; radians, metres) as a linear function of the unknowns.

    At ``y`` itself the derivative of ``log(R(y') R^T)`` equals that of the axial vector of its
    skew-symmetric part, which is what is differentiated (cheaper than the full logarithm).
    """
    R_hat, t_hat = pose_opencv(setup, y, frame, k)

    def eps(yy):
        R, t = pose_opencv(setup, yy, frame, k)
        A = R @ R_hat.T
        return jnp.stack([0.5 * (A[2, 1] - A[1, 2]), 0.5 * (A[0, 2] - A[2, 0]),
                          0.5 * (A[1, 0] - A[0, 1]), *(t - t_hat)])

    return jax.jacfwd(eps)(y)


def parameters_jacobian(setup: Setup, y, frame: Frame, k: Constants):
    """The nine photogrammetric parameters at ``y`` and their Jacobian ``d p9 / dy`` (9 x k)."""
    def p9(yy):
        M, X0, (f, x0, y0) = orientation(setup, yy, frame, k)
        return jnp.concatenate([X0, matrix_to_opk(M), jnp.stack([f, x0, y0])])

    return p9(y), jax.jacfwd(p9)(y)


def depth_ok(setup: Setup, y, frame: Frame, k: Constants):
    """Whether the visible points lie in front of the camera (``W < 0`` in the seeds' axes)."""
    M, X0, _ = orientation(setup, y, frame, k)
    W = (frame.points - X0) @ M[2]
    return jnp.all(jnp.where(frame.weights > 0, W < 0, True))


def planar_flip(R0, t0, points, w):
    """The second local minimum of a planar target (the IPPE-style two-fold ambiguity).

    The plane normal ``n`` is mirrored about the line of sight ``v`` to the plane's centre
    (``n' = 2 (n.v) v - n``), the rotation turned by the smallest rotation taking ``n`` to
    ``n'`` about that centre, which stays where it is in the camera frame.
    """
    wsum = jnp.maximum(jnp.sum(w), 1.0)
    c = jnp.sum(points * w[:, None], 0) / wsum
    A = (points - c) * w[:, None]
    _, V = _la.eigh3(_la.gram(A))
    normal = R0 @ V[:, 0]
    centre = R0 @ c + t0
    v = centre / jnp.linalg.norm(centre)
    n2 = 2.0 * jnp.dot(normal, v) * v - normal
    axis = jnp.cross(normal, n2)
    s = jnp.linalg.norm(axis)
    cosang = jnp.clip(jnp.dot(normal, n2), -1.0, 1.0)
    angle = jnp.arctan2(s, cosang)
    axis = axis / jnp.where(s > 1e-15, s, 1.0)

    Q = so3_exp(axis * angle)
    R1 = Q @ R0
    return R1, centre - R1 @ c
