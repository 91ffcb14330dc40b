"""Strict JSON (RFC 8259: no ``NaN``, no ``Infinity``), written one way everywhere.

``json_safe`` turns what the project's records hold (numpy scalars and arrays, tuples,
non-string keys, non-finite floats) into plain JSON values, a non-finite float (Python's or
numpy's) becoming ``null``; ``dumps_strict`` then refuses anything that is still not strict
JSON. ``metrics.json``, the reference tables and the model sidecars all go through them.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["json_safe", "dumps_strict"]


def json_safe(obj: Any) -> Any:
    """``obj`` with string keys, numpy scalars and arrays as Python values, tuples as lists,
    and every non-finite float (``NaN``, infinities; Python's or numpy's) as ``None``."""
    if isinstance(obj, dict):
        return {k if isinstance(k, str) else str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


def dumps_strict(obj: Any, indent: int | None = 1) -> str:
    """``json.dumps`` of strict JSON only: a ValueError for ``NaN``, infinities, non-JSON types."""
    try:
        return json.dumps(obj, indent=indent, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise ValueError(f"not strict JSON: {e}") from None
