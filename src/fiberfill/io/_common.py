"""Helpers shared by the writers (no format of their own)."""

from __future__ import annotations

import json
import math

import numpy as np


def json_safe(value):
    """``value`` with numpy scalars made plain and NaN or infinity made None (strict JSON)."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def dumps(value) -> str:
    """Strict JSON text of ``value`` (see ``json_safe``)."""
    return json.dumps(json_safe(value), allow_nan=False)
