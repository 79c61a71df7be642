"""``jaxresect info``: versions, devices, dtype, and the status codes."""

from __future__ import annotations

import platform


def register(sub):
    p = sub.add_parser("info", help="show versions, JAX devices and the status codes")
    p.set_defaults(func=run)


def run(args) -> int:
    import cv2
    import equinox
    import jax
    import lineax
    import optimistix

    from .. import __version__
    from .._config import float_dtype
    from ..status import Status

    print(f"jaxresect {__version__}  python {platform.python_version()}  "
          f"jax {jax.__version__}  optimistix {optimistix.__version__}  "
          f"equinox {equinox.__version__}  lineax {lineax.__version__}  opencv {cv2.__version__}")
    print(f"devices: {', '.join(str(d) for d in jax.devices())}   "
          f"default float: {float_dtype().__name__}")
    print("status codes:")
    print(Status.describe())
    return 0
