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

from .._util import FiberfillError, check_finite
from ..aggregate import fiber_offsets
from ..fit import FitParams
from ..kernels import contact as _ck
from .contact_pass import (
    SHED_ROUNDS,
    Pass,
    largest_free_set,
    re_place,
    relax,
    segment_lengths,
    snapshot,
)

__all__ = ["ContactParams", "ContactResult", "resolve_contacts", "contact_state"]

log = logging.getLogger(__name__)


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
    seg_len = segment_lengths(points, offsets)
    cell = float(2 * radii.max() + gap + seg_len.max()) or 1.0
    mids, hsh = snapshot(points, offsets, radii + 0.5 * seg_len, cell)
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
    orient=None,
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
    orient : orientation.Kept, optional
        The axis each fiber keeps: it turns only about it, and a re-placed one draws a new
        axis from its kind's distribution (``orient.spin`` is updated in place).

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
    lengths, params, fit_params, steps, rots, margins = _settings(
        lengths, counts, radii, params, fit_params, margins
    )
    offsets = fiber_offsets(counts)
    if nf == 0:
        return ContactResult(points, np.ones(0, bool), np.zeros(0, bool), np.ones(0, bool),
                             0, 0, 0, math.inf, 0.0)  # fmt: skip
    if must_fit is None:
        must_fit = _ck.protrusion(points, offsets, np.arange(nf), margins, grid.values,
                                  grid.origin, float(grid.h)) == 0  # fmt: skip
    must_fit = np.ascontiguousarray(must_fit, dtype=np.bool_).reshape(nf).copy()

    run = Pass(points, counts, radii, margins, steps, rots, params.gap, params.moves_per_round,
               grid, None if orient is None else orient.spin)  # fmt: skip
    run.progress = progress
    moved = np.zeros(nf, bool)
    rounds, over, prot, clear = run.rounds(
        points, must_fit, params.max_rounds, params.patience, moved, 0
    )
    lo, hi = grid.bounds if bounds is None else bounds
    free = _Freeing(run, points, must_fit, moved, params, fit_params, grid, (lo, hi), rng,
                    lengths, density, offsets, orient)  # fmt: skip
    rounds, over, prot, clear, replaced = free.stuck_ones(rounds, over, prot, clear)
    policy = fit_params.misfit
    # Only overlap decides what the policy removes; a fiber that sticks out but touches
    # nothing is the shape fit's misfit, already handled there.
    overlapping = over > 0
    keep = np.ones(nf, bool)
    if policy in ("replace", "drop") and overlapping.any() and params.relax_steps:
        overlapping, over = free.shed(keep, over, prot, clear, counts, radii)
    if policy in ("replace", "drop") and overlapping.any():
        keep &= ~overlapping | largest_free_set(points, run, over, overlapping)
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


def _settings(lengths, counts, radii, params, fit_params, margins):
    """The pass's lengths, parameters, per-fiber steps and margins, checked: the fit's
    steps unless the contact pass has its own."""
    nf = len(counts)
    lengths = np.broadcast_to(np.asarray(lengths, np.float64), (nf,)).copy()
    if nf and (not np.isfinite(lengths).all() or lengths.min() <= 0):
        raise FiberfillError("fiber lengths must be finite numbers > 0")
    params = ContactParams() if params is None else params
    fit_params = FitParams() if fit_params is None else fit_params
    if not isinstance(params, ContactParams):
        raise FiberfillError(f"contact params are {params!r}; need a ContactParams")
    moving = dataclasses.replace(
        fit_params,
        step=fit_params.step if params.step is None else params.step,
        rot_step=fit_params.rot_step if params.rot_step is None else params.rot_step,
    )
    steps, rots, default_margins = moving.per_fiber(lengths, counts, radii)
    margins = default_margins if margins is None else margins
    margins = np.broadcast_to(np.asarray(margins, np.float64), (nf,)).copy()
    return lengths, params, fit_params, steps, rots, margins


