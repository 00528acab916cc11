"""fiberfill against the paper's algorithm and against rejection sampling, same run.

Bunny (holed) scaled to 50, 2048 fibers, t2d. The paper's algorithm: nearest-vertex signed
distance + synchronous rounds, plain numpy (``baselines.paper_fill``). Rejection sampling:
whole-fiber poses until every vertex is inside (``baselines.rejection_fill``).
"""

from __future__ import annotations

import numpy as np
from _common import mesh, table, write_section
from baselines import NearestVertexSDF, paper_fill, rejection_fill

import fiberfill as ff
from fiberfill.crimp import crimped_fibers
from fiberfill.measure import fit_measures
from fiberfill.place import interior_points, placement, random_rotations

N = 2048


def posed_fibers(shape, grid, length, seed):
    rng = np.random.default_rng(seed)
    local, lengths = crimped_fibers(N, "t2d", length, rng=rng)
    lo, hi = shape.bounds
    centers = interior_points(grid, lo, hi, N, rng)
    posed = placement(local, np.full(N, 32), centers, random_rotations(N, rng))
    return local, lengths, posed, rng


def measures(shape, pts, lengths):
    m = fit_measures(shape, pts, np.full(len(pts) // 32, 32), lengths)
    return m


def main():
    shape = ff.load_mesh(mesh("stanford-bunny.ply"), scale_to=50)
    grid = ff.sdf_grid(shape, resolution=128, max_fiber_length=40.0)
    ff.fill(shape, 64, grid=grid, rng=0)  # compile
    nv = NearestVertexSDF(shape)

    # 1. fiberfill's default against the paper's algorithm, same posed fibers.
    local, lengths, posed, _ = posed_fibers(shape, grid, 10.0, 1)
    paper_pts, paper_I, paper_s = paper_fill(posed, 32, lengths, nv)
    pm = measures(shape, paper_pts, lengths)
    runs = [ff.fill(shape, N, crimp="t2d", length=10.0, grid=grid, rng=1) for _ in range(9)]
    om = runs[-1].measures
    fill_s = float(np.median([a.measures["fill_seconds"] for a in runs]))
    fill_ms = 1000 * fill_s
    rows = [
        [
            "paper's algorithm (numpy, nearest-vertex, synchronous)",
            f"{paper_s:.2f} s",
            paper_I,
            f"{100 * pm['vertex_containment']:.3f} %",
            f"{100 * pm['fiber_containment']:.2f} %",
            pm["worst_protrusion"],
            pm["depth_ks"],
        ],
        [
            "fiberfill default (grid, per-fiber parallel, replace)",
            f"{fill_ms:.1f} ms",
            om["I"],
            f"{100 * om['vertex_containment']:.3f} %",
            f"{100 * om['fiber_containment']:.2f} %",
            om["worst_protrusion"],
            om["depth_ks"],
        ],
    ]
    side = table(
        [
            "method",
            "time to steady state",
            "I",
            "vertex cont.",
            "fiber cont.",
            "worst protr.",
            "depth KS",
        ],
        rows,
    )
    ratio = paper_s / fill_s

    # 2. Rejection sampling against the fit, by fiber length.
    rows = []
    for length in (5.0, 10.0, 20.0, 40.0):
        local, lengths, _, rng = posed_fibers(shape, grid, length, 2)
        pts, acc, draws, rs = rejection_fill(
            local, 32, grid, shape.bounds, rng, max_draws_per_fiber=4096 if length < 40 else 1024
        )
        rm = measures(shape, pts, lengths[acc]) if acc.any() else {}
        runs = [ff.fill(shape, N, crimp="t2d", length=length, grid=grid, rng=2) for _ in range(5)]
        fm = dict(runs[-1].measures)
        fm["fill_seconds"] = float(np.median([a.measures["fill_seconds"] for a in runs]))
        rows.append(
            [
                f"{length:g}",
                "rejection",
                f"{100 * acc.mean():.1f} %",
                f"{acc.sum() / max(draws, 1):.2e}",
                f"{1000 * rs:.0f}",
                f"{100 * rm.get('vertex_containment', 0):.3f} %",
                f"{100 * rm.get('fiber_containment', 0):.2f} %",
                rm.get("depth_ks", "-"),
                rm.get("uniformity_cv", "-"),
            ]
        )
        rows.append(
            [
                f"{length:g}",
                "fit (default)",
                "100 %",
                "-",
                f"{1000 * fm['fill_seconds']:.0f}",
                f"{100 * fm['vertex_containment']:.3f} %",
                f"{100 * fm['fiber_containment']:.2f} %",
                fm["depth_ks"],
                fm["uniformity_cv"],
            ]
        )
    rej = table(
        [
            "l",
            "method",
            "fibers placed",
            "acceptance",
            "time (ms)",
            "vertex cont.",
            "fiber cont.",
            "depth KS",
            "uniformity CV",
        ],
        rows,
    )
    body = f"""
Bunny (`stanford-bunny.ply`, holed) scaled to 50, 2048 fibers, t2d, grid 128. Measures by
the exact signed distance. Both methods start from the same posed fibers (same seed).

**The paper's algorithm against fiberfill** (length 10; fiberfill's time is the median
of 9 fills, placement + adjustment, kernels compiled, grid built):

{side}

fiberfill reaches its steady state **{ratio:.0f}× faster** than the paper's algorithm
written plainly with numpy, in the same run (the paper reports I × t2 ≈ 31 × 0.835 s ≈ 26 s
on its GPU for this case). The nearest-vertex distance overestimates the distance between
vertices and its sign breaks near the holes of the base, so the paper's fit leaves vertices
outside by the exact distance. fiberfill's worst protrusion is a vertex in one of the
base's open holes, where the winding number is 0.49: neither in nor out. The grid's
nodes around it are inside (w just above 1/2), the exact test at the vertex says outside,
and its distance to the nearest triangle (the hole's rim) is what the column shows.

**Rejection sampling against the fit**, by fiber length (rejection: up to 4096 poses per
fiber, 1024 at l = 40; "fibers placed" is the share that found a fully inside pose):

{rej}

Depth KS compares the depths of the fiber vertices with those of uniform interior points
(0 = same distribution); uniformity CV is over interior voxels of a 12-cell grid (lower is
more even). Rejection is unbiased among fully contained poses but its acceptance falls
fast with length, and fibers that find no pose are lost; the fit always places every fiber
and pushes fibers into the thick middle (the paper notes the same for long fibers).
"""
    write_section(
        "baselines",
        "Against the paper's algorithm and rejection sampling",
        body,
        "python benchmarks/bench_baselines.py",
    )


if __name__ == "__main__":
    main()
