"""Fast fixed-point text for the text writers (OBJ, pbrt): rows of numbers between literals.

Python's ``%`` formatting manages about a million numbers a second; a pbrt scene of a
million fibers holds 280 million. ``format_rows`` writes each row as
``lit[0] v0 lit[1] v1 ... lit[C-1] v(C-1) lit[C]`` in one compiled pass (C++,
``src/native/text.cpp``), each number in fixed point with ``decimals`` digits after the
point and trailing zeros dropped (``12.5``, ``-0.03125``, ``7``). A number is
``int(|v| * 10**decimals + 0.5)`` in units of the last decimal: ties round up in
magnitude (``0.125`` to 2 decimals is ``0.13``, where Python's ``%.2f`` gives ``0.12``),
and a number that rounds to zero has no sign (``-0.0`` and ``-0.001`` to 2 decimals are
``0``).
"""

from __future__ import annotations

import math

import numpy as np

from .. import _core
from .._util import check_finite

__all__ = ["format_rows", "decimals_for"]


def decimals_for(values: np.ndarray, significant: int = 7) -> int:
    """Decimals that keep ``significant`` digits of the largest magnitude in ``values``."""
    big = float(np.abs(values).max()) if values.size else 0.0
    if big == 0.0:
        return 0
    return int(min(15, max(0, significant - (math.floor(math.log10(big)) + 1))))


def format_rows(values: np.ndarray, literals: list[bytes], decimals) -> bytes:
    """Text of ``values (R, C)``: each row ``literals[0] v0 literals[1] ... literals[C]``.

    Parameters
    ----------
    values : (R, C) float
        Finite numbers, ``|v| * 10**decimals < 9e18``.
    literals : list of C + 1 bytes
        Written before each column and after the last.
    decimals : int or (C,) int
        Digits after the decimal point, 0 to 15, for all columns or per column (trailing
        zeros are dropped).
    """
    values = np.ascontiguousarray(values, np.float64)
    if values.ndim != 2 or len(literals) != values.shape[1] + 1:
        raise ValueError("format_rows needs (R, C) values and C + 1 literals")
    check_finite("coordinates to write", values)
    dec = np.broadcast_to(np.asarray(decimals, np.int64), (values.shape[1],)).copy()
    if dec.size and (dec.min() < 0 or dec.max() > 15):
        raise ValueError("decimals must be 0 to 15")
    if values.size and (np.abs(values).max(axis=0) * 10.0**dec).max() >= 9e18:
        raise ValueError("numbers too large for the fixed-point text writer")
    lit = np.frombuffer(b"".join(literals), np.uint8)
    lit_start = np.zeros(len(literals) + 1, np.int64)
    np.cumsum([len(x) for x in literals], out=lit_start[1:])
    return _core.format_rows(values, dec, lit, lit_start)
