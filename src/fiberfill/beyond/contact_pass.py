"""The no-overlap pass's machinery: the segment hash of a snapshot, the rounds of rigid
moves that free fibers (``Pass``), the relaxation, the largest free set and the
re-placement of stuck fibers. ``contact.resolve_contacts`` runs them; the module notes of
``contact`` say how."""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from .. import _threads
from ..aggregate import fiber_offsets, vertex_ranges
from ..fit import fit as fit_shape
from ..kernels import contact as _ck
from ..kernels.fit import SERIAL_BELOW
from ..place import interior_points, placement, random_rotations
from .orientation import Kept

__all__ = [
    "Pass",
    "SHED_ROUNDS",
    "hash_cells",
    "largest_free_set",
    "re_place",
    "relax",
    "segment_lengths",
    "snapshot",
]

log = logging.getLogger(__name__)

#: The hash has at most this many cells; beyond it cells grow (memory: 8 bytes a cell).
_MAX_CELLS = 2**23


class _Hash:
    """A segment-midpoint hash of one snapshot (``_ck.segment_hash``), with cells of at
    least ``cell``; ``pad (F,)`` is each fiber's ``r + s / 2 + slack``."""

    def __init__(self, mids, offsets, pad, cell, lo, hi):
        # At most about two cells a segment: emptier cells cost more to build and clear
        # than they save in a query.
        n_seg = int(offsets[-1]) - (len(offsets) - 1)
        cell, dims = hash_cells(lo, hi, cell, min(_MAX_CELLS, max(4096, 2 * n_seg)))
        self.lo, self.cell, self.dims, self.pad = lo, float(cell), dims, pad
        self.start, self.seg, self.fib, self.dat = _ck.segment_hash(
            mids, offsets, pad, lo, self.cell, dims
        )

    def args(self):
        """The hash as the kernels take it: ``start, seg, fib, dat, lo, cell, dims, pad``."""
        return (self.start, self.seg, self.fib, self.dat, self.lo, self.cell, self.dims,
                self.pad)  # fmt: skip


def hash_cells(lo, hi, cell, most):
    """``(cell, dims (3,))``: cells of at least ``cell`` over the box ``lo``..``hi``, grown by
    a quarter at a time until there are at most ``most``."""
    dims = np.floor((hi - lo) / cell).astype(np.int64) + 1
    while int(np.prod(dims)) > most:
        cell *= 1.25
        dims = np.floor((hi - lo) / cell).astype(np.int64) + 1
    return cell, dims


def _priorities(fibers, round_):
    """uint64 per fiber index in ``fibers``: a fixed pseudo-random rank for one round
    (splitmix64), so that which of two neighbours moves first changes from round to round."""
    with np.errstate(over="ignore"):
        z = fibers.astype(np.uint64) + np.uint64(round_ + 1) * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


