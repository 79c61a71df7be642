"""The robust losses shared by the adjustment and the smoother (``_robust.rho``), against
their closed forms, their derivative against autodiff, and finite at a zero residual."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxresect._numerics import robust as _robust


@pytest.mark.parametrize("kind", [None, "huber", "cauchy"])
def test_rho_closed_forms_and_derivative(kind):
    c = 1.7
    loss = _robust.robust_loss(kind)
    loss = None if loss is None else type(loss)(scale=c)
    s = np.array([0.0, 0.3, c * c, 4.0, 90.0])
    val, d = _robust.rho(loss, jnp.asarray(s))
    expected = {None: s,
                "huber": np.where(s <= c * c, s, 2 * c * np.sqrt(s) - c * c),
                "cauchy": c * c * np.log1p(s / (c * c))}[kind]
    np.testing.assert_allclose(np.asarray(val), expected, rtol=1e-15, atol=0)
    grad = jax.vmap(jax.grad(lambda x: _robust.rho(loss, x)[0]))(jnp.asarray(s))
    np.testing.assert_allclose(np.asarray(d), np.asarray(grad), rtol=1e-14)
    # the second derivative is finite everywhere, zero residual included
    hess = jax.vmap(jax.grad(jax.grad(lambda x: _robust.rho(loss, x)[0])))(jnp.asarray(s))
    assert np.all(np.isfinite(np.asarray(hess)))


def test_rescaled_residuals_square_to_the_loss():
    """The adjustment's rescaled 2D residual squares to rho(|r|^2), and its Jacobian at
    r = 0 is finite (no square root of zero differentiated)."""
    from jaxresect.resection.adjustment import _robust_rescale

    r = jnp.array([[0.0, 0.0], [0.3, -0.4], [3.0, 4.0]])
    for loss in (_robust.Huber(scale=1.0), _robust.Cauchy(scale=1.0)):
        out = _robust_rescale(loss, r, jnp.ones(3))
        s = np.sum(np.asarray(r) ** 2, -1)
        np.testing.assert_allclose(np.sum(np.asarray(out) ** 2, -1),
                                   np.asarray(_robust.rho(loss, jnp.asarray(s))[0]),
                                   rtol=1e-14)
        J = jax.jacfwd(lambda x, loss=loss: _robust_rescale(loss, x, jnp.ones(3)))(r)
        assert np.all(np.isfinite(np.asarray(J)))


def test_a_robust_loss_is_a_value_checked_once():
    """``robust=`` takes None, a name or a loss with its scale; anything else is one line
    naming the argument, where the options are made."""
    import jaxresect as jr

    assert _robust.robust_loss(None) is None
    assert _robust.robust_loss("Huber") == jr.Huber(scale=2.0)
    assert jr.AdjustmentOptions(robust="cauchy").robust == jr.Cauchy()
    assert jr.SmoothOptions(robust=jr.Huber(scale=3.0)).robust.scale == 3.0
    with pytest.raises(ValueError, match="argument 'robust': expected None, 'huber'"):
        jr.AdjustmentOptions(robust="tukey")
    with pytest.raises(ValueError, match="argument 'scale'"):
        jr.Huber(scale=-1.0)


@pytest.mark.slow
def test_sorting_network_median_equals_numpy():
    # the outlier test's median (jaxresect._numerics.median): a bitonic network, against numpy, on
    # sizes
    # around the powers of two, with ties, masked values and NaN
    from jaxresect._numerics.median import median, sort

    # jitted, as in the solver's kernels (op by op, each of the network's steps compiled on its
    # own: 19 s against 9 s for these sizes)
    median_f, sort_f = jax.jit(jax.vmap(median)), jax.jit(sort)
    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 5, 8, 17, 54, 64, 65, 130):
        x = rng.normal(size=(200, n))
        x[:, ::3] = np.round(x[:, ::3], 1)
        valid = rng.uniform(size=(200, n)) > 0.3
        x[:, -1] = np.where(rng.uniform(size=200) > 0.8, np.nan, x[:, -1])
        got = np.asarray(median_f(jnp.asarray(x), jnp.asarray(valid)))
        ref = np.array([np.median(a[m & ~np.isnan(a)]) if np.any(m & ~np.isnan(a)) else np.nan
                        for a, m in zip(x, valid)])
        np.testing.assert_array_equal(got, ref)
        finite = np.nan_to_num(x, nan=np.inf)
        np.testing.assert_array_equal(np.asarray(sort_f(jnp.asarray(finite))), np.sort(finite, -1))
