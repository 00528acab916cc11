"""Line numbers of a TOML text's tables and keys, which ``tomllib`` does not give, so that
an error can name the line of the key that carried a bad value (recipes, jobs files).

A line scanner, not a parser: it runs on text ``tomllib`` has already accepted, and reads
each header and each ``key =`` at the start of a line (bare or quoted keys); dotted keys
and the inside of multi-line values are not followed.
"""

from __future__ import annotations

import re
from collections.abc import Collection

__all__ = ["key_lines"]

_HEADER = re.compile(r"\s*(\[\[?)\s*([^\]]+?)\s*\]")
_KEY = re.compile(r"""\s*(?:"([^"]*)"|'([^']*)'|([A-Za-z0-9_-]+))\s*=""")


def key_lines(text: str, *, arrays: Collection[str] = ()) -> dict[tuple, int]:
    """The 1-based line of the first mention of each table and key of ``text``.

    Parameters
    ----------
    text : str
        A TOML document.
    arrays : collection of str
        Arrays of tables whose entries are numbered: the ``i``-th ``[[name]]`` (from 0)
        is ``(name, i)``. Any other ``[[name]]``, like a ``[name]``, is ``(name,)``.

    Returns
    -------
    dict
        ``(key,)`` for a top-level key or a table header, ``(table, key)`` for a key in a
        table, ``(name, i, key)`` for a key in a numbered one.

    Examples
    --------
    >>> key_lines('name = "a"\\n[[kind]]\\nradius = 1\\n', arrays=("kind",))
    {('name',): 1, ('kind', 0): 2, ('kind', 0, 'radius'): 3}
    """
    lines: dict[tuple, int] = {}
    table: tuple = ()
    seen: dict[str, int] = {}
    for n, line in enumerate(text.splitlines(), 1):
        m = _HEADER.match(line)
        if m:
            name = m.group(2).strip("\"'")
            if m.group(1) == "[[" and name in arrays:
                seen[name] = seen.get(name, -1) + 1
                table = (name, seen[name])
            else:
                table = (name,)
            lines.setdefault(table, n)
            continue
        m = _KEY.match(line)
        if m:
            key = next(g for g in m.groups() if g is not None)
            lines.setdefault((*table, key), n)
    return lines
