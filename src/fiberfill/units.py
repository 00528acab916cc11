"""Length units of a shape: the names the CLI and the front-ends offer, in metres.

fiberfill's arrays carry no unit; the writers that have a unit field (USD's
``metersPerUnit``, glTF's metres, the Alembic transform's scale) need one number, the
size of one shape unit in metres. ``UNITS`` names the usual ones so a user can say
``--units cm`` instead of ``--meters-per-unit 0.01``.
"""

from __future__ import annotations

from ._util import FiberfillError

__all__ = ["UNITS", "DEFAULT_UNITS", "meters_per_unit"]

#: Metres per shape unit, by unit name.
UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}

#: fiberfill's built-in shapes are about 50 units across: 50 cm with this default.
DEFAULT_UNITS = "cm"


def meters_per_unit(units: str) -> float:
    """The size of one shape unit in metres.

    Parameters
    ----------
    units : {"m", "cm", "mm"}

    Examples
    --------
    >>> meters_per_unit("mm")
    0.001
    """
    try:
        return UNITS[str(units).lower()]
    except KeyError:
        raise FiberfillError(
            f"units {units!r} are not known; use one of {', '.join(UNITS)}"
        ) from None
