"""The one JSON writer: valid JSON always, with ``null`` where a number is not finite.

Python's :mod:`json` writes ``NaN`` and ``Infinity``, which are not JSON (a browser, ``jq`` or a
strict reader refuses the file).  :func:`jsonable` turns a result into plain JSON values first:
NumPy and JAX scalars and arrays become numbers and lists, a non-finite float becomes ``None``,
a dataclass or an object with ``as_dict()`` becomes a dict, a path or anything else its string.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import os
from pathlib import Path

import numpy as np

from .fs import atomic_write_text

__all__ = ["dumps", "jsonable", "read_json", "read_json_object", "write_json"]


def jsonable(obj):
    """``obj`` as plain JSON values (dict, list, str, int, float, bool, None); NaN/inf -> None."""
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, enum.Enum):
        return jsonable(obj.value) if isinstance(obj, int) else str(obj.name)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "as_dict"):
        return jsonable(obj.as_dict())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return jsonable({f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)})
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if hasattr(obj, "__array__") and hasattr(obj, "shape"):  # NumPy and JAX arrays
        a = np.asarray(obj)
        return jsonable(a.item() if a.ndim == 0 else a.tolist())
    return str(obj)


def dumps(obj, indent: int | None = 2) -> str:
    """The JSON text of ``obj`` (see :func:`jsonable`), ending with a newline."""
    return json.dumps(jsonable(obj), indent=indent, allow_nan=False) + "\n"


def write_json(path: str | os.PathLike, obj, indent: int | None = 2) -> Path:
    """Write ``obj`` as JSON (see :func:`jsonable`) to ``path``, atomically."""
    return atomic_write_text(path, dumps(obj, indent=indent))


def read_json_object(path: str | os.PathLike, kind: str, required: tuple[str, ...] = ()) -> dict:
    """:func:`read_json` of a file that must hold a JSON object with the ``required`` keys."""
    doc = read_json(path, kind)
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(doc).__name__}")
    for key in required:
        if key not in doc:
            raise ValueError(f"{path}: key {key!r} is missing")
    return doc


def read_json(path: str | os.PathLike, kind: str = "JSON file") -> object:
    """The JSON document at ``path``; a one-line ``ValueError`` naming the file (and the line
    and column of a syntax error) otherwise."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(f"{path}: no such {kind}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read the {kind} ({type(e).__name__})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}, line {e.lineno}, column {e.colno}: not JSON ({e.msg})") \
            from None
    except RecursionError:
        raise ValueError(f"{path}: not a {kind}: nested too deeply") from None
