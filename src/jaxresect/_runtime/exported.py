"""Traced kernels kept on disk with ``jax.export``, so that a later process does not trace them.

JAX's persistent compilation cache (:func:`jaxresect.configure`) saves the XLA compilation
only.  Every new process still traces and lowers each kernel of the whole-video solve (the
closed-form candidates, Levenberg-Marquardt, the report) before it can look the executable up,
and on a one-minute video that is most of the run (issue 14).  This module serialises each
kernel's lowered program (:func:`jax.export.export`) the first time it is traced, beside the
compilation cache, and a later process deserialises it instead of tracing: the program is the
same, and the persistent cache then supplies its executable.

An entry is keyed by the kernel, its static configuration, the shapes and dtypes of its
arguments, the platform, the versions of jax, jaxlib, equinox, lineax and optimistix, and a
hash of jaxresect's own source, so a changed solver never reuses an old program.  It is used
only while the compilation cache is on (the CLI's :func:`~jaxresect.configure`; off under
``JAXRESECT_CACHE=0``, or with ``JAXRESECT_EXPORT=0``), only for concrete inputs (traced calls
go through ``jit`` as before), and only for kernels whose output is an equinox Module of
arrays, a tuple of arrays or one array -- or, through :func:`kept_filtered`, an
``equinox.filter_jit`` function (the smoother's) whose output is plain dicts, tuples and lists
of arrays.  Anything unexpected (a corrupt or unreadable file, a failed export, a static
argument without a stable text) falls back to tracing, silently: the answer is the same either
way.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import NamedTuple

import equinox
import equinox as eqx
import jax
import jax.numpy as jnp
import jaxlib
import lineax
import numpy as np
import optimistix

from . import compile as _compile
from .decisions import all_known

__all__ = ["call", "kept", "kept_filtered"]

_OFF = ("0", "false", "no", "off")
PLAIN = "plain"
"""``out`` for an output of plain containers (dicts, tuples, lists) of arrays: jax.export
keeps its structure itself."""
_memory: dict[str, object] = {}
_source: list[str] = []


_folders: dict = {}


def _folder() -> Path | None:
    """``<compilation cache>-exports``, or ``None`` (no cache, or ``JAXRESECT_EXPORT=0``); by
    the setting's text (a ``Path`` costs ~20 us, and every chunk's call asks)."""
    setting = (os.environ.get("JAXRESECT_EXPORT", "1"), jax.config.jax_compilation_cache_dir)
    known = _folders.get(setting, False)
    if known is not False:
        return known
    if setting[0].lower() in _OFF or not setting[1]:
        path = None
    else:
        path = Path(str(setting[1]).rstrip("/\\") + "-exports")
    _folders[setting] = path
    return path


def _source_hash() -> str:
    """jaxresect's source and the versions of the libraries that shape its programs."""
    if not _source:
        h = hashlib.sha256()
        for lib in (jax, jaxlib, equinox, lineax, optimistix):
            h.update(f"{lib.__name__}={getattr(lib, '__version__', '?')};".encode())
        root = Path(__file__).parent.parent
        for path in source_files():
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
        _source.append(h.hexdigest())
    return _source[0]


def source_files() -> list[Path]:
    """Every module of the package (what a kept program's key hashes)."""
    return sorted(Path(__file__).parent.parent.rglob("*.py"))


