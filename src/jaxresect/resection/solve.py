"""Whole-video space resection: every frame's exterior orientation and its precision.

One solve in two parts, the rule of every solve that makes host decisions
(:mod:`jaxresect._runtime.decisions`): the **search** decides each frame's minimum on the host
(:mod:`.search`: candidates, refinement in rounds, the outliers), and the **report** at those
minima is pure JAX (:mod:`.report`), its derivative the implicit function theorem's.

>>> res = jr.resect(cam, object_points, image_points)
>>> rvecs, tvecs = res.to_opencv()          # as cv2.solvePnP returns them
>>> res.status, res.rms_px, res.sigma0, res.covariance, res.residuals
>>> res.motion().values                     # surge, sway, heave (m), roll, pitch, yaw (deg)
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .._runtime import compile as _compile
from .._runtime.config import require_x64
from .._runtime.decisions import decide
from ..camera import Camera
from ..rotations import so3_exp
from . import adjustment as adj
from . import report as rep
from .data import FrameData, Minimum, Shared
from .frames import Frames
from .observations import check_observations
from .options import AdjustmentOptions
from .result import Resection
from .search import Statics, geometry, search

__all__ = ["resect"]


def resect(camera: Camera, object_points, image_points, visible=None, *,
           sigma_px: float | None = None, init=None, options: AdjustmentOptions | None = None,
           progress=None) -> Resection:
    """Space resection of every frame of a video: exterior orientation and its precision.

    Args:
        camera: the :class:`~jaxresect.camera.Camera` (interior orientation and distortion).
        object_points: ``(n, 3)`` target coordinates (m) shared by all frames, or ``(F, n, 3)``.
        image_points: ``(F, n, 2)`` pixels (OpenCV convention), or ``(n, 2)`` for one frame;
            NaN marks a target not visible in that frame.
        visible: optional ``(F, n)`` boolean mask, combined with the NaNs.
        sigma_px: a-priori pixel noise; the covariance then uses it instead of sigma0.
        init: optional approximate poses ``(rvecs, tvecs)``, each ``(F, 3)``, instead of the DLT.
        options: :class:`AdjustmentOptions`: what is adjusted (``interior``, ``fix``), a
            robust loss (``robust``), the devices, the convergence and the search's rules.
        progress: a :data:`~jaxresect._runtime.progress.Progress` callback, called as
            ``progress("resect", frames reported, F)`` as the report's blocks finish (eager
            calls only).

    Returns:
        A :class:`Resection`.  One bad frame never changes another frame's answer.

    **Derivatives.**  Every field is differentiable with respect to the targets, the pixels
    and the camera (``jax.grad``, ``jacfwd``, ``jacrev``, ``jvp``, ``hessian``), eagerly and
    inside ``jax.jit`` / ``jax.vmap``: each frame's minimum is decided on the host
    (:mod:`.search`, through :func:`jax.pure_callback` when traced) and the report taken there
    carries the derivative of the minimum (:mod:`.report`, the implicit function theorem).
    """
    opts = AdjustmentOptions() if options is None else options
    if not isinstance(opts, AdjustmentOptions):
        raise ValueError(f"argument 'options': expected jaxresect.AdjustmentOptions, got "
                         f"{type(opts).__name__}")
    require_x64("jaxresect.resect")
    ob = check_observations(camera, object_points, image_points, visible, sigma_px=sigma_px,
                            also=(init,))
    free, use_opk = opts.free
    # concrete inputs stay NumPy until each block is handed to the devices (no full-size JAX
    # copies of a long video); traced ones (jit / grad / vmap) stay JAX
    traced, xp = ob.traced, ob.xp
    X, x, vis = ob.points, ob.pixels, ob.visible
    F, n = vis.shape
    if init is not None:
        try:
            rv, tv = init
            rv = jnp.broadcast_to(jnp.asarray(rv, dtype=float), (F, 3))
            tv = jnp.broadcast_to(jnp.asarray(tv, dtype=float), (F, 3))
        except (TypeError, ValueError):
            raise ValueError("argument 'init': expected (rvecs, tvecs), each of shape (F, 3)") \
                from None
    # a traced distortion (differentiated: grad / jacfwd w.r.t. the coefficients) keeps the
    # distortion model even at zero, where its derivative is not zero
    setup = adj.Setup(free=free, opk=use_opk, distorted=camera.has_distortion,
                      robust=opts.robust, tol=float(opts.tol), max_steps=int(opts.max_steps))
    k = adj.Constants(f0=camera.fx, aspect=camera.fy / camera.fx, dist=camera.dist)
    sig = None if sigma_px is None else jnp.asarray(sigma_px, dtype=float)
    # a concrete camera's matrix in NumPy (Camera.K's eager stacks cost ~3 ms a call)
    K = camera.K if traced else np.array(
        [[float(camera.fx), 0.0, float(camera.cx)], [0.0, float(camera.fy), float(camera.cy)],
         [0.0, 0.0, 1.0]])
    shared = Shared(k=k, dist=camera.dist, K=K, points=xp.asarray(X) if X.ndim == 2 else None,
                    sigma_px=sig)
    # per-frame inputs: pixels (0 where not seen), photogrammetric observations relative to the
    # principal point (y up), visibility weights, user starts
    x0 = xp.where(vis[..., None], x, 0.0)
    cx, cy = (camera.cx, camera.cy) if traced else (float(camera.cx), float(camera.cy))
    obs = xp.stack([x0[..., 0] - cx, cy - x0[..., 1]], -1)
    Ri = ti = None
    if init is not None:
        Ri, ti = so3_exp(rv), tv
        if not traced:
            Ri, ti = np.asarray(Ri), np.asarray(ti)
    data = FrameData(points=None if X.ndim == 2 else X, pixels=x0, obs=obs,
                     weights=vis.astype(float), R_init=Ri, t_init=ti)
    chosen = opts.devices is not None
    # every local device in turn, each but the first once its program is ready (on a CPU,
    # one JAX device per core after jaxresect.configure(): two chunks then run side by side,
    # where one device's program keeps both cores only partly busy; docs/resection.md)
    devices = jax.local_devices() if opts.devices is None else opts.devices
    plan = _Plan(setup=setup, tests=rep.Tests.of(opts), options=opts,
                 has_init=init is not None, devices=devices, join=not chosen)
    if traced:
        out = _resect_traced(data, shared, plan)
    else:
        fr = Frames(data, shared, devices=devices, chunk=plan.chunk, join_when_ready=plan.join)
        kernel = functools.partial(rep.report_batch, plan.report)
        # the report's program compiles in the background while the search runs
        fr.ahead(rep.report_batch, plan.report, Minimum.like(F, n))
        minimum = decide(plan.decide, Minimum.like(F, n), data, shared)
        report = None if progress is None else (
            lambda done, total: progress("resect", done, total))
        out = fr.apply(kernel, None, None, minimum, progress=report)
    return out.resection(camera)


class _Plan:
    """The static choices of one call: the adjustment's setup, the tests, the options, the
    devices (hashable: a traced call's program is cached per plan and shape)."""

    def __init__(self, setup, tests, options, has_init, devices, join):
        self.setup, self.tests, self.options = setup, tests, options
        self.has_init, self.devices, self.join = has_init, tuple(devices), join
        self._key = (setup, tests, options, has_init, self.devices, join)

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, _Plan) and self._key == other._key

    @property
    def chunk(self) -> int:
        return self.options.chunk_size or 256

    @property
    def report(self) -> rep.Statics:
        return rep.Statics(setup=self.setup, tests=self.tests)

    def decide(self, data: FrameData, shared: Shared) -> Minimum:
        """The decision step (NumPy in, NumPy out): each frame's geometry, the closed forms
        its targets need, and the search for its minimum (:func:`.search.search`)."""
        opts = self.options
        points = shared.points if data.points is None else data.points
        geo = geometry(points, data.weights > 0, opts.planar_tol)
        mode = "general" if not np.any(geo == 1) else ("planar" if np.all(geo == 1) else "both")
        st = Statics(setup=self.setup, mode=mode, has_init=self.has_init,
                     planar_tol=float(opts.planar_tol), tests=self.tests)
        fr = Frames(data, shared, devices=self.devices, chunk=self.chunk,
                    join_when_ready=self.join)
        return search(fr, st, opts, geo)


@_compile.filter_jit
def _resect_traced(data: FrameData, shared: Shared, plan: _Plan) -> rep.Report:
    """A traced call (``jit``, ``vmap``, ``grad``): the minima decided on the host when the
    program runs, the report over every frame in JAX.  One jitted function, so that under
    ``jax.grad`` without an outer ``jit`` its trace, its derivative and their compilations are
    cached per plan and shape."""
    F, n = data.weights.shape
    minimum = decide(plan.decide, Minimum.like(F, n), data, shared)
    return rep.report_batch.run(plan.report, shared, data, minimum)
