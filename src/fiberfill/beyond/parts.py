"""A different recipe per closed part of a mesh with several parts (beyond the paper).

A mesh made of several closed pieces (a lint ball beside a felt pad, the core and the
coat of a layered object given as separate shells) is split into its connected parts,
largest volume first; each part is filled with its own recipe, and the aggregates are
joined into one, with the kinds of all recipes in ``params["kinds"]``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from .._util import FiberfillError, as_rng
from ..aggregate import Aggregate
from ..shapes import Mesh
from .mixture import Recipe, load_recipe

__all__ = ["mesh_parts", "fill_parts"]

log = logging.getLogger(__name__)


def mesh_parts(mesh: Mesh) -> list[Mesh]:
    """The closed connected parts of ``mesh``, largest volume first.

    Raises FiberfillError when a part is not closed (it has no inside of its own).
    """
    import trimesh

    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    pieces = tm.split(only_watertight=False)
    open_ = [i for i, p in enumerate(pieces) if not p.is_watertight]
    if open_:
        raise FiberfillError(
            f"mesh {mesh.name!r} has {len(pieces)} parts, {len(open_)} of them open; a recipe "
            "per part needs closed parts"
        )
    pieces = sorted(pieces, key=lambda p: -abs(p.volume))
    return [
        Mesh(np.asarray(p.vertices), np.asarray(p.faces), f"{mesh.name}-part{i}", mesh.source)
        for i, p in enumerate(pieces)
    ]


def fill_parts(
    mesh: Mesh,
    recipes: Sequence[Recipe | str],
    *,
    count: int | None = None,
    fill_fraction: float | None = None,
    density: float | None = None,
    rng: np.random.Generator | int | None = None,
    **options,
) -> Aggregate:
    """Fill each closed part of ``mesh`` with its own recipe.

    Parameters
    ----------
    mesh : Mesh
        Several closed parts (``mesh_parts``).
    recipes : sequence of Recipe or str
        One per part, largest part first (recipe names or TOML paths).
    count : int, optional
        Fibers in all, split over the parts by volume; or
    fill_fraction, density : float, optional
        The same fill fraction (or fibers per unit volume) in every part.
    rng : Generator, int or None
    **options
        Passed to ``pipeline.fill`` for every part (``no_overlap``, ``resolution``, ...).

    Returns
    -------
    Aggregate
        ``kinds`` index ``params["kinds"]``, all recipes' kinds in part order;
        ``params["parts"]`` and ``measures["parts"]`` hold each part's own.
    """
    from ..pipeline import fill

    parts = mesh_parts(mesh)
    recipes = [r if isinstance(r, Recipe) else load_recipe(r) for r in recipes]
    if len(recipes) != len(parts):
        raise FiberfillError(
            f"mesh {mesh.name!r} has {len(parts)} closed parts; give one recipe per part "
            f"(largest first), not {len(recipes)}"
        )
    given = [x is not None for x in (count, fill_fraction, density)]
    if sum(given) != 1:
        raise FiberfillError("give exactly one of a count, a fill fraction and a density")
    if isinstance(rng, int | np.integer):
        seed = int(rng)
    elif rng is None:
        seed = int(np.random.SeedSequence().entropy % (2**63))
    else:
        seed = None
    gen = as_rng(seed if seed is not None else rng)
    import trimesh

    from ..crimp import split_count

    vols = np.array([abs(trimesh.Trimesh(p.vertices, p.faces).volume) for p in parts])
    counts = [None] * len(parts)
    if count is not None:
        counts = [max(1, int(c)) for c in split_count(int(count), vols / vols.sum())]
    aggs = []
    for part, recipe, n in zip(parts, recipes, counts, strict=True):
        child = int(gen.integers(2**63))
        aggs.append(fill(part, n, kinds=recipe.kinds,
                         fill_fraction=fill_fraction, density=density, rng=child,
                         **options))  # fmt: skip
        log.info("part %s: %d fibers of %s", part.name, aggs[-1].n_fibers, recipe.name)
    return _joined(mesh, parts, recipes, aggs, seed, vols)


def _joined(mesh, parts, recipes, aggs, seed, vols) -> Aggregate:
    from ..fibers import UNCOLORED_GREY

    kinds, ids, colors = [], [], []
    for agg in aggs:
        ids.append((agg.kinds if agg.kinds is not None else 0) + len(kinds))
        kinds += agg.params["kinds"]
        colors.append(
            agg.colors if agg.colors is not None else np.full((agg.n_fibers, 3), UNCOLORED_GREY)
        )
    fiber_volume = sum(float(np.sum(a.lengths * np.pi * a.radii**2)) for a in aggs)
    measures = {
        "fibers": int(sum(a.n_fibers for a in aggs)),
        "vertices": int(sum(len(a.points) for a in aggs)),
        "volume_fraction": fiber_volume / float(vols.sum()),
        "parts": [a.measures for a in aggs],
    }
    for key in ("vertex_containment", "fiber_containment"):
        if all(a.measures.get(key) is not None for a in aggs):
            w = [a.n_fibers for a in aggs]
            measures[key] = float(np.average([a.measures[key] for a in aggs], weights=w))
    params = {
        "shape": mesh.describe(),
        "kinds": kinds,
        "seed": seed,
        "parts": [
            {"recipe": r.name, "volume": float(v), "shape": p.describe(), "params": a.params}
            for p, r, a, v in zip(parts, recipes, aggs, vols, strict=True)
        ],
    }
    return Aggregate(
        points=np.concatenate([a.points for a in aggs]),
        counts=np.concatenate([a.counts for a in aggs]),
        radii=np.concatenate([a.radii for a in aggs]),
        lengths=np.concatenate([a.lengths for a in aggs]),
        colors=np.concatenate(colors).astype(np.float32),
        kinds=np.concatenate(ids).astype(np.int32),
        params=params,
        measures=measures,
    )
