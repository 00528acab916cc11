"""Settling (issue 23, ``--settle``): the lay-down, fibers dropped one at a time onto the
pile (``FlexParams.drop``, the default), side by side with relaxing every fiber at once
(``drop=False``, the earlier default), in one run. Writes ``benchmarks/results/settle.md``.

Noodles in ``builtin:bowl`` (y from -15 to 10; the noodles recipe: l 26-34, r 0.45, 48
vertices; seed 1) at a few counts, a felt layer in ``builtin:box`` (t1e, l 20, r 0.25, 300
fibers) and 30 noodles held to a 5-degree allowance (seeds 2 and 3). Each row: the fibers
kept, those dropped (by the lay-down: no room; by the contact pass after it), the
overlapping fibers left, the closest gap over 2r (1: touching), where the pile lies (the
median and 95th percentile of the vertices' heights), the largest bend change and what is
left beyond the allowance, the largest stretch, the median tilt of a fiber's ends from
level, and the seconds (the relaxation's, and the whole fill's). The all-at-once rows are
slow (tens of seconds to minutes): ``--together-up-to`` caps the counts they run at.

Usage::

    python benchmarks/bench_settle.py                     # 100, 200 and 500 noodles
    python benchmarks/bench_settle.py --noodles 100 --together-up-to 100
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import load_average, table, write_section

import fiberfill as ff
from fiberfill.beyond.contact import contact_state
from fiberfill.beyond.flex import FlexParams

HEADER = ["fill", "way", "asked", "kept", "dropped: no room", "dropped: contact pass",
          "overlapping", "gap / 2r", "median y", "95 % y", "bend change (deg)",
          "beyond the allowance (deg)", "stretch", "median tilt (deg)", "flex (s)",
          "total (s)"]  # fmt: skip


def _tilt(agg) -> float:
    ends = agg.points[agg.offsets[1:] - 1] - agg.points[agg.offsets[:-1]]
    up = np.abs(ends[:, 1]) / np.maximum(np.linalg.norm(ends, axis=1), 1e-300)
    return float(np.degrees(np.median(np.arcsin(np.minimum(up, 1.0)))))


def _row(label, drop, n, shape, seed, allowance=45.0, **fill):
    t = time.perf_counter()
    agg = ff.fill(shape, n, settle="y", flex=FlexParams(drop=drop, allowance=allowance),
                  rng=seed, measures="none", **fill)  # fmt: skip
    seconds = time.perf_counter() - t
    m = agg.measures
    _, clear = contact_state(agg.points, agg.counts, agg.radii)
    y = agg.points[:, 1]
    return [label, "laid down" if drop else "all at once", n, agg.n_fibers,
            m.get("flex_dropped", 0), m.get("contact_dropped", 0), m["overlapping_fibers"],
            f"{1 + clear.min() / (2 * agg.radii.min()):.3f}", f"{np.median(y):.1f}",
            f"{np.percentile(y, 95):.1f}", f"{m['flex_bend_max_deg']:.1f}",
            f"{m['flex_bend_excess_deg']:.2f}", f"{m['flex_stretch_max']:.1e}",
            f"{_tilt(agg):.0f}", f"{m['flex_seconds']:.1f}", f"{seconds:.1f}"]  # fmt: skip


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--noodles", type=int, nargs="+", default=[100, 200, 500])
    ap.add_argument("--together-up-to", type=int, default=200,
                    help="run the all-at-once rows only up to this many noodles")  # fmt: skip
    a = ap.parse_args()
    noodles = dict(kinds=ff.load_recipe("noodles").kinds)
    felt = dict(crimp="t1e", length=20.0, radius=0.25)
    rows = []
    start = load_average()
    for n in a.noodles:
        for drop in (True, False):
            if drop or n <= a.together_up_to:
                rows.append(_row(f"bowl, {n} noodles", drop, n, ff.builtin("bowl"), 1,
                                 **noodles))  # fmt: skip
                print(rows[-1], flush=True)
    for drop in (True, False):
        rows.append(_row("box, felt of 300", drop, 300, ff.builtin("box"), 1, **felt))
        print(rows[-1], flush=True)
    for seed in (2, 3):
        for drop in (True, False):
            rows.append(_row(f"bowl, 30 noodles, allowance 5, seed {seed}", drop, 30,
                             ff.builtin("bowl"), seed, allowance=5.0, **noodles))  # fmt: skip
            print(rows[-1], flush=True)
    body = (__doc__.split("\n\n", 1)[1].rsplit("\n\nUsage", 1)[0] + "\n\n"
            + table(HEADER, rows)
            + f"\n\nLoad average (1, 5, 15 min) {start} at the start, {load_average()} at "
            "the end (2 cores).")  # fmt: skip
    write_section("settle", "Settling: the lay-down against relaxing every fiber at once",
                  body, "python benchmarks/bench_settle.py")  # fmt: skip


if __name__ == "__main__":
    main()