def _static_repr(x) -> str:
    """A deterministic text of a static configuration (dataclasses and equinox Modules by
    their fields)."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        inner = ", ".join(f"{f.name}={_static_repr(getattr(x, f.name))}"
                          for f in dataclasses.fields(x))
        return f"{type(x).__qualname__}({inner})"
    if isinstance(x, (tuple, list)):
        return "(" + ", ".join(_static_repr(v) for v in x) + ")"
    return repr(x)


def _sharding_text(a) -> str:
    """How an argument is laid out over devices, where it matters to the program: the mesh
    and partition of a sharded one (one device: nothing, so that a kernel's calls on either
    device share an entry)."""
    sh = getattr(a, "sharding", None)
    if isinstance(sh, jax.sharding.NamedSharding):
        return f"{dict(sh.mesh.shape)}{sh.spec}"
    return ""


_trees: dict = {}


def _rebuild(out, leaves):
    """The kernel's output from its flat leaves: ``out`` is the output's type (a Module is
    built once through its ``__init__``, then from its tree structure: ~0.5 ms a call less)."""
    if out is None:
        return leaves[0]
    if out is tuple:
        return tuple(leaves)
    tree = _trees.get((out, len(leaves)))
    if tree is None:
        built = out(*leaves)
        _trees[(out, len(leaves))] = jax.tree_util.tree_structure(built)
        return built
    return tree.unflatten(leaves)


_keys: dict = {}


def _devices(leaves) -> set:
    """The devices of the JAX arrays among ``leaves`` (NumPy ones go to the default device)."""
    for a in leaves:
        sh = getattr(a, "sharding", None)
        if sh is not None:
            return sh.device_set
    return {jax.local_devices()[0]} if leaves else set()


def _key(name: str, statics, leaves: list, treedef) -> str | None:
    """The entry's key for arguments ``leaves`` (arrays or ``jax.ShapeDtypeStruct``s with a
    sharding), or ``None`` when there is none that lasts past this process.

    Remembered for the same statics object (by identity: two equal configurations may still
    differ in type), the arguments' structure and their shapes, dtypes and layouts: the texts
    and hash cost ~1 ms a call, and the whole-video solve calls each kernel once per 256-frame
    chunk with one statics object."""
    devices = _devices(leaves)
    if leaves and not devices:
        # seen in several benchmark runs on 2026-12-21, then not reproduced: an input whose
        # sharding named no device; the caller then runs its plain jit, as for traced inputs
        return None
    platform = next(iter(devices)).platform if leaves else "cpu"
    layout = tuple((a.shape, a.dtype, getattr(a, "weak_type", False), _sharding_text(a))
                   for a in leaves)
    memo = (name, id(statics), treedef, layout, platform)
    known = _keys.get(memo)
    if known is not None and known[0] is statics:
        return known[1]
    key = _fresh_key(name, statics, layout, treedef, platform)
    if len(_keys) > 512:  # the statics it holds stay alive: keep the memo small
        _keys.clear()
    _keys[memo] = (statics, key)
    return key


_texts: dict = {}


def _fresh_key(name, statics, layout, treedef, platform) -> str | None:
    text = _static_repr(statics)
    if " at 0x" in text:  # an object known by its address: no key that lasts past this process
        return None
    # a configuration met again in a later call (a new statics object of the same text)
    memo = (name, text, treedef, layout, platform)
    known = _texts.get(memo)
    if known is not None:
        return known
    avals = ";".join(f"{shape}:{dtype}:{int(weak)}{sharding}"
                     for shape, dtype, weak, sharding in layout)
    key = hashlib.sha256("|".join((
        _source_hash(), name, text, str(treedef), avals, platform)).encode()
    ).hexdigest()[:40]
    if len(_texts) > 512:
        _texts.clear()
    _texts[memo] = key
    return key


def _program(folder: Path, key: str, statics, leaves, treedef, traced_fn, out):
    """The entry's jitted program (read back, else traced and saved), or ``False``."""
    exp = _memory.get(key)
    if exp is None:
        exp = _load(folder / f"{key}.bin")
        if exp is None:
            exp = _export(folder / f"{key}.bin", statics, leaves, treedef, traced_fn, out)
        # one jit of the call, kept: its lowering and executable are then cached in memory
        # like any jitted function's (Exported.call alone looks them up again every call)
        if exp is not None:
            _exports[key] = exp
        exp = False if exp is None else jax.jit(exp.call, **_compile.jit_options())
        _memory[key] = exp
    return exp


_exports: dict = {}
"""key -> the entry's ``jax.export.Exported`` (for :func:`_on_device`)."""
_placed: dict = {}
"""(key, device) -> the future of the entry's program compiled for a device other than the
default one, in the background (:func:`call`'s ``fallback``)."""


def _on_device(key: str, leaves: list, device, prepare: bool):
    """The entry's program compiled for ``device`` once that is done, else ``None``; with
    ``prepare``, the first ask starts its compilation in the background (from the persistent
    cache when it is there: 0.1-0.2 s for a kernel of the whole-video solve)."""
    job = _placed.get((key, device))
    if job is False or (job is None and not prepare):
        return None
    if job is None:
        sharding = jax.sharding.SingleDeviceSharding(device)
        placed = jax.jit(_exports[key].call, in_shardings=sharding, out_shardings=sharding,
                         **_compile.jit_options())
        # compiled by a first call on a copy of these arguments (its answer is not used): later
        # calls then take jit's C++ path (a Compiled object's own call is Python, ~150 us a
        # chunk more)
        first = [np.array(a) if isinstance(a, np.ndarray) else a for a in leaves]

        def compile_for_device():
            jax.block_until_ready(placed(*first))
            return placed
        job = _placed[(key, device)] = _pool().submit(compile_for_device)
    if not job.done():
        return None
    try:
        return job.result()
    except Exception:  # that device cannot run it: the default device does
        return None


