"""Values made safe for strict JSON readers: NaN and ±inf become ``null``.

Python's ``json`` writes ``NaN``/``Infinity``, which most other JSON readers (jq, browsers,
``JSON.parse``) refuse; a missing measurement (no range, no detection yet) is ``NaN`` in our
dataclasses.  Every JSON the project writes for others — CLI ``--json`` output, control-socket
replies, telemetry lines — goes through :func:`finite_json` first.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any


def finite_json(value: Any) -> Any:
    """``value`` with every non-finite float replaced by ``None``, recursively through mappings
    (keys as ``str``), lists and tuples (as lists); anything else unchanged."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    return value
