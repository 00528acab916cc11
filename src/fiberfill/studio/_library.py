"""The studio's one window onto the library's settings: the schema and its translation.

Everything the panel shows (options, labels, help, defaults, ranges, choices) is read from
``fiberfill.settings``, the schema the command line is made from too, so the panel and the
command line cannot drift apart. Values are checked by the schema's ``fill`` parser and
turned into ``fill``'s keywords by ``workflow.fill_kwargs``, as a command line is.
``tests/test_studio_server.py`` checks that the studio's aggregate and the one ``fiberfill
fill`` writes from the studio's command line are the same bit for bit.
"""

from __future__ import annotations

import argparse
import math
import shlex
import tomllib
from importlib import resources

from .. import settings, workflow
from .._util import FiberfillError

__all__ = [
    "LIMITS",
    "RequestTooLarge",
    "load_json",
    "fill_parser",
    "schema",
    "settings_argv",
    "parse_settings",
    "fill_inputs",
    "mixture_toml",
    "command_line",
]

#: What one request may ask for; beyond it the page shows the message and nothing runs.
LIMITS = {
    "fibers": 200_000,
    "vertices_total": 6_400_000,
    "vertices": 256,
    "resolution": 256,
    "schedule": 8,
    "max_moves": 20_000,
    "upload_bytes": 64 * 2**20,
    "render_pixels": 1280 * 960,
    "render_samples": 256,
    "clients": 32,
    "http_jobs": 8,
    "kinds": 16,
    "json_bytes": 2**20,
    "json_depth": 64,
}


class RequestTooLarge(FiberfillError):
    """A request body over ``LIMITS["json_bytes"]`` (HTTP 413)."""

    status = 413


def load_json(data: bytes | str):
    """A page's JSON message, refused over ``LIMITS["json_bytes"]`` bytes or nested deeper
    than ``LIMITS["json_depth"]`` (checked before parsing: Python's parser recurses)."""
    import json
    import re

    import numpy as np

    raw = data.encode() if isinstance(data, str) else bytes(data)
    if len(raw) > LIMITS["json_bytes"]:
        raise RequestTooLarge(
            f"request of {len(raw)} bytes; the studio takes {LIMITS['json_bytes']}"
        )
    bare = np.frombuffer(re.sub(rb'"(?:[^"\\]|\\.)*"', b'""', raw), np.uint8)
    step = np.isin(bare, (ord("["), ord("{"))).astype(np.int32)
    step -= np.isin(bare, (ord("]"), ord("}")))
    depth = int(np.cumsum(step).max(initial=0))
    if depth > LIMITS["json_depth"]:
        raise FiberfillError(
            f"request is nested {depth} deep; the studio takes at most {LIMITS['json_depth']}"
        )
    try:
        return json.loads(raw or b"{}")
    except (ValueError, UnicodeDecodeError, RecursionError):
        raise FiberfillError("request is not JSON") from None


def fill_parser() -> argparse.ArgumentParser:
    """The schema's ``fill`` parser, whose errors raise FiberfillError."""
    return settings.parser("fill")


def _shown() -> list[str]:
    """The settings the panel shows (the schema's ``studio``), in its order."""
    return [f["dest"] for f in settings.panel()]


def _recipe_table(name: str) -> dict:
    text = (resources.files("fiberfill") / "recipes" / f"{name}.toml").read_text("utf-8")
    return tomllib.loads(text)


def schema() -> dict:
    """What the page needs to draw the panel: fields, presets, recipes, shapes, formats."""
    from .. import io
    from ..beyond.mixture import recipe_names
    from ..crimp import PRESETS
    from ..render import LOOKS, look
    from ..shapes import BUILTINS

    return {
        "fields": settings.panel(),
        "kind_defaults": {
            n: settings.default(n) for n in ("crimp", "length", "radius", "vertices")
        },
        "presets": {k: v.as_dict() | {"look": v.look} for k, v in PRESETS.items()},
        "recipes": {n: _recipe_table(n) for n in recipe_names()},
        "builtins": sorted(BUILTINS),
        "formats": dict(io.FORMATS),
        "looks": list(LOOKS),
        # fiberfill render's defaults: its look, and each look's samples
        "render": {
            "look": settings.default("look", "render"),
            "samples": {n: look(n).samples for n in LOOKS},
        },  # fmt: skip
        "limits": LIMITS,
    }


def settings_argv(values: dict) -> list[str]:
    """``fill`` options (no shape) from the panel's ``{dest: value}``; empty values are left out.

    Values are the text the person typed (or numbers): the parser checks them, with the
    command line's own messages.
    """
    if not isinstance(values, dict):
        raise FiberfillError("settings must be an object of {option: value}")
    shown = _shown()
    for dest in values:
        if dest not in shown:
            raise FiberfillError(f"setting {dest!r} is not a fill option the studio shows")
    return settings.argv(values)


