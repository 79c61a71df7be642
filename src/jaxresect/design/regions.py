"""Where targets may go: rectangles on the structure's faces, and the REGIONS.json file.

A region is the rectangle ``{origin + a u + b v : a, b in [0, 1]}`` in structure axes (metres),
optionally with the outward ``normal`` of the face it lies on: a target on it can then be
tracked only while the camera sees the face from the front, within ``max_view_angle`` of the
normal (see :class:`~jaxresect.design.LayoutOptions`).

REGIONS.json (``jaxresect design --optimise``)::

    {
      "regions": [                                  # required, at least one
        {"name": "hull_port",                       # optional (default "region<i>")
         "origin": [-2.5, 2.0, 0.55],               # a corner, m
         "u": [5.0, 0.0, 0.0], "v": [0.0, 0.0, -0.7],   # the two edges from it, m
         "normal": [0.0, 1.0, 0.0]}                 # optional: the face's outward normal
      ],
      "move": "all",            # ids of targets that may move, "all" (default) or "none"
      "add": 0,                 # new targets to place (ids N1, N2, ...), default 0
      "min_spacing": 0.25,      # m between any two targets (default 0.2)
      "edge_margin": 0.05,      # m from a region's edges (default 0)
      "margin_px": 20,          # px inside the image, in every expected pose (default 10)
      "max_view_angle": 75,     # deg from a region's normal (default 75; needs "normal")
      "criterion": {"kind": "max", "dofs": ["heave", "roll"]},   # default as shown
      "steps": 300,             # gradient steps (default 300)
      "grid": 12                # candidate cells along a region's longer edge (default 12)
    }

Every key except ``regions`` is optional; unknown keys are an error (a typo should not be
silently ignored).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .criterion import Criterion

__all__ = ["Region", "read_regions", "regions_from_scene", "region_grid"]


class Region(eqx.Module):
    """A rectangle ``origin + a u + b v`` (``a, b in [0, 1]``) where targets may be placed.

    Attributes:
        origin, u, v: ``(3,)`` a corner and the two edges from it (structure axes, m).
        normal: ``(3,)`` unit outward normal of the face, or zeros when not known (then the
            viewing-angle constraint does not apply).
        name: a label for tables and figures.
    """

    origin: Float[Array, 3]
    u: Float[Array, 3]
    v: Float[Array, 3]
    normal: Float[Array, 3]
    name: str = eqx.field(static=True, default="")

    def __init__(self, origin, u, v, normal=None, name: str = ""):
        o, uu, vv = (_vec3(x, k) for x, k in ((origin, "origin"), (u, "u"), (v, "v")))
        if np.linalg.norm(np.cross(uu, vv)) < 1e-9 * max(np.dot(uu, uu), np.dot(vv, vv), 1e-30):
            raise ValueError(f"region {name or ''!s}: edges 'u' and 'v' are parallel or zero")
        if normal is None:
            n = np.zeros(3)
        else:
            n = _vec3(normal, "normal")
            if np.linalg.norm(n) == 0:
                raise ValueError(f"region {name!s}: 'normal' is zero")
            n = n / np.linalg.norm(n)
        self.origin, self.u, self.v = jnp.asarray(o), jnp.asarray(uu), jnp.asarray(vv)
        self.normal = jnp.asarray(n)
        self.name = str(name)

    def point(self, ab: Float[Array, "*b 2"]) -> Float[Array, "*b 3"]:
        """Structure coordinates of region coordinates ``(a, b)``."""
        ab = jnp.asarray(ab)
        return self.origin + ab[..., :1] * self.u + ab[..., 1:2] * self.v

    def project(self, x: Float[Array, "*b 3"]) -> Float[Array, "*b 2"]:
        """Region coordinates ``(a, b)`` of the nearest point of the (unbounded) plane."""
        A = np.stack([np.asarray(self.u), np.asarray(self.v)], -1)      # (3, 2)
        ab, *_ = np.linalg.lstsq(A, (np.asarray(x) - np.asarray(self.origin)).reshape(-1, 3).T,
                                 rcond=None)
        return ab.T.reshape(np.shape(x)[:-1] + (2,))

    @property
    def size(self) -> tuple[float, float]:
        """Lengths of the edges ``|u|, |v|`` (m)."""
        return float(np.linalg.norm(self.u)), float(np.linalg.norm(self.v))

    @property
    def corners(self) -> np.ndarray:
        """``(4, 3)`` corners in order around the rectangle."""
        return np.asarray(self.point(jnp.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])))


def _vec3(x, name):
    try:
        a = np.asarray(x, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"argument {name!r}: expected three finite numbers, got {x!r}")
    return a


def region_grid(region: Region, resolution: int, edge_margin: float = 0.0) -> np.ndarray:
    """``(r_a * r_b, 2)`` region coordinates of a grid of cell centres, ``resolution`` cells
    along the longer edge (at least 2 along the shorter), ``edge_margin`` m from the edges."""
    lu, lv = region.size
    ra = max(2, int(round(resolution * lu / max(lu, lv))))
    rb = max(2, int(round(resolution * lv / max(lu, lv))))
    ma, mb = min(edge_margin / lu, 0.49), min(edge_margin / lv, 0.49)
    a = ma + (np.arange(ra) + 0.5) / ra * (1 - 2 * ma)
    b = mb + (np.arange(rb) + 0.5) / rb * (1 - 2 * mb)
    A, B = np.meshgrid(a, b, indexing="ij")
    return np.stack([A.ravel(), B.ravel()], -1)


_KEYS = {"regions", "move", "add", "min_spacing", "edge_margin", "margin_px", "max_view_angle",
         "criterion", "steps", "grid"}


def read_regions(path: str | os.PathLike) -> tuple[list[Region], dict]:
    """Read REGIONS.json (the schema in this module's docstring).

    Returns ``(regions, settings)`` where ``settings`` holds the other keys, checked.  Errors
    name the file and the key.
    """
    path = Path(path)
    if not path.exists():
        raise ValueError(f"{path}: regions file not found")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected a JSON object with a 'regions' list")
    unknown = sorted(set(doc) - _KEYS)
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {', '.join(map(repr, unknown))} (expected some "
                         f"of {', '.join(sorted(_KEYS))})")
    items = doc.get("regions")
    if not isinstance(items, list) or not items:
        raise ValueError(f"{path}: key 'regions': expected a non-empty list of rectangles")
    regions = []
    for i, item in enumerate(items):
        where = f"{path}: regions[{i}]"
        if not isinstance(item, dict):
            raise ValueError(f"{where}: expected an object with 'origin', 'u', 'v'")
        extra = sorted(set(item) - {"name", "origin", "u", "v", "normal"})
        if extra:
            raise ValueError(f"{where}: unknown key(s) {', '.join(map(repr, extra))}")
        missing = [k for k in ("origin", "u", "v") if k not in item]
        if missing:
            raise ValueError(f"{where}: missing key(s) {', '.join(map(repr, missing))}")
        try:
            regions.append(Region(item["origin"], item["u"], item["v"], item.get("normal"),
                                  str(item.get("name", f"region{i}"))))
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
    settings = {}
    move = doc.get("move", "all")
    if not (move in ("all", "none") or (isinstance(move, list) and
                                        all(isinstance(m, str) for m in move))):
        raise ValueError(f"{path}: key 'move': expected \"all\", \"none\" or a list of target ids")
    settings["move"] = move
    for key, kind, default, lo in (("add", int, 0, 0), ("min_spacing", float, 0.2, 0.0),
                                   ("edge_margin", float, 0.0, 0.0),
                                   ("margin_px", float, 10.0, 0.0),
                                   ("max_view_angle", float, 75.0, 0.0),
                                   ("steps", int, 300, 0), ("grid", int, 12, 1)):
        val = doc.get(key, default)
        ok = isinstance(val, (int, float)) and not isinstance(val, bool) and np.isfinite(val) \
            and val >= lo and (kind is float or float(val).is_integer())
        if key == "max_view_angle" and ok:
            ok = 0 < val <= 90
        if not ok:
            raise ValueError(f"{path}: key {key!r}: expected a{'n integer' if kind is int else ''}"
                             f" number >= {lo}{' and <= 90' if key == 'max_view_angle' else ''}, "
                             f"got {val!r}")
        settings[key] = kind(val)
    crit = doc.get("criterion", {})
    if not isinstance(crit, dict) or set(crit) - {"kind", "dofs", "power"}:
        raise ValueError(f"{path}: key 'criterion': expected an object with 'kind', 'dofs' and "
                         f"optionally 'power'")
    try:
        kw = {}
        if "kind" in crit:
            kw["kind"] = str(crit["kind"])
        if "dofs" in crit:
            kw["dofs"] = tuple(str(d) for d in crit["dofs"])
        if "power" in crit:
            kw["power"] = float(crit["power"])
        settings["criterion"] = Criterion(**kw)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path}: key 'criterion': {exc}") from None
    return regions, settings


def regions_from_scene(scene, names=None) -> list[Region]:
    """Regions from the faces of a :class:`jaxresect.synthetic.Scene` (all, or those named),
    with the faces' outward normals."""
    out = []
    for f in scene.faces:
        if names is None or f.name in names:
            out.append(Region(f.origin, f.u, f.v, f.normal, f.name))
    if not out:
        raise ValueError(f"argument 'names': no face of the scene is called any of {names!r}")
    return out