class _Freeing:
    """The phases of ``resolve_contacts`` after its first rounds, on one set of fibers:
    free the stuck ones (relax, re-place), then shed the fibers that overlap most."""

    def __init__(self, run, points, must_fit, moved, params, fit_params, grid, box, rng,
                 lengths, density, offsets, orient=None):  # fmt: skip
        self.run, self.points, self.must_fit, self.moved = run, points, must_fit, moved
        self.params, self.fit_params, self.grid, self.box = params, fit_params, grid, box
        self.rng, self.lengths, self.density, self.offsets = rng, lengths, density, offsets
        self.orient = orient

    def _re_place(self, bad):
        lo, hi = self.box
        re_place(self.points, bad, self.run, self.lengths, self.grid, self.fit_params, lo, hi,
                 self.rng, self.must_fit, self.density, self.orient)  # fmt: skip

    def stuck_ones(self, rounds, over, prot, clear):
        """Relax the stuck fibers (re-placing those still stuck, under ``replace``), or
        without relaxation re-place them and run rounds again; returns ``(rounds, over,
        prot, clear, replaced)``."""
        points, run, must_fit, params = self.points, self.run, self.must_fit, self.params
        policy = self.fit_params.misfit
        everyone = np.arange(len(must_fit), dtype=np.int64)
        stuck = (over > 0) | (prot > 0)
        replaced = 0
        if stuck.any() and params.relax_steps:
            tries = self.fit_params.replace_tries if policy == "replace" else 0
            for attempt in range(tries + 1):
                before = points.copy()
                # After re-placements only the re-placed fibers and their neighbours are
                # far from settled: a quarter of the steps.
                steps = params.relax_steps if attempt == 0 else max(1, params.relax_steps // 4)
                relax(points, run, must_fit, steps, params.relax_patience)
                changed = (points != before).any(axis=1)
                self.moved |= np.logical_or.reduceat(changed, self.offsets[:-1])
                over, clear = run.overlap(points, everyone)
                prot = run.protrusion(points, must_fit, everyone)
                stuck = (over > 0) | (prot > 0)
                log.info("contact: after relaxation %d, %d stuck", attempt, int(stuck.sum()))
                if not stuck.any() or attempt == tries:
                    break
                bad = np.flatnonzero(stuck)
                replaced += len(bad)
                self._re_place(bad)
        elif policy == "replace":
            for _ in range(self.fit_params.replace_tries):
                bad = np.flatnonzero(stuck)
                if not len(bad):
                    break
                replaced += len(bad)
                self._re_place(bad)
                n, over, prot, clear = run.rounds(
                    points, must_fit, params.max_rounds, params.patience, self.moved, rounds
                )
                rounds += n
                stuck = (over > 0) | (prot > 0)
                # Re-placing at random recreates a crowd as dense as the one it replaced:
                # stop when a try frees less than a quarter of the fibers it moved.
                if 4 * int(stuck.sum()) > 3 * len(bad):
                    break
        return rounds, over, prot, clear, replaced

    def shed(self, keep, over, prot, clear, counts, radii):
        """Shed and relax: drop the eighth of the overlapping fibers that overlap most and
        relax the others, again and again, so that a fraction too high to hold keeps about
        what the relaxation can hold, not the far fewer that one maximal free set of the
        overlapping fibers keeps. Updates ``keep``, ``prot`` and ``clear`` in place; returns
        the fibers that still overlap and the overlaps."""
        points, run, must_fit, params = self.points, self.run, self.must_fit, self.params
        nf = len(keep)
        overlapping = over > 0
        for _ in range(SHED_ROUNDS):
            bad = np.flatnonzero(overlapping)
            if not len(bad):
                break
            worst = bad[np.argsort(-over[bad], kind="stable")][: -(-len(bad) // 8)]
            keep[worst] = False
            sub = np.flatnonzero(keep)
            rows = np.repeat(keep, counts)
            part = Pass(points[rows], counts[sub], radii[sub], run.margins[sub],
                        run.full_steps[sub], run.full_rots[sub], params.gap,
                        params.moves_per_round, self.grid,
                        None if run.spin is None else run.spin[sub])  # fmt: skip
            kept_points = np.ascontiguousarray(points[rows])
            relax(kept_points, part, must_fit[sub], max(1, params.relax_steps // 4),
                  params.relax_patience)  # fmt: skip
            changed = (kept_points != points[rows]).any(axis=1)
            self.moved[sub] |= np.logical_or.reduceat(changed, part.offsets[:-1])
            points[rows] = kept_points
            everyone_kept = np.arange(len(sub), dtype=np.int64)
            over = np.zeros(nf)
            over[sub], clear[sub] = part.overlap(kept_points, everyone_kept)
            prot[sub] = part.protrusion(kept_points, must_fit[sub], everyone_kept)
            overlapping = np.zeros(nf, bool)
            overlapping[sub] = over[sub] > 0
            log.info("contact: shed %d, %d overlap", len(worst), int(overlapping.sum()))
        return overlapping, over
