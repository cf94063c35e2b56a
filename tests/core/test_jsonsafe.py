"""Strict JSON: non-finite floats become null wherever they nest."""

from __future__ import annotations

import json
import math

from qbotd.core.jsonsafe import finite_json


def test_non_finite_floats_become_null_at_any_depth_and_finite_values_stay() -> None:
    value = {"range_m": math.nan, 3: [1.5, math.inf, (-math.inf, 2)], "ok": True, "name": "qbot1"}
    out = finite_json(value)
    assert out == {"range_m": None, "3": [1.5, None, [None, 2]], "ok": True, "name": "qbot1"}
    json.dumps(out, allow_nan=False)  # a strict writer accepts it
    assert value["range_m"] is not None and math.isnan(value["range_m"])  # the input is not modified
