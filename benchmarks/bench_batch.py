"""Jobs per minute of ``fiberfill batch`` against a serial loop of fills and a plain process
pool, and where a batch job's time goes.

Every runner does the same jobs (default: 40 fills of 2048 fibers on the blob, t2d, length
10, one npz each) in a fresh process of its own, in rounds whose order rotates, with the
grid built once before (every runner reads it from the same cache):

- **serial**: one ``fiberfill fill`` after another in one process (``cli.main``, the code
  path of a batch job), the kernels on every core;
- **pool**: W plain processes (``concurrent.futures``, spawned), one kernel thread each, the
  same ``cli.main`` calls: what W processes get from this machine without Dask;
- **batch**: ``ff.batch`` on the LocalCluster it starts (``batch.LOCAL_DASK_CONFIG``), and
  the same with one worker;
- **dask defaults**: ``ff.batch`` on a LocalCluster of Dask's default settings (only the
  profiler off, as before ``LOCAL_DASK_CONFIG``);
- **old**: with ``--old SRC``, ``ff.batch`` of another checkout's ``src`` (built in place).

Then, each in fresh processes: the serial loop on one kernel thread with and without
``MALLOC_TRIM_THRESHOLD_=65536`` (what Dask's nanny sets), alternating; an idle cluster's
CPU with each setting; a scheduler and workers started by hand (``dask scheduler``, ``dask
worker``): the scheduler's and the client's CPU per job and per no-op task; the resume
check, the job list and the index. Writes ``benchmarks/results/batch.md``.

Usage::

    python benchmarks/bench_batch.py --jobs 40 [--rounds 5] [--old OLD/src --old-label NAME]

An old tree, for ``--old``: ``mkdir -p build/old && git archive COMMIT src | tar -x -C
build/old && cp src/fiberfill/_core.*.so build/old/src/fiberfill/`` (the core's sources
unchanged since COMMIT), then ``--old build/old/src --old-label "commit COMMIT"``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import write_section

PARTS = [
    ("t_grid", "signed distance grid (read from the cache)"),
    ("t_fill", "fill: placement + fit"),
    ("t_measures", "measures"),
    ("t_write", "shape load, npz write, measures read back"),
    ("t_run", "whole fill command"),
]
#: Dask's settings before LOCAL_DASK_CONFIG: its defaults, the profiler off.
DASK_DEFAULTS = {"distributed.worker.profile.enabled": False}


def _jobs_text(n, shape, count, resolution):
    return f"""
[defaults]
shape = "{shape}"
count = {count}
crimp = "t2d"
length = 10.0
resolution = {resolution}
[sweep]
seeds = "0..{n - 1}"
"""


# --- the runners, each in a process of its own ---------------------------------------


def _pool_init():
    os.environ["FIBERFILL_THREADS"] = "1"
    from fiberfill.cli import main  # noqa: F401  (imported before the clock starts)


def _pool_job(argv):
    from fiberfill.cli import main

    assert main(argv) == 0


def _noop(i):
    return i


def _warm():
    """On a worker: import fiberfill and build fill's parser before the clock starts."""
    importlib.import_module("fiberfill.batch")._parser()


def _serial(jobs, folder: Path) -> dict:
    import fiberfill as ff
    from fiberfill.cli import main

    parts = []
    t0 = time.perf_counter()
    for job in jobs:
        t = time.perf_counter()
        assert main(["fill", *job.argv(folder), "-q"]) == 0
        dt = time.perf_counter() - t
        m = ff.read(folder / f"{job.name}.npz").measures  # outside the job's time
        parts.append({"t_grid": m["grid_seconds"], "t_fill": m["fill_seconds"],
                      "t_measures": m["measure_seconds"], "t_write": dt - m["total_seconds"],
                      "t_run": dt})  # fmt: skip
    return {"wall": time.perf_counter() - t0, "parts": parts}


