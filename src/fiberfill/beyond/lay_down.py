"""The lay-down (beyond the paper: ``--settle``'s way, ``FlexParams.drop``; docs/flex.md).

Fibers are dropped one at a time onto the pile of those dropped before them, as GeoDict's
paper module lays fibers down: each is laid flat, rises out of the pile where it is in it,
falls straight down until it would touch the wall or the pile, then bends over what it met
(``src/native/drop_kernels.cpp``) and joins the pile as it lies. The pile holds still, so a
fiber needs only its own steps, and one that finds no room (the pile reaches the top of the
shape where it falls) is reported for ``flex.flex_fibers`` to drop. One fiber at a time in
a fixed order: the same seed gives the same bytes on any thread count.
"""

from __future__ import annotations

import numpy as np

from ..kernels import flex as _fk

__all__ = ["lay_down"]

#: The most cells of the pile's hash (8 bytes a cell).
_CELLS = 2**22
#: The lay-down runs in this many parts, reporting its progress between them.
PARTS = 20


def lay_down(run, eta, still, progress=None) -> tuple[bool, int]:
    """``flex.relax`` under gravity with ``params.drop``: the lay-down
    (``kernels.flex.flex_drop``) of the fibers of ``run`` (``flex._Relaxation``), dropped
    one at a time, the lowest first (by its lowest vertex), each onto the wall and those
    before it, with the steps ``eta (F,)`` and resting below ``still (F,)``; ``run``'s
    points, depth, protrusion, strain and excess are set from it. Returns ``(every fiber
    came to rest, the most steps one took)``; ``progress(fraction)`` is called as it goes."""
    p, radii, x, offsets = run.params, run.radii, run.x, run.offsets
    if not len(radii):
        return True, 0
    up = np.asarray(p.up, np.float64)
    order = np.argsort(np.minimum.reduceat(x @ up, offsets[:-1]), kind="stable")
    grid = run.grid
    lo = np.asarray(grid.origin, np.float64)
    hi = lo + (np.asarray(grid.values.shape) - 1) * float(grid.h)
    cell = float(2 * radii.max() + run.seg_len.max() + run.gap + run.extra + radii.max())
    dims = np.floor((hi - lo) / cell).astype(np.int64) + 1
    while int(np.prod(dims)) > _CELLS:
        cell *= 1.25
        dims = np.floor((hi - lo) / cell).astype(np.int64) + 1
    out, state = x, None
    # In parts, so that a progress bar moves (the same result as in one call).
    ends = np.unique(np.linspace(0, len(order), PARTS + 1).round().astype(np.int64))
    for first, last in zip(ends[:-1], ends[1:]):
        out, *state = _fk.flex_drop(
            out, offsets, order, radii, run.gap, run.extra, run.margins, grid.values,
            grid.origin, float(grid.h), run.rest, run.seg_len, run.kb, run.kt, run.allow, up,
            p.weight, eta, still, p.momentum, p.friction, p.flat, p.drop_steps, lo, cell, dims,
            first=int(first), last=int(last), state=state,
        )  # fmt: skip
        if progress is not None:
            progress(float(last) / len(order))
    steps, depth, prot, strain, excess = state
    run.x[...] = out
    run.prev[...] = out
    run.depth, run.prot, run.strain, run.excess = depth, prot, strain, excess
    return bool((steps < p.drop_steps).all()), int(steps.max())
