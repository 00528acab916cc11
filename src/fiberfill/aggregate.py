"""The result of a fill: fiber arrays, the parameters that made them, and their measures."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._util import FiberfillError

__all__ = ["Aggregate", "fiber_offsets", "vertex_index", "vertex_ranges", "segment_pairs"]


@dataclass
class Aggregate:
    """Fibers as flat arrays, in the layout of USD's ``curveVertexCounts``.

    Attributes
    ----------
    points : (V, 3) float64
        All fiber vertices, fiber after fiber.
    counts : (F,) int64
        Vertices of each fiber; ``counts.sum() == V``.
    radii : (F,) float64
        Each fiber's radius (thickness for export and render).
    lengths : (F,) float64
        Each fiber's length.
    colors : (F, 3) float32 or None
        Linear RGB per fiber in [0, 1], where the aggregate has colours.
    kinds : (F,) int32 or None
        Index into ``params["kinds"]`` for mixtures.
    params : dict
        What made it: shape, crimp, counts, seed, fit settings (JSON-serialisable).
    measures : dict
        Fit quality and timings (SPEC §7), JSON-serialisable.
    convergence : (I + 1,) float64 or None
        Share of vertices inside by the fitting grid and margin: entry 0 before any move,
        entry k after round k of the first pass (up to 256 rounds).
    """

    points: np.ndarray
    counts: np.ndarray
    radii: np.ndarray
    lengths: np.ndarray
    colors: np.ndarray | None = None
    kinds: np.ndarray | None = None
    params: dict = field(default_factory=dict)
    measures: dict = field(default_factory=dict)
    convergence: np.ndarray | None = None

    def __post_init__(self):
        self.points = np.ascontiguousarray(self.points, dtype=np.float64).reshape(-1, 3)
        self.counts = np.ascontiguousarray(self.counts, dtype=np.int64).ravel()
        f = len(self.counts)
        if int(self.counts.sum()) != len(self.points):
            raise FiberfillError(
                f"aggregate has {len(self.points)} points but counts sum to {self.counts.sum()}"
            )
        if f and self.counts.min() < 2:
            raise FiberfillError("every fiber needs at least 2 vertices")
        self.radii = np.broadcast_to(np.asarray(self.radii, np.float64), (f,)).copy()
        self.lengths = np.broadcast_to(np.asarray(self.lengths, np.float64), (f,)).copy()
        if self.colors is not None:
            self.colors = np.broadcast_to(np.asarray(self.colors, np.float32), (f, 3)).copy()
        if self.kinds is not None:
            self.kinds = np.asarray(self.kinds, np.int32).reshape(f)

    def __repr__(self) -> str:
        """A short summary (a notebook's last line), not every array."""
        shape = self.params.get("shape", {}) if isinstance(self.params, dict) else {}
        kinds = self.params.get("kinds", []) if isinstance(self.params, dict) else []
        m = self.measures if isinstance(self.measures, dict) else {}
        parts = [
            f"{self.n_fibers} fibers",
            f"{len(self.points)} vertices",
            f"{len(kinds) or 1} kind{'s' if len(kinds) > 1 else ''}",
        ]
        if isinstance(shape, dict) and shape.get("name"):
            parts.append(f"shape {shape['name']!r}")
        if isinstance(self.params, dict) and self.params.get("seed") is not None:
            parts.append(f"seed {self.params['seed']}")
        for key, label in (("vertex_containment", "containment"),
                           ("surface_coverage", "coverage"),
                           ("volume_fraction", "volume fraction")):  # fmt: skip
            if isinstance(m.get(key), float):
                parts.append(f"{label} {m[key]:.4g}")
        return f"Aggregate({', '.join(parts)})"

    def _repr_mimebundle_(self, include=None, exclude=None):
        """Jupyter's display: in a kernel with the ``notebook`` extra, the studio's viewer
        (``fiberfill.view``) beside the summary; elsewhere the summary alone."""
        text = {"text/plain": repr(self)}
        try:
            from IPython import get_ipython

            from .viewer.widget import Viewer
        except (ImportError, FiberfillError):
            return text
        if getattr(get_ipython(), "kernel", None) is None:  # a terminal: no page to draw in
            return text
        bundle = Viewer(self)._repr_mimebundle_(include=include, exclude=exclude)
        if isinstance(bundle, tuple):  # (data, metadata), as ipywidgets 8 answers
            return bundle[0] | text, bundle[1]
        return bundle | text

    @property
    def n_fibers(self) -> int:
        return len(self.counts)

    @property
    def offsets(self) -> np.ndarray:
        """``(F + 1,)`` int64: fiber ``i`` is ``points[offsets[i]:offsets[i + 1]]``."""
        return fiber_offsets(self.counts)

    def fiber(self, i: int) -> np.ndarray:
        """The vertices ``(counts[i], 3)`` of fiber ``i``."""
        o = self.offsets
        return self.points[o[i] : o[i + 1]]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.points.min(axis=0), self.points.max(axis=0)

    def segments(self) -> np.ndarray:
        """``(S, 2)`` int64 vertex index pairs of every segment (edges of the polylines)."""
        return segment_pairs(self.counts, np.int64)


def fiber_offsets(counts: np.ndarray) -> np.ndarray:
    """``(F + 1,)`` int64 starts of each fiber in the points array, and the end.

    Examples
    --------
    >>> fiber_offsets(np.array([3, 2])).tolist()
    [0, 3, 5]
    """
    counts = np.asarray(counts, np.int64)
    out = np.zeros(len(counts) + 1, np.int64)
    np.cumsum(counts, out=out[1:])
    return out


def vertex_ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``concatenate([arange(a, a + n) for a, n in zip(starts, counts)])``, int64, without
    the Python loop.

    Examples
    --------
    >>> vertex_ranges(np.array([5, 0]), np.array([2, 3])).tolist()
    [5, 6, 0, 1, 2]
    """
    counts = np.asarray(counts, np.int64)
    local = np.arange(int(counts.sum())) - np.repeat(fiber_offsets(counts)[:-1], counts)
    return np.repeat(np.asarray(starts, np.int64), counts) + local


def vertex_index(offsets: np.ndarray, counts: np.ndarray, fibers: np.ndarray) -> np.ndarray:
    """``(sum counts[fibers],)`` int64 indices of the vertices of ``fibers``, fiber after
    fiber (``offsets`` from ``fiber_offsets(counts)``).

    Examples
    --------
    >>> c = np.array([3, 2, 4])
    >>> vertex_index(fiber_offsets(c), c, np.array([2, 0])).tolist()
    [5, 6, 7, 8, 0, 1, 2]
    """
    fibers = np.asarray(fibers, np.int64)
    return vertex_ranges(np.asarray(offsets, np.int64)[fibers], np.asarray(counts)[fibers])


def segment_pairs(counts: np.ndarray, dtype=np.int32) -> np.ndarray:
    """``(V - F, 2)`` vertex index pairs of every segment, in ``dtype`` from the start.

    Built in ``dtype`` directly (the writers use int32): for a million fibers that is a
    few hundred megabytes and seconds less than int64 temporaries.
    """
    counts = np.asarray(counts, np.int64)
    n = int(counts.sum())
    keep = np.ones(n, bool)
    keep[np.cumsum(counts) - 1] = False  # the last vertex of a fiber starts no segment
    out = np.empty((n - len(counts), 2), dtype)
    out[:, 0] = np.flatnonzero(keep)
    out[:, 1] = out[:, 0] + 1
    return out
