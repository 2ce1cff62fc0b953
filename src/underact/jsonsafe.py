"""JSON for results: a quantity that was not measured (nan) is null, never 0 or NaN."""

from __future__ import annotations

import json
import math

import numpy as np

__all__ = ["json_safe", "dumps"]


def json_safe(obj):  # noqa: PLR0911 (one return per type)
    """``obj`` with every nan/inf float as None and numpy scalars/arrays as Python values."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


def dumps(obj, **kw) -> str:
    """``json.dumps`` of :func:`json_safe` (strict: no NaN literal can reach the file)."""
    return json.dumps(json_safe(obj), allow_nan=False, **kw)
