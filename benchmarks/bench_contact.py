"""Benchmark of the non-penetration pass and of fill fractions (issue 7).

Writes ``benchmarks/results/contact.md``: fill time with and without ``no_overlap`` for
2048 and 100k fibers, and the largest fill fraction reached without overlap on the bunny
(scaled to 50 units) for fiber radius 0.05, 0.1 and 0.2 at length 10.

    .venv/bin/python benchmarks/bench_contact.py            # the full run
    .venv/bin/python benchmarks/bench_contact.py --quick    # small counts, to try it out
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from _common import load_average
from _common import machine as common_machine

import fiberfill as ff
from fiberfill.beyond.count import count_for
from fiberfill.fit import FitParams
from fiberfill.sdf import SDFGrid

ROOT = Path(__file__).resolve().parents[1]
BUNNY = ROOT.parent / "shared" / "meshes" / "stanford-bunny.ply"


NOTES = [
    "### Notes",
    "",
    "- What changed: the previous pass built a conflict graph of the active fibers each",
    "  round (joined when both could meet if both moved), coloured it greedily and moved",
    "  the colour classes one after another, with a copy of all points per class. In a",
    "  crowd nearly every active fiber is within reach of another, so the classes were",
    "  many and small. It now moves the active fibers in spatial blocks (8 colours of",
    "  blocks wider than two fibers can reach; one thread per block, Gauss-Seidel inside),",
    "  halves the steps after a round that frees less than a quarter, and gives each",
    "  re-placed fiber the best of 16 random poses. The hash stores each segment's",
    "  midpoint, fiber and pad contiguously, cell after cell.",
    "- Crowding, not the count, sets the cost. At the 2048-fiber row's crowding, 100k",
    "  fibers (48.8 times as many) take about 80 times as long as 2048 (4 rounds against",
    "  2, and a hash of all segments each round). Against the previous pass: 2048",
    "  fibers 0.13 -> 0.06 s, 20k 3.5 -> 3.1 s, 100k 7.6 -> 4.8 s; repeated runs on this",
    "  machine vary by up to 20 %. The crowded 100k row (44 % of the rod packing bound,",
    "  4.8 overlaps a fiber) now ends with no fiber dropped; the previous pass did not",
    "  finish it (here in 5 minutes, in the last session in 16). Nearly half of such a",
    "  fill is the first round (18 s of 38 s for 20k fibers at the same crowding, in a",
    "  sphere of radius 14.6, in a trial run), when nearly every fiber overlaps others",
    "  and the steps are still a whole segment, so each fiber has hundreds of segment",
    "  pairs within reach.",
    "- Ladder, before and after on this machine: radius 0.05 reaches 2.08 % (before",
    "  1.96 %), 0.1 reaches 3.99 % (3.81 %), 0.2 reaches 7.23 % (7.61 %: lower, the",
    "  thick fibers gained from the previous pass's 276 rounds at the full step, which",
    "  the new stopping rules cut to 48). The rungs 2 %, 4 % and 8 % take 4, 2 and 3 s,",
    "  against 87, 60 and 26 s before.",
    "- In the fill-fraction ladder, the fraction after the last rung is a lower bound on",
    "  what this method can reach. The failed rung usually keeps almost all of its target,",
    "  so a finer ladder would find more.",
    "- The ladder above is the pass of issue 7 alone. Since issue 14 a collective",
    "  relaxation follows where that pass leaves fibers overlapping; the section",
    '  "Denser packing without overlap" (bench_packing.py) gives the ladder before and',
    "  after it on one machine.",
    "",
]


LADDER_HEAD = [
    "| radius | asked | count | kept | reached | rounds | time (s) |",
    "|---|---|---|---|---|---|---|",
]


def before_section(paths: list[Path]) -> list[str]:
    """The tables of runs of this script on an older checkout (``--before``)."""
    speed, ladder, heads = [], [], []
    for path in paths:
        text = path.read_text().splitlines()
        heads.append(next((ln for ln in text if ln.startswith("Machine:")), "Machine: ?"))
        for ln in text:
            if ln.startswith("| ") and ln[2:3].isdigit():
                (speed if ln.count("|") == SPEED_HEAD[1].count("|") else ladder).append(ln)
    out = [
        "### Before: the previous pass (commit 4532ba8), same machine, run just before",
        "",
        *[f"{h}" for h in heads],
        "(With `PYTHONPATH=<a checkout of 4532ba8>/src`, then passed here as `--before`.)",
        "",
    ]
    if speed:
        out += ["The crowded 100k case was stopped after 5 minutes; it did not finish.", ""]
        out += [*SPEED_HEAD, *speed, ""]
    if ladder:
        out += [*LADDER_HEAD, *ladder, ""]
    return out


def machine() -> str:
    """``_common.machine()`` with the load average: this benchmark's times depend on it."""
    try:
        load = load_average()
    except OSError:
        load = "?"
    return f"{common_machine()}; load average at start {load}"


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
        last = ff.fill(shape, count, radius=radius, grid=grid, rng=seed, measures="none", **kw)
        fill_s.append(time.perf_counter() - t0)
        contact_s.append(last.measures.get("contact_seconds", 0.0))
    return statistics.median(fill_s), statistics.median(contact_s), last


