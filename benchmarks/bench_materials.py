"""Time of ``stats`` and of voxelising, for 2048 and 100k fibers (materials, issue 14).

The aggregates are fills of the holed bunny scaled to 50 (l = 10, t2d, r = 0.05, seed 1),
made once (not timed); a materials sample in a box (straight fibers, l = 25, r = 0.5,
5 % fill) adds a voxel image at the default voxel size (r / 5). Medians of a few runs
after one warm-up (numba's compile and caches out of the way). Writes the section
``benchmarks/results/materials.md``.

Usage::

    python benchmarks/bench_materials.py            # 2048 and 100k fibers
    python benchmarks/bench_materials.py --sizes 2048 --repeats 1
"""

from __future__ import annotations

import argparse

from _common import mesh, timed, write_section

import fiberfill as ff
from fiberfill.beyond.voxel import voxelize


def _row(label, fibers, seconds, extra=""):
    return f"| {label} | {fibers:,} | {seconds:.2f} | {extra} |"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[2048, 100_000])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--voxel", type=float, default=0.1)
    a = ap.parse_args()
    shape = ff.load_mesh(mesh("stanford-bunny.ply"), scale_to=50)
    grid = ff.sdf_grid(shape, resolution=128, max_fiber_length=10.0)
    rows = []
    for n in a.sizes:
        agg = ff.fill(shape, n, crimp="t2d", length=10.0, grid=grid, rng=1, measures="none")
        ff.stats(agg, shape=shape, probes=20_000)  # warm-up: compile, caches
        med, _, s = timed(lambda agg=agg: ff.stats(agg, shape=shape), a.repeats)
        parts = ", ".join(
            f"{k} {v:.2f}" for k, v in s["seconds"].items() if k != "total" and v >= 0.005
        )
        rows.append(_row("`ff.stats` (200k porosity probes)", n, med, parts))
        voxelize(agg, 1.0)  # warm-up
        med, _, im = timed(lambda agg=agg: voxelize(agg, a.voxel), a.repeats)
        dims = "x".join(map(str, im.values.shape))
        rows.append(_row(f"voxelise at {a.voxel:g} (r = 0.05)", n, med, f"{dims} voxels"))
        med, _, im = timed(lambda agg=agg: voxelize(agg, a.voxel, shape=shape), a.repeats)
        rows.append(
            _row(
                f"voxelise at {a.voxel:g} + shape label",
                n,
                med,
                f"solid fraction {100 * im.solid_fraction():.3f} %",
            )  # fmt: skip
        )
        del im
    box = ff.builtin("box")
    agg = ff.fill(box, crimp="t1a", length=25.0, radius=0.5, fill_fraction=0.05, rng=1,
                  measures="none")  # fmt: skip
    med, _, im = timed(lambda: voxelize(agg, shape=box), a.repeats)
    dims = "x".join(map(str, im.values.shape))
    rows.append(
        _row("box sample, default voxel r/5 = 0.1 + shape label", agg.n_fibers, med,
             f"{dims} voxels, solid {100 * im.solid_fraction():.2f} % "
             f"(nominal {100 * agg.measures['volume_fraction']:.2f} %, overlaps counted once)")
    )  # fmt: skip
    body = "\n".join(
        [
            "Bunny scaled to 50, l = 10, t2d, r = 0.05, seed 1 (fills not timed). `ff.stats`: "
            "orientation, crimp, lengths, contacts (segment hash), fill grid (16 cells), "
            "depth, porosity by 200k probes; the breakdown in seconds. Voxelising: the numba "
            "capsule kernel; with the shape label, coarse-to-fine cubes (exact winding "
            "number for the mesh near the surface). "
            + (f"Medians of {a.repeats} runs" if a.repeats > 1 else "One run")
            + " after a warm-up. 100k fibers of l = 10 and r = 0.05 are a 31 % "
            "nominal fill of the bunny (they overlap: the voxel solid fraction counts overlaps "
            "once), so each fiber touches dozens of others: the contact count's worst case.",
            "",
            "| what | fibers | median (s) | notes |",
            "|---|---|---|---|",
            *rows,
            "",
            "Pictures (`scripts/gallery_materials.py`): a density profile with a dense core "
            "and a fluffy shell, and a recipe per closed part of a mesh.",
            "",
            "![density profile](docs/gallery/density_profile.png)",
            "![two-part mixture](docs/gallery/two_part_mixture.png)",
        ]
    )
    write_section(
        "materials",
        "Materials: statistics and voxel images (issue 14)",
        body,
        "python benchmarks/bench_materials.py",
    )


if __name__ == "__main__":
    main()
