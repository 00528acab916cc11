"""Mixtures of fiber kinds from small TOML recipe files (beyond the paper: SPEC §8).

A recipe names one or more ``[[kind]]`` tables; each becomes a ``FiberKind``::

    name = "my-dust"
    description = "grey lint with a few hairs"

    [[kind]]
    name = "lint"
    proportion = 0.8                 # share of the fibers (normalised over the kinds)
    crimp = "wavy"                   # a preset, or {phi = [0, 36], theta = [0, 10.8]}
    length = {median = 6.0, sigma = 0.5, min = 2.0, max = 20.0}   # lognormal
    vertices = 32
    radius = 0.02
    color = [0.45, 0.45, 0.47]       # linear RGB in [0, 1]

    [[kind]]
    name = "hair"
    proportion = 0.2
    crimp = "t1g"
    length = [20.0, 40.0]            # uniform between min and max; or one number
    radius = "normal:0.04:0.005"     # any size distribution (``sizes.FORMS``)
    color = [0.08, 0.05, 0.03]
    orientation = "axis:z:20"        # --orientation's text (docs/materials.md); a field
                                     # file is read beside the recipe

A length or a radius is a number, ``[min, max]`` (uniform), a text form
(``"lognormal:MEDIAN:SIGMA"``, ``"normal:MEAN:SD"``, ``"uniform:MIN:MAX"``,
``"table:FILE.csv"`` with the file found beside the recipe), a log-normal
``{median, sigma, min, max}``, a normal ``{mean, sd, min, max}`` or a table
``{values = [...], weights = [...]}`` (docs/materials.md, "Size distributions").

Recipes shipped with fiberfill live in ``fiberfill/recipes/`` and are named by their file
stem (``house-dust``, ``cotton-ball``, ``wool-tuft``, ``wool-lock``, ``hair-clump``). Every
error names the file and the line of the offending key.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from .._toml import key_lines
from .._util import FiberfillError, check_regular
from ..crimp import Crimp, FiberKind, preset
from ..settings import RECIPE_KIND_KEYS
from ..sizes import Sizes
from .orientation import Orientation

__all__ = ["Recipe", "load_recipe", "parse_recipe", "recipe_names", "size_entry"]

_TOP_KEYS = ("name", "description", "kind")
#: The most kinds in one recipe, and the largest recipe file read (bytes).
MAX_KINDS = 1000
MAX_RECIPE_BYTES = 1 << 20
#: A kind's keys: the schema's (``settings.RECIPE_KIND_KEYS``).
_KIND_KEYS = RECIPE_KIND_KEYS


class _RecipeError(FiberfillError):
    """A recipe error that already names its line."""


@dataclass(frozen=True)
class Recipe:
    """A named mixture of fiber kinds.

    Attributes
    ----------
    name : str
    description : str
    kinds : tuple of FiberKind
        In file order; ``fill(shape, count, kinds=recipe.kinds)`` uses them.
    source : str
        Where it was read from.
    """

    name: str
    description: str
    kinds: tuple[FiberKind, ...]
    source: str = "<recipe>"


def recipe_names() -> list[str]:
    """Names of the recipes shipped with fiberfill."""
    folder = resources.files("fiberfill") / "recipes"
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_recipe(recipe: str | Path) -> Recipe:
    """Read a recipe: a path to a ``.toml`` file, or the name of a shipped recipe.

    Examples
    --------
    >>> r = load_recipe("house-dust")
    >>> [k.name for k in r.kinds][:2]
    ['cotton', 'grey-lint']
    """
    path = Path(recipe)
    if path.is_file():
        size = path.stat().st_size
        if size > MAX_RECIPE_BYTES:
            raise FiberfillError(
                f"recipe {str(path)!r} is {size} bytes; a recipe is at most {MAX_RECIPE_BYTES}"
            )
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise FiberfillError(f"cannot read recipe {str(path)!r}: {exc}") from None
        return parse_recipe(text, source=str(path), default_name=path.stem)
    if os.path.lexists(path) and not path.is_dir():  # a device, a FIFO, a link to one
        check_regular(path, "recipe")
    name = str(recipe)
    if name in recipe_names():
        res = resources.files("fiberfill") / "recipes" / f"{name}.toml"
        return parse_recipe(res.read_text(encoding="utf-8"), source=f"{name}.toml",
                            default_name=name)  # fmt: skip
    raise FiberfillError(
        f"recipe {name!r} is neither a file nor a shipped recipe; "
        f"shipped recipes: {', '.join(recipe_names())}"
    )


def parse_recipe(text: str, *, source: str = "<recipe>", default_name: str = "recipe") -> Recipe:
    """Parse recipe TOML ``text`` into a Recipe (see the module notes for the format).

    Raises
    ------
    FiberfillError
        On bad TOML or a bad key, naming ``source`` and the line.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FiberfillError(f"recipe {source}: not valid TOML: {exc}") from None
    except RecursionError:
        raise FiberfillError(
            f"recipe {source}: nested too deeply; a recipe's tables are one level deep"
        ) from None
    lines = key_lines(text, arrays=("kind",))

    def fail(msg, key=None, index=None):
        if index is None:
            n = lines.get((key,))
        else:  # the key's line in its kind, else the kind's [[kind]] line
            n = lines.get(("kind", index, key), lines.get(("kind", index)))
        where = f"recipe {source}" + (f", line {n}" if n else "")
        raise _RecipeError(f"{where}: {msg}")

    for key in data:
        if key not in _TOP_KEYS:
            fail(f"unknown key {key!r}; a recipe has {', '.join(_TOP_KEYS)}", key)
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        fail(f"name is {name!r}; it must be a non-empty string", "name")
    description = data.get("description", "")
    if not isinstance(description, str):
        fail(f"description is {description!r}; it must be a string", "description")
    raw = data.get("kind")
    if raw is None:
        fail("no [[kind]] tables; a recipe needs at least one fiber kind")
    if not isinstance(raw, list):
        fail("'kind' must be an array of tables, written [[kind]]", "kind")
    if len(raw) > MAX_KINDS:
        fail(f"{len(raw)} kinds; a recipe has at most {MAX_KINDS}", "kind")
    kinds = []
    for i, table in enumerate(raw):
        kinds.append(_kind(table, i, fail, Path(source).parent))
    seen = set()
    for i, k in enumerate(kinds):
        if k.name in seen:
            fail(f"kind name {k.name!r} is used twice; each kind needs its own name", "name", i)
        seen.add(k.name)
    return Recipe(name, description, tuple(kinds), source)