def wait() -> None:
    """Block until every compilation started in the background -- ahead of a call, or for a
    device that joins later (:func:`_on_device`) -- is done (a benchmark's warm figures are
    then the steady state a later run starts in)."""
    for job in [*_ahead.values(), *(j for j in _placed.values() if j is not False)]:
        job.exception()


def _pool():
    if not _workers:
        _workers.append(ThreadPoolExecutor(max_workers=2, thread_name_prefix="jaxresect-compile"))
    return _workers[0]


class Program(NamedTuple):
    """A kernel's saved program for one layout of its arguments (:func:`resolve`)."""

    key: str
    exp: object     # the jit of its Exported's call, on the default device
    out: object     # the output's type, as for :func:`call`




def _concrete(a) -> bool:
    """A NumPy array, or a JAX array that holds its data (no tracer)."""
    return isinstance(a, np.ndarray) or (isinstance(a, jax.Array) and all_known(a))


def resolve(name: str, statics, leaves: list, treedef, traced_fn, out) -> Program | None:
    """The saved program of ``traced_fn(statics, *tree_unflatten(treedef, leaves))`` (read back,
    else traced and saved), or ``None`` when there is none to use: no cache, a traced argument
    (jit, grad, vmap go through jit as before), a configuration without a lasting key, or a
    program that failed.  Calls with arguments of the same layout share it
    (:func:`run`)."""
    folder = _folder()
    # concrete arrays only (JAX's, or NumPy's, which go to the device of the committed ones
    # or the default device)
    if folder is None or not all(_concrete(a) for a in leaves):
        return None
    key = _key(name, statics, leaves, treedef)
    if key is None:
        return None
    exp = _program(folder, key, statics, leaves, treedef, traced_fn, out)
    return None if exp is False else Program(key, exp, out)


def run(program: Program, leaves: list, fallback=None, prepare: bool = True):
    """``program`` on ``leaves`` (laid out as when it was resolved): the output's flat leaves
    (its structure for ``PLAIN``), or ``None`` when it cannot run (the caller then traces).
    ``fallback`` and ``prepare`` as for :func:`call`."""
    key, exp = program.key, program.exp
    if _memory.get(key) is False:   # it failed in an earlier call
        return None
    if fallback is not None:
        device = next(iter(_devices(leaves)))
        placed = _on_device(key, leaves, device, prepare)
        if placed is not None:
            try:
                result = placed(*leaves)
                return result if program.out == PLAIN else list(result)
            except Exception:  # that device cannot run it after all: the default device does
                _placed[(key, device)] = False
        leaves = fallback
    compiling = _ahead.pop(key, None)
    if compiling is not None:  # compiled ahead (in the persistent cache once it is done)
        compiling.exception()
    try:
        result = exp(*leaves)
    except Exception:  # a program this jaxlib cannot run after all: trace (a real error recurs)
        _memory[key] = False
        return None
    return result if program.out == PLAIN else list(result)


def call(name: str, statics, leaves: list, treedef, traced_fn, out, fallback=None,
         prepare: bool = True):
    """``traced_fn(statics, *tree_unflatten(treedef, leaves))`` through a saved export, or
    ``None`` when there is none to use (the caller then traces as usual).

    ``out`` is the output's type (an equinox Module whose fields are arrays, ``tuple``, or
    ``None`` for one array).  ``fallback``: for ``leaves`` committed to a device other than the
    default one, the same arguments on the default device, which runs the call while the
    program for the other device is still compiling in the background (so a second device
    joins a long video's solve once its program is ready, and a first run compiles nothing
    in the foreground for it); the other device runs the call once it is ready.  Without
    ``prepare`` that compilation is not started by this call (one started before still
    counts).  :func:`resolve` and :func:`run` are its two halves, for a caller that makes
    many calls of one layout."""
    program = resolve(name, statics, leaves, treedef, traced_fn, out)
    if program is None:
        return None
    result = run(program, leaves, fallback, prepare)
    if result is None or out == PLAIN:
        return result
    return _rebuild(out, result)


