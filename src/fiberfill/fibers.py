"""Fibers of a fill before and while they are posed: made kind after kind in their local
frames (§3.1, ``crimp.py``) and placed (§3.2.1, ``place.py``); ``pipeline.fill`` runs them.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence

import numpy as np

from .beyond.orientation import Kept, Orienter, fiber_axes
from .crimp import FiberKind, crimp_beside, crimped_fibers
from .place import interior_points, placement, random_rotations
from .sdf import SDFGrid

__all__ = ["UNCOLORED_GREY", "Fibers", "make_fibers", "place_fibers"]

#: The grey of uncoloured kinds in a mixture where some kinds have colours (linear RGB).
UNCOLORED_GREY = 0.35


@dataclasses.dataclass
class Fibers:
    """Fibers of a fill with their per-fiber data, before and while they are posed.

    Attributes
    ----------
    points : (V, 3) float64 or None
        Local frames (from ``make_fibers``), then posed, then fitted vertices; None while
        ``make_fibers(beside=True)``'s crimps are still running (``ready()``).
    counts : (F,) int64
    lengths, radii : (F,) float64
    colors : (F, 3) float32 or None
    kinds : (F,) int32
    orient : Kept or None
        The axis each fiber keeps, where a kind is not isotropic (``orientation.py``).
    pending : list of _threads.Beside
        The crimps still running, one a kind, writing into ``crimped``.
    waited : float
        Seconds ``ready()`` has waited for them.
    """

    points: np.ndarray | None
    counts: np.ndarray
    lengths: np.ndarray
    radii: np.ndarray
    colors: np.ndarray | None
    kinds: np.ndarray
    orient: Kept | None = None
    pending: list = dataclasses.field(default_factory=list)
    crimped: np.ndarray | None = None
    waited: float = 0.0

    def ready(self, cancel: bool = False) -> Fibers:
        """Wait for the pending crimps (or stop them: ``cancel``); ``points`` is set from
        then on."""
        jobs, self.pending = self.pending, []
        t = time.perf_counter()
        try:
            for job in jobs:
                if cancel:
                    job.cancel()
                else:
                    job.wait()
        except BaseException:
            for job in jobs:
                job.cancel()
            raise
        self.waited += time.perf_counter() - t
        if jobs and not cancel:
            self.points, self.crimped = self.crimped, None
        return self

    def subset(self, keep: np.ndarray, points: np.ndarray) -> Fibers:
        """The fibers ``keep (F,) bool`` with their vertices ``points`` (already taken)."""
        colors = None if self.colors is None else self.colors[keep]
        orient = None if self.orient is None else self.orient.subset(keep)
        return Fibers(points, self.counts[keep], self.lengths[keep], self.radii[keep], colors,
                      self.kinds[keep], orient)  # fmt: skip


def make_fibers(
    kinds: Sequence[FiberKind],
    per_kind: Sequence[int],
    rng: np.random.Generator,
    *,
    beside: bool = False,
) -> Fibers:
    """Crimped fibers in their local frames (§3.1), kind after kind.

    ``beside``: each kind's crimp kernel runs on a thread (``crimp.crimp_beside``) while
    the draws go on (the next kinds', the placement's), the same numbers in the same
    order; ``points`` is None until ``fibers.ready()``."""
    sizes = [int(c) * k.n_vertices for k, c in zip(kinds, per_kind, strict=True)]
    crimped = np.empty((sum(sizes), 3)) if beside else None
    parts, lengths, counts, radii, colors, kind_ids, pending = [], [], [], [], [], [], []
    try:
        for i, (k, c) in enumerate(zip(kinds, per_kind, strict=True)):
            c = int(c)
            if beside:
                at = sum(sizes[:i])
                lens, job = crimp_beside(c, k.crimp, k.length, n_vertices=k.n_vertices,
                                         rng=rng, out=crimped[at : at + sizes[i]])  # fmt: skip
                pending.append(job)
            else:
                pts, lens = crimped_fibers(c, k.crimp, k.length, n_vertices=k.n_vertices,
                                           rng=rng)  # fmt: skip
                parts.append(pts)
            lengths.append(lens)
            counts.append(np.full(c, k.n_vertices, np.int64))
            radii.append(k.radius_sizes.sample(c, rng))  # a constant draws nothing
            colors.append((k.color, c))
            kind_ids.append(np.full(c, i, np.int32))
    except BaseException:
        for job in pending:
            job.cancel()
        raise
    if any(color and c for color, c in colors):  # uncoloured kinds are grey beside them
        colors = _joined(
            [
                np.tile(np.asarray(color if color else (UNCOLORED_GREY,) * 3, np.float32), (c, 1))
                for color, c in colors
            ]
        )
    else:
        colors = None
    return Fibers(None if beside else _joined(parts), _joined(counts), _joined(lengths),
                  _joined(radii), colors, _joined(kind_ids), pending=pending,
                  crimped=crimped)  # fmt: skip


def _joined(arrays):
    """The arrays end to end; one kind's own array, not a copy of it (a million fibers'
    vertices are 800 MB)."""
    return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)


def place_fibers(
    fibers: Fibers,
    grid: SDFGrid,
    bounds: tuple[np.ndarray, np.ndarray],
    rng,
    density=None,
    out=None,
    orienter: Orienter | None = None,
    in_place: bool = False,
) -> np.ndarray:
    """Initial placement (§3.2.1): ``(V, 3)`` posed vertices, each fiber's middle vertex at
    a uniform random point inside (or following a ``density`` field of ``density.py``), in
    a uniform random orientation (or one drawn by ``orienter``, beyond the paper, which
    then sets ``fibers.orient``: the axis each fiber keeps); written into ``out`` where
    given, or over the local frames (``in_place``)."""
    lo, hi = (np.asarray(b, float) for b in bounds)
    try:  # the draws first: fibers made beside are crimped meanwhile
        centers = interior_points(grid, lo, hi, len(fibers.counts), rng, density=density)
        if orienter is None:
            rotations = random_rotations(len(fibers.counts), rng)
        else:
            local_axes = fiber_axes(fibers.ready().points, fibers.counts)
            rotations, spin = orienter.poses(local_axes, fibers.kinds, centers, rng)
            fibers.orient = Kept(orienter, fibers.kinds.copy(), spin)
    except BaseException:
        fibers.ready(cancel=True)
        raise
    local = fibers.ready().points
    return placement(local, fibers.counts, centers, rotations, out=local if in_place else out)
