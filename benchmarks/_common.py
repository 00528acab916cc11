"""Shared pieces of the benchmark scripts: machine description, timing, mesh paths.

Each ``bench_*.py`` writes one markdown section to ``benchmarks/results/<name>.md``;
``run_all.py`` (``make bench``) runs them and joins the sections into BENCHMARKS.md.
"""

from __future__ import annotations

import datetime
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
MESHES = ROOT.parent / "shared" / "meshes"


def mesh(name: str) -> Path:
    path = MESHES / name
    if not path.is_file():
        sys.exit(f"benchmark needs {path} (../shared/meshes beside the repository); it is absent")
    return path


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def machine() -> str:
    from fiberfill import _threads

    return (
        f"{cpu_model()}, {os.cpu_count()} cores, {_threads.threads()} kernel threads, "
        f"Python {platform.python_version()}, compiled core (C++17, nanobind), "
        f"{datetime.date.today().isoformat()}"
    )


def commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
        ).stdout.strip()
    except OSError:
        return "?"


def timed(fn, repeats: int = 5):
    """Run ``fn`` ``repeats`` times; return (median seconds, all seconds, last result)."""
    times, result = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), times, result


def write_section(name: str, title: str, body: str, command: str) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.md"
    text = (
        f"## {title}\n\n"
        f"Machine: {machine()}; commit {commit()}.  \n"
        f"Reproduce: `{command}`\n\n{body.strip()}\n"
    )
    path.write_text(text)
    print(text)
    return path


def table(header: list[str], rows: list[list]) -> str:
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)
