"""Many fills at once, on one machine or a Dask cluster: ``fiberfill batch JOBS.toml``.

A front-end beside ``cli.py``. A job is a set of ``fill`` options; this module turns it
into the argument list of ``fiberfill fill`` and runs it through the fill command's own
parser and function, so a job's aggregate is bit for bit the one ``fiberfill fill`` gives
with the same settings and seed, and every new ``fill`` option is a batch setting too.
The accepted keys, their types, choices and defaults all come from that parser.

JOBS.toml (``docs/batch.md`` has a full example)::

    [batch]            seed = 0: draws the [vary] settings and the seeds jobs do not set
    [defaults]         settings every job starts from
    [[job]]            one job (``name = ...`` plus settings); none: one job of the defaults
    [sweep]            lists (or "A..B" integer ranges, ``seeds = "0..999"``): every job runs
                       once for each combination of their values
    [vary]             ``key = {uniform = [lo, hi]}`` or ``{choice = [...]}``: one draw per job

Each job writes ``OUTDIR/<name>/`` (``<name>.npz`` always, the other ``outputs`` and
``job.json``, its record) in a temporary folder that replaces the job's folder in one
rename, so a job's folder is complete or absent. ``OUTDIR/index.parquet`` (or
``index.csv`` without pyarrow) has one row per job. Running the batch again reuses the
jobs whose record says done with the same settings hash and whose outputs exist.
"""

from .cluster import LOCAL_DASK_CONFIG, batch
from .command import add_parser, run
from .jobs import (
    BATCH_KEYS,
    ERROR,
    INPUT_FILES,
    RECORD,
    TABLES,
    TMP,
    Job,
    expand_jobs,
    load_jobs,
)
from .runner import BatchIndex, _row, run_job, write_index  # noqa: F401  (_row: bench_batch)

__all__ = [
    "Job",
    "BatchIndex",
    "load_jobs",
    "expand_jobs",
    "batch",
    "run_job",
    "write_index",
    "add_parser",
    "run",
    "LOCAL_DASK_CONFIG",
    "BATCH_KEYS",
    "ERROR",
    "INPUT_FILES",
    "RECORD",
    "TABLES",
    "TMP",
]
