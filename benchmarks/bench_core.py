"""numba before, the compiled core after (issue 26), in one run: the fill, the whole command,
the first run after install, a million fibers, and the GIL.

``--old DIR`` is the ``src`` folder of the last numba commit (default: a worktree of
``NUMBA_COMMIT`` made in ``build/numba-tree``; numba must be installed: ``pip install
'fiberfill[bench]'``, which ``make`` does); the new is this
checkout's installed package (or ``--new DIR``, a ``src`` with the core built in place by
``make inplace``). Every figure is measured in fresh processes, old and new alternating.

- **fill**: ``ff.fill`` of 2048 fibers on the holed bunny (t2d, length 10, grid 128 built
  before), the default schedule and the paper's single-step search; medians of 21 fills
  (``fill_seconds``: placement + adjustment + re-placement), on 1 and 2 threads.
- **warm command**: the whole ``fiberfill fill`` (2048 fibers on the bunny and on the blob,
  grids cached), medians of 5 processes.
- **first run after install** against the warm run of the same command, both with
  ``--no-cache`` (the grid built both times: building it is work, not waiting), the old with
  an empty numba cache the first time: ``fill builtin:spot`` (a mesh), ``fill
  builtin:sphere`` (analytic), ``fill --no-overlap``, ``stats``, ``render --preview``, a
  batch worker's first job against its next, and the studio's start-up to its first frame
  (the server in a fresh process, one fill message over its websocket) against the same
  on a second start.
- **a million fibers**: the whole command on the bunny, wall seconds and peak RSS.
- **the GIL**: two fills (and two ``--no-overlap`` fills, and two grid builds) on two
  Python threads, each with one kernel thread, against the same two in a row.

    python benchmarks/bench_core.py --old OLD/src [--new NEW/src] [--quick]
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

from _common import ROOT, load_average, mesh, table, write_section

#: The last commit whose kernels were numba's.
NUMBA_COMMIT = "b9e4df9"


def numba_tree() -> Path:
    """``src`` of a worktree of ``NUMBA_COMMIT`` in build/numba-tree (made if absent)."""
    tree = ROOT / "build" / "numba-tree"
    if not (tree / "src").is_dir():
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree),
                        NUMBA_COMMIT], check=True)  # fmt: skip
    return tree / "src"


#: Run in a fresh process: ff.fill medians. argv: mesh, threads, schedule ("paper"/"default").
FILL = r"""
import json, sys, statistics
import fiberfill as ff
try:
    from fiberfill import _threads
    def threads(n): _threads.set_threads(n)
except ImportError:
    import numba
    def threads(n): numba.set_num_threads(n)
threads(int(sys.argv[2]))
shape = ff.load_mesh(sys.argv[1], scale_to=50)
grid = ff.sdf_grid(shape, resolution=128, max_fiber_length=10.0, cache=False)
params = ff.FitParams(schedule=(1.0,)) if sys.argv[3] == "paper" else ff.FitParams()
ff.fill(shape, 256, grid=grid, rng=0, fit_params=params, measures="none")
out = [ff.fill(shape, 2048, crimp="t2d", length=10.0, grid=grid, rng=s, fit_params=params,
               measures="none").measures["fill_seconds"] for s in range(21)]
print(json.dumps(statistics.median(out)))
"""

#: Two jobs on two Python threads against the same two in a row. argv: kind, mesh.
GIL = r"""
import json, sys, threading, time
import fiberfill as ff
try:
    from fiberfill._threads import using_threads
except ImportError:
    import contextlib, numba
    numba.set_num_threads(1)
    using_threads = lambda n: contextlib.nullcontext()
kind = sys.argv[1]
shape = ff.load_mesh(sys.argv[2], scale_to=50)
grid = ff.sdf_grid(shape, resolution=128, max_fiber_length=10.0, cache=False)
def job(seed):
    with using_threads(1):
        if kind == "fill":
            ff.fill(shape, 20000, grid=grid, rng=seed, measures="none")
        elif kind == "no-overlap":
            ff.fill(ff.Box(half=(10.0, 10.0, 10.0)), None, radius=0.2, fill_fraction=0.02,
                    no_overlap=True, rng=seed, measures="none")
        else:
            ff.sdf_grid(shape, resolution=160 + seed, max_fiber_length=10.0, cache=False)
