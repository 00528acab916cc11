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
import math
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from ._util import FiberfillError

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
    "panel",
    "blender_property",
    "check_given",
    "positive_int",
    "number",
    "seed_value",
]


# --- value types: one line per error, as the command line prints them -------------------


def positive_int(text) -> int:
    """A whole number > 0 (argparse ``type``)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{value} must be > 0")
    return value


def seed_value(text) -> int:
    """A seed: a whole number in [0, 2^128) (argparse ``type``)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 0 <= value < 2**128:
        raise argparse.ArgumentTypeError(f"{value} must be in [0, 2^128)")
    return value


def number(text) -> float:
    """A finite number (argparse ``type``)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


_TYPES: dict[str, Callable | None] = {
    "count": positive_int,
    "int": int,
    "seed": seed_value,
    "number": number,
    "numbers": number,
    "text": None,
    "file": None,
    "output": None,
    "choice": None,
    "flag": None,
}


@dataclass(frozen=True)
class Setting:
    """One setting.

    Attributes
    ----------
    name : str
        The key: argparse dest, batch TOML key, studio field.
    flags : tuple of str
        Its options (``("-n", "--count")``); empty for a positional argument.
    type : str
        ``count`` (whole > 0), ``int``, ``seed``, ``number``, ``numbers`` (several),
        ``text``, ``file`` (an input file), ``output`` (a file written), ``choice``,
        ``flag`` (on or off).
    help : str
        What it does, without its default (which :func:`add_arguments` adds).
    group : str
        The group it is shown in (the CLI's help, the studio's panel).
    commands : tuple of str
        The commands that take it: ``fill``, ``convert``, ``render``, ``batch``, ``job``.
    unit : str
        ``shape units``, ``degrees``, ``fibers``, ...; "" for none.
    low, high : float or None
        Its range, inclusive; None for open.
    default : value, callable or None
        The value used when it is not given; a callable reads the library's own default.
        None: the library decides from the other settings (the help says how).
    parse_default
        What argparse stores when the option is absent (None: "not given" reaches the
        library, which applies ``default``).
    nargs, metavar, choices
        As argparse's; ``choices`` may be a callable (read when the parser is built).
    replaces : tuple of str
        Settings this one sets itself: giving both is an error.
    conflicts : tuple of str
        Settings that cannot be given with it.
    studio : bool
        Shown in the studio's panel.
    batch : bool
        A key of a batch job.
    """

    name: str
    flags: tuple[str, ...]
    type: str
    help: str
    group: str
    commands: tuple[str, ...] = ("fill",)
    unit: str = ""
    low: float | None = None
    high: float | None = None
    default: Any = None
    parse_default: Any = None
    nargs: int | str | None = None
    metavar: str | tuple | None = None
    choices: tuple | Callable | None = None
    replaces: tuple[str, ...] = ()
    conflicts: tuple[str, ...] = ()
    studio: bool = False
    batch: bool = True

    @property
    def flag(self) -> str:
        """The option written in a command line: the long one."""
        return self.flags[-1] if self.flags else self.name

    @property
    def label(self) -> str:
        return "/".join(self.flags) if self.flags else self.name

    def default_value(self):
        """The default, read from the library."""
        if self.parse_default is not None:
            return self.parse_default
        return self.default() if callable(self.default) else self.default

    def choice_values(self) -> tuple | None:
        return tuple(self.choices()) if callable(self.choices) else self.choices


# --- the library's defaults, read where they live ----------------------------------------


def _kind_field(name):
    def read():
        from .crimp import FiberKind

        value = getattr(FiberKind(), name)
        if name == "length":
            return value.a
        if name == "crimp":
            return value.name
        return value

    return read


def _dataclass_default(module, cls, name):
    def read():
        import importlib

        owner = getattr(importlib.import_module(f"fiberfill.{module}"), cls)
        value = owner.__dataclass_fields__[name].default
        return list(value) if isinstance(value, tuple) else value

    return read


def _constant(module, name):
    def read():
        import importlib

        return getattr(importlib.import_module(f"fiberfill.{module}"), name)

    return read


def _presets():
    from .crimp import PRESETS

    return tuple(PRESETS)


def _misfits():
    from .fit import MISFIT_POLICIES

    return MISFIT_POLICIES


def _sdf_methods():
    from .sdf import METHODS

    return METHODS


def _measure_levels():
    from .measure import MEASURE_LEVELS

    return MEASURE_LEVELS


def _units():
    from .units import UNITS

    return tuple(UNITS)


def _formats_help() -> str:
    from . import io

    return ", ".join(sorted(io.WRITERS)) + (
        " (.xml: Mitsuba, also writes NAME_curves.txt; .npy/.tif: voxel images, also NAME.json)"
    )


_KIND = ("crimp", "phi", "theta", "length", "radius", "vertices")
_COUNTS = ("count", "fill", "density")
F, FC, R = ("fill",), ("fill", "convert"), ("render",)

# fmt: off
_ALL = [
    # fill: the shape
    Setting("shape", (), "text", "mesh file or builtin:NAME", "shape",
            parse_default="builtin:blob", nargs="?", studio=False),
    # fill: fibers
    Setting("count", ("-n", "--count"), "count", "number of fibers", "fibers", unit="fibers",
            low=1, default=_constant("pipeline", "DEFAULT_COUNT"), conflicts=("fill", "density"),
            studio=True),
    Setting("length", ("--length",), "numbers", "fiber length, or MIN MAX for lengths drawn "
            "uniformly", "fibers", unit="shape units", low=0, default=_kind_field("length"),
            nargs="+", metavar="L", studio=True),
    Setting("crimp", ("--crimp",), "text", "crimp preset (see `presets`)", "fibers",
            default=_kind_field("crimp"), conflicts=("phi", "theta"), studio=True),
    Setting("phi", ("--phi",), "numbers", "twist range (torsion): each joint's bending plane "
            "turns by an angle drawn from [MIN, MAX]", "fibers", unit="degrees", nargs=2,
            metavar=("MIN", "MAX"), conflicts=("crimp",), studio=True),
    Setting("theta", ("--theta",), "numbers", "bend range (curvature): each joint bends by an "
            "angle drawn from [MIN, MAX]", "fibers", unit="degrees", nargs=2,
            metavar=("MIN", "MAX"), conflicts=("crimp",), studio=True),
    Setting("vertices", ("--vertices",), "count", "vertices per fiber", "fibers", low=3,
            default=_kind_field("n_vertices"), studio=True),
    Setting("radius", ("--radius",), "number", "fiber radius for export, render and --no-overlap",
            "fibers", unit="shape units", low=0, default=_kind_field("radius"), studio=True),
    Setting("recipe", ("--recipe",), "file", "a mixture of fiber kinds: a TOML recipe file or a "
            "shipped recipe name (see `fiberfill recipes`); replaces the crimp, length, vertex "
            "and radius options", "fibers", replaces=_KIND, studio=True),
    # fill: contact and count
    Setting("no_overlap", ("--no-overlap",), "flag", "move fibers until no two are closer than "
            "the sum of their radii (+ --gap)", "contact and count", studio=True),
    Setting("gap", ("--gap",), "number", "extra clearance for --no-overlap", "contact and count",
            unit="shape units", low=0,
            default=_dataclass_default("contact", "ContactParams", "gap"), studio=True),
    Setting("fill", ("--fill",), "number", "choose the count so that fiber volume (length x pi "
            "r^2) is this share of the shape's volume (replaces -n)", "contact and count",
            unit="volume fraction", low=0, high=1, metavar="FRACTION",
            conflicts=("count", "density"), studio=True),
    Setting("density", ("--density",), "number", "choose the count: N fibers per unit volume",
            "contact and count", unit="fibers per unit volume", low=0, metavar="N",
            conflicts=("count", "fill"), studio=True),
    Setting("strict", ("--strict",), "flag", "exit with code 3, writing no output, when the "
            "--fill fraction cannot be reached without overlap", "contact and count"),
    Setting("fuzz", ("--fuzz",), "numbers", "let this share of the fibers stick out of the "
            "surface by up to DEPTH", "contact and count", nargs=2, metavar=("SHARE", "DEPTH"),
            studio=True),
    # fill: shape and grid
    Setting("scale_to", ("--scale-to",), "number", "rescale the mesh so its largest side is S",
            "shape and grid", unit="shape units", low=0, studio=True),
    Setting("resolution", ("--resolution",), "count", "grid cells on the longest side", "shape "
            "and grid", unit="cells", low=8, default=_constant("sdf", "DEFAULT_RESOLUTION"),
            studio=True),
    Setting("sdf", ("--sdf",), "choice", "mesh signed distance: exact (default for meshes) or "
            "the paper's nearest-vertex formula (always used for point clouds)", "shape and grid",
            choices=_sdf_methods, studio=True),
    Setting("no_cache", ("--no-cache",), "flag", "parse the mesh file and build its grid "
            "afresh; cache neither", "shape and grid"),
    # fill: adjustment
    Setting("step", ("--step",), "number", "translation step (default: one fiber segment)",
            "adjustment", unit="shape units", low=0, studio=True),
    Setting("rot_step", ("--rot-step",), "number", "rotation step (default: step / (l/2) rad)",
            "adjustment", unit="degrees", low=0, studio=True),
    Setting("schedule", ("--schedule",), "numbers", "step multipliers, coarse to fine "
            "(`--schedule 1` is the paper's single-step search)", "adjustment",
            default=_dataclass_default("fit", "FitParams", "schedule"), nargs="+", metavar="K",
            studio=True),
    Setting("max_moves", ("--max-moves",), "count", "move cap per fiber", "adjustment",
            unit="moves", low=1, default=_dataclass_default("fit", "FitParams", "max_moves"),
            studio=True),
    Setting("margin", ("--margin",), "number", "inside margin (default: the fiber radius)",
            "adjustment", unit="shape units", studio=True),
    Setting("misfit", ("--misfit",), "choice", "fibers that cannot fit: re-place them, keep "
            "them (paper) or drop them", "adjustment", choices=_misfits,
            default=_dataclass_default("fit", "FitParams", "misfit"), studio=True),
    Setting("seed", ("--seed",), "seed", "random seed (default: drawn and reported)", "adjustment",
            low=0, studio=True),
    # fill: output
    Setting("output", ("-o", "--output"), "output", "output file (repeatable); the suffix picks "
            "the format: {formats}; all are written, or none (an existing file stays as it was)",
            "output", parse_default=[], batch=False),
    Setting("preview", ("--preview",), "output", "also draw a fast line preview (.png/.jpg)",
            "output", metavar="PNG", batch=False),
    Setting("preview_view", ("--preview-view",), "text", "preview view", "output",
            parse_default="front"),
    Setting("threads", ("--threads",), "count", "worker threads (default: all cores)", "output",
            low=1),
    Setting("measures", ("--measures",), "choice", "fast: sized to cost about what the fill "
            "does, with their errors; full: by exact distance on up to 262k vertices; none",
            "output", choices=_measure_levels, parse_default="fast"),
    Setting("json", ("--json",), "flag", "print the measures as JSON", "output", batch=False),
    Setting("quiet", ("-q", "--quiet"), "flag", "print nothing but errors", "output",
            commands=FC, batch=False),
    # export (fill and convert)
    Setting("tubes", ("--tubes",), "flag", "write .obj/.ply/.glb/.gltf as triangle meshes of "
            "thin cylinders, not lines", "export", commands=FC, studio=True),
    Setting("tube_sides", ("--tube-sides",), "count", "sides of each tube (at least 3)", "export",
            commands=FC, low=3, parse_default=6, metavar="N", studio=True),
    Setting("no_caps", ("--no-caps",), "flag", "leave the tube ends open", "export", commands=FC,
            studio=True),
    Setting("with_shape", ("--with-shape",), "flag", "USD: add the shape's mesh as a second prim",
            "export", commands=FC, studio=True),
    Setting("up_axis", ("--up-axis",), "choice", "USD up axis", "export", commands=FC,
            choices=("Y", "Z"), parse_default="Y", studio=True),
    Setting("units", ("--units",), "choice", "the shape's length unit, written to USD's "
            "metersPerUnit, glTF's metres and the Alembic transform's scale (a 50-unit shape is "
            "50 cm in cm)", "export", commands=FC, choices=_units,
            default=_constant("units", "DEFAULT_UNITS"), conflicts=("meters_per_unit",)),
    Setting("meters_per_unit", ("--meters-per-unit",), "number", "the same as a number: metres "
            "per shape unit (--units cm is 0.01)", "export", commands=FC, unit="m", low=0,
            metavar="M", conflicts=("units",), studio=True),
    Setting("voxel_size", ("--voxel-size",), "number", ".npy/.tif voxel images: voxel edge "
            "(default: a fifth of the smallest fiber radius)", "export", commands=FC,
            unit="shape units", low=0, metavar="H", studio=True),
    Setting("voxel_shape", ("--voxel-shape",), "flag", ".npy/.tif voxel images: label the "
            "shape's inside 2 (fibers 1, outside 0)", "export", commands=FC, studio=True),
    # fill: density in space
    Setting("profile", ("--profile",), "text", "relative density by depth below the surface, "
            'piecewise linear: "0:0.2,5:1" is a fluffy shell over a dense core (depths in shape '
            "units)", "density in space", metavar="D:W,...", conflicts=("density_volume",)),
    Setting("density_volume", ("--density-volume",), "file", "relative density from a 3D "
            'volume: .npy with FILE.json of bounds ({"bounds": [[x0,y0,z0],[x1,y1,z1]]}), or a '
            "3D .tif (bounds: its .json or the shape's box)", "density in space", metavar="FILE",
            conflicts=("profile",)),
    Setting("part_recipes", ("--part-recipes",), "text", "a mesh of several closed parts: fill "
            "each with its own recipe (names or TOML files), largest part first", "density in "
            "space", metavar="R1,R2,...", replaces=("recipe",) + _KIND),
    Setting("profile_plot", ("--profile-plot",), "output", "with --profile: plot the density by "
            "depth reached against the one asked", "density in space", metavar="PNG"),
    # render: the camera and the fibers
    Setting("view", ("--view",), "text", "front, back, left, right, top, bottom, iso, or a "
            "direction x,y,z from the object to the camera (default: the look's)", "render",
            commands=R),
    Setting("up", ("--up",), "choice", "up axis", "render", commands=R, choices=("x", "y", "z"),
            parse_default="y"),
    Setting("width", ("--width",), "count", "image width", "render", commands=R, unit="pixels",
            low=1, parse_default=800),
    Setting("height", ("--height",), "count", "image height", "render", commands=R, unit="pixels",
            low=1, parse_default=600),
    Setting("samples", ("--samples",), "count", "samples per pixel (default: the look's)",
            "render", commands=R, low=1),
    Setting("material", ("--material",), "choice", "fiber material (default: the look's)",
            "render", commands=R, choices=("hair", "diffuse")),
    Setting("color", ("--color",), "numbers", "fiber colour, linear RGB in [0, 1]", "render",
            commands=R, low=0, high=1, nargs=3, metavar=("R", "G", "B")),
    Setting("radius", ("--radius",), "number", "fiber radius (default: the aggregate's)", "render",
            commands=R, unit="shape units", low=0),
    Setting("ghost", ("--ghost",), "flag", "show the shape as a faint ghost", "render",
            commands=R),
    Setting("fov", ("--fov",), "number", "vertical field of view (default: the look's)", "render",
            commands=R, unit="degrees", low=0, high=180),
    Setting("variant", ("--variant",), "choice", "Mitsuba variant (auto: LLVM where it works, "
            "else scalar)", "render", commands=R, parse_default="auto",
            choices=("auto", "scalar_rgb", "llvm_ad_rgb")),
    Setting("quiet", ("-q", "--quiet"), "flag", "print nothing but errors", "render", commands=R),
    # render: the look
    Setting("look", ("--look",), "text", "studio (key, fill and rim light, dark backdrop), "
            "floor (resting on a floor, contact shadows), macro (close-up, depth of field) or "
            "flat (white, the plain geometry render)", "looks", commands=R, parse_default="studio"),
    Setting("camera", ("--camera",), "numbers", "eye position", "looks", commands=R, nargs=3,
            metavar=("X", "Y", "Z")),
    Setting("target", ("--target",), "numbers", "look-at point", "looks", commands=R, nargs=3,
            metavar=("X", "Y", "Z")),
    Setting("light_strength", ("--light-strength",), "number", "scale all lights by K", "looks",
            commands=R, low=0, metavar="K"),
    Setting("light_color", ("--light-color",), "numbers", "key light colour", "looks", commands=R,
            nargs=3, metavar=("R", "G", "B")),
    Setting("background", ("--background",), "numbers", "backdrop, linear RGB", "looks",
            commands=R, nargs=3, metavar=("R", "G", "B")),
    Setting("floor_color", ("--floor-color",), "numbers", "floor albedo", "looks", commands=R,
            nargs=3, metavar=("R", "G", "B")),
    Setting("aperture", ("--aperture",), "number", "lens radius / focus distance (0: all sharp)",
            "looks", commands=R, low=0),
    Setting("focus", ("--focus",), "number", "focus distance from the camera", "looks", commands=R,
            unit="shape units", low=0, metavar="D"),
    Setting("exposure", ("--exposure",), "number", "image brightness factor (1)", "looks",
            commands=R, low=0),
    Setting("preview", ("--preview",), "output", "first draw the fast line preview with the "
            "same camera (seconds, not minutes)", "looks", commands=R, metavar="PNG"),
    Setting("turntable", ("--turntable",), "count", "render N frames around the aggregate; -o "
            "must then end in .gif or .mp4", "looks", commands=R, low=1, metavar="N"),
    Setting("fps", ("--fps",), "number", "turntable frames per second", "looks", commands=R,
            unit="frames per second", low=0, parse_default=12.0),
    # batch: the command's own options (a job's settings are fill's)
    Setting("scheduler", ("--scheduler",), "text", "a Dask scheduler (tcp://host:port); "
            "default: a LocalCluster on this machine", "batch", commands=("batch",),
            metavar="ADDRESS", conflicts=("workers", "threads_per_worker")),
    Setting("workers", ("--workers",), "count", "LocalCluster worker processes (default: one "
            "per core)", "batch", commands=("batch",), low=1, metavar="N"),
    Setting("threads_per_worker", ("--threads-per-worker",), "count", "LocalCluster threads "
            "per worker (default 1)", "batch", commands=("batch",), low=1, metavar="K"),
    Setting("index", ("--index",), "choice", "index format (default: parquet where pyarrow is "
            "installed, else csv)", "batch", commands=("batch",), choices=("parquet", "csv")),
    Setting("quiet", ("-q", "--quiet"), "flag", "print nothing but errors", "batch",
            commands=("batch",)),
    # a batch job's own keys
    Setting("name", (), "text", "the job's folder under OUTDIR (letters, digits, . _ + -)", "job",
            commands=("job",)),
    Setting("outputs", (), "text", 'formats the job writes besides npz, e.g. ["usdc", "obj"]',
            "job", commands=("job",)),
    Setting("preview", (), "flag", "also draw <name>.png, the fast line preview", "job",
            commands=("job",)),
]
# fmt: on

#: Every setting by (command, name): ``preview`` is a file for ``fill`` and a switch for a
#: batch job.
_BY_COMMAND: dict[tuple[str, str], Setting] = {}
for _s in _ALL:
    for _c in _s.commands:
        _BY_COMMAND[(_c, _s.name)] = _s
del _s, _c

#: The settings of ``fill`` (and the export settings it shares with ``convert``) by name.
SETTINGS: dict[str, Setting] = {s.name: s for s in _ALL if "fill" in s.commands}
#: Group titles of the command line's help, where longer than the group's name.
GROUP_TITLES = {
    "contact and count": "contact and count (beyond the paper)",
    "density in space": "density in space (beyond the paper: uniform by default)",
    "looks": "looks (defaults come from the look; see docs/render.md)",
}
#: The commands the schema describes.
COMMANDS = ("fill", "convert", "render", "batch", "job")
#: The keys of a recipe's ``[[kind]]``: the fiber settings a recipe may set, its name, its
#: share of the fibers and its colour.
RECIPE_KIND_KEYS = ("name", "proportion", "crimp", "length", "vertices", "radius", "color")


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
    text = s.help.replace("{formats}", _formats_help()) if "{formats}" in s.help else s.help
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
            titled = s.group not in ("shape", "render", "batch") and target.description is not None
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
    if _TYPES[s.type] is not None and s.type != "int":
        kw["type"] = _TYPES[s.type]
    if s.nargs is not None:
        kw["nargs"] = s.nargs
    if s.metavar is not None:
        kw["metavar"] = s.metavar
    if s.type == "choice":
        kw["choices"] = s.choice_values()
    g.add_argument(*s.flags, **kw)


class _RaisingParser(argparse.ArgumentParser):
    """argparse whose errors raise FiberfillError; a negative number is a value."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")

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
    if s.type == "number":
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