def _number(value, what, key, index, fail):
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        fail(f"{what} is {value!r}; it must be a finite number", key, index)
    return float(value)


def _kind(table, i, fail, folder) -> FiberKind:
    label = f"kind {i + 1}"
    if not isinstance(table, dict):
        fail(f"{label} is not a table", None, i)
    for key in table:
        if key not in _KIND_KEYS:
            fail(f"{label}: unknown key {key!r}; a kind has {', '.join(_KIND_KEYS)}", key, i)
    name = table.get("name", f"kind{i + 1}")
    if not isinstance(name, str) or not name:
        fail(f"{label}: name is {name!r}; it must be a non-empty string", "name", i)
    label = f"kind {name!r}"

    def guard(key, make):
        try:
            return make()
        except _RecipeError:
            raise
        except FiberfillError as exc:
            fail(f"{label}: {key}: {exc}", key, i)

    kw = {"name": name}
    if "crimp" in table:
        kw["crimp"] = guard("crimp", lambda: _crimp(table["crimp"], label, i, fail))
    if "length" in table:
        kw["length"] = guard("length", lambda: _sizes(table["length"], "length", label, i, fail,
                                                      folder))  # fmt: skip
    if "proportion" in table:
        kw["proportion"] = _number(table["proportion"], f"{label}: proportion", "proportion",
                                   i, fail)  # fmt: skip
    if "radius" in table:
        kw["radius"] = guard("radius", lambda: _sizes(table["radius"], "radius", label, i, fail,
                                                      folder))  # fmt: skip
    if "vertices" in table:
        v = table["vertices"]
        if isinstance(v, bool) or not isinstance(v, int):
            fail(f"{label}: vertices is {v!r}; it must be a whole number >= 3", "vertices", i)
        kw["n_vertices"] = v
    if "color" in table:
        c = table["color"]
        if not isinstance(c, list) or len(c) != 3:
            fail(f"{label}: color is {c!r}; give [r, g, b] in [0, 1] (linear RGB)", "color", i)
        kw["color"] = tuple(_number(x, f"{label}: color", "color", i, fail) for x in c)
    if "orientation" in table:
        given = table["orientation"]
        kw["orientation"] = guard(
            "orientation", lambda: _orientation(given, label, i, fail, folder)
        )
    # FiberKind checks each value's range; name the key that carried it.
    for key, field in (("proportion", "proportion"), ("radius", "radius"),
                       ("vertices", "n_vertices"), ("color", "color")):  # fmt: skip
        if field in kw:
            guard(key, lambda f=field: FiberKind(**{f: kw[f], "name": name}))
    return FiberKind(**kw)


def _orientation(value, label, i, fail, folder) -> Orientation:
    """A kind's ``orientation``: ``--orientation``'s text; a field's file is read beside the
    recipe where its path is relative."""
    if not isinstance(value, str):
        fail(f"{label}: orientation is {value!r}; give its text, e.g. \"planar:z\"",
             "orientation", i)  # fmt: skip
    o = Orientation.parse(value)
    if o.mode == "field" and not Path(o.field).is_absolute():
        o = Orientation("field", field=str(folder / o.field))
    return o


