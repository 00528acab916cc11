"""Alembic (``.abc``) write and read times against USD crate and npz, 2048 and 1M fibers.

The aggregates are bench_io's random 32-vertex polylines with colours. Each figure is the
median of a few runs (one where a run takes longer than ``--slow`` seconds), writes and
reads in the same process. Writes the section ``benchmarks/results/alembic.md``.

Usage::

    python benchmarks/bench_alembic.py
    python benchmarks/bench_alembic.py --sizes 2048 --repeats 5
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from functools import partial
from importlib import metadata
from pathlib import Path

from _common import cpu_model
from bench_io import random_aggregate

import fiberfill as ff

ROOT = Path(__file__).resolve().parents[1]
FORMATS = [".abc", ".usdc", ".npz"]
READABLE = {".abc", ".npz"}


def _median(fn, repeats, slow):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
        if times[-1] > slow:
            break
    return statistics.median(times), len(times)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[2048, 1_000_000])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--slow", type=float, default=20.0)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "alembic.md")
    args = parser.parse_args(argv)
    load_start = os.getloadavg()[0]
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for suffix in FORMATS:  # warm-up: the first USD write loads pxr's plugins
            ff.write(random_aggregate(8), Path(tmp) / f"warm{suffix}")
        for n in args.sizes:
            agg = random_aggregate(n)
            for suffix in FORMATS:
                path = Path(tmp) / f"bench{suffix}"
                w, kw = _median(partial(ff.write, agg, path), args.repeats, args.slow)
                size = path.stat().st_size
                r = kr = None
                if suffix in READABLE:
                    r, kr = _median(partial(ff.read, path), args.repeats, args.slow)
                path.unlink()
                rows[(suffix, n)] = (w, kw, r, kr, size)
                print(f"{suffix:6} {n:>9} fibers  write {w:7.3f} s  read {r or 0:7.3f} s  "
                      f"{size / 1e6:9.1f} MB", flush=True)  # fmt: skip
            del agg
    load_end = os.getloadavg()[0]

    def cell(t, k):
        if t is None:
            return "-"
        text = f"{t:.3f}" if t < 1 else f"{t:.2f}"
        return text + ("*" if k == 1 and args.repeats > 1 else "")

    lines = [
        "## Alembic write and read (issue 15)",
        "",
        "bench_io's random 32-vertex polylines with per-fiber colours, through "
        "`fiberfill.write` and `fiberfill.read`; median of up to "
        f"{args.repeats} runs (* a single run, over {args.slow:g} s), in one process. The "
        "Alembic file holds the points, per-vertex widths twice (`width` and Unreal's "
        "`groom_width`), per-fiber colours and lengths; USD holds widths once. fiberfill "
        "reads no USD (-).",
        "",
        "| format | fibers | write (s) | read (s) | file (MB) |",
        "|---|---:|---:|---:|---:|",
    ]
    for n in args.sizes:
        for suffix in FORMATS:
            w, kw, r, kr, size = rows[(suffix, n)]
            lines.append(
                f"| `{suffix}` | {n:,} | {cell(w, kw)} | {cell(r, kr)} | {size / 1e6:,.1f} |"
            )
    versions = []
    for pkg in ("numpy", "alembic3d", "usd-core"):
        try:
            versions.append(f"{pkg} {metadata.version(pkg)}")
        except metadata.PackageNotFoundError:
            pass
    lines += [
        "",
        f"Machine: {cpu_model()}, {os.cpu_count()} cores, " + ", ".join(versions) + ". Shared "
        "with other agents' work, so the figures are noisy (1-minute load average "
        f"{load_start:.1f} at the start, {load_end:.1f} at the end).",
        "",
        "Command: `"
        + " ".join([".venv/bin/python benchmarks/bench_alembic.py", *(argv or sys.argv[1:])])
        + "`",
        "",
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
