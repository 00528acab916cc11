"""Flexible fibers against issue 23's speed targets. Writes ``benchmarks/results/flex_speed.md``.

The whole command, as a user runs it (``python -m fiberfill.cli fill ... -q``, a new
process each time, the grid cached by a first run), median wall seconds over three seeds:

- 2048 flexible fibers on the bunny with ``--no-overlap`` (issue 23: 5 s or less), at the
  default radius and at r = 0.1;
- noodles settled in ``builtin:bowl`` (issue 23: 500 in 10 s or less), laid down (the
  default), at a few counts, one seed each, with the noodles kept (the rest found no room).

Usage: ``python benchmarks/bench_flex_speed.py [--noodles 100 200 500]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile

from _common import ROOT, mesh, table, write_section
from bench_core import _cli

import fiberfill as ff

BUNNY = ["fill", str(mesh("stanford-bunny.ply")), "--scale-to", "50", "-n", "2048",
         "--no-overlap", "--flex", "1"]  # fmt: skip


def wall(args, out) -> float:
    return _cli(ROOT / "src", [*args, "-o", out, "-q"])[0]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--noodles", type=int, nargs="+", default=[100, 200, 500])
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        out = f"{tmp}/a.npz"
        wall(BUNNY + ["--seed", "9"], out)  # the grid into the cache
        for label, extra in (("default (0.05)", []), ("0.1", ["--radius", "0.1"])):
            times = [wall(BUNNY + extra + ["--seed", str(s)], out) for s in (1, 2, 3)]
            rows.append([f"bunny, 2048 fibers, --no-overlap --flex 1, r {label}",
                         f"{statistics.median(times):.2f}", "5"])  # fmt: skip
            print(rows[-1], flush=True)
        for n in a.noodles:
            t = wall(["fill", "builtin:bowl", "--recipe", "noodles", "--settle", "-n", str(n),
                      "--seed", "1"], out)  # fmt: skip
            kept = len(ff.read(out).counts)
            rows.append([f"bowl, {n} noodles, --settle ({kept} kept)", f"{t:.1f}",
                         "500 in 10"])  # fmt: skip
            print(rows[-1], flush=True)
    body = (__doc__.split("\n\n", 1)[1].rsplit("\n\nUsage", 1)[0] + "\n\n"
            + table(["fill", "whole command (s)", "issue 23 asks (s)"], rows)
            + f"\n\nLoad average {os.getloadavg()[0]:.1f} at the end (2 cores).")  # fmt: skip
    write_section("flex_speed", "Flexible fibers: the whole command against issue 23's speed "
                  "targets", body, "python benchmarks/bench_flex_speed.py")  # fmt: skip


if __name__ == "__main__":
    main()
