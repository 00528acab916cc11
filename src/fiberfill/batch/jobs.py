"""A JOBS.toml turned into jobs: the tables, the settings checked by fill's parser, sweeps
and draws, seeds, names, and the files each job reads (absolute, digested)."""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import settings
from .._toml import key_lines
from .._util import FiberfillError, read_regular

log = logging.getLogger(__name__)

#: Tables a JOBS.toml may hold.
TABLES = ("batch", "defaults", "job", "sweep", "vary")
#: Keys of a job that are the batch's own, not fill options.
BATCH_KEYS = ("name", "outputs", "preview")
#: The record of a job, in its folder.
RECORD = "job.json"
#: A failed job's command, error and traceback, in its folder.
ERROR = "error.txt"
#: Temporary folders of running jobs, under OUTDIR.
TMP = ".tmp"
#: The most jobs one batch expands to (a sweep of seeds "0..999999999" is refused).
MAX_JOBS = 1_000_000
#: The largest jobs file read (bytes); a JOBS.toml is a page or two.
MAX_JOBS_FILE_BYTES = 16 << 20
#: What the batch writes in OUTDIR itself (the index, in either format): no job's folder.
RESERVED = ("index.parquet", "index.csv", TMP)
_NAME_OK = re.compile(r"[^A-Za-z0-9._+-]")


def _reserved_name(name: str) -> str | None:
    """A message when job ``name`` would be one of the batch's own files, else None."""
    if name.casefold() in RESERVED:
        return (f"name is {name!r}; the batch writes {', '.join(RESERVED)} in its output "
                "folder itself, give the job another name")  # fmt: skip
    return None


class _ParseError(Exception):
    pass


def _options() -> dict:
    """The settings a job may have, by key: fill's (the schema's, less those the batch sets
    itself) and the job's own (name, outputs, preview)."""
    out = {s.name: s for s in settings.for_command("fill") if s.batch}
    return out | {s.name: s for s in settings.for_command("job")}


def _argv_of(key: str, value) -> list[str]:
    """The fill arguments for one setting."""
    try:
        return settings.argv_of(key, value)
    except FiberfillError as exc:
        raise _ParseError(str(exc)) from None


def _parse(argv: list[str]):
    try:
        return settings.parser("fill").parse_args(argv)
    except FiberfillError as exc:
        raise _ParseError(str(exc)) from None


def _check_setting(key, value, options):
    """Raise _ParseError unless fill's parser accepts ``key = value``."""
    if key in BATCH_KEYS:
        _check_batch_key(key, value)
        return
    if key not in options:
        known = ", ".join(sorted(options))
        raise _ParseError(f"unknown setting {key!r}; the settings are fill's options: {known}")
    argv = _argv_of(key, value)
    if options[key].flags:
        argv = ["builtin:blob", *argv]
    _parse(argv)


def _check_batch_key(key, value):
    if key == "name":
        if not isinstance(value, str) or not value or _NAME_OK.sub("_", value) != value:
            raise _ParseError(
                f"name is {value!r}; a job name is letters, digits and . _ + - "
                "(it names the job's folder)"
            )
        if value.startswith("."):
            raise _ParseError(f"name is {value!r}; a job name must not start with '.'")
        if _reserved_name(value):
            raise _ParseError(_reserved_name(value))
    elif key == "outputs":
        from .. import io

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
        argv = []
        for key, value in self.settings.items():
            if key not in BATCH_KEYS:
                argv += _argv_of(key, value)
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
        text = read_regular(path, "jobs file", MAX_JOBS_FILE_BYTES).decode("utf-8")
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
        lines = key_lines(doc, arrays=("job",))
        try:
            data = tomllib.loads(doc)
        except tomllib.TOMLDecodeError as exc:
            m = re.search(r"line (\d+)", str(exc))
            n = m.group(1) if m else (len(doc.splitlines()) if "end of document" in str(exc) else 0)
            where = f"{source}:{n}" if n else source
            raise FiberfillError(f"{where}: not valid TOML: {exc}") from None
    else:
        lines, data = {}, dict(doc)

    ex = _Expansion(lines, source, base)
    ex.check_tables(data)
    batch_seed = ex.batch_seed(data.get("batch", {}))
    defaults = ex.defaults(data.get("defaults", {}))
    sweep = ex.sweep(data.get("sweep", {}))
    vary = ex.vary(data.get("vary", {}), sweep)
    jobs = ex.jobs(data.get("job") or [{}], defaults, sweep, vary, batch_seed)
    ex.check_fills(jobs)
    return jobs


