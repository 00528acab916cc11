"""Fiber–fiber non-penetration (beyond the paper: SPEC §8, issue 7).

The paper lets fibers pass through each other. Here every fiber is a tube of radius ``r``
around its polyline, and no two segments of different fibers may come closer than
``r_f + r_g + gap``. After the shape fit (``fit.py``), fibers that overlap another fiber
are moved rigidly by the same 12-move search (translate by ``±Δ`` along x, y, z; rotate
by ``±δ`` about x, y, z through the middle vertex) with an objective that puts the
overlap first: a move is better when its penalty

    P = sum over pairs (r_f + r_g + gap - distance)_+  +  sum over vertices (sdf + margin)_+

is smaller (the second sum only for fibers that fitted the shape, so they stay inside),
and, at equal penalty, when the paper's ``C = -sum sdf`` is larger.

Rounds run in parallel without races, Gauss–Seidel style. Each round takes a snapshot,
hashes segment midpoints in a uniform grid, and lists the active fibers (those that
overlap or stick out). They go to cubic blocks by their middle vertex, and the blocks to
8 colours by the parity of their indices; blocks are wider than two fibers' extents plus
what two fibers can reach in a round, so fibers in two blocks of one colour can never
meet. Colour after colour, the blocks of one colour run in parallel, one thread a block,
and within a block the fibers move one after another (``moves_per_round`` moves each),
each against the others where they are at that moment, in an order drawn afresh each
round from a fixed hash of (fiber, round). So the same seed gives the same aggregate bit
for bit on 1 or 16 threads. (Letting every active fiber move at once against the same
snapshot, Jacobi style, deadlocks: two crossing fibers both step away, then both step
back.) Only fibers near a mover are checked again.

The steps start as the fit's (one segment) and halve after a round that frees less than
a quarter of the active fibers, down to half the clearance two fibers need: big steps
free most fibers at once where few others are near, while in a crowd they only trade one
overlap for another and small steps slide fibers off each other. A pass stops when
nothing overlaps, after ``max_rounds``, when the number of active fibers has not reached
a new low for ``patience`` rounds, or when it has fallen by less than a quarter in
``patience`` rounds. Fibers still overlapping then follow the misfit policy of
``FitParams``: ``"replace"`` gives each of them the best of 16 random poses (fitted to
the shape, least overlap with the fibers that stay) and runs another pass, up to
``replace_tries`` times or until a try frees less than a quarter of the fibers it moved;
then it drops as few of the ones never freed as a greedy choice can (a maximal set of
them that do not overlap each other stays). ``"drop"`` does that at once; ``"keep"``
keeps them all (and the measures count them).

Where the first pass leaves fibers overlapping, a collective relaxation (issue 14) comes
before the policy, and after each re-placement in place of another pass: every fiber at
once takes the rigid step (a translation and a small rotation about its middle vertex)
that opens each of its contacts by half the depth and brings its protruding vertices
back in, in the least-squares sense (``_ck.relax_step``), until nothing overlaps or the
count of overlapping fibers stops falling. Fills that the first pass frees never reach
it. ``docs/contact.md`` gives the details and the fractions it reaches.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from .. import _threads
from .._util import FiberfillError, check_finite
from ..aggregate import fiber_offsets, vertex_ranges
from ..fit import FitParams
from ..fit import fit as fit_shape
from ..kernels import contact as _ck
from ..kernels.fit import SERIAL_BELOW
from ..place import interior_points, placement, random_rotations

__all__ = ["ContactParams", "ContactResult", "resolve_contacts", "contact_state"]

log = logging.getLogger(__name__)

#: The hash has at most this many cells; beyond it cells grow (memory: 8 bytes a cell).
_MAX_CELLS = 2**23


@dataclass(frozen=True)
class ContactParams:
    """Settings of the non-penetration pass.

    Parameters
    ----------
    gap : float
        Extra clearance between fiber surfaces: segments of fibers ``f`` and ``g`` must be
        at least ``r_f + r_g + gap`` apart.
    step : float or None
        First translation step; None: the fit's step (one segment of each fiber by
        default). It halves after slow rounds, down to ``r + gap / 2`` (half the clearance
        two fibers of the same radius need).
    rot_step : float or None
        First rotation step in radians; None: the fit's (``Δ / (l / 2)``, at most 0.5).
        It halves with the translation step.
    moves_per_round : int
        Moves each overlapping fiber makes in its turn of a round.
    max_rounds : int
        Cap on the rounds of one pass.
    patience : int
        Stop a pass when the count of overlapping fibers has not reached a new low for
        this many rounds, or has fallen by less than a quarter over them.
    relax_steps : int
        Where the first pass leaves fibers overlapping: at most this many steps of the
        collective relaxation (every fiber at once takes the rigid step that opens its
        contacts), before and between re-placements. 0: none (the pass of issue 7 alone,
        with its re-placement passes).
    relax_patience : int
        Stop a relaxation when the count of overlapping fibers has not reached a new low
        for this many steps.
    """

    gap: float = 0.0
    step: float | None = None
    rot_step: float | None = None
    moves_per_round: int = 1
    max_rounds: int = 300
    patience: int = 10
    relax_steps: int = 400
    relax_patience: int = 40

    def __post_init__(self):
        for key in ("gap", "step", "rot_step"):
            v = getattr(self, key)
            if v is not None and not (isinstance(v, int | float) and math.isfinite(v)):
                raise FiberfillError(f"contact {key} is {v!r}; it must be a finite number")
        if self.gap < 0:
            raise FiberfillError(f"contact gap is {self.gap}; it must be >= 0")
        if self.step is not None and self.step <= 0:
            raise FiberfillError(f"contact step is {self.step}; it must be > 0")
        if self.rot_step is not None and not 0 < self.rot_step < math.pi:
            raise FiberfillError(f"contact rotation step is {self.rot_step} rad; need (0, pi)")
        if (
            not isinstance(self.relax_steps, int)
            or isinstance(self.relax_steps, bool)
            or (self.relax_steps < 0)
        ):
            raise FiberfillError(
                f"contact relax_steps is {self.relax_steps!r}; it must be a whole number >= 0"
            )
        for key in ("moves_per_round", "max_rounds", "patience", "relax_patience"):
            v = getattr(self, key)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise FiberfillError(f"contact {key} is {v!r}; it must be a whole number >= 1")

    def as_dict(self) -> dict:
        return {
            "gap": self.gap,
            "step": self.step,
            "rot_step": self.rot_step,
            "moves_per_round": self.moves_per_round,
            "max_rounds": self.max_rounds,
            "patience": self.patience,
            "relax_steps": self.relax_steps,
            "relax_patience": self.relax_patience,
        }


@dataclass
class ContactResult:
    """What the non-penetration pass did.

    Attributes
    ----------
    points : (V', 3) float64
        Vertices after the pass (without the fibers it dropped).
    keep : (F,) bool
        Which input fibers are in ``points``.
    overlapping : (F,) bool
        Fibers that still overlap another (only where the policy is ``"keep"``).
    fits : (F,) bool
        Fibers with every vertex inside by the grid and their margin.
    rounds : int
        Rounds of all passes together.
    moved : int
        Fibers that moved at least once.
    replaced : int
        Re-placements made by the ``"replace"`` policy.
    min_clearance : float
        Smallest ``distance - (r_f + r_g + gap)`` over the pairs the hash found among the
        kept fibers (``inf`` where no two fibers are near); >= 0 means no overlap.
    seconds : float
        Wall time.
    """

    points: np.ndarray
    keep: np.ndarray
    overlapping: np.ndarray
    fits: np.ndarray
    rounds: int
    moved: int
    replaced: int
    min_clearance: float
    seconds: float

    def measures(self) -> dict:
        """The pass as JSON-serialisable measures (``contact_*`` keys)."""
        return {
            "contact_rounds": self.rounds,
            "contact_moved": self.moved,
            "contact_replaced": self.replaced,
            "contact_dropped": int((~self.keep).sum()),
            "overlapping_fibers": int(self.overlapping.sum()),
            "contact_min_clearance": (
                None if math.isinf(self.min_clearance) else float(self.min_clearance)
            ),
            "contact_seconds": self.seconds,
        }


class _Hash:
    """A segment-midpoint hash of one snapshot (``_ck.segment_hash``), with cells of at
    least ``cell``; ``pad (F,)`` is each fiber's ``r + s / 2 + slack``."""

    def __init__(self, mids, offsets, pad, cell, lo, hi):
        # At most about two cells a segment: emptier cells cost more to build and clear
        # than they save in a query.
        n_seg = int(offsets[-1]) - (len(offsets) - 1)
        most = min(_MAX_CELLS, max(4096, 2 * n_seg))
        dims = np.floor((hi - lo) / cell).astype(np.int64) + 1
        while int(np.prod(dims)) > most:
            cell *= 1.25
            dims = np.floor((hi - lo) / cell).astype(np.int64) + 1
        self.lo, self.cell, self.dims, self.pad = lo, float(cell), dims, pad
        self.start, self.seg, self.fib, self.dat = _ck.segment_hash(
            mids, offsets, pad, lo, self.cell, dims
        )

    def args(self):
        """The hash as the kernels take it: ``start, seg, fib, dat, lo, cell, dims, pad``."""
        return (self.start, self.seg, self.fib, self.dat, self.lo, self.cell, self.dims,
                self.pad)  # fmt: skip


def _priorities(fibers, round_):
    """uint64 per fiber index in ``fibers``: a fixed pseudo-random rank for one round
    (splitmix64), so that which of two neighbours moves first changes from round to round."""
    with np.errstate(over="ignore"):
        z = fibers.astype(np.uint64) + np.uint64(round_ + 1) * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


class _Pass:
    """Arrays shared by the rounds of one call to ``resolve_contacts``."""

    def __init__(self, points, counts, radii, margins, steps, rots, gap, k_moves, grid):
        self.counts = counts
        self.offsets = fiber_offsets(counts)
        self.mids = counts // 2
        self.radii, self.margins = radii, margins
        self.gap, self.k_moves, self.grid = float(gap), int(k_moves), grid
        self.seg_len = _segment_lengths(points, self.offsets)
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
        return _snapshot(points, self.offsets, self.pad, self.fine)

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
            mids, hsh = _snapshot(points, self.offsets, self.pad + self.reach, 0.5 * self.near)
            fibers, block_start, colour_start = self.blocks(points, active, round0 + n)
            dirty = np.zeros(nf, bool)
            mv = _ck.sweep(
                points, mids, self.offsets, fibers, block_start, colour_start, self.mids,
                self.steps, self.rots, self.margins, must_fit, self.reach, *hsh.args(),
                self.radii, self.gap, g.values, g.origin, float(g.h), self.k_moves, dirty,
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
_SHED_ROUNDS = 16


def _relax(points, run, must_fit, steps, patience):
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
        mids, hsh = _snapshot(points, run.offsets, run.pad + extra, run.fine + 2 * extra)
        depth = np.zeros(len(which))
        touched = np.zeros(len(which), bool)
        hit = np.zeros(nf, bool)
        _ck.relax_step(points, out, run.offsets, run.mids, which, mids, *hsh.args(),
                       run.radii, 1.0, run.gap, extra, run.margins, must_fit, g.values,
                       g.origin, float(g.h), cap, _RELAX_DAMPING, depth, touched, hit)  # fmt: skip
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


def _largest_free_set(points, run, over, overlapping):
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


def _re_place(points, bad, run, lengths, grid, fit_params, lo, hi, rng, must_fit, density=None):
    """Give the fibers ``bad`` new poses (points and must_fit change in place).

    Each gets ``_POSES`` random poses (a random centre and orientation, rigid about the
    middle vertex, then the shape fit); it keeps the one that fits the shape with the
    least overlap with the fibers that stay, so that a re-placed fiber disturbs as few
    settled ones as it can."""
    off, counts = run.offsets, run.counts
    tries = max(1, min(_POSES, 2**18 // len(bad)))
    who = np.repeat(bad, tries)  # candidate t is a pose of fiber who[t]
    sub = counts[who]
    qoff = fiber_offsets(sub)
    src = vertex_ranges(off[who], sub)  # each candidate's vertices, from its fiber's
    posed = placement(points[src], sub, interior_points(grid, lo, hi, len(who), rng, density),
                      random_rotations(len(who), rng))  # fmt: skip
    keep_misfits = dataclasses.replace(fit_params, misfit="keep")
    again = fit_shape(posed, sub, lengths[who], grid, keep_misfits, rng=rng,
                      margins=run.margins[who])  # fmt: skip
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


def _snapshot(points, offsets, pad, cell):
    """``(mids, hash)`` of ``points``: segment midpoints and their hash, cells of ``cell``."""
    mids = _ck.midpoints(points, offsets)
    return mids, _Hash(mids, offsets, pad, cell, *_box(points))


def _box(points):
    lo, hi = _ck.bounds(points)
    return lo - 1e-9, hi + 1e-9


def _segment_lengths(points, offsets):
    """Longest segment of each fiber, ``(F,)``."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    seg = np.append(seg, 0.0)
    seg[offsets[1:] - 1] = 0.0  # the step from a fiber's last vertex to the next fiber's first
    return np.maximum.reduceat(seg, offsets[:-1])


def contact_state(
    points: np.ndarray, counts: np.ndarray, radii: np.ndarray, *, gap: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """How much each fiber overlaps the others, through the segment hash.

    Parameters
    ----------
    points : (V, 3) float64
        Fiber vertices, fiber after fiber.
    counts : (F,) int64
        Vertices per fiber (each >= 2).
    radii : (F,) float64
        Fiber radii.
    gap : float
        Extra clearance required between fiber surfaces.

    Returns
    -------
    overlap : (F,) float64
        Sum over pairs (a segment of this fiber, a segment of another) of
        ``max(0, r_f + r_g + gap - distance)``; 0 where the fiber touches nothing.
    clearance : (F,) float64
        Smallest ``distance - (r_f + r_g + gap)`` to a segment of another fiber within the
        hash's reach (``inf`` where none is near).

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.array([[0, 0, 0], [1, 0, 0], [0.5, -0.5, 0.05], [0.5, 0.5, 0.05]], float)
    >>> overlap, clearance = contact_state(pts, [2, 2], [0.05, 0.05])
    >>> np.round(overlap, 3).tolist()
    [0.05, 0.05]
    """
    points, counts, radii = _check_fibers(points, counts, radii)
    gap = _check_gap(gap)
    if not len(counts):
        return np.zeros(0), np.zeros(0)
    offsets = fiber_offsets(counts)
    seg_len = _segment_lengths(points, offsets)
    cell = float(2 * radii.max() + gap + seg_len.max()) or 1.0
    mids, hsh = _snapshot(points, offsets, radii + 0.5 * seg_len, cell)
    return _ck.overlap_state(points, mids, offsets, *hsh.args(), radii, gap,
                             np.arange(len(counts)))  # fmt: skip


def _check_gap(gap):
    if not (isinstance(gap, int | float | np.floating) and math.isfinite(gap) and gap >= 0):
        raise FiberfillError(f"contact gap is {gap!r}; it must be a finite number >= 0")
    return float(gap)


def _check_fibers(points, counts, radii):
    points = np.ascontiguousarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise FiberfillError(f"fiber points have shape {points.shape}; need (V, 3)")
    check_finite("fiber points", points)
    counts = np.ascontiguousarray(counts, dtype=np.int64).ravel()
    if len(counts) and counts.min() < 2:
        raise FiberfillError("every fiber needs at least 2 vertices")
    if int(counts.sum()) != len(points):
        raise FiberfillError(
            f"fiber counts sum to {int(counts.sum())} but there are {len(points)} points"
        )
    radii = np.broadcast_to(np.asarray(radii, np.float64), counts.shape).copy()
    if len(radii) and (not np.isfinite(radii).all() or radii.min() < 0):
        raise FiberfillError("fiber radii must be finite numbers >= 0")
    return points, counts, radii


def resolve_contacts(
    points: np.ndarray,
    counts: np.ndarray,
    lengths: np.ndarray,
    radii: np.ndarray,
    grid,
    params: ContactParams | None = None,
    fit_params: FitParams | None = None,
    *,
    rng: np.random.Generator,
    must_fit: np.ndarray | None = None,
    margins: np.ndarray | None = None,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
    progress=None,
    density=None,
) -> ContactResult:
    """Move fibers rigidly until no two of them overlap (see the module notes).

    Parameters
    ----------
    points : (V, 3) float64
        Fitted fiber vertices (not modified).
    counts : (F,) int64
        Vertices per fiber.
    lengths, radii : (F,) float64
        Fiber lengths (for the default steps) and radii (the tubes that must not meet).
    grid : SDFGrid
        The shape's signed distance, to keep fibers inside while they move.
    params : ContactParams, optional
        Gap, steps and round caps (default ``ContactParams()``).
    fit_params : FitParams, optional
        The fit's steps, margin, move cap and misfit policy, reused here (default
        ``FitParams()``).
    rng : Generator
        Draws the new poses of the ``"replace"`` policy.
    must_fit : (F,) bool, optional
        Fibers that must stay inside (default: those inside by their margin now).
    margins : (F,) float64, optional
        Inside margins (default: the fit's: the radius, or ``fit_params.margin``).
    bounds : (lo, hi), optional
        Box to draw new centres in; default the grid's box.
    progress : callable, optional
        ``progress(fraction)``: after each round, the share of the fibers active in the
        first round that are free (it can fall back after re-placements); 1 at the end.
    density : density field, optional
        New centres of re-placed fibers follow it (``density.py``).

    Returns
    -------
    ContactResult

    Examples
    --------
    >>> import fiberfill as ff
    >>> agg = ff.fill(ff.builtin("sphere"), 64, radius=0.2, no_overlap=True, rng=1)
    >>> agg.measures["overlapping_fibers"]
    0
    """
    t0 = time.perf_counter()
    points, counts, radii = _check_fibers(points, counts, radii)
    points = points.copy()
    nf = len(counts)
    lengths = np.broadcast_to(np.asarray(lengths, np.float64), (nf,)).copy()
    if nf and (not np.isfinite(lengths).all() or lengths.min() <= 0):
        raise FiberfillError("fiber lengths must be finite numbers > 0")
    params = ContactParams() if params is None else params
    fit_params = FitParams() if fit_params is None else fit_params
    if not isinstance(params, ContactParams):
        raise FiberfillError(f"contact params are {params!r}; need a ContactParams")
    offsets = fiber_offsets(counts)
    # The fit's steps, unless the contact pass has its own.
    moving = dataclasses.replace(
        fit_params,
        step=fit_params.step if params.step is None else params.step,
        rot_step=fit_params.rot_step if params.rot_step is None else params.rot_step,
    )
    steps, rots, default_margins = moving.per_fiber(lengths, counts, radii)
    margins = default_margins if margins is None else margins
    margins = np.broadcast_to(np.asarray(margins, np.float64), (nf,)).copy()
    if nf == 0:
        return ContactResult(points, np.ones(0, bool), np.zeros(0, bool), np.ones(0, bool),
                             0, 0, 0, math.inf, 0.0)  # fmt: skip
    if must_fit is None:
        must_fit = _ck.protrusion(points, offsets, np.arange(nf), margins, grid.values,
                                  grid.origin, float(grid.h)) == 0  # fmt: skip
    must_fit = np.ascontiguousarray(must_fit, dtype=np.bool_).reshape(nf).copy()

    run = _Pass(points, counts, radii, margins, steps, rots, params.gap, params.moves_per_round,
                grid)  # fmt: skip
    run.progress = progress
    moved = np.zeros(nf, bool)
    rounds, over, prot, clear = run.rounds(
        points, must_fit, params.max_rounds, params.patience, moved, 0
    )
    stuck = (over > 0) | (prot > 0)
    replaced = 0
    policy = fit_params.misfit
    lo, hi = grid.bounds if bounds is None else bounds
    everyone = np.arange(nf, dtype=np.int64)
    if stuck.any() and params.relax_steps:
        tries = fit_params.replace_tries if policy == "replace" else 0
        for attempt in range(tries + 1):
            before = points.copy()
            # After re-placements only the re-placed fibers and their neighbours are far
            # from settled: a quarter of the steps.
            steps = params.relax_steps if attempt == 0 else max(1, params.relax_steps // 4)
            _relax(points, run, must_fit, steps, params.relax_patience)
            moved |= np.logical_or.reduceat((points != before).any(axis=1), offsets[:-1])
            over, clear = run.overlap(points, everyone)
            prot = run.protrusion(points, must_fit, everyone)
            stuck = (over > 0) | (prot > 0)
            log.info("contact: after relaxation %d, %d stuck", attempt, int(stuck.sum()))
            if not stuck.any() or attempt == tries:
                break
            bad = np.flatnonzero(stuck)
            replaced += len(bad)
            _re_place(points, bad, run, lengths, grid, fit_params, lo, hi, rng, must_fit, density)
    elif policy == "replace":
        for _ in range(fit_params.replace_tries):
            bad = np.flatnonzero(stuck)
            if not len(bad):
                break
            replaced += len(bad)
            _re_place(points, bad, run, lengths, grid, fit_params, lo, hi, rng, must_fit, density)
            n, over, prot, clear = run.rounds(
                points, must_fit, params.max_rounds, params.patience, moved, rounds
            )
            rounds += n
            stuck = (over > 0) | (prot > 0)
            # Re-placing at random recreates a crowd as dense as the one it replaced: stop
            # when a try frees less than a quarter of the fibers it moved.
            if 4 * int(stuck.sum()) > 3 * len(bad):
                break
    # Only overlap decides what the policy removes; a fiber that sticks out but touches
    # nothing is the shape fit's misfit, already handled there.
    overlapping = over > 0
    keep = np.ones(nf, bool)
    if policy in ("replace", "drop") and overlapping.any() and params.relax_steps:
        # Shed and relax: drop the eighth of the overlapping fibers that overlap most and
        # relax the others, again and again, so that a fraction too high to hold keeps
        # about what the relaxation can hold, not the far fewer that one maximal free
        # set of the overlapping fibers keeps.
        for _ in range(_SHED_ROUNDS):
            bad = np.flatnonzero(overlapping)
            if not len(bad):
                break
            worst = bad[np.argsort(-over[bad], kind="stable")][: -(-len(bad) // 8)]
            keep[worst] = False
            sub = np.flatnonzero(keep)
            rows = np.repeat(keep, counts)
            part = _Pass(points[rows], counts[sub], radii[sub], run.margins[sub],
                         run.full_steps[sub], run.full_rots[sub], params.gap,
                         params.moves_per_round, grid)  # fmt: skip
            kept_points = np.ascontiguousarray(points[rows])
            _relax(kept_points, part, must_fit[sub], max(1, params.relax_steps // 4),
                   params.relax_patience)  # fmt: skip
            changed = (kept_points != points[rows]).any(axis=1)
            moved[sub] |= np.logical_or.reduceat(changed, part.offsets[:-1])
            points[rows] = kept_points
            everyone_kept = np.arange(len(sub), dtype=np.int64)
            over = np.zeros(nf)
            over[sub], clear[sub] = part.overlap(kept_points, everyone_kept)
            prot[sub] = part.protrusion(kept_points, must_fit[sub], everyone_kept)
            overlapping = np.zeros(nf, bool)
            overlapping[sub] = over[sub] > 0
            log.info("contact: shed %d, %d overlap", len(worst), int(overlapping.sum()))
    if policy in ("replace", "drop") and overlapping.any():
        keep &= ~overlapping | _largest_free_set(points, run, over, overlapping)
    if not keep.all():
        points = points[np.repeat(keep, counts)]
        # Dropping fibers cannot create overlap, only remove it; the clearance is read
        # again without the dropped ones.
        overlapping = np.zeros(nf, bool)
        clear = np.full(nf, math.inf)
        if keep.any():
            clear[keep] = contact_state(points, counts[keep], radii[keep], gap=params.gap)[1]
    live = keep & ~overlapping
    min_clear = float(clear[live].min()) if live.any() else math.inf
    fits = keep & (prot == 0) & must_fit
    seconds = time.perf_counter() - t0
    if progress is not None:
        progress(1.0)
    log.info(
        "contact: %d fibers, %d rounds, %d moved, %d re-placed, %d dropped, %d overlap, %.3f s",
        nf, rounds, int(moved.sum()), replaced, int((~keep).sum()), int(overlapping.sum()),
        seconds,
    )  # fmt: skip
    return ContactResult(
        points, keep, overlapping, fits, rounds, int(moved.sum()), replaced, min_clear, seconds
    )
