"""Fiber sizes relative to the shape's size, for front-ends that fill shapes of any scale.

A 3 cm dust bunny and a 3 m one should both come out right with no tuning. The paper's
figures use fibers about a fifth of the shape's largest side; the radius keeps the ratio
of the library's default fiber kind (``FiberKind().radius / FiberKind().length``). The
shipped recipes are written for a shape whose largest side is ``REFERENCE_SIZE`` units
(the built-in shapes' size), so ``scaled_kinds`` carries them to any other size.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from ._util import FiberfillError
from .crimp import FiberKind
from .sizes import Sizes

__all__ = ["LENGTH_PER_SIDE", "REFERENCE_SIZE", "relative_sizes", "scaled_kinds", "largest_side"]

#: Fiber length over the shape's largest side, as in the paper's figures.
LENGTH_PER_SIDE = 1 / 5

#: The largest side, in units, that the built-in shapes and the shipped recipes are made for.
REFERENCE_SIZE = 50.0


def largest_side(bounds) -> float:
    """The largest side of an axis-aligned box ``(lo (3,), hi (3,))``."""
    lo, hi = (np.asarray(b, np.float64) for b in bounds)
    side = float((hi - lo).max())
    if not (math.isfinite(side) and side > 0):
        raise FiberfillError(f"shape's largest side is {side!r}; it must be > 0")
    return side


def relative_sizes(side: float) -> tuple[float, float]:
    """``(length, radius)`` of fibers for a shape whose largest side is ``side``.

    Examples
    --------
    >>> relative_sizes(50.0)
    (10.0, 0.05)
    """
    if not (isinstance(side, int | float) and math.isfinite(side) and side > 0):
        raise FiberfillError(f"shape's largest side is {side!r}; it must be > 0")
    default = FiberKind()
    length = LENGTH_PER_SIDE * float(side)
    return length, length * default.radius / default.length.mean


def scaled_kinds(kinds: Sequence[FiberKind], factor: float) -> list[FiberKind]:
    """The fiber kinds with every length and radius multiplied by ``factor`` (> 0)."""
    if not (isinstance(factor, int | float) and math.isfinite(factor) and factor > 0):
        raise FiberfillError(f"size factor is {factor!r}; it must be > 0")
    out = []
    for k in kinds:
        radius = k.radius.scaled(factor) if isinstance(k.radius, Sizes) else k.radius * factor
        out.append(dataclasses.replace(k, length=k.length.scaled(factor), radius=radius))
    return out