class _Expansion:
    """The steps of ``expand_jobs``, each table in turn; every error names its line."""

    def __init__(self, lines: dict, source: str, base):
        self.lines, self.source, self.base = lines, source, Path(base)
        self.options = _options()
        self.sweep_where: dict[str, tuple] = {}

    def fail(self, where: tuple, message: str):
        lines = self.lines
        n = lines.get(where) or lines.get(where[:-1] if len(where) > 1 else where)
        if n is None and where and where[0] == "job" and len(where) > 1:
            n = lines.get(where[:2])
        raise FiberfillError(f"{self.source}:{n}: {message}" if n else f"{self.source}: {message}")

    def setting(self, where, key, value):
        try:
            _check_setting(key, _size_file(key, value, self.base), self.options)
        except _ParseError as exc:
            self.fail(where, f"{key} = {_show(value)}: {exc}")

    def check_tables(self, data) -> None:
        for key in data:
            if key not in TABLES:
                self.fail((key,), f"unknown table or key {key!r}; a jobs file has: "
                          f"{', '.join(TABLES)}")  # fmt: skip
            if key == "job":
                if not isinstance(data[key], list) or not all(
                    isinstance(j, dict) for j in data[key]
                ):
                    self.fail((key,), "job must be tables written [[job]]")
            elif not isinstance(data[key], dict):
                self.fail((key,), f"{key} must be a table, written [{key}]")

    def batch_seed(self, table) -> int:
        for key in table:
            if key != "seed":
                self.fail(("batch", key), f"unknown key {key!r} in [batch]; it takes: seed")
        seed = table.get("seed", 0)
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            self.fail(("batch", "seed"),
                      f"seed = {_show(seed)}: the batch seed is a whole number >= 0")  # fmt: skip
        return seed

    def defaults(self, table) -> dict:
        defaults = {}
        for key, value in table.items():
            self.setting(("defaults", key), _norm(key), value)
            defaults[_norm(key)] = value
        return defaults

    def sweep(self, table) -> dict[str, list]:
        sweep: dict[str, list] = {}
        for key, values in table.items():
            where, k = ("sweep", key), _norm(key)
            if k == "seeds":
                k = "seed"
            self.sweep_where[k] = where
            if isinstance(values, str):
                try:
                    rng = _seed_range(values)
                except _ParseError as exc:
                    self.fail(where, f"{key} = {_show(values)}: {exc}")
                if rng is not None:
                    self.setting(where, k, rng[0])
                    self.setting(where, k, rng[-1])
                    sweep[k] = rng
                    continue
            if not isinstance(values, list) or not values:
                self.fail(where, f"{key} = {_show(values)}: a sweep is a non-empty list or a "
                          'range "A..B"')  # fmt: skip
            for v in values:
                self.setting(where, k, v)
            sweep[k] = values
        if "name" in sweep:
            self.fail(("sweep", "name"),
                      "name cannot be swept; job names follow from the swept values")  # fmt: skip
        return sweep

    def vary(self, table, sweep) -> dict[str, tuple[str, list]]:
        vary: dict[str, tuple[str, list]] = {}
        for key, spec in table.items():
            where, k = ("vary", key), _norm(key)
            if k in sweep:
                self.fail(where, f"{key} is both swept and varied; keep one")
            one = isinstance(spec, dict) and len(spec) == 1
            if not (one and next(iter(spec)) in ("uniform", "choice")):
                self.fail(where, f"{key} = {_show(spec)}: write {{uniform = [LOW, HIGH]}} "
                          "or {choice = [A, B, ...]}")  # fmt: skip
            kind, vals = next(iter(spec.items()))
            if not isinstance(vals, list) or not vals:
                self.fail(where, f"{key}: {kind} needs a non-empty list")
            if kind == "uniform":
                ok = len(vals) == 2 and all(
                    isinstance(v, int | float) and not isinstance(v, bool) for v in vals
                )
                if not ok or not vals[0] <= vals[1] or not all(math.isfinite(v) for v in vals):
                    self.fail(where, f"{key}: uniform takes [LOW, HIGH], two numbers with "
                              "LOW <= HIGH")  # fmt: skip
                integer = _takes_integers(self.options.get(k))
                vals = [int(vals[0]), int(vals[1])] if integer else [float(vals[0]),
                                                                     float(vals[1])]  # fmt: skip
                kind = "integers" if integer else "uniform"
            for v in vals:
                self.setting(where, k, v)
            vary[k] = (kind, vals)
        return vary

    def check_fills(self, jobs: list[Job]) -> None:
        """Every job through the fill's own checks (``workflow.check_fill_settings``), as
        ``fiberfill fill`` runs them before any work: a radius of -1 or a length of 0 is
        refused here, with its line, before any worker starts. Jobs that differ only in
        their seed (or name) are checked once."""
        from ..workflow import check_fill_settings, recipe_kinds

        seen, shapes = set(), {}
        for job in jobs:
            own = {k: v for k, v in job.settings.items() if k not in ("seed", *BATCH_KEYS)}
            key = json.dumps(own, sort_keys=True, default=str)
            if key in seen:
                continue
            seen.add(key)
            try:
                args = settings.parser("fill").parse_args([*job.argv(), "-q"])
                options = check_fill_settings(args, recipe_kinds(args))
                _check_grid(args, options, shapes)
            except FiberfillError as exc:
                line = f"{self.source}:{job.line}: " if job.line else f"{self.source}: "
                raise FiberfillError(f"{line}job {job.name!r}: {exc}") from None

    def count(self, raw_jobs, sweep) -> int:
        """The number of jobs the file makes, refused over ``MAX_JOBS`` before any is made."""
        total = 0
        for raw in raw_jobs:
            own = {_norm(k) for k in raw}
            total += math.prod(len(v) for k, v in sweep.items() if k not in own)
        if total > MAX_JOBS:
            largest = max(sweep, key=lambda k: len(sweep[k]))
            self.fail(self.sweep_where.get(largest, ("sweep",)),
                      f"the file makes {total} jobs; a batch runs at most {MAX_JOBS} "
                      "(split it into several batches)")  # fmt: skip
        return total

    def jobs(self, raw_jobs, defaults, sweep, vary, batch_seed) -> list[Job]:
        """Each [[job]] once for every combination of the swept values it does not set."""
        self.count(raw_jobs, sweep)
        jobs: list[Job] = []
        names: dict[str, int] = {}
        memo: dict = {}
        widths = {k: len(str(max(v, key=lambda x: len(str(x))))) for k, v in sweep.items()}
        for i, raw in enumerate(raw_jobs):
            own = {}
            for key, value in raw.items():
                k = _norm(key)
                self.setting(("job", i, key), k, value)
                own[k] = value
            line = self.lines.get(("job", i), 0)
            base_name = own.pop("name", None) or ("job" if len(raw_jobs) == 1 else f"job{i + 1}")
            merged = defaults | own
            # A setting the job gives itself is neither swept nor varied for it.
            keys = [k for k in sweep if k not in own]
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
                _draw(settings, own, vary, batch_seed, name)
                if _reserved_name(name):
                    self.fail(("job", i), _reserved_name(name))
                if name in names:
                    self.fail(("job", i), f"two jobs are named {name!r} (the other from line "
                              f"{names[name]}); give each job its own name")  # fmt: skip
                names[name] = line
                digests = _resolve_files(settings, self.base, memo)
                jobs.append(Job(name, _ordered(settings, self.options), line, digests))
        return jobs


