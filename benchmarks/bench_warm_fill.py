"""Repeated fills of one built-in shape in one process (a batch worker, the studio, a
script's loop): the median fill time and the grid's share of it.

    PYTHONPATH=OLD/src python benchmarks/bench_warm_fill.py    # a tree to compare with
    python benchmarks/bench_warm_fill.py [--shape blob] [--count 2048] [--fills 15]
"""

from __future__ import annotations

import argparse
import statistics
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shape", default="blob")
    ap.add_argument("--count", type=int, default=2048)
    ap.add_argument("--fills", type=int, default=15)
    a = ap.parse_args(argv)
    import fiberfill as ff

    shape = ff.builtin(a.shape)
    ff.fill(shape, a.count, rng=0)  # the first fill builds (or loads) the grid
    fills, grids = [], []
    for i in range(a.fills):
        t = time.perf_counter()
        agg = ff.fill(shape, a.count, rng=i + 1, measures="none")
        fills.append(time.perf_counter() - t)
        grids.append(agg.measures["grid_seconds"])
    print(f"{a.shape} {a.count} fibers, {a.fills} fills after the first: median fill "
          f"{1e3 * statistics.median(fills):.1f} ms, of which the grid "
          f"{1e3 * statistics.median(grids):.2f} ms")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
