"""The frames layer: a video's observations checked once (:mod:`.observations`), per-frame
kernels run over some or all of its frames in chunks, eagerly or traced (:mod:`.kernels`, the
per-frame resection's), and a whole record padded to a bucket and sharded over the devices
(:mod:`.mesh`, the smoother's).  ``jr.resect`` and ``jr.smooth`` take their frames through it;
the design studies run ``jr.resect`` (Monte Carlo) or a plain ``vmap`` over a few poses."""

from .kernels import Frames, batched, chunk_sizes
from .mesh import bucket, devices_of, per_frame, placement, replicated, shardings
from .observations import CheckedObservations, check_observations

__all__ = ["Frames", "batched", "chunk_sizes", "bucket", "devices_of", "per_frame", "placement",
           "replicated", "shardings", "CheckedObservations", "check_observations"]
