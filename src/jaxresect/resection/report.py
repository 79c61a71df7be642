"""The report of one frame at its minimum (for ``vmap``): the pose, the nine parameters and their
covariance, sigma0, the residuals and the frame's status tests.

This is the whole-video solve's pure JAX part: given each frame's minimum (the search's
decisions, :class:`~jaxresect.resection.data.Minimum`), the unknowns there carry the
derivative of the minimum (:func:`~jaxresect.resection.adjustment.at_optimum`, the implicit
function theorem), so every reported value is differentiable with respect to the targets, the
pixels and the camera, to any order, eagerly and under ``jit``/``vmap``.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .._numerics.median import median
from ..camera import Camera
from ..status import Status
from . import adjustment as adj
from .data import FrameData, Minimum, Shared, points_of
from .frames import batched
from .result import Resection

__all__ = ["Tests", "Report", "report_batch", "flagged", "fit_fails"]


class Tests(eqx.Module):
    """The per-frame tests of a fit (static), from :class:`~jaxresect.AdjustmentOptions`."""

    outlier_threshold: float = eqx.field(static=True)
    outlier_min_px: float = eqx.field(static=True)
    fit_sigma_px: float = eqx.field(static=True)
    fit_quantile_z: float = eqx.field(static=True)

    @classmethod
    def of(cls, opts) -> Tests:
        return cls(outlier_threshold=float(opts.outlier_threshold),
                   outlier_min_px=float(opts.outlier_min_px),
                   fit_sigma_px=float(opts.fit_sigma_px), fit_quantile_z=float(opts.fit_z))


def flagged(tests: Tests, norms, w):
    """The outlier test of one frame's residual norms (px): beyond ``outlier_threshold``
    robust scales (the Rayleigh median, ``median / 1.1774``) and ``outlier_min_px``."""
    scale = median(norms, w > 0) / 1.1774
    return (w > 0) & (norms > jnp.maximum(tests.outlier_threshold * scale, tests.outlier_min_px))


def _chi2_quantile(nu, z, xp=jnp):
    """Wilson-Hilferty approximation of the chi-square quantile with ``nu`` degrees of freedom
    at the standard normal quantile ``z``."""
    nu = xp.maximum(nu, 1.0)
    a = 2.0 / (9.0 * nu)
    return nu * (1.0 - a + z * xp.sqrt(a)) ** 3


def fit_fails(tests: Tests, sum_sq, redundancy, sigma_px, xp=jnp):
    """The poor-fit test of one frame (or of each, batched): the squared residuals ``sum_sq``
    (px^2) against the a-priori pixel sigma (``sigma_px``, else ``fit_sigma_px``) exceed the
    chi-square quantile of ``redundancy`` degrees of freedom."""
    s_fit = tests.fit_sigma_px if sigma_px is None else sigma_px
    return sum_sq / (s_fit * s_fit) > _chi2_quantile(redundancy, tests.fit_quantile_z, xp)


class Report(eqx.Module):
    """The adjustment report of one frame (the fields of :class:`~jaxresect.Resection`)."""

    R: Array
    t: Array
    status: Array
    rms_px: Array
    sigma0: Array
    redundancy: Array
    residuals: Array
    outliers: Array
    n_points: Array
    parameters: Array
    covariance: Array
    pose_covariance: Array
    iterations: Array
    planar: Array
    starts: Array

    def resection(self, camera: Camera) -> Resection:
        """The :class:`~jaxresect.Resection` of these frames (every field a JAX array)."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if all(isinstance(v, np.ndarray) for v in fields.values()):
            # eager: the host buffers in one transfer (a third of 15 jnp.asarray calls)
            moved = dict(zip(fields, jax.device_put(list(fields.values()))))
        else:
            moved = {name: jnp.asarray(v) for name, v in fields.items()}
        return Resection(**moved, camera=camera)


class Statics(eqx.Module):
    """What the report's program depends on statically."""

    setup: adj.Setup = eqx.field(static=True)
    tests: Tests = eqx.field(static=True)

    @property
    def plain(self) -> adj.Setup:
        return dataclasses.replace(self.setup, robust=None)


def _k_report(st: Statics, sh: Shared, fd: FrameData, sol: Minimum) -> Report:
    """Everything reported for one frame at its minimum, with the derivative of the minimum
    (:func:`jaxresect.resection.adjustment.at_optimum`)."""
    setup, plain = st.setup, st.plain
    k = sh.k
    pts = points_of(sh, fd)
    w, obs = fd.weights, fd.obs
    n = pts.shape[0]
    w_fit = w if setup.robust is None else sol.weights_fit
    status_in, outliers = sol.status, sol.outliers
    frame = adj.frame_at(sol.R, sol.t, pts, obs, w_fit, sol.interior)
    valid = (status_in == Status.OK).astype(obs.dtype)
    y = adj.at_optimum(plain, frame, k, valid)
    r, JT = adj.jacobian_t(plain, y, frame, k)
    res2 = r.reshape(2, n).T
    if setup.robust is None:
        outliers = flagged(st.tests, adj.safe_sqrt(jnp.sum(res2 * res2, -1)), w)
        res_all = res2
    else:
        res_all = adj.residuals(plain, y, eqx.tree_at(lambda z: z.weights, frame, w),
                                k).reshape(2, n).T
    cov_y, sigma0, redundancy, ok, gn_step = adj.precision(JT, r, w_fit, sh.sigma_px)
    # Levenberg-Marquardt can run out of steps at the rounding floor when asked for a tolerance
    # below it: a frame whose Gauss-Newton step is below max(tol, 1e-6 px) is converged.
    stationary = gn_step <= max(setup.tol, 1e-6)
    status = jnp.where((status_in == Status.NO_CONVERGENCE) & stationary, Status.OK, status_in)
    R, t = adj.pose_opencv(setup, y, frame, k)
    p9, G = adj.parameters_jacobian(setup, y, frame, k)
    E = adj.pose_tangent_jacobian(setup, y, frame, k)
    n_vis = jnp.sum(w_fit)
    need = (len(setup.free) + 1) // 2 + 1  # at least one redundant observation
    status = jnp.where((status == Status.OK) & (n_vis < need),
                       jnp.where(jnp.sum(outliers) > 0, Status.TOO_MANY_OUTLIERS,
                                 Status.TOO_FEW_POINTS), status)
    status = jnp.where((status == Status.OK) & ~ok, Status.DEGENERATE_GEOMETRY, status)
    # a fit grossly inconsistent with the pixel noise: chi-square test of this frame alone
    poor = fit_fails(st.tests, jnp.sum(r * r), redundancy, sh.sigma_px)
    status = jnp.where((status == Status.OK) & poor, Status.POOR_FIT, status)
    res_px = jnp.where(w[:, None] > 0, jnp.stack([res_all[:, 0], -res_all[:, 1]], -1), jnp.nan)
    rms = adj.safe_sqrt(jnp.sum(jnp.where(w_fit > 0, jnp.sum(res2 ** 2, -1), 0.0)) /
                        jnp.maximum(n_vis, 1.0))
    return Report(R=R, t=t, status=status.astype(jnp.int32), rms_px=rms, sigma0=sigma0,
                  redundancy=redundancy, residuals=res_px, outliers=outliers,
                  n_points=n_vis.astype(jnp.int32), parameters=p9, covariance=G @ cov_y @ G.T,
                  pose_covariance=E @ cov_y @ E.T, iterations=sol.steps.astype(jnp.int32),
                  planar=sol.planar, starts=sol.starts.astype(jnp.int32))


report_batch = batched(_k_report, out=Report)
"""The report over a batch of frames (one compiled program per setup and shape)."""
