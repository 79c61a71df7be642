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
  the solver's traced programs are kept too (``jax.export``, :mod:`jaxresect._runtime.exported`),
  so a
  later run neither traces nor compiles them (``JAXRESECT_EXPORT=0`` turns that off).

* **Quick compiles** (``quick_compile``).  jaxresect compiles its own programs with XLA's classic
  CPU emitters (:mod:`jaxresect._runtime.compile`), but JAX accepts compile options on a top-level
  ``jit``
  only, so the programs that ``jax.grad`` or a user's ``jax.jit`` build from jaxresect's get XLA's
  defaults.  :func:`configure` therefore asks for the classic emitters process-wide
  (``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false``), which shortens a first gradient: on the
  2-core VM (2026-12-24), the gradient of the last frame's heave through ``jr.resect`` on 3
  frames took 18.7 s against 30.9 s, and through ``jr.smooth`` on 100 frames 48.6 s against
  63.1 s, agreeing to 1e-14.  ``XLA_FLAGS`` is read when JAX's backend starts, so this only
  works before the first JAX computation, and a flag that ``XLA_FLAGS`` already names is left as
  it is.  XLA ends the process on a flag its jaxlib does not know, so the flag is first tried in
  a short-lived interpreter (1.8 s), once per jaxlib version: the answer is kept in
  ``<cache>-flags``, so this needs the cache on (without it, XLA's defaults, and no trial run
  at every start); a jaxlib without the flag keeps its defaults.

Environment variables override the arguments, so that a command-line run can be steered:
``JAXRESECT_X64=0`` leaves JAX's 64-bit setting alone, ``JAXRESECT_CPU_DEVICES=N`` chooses N CPU
devices (1: leave JAX's default), ``JAXRESECT_CACHE=0`` disables the cache,
``JAXRESECT_CACHE_DIR`` moves it and ``JAXRESECT_QUICK_COMPILE=0`` keeps XLA's compile defaults
(for jaxresect's own programs too).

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
        quick_compile: ``XLA_FLAGS`` asks for XLA's classic CPU emitters (set here, or before).
    """

    x64: bool
    cpu_devices: int | None
    cache_dir: str | None
    quick_compile: bool = False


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


QUICK = (("xla_cpu_use_fusion_emitters", False),)
"""The compile options asked for (name, value)."""


def requested() -> bool:
    """Quick compiles are asked for: ``JAXRESECT_QUICK_COMPILE`` is not ``0`` / ``false`` /
    ``no`` / ``off`` (read here, for these programs, and by :func:`jaxresect.configure` for the
    process)."""
    return os.environ.get("JAXRESECT_QUICK_COMPILE", "1").strip().lower() not in (
        "0", "false", "no", "off")


QUICK_FLAG = " ".join(f"--{name}={str(value).lower()}" for name, value in QUICK)
"""The ``XLA_FLAGS`` entry of a quick compile: the option jaxresect's own programs are compiled
with (:data:`QUICK`), process-wide."""


def _flag_works(flag: str, known: Path | None) -> bool:
    """Whether a fresh interpreter with ``flag`` added to ``XLA_FLAGS`` compiles and runs a
    program; the answer is kept in the file ``known`` (per jaxlib version and flag) when given."""
    import subprocess

    if known is not None:
        try:
            return known.read_text().strip() == "1"
        except OSError:
            pass
    code = "import jax; jax.jit(lambda x: x + 1)(1.0).block_until_ready()"
    # on the CPU alone: XLA reads its flags whichever backend starts, and an accelerator's
    # start-up (and its memory) is not needed for the trial
    env = dict(os.environ, XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " " + flag).strip(),
               JAX_PLATFORMS="cpu")
    try:
        ok = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                            timeout=120).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False
    if known is not None:
        try:
            known.parent.mkdir(parents=True, exist_ok=True)
            part = known.with_name(f"{known.name}.{os.getpid()}.part")
            part.write_text("1" if ok else "0")
            os.replace(part, known)
        except OSError:
            pass
    return ok


def _configure_quick_compile(quick: bool, cache_dir: str | None) -> bool:
    name = QUICK_FLAG.split("=")[0]
    current = os.environ.get("XLA_FLAGS", "")
    if name in current:  # chosen before (by the user, or an earlier configure)
        return QUICK_FLAG in current
    if not quick or not requested():
        return False
    try:
        from jax._src import xla_bridge

        started = xla_bridge.backends_are_initialized()
    except (ImportError, AttributeError):  # a JAX that moved it: assume not yet
        started = False
    if started:  # too late: XLA read its flags at start-up
        return False
    if cache_dir is None:  # nowhere to keep the trial's answer: no trial at every start
        return False
    import jaxlib

    tag = "".join(c if c.isalnum() or c in "._-" else "_" for c in
                  f"jaxlib-{jaxlib.__version__}{QUICK_FLAG}")
    if not _flag_works(QUICK_FLAG, Path(f"{cache_dir}-flags") / tag):
        return False
    os.environ["XLA_FLAGS"] = (current + " " + QUICK_FLAG).strip()
    return True


def configure(x64: bool = True, cpu_devices: int | None = None,
              cache: bool | str | os.PathLike = True,
              quick_compile: bool = True) -> Configuration:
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
        quick_compile: ask XLA for its classic CPU emitters process-wide (``XLA_FLAGS``), so
            that the programs ``jax.grad`` builds compile as quickly as jaxresect's own; only
            before JAX's backend has started, and with the cache on.

    Returns:
        a :class:`Configuration` saying what is in effect.

    Environment variables override the arguments: ``JAXRESECT_X64=0``,
    ``JAXRESECT_CPU_DEVICES=N``, ``JAXRESECT_CACHE=0``, ``JAXRESECT_CACHE_DIR=PATH``,
    ``JAXRESECT_QUICK_COMPILE=0``.
    """
    import jax

    if x64 and (_env("JAXRESECT_X64") or "1").lower() not in _OFF:
        jax.config.update("jax_enable_x64", True)
    devices = _configure_cpu_devices(jax, cpu_devices)
    cache_dir = _configure_cache(jax, cache)
    quick = _configure_quick_compile(quick_compile, cache_dir)
    return Configuration(x64=bool(jax.config.jax_enable_x64), cpu_devices=devices,
                         cache_dir=cache_dir, quick_compile=quick)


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
