"""The studio's one window onto the library's settings: the ``fill`` parser and its translation.

Everything the panel shows (options, labels, help, defaults, choices) is read here from
``fiberfill fill``'s argparse parser, so the panel and the command line cannot drift apart.
The defaults live in the library and the translation of parsed options into ``fill``'s
keywords is the CLI's ``fill_kwargs``. ``tests/test_studio_server.py`` checks that the
studio's aggregate and the one ``fiberfill fill`` writes from the studio's command line are
the same bit for bit.
"""

from __future__ import annotations

import argparse
import functools
import math
import shlex
import tomllib
from importlib import resources

from .. import cli
from .._util import FiberfillError

__all__ = [
    "LIMITS",
    "PANEL",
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
}

#: The ``fill`` options the panel shows, by group, in the parser's own order. The rest
#: (outputs, preview, threads, JSON, quiet, strict, cache) have no meaning in a browser.
PANEL = {
    "fibers": ("count", "length", "crimp", "phi", "theta", "vertices", "radius", "recipe"),
    "count and contact": ("fill", "density", "no_overlap", "gap", "fuzz"),
    "adjustment": ("schedule", "step", "rot_step", "max_moves", "margin", "misfit", "seed"),
    "shape and grid": ("scale_to", "resolution", "sdf"),
    "export": (
        "tubes",
        "tube_sides",
        "no_caps",
        "with_shape",
        "up_axis",
        "meters_per_unit",
        "voxel_size",
        "voxel_shape",
    ),
}


@functools.cache
def fill_parser() -> argparse.ArgumentParser:
    """``fiberfill fill``'s parser, whose errors raise FiberfillError instead of exiting.

    Built once: parsing does not change a parser, so every request shares it.
    """
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    fill = sub.choices["fill"]

    def error(message):
        raise FiberfillError(message)

    fill.error = error
    return fill


#: The values the parser leaves to the library, that the panel pre-fills.
_LIBRARY_DEFAULTS = {
    k: v
    for k, v in cli.option_defaults().items()
    if k in ("vertices", "gap", "resolution", "schedule", "max_moves", "misfit")
}


def _actions(parser) -> dict[str, argparse.Action]:
    return {a.dest: a for a in parser._actions if a.option_strings}


def _field(action: argparse.Action, group: str) -> dict:
    if isinstance(action, argparse._StoreTrueAction):
        kind = "flag"
    elif action.choices:
        kind = "choice"
    elif action.nargs in ("+", 2):
        kind = "numbers"
    elif action.type in (int, cli._positive_int):
        kind = "int"
    elif action.type is cli._number:
        kind = "number"
    else:
        kind = "text"
    default = action.default
    if default is argparse.SUPPRESS:
        default = None
    if default is None:  # the parser leaves it to the library: show the library's value
        default = _LIBRARY_DEFAULTS.get(action.dest)
    return {
        "dest": action.dest,
        "flags": list(action.option_strings),
        "label": "/".join(action.option_strings),
        "help": (action.help or "").replace("%%", "%"),
        "kind": kind,
        "nargs": action.nargs,
        "metavar": action.metavar,
        "default": default,
        "choices": list(action.choices) if action.choices else None,
        "min": 1 if action.type is cli._positive_int else None,
        "group": group,
    }


def _recipe_table(name: str) -> dict:
    text = (resources.files("fiberfill") / "recipes" / f"{name}.toml").read_text("utf-8")
    return tomllib.loads(text)


def schema() -> dict:
    """What the page needs to draw the panel: fields, presets, recipes, shapes, formats."""
    from .. import io
    from ..crimp import PRESETS
    from ..mixture import recipe_names
    from ..shapes import BUILTINS

    actions = _actions(fill_parser())
    fields = [_field(actions[d], g) for g, dests in PANEL.items() for d in dests]
    return {
        "fields": fields,
        "presets": {k: v.as_dict() | {"look": v.look} for k, v in PRESETS.items()},
        "recipes": {n: _recipe_table(n) for n in recipe_names()},
        "builtins": sorted(BUILTINS),
        "formats": dict(io.FORMATS),
        "limits": LIMITS,
    }


def _text(value) -> str:
    if isinstance(value, bool):
        raise FiberfillError(f"{value!r} is not a number")
    if isinstance(value, float) and not math.isfinite(value):
        raise FiberfillError(f"{value!r} is not a finite number")
    if not isinstance(value, str | int | float):
        raise FiberfillError(f"setting value {value!r} is neither a number nor text")
    return str(value)


def settings_argv(values: dict) -> list[str]:
    """``fill`` options (no shape) from the panel's ``{dest: value}``; empty values are left out.

    Values are the text the person typed (or numbers): the parser checks them, with the
    command line's own messages.
    """
    if not isinstance(values, dict):
        raise FiberfillError("settings must be an object of {option: value}")
    actions = _actions(fill_parser())
    shown = [d for dests in PANEL.values() for d in dests]
    for dest in values:
        if dest not in shown:
            raise FiberfillError(f"setting {dest!r} is not a fill option the studio shows")
    argv: list[str] = []
    for dest in (d for d in shown if d in values):  # the panel's order: a stable command
        value = values[dest]
        action = actions[dest]
        flag = action.option_strings[-1]
        if isinstance(action, argparse._StoreTrueAction):
            if value not in (True, False, None, "", "true", "false"):
                raise FiberfillError(f"{flag} is {value!r}; it is on (true) or off (false)")
            if value in (True, "true"):
                argv.append(flag)
            continue
        if value is None or value == "" or value == []:
            continue
        if action.nargs in ("+", 2):
            parts = value.split() if isinstance(value, str) else value
            if not isinstance(parts, list):
                parts = [parts]
            argv += [flag, *(_text(p) for p in parts)]
        else:
            argv += [flag, _text(value)]
    return argv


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
    from ..mixture import parse_recipe, recipe_names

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
    the CLI's own translation (``cli.fill_kwargs``), so the page, the command line and the
    library's defaults cannot drift apart."""
    return cli.fill_kwargs(args, kinds)


def export_options(suffix: str, args: argparse.Namespace, shape) -> dict:
    """The writer options of ``fill -o NAME.suffix`` (the CLI's own function)."""
    import copy

    from .. import io

    checked = copy.copy(args)
    checked.tubes = args.tubes and suffix in io.TUBE_SUFFIXES
    if suffix not in io.VOXEL_SUFFIXES:  # the voxel options apply to voxel images only
        checked.voxel_size, checked.voxel_shape = None, False
    cli._check_outputs([f"out{suffix}"], checked)  # also resolves --units into checked
    checked.tubes = args.tubes
    return cli._export_options(f"out{suffix}", checked, shape)


def command_line(shape_spec: str, argv: list[str], recipe_file: str | None = None) -> str:
    """The ``fiberfill fill`` command that writes the same aggregate."""
    extra = ["--recipe", recipe_file] if recipe_file else []
    return shlex.join(["fiberfill", "fill", shape_spec, *argv, *extra])
