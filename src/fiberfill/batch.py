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

from __future__ import annotations

import argparse
import collections
import contextlib
import hashlib
import importlib.util
import itertools
import json
import logging
import math
import os
import re
import shlex
import shutil
import socket
import sys
import time
import traceback
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import _threads
from ._util import FiberfillError, atomic_path

__all__ = ["Job", "BatchIndex", "load_jobs", "expand_jobs", "batch", "run_job"]

log = logging.getLogger(__name__)

#: Tables a JOBS.toml may hold.
TABLES = ("batch", "defaults", "job", "sweep", "vary")
#: Keys of a job that are the batch's own, not fill options.
BATCH_KEYS = ("name", "outputs", "preview")
#: fill options the batch sets itself (the outputs, quiet runs), refused in a job.
_OWNED = {"help", "output", "json", "quiet", "preview"}
#: The record of a job, in its folder.
RECORD = "job.json"
#: A failed job's command, error and traceback, in its folder.
ERROR = "error.txt"
#: Temporary folders of running jobs, under OUTDIR.
TMP = ".tmp"
_NAME_OK = re.compile(r"[^A-Za-z0-9._+-]")


class _ParseError(Exception):
    pass


def _fill_parser() -> argparse.ArgumentParser:
    """The ``fiberfill fill`` parser, raising instead of exiting."""
    from .cli import build_parser

    top = build_parser()
    sub = next(a for a in top._actions if isinstance(a, argparse._SubParsersAction))
    fill = sub.choices["fill"]

    def error(message):
        raise _ParseError(message)

    fill.error = error
    return fill


_PARSER = None


def _parser():
    global _PARSER
    if _PARSER is None:
        _PARSER = _fill_parser()
    return _PARSER


def _options() -> dict[str, argparse.Action]:
    """fill's settings by key (the option's long name with ``_``), from its parser."""
    out = {}
    for action in _parser()._actions:
        if action.dest in _OWNED or action.dest == argparse.SUPPRESS:
            continue
        if not action.option_strings:
            out[action.dest] = action  # the shape
            continue
        longs = [o for o in action.option_strings if o.startswith("--")]
        if longs:
            out[longs[0][2:].replace("-", "_")] = action
    return out


def _fmt(value) -> str:
    if isinstance(value, bool):
        raise _ParseError(f"{value!r} is not a number or a word")
    if isinstance(value, float):
        return repr(value)  # round-trips exactly through float()
    if isinstance(value, int | str):
        return str(value)
    raise _ParseError(f"{value!r} is not a number or a word")


def _argv_of(key: str, value, action: argparse.Action) -> list[str]:
    """The fill arguments for one setting."""
    if not action.option_strings:
        if not isinstance(value, str):
            raise _ParseError(f"{key} is {value!r}; give a mesh file or builtin:NAME as a string")
        return [value]
    flag = action.option_strings[-1]
    if action.nargs == 0:
        if not isinstance(value, bool):
            raise _ParseError(f"{key} is a switch; give true or false, not {value!r}")
        return [flag] if value else []
    if isinstance(value, list):
        if action.nargs is None:
            raise _ParseError(f"{key} takes one value, not a list ({value!r})")
        return [flag, *(_fmt(v) for v in value)]
    if action.nargs is None:
        return [f"{flag}={_fmt(value)}"]  # "=": a negative number is not read as an option
    return [flag, _fmt(value)]


def _check_setting(key, value, options):
    """Raise _ParseError unless fill's parser accepts ``key = value``."""
    if key in ("name", "outputs", "preview"):
        _check_batch_key(key, value)
        return
    action = options.get(key)
    if action is None:
        known = ", ".join(sorted(options) + list(BATCH_KEYS))
        raise _ParseError(f"unknown setting {key!r}; the settings are fill's options: {known}")
    argv = _argv_of(key, value, action)
    if action.option_strings:
        argv = ["builtin:blob", *argv]
    _parser().parse_args(argv)


def _check_batch_key(key, value):
    if key == "name":
        if not isinstance(value, str) or not value or _NAME_OK.sub("_", value) != value:
            raise _ParseError(
                f"name is {value!r}; a job name is letters, digits and . _ + - "
                "(it names the job's folder)"
            )
        if value.startswith("."):
            raise _ParseError(f"name is {value!r}; a job name must not start with '.'")
    elif key == "outputs":
        from . import io

        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not value:
            raise _ParseError(f'outputs is {value!r}; give a list of formats like ["npz", "usdc"]')
        for v in value:
            if not isinstance(v, str) or f".{v.lower().lstrip('.')}" not in io.WRITERS:
                known = ", ".join(s[1:] for s in sorted(io.WRITERS))
                raise _ParseError(f"output format {v!r} is not one of: {known}")
    elif key == "preview" and not isinstance(value, bool):
        raise _ParseError(f"preview is {value!r}; give true (writes <name>.png) or false")


