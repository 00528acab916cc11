"""One job on a worker (``run_job``): the fill in a temporary folder, its record, the
folder committed in one rename; the index of a batch's records."""

from __future__ import annotations

import json
import logging
import os
import shlex
import shutil
import socket
import time
import traceback
import uuid
from dataclasses import replace
from pathlib import Path

from .._util import FiberfillError, atomic_path, json_safe
from .jobs import ERROR, RECORD, TMP, Job, _parse, _ParseError

log = logging.getLogger(__name__)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    msg = text[0] if text else ""
    if isinstance(exc, FiberfillError):
        return msg
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


def run_job(job: Job, outdir: str | os.PathLike, submitted: float | None = None) -> dict:
    """Run one job and commit its folder; returns its record (a row of the index).

    The fill runs in ``OUTDIR/.tmp/<name>.<random>/``; when it is done, the record
    ``job.json`` is written there and the folder replaces ``OUTDIR/<name>/`` in one
    rename. A failed job commits a folder holding its record and ``error.txt`` (the fill
    command, the error and its traceback). Never raises for a failed fill: the record says
    ``status = "failed"`` and gives the one-line error. ``OUTDIR`` must exist: a worker
    never makes it (on a worker that cannot see the client's, the job fails).
    """
    from .. import __version__
    from ..io.npz import read_measures
    from ..workflow import run_fill

    started = time.time()
    outdir = Path(outdir)
    final = outdir / job.name
    (outdir / TMP).mkdir(exist_ok=True)
    tmp = outdir / TMP / f"{job.name}.{uuid.uuid4().hex[:12]}"
    tmp.mkdir()
    record = {
        "job": job.name,
        "status": "failed",
        "error": None,
        "seed": job.seed,
        "settings_hash": job.settings_hash,
        "settings": job.settings,
        "worker": _worker_name(),
        "fiberfill": __version__,
        "started": started,
        "t_queue": None if submitted is None else max(0.0, started - submitted),
        "outputs": [],
        "measures": {},
    }
    detail = None
    try:
        t0 = time.perf_counter()
        try:
            args = _parse(_in_folder(job, tmp).argv(tmp) + ["-q"])
            run = run_fill(args)
            if run.refused:
                record["error"] = run.refused
            else:
                record["measures"] = read_measures(tmp / f"{job.name}.npz")
                record["status"] = "done"
                record["outputs"] = sorted(
                    f"{job.name}/{p.name}" for p in tmp.iterdir() if not p.name.startswith(".")
                )
        except _ParseError as exc:
            record["error"] = f"fill refused the settings: {exc}"
        except MemoryError:
            record["error"] = "out of memory; ask for fewer fibers"
            detail = traceback.format_exc()
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # one job's failure must not stop the batch
            record["error"] = _one_line(exc)
            detail = traceback.format_exc()
        t_cmd = time.perf_counter() - t0
        if record["status"] != "done":
            for p in tmp.iterdir():
                p.unlink()
            _write_error(tmp / ERROR, job, record["error"], detail)
        m = record["measures"]
        record["t_grid"] = m.get("grid_seconds")
        record["t_fill"] = m.get("fill_seconds")
        record["t_measures"] = m.get("measure_seconds")
        # Reading the shape, writing the outputs and reading their measures back.
        record["t_write"] = t_cmd - m["total_seconds"] if "total_seconds" in m else None
        record["t_run"] = t_cmd
        record["finished"] = time.time()
        record = json_safe(record)  # the same values as a later run reads from job.json
        with atomic_path(tmp / RECORD) as p:
            p.write_text(json.dumps(record, allow_nan=False))
        _commit(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return record


def _in_folder(job: Job, folder: Path) -> Job:
    """The job with a relative ``profile_plot`` (a file fill writes) in its own folder."""
    plot = job.settings.get("profile_plot")
    if not isinstance(plot, str) or Path(plot).is_absolute():
        return job
    return replace(job, settings=job.settings | {"profile_plot": str(folder / Path(plot).name)})


def _write_error(path: Path, job: Job, error: str, detail: str | None) -> None:
    """A failed job's ``error.txt``: the fill command that reproduces it, the one-line error
    of the index and, where an exception raised it, the whole traceback."""
    try:
        command = shlex.join(["fiberfill", "fill", *job.argv()])
    except _ParseError:  # a job made in Python with a value fill's parser cannot take
        command = f"settings: {json.dumps(job.settings, default=str)}"
    text = f"{command}\n\n{error}\n"
    if detail:
        text += f"\n{detail}"
    with atomic_path(path) as p:
        p.write_text(text, encoding="utf-8")


def _commit(tmp: Path, final: Path) -> None:
    """Replace the folder ``final`` by ``tmp`` (two renames; a reader sees old, none or new)."""
    old = None
    if final.exists():
        old = tmp.with_name(tmp.name + ".old")
        os.replace(final, old)
    os.replace(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _reusable(job: Job, outdir: Path) -> dict | None:
    """The job's record when its folder is complete and its settings unchanged."""
    folder = outdir / job.name
    try:
        record = json.loads((folder / RECORD).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("status") != "done":
        return None
    if record.get("settings_hash") != job.settings_hash:
        return None
    outs = record.get("outputs") or []
    want = {f"{job.name}/{job.name}.{fmt}" for fmt in job.outputs}
    if not want <= set(outs) or not all((outdir / o).is_file() for o in outs):
        return None
    return record


# --- the index ------------------------------------------------------------------------


class BatchIndex(list):
    """The index of a batch: one row (a dict) per job, in job order.

    Columns: ``job``, ``status`` (done, failed, not run), ``reused`` (done by an earlier
    run), ``error``, ``seed``, ``settings_hash``, every setting by its key, every measure
    as ``m_<key>``, the timings ``t_*`` in seconds (``t_queue`` waiting for a worker,
    ``t_grid``, ``t_fill``, ``t_measures``, ``t_write`` reading the
    shape and writing, ``t_run`` the whole job), ``worker``, ``outputs`` (paths relative
    to OUTDIR) and ``path``, where the index was written.
    """

    path: Path | None = None

    def column(self, name: str) -> list:
        return [row.get(name) for row in self]

    @property
    def failed(self) -> list[dict]:
        return [row for row in self if row.get("status") != "done"]

    def to_arrow(self):
        import pyarrow as pa

        return pa.Table.from_pylist(_columns(self))


def _row(record: dict, reused: bool) -> dict:
    row = {
        "job": record.get("job"),
        "status": record.get("status"),
        "reused": reused,
        "error": record.get("error"),
        "seed": record.get("seed"),
        "settings_hash": record.get("settings_hash"),
    }
    for k, v in (record.get("settings") or {}).items():
        if k != "seed":
            row[k] = v
    for k, v in (record.get("measures") or {}).items():
        row[f"m_{k}"] = v
    for k in ("t_queue", "t_grid", "t_fill", "t_measures", "t_write", "t_run"):
        row[k] = record.get(k)
    row["worker"] = record.get("worker")
    row["started"] = record.get("started")
    row["finished"] = record.get("finished")
    row["outputs"] = record.get("outputs") or []
    return row


def _columns(rows: list[dict]) -> list[dict]:
    """Rows with one type per column: lists as JSON, a column of mixed types as text."""
    keys = list(dict.fromkeys(k for r in rows for k in r))
    out = [dict.fromkeys(keys) for _ in rows]
    for k in keys:
        vals = [r.get(k) for r in rows]
        kinds = {type(v) for v in vals if v is not None}
        if kinds <= {int, float} and kinds:
            conv = float if float in kinds else int
        elif kinds <= {bool} or kinds <= {str}:
            conv = None
        else:
            conv = lambda v: v if isinstance(v, str) else json.dumps(v)  # noqa: E731
        for o, v in zip(out, vals, strict=True):
            o[k] = v if v is None or conv is None else conv(v)
    return out


def write_index(rows: list[dict], outdir: Path, fmt: str | None = None) -> Path:
    """Write ``OUTDIR/index.parquet`` (pyarrow) or ``index.csv``, atomically."""
    if fmt is None:
        try:
            import pyarrow  # noqa: F401

            fmt = "parquet"
        except ImportError:
            fmt = "csv"
    cols = _columns(rows)
    path = outdir / f"index.{fmt}"
    if fmt == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist(cols) if cols else pa.table({})
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
    elif fmt == "csv":
        import csv

        keys = list(cols[0]) if cols else ["job"]
        with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, keys)
            w.writeheader()
            w.writerows(cols)
    else:
        raise FiberfillError(f"index format is {fmt!r}; use parquet or csv")
    return path


# --- the batch ------------------------------------------------------------------------