class Pass:
    """Arrays shared by the rounds of one call to ``resolve_contacts``."""

    def __init__(self, points, counts, radii, margins, steps, rots, gap, k_moves, grid,
                 spin=None):  # fmt: skip
        self.counts = counts
        self.spin = spin  # (F, 3): the axis each fiber turns about (zero rows: free), or None
        self.offsets = fiber_offsets(counts)
        self.mids = counts // 2
        self.radii, self.margins = radii, margins
        self.gap, self.k_moves, self.grid = float(gap), int(k_moves), grid
        self.seg_len = segment_lengths(points, self.offsets)
        self.pad = radii + 0.5 * self.seg_len  # a segment's reach from its midpoint
        # How far a vertex can be from its fiber's middle vertex (rigid moves keep it).
        centre = np.repeat(points[self.offsets[:-1] + self.mids], counts, axis=0)
        dist = np.linalg.norm(points - centre, axis=1)
        self.extent = np.maximum.reduceat(dist, self.offsets[:-1])
        self.fine = float(2 * radii.max() + self.gap + self.seg_len.max())
        self.full_steps, self.full_rots = steps, rots
        # The finest steps: half the clearance two fibers need (never above the first).
        self.floor = np.minimum(steps, 0.5 * (2 * radii + self.gap))
        self.scale(1.0)
        self.progress = None  # progress(fraction) after each round, if set
        self.first = None  # active fibers at the first round

    def scale(self, factor):
        """Use ``factor`` times the full steps (no step below its floor); returns whether
        any step is still above its floor, so that a smaller factor would change one."""
        self.factor = factor
        self.steps = np.maximum(self.full_steps * factor, self.floor)
        self.rots = self.full_rots * (self.steps / self.full_steps)
        # A vertex moves at most max(step, rho * rot) per move, rho <= the extent.
        self.reach = self.k_moves * np.maximum(self.steps, self.extent * self.rots) * (1 + 1e-6)
        # The sweep's cells are half the reach of a pair during a round (both fibers move),
        # which they scan in full.
        self.near = self.fine + 2 * float(self.reach.max())
        # Blocks of one colour are further apart than any two fibers can reach.
        self.block = (2 * float(self.extent.max()) + self.near) * (1 + 1e-6)
        return bool(np.any(self.steps > self.floor))

    def overlap(self, points, which, snapshot=None):
        """Overlap and clearance ``(len(which),)`` of the fibers ``which``.

        ``snapshot`` is ``(mids, hash)`` of a round's start, from which no fiber has moved
        further than its reach; without it a hash of ``points`` is built."""
        mids, hsh = self.snapshot(points) if snapshot is None else snapshot
        return _ck.overlap_state(points, mids, self.offsets, *hsh.args(), self.radii, self.gap,
                                 which)  # fmt: skip

    def snapshot(self, points):
        """``(mids, hash)`` of ``points`` as they are, with fine cells and no slack."""
        return snapshot(points, self.offsets, self.pad, self.fine)

    def protrusion(self, points, must_fit, which):
        """Protrusion ``(len(which),)`` of the fibers ``which`` (0 where not must_fit)."""
        prot = np.zeros(len(which))
        sub = np.flatnonzero(must_fit[which])
        if len(sub):
            g = self.grid
            prot[sub] = _ck.protrusion(points, self.offsets, which[sub], self.margins,
                                       g.values, g.origin, float(g.h))  # fmt: skip
        return prot

    def blocks(self, points, active, round_):
        """The active fibers grouped for ``_ck.sweep``: ``(fibers, block_start,
        colour_start)``.

        Fibers go to cubic blocks of side ``self.block`` by their middle vertex, and the
        blocks to 8 colours by the parity of their indices. Two blocks of one colour are a
        block apart, so the middles of their fibers are more than ``self.block`` apart and
        no two of their fibers can come within reach during a round. Within a block the
        fibers move in an order drawn afresh each round."""
        centre = points[self.offsets[active] + self.mids[active]]
        cell = np.floor((centre - centre.min(axis=0)) / self.block).astype(np.int64)
        dims = cell.max(axis=0) + 1
        colour = (cell[:, 0] % 2) * 4 + (cell[:, 1] % 2) * 2 + cell[:, 2] % 2
        block = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
        order = np.lexsort((_priorities(active, round_), block, colour))
        block, colour = block[order], colour[order]
        new_block = np.flatnonzero(np.diff(block) != 0) + 1
        block_start = np.concatenate([[0], new_block, [len(order)]]).astype(np.int64)
        first = colour[block_start[:-1]]
        new_colour = np.flatnonzero(np.diff(first) != 0) + 1
        colour_start = np.concatenate([[0], new_colour, [len(first)]]).astype(np.int64)
        return active[order], block_start, colour_start

    def rounds(self, points, must_fit, max_rounds, patience, moved, round0):
        """Rounds of moves until nothing overlaps or sticks out (points change in place).

        Returns the rounds made and the final ``(overlap, protrusion, clearance)``, each
        ``(F,)``.
        """
        g = self.grid
        nf = len(self.counts)
        everyone = np.arange(nf, dtype=np.int64)
        over, clear = self.overlap(points, everyone)
        prot = self.protrusion(points, must_fit, everyone)
        # Later passes (after re-placements) go on with the steps the last one ended with.
        finer = self.scale(self.factor)
        best = None
        stall = 0
        seen = []  # active fibers at the start of each round of this step size
        n = 0
        while n < max_rounds:
            active = np.flatnonzero((over > 0) | (prot > 0))
            if not len(active):
                break
            # A round that freed less than a quarter: halve the steps. Big steps free most
            # fibers at once where few others are near; in a crowd they only trade one
            # overlap for another, and small ones slide fibers off each other.
            if finer and seen and 4 * len(active) > 3 * seen[-1]:
                finer = self.scale(0.5 * self.factor)
                best, stall, seen = None, 0, []
            if best is None or len(active) < best:
                best, stall = len(active), 0
            else:
                stall += 1
                if stall >= patience:
                    break
            # Too slow: less than a quarter freed in `patience` rounds.
            if len(seen) >= patience and 4 * len(active) > 3 * seen[-patience]:
                break
            seen.append(len(active))
            if self.first is None:
                self.first = len(active)
            if self.progress is not None:
                self.progress(min(0.99, max(0.0, 1.0 - len(active) / self.first)))
            # The hash of this snapshot stays valid for the round: no fiber moves further
            # than its reach, and the sweep looks that much further.
            mids, hsh = snapshot(points, self.offsets, self.pad + self.reach, 0.5 * self.near)
            fibers, block_start, colour_start = self.blocks(points, active, round0 + n)
            dirty = np.zeros(nf, bool)
            mv = _ck.sweep(
                points, mids, self.offsets, fibers, block_start, colour_start, self.mids,
                self.steps, self.rots, self.margins, must_fit, self.reach, *hsh.args(),
                self.radii, self.gap, g.values, g.origin, float(g.h), self.k_moves, dirty,
                self.spin,
            )  # fmt: skip
            moved[fibers[mv > 0]] = True
            which = np.flatnonzero(dirty)
            over[which], clear[which] = self.overlap(points, which, (mids, hsh))
            prot[which] = self.protrusion(points, must_fit, which)
            n += 1
            log.debug("contact round %d: %d active, %d moved, %d blocks in %d colours",
                      n, len(active), int((mv > 0).sum()), len(block_start) - 1,
                      len(colour_start) - 1)  # fmt: skip
        return n, over, prot, clear


