"""Write time of every output format, for 2048 and 1,000,000 fibers.

The aggregates are random 32-vertex polylines with colours (the fit does not change what a
writer does, so none is run). Each figure is the median of a few writes (one where a
single write takes longer than ``--slow`` seconds); the file is deleted after each write.
Writes the section ``benchmarks/results/io.md``.

Usage::

    python benchmarks/bench_io.py                       # 2048 and 1M fibers, all formats
    python benchmarks/bench_io.py --sizes 2048 --repeats 5 --formats .usdc .hair
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

import numpy as np
from _common import cpu_model

import fiberfill as ff
from fiberfill import io

ROOT = Path(__file__).resolve().parents[1]
ORDER = [".npz", ".hair", ".ply", ".usdc", ".usd", ".glb", ".usda", ".gltf", ".obj", ".pbrt"]
TUBES = [".obj", ".ply", ".glb"]


def random_aggregate(n_fibers: int, n_vertices: int = 32, seed: int = 0) -> ff.Aggregate:
    """``n_fibers`` random-walk polylines of ``n_vertices`` vertices, with colours."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(size=(n_fibers, n_vertices, 3)).astype(np.float64) * 0.18
    start = rng.uniform(-25, 25, (n_fibers, 1, 3))
    pts = (np.cumsum(steps, axis=1) + start).reshape(-1, 3)
    return ff.Aggregate(
        pts,
        np.full(n_fibers, n_vertices),
        radii=0.05,
        lengths=10.0,
        colors=rng.random((n_fibers, 3)),
        params={"bench": True},
        measures={"fibers": n_fibers},
    )


def time_write(agg, path: Path, repeats: int, slow: float, **options) -> tuple[float, int, int]:
    """Median seconds, number of writes, file bytes."""
    times, size = [], 0
    for _ in range(repeats):
        t = time.perf_counter()
        io.write(agg, path, **options)
        times.append(time.perf_counter() - t)
        size = path.stat().st_size
        path.unlink()
        if times[-1] > slow:
            break
    return statistics.median(times), len(times), size


def _machine() -> str:
    cpu = cpu_model()
    versions = []
    for pkg in ("numpy", "usd-core", "trimesh"):
        try:
            versions.append(f"{pkg} {metadata.version(pkg)}")
        except metadata.PackageNotFoundError:
            pass
    return (
        f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, "
        f"Python {platform.python_version()}, " + ", ".join(versions)
    )


def _fmt_s(t):
    return "-" if t is None else (f"{t:.3f}" if t < 1 else f"{t:.2f}")


def _fmt_mb(b):
    return "-" if b is None else f"{b / 1e6:,.1f}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[2048, 1_000_000])
    parser.add_argument("--formats", nargs="+", default=ORDER)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--slow", type=float, default=20.0, help="one write only above this")
    parser.add_argument("--tube-size", type=int, default=2048, help="fibers for --tubes rows")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "io.md")
    parser.add_argument("--tmp", type=Path, default=None, help="folder for the written files")
    args = parser.parse_args(argv)

    load_start = os.getloadavg()[0]
    rows: dict[str, dict[int, tuple]] = {}
    with tempfile.TemporaryDirectory(dir=args.tmp) as tmp:
        # One untimed write per format first: the first USD write loads pxr's plugins.
        warm = random_aggregate(8)
        for suffix in args.formats:
            time_write(warm, Path(tmp) / f"warm{suffix}", 1, args.slow)
        for n in args.sizes:
            agg = random_aggregate(n)
            for suffix in args.formats:
                t, k, size = time_write(agg, Path(tmp) / f"bench{suffix}", args.repeats, args.slow)
                rows.setdefault(suffix, {})[n] = (t, k, size)
                print(f"{suffix:6} {n:>9} fibers  {t:8.3f} s  ({k} writes)  {size / 1e6:9.1f} MB")
                sys.stdout.flush()
            del agg
        tube_rows = {}
        agg = random_aggregate(args.tube_size)
        for suffix in TUBES:
            t, k, size = time_write(
                agg, Path(tmp) / f"tubes{suffix}", args.repeats, args.slow, tubes=True, sides=6
            )
            tube_rows[suffix] = (t, k, size)
            print(f"{suffix:6} tubes {args.tube_size:>6} fibers  {t:8.3f} s  {size / 1e6:9.1f} MB")

    load_end = os.getloadavg()[0]
    sizes = args.sizes
    head = "| format | " + " | ".join(f"{n:,} fibers (s)" for n in sizes)
    head += " | " + " | ".join(f"{n:,} fibers file (MB)" for n in sizes) + " |"
    lines = [
        "## Write times per format",
        "",
        f"Random 32-vertex polylines with per-fiber colours, written through `fiberfill.write`; "
        f"median of up to {args.repeats} writes (a single write where one takes more than "
        f"{args.slow:g} s: marked *), after one untimed warm-up write per format (the first USD "
        "write loads pxr's plugins, about 0.1 s). Time includes the rename of the temporary "
        "file; the disk is the machine's local disk, files deleted after each write.",
        "",
        head,
        "|---|" + "---:|" * (2 * len(sizes)),
    ]
    for suffix in args.formats:
        cells, mb = [], []
        for n in sizes:
            t, k, size = rows[suffix][n]
            cells.append(_fmt_s(t) + ("*" if k == 1 and args.repeats > 1 else ""))
            mb.append(_fmt_mb(size))
        lines.append(
            f"| `{suffix}` {io.FORMATS.get(suffix, '')} | " + " | ".join(cells + mb) + " |"
        )
    lines += [
        "",
        f"Tube meshes (`--tubes`, 6 sides, caps) of {args.tube_size:,} fibers: "
        + ", ".join(f"`{s}` {_fmt_s(t)} s ({_fmt_mb(b)} MB)" for s, (t, _, b) in tube_rows.items())
        + ". Tubes are for thousands of fibers: a million would be 192 M vertices.",
        "",
        f"Machine: {_machine()}. The machine is shared with other agents' builds and tests "
        "(2 cores in all), so the figures are noisy: read them as orders of magnitude "
        f"(1-minute load average {load_start:.1f} at the start, {load_end:.1f} at the end).",
        "",
        "Command: `"
        + " ".join([".venv/bin/python benchmarks/bench_io.py", *(argv or sys.argv[1:])])
        + "`",
        "",
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
