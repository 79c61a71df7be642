"""Monte-Carlo validation of the predicted precision through the real adjustment.

Thousands of noisy copies of one frame (exact projections plus Gaussian pixel noise, isotropic,
``sigma_px`` per coordinate) go through :func:`jaxresect.resect` in one vmapped call; the spread
of the estimated 6DOF and photogrammetric parameters is compared with
:func:`~jaxresect.design.predict`.  The standard error of a sample standard deviation from N
trials is ``sigma / sqrt(2 (N - 1))`` (0.7 % for N = 10,000), which is what makes a 5 % test
meaningful.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..camera import Camera
from ..resection.options import AdjustmentOptions
from ..resection.solve import resect
from ..rotations import FLIP_YZ, matrix_to_opk, so3_exp
from .estimation import Estimation
from .precision import predict

__all__ = ["MonteCarlo", "monte_carlo"]


class MonteCarlo(eqx.Module):
    """Predicted and empirical standard deviations of one design point.

    Attributes:
        predicted, empirical: ``(6,)`` sigmas of surge, sway, heave (m), roll, pitch, yaw (deg).
        predicted_parameters, empirical_parameters: ``(9,)`` of ``X0 ... y0`` (m, rad, px; zero
            for the interior when it is fixed).
        reported: ``(6,)`` the mean of the sigmas :func:`jaxresect.resect` reported per frame
            (with ``sigma_px``: its own covariance at its own solution).
        bias: ``(6,)`` mean 6DOF error (m, deg).
        n_trials, n_valid: frames simulated and frames with ``status == 0``.
    """

    predicted: Float[Array, 6]
    empirical: Float[Array, 6]
    predicted_parameters: Float[Array, 9]
    empirical_parameters: Float[Array, 9]
    reported: Float[Array, 6]
    bias: Float[Array, 6]
    n_trials: int = eqx.field(static=True)
    n_valid: int = eqx.field(static=True)

    @property
    def ratio(self) -> np.ndarray:
        """``empirical / predicted`` for the six degrees of freedom."""
        return np.asarray(self.empirical) / np.asarray(self.predicted)

    @property
    def standard_error(self) -> float:
        """Relative standard error of an empirical sigma, ``1 / sqrt(2 (n_valid - 1))``."""
        return 1.0 / np.sqrt(2.0 * max(self.n_valid - 1, 1))


def monte_carlo(camera: Camera, points: Float[Array, "n 3"], rvec, tvec, sigma_px: float = 1.0,
                n_trials: int = 10_000, *, seed: int = 0, estimation: Estimation | None = None,
                options: AdjustmentOptions | None = None) -> MonteCarlo:
    """Simulate ``n_trials`` noisy frames of one pose, solve them with :func:`jaxresect.resect`
    and compare the spread with the prediction.

    Args:
        camera, points: the camera and ``(n, 3)`` targets (structure axes, m).
        rvec, tvec: ``(3,)`` each, the true object -> camera pose; it is also the 6DOF
            reference (exact), so the 6DOF are the estimation errors.
        sigma_px: pixel noise per coordinate (px).
        n_trials: number of noisy frames.
        seed: NumPy seed of the noise.
        estimation: :class:`~jaxresect.design.Estimation`: the 6DOF's ``origin`` and the
            ``interior`` (which also goes to ``resect``); its ``reference`` must be left out
            (it is the true pose).
        options: :class:`jaxresect.AdjustmentOptions` of :func:`jaxresect.resect` (its
            ``devices`` among them); its ``interior`` is replaced by ``estimation.interior``.
    """
    est = Estimation() if estimation is None else estimation
    if not isinstance(est, Estimation):
        raise ValueError(f"argument 'estimation': expected a design.Estimation, got "
                         f"{type(est).__name__}")
    if est.reference is not None:
        raise ValueError("argument 'estimation': the reference of a Monte-Carlo run is the true "
                         "pose (rvec, tvec); leave reference out")
    opts = AdjustmentOptions() if options is None else options
    if not isinstance(opts, AdjustmentOptions):
        raise ValueError(f"argument 'options': expected a jaxresect.AdjustmentOptions, got "
                         f"{type(opts).__name__}")
    n_trials = int(n_trials)
    if n_trials < 2:
        raise ValueError(f"argument 'n_trials': expected at least 2, got {n_trials}")
    s = float(sigma_px)
    if not (np.isfinite(s) and s > 0):
        raise ValueError(f"argument 'sigma_px': expected a positive number, got {sigma_px!r}")
    X = np.asarray(points, dtype=float)
    rv = np.asarray(rvec, dtype=float).reshape(3)
    tv = np.asarray(tvec, dtype=float).reshape(3)
    pred = predict(camera, X, rv, tv, s, estimation=est)
    uv = np.asarray(camera.project(X, rv, tv))
    rng = np.random.default_rng(seed)
    obs = uv[None] + rng.normal(0.0, s, (n_trials,) + uv.shape)
    res = resect(camera, X, obs, sigma_px=s,
                 options=dataclasses.replace(opts, interior=est.interior))
    motion = res.motion(reference=(rv, tv), origin=est.origin)
    ok = np.asarray(res.status) == 0
    vals = np.asarray(motion.values)[ok]
    params = np.asarray(res.parameters)[ok]
    truth = np.asarray(predict_parameters(camera, rv, tv))
    d = params - truth
    d[:, 3:6] = (d[:, 3:6] + np.pi) % (2 * np.pi) - np.pi
    return MonteCarlo(predicted=pred.sigmas[0], empirical=jnp.asarray(vals.std(0, ddof=1)),
                      predicted_parameters=pred.parameter_sigmas[0],
                      empirical_parameters=jnp.asarray(d.std(0, ddof=1)),
                      reported=jnp.asarray(np.asarray(motion.sigmas)[ok].mean(0)),
                      bias=jnp.asarray(vals.mean(0)), n_trials=n_trials, n_valid=int(ok.sum()))


def predict_parameters(camera: Camera, rvec, tvec):
    """The nine photogrammetric parameters of an OpenCV pose with the camera's interior
    (``X0 = -R^T t``, omega-phi-kappa of ``diag(1, -1, -1) R``, ``f = fx``, ``x0 = y0 = 0``)."""
    R = so3_exp(jnp.asarray(rvec, dtype=float))
    X0 = -R.T @ jnp.asarray(tvec, dtype=float)
    z = jnp.zeros(())
    return jnp.concatenate([X0, matrix_to_opk(FLIP_YZ @ R), jnp.stack([camera.fx, z, z])])