#: The relaxation aims at this much more clearance than needed, in fiber radii, so that
#: contacts open for good (a step only shrinks a depth, never to exactly 0).
_RELAX_EXTRA = 0.1
#: Over-relaxation of the relaxation's step: 1 would open each contact by half its depth
#: from each side; 1.2 converged in fewer steps than 0.9 or 1.0 and 1.5 oscillated
#: (bunny, r = 0.2, 12 %).
_RELAX_DAMPING = 1.2
#: Rounds of shedding (drop the most overlapping eighth, relax the rest) before the
#: fibers still overlapping are dropped at once.
SHED_ROUNDS = 16


def relax(points, run, must_fit, steps, patience):
    """``_relax_steps`` on one thread where the fibers are few (as ``_kernels``'s
    ``SERIAL_BELOW``): a step is short, and waking the pool for each of its kernels, on a
    busy machine, costs more than the step (seen: 109 fibers, 600 steps, 69 s on 2 threads
    against 9 s on 1). The result is the same on any number of threads."""
    if len(points) >= SERIAL_BELOW:
        return _relax_steps(points, run, must_fit, steps, patience)
    with _threads.using_threads(1):
        return _relax_steps(points, run, must_fit, steps, patience)


def _relax_steps(points, run, must_fit, steps, patience):
    """Collective rigid relaxation (points change in place); see ``_ck.relax_step``.

    Every fiber at once takes the rigid step (translation and small rotation) that opens
    its contacts, each by half its depth, and pushes its protruding vertices back in,
    in the least-squares sense; the clearance aimed at is a little more than needed so
    that the contacts open for good. Repeats until nothing overlaps or sticks out, for at
    most ``steps`` steps, or until the count of overlapping fibers has not reached a new
    low for ``patience`` steps. Returns the steps made."""
    g = run.grid
    nf = len(run.counts)
    which = np.arange(nf, dtype=np.int64)
    extra = _RELAX_EXTRA * float(np.mean(run.radii)) + 1e-9
    cap = np.maximum(run.radii, 1e-9)
    best, stall, n = None, 0, 0
    out = points.copy()
    while n < steps and len(which):
        mids, hsh = snapshot(points, run.offsets, run.pad + extra, run.fine + 2 * extra)
        depth = np.zeros(len(which))
        touched = np.zeros(len(which), bool)
        hit = np.zeros(nf, bool)
        _ck.relax_step(points, out, run.offsets, run.mids, which, mids, *hsh.args(),
                       run.radii, 1.0, run.gap, extra, run.margins, must_fit, g.values,
                       g.origin, float(g.h), cap, _RELAX_DAMPING, depth, touched, hit,
                       run.spin)  # fmt: skip
        left = int(touched.sum())
        if not left:
            break
        # Only fibers in a contact move; the others keep their vertices (out = points).
        moving = which[depth > 0]
        rows = vertex_ranges(run.offsets[moving], run.counts[moving])
        points[rows] = out[rows]
        which = np.flatnonzero(hit)
        n += 1
        if best is None or left < best:
            best, stall = left, 0
        else:
            stall += 1
            if stall >= patience:
                break
        log.debug("relax step %d: %d overlap or stick out, %d in contact, depth %.3g", n, left,
                  len(which), depth.sum())  # fmt: skip
    return n


