"""Does the aggregate draw the shape's outline? The default fit against the paper's search
and rejection sampling, on the bunny and the dragon (issue 17).

The surface coverage (``measure.surface_coverage``) is the share of points sampled
uniformly on the surface that have a fiber vertex within 2 % of the box's largest side.
All measures at the full level (exact distance). ``--dump DIR`` only fills with the
default and saves the fibers, so that an older commit can be run
(``PYTHONPATH=OLD/src python benchmarks/bench_outline.py --dump DIR``) and measured here
(``--before DIR COMMIT``, repeatable, oldest first) for a before/after.
"""

from __future__ import annotations

import os
import statistics
import sys

import numpy as np
from _common import mesh, table, write_section
from baselines import rejection_fill

import fiberfill as ff
from fiberfill.crimp import crimped_fibers
from fiberfill.measure import fit_measures

N = 2048
SEEDS = (1, 2, 3, 4, 5, 6, 7, 8)
MESHES = {"bunny": "stanford-bunny.ply", "dragon": "stanford-dragon-res3.obj"}
KEYS = ("surface_coverage", "depth_ks", "vertex_containment", "fiber_containment")


def _fill_rows(shape, grid, schedule, label):
    runs = []
    for seed in SEEDS:
        agg = ff.fill(shape, N, crimp="t2d", length=10.0, grid=grid, rng=seed,
                      fit_params=ff.FitParams(schedule=schedule), measures="none")  # fmt: skip
        m = fit_measures(shape, agg.points, agg.counts, agg.lengths,
                         rng=np.random.default_rng(seed))  # fmt: skip
        m["ms"] = 1000 * agg.measures["fill_seconds"]
        runs.append(m)
    return label, runs


def _rejection_rows(shape, grid):
    runs = []
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        local, lengths = crimped_fibers(N, "t2d", 10.0, rng=rng)
        pts, ok, _, seconds = rejection_fill(local, 32, grid, shape.bounds, rng)
        m = fit_measures(shape, pts, np.full(len(pts) // 32, 32), lengths[ok],
                         rng=np.random.default_rng(seed))  # fmt: skip
        m["ms"] = 1000 * seconds
        runs.append(m)
    return "rejection sampling (whole poses)", runs


def collect():
    out = {}
    for name, file in MESHES.items():
        shape = ff.load_mesh(mesh(file), scale_to=50)
        grid = ff.sdf_grid(shape, max_fiber_length=10.0)
        ff.fill(shape, 64, grid=grid, rng=0, measures="none")  # compile
        rows = [
            _fill_rows(shape, grid, (4.0, 1.0), "default, schedule 4 1"),
            _fill_rows(shape, grid, (1.0,), "paper's search, schedule 1"),
            _rejection_rows(shape, grid),
        ]
        out[name] = {label: runs for label, runs in rows}
    return out


def summary(runs, key):
    vals = [r[key] for r in runs]
    return statistics.mean(vals), statistics.stdev(vals)


def dump(folder):
    """Default fills only, saved as ``NAME-SEED.npz`` (points, counts, lengths, ms)."""
    from pathlib import Path

    Path(folder).mkdir(parents=True, exist_ok=True)
    for name, file in MESHES.items():
        shape = ff.load_mesh(mesh(file), scale_to=50)
        grid = ff.sdf_grid(shape, max_fiber_length=10.0)
        ff.fill(shape, 64, grid=grid, rng=0, measures="none")  # compile
        for seed in SEEDS:
            agg = ff.fill(shape, N, crimp="t2d", length=10.0, grid=grid, rng=seed,
                          measures="none")  # fmt: skip
            np.savez(f"{folder}/{name}-{seed}.npz", points=agg.points, counts=agg.counts,
                     lengths=agg.lengths, ms=1000 * agg.measures["fill_seconds"])  # fmt: skip


def measured_dump(folder):
    out = {}
    for name, file in MESHES.items():
        shape = ff.load_mesh(mesh(file), scale_to=50)
        runs = []
        for seed in SEEDS:
            z = np.load(f"{folder}/{name}-{seed}.npz")
            m = fit_measures(shape, z["points"], z["counts"], z["lengths"],
                             rng=np.random.default_rng(seed))  # fmt: skip
            m["ms"] = float(z["ms"])
            runs.append(m)
        out[name] = {"default, schedule 4 1": runs}
    return out


def main(argv):
    if "--dump" in argv:
        dump(argv[argv.index("--dump") + 1])
        return
    before = []  # fills of older commits, from their --dump
    for i, arg in enumerate(argv):
        if arg == "--before":
            before.append((argv[i + 2], measured_dump(argv[i + 1])))
    data = collect()
    body = []
    for name, by_label in data.items():
        rows = []
        items = list(by_label.items())
        for k, (commit, runs) in enumerate(before):
            label = f"default of commit {commit}, 4 1"
            items.insert(k, (label, runs[name]["default, schedule 4 1"]))
        for label, runs in items:
            cov, cov_sd = summary(runs, "surface_coverage")
            ks, ks_sd = summary(runs, "depth_ks")
            rows.append([
                label, f"{cov:.3f} ± {cov_sd:.3f}", f"{ks:.3f} ± {ks_sd:.3f}",
                f"{100 * summary(runs, 'vertex_containment')[0]:.3f}",
                f"{100 * summary(runs, 'fiber_containment')[0]:.2f}",
                f"{statistics.median(r['ms'] for r in runs):.1f}",
            ])  # fmt: skip
        ref = statistics.mean(r["surface_coverage_uniform"] for r in data[name][items[-1][0]])
        body.append(f"### {name} (scaled to 50), {N} fibers, t2d, l = 10, seeds {SEEDS}\n")
        body.append(table(["fit", "surface coverage", "depth KS", "vertex cont. (%)",
                           "fiber cont. (%)", "time (ms, median)"], rows))  # fmt: skip
        body.append(f"\nUniform random vertices, as many as the fill has: coverage {ref:.3f}.\n")
    body.append(
        "Mean ± standard deviation over the seeds; measures at the full level (exact "
        "distance, 20,000 surface and reference points). Coverage: the share of surface "
        "points with a fiber vertex within 2 % of the box's largest side (1 unit). Depth "
        "KS: Kolmogorov–Smirnov distance between the depths of the vertices and of uniform "
        "interior points. The default's two rules (`_kernels._fit_one`): when a coarse "
        "move brings a fiber inside, the fiber backs out the way it came a fine step at a "
        "time while it still fits (since commit a7637df); and a coarse level hands over to "
        "the fine one once the fiber is within a fine step of fitting, so the last approach "
        "is the paper's search (since commit 18e7bb1; it is what brings the dragon's thin "
        "parts back). Rejection sampling keeps fibers away from the surface. Times are "
        f"medians on this machine at load average {os.getloadavg()[0]:.0f} on "
        f"{os.cpu_count()} cores: they show order, not speed (the fit's speed is in "
        '"Headline").'
    )
    write_section("outline", "Keeping the outline: the default fit, the paper's search and "
                  "rejection sampling", "\n".join(body),
                  "python benchmarks/bench_outline.py [--before DIR COMMIT ...]")  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
