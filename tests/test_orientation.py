"""Orientation distributions (beyond/orientation.py, ``--orientation``): the draws, the fit
that keeps each fiber's axis, stats, recipes and the bad input the CLI refuses."""

import json

import numpy as np
import pytest

import fiberfill as ff
from fiberfill.beyond.orientation import (
    Orientation,
    Orienter,
    axis_tensor,
    expected_tensor,
    fiber_axes,
)
from fiberfill.cli import main

BOX = ff.builtin("box")  # 50 x 36 x 28
SPHERE = ff.builtin("sphere")  # radius 25

MODES = ["planar", "planar:x", "axis:z:20", "axis:0.6,0.8,0:10", "beta:0.3", "beta:3:x",
         "tensor:0.6,0.3,0.1,0.1,0,0", "tensor:0.2,0.2,0.6,0,0.05,0"]  # fmt: skip


@pytest.mark.parametrize("text", MODES)
def test_each_mode_draws_the_tensor_it_promises(text):
    # 200k draws: the sample tensor is within 0.005 of the closed form (or the fitted
    # angular central Gaussian's target) in every component.
    o = Orientation.parse(text)
    assert Orientation.parse(o.text) == o
    orienter = Orienter([o], None)
    d = orienter.draw(0, np.zeros((200_000, 3)), np.random.default_rng(3))
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(axis_tensor(d), expected_tensor(o), atol=5e-3)


def test_axis_mode_stays_in_its_cap_and_beta_one_is_isotropic():
    d = Orienter([Orientation.parse("axis:y:15")], None).draw(0, np.zeros((50_000, 3)),
                                                              np.random.default_rng(1))  # fmt: skip
    assert np.degrees(np.arccos(np.abs(d[:, 1]).min())) <= 15 + 1e-9
    np.testing.assert_allclose(expected_tensor(Orientation.parse("beta:1")), np.eye(3) / 3,
                               atol=1e-9)  # fmt: skip


@pytest.mark.parametrize("text", ["planar", "axis:x:20", "beta:0.3", "tensor:0.6,0.3,0.1,0.1,0,0"])
def test_a_fill_in_a_box_reaches_the_asked_tensor(text):
    # Crimped fibers (t2d) in the box, the fit on: every component within 0.03 of the ask.
    agg = ff.fill(BOX, 1500, crimp="t2d", length=10, orientation=text, rng=2, measures="none")
    s = ff.stats(agg, probes=1000)
    assert s["axes"]["max_difference"] < 0.03, s["axes"]
    np.testing.assert_allclose(s["axes"]["asked"], expected_tensor(Orientation.parse(text)))


def test_the_fit_and_contact_pass_keep_each_fibers_axis():
    # A cap of 10 degrees about z, in a sphere too small for most fibers to sit anywhere:
    # many move and some are re-placed, yet every axis stays in the cap; --no-overlap too.
    shape = ff.builtin("sphere")
    for no_overlap in (False, True):
        agg = ff.fill(shape, 250, crimp="straight", length=30, radius=0.3, orientation="axis:z:10",
                      no_overlap=no_overlap, rng=4, measures="none")  # fmt: skip
        ax = fiber_axes(agg.points, agg.counts)
        assert np.degrees(np.arccos(np.abs(ax[:, 2]).min())) <= 10 + 1e-6
        assert agg.measures["adjusted"] > 50
        if no_overlap:
            assert agg.measures["overlapping_fibers"] == 0


def test_isotropic_is_the_papers_draw_bit_for_bit():
    a = ff.fill(SPHERE, 200, rng=5, measures="none")
    b = ff.fill(SPHERE, 200, rng=5, measures="none", orientation="isotropic")
    np.testing.assert_array_equal(a.points, b.points)


