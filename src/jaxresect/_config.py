"""JAX's process-wide settings for jaxresect: :func:`configure`, and the float64 check.

Importing jaxresect changes nothing global.  A program (the ``jaxresect`` command line, the test
suite, a notebook) calls :func:`jaxresect.configure` once, before its first JAX computation:

* **float64** (``x64=True``).  The least-squares adjustment needs JAX's 64-bit mode: a pose solved
  in float32 carries ~1e-7 relative error, which at 10 m is a millimetre, the size of the effect
  being measured.  The entry points that need it (``jr.resect``, ``jr.smooth``, ...) refuse to run
  without it, with an error saying so (:func:`require_x64`).
* **CPU devices** (``cpu_devices``).  The whole-video solve shards its frames over all local
  devices.  On a CPU-only machine JAX shows one device, which runs the (small, per-frame)
  operations on one core, so :func:`configure` asks JAX for one CPU device per available core (at
  most 16), or for ``cpu_devices`` of them.  This only works before JAX's CPU backend has
  started, and it is skipped when the count was already chosen (``XLA_FLAGS=
  --xla_force_host_platform_device_count`` or ``jax_num_cpu_devices``).  GPUs, when present, are
  used instead and are unaffected.
* **Compilation cache** (``cache``).  Compiled solvers are kept on disk (JAX's persistent
  compilation cache) in ``~/.cache/jaxresect/xla``, so a second run starts in seconds.  Every
  executable is kept, small ones too (a job adds ~2 MB; JAX's cache has no size limit unless
  you set ``jax_compilation_cache_max_size``, which needs the ``filelock`` package).  A cache
  directory you configured for JAX yourself is left alone.  Beside it, in ``<cache>-exports``,
  the solver's traced programs are kept too (``jax.export``, :mod:`jaxresect._exported`), so a
  later run neither traces nor compiles them (``JAXRESECT_EXPORT=0`` turns that off).

Environment variables override the arguments, so that a command-line run can be steered:
``JAXRESECT_X64=0`` leaves JAX's 64-bit setting alone, ``JAXRESECT_CPU_DEVICES=N`` chooses N CPU
devices (1: leave JAX's default), ``JAXRESECT_CACHE=0`` disables the cache and
``JAXRESECT_CACHE_DIR`` moves it.

Nothing here imports JAX at module level: the command line reads this module before it knows
whether the command needs JAX at all.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path

__all__ = ["Configuration", "configure", "default_cache_dir", "float_dtype", "require_x64",
           "x64_enabled"]

_OFF = {"0", "false", "no", "off"}


def _env(name: str) -> str | None:
    value = os.environ.get(name)
    return None if value is None or not value.strip() else value.strip()


@dataclasses.dataclass(frozen=True)
class Configuration:
    """What :func:`configure` found or set.

    Attributes:
        x64: JAX's 64-bit mode is on.
        cpu_devices: the number of CPU devices asked of JAX, or ``None`` when left to JAX (or to
            ``XLA_FLAGS``, or to an earlier choice).
        cache_dir: the persistent compilation cache directory in use, or ``None``.
    """

    x64: bool
    cpu_devices: int | None
    cache_dir: str | None


def default_cache_dir() -> Path:
    """``$JAXRESECT_CACHE_DIR``, else ``~/.cache/jaxresect/xla``."""
    return Path(_env("JAXRESECT_CACHE_DIR") or Path.home() / ".cache" / "jaxresect" / "xla")


def _available_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - non-Linux
        return os.cpu_count() or 1


def _configure_cpu_devices(jax, cpu_devices: int | None) -> int | None:
    env = _env("JAXRESECT_CPU_DEVICES")
    if env is not None:
        try:
            cpu_devices = int(env)
        except ValueError:
            raise ValueError(f"JAXRESECT_CPU_DEVICES={env!r}: expected a whole number") from None
    explicit = cpu_devices is not None
    if cpu_devices is None:
        cpu_devices = min(_available_cpus(), 16)
    if isinstance(cpu_devices, bool) or not isinstance(cpu_devices, int) or cpu_devices < 1:
        raise ValueError(f"argument 'cpu_devices': expected None or a whole number >= 1, got "
                         f"{cpu_devices!r}")
    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return None  # the user chose through XLA
    current = jax.config.jax_num_cpu_devices
    if current == cpu_devices:
        return cpu_devices
    if current != -1 and not explicit:  # chosen before (by the user, or an earlier configure)
        return None
    if cpu_devices == 1 and current == -1:
        return None  # JAX's default is one CPU device
    try:
        jax.config.update("jax_num_cpu_devices", cpu_devices)
    except RuntimeError:  # JAX's backend is already running
        if explicit:
            raise RuntimeError(
                f"jaxresect.configure(cpu_devices={cpu_devices}): JAX has already started its "
                f"CPU backend; call configure() before the first JAX computation") from None
        return None
    return cpu_devices


def _configure_cache(jax, cache) -> str | None:
    if (_env("JAXRESECT_CACHE") or "1").lower() in _OFF or cache is False or cache is None:
        return jax.config.jax_compilation_cache_dir or None
    if jax.config.jax_compilation_cache_dir:  # configured for JAX by the user: keep it
        return jax.config.jax_compilation_cache_dir
    path = default_cache_dir() if cache is True else Path(cache)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # no writable cache: compile every time
    jax.config.update("jax_compilation_cache_dir", str(path))
    # every executable, however quick to compile: a later run reads the ~100 small ones of a
    # job (each 10-100 ms to compile) from disk too (issue 14: 25 % less CPU time warm)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return str(path)


def configure(x64: bool = True, cpu_devices: int | None = None,
              cache: bool | str | os.PathLike = True) -> Configuration:
    """Set JAX up for jaxresect: float64, one CPU device per core, a compilation cache.

    Call it once, at the start of a program, before the first JAX computation (the CPU device
    count cannot change after JAX's backend has started).  Calling it again is harmless.

    Args:
        x64: switch on JAX's 64-bit mode (``jax_enable_x64``), which jaxresect's solvers need;
            ``False`` leaves JAX's setting as it is.
        cpu_devices: CPU devices to ask JAX for; ``None``: one per available core, at most 16
            (and nothing when the count was already chosen, e.g. through ``XLA_FLAGS``).
        cache: ``True``: JAX's persistent compilation cache in :func:`default_cache_dir`; a path:
            that directory; ``False``: no cache.  A cache directory configured for JAX already is
            kept.

    Returns:
        a :class:`Configuration` saying what is in effect.

    Environment variables override the arguments: ``JAXRESECT_X64=0``,
    ``JAXRESECT_CPU_DEVICES=N``, ``JAXRESECT_CACHE=0``, ``JAXRESECT_CACHE_DIR=PATH``.
    """
    import jax

    if x64 and (_env("JAXRESECT_X64") or "1").lower() not in _OFF:
        jax.config.update("jax_enable_x64", True)
    devices = _configure_cpu_devices(jax, cpu_devices)
    cache_dir = _configure_cache(jax, cache)
    return Configuration(x64=bool(jax.config.jax_enable_x64), cpu_devices=devices,
                         cache_dir=cache_dir)


def x64_enabled() -> bool:
    """Whether JAX's 64-bit mode is on (without importing JAX when it is not loaded yet)."""
    jax = sys.modules.get("jax")
    if jax is None:
        return (_env("JAX_ENABLE_X64") or "0").lower() not in _OFF
    return bool(jax.config.jax_enable_x64)


def require_x64(where: str) -> None:
    """Raise a clear ``ValueError`` when JAX's 64-bit mode is off.

    ``where`` names what needs it, e.g. ``"jaxresect.resect"``: the message reads
    ``jaxresect.resect needs float64, but JAX's 64-bit mode is off: call jaxresect.configure()
    (or jax.config.update("jax_enable_x64", True)) before the first JAX computation``.
    """
    if not x64_enabled():
        raise ValueError(
            f"{where} needs float64, but JAX's 64-bit mode is off: call jaxresect.configure() "
            f"(or jax.config.update(\"jax_enable_x64\", True)) before the first JAX computation")


def float_dtype():
    """The floating dtype JAX computes in by default: float64 when 64-bit mode is on."""
    import jax.numpy as jnp

    return jnp.float64 if x64_enabled() else jnp.float32
