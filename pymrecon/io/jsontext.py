"""Strict JSON for everything pymrecon writes or prints: never NaN or Infinity."""

from __future__ import annotations

import json
import math
from typing import Any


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
