"""Benchmark of the non-penetration pass and of fill fractions (issue 7).

Writes ``benchmarks/results/contact.md``: fill time with and without ``no_overlap`` for
2048 and 100k fibers, and the largest fill fraction reached without overlap on the bunny
(scaled to 50 units) for fiber radius 0.05, 0.1 and 0.2 at length 10.

    .venv/bin/python benchmarks/bench_contact.py            # the full run
    .venv/bin/python benchmarks/bench_contact.py --quick    # small counts, to try it out
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from _common import cpu_model

import fiberfill as ff
from fiberfill.fit import FitParams
from fiberfill.pipeline import count_for
from fiberfill.sdf import SDFGrid

ROOT = Path(__file__).resolve().parents[1]
BUNNY = ROOT.parent / "shared" / "meshes" / "stanford-bunny.ply"


NOTES = [
    "### Notes",
    "",
    "- 100k fibers with `no_overlap` (radius 0.01, 0.48 % of the sphere) did not finish:",
    "  two runs were stopped, after 16 min 42 s and after 12 min, on this shared 2-core",
    "  machine (the shape fit of the same 100k fibers takes 1.1 s). Even that",
    "  thin, 100k fibers of length 10 cross about 5 others each (excluded volume",
    "  ~ (pi/2) l^2 2r per fiber times 1.5 fibers per unit volume), so nearly every fiber",
    "  is active in the first rounds. For each one, the conflict graph and the pair lists",
    "  scan about 40k candidate segments a round (27 cells of about 47 segments, for each",
    "  of 31 segments). The pass is linear in the count at a fixed fill fraction, but its",
    "  constant is large. Ways to cut it: keep the conflict graph between rounds, move",
    "  several steps a round once few fibers are active, and use a smaller step where",
    "  fibers are thin.",
    "- In the fill-fraction ladder, the fraction after the last rung is a lower bound on",
    "  what this method can reach. The failed rung usually keeps almost all of its target,",
    "  so a finer ladder would find more. Most of a failed rung's time goes to re-placement",
    "  tries, each ending on the patience rule.",
    "",
]


def machine() -> str:
    import numba

    try:
        load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    except OSError:
        load = "?"
    cpu = cpu_model()
    return (
        f"{cpu}, {os.cpu_count()} cores, numba {numba.__version__} with "
        f"{numba.get_num_threads()} threads, Python {platform.python_version()}; "
        f"load average at start {load}"
    )


def bunny_grid(cache: Path | None):
    shape = ff.load_mesh(BUNNY, scale_to=50)
    if cache is not None and cache.is_file():
        z = np.load(cache)
        grid = SDFGrid(z["values"], z["origin"], float(z["h"]), "mesh-exact-winding",
                       float(z["build"]), {"resolution": 128})  # fmt: skip
    else:
        grid = ff.sdf_grid(shape, resolution=128, max_fiber_length=10.0)
        if cache is not None:
            np.savez(cache, values=grid.values, origin=grid.origin, h=grid.h,
                     build=grid.build_seconds)  # fmt: skip
    return shape, grid


def timed_fills(shape, grid, count, radius, repeats, **kw):
    """Median fill and contact seconds over ``repeats`` runs (seeds 1..repeats)."""
    fill_s, contact_s, last = [], [], None
    for seed in range(1, repeats + 1):
        t0 = time.perf_counter()
        last = ff.fill(shape, count, radius=radius, grid=grid, rng=seed, measure=False, **kw)
        fill_s.append(time.perf_counter() - t0)
        contact_s.append(last.measures.get("contact_seconds", 0.0))
    return statistics.median(fill_s), statistics.median(contact_s), last


def speed_rows(shape, grid, cases, repeats_small, no_overlap_max):
    rows = []
    for count, radius in cases:
        reps = repeats_small if count <= 10_000 else 1
        for no_overlap in (False, True) if count <= no_overlap_max else (False,):
            f, c, agg = timed_fills(shape, grid, count, radius, reps, no_overlap=no_overlap)
            m = agg.measures
            rows.append(
                f"| {count} | {radius:g} | {'yes' if no_overlap else 'no'} | {reps} | {f:.2f} | "
                f"{c:.2f} | {m.get('contact_rounds', '-')} | {m.get('contact_moved', '-')} | "
                f"{m.get('contact_dropped', '-')} | {100 * m['volume_fraction']:.3f} % |"
            )
            print(rows[-1], flush=True)
    return rows


def ladder(shape, grid, radius, start, stop, tries):
    """Ask for fill fractions start, 2 start, ... until one is not reached."""
    rows, best = [], 0.0
    f = start
    fit = FitParams(replace_tries=tries)
    while f <= stop:
        t0 = time.perf_counter()
        agg = ff.fill(shape, length=10.0, radius=radius, grid=grid, rng=1, measure=False,
                      no_overlap=True, fill_fraction=f, fit_params=fit)  # fmt: skip
        dt = time.perf_counter() - t0
        m = agg.measures
        reached = m["volume_fraction"]
        best = max(best, reached)
        asked = count_for(grid.inside_volume(), [ff.FiberKind(length=10.0, radius=radius)],
                          fill_fraction=f)  # fmt: skip
        rows.append(
            f"| {radius:g} | {100 * f:.2f} % | {asked} | {agg.n_fibers} | "
            f"{100 * reached:.2f} % | {m['contact_rounds']} | {dt:.1f} |"
        )
        print(rows[-1], flush=True)
        if m["fill_fraction_short"]:
            break
        f *= 2
    return rows, best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small counts (a trial run)")
    ap.add_argument("--grid-cache", type=Path, help="reuse the bunny grid from this .npz")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "contact.md")
    ap.add_argument("--skip-speed", action="store_true")
    ap.add_argument("--skip-bunny", action="store_true")
    ap.add_argument("--counts", type=int, nargs="+", default=[2048, 100_000],
                    help="fiber counts of the speed table")  # fmt: skip
    ap.add_argument("--no-overlap-max", type=int, default=10**9,
                    help="time no_overlap only up to this many fibers")  # fmt: skip
    args = ap.parse_args(argv)
    command = "python benchmarks/bench_contact.py " + " ".join(sys.argv[1:])
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    info = machine()
    lines = [
        "## Non-penetration and fill fractions (beyond the paper)",
        "",
        f"Machine: {info}. Run {started}: `{command}`.",
        "The machine is shared with other jobs (the load average above), so wall times are",
        "noisy, and slower than on an idle machine; read them for their order of magnitude.",
        "",
    ]
    # Warm up: load the compiled kernels (numba's cache) outside the timings.
    ff.fill(ff.Sphere(radius=6.0), 40, length=6.0, radius=0.15, no_overlap=True, rng=0,
            resolution=16, measure=False)  # fmt: skip
    if not args.skip_speed:
        sphere = ff.builtin("sphere")
        grid = ff.sdf_grid(sphere, resolution=128, max_fiber_length=10.0)
        counts = [5000 if args.quick and c > 5000 else c for c in args.counts]
        cases = [(c, 0.05 if c <= 2048 else 0.01) for c in counts]
        rows = speed_rows(sphere, grid, cases, 1 if args.quick else 3, args.no_overlap_max)
        skipped = [c for c in counts if c > args.no_overlap_max]
        lines += [
            "### Time with and without `no_overlap` (sphere of radius 25, crimp t2d, l = 10)",
            "",
            "Median wall time of `fill` (placement, fit, contact; the grid prebuilt, measures",
            "off, kernels loaded) over the runs shown. Counts above 2048 use radius 0.01: at",
            "radius 0.05, 100k fibers of length 10 are 12 % of the sphere's volume, more than",
            "a random packing of such thin rods (aspect ratio 100) can hold.",
            "",
            "| fibers | radius | no_overlap | runs | fill (s) | contact (s) | rounds | moved "
            "| dropped | fill fraction |",
            "|---|---|---|---|---|---|---|---|---|---|",
            *rows,
            "",
        ]
        if skipped:
            lines += [
                f"Not timed with `no_overlap`: {', '.join(map(str, skipped))} fibers "
                "(`--no-overlap-max`; see the notes below the tables).",
                "",
            ]
    if not args.skip_bunny:
        shape, grid = bunny_grid(args.grid_cache)
        lines += [
            "### Largest fill fraction without overlap: the bunny scaled to 50, l = 10",
            "",
            "`fill(..., no_overlap=True, fill_fraction=f)` for f doubling from a start until",
            "one is not reached (fibers never freed are dropped after 2 re-placement tries;",
            "the fraction kept is reported). Crimp t2d, 32 vertices, grid 128, seed 1. Bunny",
            f"volume by the grid: {grid.inside_volume():.0f} cubic units.",
            "",
            "| radius | asked | count | kept | reached | rounds | time (s) |",
            "|---|---|---|---|---|---|---|",
        ]
        summary = []
        for radius, start in ((0.05, 0.01), (0.1, 0.02), (0.2, 0.04)):
            if args.quick:
                start *= 0.25
            rows, best = ladder(shape, grid, radius, start, 0.64, tries=2)
            lines += rows
            summary.append(f"radius {radius:g}: {100 * best:.2f} %")
        lines += ["", "Largest reached: " + "; ".join(summary) + ".", ""]
    lines += NOTES
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
