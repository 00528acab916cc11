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


def segment_pairs(counts: np.ndarray, dtype=np.int32) -> np.ndarray:
    """``(V - F, 2)`` vertex index pairs of every segment, in ``dtype`` from the start.

    The same pairs as ``Aggregate.segments()`` without its int64 temporaries: for a
    million fibers that is a few hundred megabytes and seconds less.
    """
    counts = np.asarray(counts, np.int64)
    n = int(counts.sum())
    keep = np.ones(n, bool)
    keep[np.cumsum(counts) - 1] = False  # the last vertex of a fiber starts no segment
    out = np.empty((n - len(counts), 2), dtype)
    out[:, 0] = np.flatnonzero(keep)
    out[:, 1] = out[:, 0] + 1
    return out
