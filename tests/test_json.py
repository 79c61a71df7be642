"""The one JSON writer: strict JSON (no NaN/Infinity tokens), non-finite numbers as null."""

import json
import math
from pathlib import Path

import numpy as np

from jaxresect.io.json import write_json


def _strict(text):
    def refuse(token):
        raise ValueError(f"not JSON: {token}")
    return json.loads(text, parse_constant=refuse)


def test_non_finite_numbers_are_null_and_the_rest_round_trips(tmp_path):
    doc = {"nan": float("nan"), "inf": -math.inf, "np": np.float32(1.5), "i": np.int64(3),
           "arr": np.array([1.0, np.nan, np.inf]), "nested": [{"x": (np.nan, 2)}],
           "flag": np.bool_(True), "path": Path("a/b.csv"), "none": None, 7: "key"}
    path = write_json(tmp_path / "s.json", doc)
    back = _strict(path.read_text())
    assert back == {"nan": None, "inf": None, "np": 1.5, "i": 3, "arr": [1.0, None, None],
                    "nested": [{"x": [None, 2]}], "flag": True, "path": "a/b.csv", "none": None,
                    "7": "key"}
    assert "NaN" not in path.read_text() and "Infinity" not in path.read_text()
