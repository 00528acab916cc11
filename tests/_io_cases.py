"""Aggregates shared by the io tests (imported by tests/test_io*.py)."""

from __future__ import annotations

import numpy as np

from fiberfill import Aggregate


def helix_aggregate(n_fibers: int = 24, *, colors: bool = True, seed: int = 0) -> Aggregate:
    """Helices of mixed vertex counts, radii and colours: every layout case at once.

    Fiber ``i`` has ``counts[i]`` vertices in 2..40; the colours come from a palette of
    three so that writers that group by colour (pbrt) see several groups.
    """
    rng = np.random.default_rng(seed)
    counts = rng.integers(2, 41, n_fibers)
    counts[0], counts[1] = 2, 32
    pts = []
    for n in counts:
        t = np.linspace(0, 3 * np.pi, n)
        local = np.stack([np.cos(t), t * 0.8, np.sin(t)], axis=1) * rng.uniform(0.5, 2.0)
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        pts.append(local @ q.T + rng.uniform(-20, 20, 3))
    pts = np.concatenate(pts)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    offsets = np.concatenate([[0], np.cumsum(counts)])
    lengths = np.array([seg[offsets[i] : offsets[i + 1] - 1].sum() for i in range(n_fibers)])
    palette = np.array([[0.9, 0.8, 0.6], [0.3, 0.2, 0.1], [0.6, 0.1, 0.1]], np.float32)
    return Aggregate(
        points=pts,
        counts=counts,
        radii=rng.uniform(0.02, 0.1, n_fibers),
        lengths=lengths,
        colors=palette[rng.integers(0, 3, n_fibers)] if colors else None,
        kinds=rng.integers(0, 3, n_fibers) if colors else None,
        params={"shape": {"name": "test"}, "seed": seed, "note": None, "list": [1, 2.5]},
        measures={"vertex_containment": 0.995, "I": 17, "t2": float("nan")},
    )


class Exploding:
    """Stands in for an array; any use of it raises, to fail a writer part-way."""

    shape = (0, 3)

    def __getattr__(self, name):
        raise RuntimeError("boom")

    def __array__(self, *args, **kwargs):
        raise RuntimeError("boom")

    def __getitem__(self, key):
        raise RuntimeError("boom")
