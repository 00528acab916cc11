"""``fiberfill batch JOBS.toml -o OUTDIR``: the command's parser and its printing."""

from __future__ import annotations

import argparse
import importlib.util
import logging
import sys
from pathlib import Path

from .. import settings
from .._util import FiberfillError
from ..io._atomic import Terminated
from .cluster import batch
from .jobs import load_jobs

log = logging.getLogger(__name__)

EPILOG = """\
example JOBS.toml (docs/batch.md has the full format):
  [defaults]
  count = 2048
  crimp = "t2d"
  [[job]]
  name = "bunny"
  shape = "meshes/stanford-bunny.ply"
  scale_to = 50
  [sweep]
  seeds = "0..99"

  fiberfill batch jobs.toml -o out                         # a LocalCluster on this machine
  fiberfill batch jobs.toml -o out --scheduler tcp://10.0.0.5:8786
"""


def add_parser(subparsers) -> None:
    """Register ``fiberfill batch`` (called by cli.build_parser)."""
    p = subparsers.add_parser(
        "batch",
        help="run many fills from a JOBS.toml on Dask (this machine or a cluster)",
        description="Run every job of JOBS.toml (fill's options by their long names, with "
        "[defaults], [[job]], [sweep] and [vary] tables) on a Dask cluster and write "
        "OUTDIR/<job>/ per job and OUTDIR/index.parquet (or .csv). A second run skips the "
        "jobs that are complete and unchanged.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("jobs", metavar="JOBS.toml", help="the jobs file")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="the batch folder")
    settings.add_arguments(p, "batch")
    p.set_defaults(func=run)


def run(args) -> int:
    """``fiberfill batch``: 0 when every job is done, 1 when some failed, 130 on Ctrl-C."""
    if args.scheduler and (args.workers or args.threads_per_worker):
        raise FiberfillError("--workers and --threads-per-worker size a LocalCluster; "
                             "a --scheduler's cluster is sized where it runs")  # fmt: skip
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise FiberfillError(f"OUTDIR {str(out)!r} is a file; give a folder")
    jobs = load_jobs(args.jobs)
    bar = None
    show = not args.quiet

    def on_start(c):
        link = None
        try:
            if "dashboard" in c.scheduler_info().get("services", {}):
                link = c.dashboard_link
        except (OSError, TimeoutError, KeyError, ValueError) as exc:  # no link to show
            log.debug("no dashboard link: %s", exc)
        except Exception:  # anything else is a bug somewhere; the batch goes on without it
            log.warning("cannot read the dashboard's address", exc_info=True)
        if show:
            where = args.scheduler or "a LocalCluster on this machine"
            if link and importlib.util.find_spec("bokeh") is None:
                link += " (pip install bokeh for its plots)"
            print(f"{len(jobs)} jobs on {where}" + (f"; dashboard {link}" if link else ""),
                  file=sys.stderr)  # fmt: skip

    def progress(s):
        nonlocal bar
        if not show:
            return
        from tqdm import tqdm

        if bar is None:
            bar = tqdm(total=s["total"], unit="job", desc="batch", file=sys.stderr)
        bar.n = s["done"] + s["failed"] + s["reused"]
        bar.set_postfix(done=s["done"] + s["reused"], failed=s["failed"], running=s["running"],
                        refresh=False)  # fmt: skip
        bar.refresh()

    try:
        index = batch(
            jobs,
            out,
            client=args.scheduler,
            workers=args.workers,
            threads_per_worker=args.threads_per_worker,
            index_format=args.index,
            progress=progress,
            on_start=on_start,
        )
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        print(
            "fiberfill: interrupted; finished jobs are kept, the index says which", file=sys.stderr
        )
        return 130
    except Terminated:  # the index is written; the command says "terminated" on its line
        if bar is not None:
            bar.close()
        raise
    if bar is not None:
        bar.close()
    failed = index.failed
    reused = sum(bool(r["reused"]) for r in index)
    if show:
        print(f"{len(index)} jobs: {len(index) - len(failed)} done ({reused} from an earlier "
              f"run), {len(failed)} failed; index {index.path}")  # fmt: skip
    for row in failed[:20]:
        print(f"fiberfill: job {row['job']} failed: {row['error']}", file=sys.stderr)
    if len(failed) > 20:
        print(f"fiberfill: ... and {len(failed) - 20} more (see the index)", file=sys.stderr)
    return 1 if failed else 0