job(0)  # warm: numba loads (or compiles) its kernels here
t = time.perf_counter(); job(1); job(2); serial = time.perf_counter() - t
ts = [threading.Thread(target=job, args=(s,)) for s in (1, 2)]
t = time.perf_counter()
for x in ts: x.start()
for x in ts: x.join()
print(json.dumps((time.perf_counter() - t) / serial))
"""

#: The studio in a fresh process: seconds to its first frame and to its second.
STUDIO = r"""
import json, sys, time
t0 = time.perf_counter()
from starlette.testclient import TestClient
from fiberfill.studio.server import Studio
s = Studio("builtin:sphere", hosts={"testserver"})
def frame(ws, i):
    ws.send_text(json.dumps({"type": "fill", "id": i, "settings": {"shape": "start",
                 "args": {"seed": i, "count": 2048}, "mixture": None}}))
    while True:
        msg = ws.receive()
        if msg.get("bytes"):
            return
origin = {"origin": "http://testserver"}
with TestClient(s.app) as c, c.websocket_connect("/ws", headers=origin) as ws:
    frame(ws, 1); t1 = time.perf_counter()
    frame(ws, 2); t2 = time.perf_counter()
s.close()
print(json.dumps([t1 - t0, t2 - t1]))
"""

BATCH = """
[defaults]
shape = "builtin:sphere"
count = 2048
[sweep]
seeds = "0..4"
"""


def _env(src, extra=None):
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # bytecode cached, as after pip install
    if src is not None:
        env["PYTHONPATH"] = str(src)
    else:
        env.pop("PYTHONPATH", None)
    return env | (extra or {})


def _py(src, code, *argv, env=None):
    run = subprocess.run([sys.executable, "-c", code, *map(str, argv)], env=_env(src, env),
                         capture_output=True, text=True)  # fmt: skip
    if run.returncode:
        raise RuntimeError(run.stderr[-2000:])
    return json.loads(run.stdout.strip().splitlines()[-1])


def _cli(src, argv, env=None, cwd=None):
    """Wall seconds and peak RSS (MiB) of one ``fiberfill`` command."""
    cmd = [sys.executable, "-c", "import sys; from fiberfill.cli import main; sys.exit(main())"]
    t = time.perf_counter()
    run = subprocess.run(["/usr/bin/time", "-f", "%M", *cmd, *argv], env=_env(src, env),
                         capture_output=True, text=True, cwd=cwd)  # fmt: skip
    wall = time.perf_counter() - t
    if run.returncode:
        raise RuntimeError(f"{argv}: {run.stderr[-2000:]}")
    return wall, int(run.stderr.strip().splitlines()[-1]) / 1024


def _batch_first(src, tmp, env):
    """A batch worker's first job and the median of its next ones (t_run, s)."""
    import pyarrow.parquet as pq

    folder = Path(tempfile.mkdtemp(dir=tmp))
    (folder / "jobs.toml").write_text(BATCH)
    _cli(src, ["batch", "jobs.toml", "-o", "out", "--workers", "1", "-q"],
         env=env, cwd=folder)  # fmt: skip
    rows = pq.read_table(folder / "out" / "index.parquet").to_pylist()
    rows.sort(key=lambda r: r["started"])
    return rows[0]["t_run"], statistics.median(r["t_run"] for r in rows[1:])


def first_runs(src, tmp, bunny):
    """(first, warm) seconds for each command of the first-run table."""
    fresh = {"NUMBA_CACHE_DIR": tempfile.mkdtemp(dir=tmp)}
    a = f"{tmp}/a.npz"
    cmds = {
        "fill builtin:spot -n 2048": ["fill", "builtin:spot", "-n", "2048", "-o", a],
        "fill builtin:sphere -n 2048": ["fill", "builtin:sphere", "-n", "2048", "-o", a],
        "fill --no-overlap --radius 0.1 --fill 0.02": [
            "fill",
            "builtin:sphere",
            "--no-overlap",
            "--radius",
            "0.1",
            "--fill",
            "0.02",
            "-o",
            f"{tmp}/c.npz",
        ],  # fmt: skip
        "stats": ["stats", a],
        "render --preview": [
            "render",
            a,
            "-o",
            f"{tmp}/r.png",
            "--preview",
            f"{tmp}/p.png",
            "--width",
            "64",
            "--height",
            "48",
            "--samples",
            "1",
        ],  # fmt: skip
    }
    out = {}
    for name, argv in cmds.items():
        argv = [*argv, "-q", "--no-cache"] if argv[0] == "fill" else argv
        first = _cli(src, argv, env=fresh)[0]  # numba compiles what this command needs
        out[name] = (first, _cli(src, argv, env=fresh)[0])
    out["batch: a worker's first job, its next"] = _batch_first(
        src, tmp, {"NUMBA_CACHE_DIR": tempfile.mkdtemp(dir=tmp)}
    )
    cache = {"NUMBA_CACHE_DIR": tempfile.mkdtemp(dir=tmp)}
    first = _py(src, STUDIO, env=cache)[0]  # a fresh process: start-up to its first frame
    out["studio: start-up to the first frame"] = (first, _py(src, STUDIO, env=cache)[0])
    return out


