"""What a person at a prompt waits for: the whole `fiberfill fill` command, split into its
parts (issue 17), for 2048 fibers on a cached grid, and for a million fibers.

Each figure is the median of fresh processes (the command is one process), alternating
the commits compared so that both see the same machine load. ``--src DIR`` times another
checkout's ``src`` (an older commit) in the same run.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import ROOT, mesh, table, write_section

REPEATS = 5
BIG_REPEATS = 3

#: Run in a fresh process: times each part of the command as the CLI does it.
PARTS = r"""
import json, sys, time
t0 = time.perf_counter()
import fiberfill.cli  # noqa: F401  (what the command imports)
import fiberfill as ff
from fiberfill import io

try:
    from fiberfill.kernels import fit as _kernels
except ImportError:  # a tree from before fiberfill.kernels
    from fiberfill import _kernels
t1 = time.perf_counter()
getattr(_kernels, "warm_up", lambda: None)()  # numba's kernel load (older trees)
t2 = time.perf_counter()
shape = ff.shape_from_spec(sys.argv[1], scale_to=None if sys.argv[2] == "-" else float(sys.argv[2]))
n = int(sys.argv[3])
grid = ff.sdf_grid(shape, max_fiber_length=10.0)
t3 = time.perf_counter()
kw = {"measure": False}
agg = ff.fill(shape, n, grid=grid, rng=1, **kw)
t4 = time.perf_counter()
from fiberfill.measure import fit_measures
import numpy as np
level = {"level": "fast", "grid": grid} if "fast" in fit_measures.__doc__ else {}
fit_measures(shape, agg.points, agg.counts, agg.lengths, rng=np.random.default_rng(1), **level)
t5 = time.perf_counter()
io.write(agg, sys.argv[4])
t6 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "kernel load": t2 - t1, "shape + grid": t3 - t2,
                  "fill": t4 - t3, "measures": t5 - t4, "write": t6 - t5}))
"""


def _env(src):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(src)
    # Bytecode cached as after `pip install` (this machine's shell sets
    # PYTHONDONTWRITEBYTECODE, which would recompile every module at every start).
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def whole(src, argv, out):
    """Wall seconds and peak RSS (MB) of one `fiberfill fill` process."""
    cmd = [sys.executable, "-c", "import sys; from fiberfill.cli import main; sys.exit(main())"]
    t = time.perf_counter()
    run = subprocess.run(
        ["/usr/bin/time", "-f", "%M", *cmd, "fill", *argv, "-o", out, "-q"],
        env=_env(src), capture_output=True, text=True,
    )  # fmt: skip
    wall = time.perf_counter() - t
    if run.returncode:
        raise RuntimeError(run.stderr)
    return wall, int(run.stderr.strip().splitlines()[-1]) / 1024


def parts(src, shape, scale, n, out):
    run = subprocess.run([sys.executable, "-c", PARTS, shape, scale, str(n), out], env=_env(src),
                         capture_output=True, text=True)  # fmt: skip
    if run.returncode:
        raise RuntimeError(run.stderr)
    return json.loads(run.stdout.strip().splitlines()[-1])


def first_run(src, tmp):
    """The command with an empty grid cache (and, for a numba tree, an empty numba cache),
    as right after install."""
    env = _env(src) | {"NUMBA_CACHE_DIR": tempfile.mkdtemp(dir=tmp),
                       "FIBERFILL_CACHE_DIR": tempfile.mkdtemp(dir=tmp)}  # fmt: skip
    cmd = [sys.executable, "-m", "fiberfill.cli", "fill", "builtin:blob", "-n", "2048", "-o",
           f"{tmp}/first.npz", "-q"]  # fmt: skip
    t = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    return time.perf_counter() - t


def main(argv):
    srcs = {"now": Path(argv[argv.index("--now") + 1]).resolve() if "--now" in argv
            else ROOT / "src"}  # fmt: skip
    if "--src" in argv:
        srcs = {"before": Path(argv[argv.index("--src") + 1]).resolve(), **srcs}
    bunny = str(mesh("stanford-bunny.ply"))
    with tempfile.TemporaryDirectory() as tmp:
        out = f"{tmp}/x.npz"
        for src in srcs.values():  # warm the grid caches and the numba caches
            whole(src, ["builtin:blob", "-n", "2048"], out)
            whole(src, [bunny, "--scale-to", "50", "-n", "2048"], out)
        walls = {k: [] for k in srcs}
        split = {k: [] for k in srcs}
        for _ in range(REPEATS):
            for k, src in srcs.items():
                walls[k].append(whole(src, ["builtin:blob", "-n", "2048"], out)[0])
                split[k].append(parts(src, bunny, "50", 2048, out))
        big = {k: [] for k in srcs}
        big_split = {k: [] for k in srcs}
        first = {k: [] for k in srcs}
        for _ in range(BIG_REPEATS):
            for k, src in srcs.items():
                big[k].append(whole(src, [bunny, "--scale-to", "50", "-n", "1048576"], out))
                big_split[k].append(parts(src, bunny, "50", 1048576, out))
                first[k].append(first_run(src, tmp))
    names = list(srcs)
    rows = [["`fill builtin:blob -n 2048 -o x.npz` (s, whole command)"]
            + [statistics.median(walls[k]) for k in names]]  # fmt: skip
    for part in split[names[0]][0]:
        rows.append([f"bunny 2048: {part} (s)"] + [
            statistics.median(r[part] for r in split[k]) for k in names])  # fmt: skip
    rows.append(["bunny 1M fibers, whole command (s)"]
                + [statistics.median(w for w, _ in big[k]) for k in names])  # fmt: skip
    rows.append(["bunny 1M fibers, peak memory (GB)"]
                + [max(m for _, m in big[k]) / 1024 for k in names])  # fmt: skip
    for part in big_split[names[0]][0]:
        rows.append([f"bunny 1M: {part} (s)"] + [
            statistics.median(r[part] for r in big_split[k]) for k in names])  # fmt: skip
    rows.append(["first run, empty numba and grid caches (s)"]
                + [statistics.median(first[k]) for k in names])  # fmt: skip
    load = os.getloadavg()[0]
    body = table(["", *names], rows) + (
        f"\n\nMedians of {REPEATS} fresh processes each ({BIG_REPEATS} for the 1M-fiber and "
        f"first-run rows), the commits alternating. Load average at the end: {load:.1f} (other "
        "work shared the machine: compare the columns, not the absolute figures). The split "
        "times the CLI's own steps in one fresh process: importing fiberfill and its CLI, "
        "loading the compiled kernels from numba's cache, the shape and its cached grid, "
        "the fill, the measures at the default level, and writing the npz (for 2048 fibers "
        "and for a million)."
    )
    how = "python benchmarks/bench_command.py [--src OLD/src] [--now SNAPSHOT/src]"
    write_section("command", "The whole command: start-up, fill, measures, write", body, how)


if __name__ == "__main__":
    main(sys.argv[1:])
