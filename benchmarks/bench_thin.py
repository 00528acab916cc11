"""Thin parts, rigid against flexible fibers (issue 23, item 5). Writes
``benchmarks/results/thin.md``.

The bunny's ears, fertility's handles and the armadillo's fingers: where a rigid fiber
cannot lie, it is re-placed or dropped, and the thin part stays sparse. Each mesh is
scaled to 50 and filled with 2048 fibers (t1j, r = 0.1, seed 1, misfits dropped so that
what is kept shows), rigid and with ``flex``, at the default length l = 10 and at l = 25.

*Thin* is measured, not drawn by hand: from each of 20,000 surface points the grid's
distance is read along the inward normal, over 20 units; twice the deepest point met is
the local thickness, and the thin part is the 15 % of the surface where it is smallest. A
fiber is in the thin part when its middle vertex's nearest surface point (within half a
fiber length) is thin. Per mesh and length:

- the thickness up to which the surface counts as thin;
- the fibers placed in the thin part (before the fit, the same seed for both) and the
  share of them kept there after the fit;
- the thin part's surface coverage (the share of its surface points with a fiber vertex
  within the coverage distance, ``surface_coverage``'s) and the whole shape's, on the same
  20,000 points for both, so that flexible fibers are seen not to lose the outline
  elsewhere.

Also draws docs/thin_parts.png: each mesh's thin part in red.

Usage: ``python benchmarks/bench_thin.py [--flex 2] [--count 2048]``
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from _common import ROOT, mesh, table, write_section
from scipy.spatial import cKDTree

import fiberfill as ff
from fiberfill.aggregate import fiber_offsets
from fiberfill.kernels.fit import covered
from fiberfill.measure import coverage_distance, surface_points

MESHES = (("bunny", "stanford-bunny.ply", "ears, open base's rim"),
          ("fertility", "fertility.off", "a handle, base's edge"),
          ("armadillo", "armadillo.obj", "ears, hands, feet, tail"))  # fmt: skip
RADIUS, SAMPLES, CRIMP, REACH, THIN_SHARE = 0.1, 20_000, "t1j", 20.0, 0.15
LENGTHS = (10.0, 25.0)


def thickness(grid, surface, reach: float, steps: int = 48) -> np.ndarray:
    """``(S,)`` twice the deepest inside distance met along each surface point's inward
    normal (the grid's gradient), over ``reach``."""
    e = 0.5 * grid.h
    grad = np.stack([grid.sample(surface + e * d) - grid.sample(surface - e * d)
                     for d in np.eye(3)], axis=1)  # fmt: skip
    inward = -grad / np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-12)
    deepest = np.zeros(len(surface))
    for s in np.linspace(0.0, reach, steps)[1:]:
        deepest = np.maximum(deepest, -grid.sample(surface + s * inward))
    return 2.0 * deepest


def in_thin(agg, tree, thin, length) -> np.ndarray:
    """``(F,) bool``: fibers whose middle vertex's nearest surface point is thin."""
    mids = agg.points[fiber_offsets(agg.counts)[:-1] + agg.counts // 2]
    dist, idx = tree.query(mids)
    return thin[idx] & (dist <= 0.5 * length)


FIGURE = ROOT / "docs" / "thin_parts.png"
VIEWS = {"bunny": (0, 1), "fertility": (0, 1), "armadillo": (0, 1)}  # the axes drawn


def thin_part(file):
    """The mesh scaled to 50, its grid, its surface points and which of them are thin."""
    shape = ff.load_mesh(mesh(file), scale_to=50)
    grid = ff.sdf_grid(shape, resolution=128, max_fiber_length=max(LENGTHS))
    surface = surface_points(shape, SAMPLES, np.random.default_rng(7), grid)
    local = thickness(grid, surface, REACH)
    return shape, grid, surface, local, local <= np.quantile(local, THIN_SHARE)


def figure(path):
    """The thin part of each mesh in red over its other surface points, front view."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(MESHES), figsize=(4 * len(MESHES), 4))
    for ax, (name, file, what) in zip(axes, MESHES):
        _, _, surface, local, thin = thin_part(file)
        i, j = VIEWS[name]
        order = np.argsort(surface[:, 2])  # far points first
        colour = np.where(thin[order, None], [[0.85, 0.1, 0.1]], [[0.7, 0.7, 0.7]])
        ax.scatter(surface[order, i], surface[order, j], s=1, c=colour)
        ax.set_title(f"{name}\nthin: {what}\n(thickness up to {local[thin].max():.1f})",
                     fontsize=10)  # fmt: skip
        ax.set_aspect("equal")
        ax.axis("off")
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=100)
    tmp.replace(path)


def one_mesh(name, file, count, flex, length):
    shape, grid, surface, local, thin = thin_part(file)
    tree = cKDTree(surface)
    kw = dict(crimp=CRIMP, length=length, radius=RADIUS, rng=1, grid=grid)
    placed = ff.fill(shape, count, fit_params=ff.FitParams(max_moves=0, misfit="keep"),
                     measures="none", **kw)  # fmt: skip
    n_placed = int(in_thin(placed, tree, thin, length).sum())
    distance = coverage_distance(shape)
    rows = []
    for label, fl in (("rigid", None), (f"flex {flex:g}", flex)):
        t = time.perf_counter()
        agg = ff.fill(shape, count, fit_params=ff.FitParams(misfit="drop"), flex=fl,
                      measures="fast", **kw)  # fmt: skip
        seconds = time.perf_counter() - t
        kept = int(in_thin(agg, tree, thin, length).sum())
        near = np.abs(grid.sample(agg.points)) <= distance + grid.h
        hit = covered(np.ascontiguousarray(agg.points[near]), surface, float(distance))
        m = agg.measures
        rows.append([name, f"{length:g}", f"{local[thin].max():.2f}", label,
                     f"{agg.n_fibers} of {count}",
                     n_placed, f"{kept / max(n_placed, 1):.2f}", f"{hit[thin].mean():.3f}",
                     f"{hit.mean():.3f}", f"{m.get('flex_bend_max_deg', 0):.0f}",
                     f"{seconds:.1f}"])  # fmt: skip
        print(rows[-1], flush=True)
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--flex", type=float, default=2.0)
    ap.add_argument("--count", type=int, default=2048)
    a = ap.parse_args()
    figure(FIGURE)
    rows = [r for name, file, _ in MESHES for length in LENGTHS
            for r in one_mesh(name, file, a.count, a.flex, length)]  # fmt: skip
    parts = ", ".join(f"{name}: {what}" for name, _, what in MESHES)
    body = (__doc__.split("\n\n", 1)[1].rsplit("\n\nAlso draws", 1)[0]
            + f"\n\nThe thin parts found ({parts}), in red:\n\n"
            "![the thin parts](docs/thin_parts.png)\n\n")  # fmt: skip
    body += table(["mesh", "l", "thin: thickness up to", "fibers are", "kept (all)",
                   "placed in thin part", "kept there", "thin part coverage",
                   "whole coverage", "bend change (deg)", "seconds"], rows)  # fmt: skip
    body += f"\n\nLoad average {os.getloadavg()[0]:.1f} when the run ended (2 shared cores)."
    write_section("thin", "Thin parts: rigid against flexible fibers (issue 23)", body,
                  "python benchmarks/bench_thin.py")  # fmt: skip


if __name__ == "__main__":
    main()