def main(argv):
    old = Path(argv[argv.index("--old") + 1]).resolve() if "--old" in argv else numba_tree()
    new = Path(argv[argv.index("--new") + 1]).resolve() if "--new" in argv else None
    quick = "--quick" in argv
    srcs = {"numba": old, "core": new}
    bunny = str(mesh("stanford-bunny.ply"))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        # The fill itself.
        for sched in ("default", "paper"):
            for threads in (1, 2):
                got = {k: [] for k in srcs}
                for _ in range(1 if quick else 3):
                    for k, src in srcs.items():
                        got[k].append(_py(src, FILL, bunny, threads, sched))
                rows.append([f"fill, bunny 2048, {sched} schedule, {threads} thread(s) (ms)"]
                            + [1000 * statistics.median(got[k]) for k in srcs])  # fmt: skip
        # The warm command.
        out = f"{tmp}/x.npz"
        for src in srcs.values():  # grids cached, numba's kernels compiled
            _cli(src, ["fill", bunny, "--scale-to", "50", "-n", "2048", "-o", out, "-q"])
            _cli(src, ["fill", "builtin:blob", "-n", "2048", "-o", out, "-q"])
        for label, args in (("bunny", [bunny, "--scale-to", "50"]), ("blob", ["builtin:blob"])):
            walls = {k: [] for k in srcs}
            for _ in range(2 if quick else 5):
                for k, src in srcs.items():
                    argv = ["fill", *args, "-n", "2048", "-o", out, "-q"]
                    walls[k].append(_cli(src, argv)[0])
            rows.append([f"whole command, {label} 2048, warm (s)"]
                        + [statistics.median(walls[k]) for k in srcs])  # fmt: skip
        # The first run after install.
        firsts = {k: first_runs(src, tmp, bunny) for k, src in srcs.items()}
        for name in firsts["core"]:
            cells = []
            for k in srcs:
                f, w = firsts[k][name]
                cells.append(f"{f:.2f} / {w:.2f} = {f / w:.2f}×")
            rows.append([f"first run / warm: {name} (s)", *cells])
        # A million fibers.
        if not quick:
            big = {k: [] for k in srcs}
            for _ in range(2):
                for k, src in srcs.items():
                    argv = ["fill", bunny, "--scale-to", "50", "-n", "1048576", "-o", out, "-q"]
                    big[k].append(_cli(src, argv))
            rows.append(["bunny 1M fibers, whole command (s)"]
                        + [statistics.median(w for w, _ in big[k]) for k in srcs])  # fmt: skip
            rows.append(["bunny 1M fibers, peak memory (GB)"]
                        + [max(m for _, m in big[k]) / 1024 for k in srcs])  # fmt: skip
        # The GIL.
        for kind in ("fill", "no-overlap", "grid"):
            got = {k: _py(src, GIL, kind, bunny) for k, src in srcs.items()}
            rows.append([f"two {kind} jobs on two Python threads ÷ in a row"]
                        + [got[k] for k in srcs])  # fmt: skip
    body = table(["", "numba (before)", "compiled core (after)"], rows) + (
        f"\n\nOld: `{old}`; new: `{new or 'the installed package'}`. Load average at the end: "
        f"{load_average()}. Fills: medians of 21 fills in one "
        "process, the median of 3 processes; commands: medians of 5 processes; the first-run "
        "rows: one first run (numba's cache empty) and one warm run, both with --no-cache."
    )
    how = "python benchmarks/bench_core.py --old OLD/src [--new NEW/src]"
    write_section("core", "numba before, the compiled core after", body, how)


if __name__ == "__main__":
    main(sys.argv[1:])