def _pool(jobs, folder: Path, workers: int) -> dict:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    argvs = [["fill", *job.argv(folder), "-q"] for job in jobs]
    t0 = time.perf_counter()
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_pool_init) as ex:
        list(ex.map(_noop, range(4 * workers)))  # every process started and importing
        t1 = time.perf_counter()
        list(ex.map(_pool_job, argvs))
        t2 = time.perf_counter()
    return {"start": t1 - t0, "run": t2 - t1, "close": time.perf_counter() - t2}


def _batch(jobs, folder: Path, workers: int, config: str) -> dict:
    """ff.batch through the cluster code ff.batch uses (``batch._client``), timed apart:
    the cluster's start, the batch on it, its close; the task stream gives each task's
    time in its worker."""
    from distributed import get_task_stream

    import fiberfill as ff

    B = importlib.import_module("fiberfill.batch")
    if config == "defaults":
        B.LOCAL_DASK_CONFIG = DASK_DEFAULTS
    t0 = time.perf_counter()
    with B._client(None, workers, None) as (c, _):
        t_up = time.perf_counter()
        try:  # the index writer's imports (pyarrow imports pandas where it is installed),
            import pyarrow  # once per process: counted in the start, not in the jobs

            pyarrow.array([0])
        except ImportError:
            pass
        t1, cpu1 = time.perf_counter(), time.process_time()
        main1 = time.thread_time()
        with get_task_stream(c) as ts:
            index = ff.batch(jobs, folder, client=c)
        t2, cpu2, main2 = time.perf_counter(), time.process_time(), time.thread_time()
    t3 = time.perf_counter()
    assert not index.failed, index.failed[:1]
    spans = {}
    for task in ts.data:
        for ss in task["startstops"]:
            if ss["action"] == "compute":
                spans.setdefault(task["worker"], []).append((ss["start"], ss["stop"]))
    compute, gaps = [], []
    for s in spans.values():
        s.sort()
        compute += [b - a for a, b in s]
        gaps += [s[i + 1][0] - s[i][1] for i in range(len(s) - 1)]
    first = min(a for s in spans.values() for a, _ in s)
    last = max(b for s in spans.values() for _, b in s)
    return {"start": t1 - t0, "run": t2 - t1, "close": t3 - t2, "index_import": t1 - t_up,
            "compute": compute,
            "gaps": gaps, "busy_span": last - first, "cpu": cpu2 - cpu1, "main_cpu": main2 - main1,
            "workers": len(spans), "rows": [dict(r) for r in index]}  # fmt: skip


def _idle(workers: int, config: str, seconds: float = 3.0) -> dict:
    """CPU seconds per second of an idle cluster: this process (scheduler, nannies, client)
    and the worker processes."""
    import psutil

    B = importlib.import_module("fiberfill.batch")
    if config == "defaults":
        B.LOCAL_DASK_CONFIG = DASK_DEFAULTS
    me = psutil.Process()
    with B._client(None, workers, None) as (c, _):
        time.sleep(1.0)
        kids = me.children(recursive=True)
        k0 = sum(sum(k.cpu_times()[:2]) for k in kids)
        c0 = time.process_time()
        time.sleep(seconds)
        c1 = time.process_time()
        k1 = sum(sum(k.cpu_times()[:2]) for k in kids)
    return {"client": (c1 - c0) / seconds, "workers": (k1 - k0) / seconds}


#: The LocalCluster's settings, for a scheduler and workers started by hand.
REMOTE_ENV = {
    "FIBERFILL_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False",
    "DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL": "1s",
    "DASK_DISTRIBUTED__ADMIN__SYSTEM_MONITOR__INTERVAL": "5s",
    "DASK_DISTRIBUTED__WORKER__MEMORY__MONITOR_INTERVAL": "1s",
    "DASK_DISTRIBUTED__SCHEDULER__WORK_STEALING": "False",
}


