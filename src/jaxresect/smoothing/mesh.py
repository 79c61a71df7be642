"""A whole record's frames on the devices (the smoother's): the padded frame count
(:func:`bucket`), the devices the frames are sharded over (a ``jax.sharding.Mesh`` on a
``"frames"`` axis, :func:`placement`), and a per-frame computation vmapped (and sharded) over
the frames (:func:`per_frame`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .._runtime.decisions import all_known
from ..resection.frames import devices_of

if TYPE_CHECKING:
    from .measurement import _Data

__all__ = ["bucket", "per_frame", "placement", "replicated", "shardings"]


def _vmap_frames(fn, data: _Data):
    pts_axis = None if data.shared_points else 0
    return jax.vmap(fn, in_axes=(0, pts_axis, 0, 0))


def shardings(mesh: Mesh):
    """``(frames, replicated)`` shardings of the mesh's ``"frames"`` axis."""
    return NamedSharding(mesh, PartitionSpec("frames")), NamedSharding(mesh, PartitionSpec())


def replicated(tree, mesh: Mesh | None):
    """Gather per-frame results onto every device of ``mesh`` (for the sequential scans and the
    sums over frames, which then run in the same order as on one device)."""
    if mesh is None:
        return tree
    _, rep = shardings(mesh)
    return jax.tree_util.tree_map(lambda a: jax.lax.with_sharding_constraint(a, rep), tree)


def per_frame(fn, data: _Data, mesh: Mesh | None, z, w, replicate: bool = True):
    """``fn(z_k, points_k, observed_k, w_k)`` vmapped over the frames.  With a ``mesh`` the
    frames are sharded over its devices (each device computes its own frames, no
    communication) and the outputs gathered afterwards (unless ``replicate`` is False)."""
    pts, obs = data.points, data.observed
    if mesh is not None:
        frames, _ = shardings(mesh)
        c = jax.lax.with_sharding_constraint
        z, obs, w = c(z, frames), c(obs, frames), c(w, frames)
        if not data.shared_points:
            pts = c(pts, frames)
    out = _vmap_frames(fn, data)(z, pts, obs, w)
    return replicated(out, mesh) if replicate else out


def bucket(F: int, n_dev: int = 1) -> int:
    """Padded frame count: a power of two from 64 up to 1024, then multiples of 1024 (calls of
    similar length share one compiled solver), rounded up to a multiple of the number of
    devices the frames are sharded over."""
    if F <= 1024:
        size = max(64, 1 << max(F - 1, 0).bit_length())
    else:
        size = -(-F // 1024) * 1024
    return -(-size // n_dev) * n_dev


def placement(devices):
    """``(mesh, put)`` for ``devices`` (default: all local devices): ``mesh`` is None for one
    device; ``put(a)`` places a per-frame array, sharded over the mesh's ``"frames"`` axis
    or committed to the one device."""
    devices = devices_of(devices)
    if len(devices) == 1:
        d = devices[0]
        if d == jax.local_devices()[0]:  # the default device: uncommitted, like resect's
            return None, jnp.asarray
        return None, (lambda a: jax.device_put(a, d))
    mesh = Mesh(np.array(devices), ("frames",))
    frames, _ = shardings(mesh)
    return mesh, (lambda a: jax.device_put(a, frames))


def on_one_device(tree):
    """``tree`` with every array that lies on several devices (an eager smooth's sharded
    record) gathered onto the first of them, so that a later call without a mesh (under
    ``grad``, its decisions through :func:`jax.pure_callback`) sees one device; traced
    leaves are left as they are."""
    def one(a):
        if isinstance(a, jax.Array) and all_known(a) and len(a.sharding.device_set) > 1:
            return jax.device_put(a, sorted(a.sharding.device_set, key=lambda d: d.id)[0])
        return a
    return jax.tree.map(one, tree)
