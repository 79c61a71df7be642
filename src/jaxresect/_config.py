"""Numerical configuration: float64 for the adjustment.

jaxresect enables JAX's 64-bit mode when it is imported, because the least-squares adjustment
needs it: a pose solved in float32 carries ~1e-7 relative error, which at 10 m is a millimetre,
the size of the effect being measured.  Set the environment variable ``JAXRESECT_X64=0`` *before*
importing jaxresect to leave JAX's setting alone (you then get whatever dtype your inputs have).
Explicit float32 inputs are still honoured for benchmarks (see ``experiments/``).
"""

from __future__ import annotations

import os

import jax

X64_ENABLED = os.environ.get("JAXRESECT_X64", "1").strip().lower() not in {"0", "false", "no", "off"}

if X64_ENABLED:
    jax.config.update("jax_enable_x64", True)


def float_dtype():
    """The default floating dtype of jaxresect's computations (float64 unless disabled)."""
    import jax.numpy as jnp

    return jnp.float64 if jax.config.read("jax_enable_x64") else jnp.float32