def _check_grid(args, options, shapes: dict) -> None:
    """The grid cap of a job (``sdf.check_grid_nodes``): length = 1e30, or an unscaled
    mesh in millimetres beside 10-unit fibers, is refused at expansion, as ``fill`` refuses
    it before any grid. Each shape is read once (a mesh through the parsed-mesh cache), so a
    missing or broken mesh is refused here too."""
    from ..pipeline import fiber_kinds
    from ..sdf import check_grid_nodes
    from ..shapes import shape_from_spec

    key = (args.shape, args.scale_to)
    if key not in shapes:
        shapes[key] = shape_from_spec(args.shape, scale_to=args.scale_to)
    kinds = fiber_kinds(options["kinds"], crimp=options["crimp"], length=options["length"],
                        n_vertices=options["n_vertices"], radius=options["radius"])  # fmt: skip
    check_grid_nodes(shapes[key].bounds, args.resolution, max(k.length.max for k in kinds))


def _draw(settings, own, vary, batch_seed, name) -> None:
    """The [vary] draws of job ``name`` (those it does not set itself), and its seed when
    nothing gave one, from the batch seed and the name: the same job draws the same."""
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
INPUT_FILES = tuple(s.name for s in settings.for_command("fill") if s.type == "file")
SIZE_SETTINGS = tuple(s.name for s in settings.for_command("fill") if s.type == "size")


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
    for key in SIZE_SETTINGS:  # a table:FILE.csv size reads a file too
        value = _size_file(key, settings.get(key), base)
        if isinstance(value, str) and value.startswith("table:"):
            settings[key] = value
            digests[key] = _file_digest(Path(value[len("table:") :]), memo)
    return digests


def _size_file(key: str, value, base: Path):
    """A size setting's ``table:FILE`` with FILE made absolute from ``base``; any other
    value as it is."""
    name, _, rest = value.partition(":") if isinstance(value, str) else ("", "", "")
    if key not in SIZE_SETTINGS or name.strip().lower() != "table" or not rest.strip():
        return value
    return f"table:{_input_path(rest.strip(), base)}"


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


def _takes_integers(setting) -> bool:
    """Whether the setting is a whole number (fill's parser refuses "0.5")."""
    return setting is not None and setting.type in ("count", "int", "seed")


def _show(value) -> str:
    text = json.dumps(value) if not isinstance(value, range) else f"{value[0]}..{value[-1]}"
    return text if len(text) <= 60 else text[:57] + "..."


# --- running one job (on a worker) ------------------------------------------------------
