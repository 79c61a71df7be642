"""Numerical and runtime configuration, applied when jaxresect is imported.

* **float64.**  jaxresect enables JAX's 64-bit mode, because the least-squares adjustment needs
  it: a pose solved in float32 carries ~1e-7 relative error, which at 10 m is a millimetre, the
  size of the effect being measured.  ``JAXRESECT_X64=0`` (set before importing) leaves JAX's
  setting alone.  Explicit float32 inputs are still honoured by the benchmarks.
* **CPU devices.**  The whole-video solve shards its frames over all local devices.  On a
  CPU-only machine JAX shows one device, which runs the (small, per-frame) operations on one
  core, so jaxresect asks JAX for one CPU device per available core (at most 16) — only if JAX
  has not started yet and neither ``XLA_FLAGS=--xla_force_host_platform_device_count`` nor
  ``jax_num_cpu_devices`` was set.  ``JAXRESECT_CPU_DEVICES=N`` chooses N (1 disables it).
  GPUs, when present, are used instead and are unaffected.
* **Compilation cache.**  Compiled solvers are cached on disk (JAX's persistent compilation
  cache) in ``~/.cache/jaxresect/xla`` so a second run starts in seconds;
  ``JAXRESECT_CACHE_DIR`` moves it, ``JAXRESECT_CACHE=0`` disables it, and a cache directory you
  configured for JAX yourself is left alone.
"""

from __future__ import annotations

import os

import jax


def _flag(name: str, default: str) -> str:
    return os.environ.get(name, default).strip().lower()


X64_ENABLED = _flag("JAXRESECT_X64", "1") not in {"0", "false", "no", "off"}

if X64_ENABLED:
    jax.config.update("jax_enable_x64", True)


def _available_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - non-Linux
        return os.cpu_count() or 1


def _configure_cpu_devices() -> None:
    want = os.environ.get("JAXRESECT_CPU_DEVICES")
    try:
        n = int(want) if want else min(_available_cpus(), 16)
    except ValueError:
        return
    if n <= 1 or "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return
    if jax.config.jax_num_cpu_devices != -1:  # the user chose
        return
    try:
        jax.config.update("jax_num_cpu_devices", n)
    except RuntimeError:  # JAX already running: keep what it has
        pass


def _configure_cache() -> None:
    if _flag("JAXRESECT_CACHE", "1") in {"0", "false", "no", "off"}:
        return
    if jax.config.jax_compilation_cache_dir:
        return
    path = os.environ.get("JAXRESECT_CACHE_DIR") or os.path.join(
        os.path.expanduser("~"), ".cache", "jaxresect", "xla")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


_configure_cpu_devices()
_configure_cache()


def float_dtype():
    """The default floating dtype of jaxresect's computations (float64 unless disabled)."""
    import jax.numpy as jnp

    return jnp.float64 if jax.config.read("jax_enable_x64") else jnp.float32
