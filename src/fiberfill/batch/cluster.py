"""The batch on Dask (``batch``): a LocalCluster or a scheduler's address, the resume
check, a window of tasks ahead of the workers, the probe that the workers see OUTDIR,
Ctrl-C, and the index at the end."""

from __future__ import annotations

import collections
import contextlib
import json
import logging
import os
import shutil
import signal
import time
import uuid
from collections.abc import Callable, Mapping
from pathlib import Path

from .. import _threads, settings
from .._util import FiberfillError
from ..io._atomic import Terminated
from .jobs import TMP, Job, _absolute, expand_jobs, load_jobs
from .runner import BatchIndex, _one_line, _reusable, _row, run_job, write_index

log = logging.getLogger(__name__)

#: The most LocalCluster threads (workers x threads per worker) per core.
MAX_THREADS_PER_CORE = 4


def check_local_cluster(workers: int | None, threads_per_worker: int | None) -> None:
    """Refuse a LocalCluster of more than ``MAX_THREADS_PER_CORE`` threads per core in all
    (``workers x threads_per_worker``): each is a process or thread of its own."""
    cores = _threads.available_cores()
    limit = MAX_THREADS_PER_CORE * cores
    n = (workers or 1) * (threads_per_worker or 1)
    if n > limit:
        raise FiberfillError(
            f"--workers {workers or 1} x --threads-per-worker {threads_per_worker or 1} is "
            f"{n} threads; a LocalCluster on this machine's {cores} cores takes at most {limit}"
        )


