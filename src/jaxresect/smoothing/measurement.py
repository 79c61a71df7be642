"""The smoother's measurement model: the reprojection residuals of every visible target of every
frame at the pose coordinates ``z`` (the chart's, :mod:`jaxresect.smoothing.chart`), their
Gauss-Newton
information per frame, and that linearisation whitened for the Kalman recursions
(:class:`Linearisation`)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.sharding import Mesh
from jaxtyping import Array, Bool, Float

from .._numerics import linalg as _la
from .._numerics import robust as _robust
from .._runtime import compile as _compile
from .._runtime import exported as _exported
from ..camera import Camera
from ..rig import Rig
from .chart import Chart, mean_chart
from .mesh import bucket, per_frame, replicated


class _Data(eqx.Module):
    """Per-frame observations (padded to the compiled frame count); with a :class:`Rig`,
    each frame's ``n`` targets of every camera in turn (``N n`` observations)."""

    points: Float[Array, "F n 3"] | Float[Array, "n 3"]
    observed: Float[Array, "F n 2"]
    weights: Float[Array, "F n"]
    used: Bool[Array, " F"]
    camera: Camera | Rig
    sigma: Float[Array, ""]
    distorted: bool | tuple[bool, ...] = eqx.field(static=True)
    robust: _robust.AbstractRobustLoss | None = eqx.field(static=True)
    shared_points: bool = eqx.field(static=True)


class Linearisation(eqx.Module):
    """The measurements linearised at the per-frame poses, whitened (see
    :mod:`jaxresect.smoothing.kalman`): what :meth:`Smoothed.log_evidence` needs.

    Attributes:
        L: ``(F, 6, 6)`` ``H_k = L_k L_k^T``, the information about the pose coordinates.
        nu: ``(F, 6)`` whitened measurements.
        used: ``(F,)`` measured frames.
        constant: the part of the log evidence that does not depend on the prior.
        dt: frame interval (s); the nominal one (the median) when ``steps`` are given.
        steps: ``(F,)`` the interval from each frame to the next (s, padded frames at
            ``dt``), when the frames are not evenly spaced (``smooth(times=)``); else None.
    """

    L: Float[Array, "F 6 6"]
    nu: Float[Array, "F 6"]
    used: Bool[Array, " F"]
    constant: Float[Array, ""]
    dt: float = eqx.field(static=True)
    steps: Float[Array, " F"] | None = None

    @property
    def interval(self):
        """What the prior is discretised at: ``steps`` when given, else ``dt``."""
        return self.dt if self.steps is None else self.steps


def _project(camera: Camera | Rig, distorted, chart: Chart, z, points):
    """``(n, 2)`` pixels of the targets at the pose coordinates ``z``; with a :class:`Rig`
    ``(N n, 2)``, every camera's in rig order (``distorted`` one flag per camera)."""
    R, t = chart.to_pose(z)
    Xc = points @ R.T + t
    if isinstance(camera, Rig):
        Ri = camera.R
        return jnp.concatenate([c.project_camera(Xc @ Ri[i].T + camera.T[i], d)
                                for i, (c, d) in enumerate(zip(camera.cameras, distorted))])
    return camera.project_camera(Xc, distorted)


def _frame_cost(data: _Data, chart: Chart, z, pts, obs, w):
    """``sum_i w_i rho(|v_i|^2) / (2 sigma^2)`` of one frame."""
    v = obs - _project(data.camera, data.distorted, chart, z, pts)
    s = jnp.sum(v * v, -1)
    rho, _ = _robust.rho(data.robust, s)
    return 0.5 * jnp.sum(w * rho) / data.sigma ** 2


