"""The settings schema: one description of every setting of fill, export, render and batch.

Each :class:`Setting` says its name, type, unit, range, default, help text, group, and
what it replaces or conflicts with. Defaults are read from the library's own homes
(``FiberKind``, ``FitParams``, ``ContactParams``, ``pipeline.DEFAULT_COUNT``,
``sdf.DEFAULT_RESOLUTION``), never copied. Everything a front-end shows is made from it:

- :func:`add_arguments`: the ``fiberfill`` command's argparse options (``cli``);
- :func:`parser`: a parser of one command whose errors raise FiberfillError (the
  studio, batch);
- :func:`panel`: the studio's panel, sent to the page as JSON;
- :func:`argv`: a command line from ``{name: value}`` (a batch job, the studio's
  settings);
- :func:`blender_property`: the keywords of Blender's ``bpy.props`` for a setting;
- :data:`RECIPE_KIND_KEYS`: the keys of a recipe's ``[[kind]]``.

A setting's ``name`` is its argparse ``dest``, its batch TOML key, its studio field and
its long option with ``_`` for ``-``.

>>> from fiberfill import settings
>>> settings.SETTINGS["count"].flags
('-n', '--count')
>>> settings.default("count")
2048
>>> settings.argv({"count": 500, "no_overlap": True, "gap": -0.5})
['--count', '500', '--no-overlap', '--gap=-0.5']
>>> vars(settings.parser("fill").parse_args(["builtin:sphere", "-n", "10"]))["count"]
10
"""

from __future__ import annotations

import argparse
import functools
import math
import re
from collections.abc import Iterable, Mapping
from typing import Any

from .._util import FiberfillError

__all__ = [
    "Setting",
    "SETTINGS",
    "COMMANDS",
    "RECIPE_KIND_KEYS",
    "setting",
    "default",
    "for_command",
    "add_arguments",
    "parser",
    "values",
    "argv",
    "argv_of",
    "Parser",
    "formats_help",
    "panel",
    "blender_property",
    "check_given",
    "positive_int",
    "number",
    "seed_value",
]


from .setting import TYPES, Setting, number, positive_int, seed_value, size_value
from .table import ALL as _ALL
from .table import COUNTS as _COUNTS
from .table import GROUP_TITLES, RECIPE_KIND_KEYS, formats_help

#: Every setting by (command, name): ``preview`` is a file for ``fill`` and a switch for a
#: batch job.
_BY_COMMAND: dict[tuple[str, str], Setting] = {}
for _s in _ALL:
    for _c in _s.commands:
        _BY_COMMAND[(_c, _s.name)] = _s
del _s, _c

#: The settings of ``fill`` (and the export settings it shares with ``convert``) by name.
SETTINGS: dict[str, Setting] = {s.name: s for s in _ALL if "fill" in s.commands}
#: The commands the schema describes.
COMMANDS = ("fill", "convert", "render", "stats", "batch", "job")


def setting(name: str, command: str = "fill") -> Setting:
    """The setting ``name`` of ``command``."""
    try:
        return _BY_COMMAND[(command, name)]
    except KeyError:
        known = ", ".join(s.name for s in for_command(command))
        raise FiberfillError(f"{name!r} is not a {command} setting; they are: {known}") from None


def default(name: str, command: str = "fill"):
    """The default of setting ``name``, read from the library (None: decided by the others)."""
    return setting(name, command).default_value()


def for_command(command: str) -> list[Setting]:
    """The settings of ``command``, in their order."""
    return [s for s in _ALL if command in s.commands]


