"""Scale: fill time and peak memory against fiber count and length, plus one-time costs.

Each point runs in a fresh process so its peak memory (ru_maxrss) is its own. The whole
``fiberfill fill`` command is timed for the largest count, as a user would run it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
from _common import RESULTS, ROOT, mesh, table, write_section

COUNTS = [512, 2048, 16384, 131072, 1048576]
LENGTHS = [2.5, 5.0, 10.0, 20.0, 40.0]

CHILD = r"""
import json, resource, sys, time
import numpy as np
import fiberfill as ff
count, length, path = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
shape = ff.load_mesh(path, scale_to=50)
t = time.perf_counter()
grid = ff.sdf_grid(shape, resolution=128, max_fiber_length=max(length, 10.0))
grid_s = time.perf_counter() - t
ff.fill(shape, 64, length=length, grid=grid, rng=0, measures="none")  # compiled, warm
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t = time.perf_counter()
agg = ff.fill(shape, count, crimp="t2d", length=length, grid=grid, rng=1)
total = time.perf_counter() - t
m = agg.measures
m.update(total=total, grid_build=grid_s,
         peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
         base_rss_mb=base / 1024)
print(json.dumps(m))
"""


def child(count, length, path):
    run = subprocess.run(
        [sys.executable, "-c", CHILD, str(count), str(length), str(path)],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(run.stdout.strip().splitlines()[-1])


def first_run_seconds():
    """The first fill on a fresh install (an older numba tree's caches emptied), then the
    CLI timed."""
    import shutil

    caches = list((ROOT / "src" / "fiberfill").rglob("__pycache__"))
    saved = []
    for c in caches:
        for f in list(c.glob("*.nbi")) + list(c.glob("*.nbc")):
            saved.append(f)
    backup = ROOT / "benchmarks" / ".nbcache-backup"
    shutil.rmtree(backup, ignore_errors=True)
    backup.mkdir()
    for i, f in enumerate(saved):
        shutil.move(f, backup / f"{i}__{f.name}")
    exe = [sys.executable, "-m", "fiberfill.cli", "fill", "builtin:blob", "-n", "2048", "-q"]
    t = time.perf_counter()
    subprocess.run(exe, check=True)
    cold = time.perf_counter() - t
    t = time.perf_counter()
    subprocess.run(exe, check=True)
    warm = time.perf_counter() - t
    shutil.rmtree(backup, ignore_errors=True)
    return cold, warm


def main():
    path = mesh("stanford-bunny.ply")
    rows, by_count = [], []
    for count in COUNTS:
        m = child(count, 10.0, path)
        by_count.append(m)
        rows.append(
            [
                count,
                f"{1000 * m['t1']:.1f}",
                f"{1000 * m['fit_seconds']:.1f}",
                f"{1000 * m['fill_seconds']:.1f}",
                f"{1e6 * m['fill_seconds'] / count:.2f}",
                f"{m['total']:.2f}",
                m["I"],
                f"{100 * m['vertex_containment']:.3f} %",
                f"{m['measured_fibers']}",
                f"{m['peak_rss_mb']:.0f}",
            ]
        )
    counts_tab = table(
        [
            "fibers",
            "t1 (ms)",
            "adjust (ms)",
            "fill (ms)",
            "µs / fiber",
            "fill() total (s)",
            "I",
            "vertex cont.",
            "measured fibers",
            "peak RSS (MB)",
        ],
        rows,
    )
    rows, by_len = [], []
    for length in LENGTHS:
        m = child(2048, length, path)
        by_len.append(m)
        rows.append(
            [
                length,
                f"{1000 * m['fill_seconds']:.1f}",
                m["I"],
                f"{100 * m['vertex_containment']:.3f} %",
                f"{100 * m['fiber_containment']:.2f} %",
                m["replaced"],
            ]
        )
    len_tab = table(["length", "fill (ms)", "I", "vertex cont.", "fiber cont.", "re-placed"], rows)
    # The whole command at a million fibers, as a user runs it (grid built, cache as is).
    cmd = [
        sys.executable,
        "-m",
        "fiberfill.cli",
        "fill",
        str(path),
        "--scale-to",
        "50",
        "-n",
        "1048576",
        "--seed",
        "1",
        "--json",
    ]
    t = time.perf_counter()
    run = subprocess.run(["/usr/bin/time", "-v", *cmd], capture_output=True, text=True)
    cli_s = time.perf_counter() - t
    rss = [ln for ln in run.stderr.splitlines() if "Maximum resident" in ln]
    cli_rss = int(rss[0].split(":")[1]) / 1024 if rss else float("nan")
    cold, warm = first_run_seconds()
    plot(by_count, by_len)
    body = f"""
Bunny (`stanford-bunny.ply`) scaled to 50, t2d, grid 128 built once per process, kernels
compiled before timing. `fill` = placement + adjustment (+ re-placement); `fill() total`
adds fiber generation and the exact-distance measures (on a sample of at most 262,144
vertices, `measured fibers`). Peak RSS is the whole process's.

**By fiber count** (length 10):

{counts_tab}

**By fiber length** (2048 fibers):

{len_tab}

**The whole command at 1,048,576 fibers** (`fiberfill fill stanford-bunny.ply --scale-to 50
-n 1048576`, grid build included): {cli_s:.1f} s wall, peak RSS {cli_rss:.0f} MB.

**One-time costs**: first `fiberfill fill` after an install {cold:.1f} s; the same command
again {warm:.1f} s (the kernels are compiled into the wheel: nothing compiles on first use).

![scaling](docs/scaling.png)
"""
    write_section("scaling", "Scale", body, "python benchmarks/bench_scaling.py")


def plot(by_count, by_len):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(12, 3.6))
    n = np.array(COUNTS)
    ax[0].loglog(n, [m["fill_seconds"] for m in by_count], "o-", label="fill (place + adjust)")
    ax[0].loglog(n, [m["total"] for m in by_count], "s--", label="fill() with measures")
    ax[0].loglog(n, n * by_count[1]["fill_seconds"] / n[1], ":", color="gray", label="linear")
    ax[0].set(xlabel="fibers", ylabel="seconds", title="time (bunny, l = 10)")
    ax[0].legend(fontsize=8)
    ax[1].loglog(n, [m["peak_rss_mb"] for m in by_count], "o-")
    ax[1].set(xlabel="fibers", ylabel="peak RSS (MB)", title="memory")
    ax[2].plot(LENGTHS, [1000 * m["fill_seconds"] for m in by_len], "o-")
    ax[2].set(xlabel="fiber length", ylabel="fill (ms)", title="2048 fibers, by length")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    out = ROOT / "docs" / "scaling.png"
    out.parent.mkdir(exist_ok=True)
    fig.savefig(out, dpi=90)


if __name__ == "__main__":
    RESULTS.mkdir(exist_ok=True)
    main()