def crowding(count, radius, volume, length=10.0):
    """Mean number of other fibers a fiber placed at random overlaps: the excluded volume
    of two randomly oriented rods, (pi / 2) l^2 (2 r), times the number density."""
    return math.pi / 2 * length**2 * 2 * radius * count / volume


def speed_rows(cases, repeats_small, no_overlap_max):
    rows = []
    for count, radius, sphere_r in cases:
        sphere = ff.Sphere(radius=sphere_r)
        grid = ff.sdf_grid(sphere, resolution=128, max_fiber_length=10.0)
        reps = repeats_small if count <= 10_000 else 1
        c = crowding(count, radius, sphere.exact_volume)
        bound = 5.4 / (10.0 / (2 * radius))  # random rod packing, Philipse 1996
        for no_overlap in (False, True) if count <= no_overlap_max else (False,):
            f, t, agg = timed_fills(sphere, grid, count, radius, reps, no_overlap=no_overlap)
            m = agg.measures
            phi = m["volume_fraction"]
            rows.append(
                f"| {count} | {radius:g} | {sphere_r:g} | {100 * phi:.3f} % | "
                f"{100 * phi / bound:.0f} % | {c:.1f} | {'yes' if no_overlap else 'no'} | "
                f"{reps} | {f:.2f} | {t:.2f} | {m.get('contact_rounds', '-')} | "
                f"{m.get('contact_moved', '-')} | {m.get('contact_replaced', '-')} | "
                f"{m.get('contact_dropped', '-')} |"
            )
            print(rows[-1], flush=True)
    return rows


SPEED_HEAD = [
    "| fibers | radius | sphere radius | fill fraction | of the rod packing bound "
    "| crowding | no_overlap | runs | fill (s) | contact (s) | rounds | moved | re-placed "
    "| dropped |",
    "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
]


def _case(text):
    try:
        count, radius, sphere_r = text.split(":")
        return int(count), float(radius), float(sphere_r)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: need COUNT:RADIUS:SPHERE_RADIUS") from None


#: The speed table: 2048 fibers; 100k at the same crowding in a larger sphere (the
#: sphere's volume grows with the count); and 100k in the same sphere, thinner.
CASES = [(2048, 0.05, 25.0), (20_000, 0.01, 25.0), (100_000, 0.05, 91.4), (100_000, 0.01, 25.0)]


def ladder(shape, grid, radius, start, stop, tries):
    """Ask for fill fractions start, 2 start, ... until one is not reached."""
    rows, best = [], 0.0
    f = start
    fit = FitParams(replace_tries=tries)
    while f <= stop:
        t0 = time.perf_counter()
        agg = ff.fill(shape, length=10.0, radius=radius, grid=grid, rng=1, measures="none",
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
    ap.add_argument("--cases", type=_case, nargs="+", default=CASES,
                    help="speed table rows, COUNT:RADIUS:SPHERE_RADIUS")  # fmt: skip
    ap.add_argument("--before", type=Path, nargs="+",
                    help="add the speed table of a run on an older checkout")  # fmt: skip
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
            resolution=16, measures="none")  # fmt: skip
    if not args.skip_speed:
        cases = [(min(c, 5000) if args.quick else c, r, R) for c, r, R in args.cases]
        rows = speed_rows(cases, 1 if args.quick else 3, args.no_overlap_max)
        skipped = sorted({c for c, _, _ in cases if c > args.no_overlap_max})
        lines += [
            "### Time with and without `no_overlap` (spheres, crimp t2d, l = 10)",
            "",
            "Median wall time of `fill` (placement, fit, contact; the grid prebuilt, measures",
            "off, kernels loaded) over the runs shown. *Crowding* is the mean number of other",
            "fibers a fiber placed at random overlaps ((pi/2) l^2 2r times fibers per unit",
            "volume); *of the rod packing bound* compares the fill fraction with what random",
            "packings of rigid rods of that aspect ratio hold (5.4 / (l / 2r), Philipse 1996).",
            "The 2048-fiber row and the first 100k row have the same crowding: the sphere",
            "grows with the count. The last row puts 100k thinner fibers in the first",
            "sphere, ten times as crowded.",
            "",
            *SPEED_HEAD,
            *rows,
            "",
        ]
        if skipped:
            lines += [
                f"Not timed with `no_overlap`: {', '.join(map(str, skipped))} fibers "
                "(`--no-overlap-max`).",
                "",
            ]
    if args.before is not None:
        lines += before_section(args.before)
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
            *LADDER_HEAD,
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
