"""Targets: CSV ``id,X,Y,Z`` (id is text; metres), with optional a-priori sigmas
(``sX,sY,sZ``) and circle geometry (``nX,nY,nZ,radius``)."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from ._csv import csv_number, csv_rows, unique_id
from .fs import atomic_write_text

SIGMA_COLUMNS = ("sX", "sY", "sZ")
"""Optional columns of a targets file: the survey's standard deviations of ``X, Y, Z`` (m)."""


CIRCLE_COLUMNS = ("nX", "nY", "nZ", "radius")
"""Optional columns of a targets file: a circular target's plane normal (structure
coordinates, either side, any length) and its radius (m), for the eccentricity correction
(:mod:`jaxresect.resection.eccentricity`).  All four columns or none; a row with the four
cells empty is a target that is not a circle."""


@dataclasses.dataclass(frozen=True)
class TargetCircles:
    """The circles of circular targets (:func:`read_target_circles`).

    Attributes:
        normals: ``(n, 3)`` unit normals of the target planes (structure coordinates; either
            side); NaN rows for targets that are not circles (points, coded patterns).
        radii: ``(n,)`` circle radii (m); NaN for targets that are not circles.
    """

    normals: np.ndarray
    radii: np.ndarray

    @property
    def known(self) -> np.ndarray:
        """``(n,)`` the targets whose circle is known."""
        return np.isfinite(self.radii) & np.all(np.isfinite(self.normals), -1)


def read_target_circles(path: str | os.PathLike):
    """The optional ``nX,nY,nZ,radius`` columns of a targets file as
    :class:`TargetCircles` (in the file's order, NaN rows for targets
    that are not circles), or ``None`` when the file has none.  One-line ``ValueError``
    naming the line and column: some of the columns without the others, a row with some of
    the four cells, a radius not positive, a zero normal."""
    path = Path(path)
    header, rows = csv_rows(path, ("id", "X", "Y", "Z"), "targets")
    have = [c for c in CIRCLE_COLUMNS if c in header]
    if not have:
        return None
    if len(have) < 4:
        missing = [c for c in CIRCLE_COLUMNS if c not in header]
        raise ValueError(f"{path}: column(s) {', '.join(have)} without {', '.join(missing)} "
                         "(a circular target's normal and radius are nX,nY,nZ,radius, all four "
                         "or none)")
    normals, radii = [], []
    for line, r in rows:
        cells = [r[c] for c in CIRCLE_COLUMNS]
        if not any(cells):
            normals.append([np.nan] * 3)
            radii.append(np.nan)
            continue
        empty = [c for c, v in zip(CIRCLE_COLUMNS, cells) if not v]
        if empty:
            raise ValueError(f"{path}, line {line}, column {empty[0]!r}: empty (give all of "
                             f"nX,nY,nZ,radius for a circular target, or none)")
        n = np.array([csv_number(path, line, c, r[c]) for c in CIRCLE_COLUMNS[:3]])
        rad = csv_number(path, line, "radius", r["radius"])
        if not rad > 0:
            raise ValueError(f"{path}, line {line}, column 'radius': {r['radius']!r} is not a "
                             f"positive radius in metres")
        if not np.linalg.norm(n) > 0:
            raise ValueError(f"{path}, line {line}, column 'nX': the normal (0, 0, 0) has no "
                             f"direction")
        normals.append(n / np.linalg.norm(n))
        radii.append(rad)
    return TargetCircles(normals=np.asarray(normals, float), radii=np.asarray(radii, float))


def read_targets(path: str | os.PathLike) -> tuple[list[str], np.ndarray]:
    """Read a targets file ``id,X,Y,Z[,sX,sY,sZ]``: returns ``(ids, XYZ (n, 3) metres)``."""
    ids, xyz, _ = _read_targets(Path(path))
    return ids, xyz


def read_surveyed_targets(path: str | os.PathLike):
    """:func:`read_targets` with the optional ``sX,sY,sZ`` columns: ``(ids, XYZ, sigmas)``,
    ``sigmas`` ``(n, 3)`` metres or ``None`` when the file has none.  All three or none; each
    value a finite number at least 0 (one-line ``ValueError`` naming the line and column)."""
    return _read_targets(Path(path))


def _read_targets(path: Path):
    header, rows = csv_rows(path, ("id", "X", "Y", "Z"), "targets")
    have = [c for c in SIGMA_COLUMNS if c in header]
    if have and len(have) < 3:
        missing = [c for c in SIGMA_COLUMNS if c not in header]
        raise ValueError(f"{path}: column(s) {', '.join(have)} without {', '.join(missing)} "
                         "(the survey's standard deviations are sX,sY,sZ, all three or none)")
    sig = []
    ids, pts, seen = [], [], {}
    for line, r in rows:
        tid = r["id"]
        ids.append(unique_id(path, line, tid, seen))
        pts.append([csv_number(path, line, c, r[c]) for c in ("X", "Y", "Z")])
        if have:
            row = []
            for c in SIGMA_COLUMNS:
                if r[c] == "":
                    raise ValueError(f"{path}, line {line}, column {c!r}: empty (give the "
                                     "standard deviation in metres, 0 for an exact target)")
                v = csv_number(path, line, c, r[c])
                if v < 0:
                    raise ValueError(f"{path}, line {line}, column {c!r}: {r[c]!r} is negative "
                                     "(a standard deviation in metres)")
                row.append(v)
            sig.append(row)
    if not ids:
        raise ValueError(f"{path}: no targets (only a header)")
    return ids, np.asarray(pts, dtype=np.float64), \
        (np.asarray(sig, dtype=np.float64) if have else None)


def write_targets(path, ids, xyz, sigmas=None, circles=None) -> Path:
    """Write a targets file ``id,X,Y,Z`` atomically; with ``sigmas (n, 3)`` also ``sX,sY,sZ``,
    with ``circles`` (:class:`TargetCircles`) ``nX,nY,nZ,radius``
    (empty cells for a target that is not a circle)."""
    xyz = np.asarray(xyz, dtype=float)
    head = "id,X,Y,Z" + (",sX,sY,sZ" if sigmas is not None else "") + \
        (",nX,nY,nZ,radius" if circles is not None else "")
    sg = None if sigmas is None else np.asarray(sigmas, dtype=float)
    out = [head]
    for k, (i, p) in enumerate(zip(ids, xyz)):
        row = f"{i},{p[0]:.9g},{p[1]:.9g},{p[2]:.9g}"
        if sg is not None:
            row += f",{sg[k, 0]:.9g},{sg[k, 1]:.9g},{sg[k, 2]:.9g}"
        if circles is not None:
            nrm, rad = np.asarray(circles.normals[k], float), float(circles.radii[k])
            row += (f",{nrm[0]:.9g},{nrm[1]:.9g},{nrm[2]:.9g},{rad:.9g}"
                    if np.isfinite(rad) and np.all(np.isfinite(nrm)) else ",,,,")
        out.append(row)
    return atomic_write_text(path, "\n".join(out) + "\n")