def parse_settings(argv: list[str], shape_spec: str = "builtin:blob") -> argparse.Namespace:
    """Parse ``fill`` options as the command line does; errors are FiberfillError lines."""
    args = fill_parser().parse_args([shape_spec, *argv])
    checks = (
        ("count", args.count, LIMITS["fibers"], "fibers"),
        ("vertices", args.vertices, LIMITS["vertices"], "vertices per fiber"),
        ("resolution", args.resolution, LIMITS["resolution"], "grid cells on the longest side"),
        ("max_moves", args.max_moves, LIMITS["max_moves"], "moves per fiber"),
    )
    for _, value, limit, what in checks:
        if value is not None and value > limit:
            raise FiberfillError(f"{value} {what} asked for; the studio takes at most {limit}")
    if args.schedule is not None and len(args.schedule) > LIMITS["schedule"]:
        raise FiberfillError(
            f"--schedule has {len(args.schedule)} steps; the studio takes at most "
            f"{LIMITS['schedule']}"
        )
    return args


def mixture_toml(mixture: dict) -> str:
    """A recipe TOML (``mixture.parse_recipe`` reads it) from ``{name, description, kind: [...]}``.

    Only the keys a recipe has and only numbers, text, lists and small tables are written,
    so nothing the page sends can become anything but a recipe.
    """
    if not isinstance(mixture, dict) or not isinstance(mixture.get("kind"), list):
        raise FiberfillError("a mixture is {name, description, kind: [kinds]}")
    if not 1 <= len(mixture["kind"]) <= LIMITS["kinds"]:
        raise FiberfillError(
            f"a mixture has {len(mixture['kind'])} kinds; it needs 1 to {LIMITS['kinds']}"
        )

    def value(v, depth=0):
        if isinstance(v, bool):
            raise FiberfillError(f"recipe value {v!r} is not a number or text")
        if isinstance(v, int | float):
            if not math.isfinite(v):
                raise FiberfillError(f"recipe value {v!r} is not a finite number")
            return repr(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", " ") + '"'
        if isinstance(v, list) and depth <= 1 and len(v) <= 4:
            return "[" + ", ".join(value(x, 1) for x in v) + "]"
        if isinstance(v, dict) and depth == 0 and len(v) <= 4:
            return "{ " + ", ".join(f"{_key(k)} = {value(x, 1)}" for k, x in v.items()) + " }"
        raise FiberfillError(f"recipe value {v!r} is not a number, text, list or small table")

    lines = [
        f"name = {value(str(mixture.get('name') or 'studio-mixture'))}",
        f"description = {value(str(mixture.get('description') or 'made in fiberfill studio'))}",
    ]
    for kind in mixture["kind"]:
        if not isinstance(kind, dict):
            raise FiberfillError(f"a mixture kind is a table of keys, got {kind!r}")
        lines += ["", "[[kind]]"] + [f"{_key(k)} = {value(v)}" for k, v in kind.items()]
    return "\n".join(lines) + "\n"


def _key(k) -> str:
    if not (isinstance(k, str) and k.replace("_", "").replace("-", "").isalnum() and len(k) < 32):
        raise FiberfillError(f"recipe key {k!r} is not a plain name")
    return k


def recipe_kinds(args, mixture_text: str | None):
    """The fiber kinds: a custom mixture's, a shipped recipe's, or None (one kind)."""
    from ..beyond.mixture import parse_recipe, recipe_names

    if mixture_text is not None:
        return parse_recipe(mixture_text, source="studio mixture").kinds
    if args.recipe is None:
        return None
    if args.recipe not in recipe_names():
        raise FiberfillError(
            f"recipe {args.recipe!r} is not a shipped recipe; the studio takes "
            f"{', '.join(recipe_names())} or a mixture made in the page"
        )
    name = args.recipe
    text = (resources.files("fiberfill") / "recipes" / f"{name}.toml").read_text("utf-8")
    return parse_recipe(text, source=f"{name}.toml", default_name=name).kinds


def fill_inputs(args: argparse.Namespace, kinds=None) -> dict:
    """``pipeline.fill`` keyword arguments (all but the shape) from parsed ``fill`` options:
    the command line's own translation (``workflow.fill_kwargs``), so the page, the command
    line and the library's defaults cannot drift apart."""
    return workflow.fill_kwargs(args, kinds)


def export_options(suffix: str, args: argparse.Namespace, shape) -> dict:
    """The writer options of ``fill -o NAME.suffix`` (the CLI's own function)."""
    import copy

    from .. import io

    checked = copy.copy(args)
    checked.tubes = args.tubes and suffix in io.TUBE_SUFFIXES
    if suffix not in io.VOXEL_SUFFIXES:  # the voxel options apply to voxel images only
        checked.voxel_size, checked.voxel_shape = None, False
    workflow.check_outputs([f"out{suffix}"], checked)  # also resolves --units into checked
    checked.tubes = args.tubes
    return workflow.export_options(f"out{suffix}", checked, shape)


def command_line(shape_spec: str, argv: list[str], recipe_file: str | None = None) -> str:
    """The ``fiberfill fill`` command that writes the same aggregate."""
    extra = ["--recipe", recipe_file] if recipe_file else []
    return shlex.join(["fiberfill", "fill", shape_spec, *argv, *extra])


def fill_kinds(kwargs):
    """The fiber kinds a fill of these keywords uses (the library's defaults included)."""
    from ..pipeline import fiber_kinds

    return fiber_kinds(kwargs["kinds"], crimp=kwargs["crimp"], length=kwargs["length"],
                       n_vertices=kwargs["n_vertices"], radius=kwargs["radius"])  # fmt: skip