def test_surface_mode_lies_tangent_and_long_axis_follows_the_shape():
    agg = ff.fill(SPHERE, 400, crimp="straight", length=4, orientation="surface", rng=6,
                  measures="none")  # fmt: skip
    ax = fiber_axes(agg.points, agg.counts)
    mid = agg.points[np.cumsum(agg.counts) - agg.counts + agg.counts // 2]
    radial = mid / np.linalg.norm(mid, axis=1, keepdims=True)
    assert np.median(np.abs(np.einsum("fi,fi->f", ax, radial))) < 0.05
    agg = ff.fill(BOX, 300, crimp="straight", length=6, orientation="axis:long", rng=6,
                  measures="none")  # fmt: skip
    np.testing.assert_allclose(np.abs(fiber_axes(agg.points, agg.counts)[:, 0]), 1.0, atol=1e-6)


def _code(argv) -> int:
    """The CLI's exit code (argparse's errors exit; the library's return 2)."""
    try:
        return main(argv)
    except SystemExit as e:
        return e.code


def _field(tmp_path, values, bounds=((-25, -18, -14), (25, 18, 14)), name="dirs"):
    path = tmp_path / f"{name}.npy"
    np.save(path, values)
    (tmp_path / f"{name}.json").write_text(json.dumps({"bounds": [list(bounds[0]),
                                                                   list(bounds[1])]}))  # fmt: skip
    return path


def test_a_field_gives_each_fiber_the_direction_where_it_sits(tmp_path):
    # x in the box's left half, y in its right half.
    v = np.zeros((2, 1, 1, 3))
    v[0, 0, 0] = (1, 0, 0)
    v[1, 0, 0] = (0, 2, 0)  # not unit: normalised
    path = _field(tmp_path, v)
    agg = ff.fill(BOX, 400, crimp="straight", length=4, orientation=f"field:{path}", rng=7,
                  measures="none")  # fmt: skip
    ax = np.abs(fiber_axes(agg.points, agg.counts))
    mid = agg.points[np.cumsum(agg.counts) - agg.counts + agg.counts // 2]
    # A fiber keeps the direction of the cell its centre was drawn in; the fit moves
    # centres by little, so a few near x = 0 may have crossed.
    left = mid[:, 0] < -2
    right = mid[:, 0] > 2
    assert (ax[left, 0] > 1 - 1e-6).all() and (ax[right, 1] > 1 - 1e-6).all()


def test_recipes_carry_an_orientation_and_the_option_overrides_it(tmp_path):
    recipe = tmp_path / "r.toml"
    one = 'crimp = "straight"\nlength = 5\n'
    recipe.write_text(f'[[kind]]\nname = "a"\norientation = "axis:x:5"\n{one}'
                      f'[[kind]]\nname = "b"\n{one}')  # fmt: skip
    kinds = ff.load_recipe(recipe).kinds
    assert kinds[0].orientation.text == "axis:x:5" and kinds[1].orientation.isotropic
    agg = ff.fill(BOX, 400, kinds=kinds, rng=8, measures="none")
    ax = np.abs(fiber_axes(agg.points, agg.counts))
    assert (ax[agg.kinds == 0, 0] > np.cos(np.radians(5)) - 1e-9).all()
    assert ax[agg.kinds == 1, 0].min() < 0.5  # the isotropic kind turns freely
    agg = ff.fill(BOX, 200, kinds=kinds, orientation="planar:x", rng=8, measures="none")
    assert np.abs(fiber_axes(agg.points, agg.counts)[:, 0]).max() < 1e-6
    bad = tmp_path / "bad.toml"
    bad.write_text('[[kind]]\nname = "a"\norientation = "axis:x:120"\n')
    with pytest.raises(ff.FiberfillError, match=r"line 3.*spread is 120"):
        ff.load_recipe(bad)


def test_cli_fill_and_stats_show_the_asked_tensor(tmp_path, capsys):
    out = tmp_path / "a.npz"
    assert main(["fill", "builtin:box", "-n", "600", "--crimp", "straight", "--length", "8",
                 "--orientation", "beta:0.4:y", "--measures", "none", "-q", "-o",
                 str(out)]) == 0  # fmt: skip
    capsys.readouterr()
    assert main(["stats", str(out), "--probes", "1000"]) == 0
    text = capsys.readouterr().out
    assert "fiber axes A11..A23" in text and "beta:0.4:y" in text
    want = expected_tensor(Orientation.parse("beta:0.4:y"))
    assert f"{want[1, 1]:.3f}" in text


BAD = [
    ("sideways", "mode 'sideways' is unknown"),
    ("axis:z:-5", "spread is -5 degrees"),
    ("axis:z:91", "spread is 91 degrees"),
    ("axis:1,1,0", "not x, y, z, long or a unit vector"),
    ("beta:0", "B is 0"),
    ("beta:-2:x", "B is -2"),
    ("beta:nan", "must be finite"),
    ("tensor:0.5,0.5,0.5", "trace is 1.5"),
    ("tensor:1.2,-0.2,0", "eigenvalue -0.2"),
    ("tensor:0.4,0.3,0.3,0.1,0,0,0,0,0", "not symmetric"),
    ("tensor:1,0", "3, 6 or 9 components"),
    ("planar:x:y", "at most 1"),
]


@pytest.mark.parametrize("text, words", BAD)
def test_cli_refuses_a_bad_orientation_in_one_line_and_writes_nothing(tmp_path, capsys, text,
                                                                      words):  # fmt: skip
    out = tmp_path / "a.npz"
    assert _code(["fill", "builtin:sphere", "-n", "10", "--orientation", text, "-o",
                  str(out)]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err
    assert not out.exists()


BAD_FIELDS = [
    ("shape", np.zeros((2, 2, 2)), "(nx, ny, nz, 3) is required"),
    ("nan", np.full((2, 2, 2, 3), np.nan), "NaN"),
    ("zero", np.concatenate([np.ones((1, 2, 2, 3)), np.zeros((1, 2, 2, 3))]), "zero vectors"),
]


@pytest.mark.parametrize("name, values, words", BAD_FIELDS)
def test_cli_refuses_a_bad_field(tmp_path, capsys, name, values, words):
    path = _field(tmp_path, values)
    out = tmp_path / "a.npz"
    assert _code(["fill", "builtin:box", "-n", "10", "--orientation", f"field:{path}", "-o",
                  str(out)]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err
    assert not out.exists()


def test_cli_refuses_a_field_without_its_bounds_or_away_from_the_shape(tmp_path, capsys):
    path = tmp_path / "d.npy"
    np.save(path, np.ones((2, 2, 2, 3)))
    for args, words in (([], "needs"), (["far"], "does not meet the shape's box")):
        if args:
            path = _field(tmp_path, np.ones((2, 2, 2, 3)), ((100, 100, 100), (101, 101, 101)))
        assert _code(["fill", "builtin:box", "-n", "10", "--orientation", f"field:{path}", "-o",
                      str(tmp_path / "a.npz")]) == 2  # fmt: skip
        assert words in capsys.readouterr().err
    assert not (tmp_path / "a.npz").exists()