def _shown(value) -> str:
    if isinstance(value, list | tuple):
        return " ".join(_shown(v) for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def _help(s: Setting) -> str:
    text = s.help.replace("{formats}", formats_help()) if "{formats}" in s.help else s.help
    text = text.replace("%", "%%")
    if s.unit and s.unit not in ("fibers", "moves", "cells") and s.unit not in text:
        text += f", {s.unit}"
    value = s.default_value()
    if not (value is None or value is False or value == []) and "default" not in text:
        text += f" (default {_shown(value)})"
    return text


def add_arguments(target, command: str, groups: Iterable[str] | None = None) -> None:
    """Add ``command``'s options to an argparse parser (``target``), group by group.

    ``groups``: only these groups (default: all); a group named as the parser's own
    (``shape``, ``job``) adds to the parser itself.
    """
    made: dict[str, Any] = {}
    for s in for_command(command):
        if groups is not None and s.group not in groups:
            continue
        if s.group not in made:
            own = ("shape", "render", "stats", "batch")
            titled = s.group not in own and target.description is not None
            title = GROUP_TITLES.get(s.group, s.group)
            made[s.group] = target.add_argument_group(title) if titled else target
        _add(made[s.group], s)


def _add(g, s: Setting) -> None:
    kw: dict[str, Any] = {"help": _help(s), "dest": s.name}
    if not s.flags:
        kw.pop("dest")
        kw.update(nargs=s.nargs, default=s.parse_default)
        g.add_argument(s.name, **kw)
        return
    if s.type == "flag":
        g.add_argument(*s.flags, action="store_true", **kw)
        return
    if s.name == "output":
        kw["action"] = "append"
    kw["default"] = list(s.parse_default) if isinstance(s.parse_default, list) else s.parse_default
    if TYPES[s.type] is not None and s.type != "int":
        kw["type"] = TYPES[s.type]
    if s.type == "size":  # its errors name what is sized: "fiber radius 'normal:1' ..."
        kw["type"] = functools.partial(size_value, what=f"fiber {s.name}")
    if s.nargs is not None:
        kw["nargs"] = s.nargs
    if s.const is not None:
        kw["const"] = s.const
    if s.metavar is not None:
        kw["metavar"] = s.metavar
    if s.type == "choice":
        kw["choices"] = s.choice_values()
    g.add_argument(*s.flags, **kw)


class Parser(argparse.ArgumentParser):
    """argparse where a negative number in any notation (``-1e6``, ``-.5``) is a value, not
    an option: the base of every parser of fiberfill's settings."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


class _RaisingParser(Parser):
    """A Parser whose errors raise FiberfillError."""

    def error(self, message):
        raise FiberfillError(message)


_PARSERS: dict[str, argparse.ArgumentParser] = {}


def parser(command: str = "fill") -> argparse.ArgumentParser:
    """A parser of ``command``'s settings whose errors raise FiberfillError (built once)."""
    if command not in _PARSERS:
        p = _RaisingParser(prog=f"fiberfill {command}", add_help=False, description="")
        add_arguments(p, command)
        _PARSERS[command] = p
    return _PARSERS[command]


def values(command: str = "fill", given: Mapping | None = None, **more) -> argparse.Namespace:
    """The settings of ``command`` with those ``given`` (by name) and the rest at their parse
    defaults: what parsing a command line of just those settings gives, unchecked."""
    out = argparse.Namespace()
    for s in for_command(command):
        d = s.parse_default
        setattr(out, s.name, list(d) if isinstance(d, list) else d)
    for k, v in {**(given or {}), **more}.items():
        setting(k, command)
        setattr(out, k, v)
    return out


def _text(value, name) -> str:
    from ..sizes import Sizes

    if isinstance(value, Sizes) and value.text:  # a size distribution given as one
        return value.text
    if isinstance(value, bool):
        raise FiberfillError(f"{name} is {value!r}; give a number or a word, not true/false")
    if isinstance(value, float):
        if not math.isfinite(value):
            raise FiberfillError(f"{name} is {value!r}; give a finite number")
        return repr(value)  # round-trips exactly through float()
    if isinstance(value, int | str):
        return str(value)
    raise FiberfillError(f"{name} is {value!r}; give a number or a word")


def argv_of(name: str, value, command: str = "fill") -> list[str]:
    """The command-line arguments of one setting (a flag that is off: none)."""
    s = setting(name, command)
    if not s.flags:
        if not isinstance(value, str):
            raise FiberfillError(f"{name} is {value!r}; give a mesh file or builtin:NAME as text")
        return [value]
    if s.type == "flag":
        if value is True or value == "true":
            return [s.flag]
        if value is False or value is None or value in ("false", ""):
            return []
        raise FiberfillError(f"{name} is a switch; give true or false, not {value!r}")
    if value is None or value == "" or value == []:
        return []
    if s.nargs is not None or s.name == "output":
        parts = value.split() if isinstance(value, str) and s.nargs else value
        parts = parts if isinstance(parts, list | tuple) else [parts]
        if s.name == "output":
            return [a for p in parts for a in (s.flag, _text(p, name))]
        return [s.flag, *(_text(p, name) for p in parts)]
    if isinstance(value, list | tuple):
        raise FiberfillError(f"{name} takes one value, not a list ({value!r})")
    text = _text(value, name)
    # "=" where the value starts with "-", so that it is not read as an option.
    return [f"{s.flag}={text}"] if text.startswith("-") else [s.flag, text]


def argv(given: Mapping, command: str = "fill") -> list[str]:
    """A command line of ``command`` from ``{name: value}``, in the schema's order (so the
    same settings always make the same command), positional arguments first."""
    for name in given:
        setting(name, command)
    order = sorted(for_command(command), key=lambda s: bool(s.flags))
    out: list[str] = []
    for s in order:
        if s.name in given:
            out += argv_of(s.name, given[s.name], command)
    return out


def check_given(given: Mapping, command: str = "fill") -> None:
    """Refuse settings given together that replace or conflict with each other.

    ``given``: ``{name: value}``; None, False and "" are "not given".
    """
    on = [n for n, v in given.items() if v not in (None, False, "", [])]
    for name in on:
        s = setting(name, command)
        dropped = [setting(r, command).label for r in s.replaces if r in on]
        if dropped:
            what = "every part's fiber kinds" if name == "part_recipes" else "the fiber kinds"
            raise FiberfillError(f"{s.label} sets {what}; drop {', '.join(dropped)} or {s.label}")
    counts = [setting(n, command).flags[0] for n in _COUNTS if n in on]
    if len(counts) > 1:
        raise FiberfillError(f"give one of -n, --fill, --density; got {' and '.join(counts)}")
    rank = {s.name: i for i, s in enumerate(for_command(command))}
    for name in sorted(on, key=rank.get):
        s = setting(name, command)
        for other in s.conflicts:
            if other in on and other not in _COUNTS and rank[name] < rank[other]:
                a, b = s.label, setting(other, command).label
                if {name, other} & {"phi", "theta"}:
                    a, b = "--crimp PRESET", "--phi/--theta ranges"
                raise FiberfillError(f"give either {a} or {b}, not both")


def _panel_kind(s: Setting) -> str:
    if s.type == "flag":
        return "flag"
    if s.type == "choice":
        return "choice"
    if s.nargs in ("+", 2):
        return "numbers"
    if s.type in ("count", "int", "seed"):
        return "int"
    if s.type in ("number", "size"):  # a distribution's text form: CLI, batch and API
        return "number"
    return "text"


def panel() -> list[dict]:
    """The studio's fields, in the schema's order: JSON, so the page holds no default."""
    out = []
    for s in _ALL:
        if not s.studio or not ({"fill", "convert"} & set(s.commands)):
            continue
        out.append(
            {
                "dest": s.name,
                "flags": list(s.flags),
                "label": s.label,
                "help": _help(s).replace("%%", "%"),
                "kind": _panel_kind(s),
                "nargs": s.nargs,
                "metavar": s.metavar,
                "default": s.default_value(),
                "choices": list(s.choice_values()) if s.choices else None,
                "min": s.low if s.type in ("count", "int") else None,
                "low": s.low,
                "high": s.high,
                "unit": s.unit,
                "group": s.group,
                "replaces": list(s.replaces),
                "conflicts": list(s.conflicts),
                "slider": list(s.slider) if s.slider else None,
            }
        )
    return out


def blender_property(name: str, *, label: str | None = None) -> dict:
    """Keywords of ``bpy.props.{Int,Float,Bool}Property`` for setting ``name``: its label,
    description, default and range, from the schema (front-ends keep no copy)."""
    s = setting(name)
    out: dict[str, Any] = {
        "name": label or s.name.replace("_", " ").capitalize(),
        "description": _help(s).replace("%%", "%"),
    }
    value = s.default_value()
    if s.type == "flag":
        out["default"] = bool(value)
        return out
    if value is not None and not isinstance(value, list):
        out["default"] = value
    if s.low is not None:
        out["min"] = s.low
    if s.high is not None:
        out["max"] = s.high
    return out