@contextlib.contextmanager
def _client(client, workers, threads_per_worker):
    """A distributed Client: the one given, one to a scheduler address, or a LocalCluster."""
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        raise FiberfillError(
            "fiberfill batch runs on Dask: pip install 'fiberfill[batch]' (dask, distributed)"
        ) from None
    if client is not None and not isinstance(client, str):
        yield client, None
        return
    if isinstance(client, str):
        try:
            c = Client(client, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise FiberfillError(f"cannot reach the Dask scheduler at {client!r}: {exc}") from None
        try:
            yield c, None
        finally:
            c.close()
        return
    cores = _threads.available_cores()
    threads = threads_per_worker or 1
    n = workers or max(1, cores // threads)
    # Each fill's kernels use every core; share the cores between the worker threads.
    env = {"FIBERFILL_THREADS": str(max(1, cores // (n * threads)))}
    with dask.config.set(LOCAL_DASK_CONFIG):
        cluster = _local_cluster(LocalCluster, n, threads, env)
    c = Client(cluster)
    try:
        yield c, cluster
    finally:
        c.close()
        cluster.close()


#: The Dask settings of the LocalCluster a batch starts; BENCHMARKS.md ("Many fills at
#: once") has what each costs.
LOCAL_DASK_CONFIG = {
    # Dask's nanny starts its workers with MALLOC_TRIM_THRESHOLD_=65536, which turns off
    # glibc's adaptive mmap threshold: every array over 128 KiB is then mapped afresh and
    # its pages faulted in on first touch. A serial loop of fills with it set took 1.25-1.45x
    # as long a job.
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    # The statistical profiler samples every worker's stack each 10 ms.
    "distributed.worker.profile.enabled": False,
    # Periodic callbacks of the scheduler, nannies and workers (the event loop's tick each
    # 20 ms, the system monitor each 0.5 s, the memory monitor each 0.1 s, work stealing
    # each 0.1 s): an idle 2-worker cluster spent 0.11 core-seconds a second on them.
    # Work stealing moves tasks between workers, which a batch of equal jobs fed a few at
    # a time does not need.
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.scheduler.work-stealing": False,
}


def _local_cluster(LocalCluster, n, threads, env):
    return LocalCluster(
        n_workers=n,
        threads_per_worker=threads,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",  # a free port, this machine only
        silence_logs=logging.ERROR,
        env=env,
        # Each worker imports fiberfill as it starts, all at once, instead of when its
        # first job arrives (dask_setup below).
        preload=[__name__],
    )


def dask_setup(worker) -> None:
    """Dask's preload hook: make a LocalCluster worker ready for its first job (imports
    fiberfill and builds fill's parser), and deaf to Ctrl-C: the terminal sends SIGINT to
    the whole process group, and the client, which alone handles it, closes the cluster
    (each worker printed a KeyboardInterrupt traceback)."""
    import signal
    import threading

    settings.parser("fill")
    import fiberfill.workflow  # noqa: F401  (what a job runs)

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _as_jobs(jobs) -> list[Job]:
    if isinstance(jobs, str | os.PathLike):
        return load_jobs(jobs)
    if isinstance(jobs, Mapping):
        return expand_jobs(jobs, source="jobs")
    jobs = list(jobs)
    if all(isinstance(j, Job) for j in jobs):
        return jobs
    if all(isinstance(j, Mapping) for j in jobs):
        return expand_jobs({"job": jobs}, source="jobs")
    raise FiberfillError("jobs must be a JOBS.toml path, a jobs dict, or a list of Job or dicts")


def _sweep_tmp(outdir: Path) -> None:
    shutil.rmtree(outdir / TMP, ignore_errors=True)


def batch(
    jobs,
    outdir: str | os.PathLike,
    client=None,
    *,
    workers: int | None = None,
    threads_per_worker: int | None = None,
    index_format: str | None = None,
    progress: Callable[[dict], None] | None = None,
    on_start: Callable[[object], None] | None = None,
) -> BatchIndex:
    """Run many fills on Dask and write their outputs and the index.

    Parameters
    ----------
    jobs : path, dict or list
        A JOBS.toml file, the same structure as a dict, a list of job dicts (fill's
        options by key) or a list of :class:`Job`.
    outdir : path
        The batch folder: ``OUTDIR/<job>/`` per job and ``OUTDIR/index.parquet``. On a
        cluster, every worker must see it at the same path (a shared file system).
    client : distributed.Client, str or None
        The cluster to run on: a Client, a scheduler address (``tcp://host:8786``), or
        None for a LocalCluster of ``workers`` processes with ``threads_per_worker``
        threads (default: one single-threaded worker per core).
    index_format : {"parquet", "csv"}, optional
        Default parquet where pyarrow is installed, else csv.
    progress : callable, optional
        ``progress({"done", "failed", "running", "reused", "total"})`` after each change.
    on_start : callable, optional
        Called with the Client once it is connected (the CLI prints the dashboard).

    Returns
    -------
    BatchIndex
        One row per job; ``BatchIndex.path`` is the index file.

    Notes
    -----
    Jobs that differ only in their seed share their signed distance grid: the first of
    each such group runs first and fills the grid cache (``cache.py``), the rest start
    when it is done and read the grid from the cache.
    """
    if client is None:
        check_local_cluster(workers, threads_per_worker)
    # Every path is made absolute here, on the client: a worker would read a relative one
    # in its own working folder (and write the outputs there).
    jobs = _absolute(_as_jobs(jobs), Path.cwd())
    outdir = Path(os.path.abspath(outdir))
    outdir.mkdir(parents=True, exist_ok=True)
    with _locked(outdir):
        return _run_locked(jobs, outdir, client, workers, threads_per_worker, index_format,
                           progress, on_start)  # fmt: skip


#: The lock file of a batch folder: held (``flock``) by the batch that runs in it.
LOCK = ".lock"


@contextlib.contextmanager
def _locked(outdir: Path):
    """Hold OUTDIR's lock for the block; refuse, naming the holder, when another batch
    holds it (two batches in one folder would take each other's temporary folders)."""
    import fcntl

    path = outdir / LOCK
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode("utf-8", "replace").strip() or "another process"
            raise FiberfillError(
                f"OUTDIR {str(outdir)!r} is in use by another batch ({holder}); wait for it "
                "to finish, or give another -o"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {os.uname().nodename}".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


def _run_locked(jobs, outdir, client, workers, threads_per_worker, index_format, progress,
                on_start) -> BatchIndex:  # fmt: skip
    """``batch`` in its locked folder: reuse, run, sweep and index."""
    _sweep_tmp(outdir)
    rows: dict[str, dict] = {}
    todo: list[Job] = []
    for job in jobs:
        record = _reusable(job, outdir)
        if record is not None:
            rows[job.name] = _row(record, reused=True)
        else:
            todo.append(job)
    state = {"done": 0, "failed": 0, "running": 0, "reused": len(rows), "total": len(jobs)}
    interrupted = False
    if todo:
        try:
            with _client(client, workers, threads_per_worker) as (c, _cluster):
                if on_start:
                    on_start(c)
                _check_visible(c, outdir)
                if progress:
                    progress(dict(state))
                _run_on(c, todo, outdir, rows, state, progress)
        except (KeyboardInterrupt, Terminated) as exc:
            interrupted = type(exc)
        # Left by workers that died mid-job. After Ctrl-C on a remote cluster, jobs that
        # had started still run there: their folders are left to them (the next run
        # removes what is left).
        if not interrupted or client is None:
            _sweep_tmp(outdir)
    ordered = BatchIndex()
    for job in jobs:
        row = rows.get(job.name)
        if row is None and interrupted:
            # Finished and committed while the batch was being stopped: done, not "not run".
            record = _reusable(job, outdir)
            row = None if record is None else _row(record, False)
        if row is None:
            record = {"job": job.name, "status": "not run", "seed": job.seed}
            record.update(settings_hash=job.settings_hash, settings=job.settings)
            row = _row(record, False)
        ordered.append(row)
    ordered.path = write_index(ordered, outdir, index_format)
    if interrupted:
        raise interrupted()
    return ordered


def _run_on(c, todo: list[Job], outdir: Path, rows: dict, state: dict, progress) -> None:
    from distributed import as_completed

    run = uuid.uuid4().hex[:8]
    groups: dict[str, list[Job]] = {}
    for job in todo:
        rest = {k: v for k, v in job.settings.items() if k not in ("seed", "outputs", "preview")}
        key = json.dumps([rest, job.digests], sort_keys=True, default=str)
        groups.setdefault(key, []).append(job)

    by_key: dict[str, Job] = {}

    def submit(job):
        key = f"fiberfill-{job.name}-{run}"
        by_key[key] = job
        return c.submit(run_job, job, str(outdir), time.time(), key=key, pure=False)

    # Leaders first; a group's other jobs are queued when its leader is done. At most a
    # few tasks per worker thread are in flight: the scheduler never holds a million.
    followers: dict[str, list[Job]] = {}
    ready_jobs = collections.deque()
    for members in groups.values():
        ready_jobs.append(members[0])
        followers[members[0].name] = members[1:]
    pending = as_completed()
    in_flight = 0
    window, sized = 16, 0.0
    last = 0.0
    with _interrupt_flag() as stop:
        try:
            while in_flight or ready_jobs:
                if time.monotonic() - sized > 2.0:
                    window = _window(c, window)
                    sized = time.monotonic()
                while ready_jobs and in_flight < window:
                    pending.add(submit(ready_jobs.popleft()))
                    in_flight += 1
                ready = pending.next_batch(block=False)
                if stop.is_set():
                    raise Terminated() if stop.signum == signal.SIGTERM else KeyboardInterrupt()
                if not ready:
                    stop.wait(0.02)
                    continue
                for f in ready:
                    in_flight -= 1
                    job = by_key.pop(f.key)
                    try:
                        record = f.result()
                    except Exception as exc:  # the task itself was lost (KilledWorker, ...)
                        record = {"job": job.name, "status": "failed", "error": _one_line(exc),
                                  "seed": job.seed, "settings_hash": job.settings_hash,
                                  "settings": job.settings}  # fmt: skip
                    rows[job.name] = _row(record, reused=False)
                    state["done" if record["status"] == "done" else "failed"] += 1
                    ready_jobs.extend(followers.pop(job.name, []))
                    f.release()
                now = time.monotonic()
                if progress and (now - last > 0.2 or in_flight == 0):
                    last = now
                    try:
                        state["running"] = sum(len(v) for v in c.processing().values())
                    except (OSError, TimeoutError):  # the scheduler is busy or gone
                        state["running"] = in_flight
                    progress(dict(state))
        except (KeyboardInterrupt, Terminated):
            c.cancel(list(pending.futures))
            raise


def _window(c, window: int) -> int:
    """Tasks to keep with the scheduler: four per worker thread (at least 16)."""
    try:
        return max(16, 4 * sum(c.nthreads().values()))
    except (OSError, TimeoutError) as exc:  # the scheduler is busy or gone: keep the last
        log.debug("cannot size the task window: %s", exc)
    except Exception:  # anything else is a bug somewhere; the batch goes on without it
        log.warning("cannot size the task window; keeping %d tasks in flight", window,
                    exc_info=True)  # fmt: skip
    return window


def _probe(outdir: str, token: str) -> dict:
    """On a worker: write a probe file into OUTDIR, which it must not make itself."""
    folder = Path(outdir)
    info = {"name": None, "malloc_trim": os.environ.get("MALLOC_TRIM_THRESHOLD_")}
    if folder.is_dir():
        (folder / TMP).mkdir(exist_ok=True)
        path = folder / TMP / f"probe.{token}.{uuid.uuid4().hex[:12]}"
        path.write_text(token)
        info["name"] = path.name
    return info


def _check_visible(c, outdir: Path) -> None:
    """FiberfillError unless every worker writes into the OUTDIR this client reads: each
    writes a probe file into it, and the client reads them back."""
    token = uuid.uuid4().hex
    try:
        found = c.run(_probe, str(outdir), token)
        if not found:  # no worker yet: the first one to join takes the probe as a task
            found = {"a worker": c.submit(_probe, str(outdir), token, pure=False).result()}
    except OSError as exc:
        raise FiberfillError(f"a worker cannot write into OUTDIR {str(outdir)!r}: "
                             f"{exc.strerror or exc}") from None  # fmt: skip
    blind = 0
    for info in found.values():
        path = outdir / TMP / info["name"] if info["name"] else None
        try:
            seen = path is not None and path.read_text() == token
        except OSError:
            seen = False
        if path is not None:
            path.unlink(missing_ok=True)
        blind += not seen
    if blind:
        raise FiberfillError(
            f"OUTDIR {str(outdir)!r} is not visible to the workers ({blind} of {len(found)} "
            "wrote their probe file where this machine cannot read it): it must be on a file "
            "system that the workers and this machine share, at the same path"
        )
    trims = {info["malloc_trim"] for info in found.values()} - {None}
    if trims:
        log.warning(
            "the Dask workers run with MALLOC_TRIM_THRESHOLD_=%s (Dask's nanny sets it), "
            "under which a fill took 1.25-1.45x as long in BENCHMARKS.md; docs/batch.md says "
            "how to start workers without it",
            trims.pop(),
        )


@contextlib.contextmanager
def _interrupt_flag():
    """An Event set by Ctrl-C (SIGINT) or SIGTERM while the batch waits (``stop.signum``
    says which), so that the batch stops its jobs and writes its index either way; a
    second signal stops it at once. Dask's threads would otherwise swallow the first one."""
    import threading

    stop = threading.Event()
    stop.signum = None
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum, frame):
        if stop.is_set():
            raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()
        stop.signum = signum
        stop.set()

    signals = (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.signal(sig, handler) for sig in signals}
    try:
        yield stop
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


# --- the command ----------------------------------------------------------------------