def _frame_linear(data: _Data, chart: Chart, z, pts, obs, w):
    """Residuals and Jacobian of one frame at ``z``: ``H = sum w rho' J^T J / sigma^2``,
    ``g = sum w rho' J^T v / sigma^2`` (``-g`` is the cost's gradient), ``|v|^2_w / sigma^2``
    and the weighted number of coordinates."""
    def f(zz):
        m = _project(data.camera, data.distorted, chart, zz, pts)
        return m, m

    J, model = jax.jacfwd(f, has_aux=True)(z)                            # (n, 2, 6)
    v = obs - model
    s = jnp.sum(v * v, -1)
    _, drho = _robust.rho(data.robust, s)
    wi = w * drho / data.sigma ** 2
    # no sqrt(w): its derivative at a weight of 0 (a target not seen) is infinite
    H = jnp.einsum("nki,n,nkj->ij", J, wi, J)
    g = jnp.einsum("nki,n,nk->i", J, wi, v)
    return H, g, jnp.sum(wi * s), 2.0 * jnp.sum(w)


def _frame_gradient(data: _Data, chart: Chart, z, pts, obs, w):
    """``g = -d cost / d z`` of one frame (reverse mode: one pass)."""
    return -jax.grad(_frame_cost, argnums=2)(data, chart, z, pts, obs, w)


def _measurements(data: _Data, chart: Chart, z, mesh: Mesh | None = None,
                  replicate: bool = True):
    """``H, g, |v|^2 / sigma^2, m`` of every frame at ``z (F, 6)``."""
    return per_frame(lambda zz, p, o, w: _frame_linear(data, chart, zz, p, o, w), data,
                             mesh, z, data.weights, replicate)


def _whiten(H, eta, used):
    """``L`` (``H = L L^T``, unrolled Cholesky) and ``nu = L^-1 eta`` per frame; unused frames
    get zeros."""
    def one(Hk, ek, uk):
        n = Hk.shape[0]
        eye = jnp.eye(n, dtype=Hk.dtype)
        # an unused (padded, invalid) frame factors the identity: no zero pivots, whose
        # derivatives would put inf * 0 = NaN into the backward pass
        Hk = jnp.where(uk, Hk, eye)
        Lk, ok = _la.cholesky(Hk + 1e-12 * jnp.trace(Hk) / n * eye)
        return Lk, _la.solve_lower(Lk, jnp.where(uk, ek, 0.0)), ok

    L, nu, ok = jax.vmap(one)(H, eta, used)
    u = used & ok
    return L * u[:, None, None], nu * u[:, None], u


@_exported.kept_filtered("smoothing.measurement._linearise_initial")
@_compile.filter_jit
def _linearise_initial(data: _Data, chart: Chart, z, mesh: Mesh | None = None):
    """The whitened measurements at ``z`` and what learning needs: ``L, nu, used``, the
    log-evidence constant (total and per frame), ``Rbar`` (mean measurement covariance of the
    used frames), ``y`` (per-frame pose pseudo-measurements) and the number of used frames.
    Every step is per frame (sharded over ``mesh``) until the sums at the end."""
    H, g, r2, m = _measurements(data, chart, z, mesh, replicate=False)
    eta = jnp.einsum("fij,fj->fi", H, z) + g
    L, nu, used = _whiten(H, eta, data.used)
    # |rho|^2 / sigma^2 with rho = v + J z: the residual of the linear model at zero
    rho2 = r2 + 2.0 * jnp.einsum("fi,fi->f", g, z) + jnp.einsum("fi,fij,fj->f", z, H, z)
    nu2 = jnp.sum(nu * nu, -1)
    const_f = jnp.where(used, 3.0 * jnp.log(2 * jnp.pi) - 0.5 * m * jnp.log(
        2 * jnp.pi * data.sigma ** 2) - 0.5 * (rho2 - nu2), 0.0)
    u = used.astype(H.dtype)
    Hinv = jax.vmap(lambda h: _la.spd_inverse(h)[0])(H + (1.0 - u)[:, None, None] * jnp.eye(6))
    Hinv = Hinv * u[:, None, None]
    y = z + jnp.einsum("fij,fj->fi", Hinv, g)
    L, nu, used, const_f, Hinv, y = replicated((L, nu, used, const_f, Hinv, y), mesh)
    n_used = jnp.sum(used.astype(H.dtype))
    Rbar = jnp.sum(Hinv, 0) / jnp.maximum(n_used, 1.0)
    return L, nu, used, jnp.sum(const_f), const_f, Rbar, y, n_used


