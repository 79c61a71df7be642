"""ArUco dictionaries by name (shared by the tracker and the simulator's board textures)."""

from __future__ import annotations

import cv2

__all__ = ["aruco_dictionary"]


def aruco_dictionary(name: str):
    """``cv2.aruco`` predefined dictionary by name, e.g. ``"DICT_4X4_50"`` (or ``"4X4_50"``)."""
    key = str(name).strip().upper()
    if not key.startswith("DICT_"):
        key = "DICT_" + key
    if not key or not hasattr(cv2.aruco, key):
        known = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
        raise ValueError(f"unknown ArUco dictionary {name!r} (known: {', '.join(known)})")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, key))
