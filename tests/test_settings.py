"""The settings schema: every front-end's settings are made from it, with the library's
defaults, and settings that replace or conflict with each other are refused, never dropped."""

from __future__ import annotations

import argparse

import pytest

import fiberfill as ff
from fiberfill import cli, settings
from fiberfill.blender.objects import fill_arguments


def _subparser(name):
    top = cli.build_parser()
    sub = next(a for a in top._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


@pytest.mark.parametrize("command", ["fill", "convert", "render", "batch"])
def test_the_command_lines_options_are_the_schemas(command):
    parser = _subparser(command)
    dests = {a.dest for a in parser._actions if a.dest != "help"}
    own = {"fill": set(), "convert": {"input", "outputs"}, "render": {"file", "output"},
           "batch": {"jobs", "output"}}[command]  # fmt: skip
    assert dests - own == {s.name for s in settings.for_command(command)}
    for a in parser._actions:
        if a.dest in own or a.dest == "help":
            continue
        s = settings.setting(a.dest, command)
        assert tuple(a.option_strings) == s.flags
        assert s.help.split(" (")[0].replace("%", "%%")[:20] in a.help


def test_defaults_are_read_from_the_library():
    from fiberfill.beyond.contact import ContactParams
    from fiberfill.fit import FitParams
    from fiberfill.pipeline import DEFAULT_COUNT
    from fiberfill.sdf import DEFAULT_RESOLUTION

    kind = ff.FiberKind()
    assert settings.default("count") == DEFAULT_COUNT
    assert settings.default("resolution") == DEFAULT_RESOLUTION
    assert settings.default("vertices") == kind.n_vertices
    assert settings.default("radius") == kind.radius
    assert settings.default("length") == kind.length.a
    assert settings.default("gap") == ContactParams().gap
    assert settings.default("max_moves") == FitParams().max_moves
    assert settings.default("schedule") == list(FitParams().schedule)
    # The help the command line prints says the library's value.
    helps = {a.dest: a.help for a in _subparser("fill")._actions}
    assert f"(default {DEFAULT_COUNT})" in helps["count"]
    assert f"(default {kind.n_vertices})" in helps["vertices"]


def test_every_setting_has_a_type_group_and_help():
    for command in settings.COMMANDS:
        for s in settings.for_command(command):
            assert s.help and s.group and s.type in settings.TYPES, s.name
            assert s.low is None or s.high is None or s.low <= s.high
            for other in s.replaces + s.conflicts:
                settings.setting(other, command)  # names a setting of the same command


@pytest.mark.parametrize(
    "given",
    [
        {"count": 500, "seed": 3, "no_overlap": True, "gap": -0.5},
        {"length": [4.0, 9.5], "phi": [0, 36], "theta": [0.0, 10.8], "fuzz": [0.1, 2.0]},
        {"shape": "builtin:torus", "misfit": "keep", "schedule": [4, 2, 1], "tubes": True},
        {"output": ["a.npz", "b.obj"], "units": "mm"},
    ],
)
def test_argv_parses_back_to_the_same_values(given):
    args = settings.parser("fill").parse_args(settings.argv(given))
    for name, value in given.items():
        got = getattr(args, name)
        assert got == value or [float(v) for v in got] == [float(v) for v in value], name


@pytest.mark.parametrize(
    "given, needle",
    [
        ({"recipe": "house-dust", "vertices": 8}, "--recipe sets the fiber kinds; drop --vertices"),
        ({"part_recipes": "a,b", "vertices": 8}, "drop --vertices"),
        ({"part_recipes": "a,b", "recipe": "house-dust"}, "drop --recipe"),
        ({"count": 5, "fill": 0.1}, "give one of -n, --fill, --density"),
        ({"crimp": "t2d", "theta": [0, 1]}, "give either --crimp PRESET or --phi/--theta"),
        ({"profile": "0:1", "density_volume": "x.npy"}, "either --profile or --density-volume"),
    ],
)
def test_settings_that_replace_each_other_are_refused(given, needle):
    with pytest.raises(ff.FiberfillError, match=needle.replace("(", r"\(")):
        settings.check_given(given)


def test_part_recipes_with_vertices_is_refused_by_the_command(capsys):
    code = cli.main(["fill", "--part-recipes", "house-dust", "--vertices", "8"])
    assert code == 2
    assert "drop --vertices" in capsys.readouterr().err


def test_blender_refuses_vertices_with_a_recipe():
    bounds = ([0, 0, 0], [1, 1, 1])
    with pytest.raises(ff.FiberfillError, match="drop vertices"):
        fill_arguments(bounds, vertices=64, recipe="house-dust")
    assert "n_vertices" not in fill_arguments(bounds, recipe="house-dust")


def test_blender_properties_come_from_the_schema():
    count = settings.blender_property("count")
    assert count["default"] == settings.default("count") and count["min"] == 1
    grid = settings.blender_property("resolution", label="Grid")
    assert grid["name"] == "Grid" and grid["default"] == settings.default("resolution")
    assert settings.blender_property("fill")["max"] == 1
    assert settings.blender_property("no_overlap")["default"] is False


def test_recipe_kind_keys_are_the_schemas():
    from fiberfill.beyond import mixture

    assert mixture._KIND_KEYS is settings.RECIPE_KIND_KEYS
    fiber = {"crimp", "length", "vertices", "radius"}
    assert fiber <= set(settings.RECIPE_KIND_KEYS) and fiber <= set(settings.SETTINGS)


def test_an_unknown_setting_names_the_known_ones():
    with pytest.raises(ff.FiberfillError, match="not a fill setting; they are: shape, count"):
        settings.argv({"cuont": 5})
