"""Mixtures and counts (mixture.py, fill's fill_fraction / density / fuzz, the CLI): exact
proportions, colours per kind, recipe errors that name the line, the fill fraction reached,
the --strict exit code."""

import json
import math

import numpy as np
import pytest

import fiberfill as ff
from fiberfill import cli
from fiberfill.beyond.count import count_for
from fiberfill.beyond.mixture import load_recipe, parse_recipe, recipe_names
from fiberfill.crimp import FiberKind, split_count

SHAPE = ff.Sphere(radius=10.0)


# --- recipes -----------------------------------------------------------------------------


def test_shipped_recipes_parse():
    names = recipe_names()
    assert {"house-dust", "cotton-ball", "wool-tuft", "wool-lock", "hair-clump"} <= set(names)
    for name in names:
        r = load_recipe(name)
        assert r.kinds and r.description
        for k in r.kinds:
            assert k.color is not None and k.radius > 0


GOOD = """\
name = "two"
[[kind]]
name = "a"
proportion = 3
crimp = "wavy"
length = 4.0
vertices = 12
radius = 0.1
color = [1.0, 0.0, 0.0]

[[kind]]
name = "b"
proportion = 1
crimp = { phi = [0, 36], theta = [0, 10.8] }
length = { median = 3.0, sigma = 0.3, min = 1.5, max = 6.0 }
radius = 0.05
color = [0.0, 0.0, 1.0]
"""


def test_recipe_values():
    r = parse_recipe(GOOD)
    a, b = r.kinds
    assert (a.name, a.proportion, a.n_vertices, a.radius) == ("a", 3.0, 12, 0.1)
    assert a.crimp == ff.preset("wavy") and a.length == ff.Lengths("constant", 4.0)
    assert (b.crimp.phi_max, b.crimp.theta_max) == (36.0, 10.8)
    assert b.length == ff.Lengths("lognormal", 3.0, 0.3, 1.5, 6.0)


@pytest.mark.parametrize(
    "line, bad, words",
    [
        (8, "radius = -0.1", ["line 8", "radius", ">= 0"]),
        (5, 'crimp = "squiggly"', ["line 5", "crimp", "squiggly"]),
        (7, "vertices = 2.5", ["line 7", "vertices"]),
        (9, "color = [1.0, 0.0]", ["line 9", "color"]),
        (4, "proportion = -3", ["line 4", "proportion"]),
        (6, "length = [5.0, 2.0]", ["line 6", "length"]),
        (6, "lenght = 4.0", ["line 6", "unknown key 'lenght'"]),
        (15, "length = { average = 3.0 }", ["line 15", "unknown key", "average"]),
        (15, "length = { mean = 3.0 }", ["line 15", "no distribution", "sd"]),
        (14, "crimp = { phi = [0, 36, 1] }", ["line 14", "crimp phi"]),
    ],
)
def test_recipe_error_names_the_line(line, bad, words, tmp_path):
    lines = GOOD.splitlines()
    key = bad.split("=")[0].strip()
    # Replace the line that holds this key (or the one given) in the right kind.
    lines[line - 1] = bad
    path = tmp_path / "bad.toml"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ff.FiberfillError) as err:
        load_recipe(path)
    msg = str(err.value)
    assert "bad.toml" in msg and "\n" not in msg, msg
    for w in words:
        assert w in msg, (key, msg)


