"""How jaxresect's programs are compiled: ``jit`` and ``filter_jit`` with XLA compile options.

A first run of a one-minute job is mostly XLA compiling the whole-video solve's few large
programs (the closed-form starts, Levenberg-Marquardt, the report; issue 14).  On the CPU,
XLA's newer "fusion emitters" take a half again as long to compile these programs as its
classic emitters, and the programs run no faster (experiments/results/time_to_result.md: the
four kernels of the one-minute job compile in 10.9-12.5 s against 13.3-18.6 s; compiled both
ways in one process, they run in 0.84-1.03 of the time).  So every program jaxresect jits is
compiled with ``xla_cpu_use_fusion_emitters=False`` (it is a CPU option: other backends ignore
it).

The option is passed per program (``jax.jit(..., compiler_options=)``), not through
``XLA_FLAGS``: importing or calling jaxresect changes nothing global, and a jaxlib that no
longer knows the option is found by one probe compile (the first time a program is built) and
then gets no option at all, rather than an abort at start-up.  JAX takes the option on a
top-level ``jit`` only, so the programs ``jax.grad`` builds from these get XLA's defaults;
:func:`jaxresect.configure`, which sets JAX up for a program, asks for the classic emitters
process-wide as well (:mod:`jaxresect._runtime.config`, ``quick_compile``).
``JAXRESECT_QUICK_COMPILE=0`` turns both off (XLA's defaults).  The persistent compilation
cache keys executables by their options, so the two settings never share an entry.

The decorators build the jitted function at its first call (the probe needs JAX's backend,
which importing jaxresect never starts).  The option itself and its switch are
:mod:`jaxresect._runtime.config`'s (:data:`~jaxresect._runtime.config.QUICK`), which sets it
process-wide too.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax

from .config import QUICK, requested
from .decisions import all_known

__all__ = ["filter_jit", "jit", "jit_options", "options", "QUICK"]

_probed: list = []


def options() -> dict | None:
    """The compile options jaxresect's programs use, or ``None`` (XLA's defaults)."""
    if not requested():
        return None
    if not _probed:
        opts = dict(QUICK)
        try:
            jax.jit(lambda x: x + 1, compiler_options=opts).lower(1.0).compile()
        except Exception:  # this jaxlib does not know the option: its defaults
            opts = None
        _probed.append(opts)
    return None if _probed[0] is None else dict(_probed[0])


def _as_kwargs(opts: dict | None) -> dict:
    return {} if opts is None else {"compiler_options": opts}


def jit_options() -> dict:
    """``jax.jit``'s keyword arguments for :func:`options` (``{}``: XLA's defaults), for a
    program jitted at the top level by hand."""
    return _as_kwargs(options())


class _Lazy:
    """A jitted function built at its first call: with :func:`options` where it is called at
    the top level, without them inside another trace (JAX accepts compile options on a
    top-level ``jit`` only; the outer program's options then apply to it)."""

    def __init__(self, build, fun):
        self._build = build
        self._fun = fun
        self._top = self._nested = None
        functools.update_wrapper(self, fun)

    def __call__(self, *args, **kwargs):
        if self._nested is None:
            self._nested = self._build(self._fun, None)
            opts = options()
            self._top = self._nested if opts is None else self._build(self._fun, opts)
        if self._top is self._nested or not all_known((args, kwargs)):
            return self._nested(*args, **kwargs)
        try:
            return self._top(*args, **kwargs)
        except ValueError as e:  # concrete arguments, but called inside another trace
            if "compiler_options" not in str(e):
                raise
            return self._nested(*args, **kwargs)


def jit(fun=None, **kwargs):
    """``jax.jit(fun, **kwargs)`` compiled with :func:`options` (usable as a decorator, with
    or without arguments)."""
    if fun is None:
        return functools.partial(jit, **kwargs)

    def build(f, opts):
        return jax.jit(f, **kwargs, **_as_kwargs(opts))
    return _Lazy(build, fun)


def filter_jit(fun=None, **kwargs):
    """``equinox.filter_jit(fun, **kwargs)`` compiled with :func:`options`."""
    if fun is None:
        return functools.partial(filter_jit, **kwargs)

    def build(f, opts):
        return eqx.filter_jit(f, **kwargs, **_as_kwargs(opts))
    return _Lazy(build, fun)