def _remote(text: str, folder: Path, workers: int, n_noop: int = 2000) -> dict:
    """A ``dask scheduler`` and ``dask worker --no-nanny`` processes, as on a cluster: the
    scheduler's and this client's CPU for a batch of N jobs and one of 2N after a first
    batch of 4 (the difference is the cost of a job, without the costs of a batch), then
    per no-op task."""
    import psutil
    from distributed import Client

    import fiberfill as ff
    from fiberfill.batch import expand_jobs

    jobs = expand_jobs(text)
    n = len(jobs)
    twice = expand_jobs(text.replace(f'"0..{n - 1}"', f'"{n}..{3 * n - 1}"'))
    first = expand_jobs(text.replace(f'"0..{n - 1}"', f'"{3 * n}..{3 * n + 3}"'))
    dask = Path(sys.executable).with_name("dask")
    sfile = folder / "scheduler.json"
    env = os.environ | REMOTE_ENV
    quiet = {"env": env, "stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", sfile], **quiet)]  # fmt: skip
    try:
        while not sfile.is_file():
            time.sleep(0.05)
        time.sleep(0.2)
        address = json.loads(sfile.read_text())["address"]
        procs += [subprocess.Popen([dask, "worker", address, "--host", "127.0.0.1", "--nthreads",
                                    "1", "--no-nanny", "--no-dashboard"], cwd=folder, **quiet)
                  for _ in range(workers)]  # fmt: skip
        sched = psutil.Process(procs[0].pid)

        def cpu():
            return sum(sched.cpu_times()[:2]), time.process_time(), time.perf_counter()

        with Client(address) as c:
            c.wait_for_workers(workers, timeout=120)
            c.run(_warm)
            import pyarrow

            pyarrow.array([0])
            ff.batch(first, folder / "first", client=c)  # the scheduler's first tasks aside
            idle = cpu()
            time.sleep(2.0)
            marks = [cpu()]
            for i, batch in enumerate((jobs, twice)):
                index = ff.batch(batch, folder / f"out{i}", client=c)
                assert not index.failed, index.failed[:1]
                marks.append(cpu())
            c.gather(c.map(_noop, range(n_noop), pure=False))
            marks.append(cpu())
            t = time.perf_counter()
            for i in range(200):
                c.submit(_noop, i, pure=False).result()
            one = (time.perf_counter() - t) / 200
    finally:  # the workers first: one that loses its scheduler first waits to reconnect
        for group in (procs[1:], procs[:1]):
            for p in group:
                p.terminate()
            for p in group:
                p.wait(60)
    (s0, c0, t0), (s1, c1, t1), (s2, c2, t2), (s3, c3, t3) = marks
    return {
        "sched_idle": (s0 - idle[0]) / (t0 - idle[2]),
        "run": t1 - t0,
        "run2": t2 - t1,
        "sched": ((s2 - s1) - (s1 - s0)) / n,
        "client": ((c2 - c1) - (c1 - c0)) / n,
        "sched_batch": (s1 - s0) / n,
        "client_batch": (c1 - c0) / n,
        "noop": (t3 - t2) / n_noop,
        "noop_sched": (s3 - s2) / n_noop,
        "noop_client": (c3 - c2) / n_noop,
        "one": one,
    }


