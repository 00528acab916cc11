"""The lay-down (beyond the paper: ``--settle``'s way, ``FlexParams.drop``; docs/flex.md).

Fibers are dropped one at a time onto the pile of those dropped before them, as GeoDict's
paper module lays fibers down: each is laid flat, rises out of the pile where it is in it,
falls straight down until it would touch the wall or the pile, then bends over what it met
(``src/native/drop_kernels.cpp``) and joins the pile as it lies. The pile holds still, so a
fiber needs only its own steps, and one that finds no room (the pile reaches the top of the
shape where it falls) is reported for ``flex_fill.flex_fibers`` to drop. One fiber at a time in
a fixed order: the same seed gives the same bytes on any thread count.

Without gravity, with contacts (``--flex --no-overlap``), the same kernel inserts the
fibers one at a time into the still pack of those before them (``insert``): each bends out
of the pack where it lies, and one that finds no room gets a new pose and tries again.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from ..aggregate import vertex_ranges
from ..kernels import flex as _fk
from .contact_pass import hash_cells

__all__ = ["lay_down", "insert", "ROUNDS", "REJECT"]

log = logging.getLogger(__name__)

#: The most cells of the pile's hash (8 bytes a cell).
_CELLS = 2**22
#: The lay-down runs in this many parts, reporting its progress between them.
PARTS = 20
#: An insertion or a lay-down gives a fiber that found no room a new pose, and tries again,
#: this many times at most.
ROUNDS = 8
#: An inserted fiber bent more than this many degrees beyond the allowance found no room
#: (flex.py's BEND_SLACK; at 1 degree the bunny's 8 % ended 0.63 beyond, here 0.09, as fast).
REJECT = 0.1


def lay_down(run, eta, still, progress=None, re_place=None) -> tuple[bool, int]:
    """``flex.relax`` under gravity with ``params.drop``: the lay-down
    (``kernels.flex.flex_drop``) of the fibers of ``run`` (``flex._Relaxation``), dropped
    one at a time, the lowest first (by its lowest vertex), each onto the wall and those
    before it, with the steps ``eta (F,)`` and resting below ``still (F,)``. One that found
    no room is, with ``re_place(bad, points)`` (new poses for the fibers ``bad``, in place),
    laid down again from a new pose, up to ``ROUNDS`` times; one still without is
    ``run.unplaced``. (One bent beyond the allowance stays, its excess reported: laid down
    again, those of a 5-degree allowance in the bowl ended further beyond, 12.9 against 9.6
    degrees, and took ten times as long.) ``run``'s points, depth, protrusion, strain and
    excess are set from it. Returns ``(every fiber came to rest, the most steps one
    took)``; ``progress(fraction)`` is called as it goes."""
    p, x = run.params, run.x
    if not len(run.radii):
        return True, 0
    up = np.asarray(p.up, np.float64)
    order = np.argsort(np.minimum.reduceat(x @ up, run.offsets[:-1]), kind="stable")
    kernel = _Kernel(run, eta, still, up, p.weight, p.friction, p.flat, True)
    out, state = kernel.parts(x, order, 0, None, progress)
    out, state = _again(run, kernel, out, state, lambda st: st[1] > 0.0, re_place)
    _keep(run, out, state, state[1] > 0.0)
    return bool((state[0] < p.drop_steps).all()), int(state[0].max())


def insert(run, eta, still, re_place, progress=None) -> tuple[bool, int]:
    """``flex.relax`` with contacts and no gravity, with ``params.insert``: the fibers of
    ``run`` inserted one at a time, in their order, into the still pack of those before
    them: each bends out of the pack where it lies (``flex_drop`` without its fall: no
    gravity, no friction). One that ends overlapping, or bent more than ``REJECT`` degrees
    beyond the allowance, gets a new pose (``re_place(bad, points)``, in place: from its
    rest shape, rigid, where it overlaps the pack least) and is inserted again, up to
    ``ROUNDS`` times; those left overlapping are ``run.unplaced`` (one still bent beyond
    stays, its excess reported). Returns ``(every fiber inserted and at rest, the most
    steps one took)``."""
    p, x, n = run.params, run.x, len(run.radii)
    if not n:
        return True, 0
    kernel = _Kernel(run, eta, still, np.array([0.0, 1.0, 0.0]), 0.0, 0.0, False, False)
    out, state = kernel.parts(x, np.arange(n, dtype=np.int64), 0, None, progress)
    out, state = _again(run, kernel, out, state, _failed, re_place)
    _keep(run, out, state, state[1] > 0.0)
    return bool(not _failed(state).any() and (state[0] < p.drop_steps).all()), int(state[0].max())


def _again(run, kernel, out, state, failed, re_place):
    """Up to ROUNDS times (none without ``re_place``): the fibers ``failed(state)`` get new
    poses from their rest shapes and go again, onto the others; returns ``(out, state)``."""
    x, n = run.x, len(run.radii)
    for _ in range(ROUNDS if re_place is not None else 0):
        bad = failed(state)
        if not bad.any():
            break
        again = np.flatnonzero(bad)
        points = out.copy()
        rows = vertex_ranges(run.offsets[again], run.counts[again])
        points[rows] = x[rows]
        re_place(again, points)
        for a in state:
            a[again] = 0
        order = np.concatenate([np.flatnonzero(~bad), again])
        out, state = kernel.parts(points, order, n - len(again), state, None)
        log.info("flex: %d fibers with no room placed again", len(again))
    return out, state


def _failed(state):
    """The fibers an insertion left overlapping, or bent beyond the allowance by more than
    REJECT degrees."""
    return (state[1] > 0.0) | (state[4] > math.radians(REJECT))


def _keep(run, out, state, unplaced):
    """Set ``run``'s points and per-fiber figures from a kernel's ``out`` and ``state``."""
    run.x[...] = out
    run.prev[...] = out
    _, run.depth, run.prot, run.strain, run.excess = state
    run.unplaced = unplaced


class _Kernel:
    """``flex_drop`` with the settings of one lay-down or insertion, run in parts."""

    def __init__(self, run, eta, still, up, weight, friction, flat, fall):
        self.run, self.eta, self.still, self.up = run, eta, still, up
        self.weight, self.friction, self.flat, self.fall = weight, friction, flat, fall
        radii = run.radii
        lo, hi = run.grid.bounds
        self.lo = np.asarray(lo, np.float64)
        cell = float(2 * radii.max() + run.seg_len.max() + run.gap + run.extra + radii.max())
        self.cell, self.dims = hash_cells(self.lo, hi, cell, _CELLS)

    def parts(self, points, order, first, state, progress):
        """Lay down ``order[first:]`` onto ``order[:first]`` (``state``: the call's that
        laid those) in PARTS parts, so that a progress bar moves (the same result as in one
        call); returns ``(points, state)``."""
        run, p, grid = self.run, self.run.params, self.run.grid
        ends = np.unique(np.linspace(first, len(order), PARTS + 1).round().astype(np.int64))
        out = points
        for a, b in zip(ends[:-1], ends[1:]):
            out, *state = _fk.flex_drop(
                out, run.offsets, order, run.radii, run.gap, run.extra, run.margins,
                grid.values, grid.origin, float(grid.h), run.rest, run.seg_len, run.kb, run.kt,
                run.allow, self.up, self.weight, self.eta, self.still, p.momentum,
                self.friction, self.flat, p.drop_steps, self.lo, self.cell, self.dims,
                first=int(a), last=int(b), state=state, fall=self.fall,
            )  # fmt: skip
            if progress is not None:
                progress(float(b) / len(order))
        return out, state
