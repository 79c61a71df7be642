"""``jaxresect info``: versions, the status codes, then JAX's devices and dtype.

The versions come from the installed packages' metadata and the status codes from
:mod:`jaxresect.status`, so they are printed before JAX is imported; the last line (devices and
the default float) needs JAX, configured as every other command configures it.
"""

from __future__ import annotations

import platform

_PACKAGES = ("jax", "jaxlib", "optimistix", "equinox", "lineax", "opencv-python-headless",
             "opencv-python", "opencv-contrib-python", "numpy")


def register(sub):
    p = sub.add_parser("info", help="show versions, the status codes and JAX's devices")
    p.add_argument("--no-devices", action="store_true",
                   help="do not start JAX to list its devices")
    p.set_defaults(func=run)


def _versions() -> str:
    from importlib import metadata

    parts = []
    for name in _PACKAGES:
        try:
            parts.append(f"{name.removesuffix('-python-headless').removesuffix('-python')} "
                         f"{metadata.version(name)}")
        except metadata.PackageNotFoundError:
            continue
    return "  ".join(parts)


def run(args) -> int:
    from .. import __version__
    from ..status import Status

    print(f"jaxresect {__version__}  python {platform.python_version()}  {_versions()}")
    print("status codes:")
    print(Status.describe(), flush=True)
    if args.no_devices:
        return 0
    from .._runtime.config import configure

    config = configure()
    import jax

    cache = config.cache_dir or "off"
    print(f"devices: {', '.join(str(d) for d in jax.devices())}   default float: "
          f"{'float64' if config.x64 else 'float32'}   compilation cache: {cache}   "
          f"quick compile: {'on' if config.quick_compile else 'off'}")
    return 0
