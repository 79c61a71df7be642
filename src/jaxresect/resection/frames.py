"""Per-frame kernels over a video's frames (the whole-video solve's stages and its report).

The frames a stage needs are gathered on the host, cut into chunks of a few fixed sizes (so one
compiled kernel serves every video length), handed to the devices round-robin, and the results
scattered back into host buffers: a stage that only a few frames need (the second candidate, a
straggler's further steps) costs only those frames, and the working memory does not grow with
the video's length.  Inside a trace (``jit``/``grad``/``vmap``: the report of a traced
:func:`jaxresect.resect`, the eccentricity's bias) a kernel runs ``vmap``-ed over every frame.

Each frame's computation is independent of the others under ``vmap``, so the answer per frame
does not depend on the chunks.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .._runtime import compile as _compile
from .._runtime import exported as _exported

__all__ = ["Frames", "batched", "chunk_sizes", "devices_of"]


def chunk_sizes(n: int, chunk: int, small: int = 32, tiny: int | None = None) -> list[int]:
    """Padded chunk sizes for ``n`` frames: one ``small`` chunk when ``n <= small``, else chunks
    of ``chunk`` (two compiled shapes in all); with ``tiny``, one ``tiny`` chunk when
    ``n <= tiny`` (a third shape, for a costly kernel that a handful of frames need)."""
    if n <= 0:
        return []
    if tiny is not None and n <= min(tiny, small):
        return [min(tiny, small)]
    if n <= small:
        return [small]
    return [chunk] * (-(-n // chunk))


def _run(rows):
    """``rows`` (ascending frame indices) as a slice when they are a run of frames (an index
    or an assignment through it then views memory, or copies it whole), else as they are."""
    if rows.size and rows[-1] - rows[0] == rows.size - 1:
        return slice(int(rows[0]), int(rows[-1]) + 1)
    return rows


def devices_of(devices, default=None) -> list:
    """The argument ``devices`` as a list of JAX devices (``default``, else every local
    device, when it is None), or a one-line error naming it."""
    if devices is None:
        devices = jax.local_devices() if default is None else default
    try:
        devices = list(devices)
    except TypeError:
        raise ValueError(f"argument 'devices': expected a list of JAX devices, got "
                         f"{devices!r}") from None
    if not devices:
        raise ValueError("argument 'devices': no device given")
    bad = [d for d in devices if not isinstance(d, jax.Device)]
    if bad:
        raise ValueError(f"argument 'devices': expected JAX devices, got {bad[0]!r}")
    return devices


_prepared: dict = {}
"""The kernels :meth:`Frames.ahead` has prepared in this process: (configuration, layout) ->
the export key of their program."""


class Frames:
    """Per-frame arrays of one video (leading axis: frames) and how to run kernels over them.

    ``data`` is one pytree of per-frame arrays (an equinox Module of the frames' inputs, say,
    ``None`` fields allowed), a kernel's second argument; ``shared`` a pytree passed whole to
    every call (camera constants, shared target coordinates).
    """

    SPREAD = 16
    """With ``join_when_ready``, a stage of fewer chunks than this (4,096 frames at 256 a
    chunk) starts no compilation for the devices after the first: loading a kernel's program
    for another device costs 0.1-0.2 s from the persistent cache and seconds without it, more
    than a second device saves on a shorter stage (a program that is ready is used, whatever
    the stage's length)."""

    def __init__(self, data, shared, *, traced: bool = False, devices=None, chunk: int = 256,
                 join_when_ready: bool = False):
        leaves = jax.tree_util.tree_leaves(data)
        if not leaves:
            raise ValueError("Frames: the per-frame data holds no array")
        self.data = data
        self.shared = shared
        self.traced = traced
        self.n = leaves[0].shape[0]
        self.devices = devices_of(devices, default=jax.local_devices()[:1])
        self.chunk = max(int(chunk), 1)
        self.small = min(32, self.chunk)
        self.join_when_ready = join_when_ready and len(self.devices) > 1
        self._shared_on = {}
        self._shared_flat = {}
        self.xp = jnp if traced else np

    # ------------------------------------------------------------------ helpers
    def _shared(self, dev):
        if dev not in self._shared_on:
            self._shared_on[dev] = jax.device_put(self.shared, dev)
        return self._shared_on[dev]

    def _shared_leaves(self, dev) -> list:
        if dev not in self._shared_flat:
            self._shared_flat[dev] = jax.tree_util.tree_leaves(self._shared(dev))
        return self._shared_flat[dev]

    def where(self, mask, new, old):
        """Per frame: ``new`` where ``mask`` else ``old`` (pytrees of per-frame arrays)."""
        xp = self.xp

        def pick(a, b):
            m = mask.reshape(mask.shape + (1,) * (a.ndim - 1))
            return xp.where(m, a, b)
        return jax.tree_util.tree_map(pick, new, old)

    def apply(self, kernel: Callable, mask, default, *extra, progress=None,
              tiny: int | None = None):
        """``kernel(shared, data, *extra)`` for the frames where ``mask`` (a jitted,
        ``vmap``-ed function of a batch of them); ``default`` (a pytree of per-frame arrays)
        elsewhere.  ``extra`` are further per-frame arrays (pytrees) aligned with the frames.
        ``tiny``: eagerly, a chunk of this size serves a handful of frames (see
        :func:`chunk_sizes`).

        Eagerly the chunks go to the devices in turn.  With ``join_when_ready`` (the devices
        were not chosen by the caller) a device other than the first takes a chunk only once
        the kernel's saved program is compiled for it, which starts in the background at the
        first chunk it is offered in a stage of at least :attr:`SPREAD` chunks (from the
        persistent cache when it is there); until then, and without saved programs
        (:mod:`jaxresect._runtime.exported`), the first device takes it."""
        if self.traced:
            if mask is not None:
                raise ValueError("Frames.apply: a traced call runs a kernel over every frame")
            return kernel(self.shared, self.data, *extra)
        idx = np.arange(self.n) if mask is None else np.flatnonzero(np.asarray(mask))
        if default is None:
            result, out_def = None, None
        else:
            result, out_def = jax.tree_util.tree_flatten(default)
            result = [np.array(a, copy=True) for a in result]
        if idx.size == 0:
            return default if default is None else jax.tree_util.tree_unflatten(out_def, result)
        # the per-frame arguments as flat leaves, cut per chunk; a kernel bound to its statics
        # (``partial(batched_kernel, statics)``) runs its saved program, resolved once per chunk
        # size, on the shared arguments' leaves and the chunk's (~0.2 ms of Python a chunk less
        # than a call through the pytrees: the dispatching thread's CPU on the narrow 3D field
        # went from 7.6 to 5.2 us a frame)
        flat, data_def = jax.tree_util.tree_flatten((self.data, extra))
        flat = [np.asarray(a) for a in flat]
        bound = _bound(kernel)
        programs: dict = {}
        pending, start = [], 0
        sizes = chunk_sizes(idx.size, self.chunk, self.small, tiny)
        first = self.devices[0]
        for j, size in enumerate(sizes):
            sel = idx[start:start + size]
            if sel.size < size:
                rows = np.concatenate([sel, np.full(size - sel.size, sel[-1])])
            else:  # a run of frames (every frame's stage): views, not copies
                rows = _run(sel)
            dev = self.devices[j % len(self.devices)]
            other = self.join_when_ready and dev != first
            # NumPy arguments go straight into the jitted call, which runs on the device the
            # shared arrays are committed to (its C++ path copies them there in a third of the
            # time of a device_put of the same arrays)
            chunk = [a[rows] for a in flat]
            if bound is not None and size not in programs:
                data, more = jax.tree_util.tree_unflatten(data_def, chunk)
                leaves, treedef = jax.tree_util.tree_flatten((self._shared(first), data, *more))
                programs[size] = _exported.resolve(bound[0].name, bound[1], leaves, treedef,
                                                   bound[0].run, bound[0].out)
            program = programs.get(size)
            out = None
            if program is not None:
                out = _exported.run(program, self._shared_leaves(dev) + chunk,
                                    fallback=self._shared_leaves(first) + chunk if other else None,
                                    prepare=len(sizes) >= self.SPREAD)
                if out is not None and out_def is None:
                    out_def = jax.tree_util.tree_structure(_exported._rebuild(program.out, out))
            if out is None:
                data, more = jax.tree_util.tree_unflatten(data_def, chunk)
                if other:
                    tree = kernel(self._shared(dev), data, *more, fallback=self._shared(first),
                                  prepare=len(sizes) >= self.SPREAD)
                else:
                    tree = kernel(self._shared(dev), data, *more)
                out, tree_def = jax.tree_util.tree_flatten(tree)
                out_def = tree_def if out_def is None else out_def
            pending.append((start, sel.size, out))
            start += sel.size
        for start, m, out in pending:
            out = [np.asarray(a)[:m] for a in out]
            if result is None:
                result = [np.zeros((self.n,) + a.shape[1:], a.dtype) for a in out]
            rows = _run(idx[start:start + m])
            for dst, src in zip(result, out):
                dst[rows] = src
            if progress is not None:
                progress(start + m, idx.size)
        return jax.tree_util.tree_unflatten(out_def, result)

    def ahead(self, kernel: _Batched, statics, *extra) -> None:
        """Eagerly, prepare ``kernel``'s program for the first batch of a later
        ``apply(partial(kernel, statics), ...)`` over (about) every frame: ``extra`` are the
        per-frame arguments' shapes and dtypes (``jax.ShapeDtypeStruct`` pytrees with a leading
        frame axis).  Its tracing happens now and its compilation in the background
        (:func:`jaxresect._runtime.exported.ahead`); nothing is computed.  Traced, nothing
        happens."""
        if self.traced:
            return
        size = chunk_sizes(self.n, self.chunk, self.small)[0]
        dev = self.devices[0]
        # once per configuration and layout while its program is known: the specs and the
        # export key cost ~7 ms a call of jr.resect
        layout = tuple((tuple(a.shape[1:]), str(a.dtype))
                       for a in jax.tree_util.tree_leaves((self.data, extra)))
        try:
            seen = (kernel.name, statics, size, dev, layout,
                    jax.tree_util.tree_structure((self.data, extra)))
            hash(seen)
        except TypeError:  # statics that cannot be hashed: prepare every time
            seen = None
        if seen is not None and _prepared.get(seen) in _exported._memory:
            return
        sharding = jax.sharding.SingleDeviceSharding(dev)

        def spec(a):
            return jax.ShapeDtypeStruct((size,) + tuple(a.shape[1:]), a.dtype,
                                        sharding=sharding)
        data, extra = jax.tree_util.tree_map(spec, (self.data, extra))
        key = kernel.ahead(statics, self._shared(dev), data, *extra)
        if seen is not None and key is not None:
            if len(_prepared) > 256:
                _prepared.clear()
            _prepared[seen] = key


class _Batched:
    """A per-frame kernel over a batch of frames: see :func:`batched`."""

    def __init__(self, fn: Callable, out):
        self.fn, self.out = fn, out
        self.name = f"{fn.__module__}.{fn.__qualname__}"

        @_compile.filter_jit
        def run(statics, shared, *per_frame):
            # ``None`` (an empty pytree) needs no axis; anything else is mapped over its first
            return jax.vmap(lambda *a: fn(statics, shared, *a))(*per_frame)
        self.run = run

    def __call__(self, statics, shared, *per_frame, fallback=None, prepare=True):
        """The kernel on a batch; ``fallback``: ``shared`` on the default device, which runs the
        batch while the program for ``shared``'s device is not ready (``prepare``: start
        compiling it; :func:`jaxresect._runtime.exported.call`), or always, when there is no saved
        program."""
        leaves, treedef = jax.tree_util.tree_flatten((shared,) + per_frame)
        spare = None if fallback is None else jax.tree_util.tree_leaves((fallback,) + per_frame)
        result = _exported.call(self.name, statics, leaves, treedef, self.run, self.out,
                                fallback=spare, prepare=prepare)
        if result is None:
            return self.run(statics, shared if fallback is None else fallback, *per_frame)
        return result

    def ahead(self, statics, shared, *per_frame_specs):
        """Prepare the program of a later call with arguments shaped like these
        (``per_frame_specs``: ``jax.ShapeDtypeStruct``s or ``None``; see
        :func:`jaxresect._runtime.exported.ahead`)."""
        leaves, treedef = jax.tree_util.tree_flatten((shared,) + per_frame_specs)
        return _exported.ahead(self.name, statics, leaves, treedef, self.run, self.out)


def _bound(kernel):
    """``(batched kernel, statics)`` of ``functools.partial(batched_kernel, statics)`` (how the
    resection binds its kernels), else ``None``."""
    if (isinstance(kernel, functools.partial) and isinstance(kernel.func, _Batched)
            and len(kernel.args) == 1 and not kernel.keywords
            and kernel.func.out != _exported.PLAIN):
        return kernel.func, kernel.args[0]
    return None


def batched(fn: Callable, out=None) -> _Batched:
    """``fn(statics, shared, *per_frame)`` -> a jitted function of a batch of frames
    (``vmap`` over the per-frame arguments -- pytrees, ``None`` fields passed through).

    ``out`` is the type of its output (an equinox Module of arrays, ``tuple``, or ``None`` for
    one array): with concrete arguments and the compilation cache on, the batch's program is
    then kept on disk between processes (:mod:`jaxresect._runtime.exported`), so a later run does
    not
    trace it again, and :meth:`Frames.ahead` can prepare it before it is needed."""
    return _Batched(fn, out)
