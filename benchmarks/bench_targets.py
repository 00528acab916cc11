"""Issue 26's targets on the compiled core alone, in one run: the whole warm command, a
million fibers, and two jobs on two Python threads against the same two as two processes.

``bench_core.py`` compares numba before with the core after; this one measures only the
installed core (or ``--new DIR``, a ``src`` with the core built in place), for a machine
quiet enough that the two-thread rows can show a second core:

- **warm command**: the whole ``fiberfill fill`` of 2048 fibers on the bunny (scaled to 50)
  and on the blob, grids and the mesh cached; medians of 7 processes.
- **a million fibers**: the whole command on the bunny, wall seconds and peak RSS; the
  median of 2.
- **the GIL**: two fills of 20 000 fibers (and two ``--no-overlap`` fills, and two grid
  builds) on two Python threads, each with one kernel thread, against the same two in a
  row (``bench_core.GIL``); beside it the same two as two processes started together,
  against the same two in a row in one process: what the machine itself allows two jobs,
  with no GIL at all. Medians of 3.

    python benchmarks/bench_targets.py [--new DIR] [--quick]
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import load_average, mesh, table, write_section
from bench_core import GIL, _cli, _env, _py

#: Two jobs in one process in a row, or one job in each of two processes started together:
#: argv kind, mesh, "serial" or "one"; prints the seconds of its jobs (after a warm-up and
#: a wait for a start signal on stdin, so that both processes start their jobs together).
PAIR = (
    GIL.split("job(0)")[0]
    + r"""
job(0)
mode = sys.argv[3]
print("ready", flush=True)
sys.stdin.readline()
t = time.perf_counter()
for s in ((1, 2) if mode == "serial" else (1,)):
    job(s)
print(json.dumps(time.perf_counter() - t))
"""
)


def _pair(src, kind, bunny) -> float:
    """Two processes' jobs together ÷ the same two jobs in a row in one process."""

    def start(mode):
        return subprocess.Popen([sys.executable, "-c", PAIR, kind, bunny, mode],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                env=_env(src))  # fmt: skip

    def run(procs):
        for p in procs:
            assert p.stdout.readline().strip() == "ready"
        t = time.perf_counter()
        for p in procs:
            p.stdin.write("go\n")
            p.stdin.flush()
        for p in procs:
            p.communicate()
        return time.perf_counter() - t

    serial = run([start("serial")])
    together = run([start("one"), start("one")])
    return together / serial


def main(argv):
    new = Path(argv[argv.index("--new") + 1]).resolve() if "--new" in argv else None
    quick = "--quick" in argv
    bunny = str(mesh("stanford-bunny.ply"))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        out = f"{tmp}/x.npz"
        shapes = (("bunny", [bunny, "--scale-to", "50"]), ("blob", ["builtin:blob"]))
        for _, args in shapes:  # grids and the mesh cached
            _cli(new, ["fill", *args, "-n", "2048", "-o", out, "-q"])
        for label, args in shapes:
            walls = [_cli(new, ["fill", *args, "-n", "2048", "-o", out, "-q"])[0]
                     for _ in range(3 if quick else 7)]  # fmt: skip
            rows.append([f"whole command, {label} 2048, warm (s)", statistics.median(walls),
                         "0.5"])  # fmt: skip
        big = [_cli(new, ["fill", bunny, "--scale-to", "50", "-n", "1048576", "-o", out, "-q"])
               for _ in range(1 if quick else 2)]  # fmt: skip
        rows.append(["bunny 1M fibers, whole command (s)", statistics.median(w for w, _ in big),
                     "10"])  # fmt: skip
        rows.append(["bunny 1M fibers, peak memory (GB)", max(m for _, m in big) / 1024, "1.5"])
        for kind in ("fill", "no-overlap", "grid"):
            reps = 1 if quick else 3
            threads = statistics.median(_py(new, GIL, kind, bunny) for _ in range(reps))
            procs = statistics.median(_pair(new, kind, bunny) for _ in range(reps))
            rows.append([f"two {kind} jobs on two Python threads ÷ in a row", threads, "0.6"])
            rows.append([f"two {kind} jobs as two processes ÷ in a row (no GIL)", procs, "-"])
    body = table(["", "compiled core", "target"], rows) + (
        f"\n\nCore: `{new or 'the installed package'}`. Load average at the end: "
        f"{load_average()}. The process rows are what two jobs get "
        "from the machine with no interpreter shared: where a thread row is near its "
        "process row, the GIL is not what holds the two jobs back."
    )
    how = "python benchmarks/bench_targets.py [--new DIR]"
    write_section("core_targets", "The compiled core against issue 26's targets", body, how)
    print(json.dumps(rows))


if __name__ == "__main__":
    main(sys.argv[1:])