def test_recipe_syntax_error_names_the_line(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('name = "x"\n[[kind]]\nradius = = 0.1\n')
    with pytest.raises(ff.FiberfillError, match=r"broken.toml.*line 3"):
        load_recipe(path)


def test_recipe_without_kinds_and_unknown_recipe(tmp_path):
    with pytest.raises(ff.FiberfillError, match=r"\[\[kind\]\]"):
        parse_recipe('name = "empty"\n')
    with pytest.raises(ff.FiberfillError, match="line 2.*unknown key 'kinds'"):
        parse_recipe('name = "x"\nkinds = 3\n')
    with pytest.raises(ff.FiberfillError, match="shipped recipes"):
        load_recipe("no-such-recipe")
    with pytest.raises(ff.FiberfillError, match="line 5.*used twice"):
        parse_recipe('[[kind]]\nname = "a"\n\n[[kind]]\nname = "a"\n')


# --- mixtures in a fill ----------------------------------------------------------------------


def test_mixture_proportions_are_exact_and_colours_follow_kinds():
    kinds = parse_recipe(GOOD).kinds
    agg = ff.fill(SHAPE, 101, kinds=kinds, resolution=32, rng=1, measures="none")
    want = split_count(101, [k.proportion for k in kinds])
    np.testing.assert_array_equal(np.bincount(agg.kinds, minlength=2), want)
    assert want.tolist() == [76, 25]
    for i, k in enumerate(kinds):
        mine = agg.kinds == i
        np.testing.assert_allclose(agg.colors[mine], np.tile(k.color, (mine.sum(), 1)))
        np.testing.assert_array_equal(agg.counts[mine], k.n_vertices)
        np.testing.assert_allclose(agg.radii[mine], k.radius)
    assert [k["name"] for k in agg.params["kinds"]] == ["a", "b"]


# --- counts from a fill fraction or a density --------------------------------------------


def test_fill_fraction_is_reached_within_one_fiber():
    agg = ff.fill(SHAPE, length=5.0, radius=0.1, fill_fraction=0.01, resolution=32, rng=1,
                  measures="none")  # fmt: skip
    one_fiber = 5.0 * math.pi * 0.1**2 / SHAPE.exact_volume
    assert abs(agg.measures["volume_fraction"] - 0.01) <= one_fiber
    assert agg.measures["fill_fraction_target"] == 0.01
    assert agg.measures["fill_fraction_short"] is False


def test_fill_fraction_of_a_mixture():
    # Constant lengths: the mixture's mean fiber volume is exact, so is the count.
    kinds = [FiberKind(length=4.0, radius=0.1, proportion=1, name="a", n_vertices=8),
             FiberKind(length=6.0, radius=0.05, proportion=1, name="b", n_vertices=8)]  # fmt: skip
    agg = ff.fill(SHAPE, kinds=kinds, fill_fraction=0.005, resolution=32, rng=1, measures="none")
    biggest = 4.0 * math.pi * 0.1**2 / SHAPE.exact_volume
    assert abs(agg.measures["volume_fraction"] - 0.005) <= biggest


def test_density_sets_the_count():
    agg = ff.fill(SHAPE, density=0.05, length=5.0, resolution=32, rng=1, measures="none")
    assert agg.n_fibers == round(0.05 * SHAPE.exact_volume)
    assert agg.measures["density_target"] == 0.05


def test_count_for_checks_its_input():
    k = [FiberKind(length=10.0, radius=0.1)]
    assert count_for(1000.0, k, fill_fraction=0.01) == round(10 / (10 * math.pi * 0.01))
    with pytest.raises(ff.FiberfillError, match="fill fraction"):
        count_for(1000.0, k, fill_fraction=1.5)
    with pytest.raises(ff.FiberfillError, match="exactly one"):
        count_for(1000.0, k, fill_fraction=0.1, density=1.0)
    with pytest.raises(ff.FiberfillError, match="density"):
        count_for(1000.0, k, density=-1.0)


def test_mesh_volume_comes_from_the_grid(tmp_path):
    box = _box_obj(tmp_path, 8.0)
    shape = ff.load_mesh(box)
    grid = ff.sdf_grid(shape, resolution=32, max_fiber_length=4.0)
    agg = ff.fill(shape, length=4.0, radius=0.1, fill_fraction=0.01, grid=grid, rng=1,
                  measures="none")  # fmt: skip
    v = grid.inside_volume()
    assert abs(v - 512.0) / 512.0 < 0.15
    assert abs(agg.measures["volume_fraction"] - 0.01) <= 4.0 * math.pi * 0.01 / v


# --- fuzz --------------------------------------------------------------------------------


def test_fuzz_lets_a_share_stick_out_by_at_most_depth():
    plain = ff.fill(SHAPE, 200, length=5.0, resolution=32, rng=3, measures="none")
    fuzzy = ff.fill(SHAPE, 200, length=5.0, resolution=32, rng=3, fuzz=(0.5, 1.0),
                    measures="none")  # fmt: skip
    off = fuzzy.offsets
    worst = np.maximum.reduceat(SHAPE.sdf(fuzzy.points), off[:-1])
    assert (worst > 0).any()
    assert (worst > 0).mean() <= 0.5
    assert worst.max() <= 1.0 + 0.05  # the grid's error at resolution 32
    assert SHAPE.sdf(plain.points).max() <= 0.05
    with pytest.raises(ff.FiberfillError, match="fuzz share"):
        ff.fill(SHAPE, 10, fuzz=(2.0, 1.0))


# --- the command line ----------------------------------------------------------------------


def _box_obj(tmp_path, size):
    """A closed, consistently oriented cube ``[0, size]^3`` as an OBJ file."""
    import trimesh

    box = trimesh.creation.box(extents=(size, size, size))
    box.apply_translation((size / 2, size / 2, size / 2))
    path = tmp_path / "box.obj"
    box.export(path)
    return path


def test_cli_strict_exit_code_when_the_fraction_is_out_of_reach(tmp_path, capsys):
    box = str(_box_obj(tmp_path, 5.0))
    args = ["fill", box, "--resolution", "16", "--length", "4", "--vertices", "8", "--radius",
            "0.3", "--fill", "0.5", "--no-overlap", "--seed", "1", "--max-moves", "50",
            "--misfit", "drop"]  # fmt: skip
    assert cli.main(args + ["--json"]) == 0
    m = json.loads(capsys.readouterr().out)["measures"]
    assert m["fill_fraction_short"] is True
    assert m["overlapping_fibers"] == 0
    assert 0 < m["volume_fraction"] < 0.5
    assert cli.main(args + ["--strict", "-q"]) == 3
    err = capsys.readouterr().err
    assert "not reached without overlap" in err and "largest reached" in err


def test_cli_recipe_and_bad_combinations(capsys):
    assert cli.main(["fill", "builtin:sphere", "--recipe", "house-dust", "-n", "30",
                     "--seed", "1", "--resolution", "32", "--json"]) == 0  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert [k["name"] for k in out["params"]["kinds"]][:2] == ["cotton", "grey-lint"]
    assert cli.main(["fill", "--recipe", "house-dust", "--radius", "0.1"]) == 2
    assert "--radius" in capsys.readouterr().err
    assert cli.main(["fill", "-n", "10", "--fill", "0.01"]) == 2
    assert cli.main(["fill", "--strict"]) == 2
    assert cli.main(["recipes"]) == 0
    assert "house-dust" in capsys.readouterr().out


def test_unreachable_non_overlapping_fraction_is_refused(capsys):
    # Rods of aspect ratio 100 pack randomly to about 5.4 %: 50 % is refused at once.
    code = cli.main(["fill", "builtin:sphere", "--fill", "0.5", "--no-overlap", "-q"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "aspect ratio 100" in err and "5.4 / aspect" in err