@dataclass(frozen=True)
class Job:
    """One fill of a batch.

    Attributes
    ----------
    name : str
        The job's folder under OUTDIR.
    settings : dict
        fill's options by key (``count``, ``no_overlap``, ...) plus ``outputs`` and
        ``preview``; the seed is always set.
    line : int
        The line of JOBS.toml the job comes from (0 when built in Python).
    """

    name: str
    settings: dict
    line: int = 0
    digests: dict = field(default_factory=dict, compare=False)

    @property
    def seed(self) -> int:
        return int(self.settings["seed"])

    @property
    def outputs(self) -> list[str]:
        outs = self.settings.get("outputs") or ["npz"]
        outs = [outs] if isinstance(outs, str) else list(outs)
        outs = [o.lower().lstrip(".") for o in outs]
        return ["npz"] + [o for o in dict.fromkeys(outs) if o != "npz"]

    def argv(self, folder: str | os.PathLike | None = None) -> list[str]:
        """The ``fiberfill fill`` arguments of this job (with its outputs in ``folder``)."""
        options = _options()
        argv = []
        for key, value in self.settings.items():
            if key not in BATCH_KEYS:
                argv += _argv_of(key, value, options[key])
        if folder is not None:
            for fmt in self.outputs:
                argv += ["-o", str(Path(folder) / f"{self.name}.{fmt}")]
            if self.settings.get("preview"):
                argv += ["--preview", str(Path(folder) / f"{self.name}.png")]
        return argv

    @property
    def settings_hash(self) -> str:
        """SHA-256 (16 hex digits) of the settings and the content of the files they name."""
        text = json.dumps([self.settings, self.digests], sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _key_lines(text: str) -> dict[tuple, int]:
    """Line numbers of the tables and keys of a TOML text (tomllib gives none).

    Keys: ``(table,)``, ``(table, key)``; ``[[job]]`` tables are ``("job", i)``.
    """
    lines: dict[tuple, int] = {}
    table: tuple = ()
    jobs = -1
    head = re.compile(r"\s*(\[\[?)\s*([^\]]+?)\s*\]")
    keyre = re.compile(r"""\s*(?:"([^"]+)"|'([^']+)'|([A-Za-z0-9_-]+))\s*=""")
    for n, line in enumerate(text.splitlines(), 1):
        m = head.match(line)
        if m:
            name = m.group(2).strip("\"'")
            if m.group(1) == "[[":
                if name == "job":
                    jobs += 1
                    table = ("job", jobs)
                else:
                    table = (name,)
            else:
                table = (name,)
            lines.setdefault(table, n)
            continue
        m = keyre.match(line)
        if m:
            key = next(g for g in m.groups() if g is not None)
            lines.setdefault((*table, key), n)
    return lines


def _norm(key: str) -> str:
    return key.replace("-", "_")


def _seed_range(text: str):
    m = re.fullmatch(r"\s*(-?\d+)\s*\.\.\s*(-?\d+)\s*", text)
    if not m:
        return None
    a, b = int(m.group(1)), int(m.group(2))
    if b < a:
        raise _ParseError(f"range {text!r} is empty; write A..B with A <= B (both included)")
    return range(a, b + 1)


def _stable_seed(*parts) -> int:
    digest = hashlib.sha256(json.dumps(parts, default=str).encode()).digest()
    return int.from_bytes(digest[:8], "little") % (2**63)


def _file_digest(path: Path, memo: dict) -> str | None:
    if path not in memo:
        try:
            memo[path] = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
        except OSError:
            memo[path] = None
    return memo[path]


def load_jobs(path: str | os.PathLike) -> list[Job]:
    """The jobs of a JOBS.toml file, checked and expanded.

    Raises
    ------
    FiberfillError
        ``JOBS.toml:LINE: ...`` for the first error in the file: TOML syntax, an unknown
        table or setting, a value fill's parser refuses, a bad sweep or vary entry, two
        jobs of one name.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise FiberfillError(
            f"cannot read jobs file {str(path)!r}: {exc.strerror or exc}"
        ) from None
    except UnicodeDecodeError:
        raise FiberfillError(f"jobs file {str(path)!r} is not UTF-8 text") from None
    return expand_jobs(text, base=path.parent, source=str(path))


def expand_jobs(
    doc: str | Mapping, *, base: str | os.PathLike = ".", source: str = "JOBS.toml"
) -> list[Job]:
    """Expand a jobs document (TOML text or its parsed dict) into jobs.

    Parameters
    ----------
    doc : str or mapping
        TOML text, or the same structure as a dict (``{"defaults": {...}, "job": [...]}``).
    base : path
        Relative mesh and recipe files are found from here (JOBS.toml's folder).
    source : str
        The name errors start with.

    Returns
    -------
    list of Job
        In file order: jobs, then sweep combinations, each with its seed set.
    """
    import tomllib

    if isinstance(doc, str):
        lines = _key_lines(doc)
        try:
            data = tomllib.loads(doc)
        except tomllib.TOMLDecodeError as exc:
            m = re.search(r"line (\d+)", str(exc))
            n = m.group(1) if m else (len(doc.splitlines()) if "end of document" in str(exc) else 0)
            where = f"{source}:{n}" if n else source
            raise FiberfillError(f"{where}: not valid TOML: {exc}") from None
    else:
        lines, data = {}, dict(doc)

    def fail(where: tuple, message: str):
        n = lines.get(where) or lines.get(where[:-1] if len(where) > 1 else where)
        if n is None and where and where[0] == "job" and len(where) > 1:
            n = lines.get(where[:2])
        raise FiberfillError(f"{source}:{n}: {message}" if n else f"{source}: {message}")

    for key in data:
        if key not in TABLES:
            fail((key,), f"unknown table or key {key!r}; a jobs file has: {', '.join(TABLES)}")
        if key == "job":
            if not isinstance(data[key], list) or not all(isinstance(j, dict) for j in data[key]):
                fail((key,), "job must be tables written [[job]]")
        elif not isinstance(data[key], dict):
            fail((key,), f"{key} must be a table, written [{key}]")
    options = _options()
    base = Path(base)

    def setting(where, key, value):
        try:
            _check_setting(key, value, options)
        except _ParseError as exc:
            fail(where, f"{key} = {_show(value)}: {exc}")

    batch_table = data.get("batch", {})
    for key in batch_table:
        if key != "seed":
            fail(("batch", key), f"unknown key {key!r} in [batch]; it takes: seed")
    batch_seed = batch_table.get("seed", 0)
    if not isinstance(batch_seed, int) or isinstance(batch_seed, bool) or batch_seed < 0:
        fail(
            ("batch", "seed"), f"seed = {_show(batch_seed)}: the batch seed is a whole number >= 0"
        )

    defaults = {}
    for key, value in data.get("defaults", {}).items():
        setting(("defaults", key), _norm(key), value)
        defaults[_norm(key)] = value

    sweep: dict[str, list] = {}
    for key, values in data.get("sweep", {}).items():
        where, k = ("sweep", key), _norm(key)
        if k == "seeds":
            k = "seed"
        if isinstance(values, str):
            try:
                rng = _seed_range(values)
            except _ParseError as exc:
                fail(where, f"{key} = {_show(values)}: {exc}")
            if rng is not None:
                setting(where, k, rng[0])
                setting(where, k, rng[-1])
                sweep[k] = rng
                continue
        if not isinstance(values, list) or not values:
            fail(where, f'{key} = {_show(values)}: a sweep is a non-empty list or a range "A..B"')
        for v in values:
            setting(where, k, v)
        sweep[k] = values
    if "name" in sweep:
        fail(("sweep", "name"), "name cannot be swept; job names follow from the swept values")

    vary: dict[str, tuple[str, list]] = {}
    for key, spec in data.get("vary", {}).items():
        where, k = ("vary", key), _norm(key)
        if k in sweep:
            fail(where, f"{key} is both swept and varied; keep one")
        if not (
            isinstance(spec, dict) and len(spec) == 1 and next(iter(spec)) in ("uniform", "choice")
        ):
            fail(
                where,
                f"{key} = {_show(spec)}: write {{uniform = [LOW, HIGH]}} "
                "or {choice = [A, B, ...]}",
            )
        kind, vals = next(iter(spec.items()))
        if not isinstance(vals, list) or not vals:
            fail(where, f"{key}: {kind} needs a non-empty list")
        if kind == "uniform":
            ok = len(vals) == 2 and all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in vals
            )
            if not ok or not vals[0] <= vals[1] or not all(math.isfinite(v) for v in vals):
                fail(where, f"{key}: uniform takes [LOW, HIGH], two numbers with LOW <= HIGH")
            integer = _takes_integers(options.get(k))
            vals = [int(vals[0]), int(vals[1])] if integer else [float(vals[0]), float(vals[1])]
            kind = "integers" if integer else "uniform"
        for v in vals:
            setting(where, k, v)
        vary[k] = (kind, vals)

    raw_jobs = data.get("job") or [{}]
    jobs: list[Job] = []
    names: dict[str, int] = {}
    digests_memo: dict = {}
    sweep_keys = list(sweep)
    for i, raw in enumerate(raw_jobs):
        own = {}
        for key, value in raw.items():
            k = _norm(key)
            setting(("job", i, key), k, value)
            own[k] = value
        line = lines.get(("job", i), 0)
        base_name = own.pop("name", None) or ("job" if len(raw_jobs) == 1 else f"job{i + 1}")
        merged = defaults | own
        # A setting the job gives itself is neither swept nor varied for it.
        keys = [k for k in sweep_keys if k not in own]
        widths = {k: len(str(max(v, key=lambda x: len(str(x))))) for k, v in sweep.items()}
        for combo in itertools.product(*(sweep[k] for k in keys)):
            settings = dict(merged)
            parts = [base_name]
            for k, v in zip(keys, combo, strict=True):
                settings[k] = v
                shown = "_".join(map(str, v)) if isinstance(v, list) else str(v)
                if k == "seed":
                    shown = shown.zfill(widths[k])
                parts.append(f"{k}-{shown}")
            name = _NAME_OK.sub("_", ".".join(parts))
            draw = np.random.default_rng(_stable_seed(batch_seed, "vary", name))
            for k, (kind, vals) in vary.items():
                if k in own:
                    continue
                if kind == "uniform":
                    settings[k] = float(draw.uniform(vals[0], vals[1]))
                elif kind == "integers":
                    settings[k] = int(draw.integers(vals[0], vals[1], endpoint=True))
                else:
                    settings[k] = vals[int(draw.integers(len(vals)))]
            if settings.get("seed") is None:
                settings["seed"] = _stable_seed(batch_seed, "seed", name) % (2**32)
            if name in names:
                fail(
                    ("job", i),
                    f"two jobs are named {name!r} (the other from line {names[name]}); "
                    "give each job its own name",
                )
            names[name] = line
            digests = _resolve_files(settings, base, digests_memo)
            jobs.append(Job(name, _ordered(settings, options), line, digests))
    return jobs


def _ordered(settings: dict, options: dict) -> dict:
    """Settings with the shape first (fill's positional argument) and the rest sorted."""
    out = {}
    if "shape" in settings:
        out["shape"] = settings["shape"]
    for k in sorted(settings):
        if k != "shape":
            out[k] = settings[k]
    return out


#: fill's settings that name files it reads. They are made absolute on the client (from
#: JOBS.toml's folder, or the current folder for jobs made in Python) before any job is
#: sent, and their content is in the settings hash. A recipe, and each of the
#: comma-separated part recipes, is a file where it ends in .toml or names one; else it is
#: a shipped recipe's name. (``profile_plot``, a file fill writes, goes into the job's
#: folder where it is relative: see ``run_job``.)
INPUT_FILES = ("shape", "recipe", "part_recipes", "density_volume")


def _resolve_files(settings: dict, base: Path, memo: dict) -> dict:
    """Make the files ``settings`` names absolute from ``base`` (in place); their digests."""
    digests = {}
    for key in INPUT_FILES:
        value = settings.get(key)
        if not isinstance(value, str) or value.startswith("builtin:"):
            continue
        if key == "part_recipes":
            items = [v.strip() for v in value.split(",") if v.strip()]
            paths = [_input_path(v, base, recipe=True) for v in items]
            if any(paths):
                settings[key] = ",".join(
                    str(p) if p else v for p, v in zip(paths, items, strict=True)
                )
                digests[key] = [p and _file_digest(p, memo) for p in paths]
            continue
        path = _input_path(value, base, recipe=key == "recipe")
        if path is None:
            continue
        settings[key] = str(path)
        digests[key] = _file_digest(path, memo)
        if key == "density_volume":  # an .npy's bounds are in NAME.json beside it
            side = path.with_suffix(".json")
            if side.is_file():
                digests["density_volume_bounds"] = _file_digest(side, memo)
    return digests


def _input_path(value: str, base: Path, recipe: bool = False) -> Path | None:
    """The absolute path a file setting names, or None for a shipped recipe's name."""
    p = Path(value).expanduser()
    if recipe and not (p.suffix.lower() == ".toml" or (base / p).is_file()):
        return None
    return p if p.is_absolute() else (base / p).resolve()


def _names_relative_file(settings: dict) -> bool:
    for key in INPUT_FILES:
        value = settings.get(key)
        if isinstance(value, str) and not value.startswith("builtin:"):
            items = value.split(",") if key == "part_recipes" else [value]
            if any(not Path(v.strip()).expanduser().is_absolute() for v in items if v.strip()):
                return True
    return False


def _absolute(jobs: list[Job], base: Path) -> list[Job]:
    """The jobs with every file they read named by an absolute path (relative ones from
    ``base``): a worker resolves a relative path in its own working folder."""
    memo: dict = {}
    out = []
    for job in jobs:
        if _names_relative_file(job.settings):
            settings = dict(job.settings)
            digests = _resolve_files(settings, base, memo)
            job = replace(job, settings=settings, digests=job.digests | digests)
        out.append(job)
    return out


def _takes_integers(action) -> bool:
    """Whether fill's parser reads this option as a whole number (it refuses "0.5")."""
    if action is None or action.type is None:
        return False
    try:
        action.type("0.5")
    except (ValueError, TypeError, argparse.ArgumentTypeError):
        try:
            action.type("2")
            return True
        except (ValueError, TypeError, argparse.ArgumentTypeError):
            return False
    return False


def _show(value) -> str:
    text = json.dumps(value) if not isinstance(value, range) else f"{value[0]}..{value[-1]}"
    return text if len(text) <= 60 else text[:57] + "..."


# --- running one job (on a worker) ------------------------------------------------------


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
    from . import __version__
    from .io.npz import read_measures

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
            args = _parser().parse_args(_in_folder(job, tmp).argv(tmp) + ["-q"])
            code = args.func(args)
            if code:
                record["error"] = (
                    f"fill fraction {job.settings.get('fill')} not reached without overlap (strict)"
                    if code == 3
                    else f"fill exited with code {code}"
                )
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
        record = _jsonable(record)  # the same values as a later run reads from job.json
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


def _jsonable(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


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
    fiberfill and builds fill's parser)."""
    _parser()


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
    # Every path is made absolute here, on the client: a worker would read a relative one
    # in its own working folder (and write the outputs there).
    jobs = _absolute(_as_jobs(jobs), Path.cwd())
    outdir = Path(os.path.abspath(outdir))
    outdir.mkdir(parents=True, exist_ok=True)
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
        except KeyboardInterrupt:
            interrupted = True
        # Left by workers that died mid-job. After Ctrl-C on a remote cluster, jobs that
        # had started still run there: their folders are left to them (the next run
        # removes what is left).
        if not interrupted or client is None:
            _sweep_tmp(outdir)
    ordered = BatchIndex()
    for job in jobs:
        row = rows.get(job.name)
        if row is None:
            record = {"job": job.name, "status": "not run", "seed": job.seed}
            record.update(settings_hash=job.settings_hash, settings=job.settings)
            row = _row(record, False)
        ordered.append(row)
    ordered.path = write_index(ordered, outdir, index_format)
    if interrupted:
        raise KeyboardInterrupt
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
                    raise KeyboardInterrupt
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
        except KeyboardInterrupt:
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
    """An Event set by Ctrl-C (SIGINT) while the batch waits; a second Ctrl-C is a
    KeyboardInterrupt at once. Dask's threads would otherwise swallow the first one."""
    import signal
    import threading

    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous)


# --- the command ----------------------------------------------------------------------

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
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a Dask scheduler (tcp://host:port); default: a LocalCluster on this machine",
    )
    p.add_argument("--workers", type=int, metavar="N", help="LocalCluster worker processes")
    p.add_argument(
        "--threads-per-worker", type=int, metavar="K", help="LocalCluster threads per worker (1)"
    )
    p.add_argument("--index", choices=("parquet", "csv"), help="index format (parquet if pyarrow)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def run(args) -> int:
    """``fiberfill batch``: 0 when every job is done, 1 when some failed, 130 on Ctrl-C."""
    for opt, value in (
        ("--workers", args.workers),
        ("--threads-per-worker", args.threads_per_worker),
    ):
        if value is not None and value <= 0:
            raise FiberfillError(f"{opt} is {value}; it must be a whole number > 0")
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
