"""Fast fixed-point text for the text writers (OBJ, pbrt): rows of numbers between literals.

Python's ``%`` formatting manages about a million numbers a second; a pbrt scene of a
million fibers holds 280 million. ``format_rows`` writes each row as
``lit[0] v0 lit[1] v1 ... lit[C-1] v(C-1) lit[C]`` in one compiled pass, each number in
fixed point with ``decimals`` digits after the point and trailing zeros dropped
(``12.5``, ``-0.03125``, ``7``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .._util import check_finite

__all__ = ["format_rows", "decimals_for"]

_MAX_NUMBER = 40  # bytes of one number: sign, 19 integer digits, point, <= 15 decimals


@njit(cache=True)
def _format_rows(values, decimals, lit, lit_start, out):
    cols = values.shape[1]
    scales = np.empty(cols)
    tens = np.empty(cols, np.int64)
    for c in range(cols):
        scales[c] = 10.0 ** decimals[c]
        tens[c] = 1
        for _ in range(decimals[c]):
            tens[c] *= 10
    digits = np.empty(24, np.uint8)
    pos = 0
    rows = values.shape[0]
    for r in range(rows):
        for c in range(cols + 1):
            for k in range(lit_start[c], lit_start[c + 1]):
                out[pos] = lit[k]
                pos += 1
            if c == cols:
                break
            x = values[r, c]
            neg = x < 0
            dec, ten_d = decimals[c], tens[c]
            scaled = np.int64(abs(x) * scales[c] + 0.5)
            if neg and scaled != 0:
                out[pos] = 45  # "-"
                pos += 1
            ip = scaled // ten_d
            fp = scaled - ip * ten_d
            n = 0
            while True:
                digits[n] = 48 + ip % 10
                ip //= 10
                n += 1
                if ip == 0:
                    break
            for k in range(n - 1, -1, -1):
                out[pos] = digits[k]
                pos += 1
            if fp != 0:
                out[pos] = 46  # "."
                pos += 1
                for k in range(dec - 1, -1, -1):
                    digits[k] = 48 + fp % 10
                    fp //= 10
                last = dec - 1
                while digits[last] == 48:
                    last -= 1
                for k in range(last + 1):
                    out[pos] = digits[k]
                    pos += 1
    return pos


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
    per_row = len(lit) + values.shape[1] * _MAX_NUMBER
    out = np.empty(values.shape[0] * per_row, np.uint8)
    n = _format_rows(values, dec, lit, lit_start, out)
    return out[:n].tobytes()
