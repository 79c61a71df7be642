"""The smoother in windows (``smooth(chunk_frames=)``): the filter's state carried from one window
to the next, working memory one window."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .. import _learning as lrn
from ._frames import _frames_bucket
from ._map import _solve_core, _Start
from ._measurement import Linearisation, _linearise_initial
from .result import Smoothed

_WINDOW_KEYS = {"R": "R", "t": "t", "status": "status", "cov": "covariance",
                "pose_cov": "pose_covariance", "z": "coordinates", "s": "state",
                "state_var": "state_sigmas", "rms": "rms_px"}


def _smooth_windows(window, window_steps, F, chunk, overlap, n_dev, mesh, prior, learn, dt,
                    chart, raw, valid, w, sigma, opts, fps, tick) -> Smoothed:
    """:func:`smooth` in windows of ``chunk + overlap`` frames with the filter's state carried
    from one window to the next (see :func:`smooth`)."""
    size = chunk + overlap
    Wb = _frames_bucket(size, n_dev)

    # (2) + (3): the prior learned once, on the whole record's pose series
    info = None
    if learn:
        y_all = np.zeros((F, 6))
        R_sum, n_sum = np.zeros((6, 6)), 0.0
        for a in range(0, F, size):
            e = min(a + size, F)
            data, z0 = window(a, e, Wb)
            *_, Rbar, y, n_used = _linearise_initial(data, chart, z0, mesh)
            y_all[a:e] = np.asarray(y)[:e - a]
            R_sum += np.asarray(Rbar) * float(n_used)
            n_sum += float(n_used)
            del data, z0, Rbar, y
        tick(2)
        prior, info = lrn.learn(prior, y_all, valid, R_sum / max(n_sum, 1.0), dt,
                                method=learn, steps=window_steps(0, F, F),
                                rtol=opts.learn_tol, atol=opts.learn_tol,
                                max_steps=opts.learn_max_steps)
        del y_all
    else:
        tick(2)
    tick(3)

    # (4) the MAP solve, window by window
    A, Q, P0, C = (np.asarray(a) for a in prior.state_space(dt))
    D = A.shape[0]
    m, P = np.zeros(D), P0
    out = None
    logev, iterations, converged = 0.0, 0, True
    for a in range(0, F, chunk):
        b, e = min(a + chunk, F), min(a + size, F)
        data, z0 = window(a, e, Wb)
        L, nu, used, const, const_f, *_ = _linearise_initial(data, chart, z0, mesh)
        lin = Linearisation(L=L, nu=nu, used=used, constant=const, dt=dt,
                            steps=window_steps(a, e, Wb))
        part = _solve_core(prior, lin.interval, data, chart, lin, opts,
                           _Start.of_prediction(m, P), mesh,
                           jnp.asarray(b - a, jnp.int32))
        k = b - a
        if out is None:
            out = {name: np.empty((F,) + np.shape(part[key])[1:], np.asarray(part[key]).dtype)
                   for key, name in _WINDOW_KEYS.items()}
        for key, name in _WINDOW_KEYS.items():
            out[name][a:b] = np.asarray(part[key])[:k]
        logev += float(part["kept_loglik"]) + float(np.sum(np.asarray(const_f)[:k]))
        iterations = max(iterations, int(part["iterations"]))
        converged = converged and bool(part["converged"])
        m, P = np.asarray(part["m_next"]), np.asarray(part["P_next"])
        del part, data, z0, lin, L, nu, used
    out["state_sigmas"] = np.sqrt(np.clip(out["state_sigmas"], 0.0, None))
    arrays = {name: jnp.asarray(out.pop(name)) for name in list(out)}
    tick(4)
    return Smoothed(
        bridged=jnp.asarray(~valid), n_points=jnp.asarray(w.sum(1).astype(np.int32)),
        prior=prior, raw=raw, chart=chart, sigma_px=jnp.asarray(sigma),
        log_evidence_value=jnp.asarray(logev), iterations=jnp.asarray(iterations),
        converged=jnp.asarray(converged), linearisation=None, data=None, learning=info,
        fps=fps, options=opts, **arrays)
