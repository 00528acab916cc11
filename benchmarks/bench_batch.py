"""Jobs per minute of ``fiberfill batch`` on a LocalCluster against a serial loop of fills.

Both run the same jobs (default: 200 fills of 2048 fibers, t2d, length 10, seeds 0..199,
each written to an npz) on the same machine in the same run: first the serial loop, one
``fiberfill fill`` call after another in this process (``cli.main``, the code path a batch
job takes), then ``ff.batch`` on a LocalCluster of single-threaded worker processes. Then
the pieces a big cluster would meet: Dask's cost per task (no-op tasks), the resume check
of a second run, building the job list and writing the index. Writes
``benchmarks/results/batch.md``.

Usage::

    python benchmarks/bench_batch.py                      # 200 jobs on builtin:blob
    python benchmarks/bench_batch.py --jobs 40 --shape ../shared/meshes/spot.obj
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from _common import write_section

import fiberfill as ff
from fiberfill.batch import _row, expand_jobs, write_index
from fiberfill.cli import main as cli_main

PARTS = [
    ("t_queue", "waiting for a worker (from submit to start)"),
    ("t_grid", "signed distance grid (build, or read from the cache)"),
    ("t_fill", "fill: placement + fit"),
    ("t_measures", "measures"),
    ("t_write", "shape load, npz write, read back for the index, rename"),
]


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


def _serial(jobs, folder: Path) -> tuple[float, list[dict]]:
    """One fill after another in this process; returns (seconds, per-job parts)."""
    parts = []
    t0 = time.perf_counter()
    for job in jobs:
        t = time.perf_counter()
        assert cli_main(["fill", *job.argv(folder), "-q"]) == 0
        dt = time.perf_counter() - t
        m = ff.read(folder / f"{job.name}.npz").measures
        parts.append(
            {
                "t_grid": m["grid_seconds"],
                "t_fill": m["fill_seconds"],
                "t_measures": m["measure_seconds"],
                "t_write": dt - m["total_seconds"],
                "t_run": dt,
            }
        )
    return time.perf_counter() - t0, parts


def _autogroup() -> str:
    try:
        return Path("/proc/sys/kernel/sched_autogroup_enabled").read_text().strip()
    except OSError:
        return "unknown"


def _noop(i):
    return i


def _dask_overhead(workers: int, n: int) -> tuple[float, float]:
    """Seconds per no-op task through one client, with many in flight and one at a time."""
    from distributed import Client, LocalCluster

    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
        silence_logs=50,
    )
    with cluster, Client(cluster) as c:
        c.gather(c.map(_noop, range(100), pure=False))
        t = time.perf_counter()
        c.gather(c.map(_noop, range(n), pure=False))
        bulk = (time.perf_counter() - t) / n
        t = time.perf_counter()
        for i in range(200):
            c.submit(_noop, i, pure=False).result()
        one = (time.perf_counter() - t) / 200
    return bulk, one


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=200)
    parser.add_argument("--count", type=int, default=2048)
    parser.add_argument("--shape", default="builtin:blob")
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--workers", type=int, default=None, help="default: one per core")
    args = parser.parse_args(argv)
    workers = args.workers or len(os.sched_getaffinity(0))
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench-batch-") as tmp:
        tmp = Path(tmp)
        os.environ["FIBERFILL_CACHE_DIR"] = str(tmp / "cache")
        jobs = expand_jobs(_jobs_text(args.jobs, args.shape, args.count, args.resolution))
        (tmp / "serial").mkdir()
        t_serial, serial_parts = _serial(jobs, tmp / "serial")
        print(f"serial: {args.jobs} jobs in {t_serial:.1f} s", flush=True)

        started = {}
        t = time.perf_counter()
        index = ff.batch(
            jobs,
            tmp / "out",
            workers=workers,
            on_start=lambda c: started.setdefault("t", time.perf_counter()),
        )
        t_batch = time.perf_counter() - t
        t_batch_run = time.perf_counter() - started["t"]
        assert not index.failed, index.failed[:1]
        print(f"batch: {args.jobs} jobs in {t_batch:.1f} s ({t_batch_run:.1f} s after start)")

        t = time.perf_counter()
        again = ff.batch(jobs, tmp / "out", workers=workers)
        t_resume = (time.perf_counter() - t) / len(jobs)
        assert all(again.column("reused"))

        bulk, one = _dask_overhead(workers, 2000)

        rows = list(index) * max(1, 20000 // len(index))
        t = time.perf_counter()
        write_index(rows, tmp)
        t_index = (time.perf_counter() - t) / len(rows)
        t = time.perf_counter()
        big = expand_jobs(_jobs_text(100_000, args.shape, args.count, args.resolution))
        t_expand = (time.perf_counter() - t) / len(big)
        t = time.perf_counter()
        records = [_row({"job": j.name, "settings": j.settings}, False) for j in big[:20000]]
        t_row = (time.perf_counter() - t) / len(records)
        npz_bytes = statistics.median(
            (tmp / "out" / j.name / f"{j.name}.npz").stat().st_size for j in jobs
        )
    load1 = os.getloadavg()[0]

    def med(rows, key):
        vals = [r[key] for r in rows if r.get(key) is not None]
        return statistics.median(vals) if vals else float("nan")

    def mean(rows, key):
        vals = [r[key] for r in rows if r.get(key) is not None]
        return statistics.fmean(vals) if vals else float("nan")

    n = args.jobs
    per_min_serial = 60 * n / t_serial
    per_min_batch = 60 * n / t_batch
    per_min_run = 60 * n / t_batch_run
    busy = sum(r["t_run"] for r in index)
    idle = (t_batch_run * workers - busy) / n
    t_job = mean(serial_parts, "t_run")  # a job on a core of its own (see the text)
    lines = [
        f"{n} jobs: `{args.shape}`, {args.count} fibers, t2d, length 10, grid resolution "
        f"{args.resolution}, seeds 0..{n - 1}, one npz each ({npz_bytes / 1e6:.1f} MB). "
        f"LocalCluster: {workers} worker processes x 1 thread, one kernel thread each; the "
        f"serial loop runs in one process with {workers} kernel threads. 1-minute load "
        f"average {load0:.1f} at the start, {load1:.1f} at the end (the machine is shared "
        "with other agents' work: read the figures as orders of magnitude).",
        "",
        "| run | wall (s) | jobs per minute | ratio |",
        "|---|---:|---:|---:|",
        f"| serial loop of `fiberfill fill` calls, one process | {t_serial:.1f} | "
        f"{per_min_serial:.1f} | 1 |",
        f"| `ff.batch`, LocalCluster, start-up included | {t_batch:.1f} | {per_min_batch:.1f} "
        f"| {per_min_batch / per_min_serial:.2f} |",
        f"| `ff.batch`, from the cluster's start | {t_batch_run:.1f} | {per_min_run:.1f} | "
        f"{per_min_run / per_min_serial:.2f} |",
        "",
        f"Why the batch is the slower one here: this machine's 2 cores are shared by about "
        "seven sessions, and Linux's autogroup scheduler (`sched_autogroup_enabled` = "
        f"{_autogroup()}) gives a session one share of the CPU however many processes it "
        "runs. The batch's workers split the CPU time the serial loop had to itself, and "
        "Dask's scheduler, nannies and client take their part of it too: a job's parts take "
        f"{mean(index, 't_run') / mean(serial_parts, 't_run'):.1f} times as long in a "
        "worker as in the loop (below). The batch gains where each worker has a core of "
        "its own: a machine of its own, or a cluster.",
        "",
        "Where a job's time goes (seconds; median and mean over the jobs; the serial loop's "
        "columns for comparison):",
        "",
        "| part | batch median | batch mean | serial median | serial mean |",
        "|---|---:|---:|---:|---:|",
    ]
    for key, label in PARTS:
        s_med = med(serial_parts, key) if key != "t_queue" else float("nan")
        s_mean = mean(serial_parts, key) if key != "t_queue" else float("nan")
        lines.append(
            f"| {label} | {med(index, key):.4f} | {mean(index, key):.4f} | "
            + ("- | - |" if key == "t_queue" else f"{s_med:.4f} | {s_mean:.4f} |")
        )
    lines += [
        f"| whole job on the worker | {med(index, 't_run'):.4f} | {mean(index, 't_run'):.4f} | "
        f"{med(serial_parts, 't_run'):.4f} | {mean(serial_parts, 't_run'):.4f} |",
        f"| worker time not in a job (scheduling, result transfer), per job | {idle:.4f} | | | |",
        "",
        "Costs beyond the jobs, measured here:",
        "",
        f"- Dask per task (no-op tasks on this LocalCluster): {1e3 * bulk:.2f} ms with "
        f"many in flight, {1e3 * one:.2f} ms round trip for one at a time.",
        f"- Resume check of a second run (all {n} jobs complete): {1e3 * t_resume:.2f} ms "
        "per job (reads its job.json and checks its outputs exist).",
        f"- Building the job list: {1e6 * t_expand:.1f} µs per job (100,000 seeds); "
        f"an index row from a record: {1e6 * t_row:.1f} µs.",
        f"- Writing the index (parquet, {len(rows):,} rows): {1e6 * t_index:.1f} µs per row.",
        "",
    ]
    # The extrapolation to 1M jobs on 100 workers, from the measured per-job costs.
    jobs_1m, w = 1_000_000, 100
    compute = jobs_1m * t_job / w
    sched_rate = 1 / bulk
    demand = w / t_job
    client = jobs_1m * (t_row + t_expand + t_index)
    fs_workers = 5e8 / npz_bytes * t_job  # workers a 500 MB/s file system keeps up with
    fs = (
        fs_workers,
        f"- the shared file system: each job writes {npz_bytes / 1e6:.1f} MB, so 100 workers "
        f"write {demand * npz_bytes / 1e6:.0f} MB/s ({jobs_1m * npz_bytes / 1e12:.2f} TB in "
        f"all); a 500 MB/s NFS server is saturated at about {fs_workers:.0f} workers;",
    )
    sched = (
        1000 * t_job,
        f"- the scheduler: it does the same work per task whatever the task; Dask's "
        "documentation puts it near 1 ms a task (1000 tasks/s) on a core of its own, so it "
        f"keeps up until about {1000 * t_job:.0f} busy workers (at the {sched_rate:.0f} "
        f"no-op tasks/s measured here, starved like the workers: {sched_rate * t_job:.0f}); "
        "beyond that, jobs wait on the scheduler, not on the workers;",
    )
    limit = min(fs_workers, 1000 * t_job)
    lines += [
        f"**What 100 workers would do with 1M such jobs** (from the per-job costs above). "
        f"A job costs {t_job:.2f} s where it has the CPU to itself (the serial loop's mean; "
        "the workers' here are slowed by sharing), so 100 single-threaded workers need "
        f"{compute / 3600:.1f} h and finish {demand:.0f} jobs/s. The limits, in the order "
        "they are reached as workers are added:",
        "",
        *(text for _, text in sorted([fs, sched])),
        f"- the client: building 1M jobs, one index row per result and the index itself take "
        f"{client / 60:.1f} min in all, spread over the run, far below either;",
        f"- a resume check reads 1M job.json files before anything is submitted: "
        f"{jobs_1m * t_resume / 60:.1f} min at the rate measured here on a local disk, more "
        "on a network file system.",
        "",
        ("So 100 workers are within every limit for these jobs; the" if limit > 100 else "The")
        + f" cluster stops scaling near {limit:.0f} workers. Larger jobs (more fibers, finer "
        "grids) move both limits out in proportion to the job time; smaller ones bring them "
        "in, and so does writing more formats per job.",
        "",
    ]
    command = "python benchmarks/bench_batch.py " + " ".join(argv or sys.argv[1:])
    write_section("batch", "Many fills at once: `fiberfill batch` on Dask", "\n".join(lines),
                  command.strip())  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