def _crimp(value, label, i, fail) -> Crimp:
    if isinstance(value, str):
        return preset(value)
    if not isinstance(value, dict):
        fail(f"{label}: crimp is {value!r}; give a preset name or {{phi = [min, max], "
             "theta = [min, max]}", "crimp", i)  # fmt: skip
    extra = set(value) - {"phi", "theta"}
    if extra:
        fail(f"{label}: crimp has unknown key(s) {sorted(extra)}; use phi and theta", "crimp", i)
    out = {}
    for key in ("phi", "theta"):
        r = value.get(key, [0.0, 0.0])
        if isinstance(r, int | float) and not isinstance(r, bool):
            r = [r, r]
        if not isinstance(r, list) or len(r) != 2:
            fail(f"{label}: crimp {key} is {r!r}; give [min, max] in degrees", "crimp", i)
        out[key] = [_number(x, f"{label}: crimp {key}", "crimp", i, fail) for x in r]
    return Crimp(out["phi"][0], out["phi"][1], out["theta"][0], out["theta"][1], name="recipe")


_DICT_FORMS = {
    "lognormal": ({"median"}, {"median", "sigma", "min", "max"}),
    "normal": ({"mean", "sd"}, {"mean", "sd", "min", "max"}),
    "table": ({"values", "weights"}, {"values", "weights"}),
}


def _sizes(value, key, label, i, fail, folder) -> Sizes:
    """A length or radius of a recipe: a number, ``[min, max]``, a text form
    (``sizes.FORMS``; a table's file relative to the recipe) or a table of a distribution."""
    what = f"fiber {key}"
    if isinstance(value, list):
        if len(value) != 2:
            fail(f"{label}: {key} is {value!r}; give a number, [min, max], a text form such as "
                 '"normal:10:1" or a table', key, i)  # fmt: skip
        lo, hi = (_number(x, f"{label}: {key}", key, i, fail) for x in value)
        return Sizes.of((lo, hi), what)
    if isinstance(value, str):
        name, _, rest = value.partition(":")
        if name.strip().lower() == "table":  # beside the recipe; an absolute path stays
            value = f"table:{Path(folder) / rest.strip()}"
        return Sizes.parse(value, what)
    if not isinstance(value, dict):
        return Sizes.of(_number(value, f"{label}: {key}", key, i, fail), what)
    forms = "a log-normal has median, sigma, min, max; a normal mean, sd, min, max; a table "
    forms += "values and weights"
    extra = set(value) - set().union(*(keys for _, keys in _DICT_FORMS.values()))
    if extra:
        fail(f"{label}: {key} has unknown key(s) {sorted(extra)}; {forms}", key, i)
    form = next((f for f, (need, _) in _DICT_FORMS.items() if need <= set(value)), None)
    if form is None or set(value) - _DICT_FORMS[form][1]:
        fail(f"{label}: {key} has keys {sorted(value)}, which make no distribution; {forms}",
             key, i)  # fmt: skip
    if form == "table":
        values, weights = value["values"], value["weights"]
        if not (isinstance(values, list) and isinstance(weights, list)):
            fail(f"{label}: {key} table's values and weights must be lists", key, i)
        return Sizes("table", values=tuple(_number(x, f"{label}: {key} values", key, i, fail)
                                           for x in values),
                     weights=tuple(_number(x, f"{label}: {key} weights", key, i, fail)
                                   for x in weights), what=what)  # fmt: skip
    num = {k: _number(v, f"{label}: {key} {k}", key, i, fail) for k, v in value.items()}
    if form == "lognormal":
        a, b = num["median"], num.get("sigma", 0.0)
    else:
        a, b = num["mean"], num["sd"]
    return Sizes(form, a, b, num.get("min"), num.get("max"), what=what)


def size_entry(sizes: Sizes | float):
    """A recipe's value of a length or radius (what ``_sizes`` reads back): a number,
    ``[min, max]`` or a small table."""
    if not isinstance(sizes, Sizes):
        return sizes
    if sizes.kind == "constant":
        return sizes.a
    if sizes.kind == "uniform":
        return [sizes.a, sizes.b]
    if sizes.kind == "table":
        return {"values": list(sizes.values), "weights": list(sizes.weights)}
    names = ("median", "sigma") if sizes.kind == "lognormal" else ("mean", "sd")
    clip = {k: v for k, v in (("min", sizes.lo), ("max", sizes.hi)) if v is not None}
    return {names[0]: sizes.a, names[1]: sizes.b} | clip
