"""The fiber sizes an aggregate came out with against the distributions asked (beyond the
paper): per kind, the lengths and radii of its fibers, and their Kolmogorov–Smirnov
distance from the distribution recorded in ``agg.params["kinds"]`` (``FiberKind.as_dict``).

Fibers the fill dropped (``misfit="drop"``, ``no_overlap``) are not in the aggregate, so a
fill that drops long or thick fibers more often shows it here as a larger distance.
"""

from __future__ import annotations

import numpy as np

from .._util import FiberfillError
from ..aggregate import Aggregate
from ..sizes import Sizes, ks_distance

__all__ = ["size_distributions", "asked_sizes"]


def asked_sizes(kind: dict, key: str) -> Sizes | None:
    """The distribution of ``key`` (``"length"`` or ``"radius"``) a kind's record asked for
    (a number or ``Sizes.as_dict``); None where the record has none it can read."""
    value = kind.get(key)
    what = f"fiber {key}"
    try:
        if isinstance(value, dict):
            return Sizes.from_dict(value, what)
        if isinstance(value, int | float) and not isinstance(value, bool):
            return Sizes("constant", float(value), what=what)
    except (FiberfillError, TypeError):
        return None
    return None


def _compare(achieved: np.ndarray, asked: Sizes | None) -> dict:
    out = {"asked": None if asked is None else asked.as_dict()}
    out["asked_text"] = None if asked is None else asked.text
    out["asked_mean"] = None if asked is None else asked.mean
    if len(achieved) == 0:
        return out | {"n": 0, "mean": None, "std": None, "min": None, "max": None, "ks": None}
    out |= {
        "n": int(len(achieved)),
        "mean": float(achieved.mean()),
        "std": float(achieved.std()),
        "min": float(achieved.min()),
        "max": float(achieved.max()),
    }
    out["ks"] = None if asked is None else ks_distance(achieved, asked)
    return out


def size_distributions(agg: Aggregate) -> list[dict]:
    """Per kind of ``agg``: its fibers' lengths and radii against the distributions asked.

    Returns
    -------
    list of dict (JSON-serialisable), one per kind in ``params["kinds"]`` order
        ``kind`` (its name), ``fibers``, and ``length`` and ``radius``, each with
        ``asked`` (``Sizes.as_dict``, or None for a record it cannot read),
        ``asked_text``, ``asked_mean``, the achieved ``n``, ``mean``, ``std``, ``min``,
        ``max``, and ``ks``: the Kolmogorov–Smirnov distance ``sup |F_emp - F_asked|``
        (0 for a constant when every fiber has it; about ``0.87 / sqrt(n)`` on average for
        fibers drawn from the distribution).

    Examples
    --------
    >>> import fiberfill as ff
    >>> agg = ff.fill(ff.builtin("sphere"), 50, radius="uniform:0.02:0.04", rng=1,
    ...               measures="none")
    >>> d = size_distributions(agg)[0]
    >>> d["length"]["ks"], d["radius"]["asked"]["kind"]
    (0.0, 'uniform')
    """
    kinds = (agg.params or {}).get("kinds") or [{}]
    ids = np.zeros(agg.n_fibers, np.int32) if agg.kinds is None else agg.kinds
    out = []
    for i, kind in enumerate(kinds):
        mine = ids == i
        out.append(
            {
                "kind": kind.get("name", f"kind {i}"),
                "fibers": int(mine.sum()),
                "length": _compare(agg.lengths[mine], asked_sizes(kind, "length")),
                "radius": _compare(agg.radii[mine], asked_sizes(kind, "radius")),
            }
        )
    return out