def largest_free_set(points, run, over, overlapping):
    """``(F,)`` bool: a maximal set of the overlapping fibers of which no two overlap,
    chosen greedily from the least overlap up; dropping the rest leaves no overlap and
    keeps as many fibers as a greedy choice can."""
    bad = np.flatnonzero(overlapping)
    mids, hsh = run.snapshot(points)
    head, nb = _ck.conflict_graph(bad, points, mids, run.offsets, *hsh.args(), run.radii,
                                  run.gap, overlapping)  # fmt: skip
    rank = np.argsort(over[bad], kind="stable")
    return _ck.independent_set(bad, head, nb, rank, len(run.counts))


#: Random poses tried for each re-placed fiber (fewer when many are re-placed at once).
_POSES = 16


def re_place(points, bad, run, lengths, grid, fit_params, lo, hi, rng, must_fit, density=None,
             orient=None):  # fmt: skip
    """Give the fibers ``bad`` new poses (points and must_fit change in place).

    Each gets ``_POSES`` random poses (a random centre and orientation, rigid about the
    middle vertex, then the shape fit); it keeps the one that fits the shape with the
    least overlap with the fibers that stay, so that a re-placed fiber disturbs as few
    settled ones as it can. With ``orient``, each pose draws its axis from the fiber's
    kind and keeps it in the fit; the chosen pose's axis goes to ``orient.spin``."""
    off, counts = run.offsets, run.counts
    tries = max(1, min(_POSES, 2**18 // len(bad)))
    who = np.repeat(bad, tries)  # candidate t is a pose of fiber who[t]
    sub = counts[who]
    qoff = fiber_offsets(sub)
    src = vertex_ranges(off[who], sub)  # each candidate's vertices, from its fiber's
    centers = interior_points(grid, lo, hi, len(who), rng, density)
    if orient is None:
        rotations, cand = random_rotations(len(who), rng), None
    else:
        rotations, spin = orient.draw(who, centers, rng)
        cand = Kept(orient.orienter, orient.kinds[who], spin)
    posed = placement(points[src], sub, centers, rotations)
    keep_misfits = dataclasses.replace(fit_params, misfit="keep")
    again = fit_shape(posed, sub, lengths[who], grid, keep_misfits, rng=rng,
                      margins=run.margins[who], orient=cand)  # fmt: skip
    ignore = np.zeros(len(counts), bool)
    ignore[bad] = True
    _, hsh = run.snapshot(points)
    over = _ck.pose_overlap(again.points, qoff, who, points, *hsh.args(), run.radii, run.gap,
                            ignore)  # fmt: skip
    # Best pose of each fiber: fits first, then the least overlap, then the first drawn.
    rank = np.lexsort((np.arange(len(who)), over, ~again.fits, who))
    best = rank[np.arange(len(bad)) * tries]
    points[vertex_ranges(off[bad], counts[bad])] = again.points[
        vertex_ranges(qoff[best], counts[bad])
    ]
    must_fit[bad] = again.fits[best]
    if orient is not None:
        orient.spin[bad] = cand.spin[best]


def snapshot(points, offsets, pad, cell):
    """``(mids, hash)`` of ``points``: segment midpoints and their hash, cells of ``cell``."""
    mids = _ck.midpoints(points, offsets)
    return mids, _Hash(mids, offsets, pad, cell, *_box(points))


def _box(points):
    lo, hi = _ck.bounds(points)
    return lo - 1e-9, hi + 1e-9


def segment_lengths(points, offsets):
    """Longest segment of each fiber, ``(F,)``."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    seg = np.append(seg, 0.0)
    seg[offsets[1:] - 1] = 0.0  # the step from a fiber's last vertex to the next fiber's first
    return np.maximum.reduceat(seg, offsets[:-1])
