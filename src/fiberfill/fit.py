"""Adjustment (paper §3.2.2, SPEC §5) and what to do with fibers that cannot fit.

Only fibers with a vertex outside are adjusted. Each evaluates 12 rigid moves (translate
by ``±step`` along x, y, z; rotate by ``±rot_step`` about x, y, z through its middle
vertex) and takes the one that maximises ``C = -sum sdf`` over its vertices, until all its
vertices are inside, or the best move would return it to a pose it already had (the
paper's rule: then it can never fit), or it has made ``max_moves`` moves. Fibers do not
interact, so each runs its own loop, in parallel; ``I``, the paper's round count, is the
largest number of moves any fiber made.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ._util import FiberfillError
from .aggregate import fiber_offsets, vertex_index
from .kernels import fit as _kernels
from .place import interior_points, random_rotations

__all__ = ["FitParams", "FitResult", "fit", "MISFIT_POLICIES"]

log = logging.getLogger(__name__)

MISFIT_POLICIES = ("replace", "keep", "drop")

#: The default rotation step ``Δ / (l / 2)`` is at most this many radians: a fiber of few
#: vertices (``Δ = l / 3`` for 4) would otherwise turn by more than a radian a move. A
#: rotation step that is given is used as given.
DEFAULT_ROT_STEP_MAX = 0.5

#: Convergence histories are kept only up to this many moves, for this many fibers.
_HISTORY_MOVES = 256
_HISTORY_FIBERS = 200_000
#: The fibers to adjust are taken along a Z-order curve of cubes of this many grid cells
#: (``spatial_order``): at a million fibers the fit runs about a third faster.
SPATIAL_CELLS = 2.0


@dataclass(frozen=True)
class FitParams:
    """Settings of the adjustment.

    Parameters
    ----------
    step : float or None
        Translation step Δ in shape units; None: one segment of each fiber,
        ``l / (n - 1)`` (see docs/method.md for how this default was chosen).
    rot_step : float or None
        Rotation step δ in radians; None: ``Δ / (l / 2)``, so a fiber's tip moves about Δ
        (at most ``DEFAULT_ROT_STEP_MAX``). Coarse levels of ``schedule`` multiply it too,
        up to ``_kernels.COARSE_ROT_STEP_MAX`` (never below δ).
    max_moves : int
        Cap on the moves of one fiber.
    margin : float or None
        A fiber fits when every vertex has ``sdf <= -margin``; None: the fiber's radius,
        so that the fiber's tube, not only its axis, lies inside.
    misfit : str
        ``"replace"`` (default: re-place a fiber that cannot fit at a new random point and
        orientation and fit it again, up to ``replace_tries`` times; one that never fits
        keeps its least protruding try), ``"keep"`` (the paper: leave it where it
        stopped) or ``"drop"`` (remove it).
    replace_tries : int
        Rounds of re-placement for the ``"replace"`` policy.
    schedule : tuple of float
        Step multipliers, coarse to fine: the search runs at ``schedule[0] * step``
        until it stops, then at the next entry, ending at ``step``. ``(1,)`` is the
        paper's single-step search; the default ``(4, 1)`` reaches the same fit with
        about a third of the moves (see BENCHMARKS.md).
    """

    step: float | None = None
    rot_step: float | None = None
    max_moves: int = 2000
    margin: float | None = None
    misfit: str = "replace"
    replace_tries: int = 8
    schedule: tuple[float, ...] = (4.0, 1.0)

    def __post_init__(self):
        sched = tuple(float(v) for v in np.atleast_1d(self.schedule))
        if not sched or not all(math.isfinite(v) and v > 0 for v in sched):
            raise FiberfillError(
                f"step schedule is {self.schedule!r}; it needs one or more multipliers > 0"
            )
        object.__setattr__(self, "schedule", sched)
        for key in ("step", "rot_step", "margin"):
            v = getattr(self, key)
            if v is not None and not (isinstance(v, int | float) and math.isfinite(v)):
                raise FiberfillError(f"fit {key} is {v!r}; it must be a finite number")
        if self.step is not None and self.step <= 0:
            raise FiberfillError(f"translation step is {self.step}; it must be > 0")
        if self.rot_step is not None and not 0 < self.rot_step < math.pi:
            raise FiberfillError(f"rotation step is {self.rot_step} rad; it must be in (0, pi)")
        if self.margin is not None and self.margin < 0:
            raise FiberfillError(f"fit margin is {self.margin}; it must be >= 0")
        if not isinstance(self.max_moves, int) or self.max_moves < 0:
            raise FiberfillError(f"max moves is {self.max_moves!r}; it must be an integer >= 0")
        if self.misfit not in MISFIT_POLICIES:
            raise FiberfillError(
                f"misfit policy {self.misfit!r} is unknown; use one of {', '.join(MISFIT_POLICIES)}"
            )
        if not isinstance(self.replace_tries, int) or self.replace_tries < 0:
            raise FiberfillError(f"replace tries is {self.replace_tries!r}; it must be >= 0")

    def per_fiber(
        self, lengths: np.ndarray, counts: np.ndarray, radii: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """The steps and margins each fiber moves with: the one place they are worked out.

        Parameters
        ----------
        lengths : (F,) float64
        counts : (F,) int64
            Vertices per fiber.
        radii : (F,) float64, optional
            The default margins (``margin`` None).

        Returns
        -------
        steps, rot_steps : (F,) float64
            Translation step Δ and rotation step δ (radians).
        margins : (F,) float64 or None
            ``margin`` for every fiber, or the radii; None when neither is known.
        """
        lengths = np.asarray(lengths, np.float64)
        nf = len(lengths)
        counts = np.asarray(counts, np.int64)
        if self.step is None:
            steps = lengths / (counts - 1)
        else:
            steps = np.full(nf, float(self.step))
        if self.rot_step is None:
            rots = np.minimum(steps / (0.5 * lengths), DEFAULT_ROT_STEP_MAX)
        else:
            rots = np.full(nf, float(self.rot_step))
        if self.margin is not None:
            margins = np.full(nf, float(self.margin))
        elif radii is not None:
            margins = np.broadcast_to(np.asarray(radii, np.float64), (nf,)).copy()
        else:
            margins = None
        return steps, rots, margins

    def as_dict(self) -> dict:
        return {
            "step": self.step,
            "rot_step": self.rot_step,
            "max_moves": self.max_moves,
            "margin": self.margin,
            "misfit": self.misfit,
            "replace_tries": self.replace_tries,
            "schedule": list(self.schedule),
        }


@dataclass
class FitResult:
    """What the adjustment did.

    Attributes
    ----------
    points : (V', 3) float64
        Fitted vertices (fewer fibers than given where the policy dropped some).
    keep : (F,) bool
        Which input fibers are in ``points``.
    moves : (F,) int64
        Moves each fiber made in the first pass.
    fits : (F,) bool
        Whether each fiber ended with every vertex inside by the grid and margin.
    rounds : int
        ``I``: the largest number of moves in the first pass.
    replaced : int
        Re-placements made by the ``"replace"`` policy.
    seconds, replace_seconds : float
        Wall time of the first pass and of the re-placement rounds.
    convergence : (R,) float64 or None
        Share of vertices inside after each round of the first pass.
    inside_before : float
        Share of vertices inside (by the grid) before the adjustment.
    """

    points: np.ndarray
    keep: np.ndarray
    moves: np.ndarray
    fits: np.ndarray
    rounds: int
    replaced: int
    seconds: float
    replace_seconds: float
    convergence: np.ndarray | None
    inside_before: float = 1.0


def _worst(points, counts, margins, grid):
    """Largest ``sdf + margin`` of each fiber of ``points`` (by the grid)."""
    return grid.fiber_worst(points, fiber_offsets(counts), margins)[0]


def _spread3(v):
    """The bits of ``v (N,) uint64`` (below 2**21) spread to every third bit."""
    v = v & np.uint64(0x1FFFFF)
    for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                        (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):  # fmt: skip
        v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    return v


def spatial_order(centres: np.ndarray, lo: np.ndarray, cell: float) -> np.ndarray:
    """The order ``(N,)`` that walks ``centres (N, 3)`` along a Z-order (Morton) curve of
    cubes of side ``cell``: fibers taken in it sample the same grid cells one after
    another, from the processor's cache."""
    ijk = np.clip((centres - lo) * (1.0 / cell), 0, 2**21 - 1).astype(np.uint64)
    code = (_spread3(ijk[:, 0]) << np.uint64(2)) | (_spread3(ijk[:, 1]) << np.uint64(1))
    code |= _spread3(ijk[:, 2])
    return np.argsort(code, kind="stable")


def _adjust(points, offsets, which, mids, steps, rots, margins, grid, params, history,
            spin=None):  # fmt: skip
    hist = np.zeros((len(which), history), np.int32)
    moves, status = _kernels.fit_fibers(
        points,
        offsets,
        which,
        mids,
        steps,
        rots,
        margins,
        grid.values,
        grid.origin,
        float(grid.h),
        int(params.max_moves),
        np.asarray(params.schedule, np.float64),
        hist,
        spin,
    )
    return moves, status, hist


def fit(
    points: np.ndarray,
    counts: np.ndarray,
    lengths: np.ndarray,
    grid,
    params: FitParams | None = None,
    *,
    rng: np.random.Generator,
    radii: np.ndarray | None = None,
    margins: np.ndarray | None = None,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
    progress: Callable[[float], None] | None = None,
    copy: bool = True,
    density=None,
    orient=None,
) -> FitResult:
    """Adjust posed fibers until they fit inside the grid's shape.

    Parameters
    ----------
    points : (V, 3) float64
        Posed fiber vertices (not modified).
    counts : (F,) int64
        Vertices per fiber.
    lengths : (F,) float64
    grid : SDFGrid
    params : FitParams, optional
        Default ``FitParams()``.
    rng : Generator
        Draws the new poses of the ``"replace"`` policy.
    radii : (F,) float64, optional
        Fiber radii: the margins when ``params.margin`` is None.
    margins : (F,) float64, optional
        Each fiber's inside margin, replacing ``params.margin`` and ``radii``: a fiber fits
        when every vertex has ``sdf <= -margin``. A negative margin lets that fiber stick
        out by up to its size (the fuzz of ``pipeline.fill``).
    bounds : (lo, hi), optional
        Box to draw new centres in; default the grid's box.
    progress : callable, optional
        Called with the fraction of fibers done.
    copy : bool
        False lets the fit work in ``points`` itself (float64, C-contiguous), saving a copy.
    density : density field, optional
        New centres of the ``"replace"`` policy follow it (``density.py``).
    orient : orientation.Kept, optional
        The axis each fiber keeps (beyond the paper): such a fiber turns only about it, and
        a re-placed one draws a new axis from its kind's distribution (``orient.spin`` is
        updated in place).
    """
    params = FitParams() if params is None else params
    points = np.array(points, dtype=np.float64, copy=copy, order="C")
    counts = np.asarray(counts, np.int64)
    nf = len(counts)
    offsets = fiber_offsets(counts)
    mids = counts // 2
    steps, rots, default_margins = params.per_fiber(lengths, counts, radii)
    margins = _margins(margins, default_margins, nf)
    active, inside_before = _outside(points, offsets, mids, margins, grid)
    history = _HISTORY_MOVES + 1 if 0 < len(active) <= _HISTORY_FIBERS else 0

    t0 = time.perf_counter()
    spin = None if orient is None else orient.spin
    moves, fits, hist_all = _adjust_active(points, offsets, active, mids, steps, rots, margins,
                                           grid, params, history, progress, spin)  # fmt: skip
    seconds = time.perf_counter() - t0
    rounds = int(moves.max()) if nf else 0
    convergence = None
    if history:
        convergence = _convergence(counts, active, hist_all, rounds)

    # The misfit policy.
    t1 = time.perf_counter()
    replaced = 0
    keep = np.ones(nf, bool)
    if params.misfit == "replace" and params.replace_tries > 0:
        lo, hi = grid.bounds if bounds is None else bounds
        replaced = _replace_misfits(points, offsets, counts, fits, steps, rots, margins, grid,
                                    params, rng, lo, hi, density, orient)  # fmt: skip
    elif params.misfit == "drop":
        keep = fits.copy()
        points = points[np.repeat(keep, counts)]
    replace_seconds = time.perf_counter() - t1
    if progress is not None:
        progress(1.0)
    log.info(
        "fit %d fibers (%d outside, %d moved) in %.4f s, I=%d, %d re-placements",
        nf,
        len(active),
        int((moves > 0).sum()),
        seconds,
        rounds,
        replaced,
    )
    return FitResult(
        points,
        keep,
        moves,
        fits,
        rounds,
        replaced,
        seconds,
        replace_seconds,
        convergence,
        inside_before,
    )


def _replace_misfits(points, offsets, counts, fits, steps, rots, margins, grid, params, rng,
                     lo, hi, density, orient=None) -> int:  # fmt: skip
    """The ``replace`` policy: each fiber that does not fit is posed anew at a random point
    (``params.replace_tries`` times at most) and fitted again; it keeps the try that fits,
    or else its least protruding one. Updates ``points`` and ``fits`` in place; returns the
    number of re-placements."""
    replaced = 0
    nf = len(counts)
    # Each misfit keeps the try that fits, or else its least protruding one.
    best_worst = np.full(nf, np.inf)
    first = np.flatnonzero(~fits)
    if len(first):
        best_worst[first] = _worst(
            points[vertex_index(offsets, counts, first)], counts[first], margins[first], grid
        )
    for _ in range(params.replace_tries):
        bad = np.flatnonzero(~fits)
        if not len(bad):
            break
        replaced += len(bad)
        sub_counts = counts[bad]
        sub_off = fiber_offsets(sub_counts)
        idx = vertex_index(offsets, counts, bad)
        centers = interior_points(grid, lo, hi, len(bad), rng, density=density)
        if orient is None:
            rotations, spin = random_rotations(len(bad), rng), None
        else:  # a new axis from the fiber's distribution, kept in the fit
            rotations, spin = orient.draw(bad, centers, rng)
        trial = _kernels.pose_fibers(points[idx], sub_off, sub_counts // 2, centers, rotations)
        sub = np.arange(len(bad))
        _, st, _ = _adjust(
            trial,
            sub_off,
            sub,
            sub_counts // 2,
            steps[bad],
            rots[bad],
            margins[bad],
            grid,
            params,
            0,
            spin,
        )
        w = _worst(trial, sub_counts, margins[bad], grid)
        better = (st == 0) | (w < best_worst[bad])
        fits[bad[st == 0]] = True
        best_worst[bad[better]] = w[better]
        if orient is not None:
            orient.spin[bad[better]] = spin[better]
        take = np.repeat(better, sub_counts)
        points[idx[take]] = trial[take]
    return replaced


def _margins(margins, default_margins, nf):
    """The inside margins ``(F,)``: given, or the fit's default (the radius)."""
    if margins is None:
        if default_margins is None:
            raise FiberfillError("fit needs the fibers' radii or margins (or a fit margin)")
        margins = default_margins
    margins = np.broadcast_to(np.asarray(margins, np.float64), (nf,)).copy()
    if not np.isfinite(margins).all():
        raise FiberfillError("fit margins must be finite numbers")
    return margins


def _outside(points, offsets, mids, margins, grid):
    """The fibers with a vertex outside (only those are adjusted), in space order, so that
    fiber after fiber reads the grid from the cache (the same result: each fiber is fitted
    on its own); and the share of vertices inside before the fit."""
    worst, inside, _, _ = grid.fiber_worst(points, offsets, margins)
    inside_before = float(inside.sum() / len(points)) if len(points) else 1.0
    active = np.flatnonzero(worst > 0)
    active = active[spatial_order(points[offsets[active] + mids[active]], grid.origin,
                                  SPATIAL_CELLS * grid.h)]  # fmt: skip
    return active, inside_before


def _adjust_active(points, offsets, active, mids, steps, rots, margins, grid, params, history,
                   progress, spin=None):  # fmt: skip
    """The paper's search on the fibers ``active``, in chunks that only report progress
    (every fiber is independent); returns ``(moves, fits, histories)``."""
    nf = len(offsets) - 1
    moves = np.zeros(nf, np.int64)
    fits = np.ones(nf, bool)
    hist_all = []
    n_chunks = 1 if progress is None else min(20, max(1, len(active) // 2048))
    done = 0
    for part in np.array_split(active, n_chunks) if len(active) else []:
        mv, st, hist = _adjust(
            points, offsets, part, mids, steps, rots, margins, grid, params, history, spin
        )
        moves[part] = mv
        fits[part] = st == 0
        hist_all.append(hist)
        done += len(part)
        if progress is not None:
            progress(done / len(active))
    return moves, fits, hist_all


def _convergence(counts, active, hist_all, rounds):
    """The share of vertices inside after each move (the fibers not adjusted were inside
    from the start)."""
    inside_static = int(counts.sum() - counts[active].sum())
    hist = np.concatenate(hist_all)
    inside = inside_static + hist.sum(axis=0, dtype=np.int64)
    return inside[: min(rounds, _HISTORY_MOVES) + 1] / max(1, int(counts.sum()))
