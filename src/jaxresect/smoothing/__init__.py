"""The smoothing pass: the whole trajectory's MAP estimate under a learned motion prior.

>>> sm = jr.smooth(cam, object_points, image_points, fps=29.97)   # prior learned from the data
>>> rvecs, tvecs = sm.to_opencv()          # smoothed object -> camera poses, (F, 3) each
>>> sm.covariance, sm.pose_sigmas          # posterior of the pose coordinates, per frame
>>> sm.prior                               # the fitted prior (physical units)
>>> sm.motion().values                     # surge, sway, heave (m), roll, pitch, yaw (deg)

**Model.**  The state of frame ``k`` holds the structure's pose coordinates ``z_k`` (pivot
displacement and rotation vector in the chart centre's structure axes,
:mod:`jaxresect.smoothing.chart`)
and, depending on the prior, their derivatives or oscillator states (:mod:`jaxresect.priors`):
six independent linear SDEs sampled exactly at ``dt = 1 / fps``, or over each frame's own
interval when the frames' ``times`` are given (dropped frames, variable rate: a transition
and process noise per step, :meth:`~jaxresect.priors.AbstractPrior.state_space`).  The measurements
are the reprojection residuals of every visible target of every frame with a valid per-frame
pose, through the same camera model as :func:`jaxresect.resect` (OpenCV distortion), with the
pixel noise ``sigma_px`` (default: the pooled ``sigma0`` of the per-frame resections) and an
optional robust loss.  The estimate minimises

    1/2 sum_k (x_{k+1} - A x_k)^T Q^-1 (x_{k+1} - A x_k) + 1/2 x_0^T P0^-1 x_0
        + sum_k sum_i rho(|v_ki|^2) / (2 sigma_px^2),       v_ki = observed - projected (px)

**Solver.**  (1) Per-frame resections (``init``, default :func:`jaxresect.resect`) give each
frame's pose and its information ``H_k = J^T J / sigma^2``; (2) the prior's parameters are
learned from them (:mod:`jaxresect.smoothing.learning`); (3) one Gauss-Newton step linearised there
—
a Kalman filter and modified Bryson-Frazier smoother (:mod:`jaxresect.smoothing.kalman`), O(F) —
gives the trajectory, the posterior covariances and the evidence; (4) quasi-Newton
refinement with the *exact* gradient of the full reprojection objective and the Gauss-Newton
Hessian of step (3) (only the cheap mean recursions rerun) until no frame's targets move by
more than ``tol`` pixels.  Updates are additive in the pose coordinates (the chart's
retraction, :mod:`jaxresect.smoothing.chart`).

**Gaps.**  A frame without a valid per-frame pose (too few targets, a failed resection)
contributes no measurement: its pose is the prior's interpolation (or extrapolation at the
ends) between the measured frames, and its posterior uncertainty grows with the distance to
them.  It keeps ``status`` 0 with ``bridged`` True.

**Derivatives.**  ``jax.grad``, ``jacfwd``, ``jacrev``, ``jvp``, ``hessian``, ``jit`` and
``vmap`` of :func:`smooth` itself, with respect to the targets, the camera, the observations,
``sigma_px`` and the prior, follow the package's one rule (docs/architecture.md): the host
decisions (the per-frame minima, the prior's fit, the refinement's end) are values, made
eagerly or through :func:`jax.pure_callback` under a trace
(:func:`jaxresect._runtime.decisions.decide`), and the implicit function theorem is attached
at each minimum (:func:`jaxresect._numerics.implicit.at_minimum`): the MAP states
(``_map_states``: the tangent system, the exact Hessian of the objective, block tridiagonal,
assembled per block, solved by :mod:`jaxresect.smoothing.blocktri`) and the learned prior
(Whittle's optimum).  The evidence (:meth:`Smoothed.log_evidence`) is differentiable through
the Kalman filter.

**Scale-out.**  ``SmoothOptions.devices`` (default: all local devices) shards the frames over a
``jax.sharding.Mesh`` on a ``"frames"`` axis: the padded per-frame arrays are placed with a
``NamedSharding`` and every per-frame part (linearisation, reprojection costs and gradients,
RMS) is constrained to that sharding, so each device computes its own frames; their results
are gathered (replicated) before the time recursions and the sums over frames, which
therefore run in the same order whatever the number of devices (the answer agrees to
rounding, 1e-8 tested).  ``SmoothOptions.chunk_frames`` smooths a long video in windows with the
Kalman
filter's state carried from one window to the next (see :func:`smooth`): working memory is
one window, whatever the video's length.  :meth:`Smoothed.resolve` and
:meth:`Smoothed.log_evidence` (which may be traced, inside ``jit``/``grad``) use no mesh.
"""

import importlib
from typing import TYPE_CHECKING

_NAMES = {"Linearisation": "measurement", "Smoothed": "result", "SmoothOptions": "result",
          "AUTO_CHUNK_FRAMES": "smoother", "advancing_times": "smoother",
          "default_prior": "smoother", "smooth": "smoother", "smooth_resection": "smoother"}
"""Public name -> its module, imported on first use (PEP 562): the command line reads the
priors' names (:mod:`.prior_names`) without JAX."""

__all__ = sorted(_NAMES)


def __getattr__(name: str):
    module = _NAMES.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


if TYPE_CHECKING:
    from .measurement import Linearisation as Linearisation
    from .result import Smoothed as Smoothed
    from .result import SmoothOptions as SmoothOptions
    from .smoother import AUTO_CHUNK_FRAMES as AUTO_CHUNK_FRAMES
    from .smoother import advancing_times as advancing_times
    from .smoother import default_prior as default_prior
    from .smoother import smooth as smooth
    from .smoother import smooth_resection as smooth_resection