@_compile.jit
def _chart_of(R, t, valid, pivot):
    return mean_chart(R, t, valid, pivot)


# ----------------------------------------------------------------- a record and its windows
def record_data(camera: Camera | Rig, points, pixels, weights, used, sigma, *, distorted,
                robust) -> _Data:
    """The whole record's measurement data, unpadded: ``pixels (F, n, 2)`` zeroed where
    ``weights (F, n)`` (the measurements used) are 0; ``used (F,)``: the frames with a
    per-frame pose."""
    w = jnp.asarray(weights)
    w = w > 0 if w.dtype != bool else w
    return _Data(points=jnp.asarray(points, float),
                 observed=jnp.where(w[..., None], jnp.asarray(pixels, float), 0.0),
                 weights=w.astype(float), used=jnp.asarray(used, bool), camera=camera,
                 sigma=jnp.asarray(sigma, float), distorted=distorted, robust=robust,
                 shared_points=jnp.ndim(points) == 2)


@_compile.jit
def _start_coordinates(chart: Chart, R, t, used):
    # frames without a pose stand at the chart's centre, where every derivative is finite (a
    # pose ~180 degrees from a camera's would make the rotation's logarithm singular: NaN
    # times a zero cotangent is still NaN)
    Rc, tc = jax.lax.stop_gradient((chart.R_c, chart.t_c))
    Rw = jnp.where(used[:, None, None], R, Rc)
    tw = jnp.where(used[:, None], t, tc)
    return jnp.where(used[:, None], jax.vmap(chart.from_pose)(Rw, tw), 0.0)


def start_coordinates(chart: Chart, R, t, used):
    """``(F, 6)``: each frame's per-frame pose in the chart's coordinates, where the windows'
    linearisations start; 0 (the chart's centre) where ``used`` is False (computed at the
    bucketed frame count: one compiled shape per bucket)."""
    F = R.shape[0]
    pad = bucket(F) - F
    z = _start_coordinates(chart, _padded(jnp.asarray(R, float), pad),
                           _padded(jnp.asarray(t, float), pad),
                           _padded(jnp.asarray(used, bool), pad))
    return z[:F]


def _padded(a, pad: int):
    """``a`` with ``pad`` zero frames after its last."""
    if pad == 0:
        return a
    return jnp.concatenate([a, jnp.zeros((pad,) + a.shape[1:], a.dtype)], 0)


def window_of(data: _Data, z0, a: int, n_in: int, size: int, put=None) -> tuple[_Data, Array]:
    """Frames ``a .. a + n_in - 1`` of a record (``data``, :func:`record_data`; ``z0``,
    :func:`start_coordinates`) as a window of ``size`` frames: its data and start coordinates,
    the slots past ``n_in`` carrying no weight, not used, at 0, placed by ``put``
    (:func:`jaxresect.smoothing.mesh.placement`: sharded over the devices eagerly)."""
    put = (lambda x: x) if put is None else put
    pad = size - n_in

    def take(arr):
        return _padded(arr[a:a + n_in], pad)
    inside = jnp.arange(size) < n_in
    used = take(data.used) & inside
    fields = (take(data.observed), take(data.weights) * inside[:, None], used)
    d = eqx.tree_at(lambda q: (q.observed, q.weights, q.used), data,
                    tuple(put(f) for f in fields))
    if not data.shared_points:
        d = eqx.tree_at(lambda q: q.points, d, put(take(data.points)))
    return d, put(jnp.where(used[:, None], take(z0), 0.0))
