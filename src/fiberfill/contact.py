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

Rounds run in parallel without races. Each round takes a snapshot, hashes segment
midpoints in a uniform grid (cells as large as the farthest two fibers can reach each
other in one round, so a 3x3x3 block of cells holds every candidate), lists the active
fibers (those that overlap or stick out) and the pairs of them that could meet if both
moved, and picks a maximal independent set of that graph, greedily, in an order drawn
afresh each round from a fixed hash of (fiber, round). Only those fibers move, up to
``moves_per_round`` moves each; no two of them are within reach, so moving them at once
gives the same result as moving them one by one, in any order, on any number of threads:
the same seed gives the same aggregate bit for bit on 1 or 16 threads. (Letting every
active fiber move against the same snapshot, Jacobi style, deadlocks: two crossing fibers
both step away, then both step back.) Only fibers near a mover are checked again. Rounds
stop when nothing overlaps, after ``max_rounds``, or when the number of active fibers has
not reached a new low for ``patience`` rounds. Fibers still overlapping then follow the
misfit policy of ``FitParams``: ``"replace"`` re-places them at new random points and
tries again (``replace_tries`` times), then drops as few of the ones never freed as a
greedy choice can (a maximal set of them that do not overlap each other stays);
``"drop"`` does that at once; ``"keep"`` keeps them all (and the measures count them).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from . import _contact_kernels as _ck
from ._util import FiberfillError, check_finite
from .fit import FitParams
from .fit import fit as fit_shape
from .place import interior_points, placement, random_rotations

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
        Translation step; None: the fit's step (one segment of each fiber by default).
    rot_step : float or None
        Rotation step in radians; None: the fit's (``Δ / (l / 2)``, at most 0.5).
    moves_per_round : int
        Moves each overlapping fiber makes against one frozen snapshot.
    max_rounds : int
        Cap on the rounds of one pass.
    patience : int
        Stop a pass when the count of overlapping fibers has not reached a new low for
        this many rounds.
    """

    gap: float = 0.0
    step: float | None = None
    rot_step: float | None = None
    moves_per_round: int = 1
    max_rounds: int = 300
    patience: int = 10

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
        for key in ("moves_per_round", "max_rounds", "patience"):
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


def _offsets(counts):
    out = np.zeros(len(counts) + 1, np.int64)
    np.cumsum(counts, out=out[1:])
    return out


class _Hash:
    """A segment-midpoint hash of one snapshot, with cells of at least ``cell``."""

    def __init__(self, mids, offsets, cell, lo, hi):
        dims = np.floor((hi - lo) / cell).astype(np.int64) + 1
        while int(np.prod(dims)) > _MAX_CELLS:
            cell *= 1.25
            dims = np.floor((hi - lo) / cell).astype(np.int64) + 1
        self.lo, self.cell, self.dims = lo, float(cell), dims
        self.order, self.start = _ck.segment_hash(mids, offsets, lo, self.cell, dims)


def _priorities(nf, round_):
    """``(F,)`` uint64: a fixed pseudo-random rank of every fiber for one round (splitmix64),
    so that which of two neighbours moves first changes from round to round."""
    with np.errstate(over="ignore"):
        z = np.arange(nf, dtype=np.uint64) + np.uint64(round_ + 1) * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


class _Pass:
    """Arrays shared by the rounds of one call to ``resolve_contacts``."""

    def __init__(self, counts, radii, margins, steps, rots, gap, k_moves, grid, seg_len):
        self.counts = counts
        self.offsets = _offsets(counts)
        self.mids = counts // 2
        self.fiber_of = np.repeat(np.arange(len(counts), dtype=np.int64), counts)
        self.radii, self.margins = radii, margins
        self.steps, self.rots = steps, rots
        self.gap, self.k_moves, self.grid = float(gap), int(k_moves), grid
        # A vertex moves at most max(step, rho * rot) per move, rho its distance to the
        # middle vertex (at most the longer half of the polyline).
        half = np.maximum(self.mids, counts - 1 - self.mids) * seg_len
        self.reach = self.k_moves * np.maximum(steps, half * rots) * (1 + 1e-6)
        self.seg_len = seg_len
        # Coarse cells cover the reach of a conflict (two fibers that both move); fine
        # cells the reach of an overlap on one snapshot.
        self.fine = float(2 * radii.max() + self.gap + seg_len.max())
        self.cell = self.fine + 2 * float(self.reach.max())

    def overlap(self, points, mids, which, box):
        """Overlap and clearance ``(len(which),)`` of the fibers ``which``."""
        fine = _Hash(mids, self.offsets, self.fine, *box)
        return _ck.overlap_state(
            points, mids, self.offsets, self.fiber_of, fine.order, fine.start, fine.lo,
            fine.cell, fine.dims, self.radii, self.gap, self.seg_len, which,
        )  # fmt: skip

    def protrusion(self, points, must_fit, which):
        """Protrusion ``(len(which),)`` of the fibers ``which`` (0 where not must_fit)."""
        prot = np.zeros(len(which))
        sub = np.flatnonzero(must_fit[which])
        if len(sub):
            g = self.grid
            prot[sub] = _ck.protrusion(points, self.offsets, which[sub], self.margins,
                                       g.values, g.origin, float(g.h))  # fmt: skip
        return prot

    def rounds(self, points, must_fit, max_rounds, patience, moved, round0):
        """Rounds of moves until nothing overlaps or sticks out (points change in place).

        Returns the rounds made and the final ``(overlap, protrusion, clearance)``, each
        ``(F,)``.
        """
        g = self.grid
        nf = len(self.counts)
        everyone = np.arange(nf, dtype=np.int64)
        mids = _ck.midpoints(points, self.offsets)
        box = _box(points)
        over, clear = self.overlap(points, mids, everyone, box)
        prot = self.protrusion(points, must_fit, everyone)
        best = None
        stall = 0
        n = 0
        while n < max_rounds:
            bad = (over > 0) | (prot > 0)
            active = np.flatnonzero(bad)
            if not len(active):
                break
            if best is None or len(active) < best:
                best, stall = len(active), 0
            else:
                stall += 1
                if stall >= patience:
                    break
            hsh = _Hash(mids, self.offsets, self.cell, *box)
            # Every active fiber moves once a round, colour class after colour class of
            # the conflict graph (greedy colouring, in an order drawn afresh each round):
            # within a class no two are within reach, so they move at once, race-free.
            # The hash stays valid for the round: its cells cover two reaches.
            snap = points.copy()
            head, nb = _ck.conflict_graph(
                active, snap, mids, self.offsets, self.fiber_of, hsh.order, hsh.start, hsh.lo,
                hsh.cell, hsh.dims, self.radii, self.gap, self.seg_len, self.reach, bad,
            )  # fmt: skip
            rank = np.argsort(_priorities(nf, round0 + n)[active], kind="stable")
            colour = _ck.colouring(active, head, nb, rank, nf)
            dirty = np.zeros(nf, bool)
            n_moved = 0
            for c in range(int(colour.max()) + 1):
                movers = active[colour == c]
                go = np.zeros(nf, bool)
                go[movers] = True
                if c:
                    snap = points.copy()
                    mids = _ck.midpoints(points, self.offsets)
                mv, _ = _ck.free_fibers(
                    points, snap, mids, self.offsets, movers, self.mids, self.steps, self.rots,
                    self.margins, must_fit, self.reach, self.fiber_of, hsh.order, hsh.start,
                    hsh.lo, hsh.cell, hsh.dims, self.radii, self.gap, self.seg_len, g.values,
                    g.origin, float(g.h), self.k_moves, go,
                )  # fmt: skip
                movers = movers[mv > 0]
                moved[movers] = True
                n_moved += len(movers)
                # Only fibers a mover could reach can have a new overlap; only movers a
                # new protrusion.
                _ck.near_fibers(movers, snap, mids, self.offsets, self.fiber_of, hsh.order,
                                hsh.start, hsh.lo, hsh.cell, hsh.dims, self.radii, self.gap,
                                self.seg_len, self.reach, dirty)  # fmt: skip
                prot[movers] = self.protrusion(points, must_fit, movers)
            mids = _ck.midpoints(points, self.offsets)
            box = _box(points)
            which = np.flatnonzero(dirty)
            over[which], clear[which] = self.overlap(points, mids, which, box)
            n += 1
            log.debug("contact round %d: %d active, %d moved", n, len(active), n_moved)
        return n, over, prot, clear


def _largest_free_set(points, run, over, overlapping):
    """``(F,)`` bool: a maximal set of the overlapping fibers of which no two overlap,
    chosen greedily from the least overlap up; dropping the rest leaves no overlap and
    keeps as many fibers as a greedy choice can."""
    bad = np.flatnonzero(overlapping)
    mids = _ck.midpoints(points, run.offsets)
    hsh = _Hash(mids, run.offsets, run.fine, *_box(points))
    head, nb = _ck.conflict_graph(
        bad, points, mids, run.offsets, run.fiber_of, hsh.order, hsh.start, hsh.lo, hsh.cell,
        hsh.dims, run.radii, run.gap, run.seg_len, np.zeros(len(run.counts)), overlapping,
    )  # fmt: skip
    rank = np.argsort(over[bad], kind="stable")
    return _ck.independent_set(bad, head, nb, rank, len(run.counts))


def _box(points):
    return points.min(axis=0) - 1e-9, points.max(axis=0) + 1e-9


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
    offsets = _offsets(counts)
    seg_len = _segment_lengths(points, offsets)
    cell = float(2 * radii.max() + gap + seg_len.max()) or 1.0
    mids = _ck.midpoints(points, offsets)
    hsh = _Hash(mids, offsets, cell, *_box(points))
    return _ck.overlap_state(
        points, mids, offsets, np.repeat(np.arange(len(counts), dtype=np.int64), counts),
        hsh.order, hsh.start, hsh.lo, hsh.cell, hsh.dims, radii, gap, seg_len,
        np.arange(len(counts)),
    )  # fmt: skip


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
    offsets = _offsets(counts)
    if margins is None:
        margins = radii.copy() if fit_params.margin is None else np.full(nf, fit_params.margin)
    margins = np.broadcast_to(np.asarray(margins, np.float64), (nf,)).copy()
    step = params.step if params.step is not None else fit_params.step
    rot = params.rot_step if params.rot_step is not None else fit_params.rot_step
    steps = lengths / (counts - 1) if step is None else np.full(nf, float(step))
    rots = steps / (0.5 * lengths) if rot is None else np.full(nf, float(rot))
    rots = np.minimum(rots, 0.5)
    if nf == 0:
        return ContactResult(points, np.ones(0, bool), np.zeros(0, bool), np.ones(0, bool),
                             0, 0, 0, math.inf, 0.0)  # fmt: skip
    if must_fit is None:
        must_fit = _ck.protrusion(points, offsets, np.arange(nf), margins, grid.values,
                                  grid.origin, float(grid.h)) == 0  # fmt: skip
    must_fit = np.ascontiguousarray(must_fit, dtype=np.bool_).reshape(nf).copy()

    run = _Pass(counts, radii, margins, steps, rots, params.gap, params.moves_per_round, grid,
                _segment_lengths(points, offsets))  # fmt: skip
    moved = np.zeros(nf, bool)
    rounds, over, prot, clear = run.rounds(
        points, must_fit, params.max_rounds, params.patience, moved, 0
    )
    stuck = (over > 0) | (prot > 0)
    replaced = 0
    policy = fit_params.misfit
    if policy == "replace":
        lo, hi = grid.bounds if bounds is None else bounds
        for _ in range(fit_params.replace_tries):
            bad = np.flatnonzero(stuck)
            if not len(bad):
                break
            replaced += len(bad)
            idx = np.concatenate([np.arange(offsets[f], offsets[f + 1]) for f in bad])
            sub = counts[bad]
            # A new random pose (rigid: about the middle vertex), then the shape fit.
            posed = placement(points[idx], sub, interior_points(grid, lo, hi, len(bad), rng),
                              random_rotations(len(bad), rng))  # fmt: skip
            again = fit_shape(
                posed,
                sub,
                lengths[bad],
                margins[bad],
                grid,
                dataclasses.replace(fit_params, misfit="keep", margin=None),
                rng=rng,
            )  # fit reads its radii argument only as margins; fmt: skip
            points[idx] = again.points
            must_fit[bad] = again.fits
            n, over, prot, clear = run.rounds(
                points, must_fit, params.max_rounds, params.patience, moved, rounds
            )
            rounds += n
            stuck = (over > 0) | (prot > 0)
    # Only overlap decides what the policy removes; a fiber that sticks out but touches
    # nothing is the shape fit's misfit, already handled there.
    overlapping = over > 0
    keep = np.ones(nf, bool)
    if policy in ("replace", "drop") and overlapping.any():
        keep = ~overlapping | _largest_free_set(points, run, over, overlapping)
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
    log.info(
        "contact: %d fibers, %d rounds, %d moved, %d re-placed, %d dropped, %d overlap, %.3f s",
        nf, rounds, int(moved.sum()), replaced, int((~keep).sum()), int(overlapping.sum()),
        seconds,
    )  # fmt: skip
    return ContactResult(
        points, keep, overlapping, fits, rounds, int(moved.sum()), replaced, min_clear, seconds
    )