def _client_costs(jobs, folder: Path, workers: int, text: str) -> dict:
    """The resume check of a second run (every job complete), the job list, the index."""
    import fiberfill as ff
    from fiberfill.batch import _row, expand_jobs, write_index

    index = ff.batch(jobs, folder, workers=workers)
    t = time.perf_counter()
    again = ff.batch(jobs, folder, workers=workers)
    resume = (time.perf_counter() - t) / len(jobs)
    assert all(again.column("reused"))
    rows = list(index) * max(1, 20000 // len(index))
    t = time.perf_counter()
    write_index(rows, folder)
    t_index = (time.perf_counter() - t) / len(rows)
    t = time.perf_counter()
    big = expand_jobs(text.replace(f'"0..{len(jobs) - 1}"', '"0..99999"'))
    t_expand = (time.perf_counter() - t) / len(big)
    t = time.perf_counter()
    for j in big[:20000]:
        _row({"job": j.name, "settings": j.settings}, False)
    t_row = (time.perf_counter() - t) / 20000
    sizes = sorted((folder / j.name / f"{j.name}.npz").stat().st_size for j in jobs)
    return {"resume": resume, "index": t_index, "expand": t_expand, "row": t_row,
            "npz_bytes": sizes[len(sizes) // 2]}  # fmt: skip


def _one(args) -> None:
    """Run one runner in this process and print its result as one JSON line."""
    from fiberfill.batch import expand_jobs

    text = os.environ["BENCH_JOBS_TEXT"]
    jobs = expand_jobs(text)
    folder = Path(tempfile.mkdtemp(prefix=f"bench-batch-{args.one}-", dir=args.tmp))
    kind = args.one
    if kind == "serial":
        out = _serial(jobs, folder)
    elif kind == "pool":
        out = _pool(jobs, folder, args.workers)
    elif kind in ("batch", "defaults"):
        out = _batch(jobs, folder, args.workers, kind)
    elif kind.startswith("idle-"):
        out = _idle(args.workers, kind[5:])
    elif kind == "remote":
        out = _remote(text, folder, args.workers)
    elif kind == "client":
        out = _client_costs(jobs, folder, args.workers, text)
    else:
        raise SystemExit(f"unknown runner {kind}")
    print("RESULT " + json.dumps(out))


# --- the driver ------------------------------------------------------------------------


def _run(kind, args, src=None, workers=None, env=None) -> dict:
    cmd = [sys.executable, __file__, "--one", kind, "--tmp", args.tmp,
           "--workers", str(workers or args.workers)]  # fmt: skip
    e = dict(os.environ)
    e.pop("MALLOC_TRIM_THRESHOLD_", None)
    # The other checkout first; else what this interpreter imports. Absolute: some runners
    # start workers in another folder.
    path = [src] * bool(src) + [p for p in e.get("PYTHONPATH", "").split(os.pathsep) if p]
    e["PYTHONPATH"] = os.pathsep.join(str(Path(p).resolve()) for p in path)
    e.update(env or {})
    busy0, own0, t0 = _busy(), _children_cpu(), time.perf_counter()
    p = subprocess.run(cmd, env=e, capture_output=True, text=True, timeout=900)
    busy1, own1, t1 = _busy(), _children_cpu(), time.perf_counter()
    lines = [x for x in p.stdout.splitlines() if x.startswith("RESULT ")]
    if p.returncode or not lines:
        raise SystemExit(f"runner {kind} failed:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")
    out = json.loads(lines[-1][7:])
    # The CPU that other processes on the machine took meanwhile, in cores.
    out["others"] = max(0.0, (busy1 - busy0) - (own1 - own0)) / (t1 - t0)
    return out


def _busy() -> float:
    """CPU seconds the whole machine has spent busy (``/proc/stat``)."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return float("nan")
    idle = fields[3] + fields[4]  # idle, iowait
    return (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def _children_cpu() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _med(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else float("nan")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=40)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--count", type=int, default=2048)
    parser.add_argument("--shape", default="builtin:blob")
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--workers", type=int, default=None, help="default: one per core")
    parser.add_argument("--old", help="another checkout's src (core built in place)")
    parser.add_argument("--old-label", help="what --old is, for the table (a commit)")
    parser.add_argument("--one", help=argparse.SUPPRESS)
    parser.add_argument("--tmp", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    args.workers = args.workers or len(os.sched_getaffinity(0))
    if args.one:
        _one(args)
        return 0
    with tempfile.TemporaryDirectory(prefix="bench-batch-") as tmp:
        args.tmp = tmp
        return _drive(args, argv)


def _drive(args, argv) -> int:
    n = args.jobs
    os.environ["FIBERFILL_CACHE_DIR"] = str(Path(args.tmp) / "cache")
    os.environ["BENCH_JOBS_TEXT"] = _jobs_text(n, args.shape, args.count, args.resolution)
    t = time.perf_counter()
    _run("serial", args, env={"BENCH_JOBS_TEXT": _jobs_text(1, args.shape, args.count,
                                                               args.resolution)})  # fmt: skip
    t_build = time.perf_counter() - t
    kinds = ["serial", "pool", "batch", "batch1", "defaults"] + (["old"] * bool(args.old))
    res: dict[str, list] = {k: [] for k in kinds}
    loads = [os.getloadavg()]
    for r in range(args.rounds):
        for kind in kinds[r % len(kinds) :] + kinds[: r % len(kinds)]:
            if kind == "batch1":
                out = _run("batch", args, workers=1)
            elif kind == "old":
                out = _run("batch", args, src=args.old)
            else:
                out = _run(kind, args)
            res[kind].append(out)
            print(f"round {r + 1} {kind}: {_rate(kind, out, n):.0f} jobs/min "
                  f"(load {os.getloadavg()[0]:.1f})", flush=True)  # fmt: skip
        loads.append(os.getloadavg())
    malloc = {"unset": [], "65536": []}
    for _ in range(3):
        for key in malloc:
            env = {"FIBERFILL_THREADS": "1", "BENCH_JOBS_TEXT": _jobs_text(20, args.shape,
                   args.count, args.resolution)}  # fmt: skip
            if key != "unset":
                env["MALLOC_TRIM_THRESHOLD_"] = key
            out = _run("serial", args, env=env)
            malloc[key].append(_med(p["t_run"] for p in out["parts"][1:]))
    idle = {c: _run(f"idle-{c}", args) for c in ("batch", "defaults")}
    remote = [_run("remote", args) for _ in range(2)]
    client = _run("client", args)
    loads.append(os.getloadavg())
    text = _report(args, res, malloc, idle, remote, client, loads, t_build)
    command = shlex.join(["python", "benchmarks/bench_batch.py", *(argv or sys.argv[1:])])
    write_section("batch", "Many fills at once: `fiberfill batch` on Dask", text,
                  command.strip())  # fmt: skip
    return 0


def _rate(kind, out, n, with_start=False) -> float:
    if kind == "serial":
        return 60 * n / out["wall"]
    wall = out["run"] + (out["start"] + out["close"] if with_start else 0.0)
    return 60 * n / wall


def _report(args, res, malloc, idle, remote, client, loads, t_build) -> str:
    n, w = args.jobs, args.workers
    serial = _med(_rate("serial", o, n) for o in res["serial"])

    def rates(kind, with_start=False):
        return [_rate(kind, o, n, with_start) for o in res[kind]]

    names = {
        "serial": "serial loop of `fiberfill fill` calls, one process, every core",
        "pool": f"plain process pool, {w} processes x 1 kernel thread",
        "batch": f"`ff.batch`, its LocalCluster, {w} workers",
        "batch1": "`ff.batch`, its LocalCluster, 1 worker",
        "defaults": f"`ff.batch`, LocalCluster of Dask's defaults, {w} workers",
        "old": f"`ff.batch` of {args.old_label or args.old}, {w} workers",
    }
    lines = [
        f"{n} jobs: `{args.shape}`, {args.count} fibers, t2d, length 10, grid resolution "
        f"{args.resolution}, one npz each ({client['npz_bytes'] / 1e6:.1f} MB); the grid built "
        f"once before ({t_build:.1f} s, a process's start included) and read from the cache by "
        f"every job. Each runner in a fresh process, {args.rounds} rounds, the order rotating "
        "each round; medians of the rounds. 1-minute load average (`uptime`, which counts "
        "the runners' own processes too: two busy workers alone hold it near 2) before the "
        f"rounds {loads[0][0]:.1f}, after each round "
        + ", ".join(f"{x[0]:.1f}" for x in loads[1:-1])
        + f", at the end {loads[-1][0]:.1f} (the machine is shared: the runners alternate so "
        "that each meets the same load).",
        "",
        "| run | jobs/min, running | ratio | jobs/min, start and close included | ratio | "
        "other processes' CPU meanwhile (cores) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    base = rates("serial")
    for kind in res:
        others = _med(o["others"] for o in res[kind])
        if kind == "serial":
            lines.append(f"| {names[kind]} | {serial:.0f} | 1 | {serial:.0f} | 1 | {others:.2f} |")
            continue
        run, full = rates(kind), rates(kind, True)
        ratio = _med(a / b for a, b in zip(run, base, strict=True))
        ratio_full = _med(a / b for a, b in zip(full, base, strict=True))
        lines.append(f"| {names[kind]} | {_med(run):.0f} | {ratio:.2f} | {_med(full):.0f} | "
                     f"{ratio_full:.2f} | {others:.2f} |")  # fmt: skip
    starts = {k: _med(o["start"] for o in res[k]) for k in res if k != "serial"}
    closes = {k: _med(o["close"] for o in res[k]) for k in res if k != "serial"}
    imports = _med(o["index_import"] for o in res["batch"])
    lines += [
        "",
        "Start and close (s, medians): "
        + "; ".join(f"{k} {starts[k]:.2f} + {closes[k]:.2f}" for k in starts)
        + ". The ratios are the medians of each round's ratio to that round's serial loop; "
        "each round's figures: "
        + "; ".join(f"{k} " + "/".join(f"{x:.0f}" for x in rates(k)) for k in res)
        + f". A batch's start includes {imports:.2f} s of importing the index writer (pyarrow, "
        "which imports pandas where it is installed), once per process. *Running* is from the "
        "first job's submission to the index written (for the pool, the map of the jobs).",
        "",
    ]
    lines += _summary(res, rates, n)
    lines += _dask_cost(res, n, w)
    lines += _parts(res)
    lines += _settings(malloc, idle, w)
    lines += _scaling(res, remote, client, n, w)
    return "\n".join(lines)


def _summary(res, rates, n) -> list[str]:
    """What the table says, in numbers it holds."""
    serial = rates("serial")

    def ratio(kind, with_start=False):
        return _med(a / b for a, b in zip(rates(kind, with_start), serial, strict=True))

    def cost(kind):
        return 1e3 * _med(o["workers"] * o["run"] / n - statistics.fmean(o["compute"])
                          for o in res[kind])  # fmt: skip

    out = [
        f"**In short.** The batch ran at {ratio('batch'):.2f}x the serial loop's rate once "
        f"started, {ratio('batch', True):.2f}x with its cluster's start and close in a batch "
        f"of {n}; a plain pool of as many processes, without Dask, ran at "
        f"{ratio('pool'):.2f}x, and the batch had "
        f"{_med(rates('batch')) / _med(rates('pool')):.0%} of it. Dask's cost was "
        f"{cost('batch'):.1f} ms a job (below)."
    ]
    if "old" in res:
        out[-1] += (
            f" Before these changes (`--old`): {ratio('old'):.2f}x and "
            f"{ratio('old', True):.2f}x, {cost('old'):.1f} ms a job; on Dask's default settings "
            f"with this tree's code: {ratio('defaults'):.2f}x and {ratio('defaults', True):.2f}x."
        )
    return [*out, ""]


def _dask_cost(res, n, w) -> list[str]:
    out = ["**Dask's cost per job** (medians of the rounds, ms):", "",
           "| run | wall per job per worker | in the task | Dask's cost | gap between a "
           "worker's tasks (median) | client process CPU per job | of it, the main thread |",
           "|---|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for kind in ("batch", "batch1", "defaults", "old"):
        if kind not in res:
            continue
        rows = []
        for o in res[kind]:
            slot = o["workers"] * o["run"] / n
            task = statistics.fmean(o["compute"])
            rows.append((slot, task, slot - task, _med(o["gaps"]) if o["gaps"] else 0.0,
                         o["cpu"] / n, o["main_cpu"] / n))  # fmt: skip
        med = [1e3 * _med(r[i] for r in rows) for i in range(6)]
        out.append(f"| {kind} | " + " | ".join(f"{v:.1f}" for v in med) + " |")
    out += [
        "",
        "*Wall per job per worker*: the batch's running time × workers / jobs. *In the task*: "
        "the mean of Dask's task stream (`compute`, the whole `run_job` in the worker). "
        "*Dask's cost* is their difference: scheduling, transfers, the probe of OUTDIR, the "
        "first job of a group running alone (the others wait for its grid), the last jobs' "
        "tail and the index. *Client process CPU*: this process's CPU (the LocalCluster's "
        "scheduler and nannies live in it) during the batch, per job; it takes cores from the "
        "workers.",
        "",
    ]
    return out


def _parts(res) -> list[str]:
    rows = [r for o in res["batch"] for r in o["rows"]]
    serial = [p for o in res["serial"] for p in o["parts"][1:]]  # each process's first job aside
    out = ["Where a job's time goes (s, medians over the jobs of every round):", "",
           "| part | serial loop | batch worker |", "|---|---:|---:|"]  # fmt: skip
    for key, label in PARTS:
        out.append(f"| {label} | {_med(p[key] for p in serial):.4f} | "
                   f"{_med(r[key] for r in rows):.4f} |")  # fmt: skip
    out += [
        f"| waiting in the submit window (`t_queue`) | - | "
        f"{_med(r['t_queue'] for r in rows):.2f} |",
        "",
        "A worker's kernels run on one thread (`FIBERFILL_THREADS` = cores / workers), the "
        "serial loop's on every core, so each part takes longer in a worker while the workers "
        "run side by side. `t_queue` is the time a job waits in the client's submit window "
        "(four tasks per worker thread, at least 16, ahead of the workers): about window / "
        "workers × the job time, a queue, not a cost.",
        "",
    ]
    return out


def _settings(malloc, idle, w) -> list[str]:
    m0, m1 = _med(malloc["unset"]), _med(malloc["65536"])
    return [
        "**What `LOCAL_DASK_CONFIG` changes.** Dask's nanny starts its workers with "
        "`MALLOC_TRIM_THRESHOLD_=65536`, which turns off glibc's adaptive mmap threshold, so "
        "each array over 128 KiB is mapped afresh and its pages faulted in on first touch. The "
        "serial loop on one kernel thread in a fresh process, 20 jobs, alternating, medians: "
        f"{1e3 * m0:.0f} ms a job without it, {1e3 * m1:.0f} ms with it ({m1 / m0:.2f}x; runs: "
        + ", ".join(
            f"{1e3 * a:.0f}/{1e3 * b:.0f}" for a, b in zip(malloc["unset"], malloc["65536"])
        )  # fmt: skip
        + "). An idle LocalCluster of "
        f"{w} workers, CPU seconds per second: Dask's defaults {idle['defaults']['client']:.3f} "
        f"in the client process and {idle['defaults']['workers']:.3f} in the workers; with "
        f"`LOCAL_DASK_CONFIG` (the event loop's tick each 1 s, not 20 ms; the system and memory "
        f"monitors each 5 s and 1 s; no work stealing) {idle['batch']['client']:.3f} and "
        f"{idle['batch']['workers']:.3f}.",
        "",
    ]


def _scaling(res, remote, client, n, w) -> list[str]:
    def rmed(key):
        return _med(r[key] for r in remote)

    task1 = _med(statistics.fmean(o["compute"]) for o in res["batch1"])
    task = _med(statistics.fmean(o["compute"]) for o in res["batch"])
    gap = _med(_med(o["gaps"]) for o in res["batch"])
    r1 = _med(_rate("batch", o, n) for o in res["batch1"])
    r2 = _med(_rate("batch", o, n) for o in res["batch"])
    local = _med(o["cpu"] / n for o in res["batch"])
    t_job = task1 + gap
    sched, cl = rmed("sched"), rmed("client")
    nbytes = client["npz_bytes"]
    total = client["resume"] + client["expand"] + client["row"] + client["index"]
    limits = [
        (t_job / (sched + cl), f"a LocalCluster, whose client process also runs the scheduler "
         f"(one core, one GIL): {1e3 * (sched + cl):.2f} ms a job, the two below together"),
        (t_job / sched, f"a scheduler of its own: {1e3 * sched:.2f} ms of CPU a job"),
        (t_job / cl, f"the client of a remote cluster: {1e3 * cl:.2f} ms of CPU a job "
         "(submitting, gathering each record, the index row)"),
        (5e8 / nbytes * t_job, f"a shared file system of 500 MB/s (an assumed figure, not "
         f"measured here) against {nbytes / 1e6:.1f} MB a job"),
    ]  # fmt: skip
    return [
        f"**Scaling.** Measured here: 1 worker {r1:.0f} jobs/min, {w} workers {r2:.0f} "
        f"({r2 / r1:.2f}x); a task took {1e3 * task1:.0f} ms with one worker and "
        f"{1e3 * task:.0f} ms with {w} side by side. A scheduler and {w} workers started by "
        "hand (`dask scheduler`, `dask worker --no-nanny`, the LocalCluster's settings) ran "
        f"{n} jobs at {_med(60 * n / r['run'] for r in remote):.0f} jobs/min and "
        f"{2 * n} at {_med(120 * n / r['run2'] for r in remote):.0f}. The CPU they cost, "
        f"per job: the scheduler {1e3 * rmed('sched_batch'):.2f} ms and this client "
        f"{1e3 * rmed('client_batch'):.2f} ms in the batch of {n}, of which a job's own (the "
        f"{2 * n} less the {n}, over {n}) {1e3 * sched:.2f} ms and {1e3 * cl:.2f} ms, the rest "
        "the batch's (connecting, the probe of OUTDIR, the index); idle, the scheduler spent "
        f"{1e3 * rmed('sched_idle'):.1f} ms of CPU a second (heartbeats, its periodic "
        "callbacks); a no-op task "
        f"{1e3 * rmed('noop_sched'):.2f} ms of the scheduler's and {1e3 * rmed('noop_client'):.2f}"
        f" ms of the client's ({1e3 * rmed('noop'):.2f} ms each with many in flight, "
        f"{1e3 * rmed('one'):.2f} ms round trip for one at a time). A LocalCluster's client "
        f"process (scheduler, nannies, client) spent {1e3 * local:.1f} ms a job in the "
        f"batches of {n} above.",
        "",
        "A model for W workers, each with a core of its own: rate = W / (t_task + gap) jobs/s "
        f"until something else saturates, with t_task = {1e3 * task1:.0f} ms (one worker "
        f"alone) and gap = {1e3 * gap:.1f} ms (between a worker's tasks, {w} workers). What "
        "saturates, in the order W reaches it for these jobs (W = (t_task + gap) / the CPU a "
        "job costs there):",
        "",
        *(f"- W = {lim:.0f}: {text};" for lim, text in sorted(limits)),
        "",
        f"Fixed costs beside these: the first job of a group (the leader) runs alone while the "
        f"others wait for its grid, (W - 1) × its time once per group ({1e3 * task1:.0f} ms "
        "here with the grid cached; a grid built from scratch takes seconds); the resume "
        f"check {1e3 * client['resume']:.2f} ms a job before anything runs (local disk); the "
        f"job list {1e6 * client['expand']:.0f} µs, an index row {1e6 * client['row']:.1f} µs "
        f"and the index {1e6 * client['index']:.1f} µs a job ({1e6 * total / 60:.0f} min on "
        "the client for 1M jobs). Only 1 and 2 workers were measured (this machine has 2 "
        "cores); the rest is the model's arithmetic on the figures above, and a longer job "
        "(more fibers, finer grids) moves every limit out in proportion.",
        "",
    ]


if __name__ == "__main__":
    sys.exit(main())
