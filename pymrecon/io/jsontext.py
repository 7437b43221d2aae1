"""Strict JSON for everything pymrecon writes or prints: never NaN or Infinity."""

from __future__ import annotations

import json
import math
from typing import Any


def non_finite_path(data: Any, path: str = "") -> str | None:
    """The dotted path of the first NaN or infinite number in JSON-ready ``data``, or None."""
    if isinstance(data, float):
        return None if math.isfinite(data) else (path or "(top)")
    if isinstance(data, dict):
        items: Any = data.items()
    elif isinstance(data, (list, tuple)):
        items = enumerate(data)
    else:
        return None
    for key, value in items:
        found = non_finite_path(value, f"{path}.{key}" if path else str(key))
        if found is not None:
            return found
    return None


def finite(data: Any) -> Any:
    """``data`` with every non-finite float replaced by None (JSON's null)."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: finite(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [finite(v) for v in data]
    return data


def dumps(data: Any, **options: Any) -> str:
    """``json.dumps`` of :func:`finite` data, refusing NaN and Infinity."""
    return json.dumps(finite(data), allow_nan=False, **options)