_ahead: dict = {}
_workers: list = []


def ahead(name: str, statics, specs: list, treedef, traced_fn, out) -> str | None:
    """Prepare the program of a later :func:`call` whose arguments look like ``specs``
    (``jax.ShapeDtypeStruct``s with their device's sharding): trace it (or read it back) now,
    and compile it in a background thread, so that its XLA compilation overlaps the tracing
    and compiling of the kernels needed before it.  The compiled executable lands in the
    persistent compilation cache, where the later call finds it (it waits for a compilation
    still under way).  A first run of a one-minute job compiles its three kernels side by side
    on two cores instead of one after the other.  Does nothing without the cache, for a key
    that is already known, or when anything goes wrong (the call then does what it always
    did).  Returns the program's key when it is known or prepared, else ``None``."""
    folder = _folder()
    if folder is None:
        return None
    try:
        key = _key(name, statics, specs, treedef)
        if key is None or key in _memory:
            return key
        exp = _program(folder, key, statics, specs, treedef, traced_fn, out)
        if exp is False:
            return None
        _ahead[key] = _pool().submit(lambda: exp.lower(*specs).compile())
        return key
    except Exception:
        return None


def kept(name: str, out):
    """Decorator: a jitted function of arrays (no static arguments) whose program is kept like
    the kernels' (``out`` its output's type, as for :func:`call`)."""
    def wrap(jitted):
        def run(*args):
            leaves, treedef = jax.tree_util.tree_flatten(args)
            arrays = [a if isinstance(a, jax.Array) else jnp.asarray(a) for a in leaves]
            result = call(name, None, arrays, treedef, lambda _, *a: jitted(*a), out)
            return jitted(*args) if result is None else result
        return run
    return wrap


def kept_filtered(name: str, out=None):
    """Decorator: an ``equinox.filter_jit`` function whose program is kept like the kernels'.
    As for ``filter_jit``, its arrays (JAX or NumPy) are traced and everything else is static
    (part of the key, by its text).  Its output is ``out``, an equinox Module whose fields are
    arrays or None (kept as the dict of its array fields, rebuilt on the way out), or, when
    ``out`` is None, plain dicts, tuples and lists of arrays."""

    def wrap(jitted):
        @functools.wraps(jitted)
        def run(*args, **kwargs):
            dyn, static = eqx.partition((args, kwargs), eqx.is_array)
            leaves, treedef = jax.tree_util.tree_flatten((dyn,))
            arrays = [a if isinstance(a, jax.Array) else jnp.asarray(a) for a in leaves]

            def traced(st, d):
                a, k = eqx.combine(d, st)
                result = jitted(*a, **k)
                if out is None:
                    return result
                return {f.name: getattr(result, f.name) for f in dataclasses.fields(result)
                        if getattr(result, f.name) is not None}
            result = call(name, static, arrays, treedef, traced, PLAIN)
            if result is None:
                return jitted(*args, **kwargs)
            return result if out is None else out(**result)
        return run
    return wrap


def _load(path: Path):
    try:
        blob = path.read_bytes()
    except OSError:
        return None
    try:
        return jax.export.deserialize(bytearray(blob))
    except Exception:  # a file from another version or a torn write: trace instead
        return None


def _export(path: Path, statics, leaves, treedef, traced_fn, out):
    traced_tree = []     # the output's structure, seen while the export traces

    def flat(*ls):
        result = traced_fn(statics, *jax.tree_util.tree_unflatten(treedef, ls))
        if out == PLAIN:  # jax.export keeps (and serialises) the structure itself
            return result
        leaves_out, tree = jax.tree_util.tree_flatten(result)
        traced_tree.append(tree)
        return tuple(leaves_out)

    try:
        specs = [jax.ShapeDtypeStruct(a.shape, a.dtype, weak_type=getattr(a, "weak_type", False),
                                      sharding=a.sharding if _sharding_text(a) else None)
                 for a in leaves]
        exp = jax.export.export(jax.jit(flat))(*specs)
        if out != PLAIN:
            # the output must come back as the kernel returns it
            probe = [np.zeros(a.shape, a.dtype) for a in exp.out_avals]
            if jax.tree_util.tree_structure(_rebuild(out, probe)) != traced_tree[-1]:
                return None
        blob = exp.serialize()
    except Exception:
        return None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_bytes(bytes(blob))
        os.replace(tmp, path)
    except OSError:
        pass  # no writable folder: this process still uses the export
    return exp
