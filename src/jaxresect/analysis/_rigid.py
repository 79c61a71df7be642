"""Rigid transformations between the structure reference frame and an instrument's frame.

A :class:`RigidTransform` maps structure-reference coordinates ``p`` (the axes of the motion
table: surge, sway, heave directions, metres) to the instrument's frame: ``q = R p + t``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io.json import write_json

__all__ = ["RigidTransform", "fit_rigid_transform", "read_transform"]


@dataclass(frozen=True)
class RigidTransform:
    """``q = rotation @ p + translation`` (rotation ``(3, 3)`` proper orthogonal, metres)."""

    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, p: np.ndarray) -> np.ndarray:
        """Map ``(..., 3)`` structure-reference points to the instrument frame."""
        return np.asarray(p, float) @ self.rotation.T + self.translation

    def inverse_apply(self, q: np.ndarray) -> np.ndarray:
        """Map ``(..., 3)`` instrument-frame points to the structure reference frame."""
        return (np.asarray(q, float) - self.translation) @ self.rotation

    def as_dict(self) -> dict:
        return {"rotation": self.rotation.tolist(), "translation": self.translation.tolist()}

    @property
    def angle_deg(self) -> float:
        """Rotation angle (degrees)."""
        c = (np.trace(self.rotation) - 1) / 2
        return float(np.degrees(np.arccos(np.clip(c, -1, 1))))

    def write(self, path: str | os.PathLike) -> Path:
        """Write as JSON ``{"rotation": [[...]], "translation": [...]}`` atomically."""
        return write_json(path, self.as_dict())


def _check_rotation(R, where):
    R = np.asarray(R, float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"{where}: 'rotation' must be a 3x3 matrix of numbers")
    if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-6 or np.linalg.det(R) < 0:
        raise ValueError(f"{where}: 'rotation' is not a proper rotation matrix "
                         "(R^T R = I, det R = +1, to 1e-6)")
    return R


def read_transform(path: str | os.PathLike) -> RigidTransform:
    """Read a transform JSON ``{"rotation": [[r11, r12, r13], ...], "translation": [x, y, z]}``
    (structure reference -> instrument frame, metres)."""
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{path}: transform file not found") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a JSON transform ({exc})") from None
    if not isinstance(d, dict) or "rotation" not in d or "translation" not in d:
        raise ValueError(f"{path}: expected keys 'rotation' (3x3) and 'translation' (3)")
    R = _check_rotation(d["rotation"], str(path))
    t = np.asarray(d["translation"], float)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise ValueError(f"{path}: 'translation' must be 3 numbers")
    return RigidTransform(rotation=R, translation=t)


def fit_rigid_transform(src: np.ndarray, dst: np.ndarray,
                        weights: np.ndarray | None = None) -> RigidTransform:
    """Least-squares rigid transformation with ``dst ~ R src + t`` (Kabsch / Umeyama, no scale).

    Rows with a NaN in either array are left out.  The rotation is only well determined when the
    points span 3D (a structure that moves in a plane leaves the rotation about that plane's
    normal poorly determined).

    Parameters
    ----------
    src, dst : (N, 3) ndarray
    weights : (N,) ndarray, optional
    """
    src = np.asarray(src, float)
    dst = np.asarray(dst, float)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise ValueError(f"arguments 'src', 'dst': expected two (N, 3) arrays, got {src.shape} "
                         f"and {dst.shape}")
    ok = np.isfinite(src).all(1) & np.isfinite(dst).all(1)
    w = np.ones(len(src)) if weights is None else np.asarray(weights, float)
    ok &= np.isfinite(w) & (w > 0)
    if ok.sum() < 3:
        raise ValueError(f"fit_rigid_transform: {int(ok.sum())} usable point pairs; need 3")
    s, d, w = src[ok], dst[ok], w[ok] / w[ok].sum()
    ms, md = w @ s, w @ d
    C = ((d - md) * w[:, None]).T @ (s - ms)
    U, _, Vt = np.linalg.svd(C)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    R = U @ D @ Vt
    return RigidTransform(rotation=R, translation=md - R @ ms)
