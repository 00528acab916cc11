"""Flexible fibers (beyond/flex.py, ``--flex``, ``--settle``): the elastic energy and its
gradient against the plain reference, and the relaxation's rules."""

import numpy as np
import pytest
from reference import flex_energy, flex_gradient, joint_angles

from fiberfill.crimp import crimped_fibers
from fiberfill.kernels import flex as fk


@pytest.mark.parametrize("crimp", ["t2d", "t1j", "helix", "straight"])
def test_the_energy_and_its_gradient_are_the_references(crimp):
    rng = np.random.default_rng(1)
    rest, _ = crimped_fibers(4, crimp, 5.0, n_vertices=9, rng=rng)
    counts = np.full(4, 9)
    off = np.arange(5) * 9
    angles = fk.flex_rest(rest, off)
    for f in range(4):
        th, ps = joint_angles(rest[9 * f : 9 * f + 9])
        np.testing.assert_allclose(angles[0][9 * f : 9 * f + 9], th, atol=1e-12)
        np.testing.assert_allclose(angles[1][9 * f : 9 * f + 9], ps, atol=1e-12)
    x = rest + rng.normal(0, 0.05, rest.shape)
    for kb, kt in ((1.0, 0.0), (0.0, 1.0), (2.5, 0.8)):
        energy, grad = fk.flex_energy(x, off, angles, kb, kt)
        for f in range(len(counts)):
            rows = slice(9 * f, 9 * f + 9)
            assert energy[f] == pytest.approx(flex_energy(x[rows], rest[rows], kb, kt), abs=1e-12)
            np.testing.assert_allclose(grad[rows], flex_gradient(x[rows], rest[rows], kb, kt),
                                       atol=1e-6)  # fmt: skip
    energy, grad = fk.flex_energy(rest, off, angles, 1.0, 1.0)  # at rest: nothing to undo
    assert np.abs(energy).max() < 1e-20 and np.abs(grad).max() < 1e-9


import fiberfill as ff  # noqa: E402
from fiberfill import _threads  # noqa: E402
from fiberfill.beyond.contact import contact_state  # noqa: E402
from fiberfill.beyond.flex import FlexParams, relax  # noqa: E402
from fiberfill.cli import main  # noqa: E402

BOX = ff.builtin("box")


@pytest.fixture(scope="module")
def crowded():
    """300 crimped fibers in a small box at 6 %, rigidly fitted: most of them overlap."""
    shape = ff.Box(half=(8.0, 8.0, 8.0))
    agg = ff.fill(shape, 300, crimp="t2d", length=8.0, radius=0.15, n_vertices=16, rng=3,
                  measures="none")  # fmt: skip
    return shape, ff.sdf_grid(shape, resolution=64, max_fiber_length=8.0), agg


def test_the_relaxation_opens_contacts_keeps_lengths_and_the_wall(crowded):
    shape, grid, agg = crowded
    before, _ = contact_state(agg.points, agg.counts, agg.radii)
    r = relax(agg.points, agg.counts, agg.radii, grid, agg.radii.copy(), FlexParams(stiffness=1),
              contacts=True)  # fmt: skip
    after, clear = contact_state(r.points, agg.counts, agg.radii)
    assert (before > 0).sum() > 100 and (after > 0).sum() <= 0.05 * (before > 0).sum()
    assert r.stretch.max() < 1e-3  # inextensible within 0.1 %
    worst = grid.fiber_worst(r.points, agg.offsets, agg.radii)[0]
    assert worst.max() <= 1e-6  # every vertex inside by its radius
    assert 0 < r.bend_change_deg.max() < 90 and r.energy.min() >= 0


def test_the_relaxation_is_the_same_on_any_thread_count(crowded):
    shape, grid, agg = crowded
    runs = []
    for n in (1, 2):
        with _threads.using_threads(n):
            p = FlexParams(stiffness=0.5, iterations=120)
            runs.append(relax(agg.points, agg.counts, agg.radii, grid, agg.radii.copy(), p,
                              contacts=True).points)  # fmt: skip
    assert runs[0].tobytes() == runs[1].tobytes()


def test_a_fill_with_flex_and_no_overlap_leaves_no_overlap(crowded):
    shape, _, _ = crowded
    agg = ff.fill(shape, 300, crimp="t2d", length=8.0, radius=0.15, n_vertices=16, rng=3,
                  flex=1.0, no_overlap=True, measures="none")  # fmt: skip
    _, clear = contact_state(agg.points, agg.counts, agg.radii)
    assert agg.measures["overlapping_fibers"] == 0 and clear.min() >= -0.02 * 2 * 0.15
    assert agg.measures["flex_stretch_max"] < 2e-3 and agg.params["flex"]["stiffness"] == 1.0


def test_thin_parts_keep_more_fibers_when_they_bend():
    # A slab 0.8 thick: crimped fibers 10 long wander more than that; rigid ones that cannot
    # lie flat are dropped, flexible ones flatten in.
    slab = ff.Box(half=(20.0, 20.0, 0.4))
    kept = {}
    for flex in (None, 2.0):
        agg = ff.fill(slab, 400, crimp="t1j", length=10.0, radius=0.1, rng=5, flex=flex,
                      fit_params=ff.FitParams(misfit="drop"), measures="none")  # fmt: skip
        kept[flex] = agg.n_fibers
    assert kept[2.0] > 3 * kept[None], kept  # measured: 394 against 103
    # and not by stretching them: before, this stopped after one step, 17 % stretched
    m = agg.measures
    assert m["flex_stretch_max"] <= 1e-3 and m["flex_converged"] and m["flex_steps"] > 10
    seg = np.linalg.norm(np.diff(agg.points, axis=0), axis=1)
    inner = np.ones(len(seg), bool)
    inner[np.cumsum(agg.counts)[:-1] - 1] = False  # not the gaps between fibers
    assert np.ptp(seg[inner]) <= 2e-3 * seg[inner].max()  # t1j: one segment length


def test_a_fiber_settles_on_the_floor():
    grid = ff.sdf_grid(BOX, resolution=64, max_fiber_length=10)
    x = np.c_[np.linspace(-5, 5, 21), np.zeros(21), np.zeros(21)]
    r = relax(x, np.array([21]), np.array([0.5]), grid, np.array([0.5]), FlexParams(up="y"),
              contacts=True)  # fmt: skip
    np.testing.assert_allclose(r.points[:, 1], -18 + 0.5, atol=0.02)  # on the floor, flat
    r = relax(x, np.array([21]), np.array([0.5]), grid, np.array([0.5]), FlexParams(up="-x"),
              contacts=True)  # fmt: skip
    assert r.points[:, 0].max() <= 25 - 0.5 + 1e-6 and r.points[:, 0].max() > 24.0
    # standing on its end, its full length (its weight squeezed it 8 % before ``finish``)
    assert r.stretch.max() <= 1e-3 and np.ptp(r.points[:, 0]) > 10 * (1 - 1e-3)


def test_the_bowl_and_the_noodles():
    bowl = ff.builtin("bowl")
    lo, hi = bowl.bounds
    assert hi[1] == 10 and lo[1] == -15
    assert bowl.sdf(np.array([[0.0, -14.0, 0.0]]))[0] < 0 < bowl.sdf(np.array([[0.0, 11, 0]]))[0]
    noodle = ff.load_recipe("noodles").kinds[0]
    assert noodle.radius == 0.45 and noodle.crimp.theta_max <= 3


def test_cli_settles_noodles_in_the_bowl(tmp_path):
    out = tmp_path / "bowl.npz"
    assert main(["fill", "builtin:bowl", "--recipe", "noodles", "--settle", "-n", "12",
                 "--seed", "2", "-q", "-o", str(out)]) == 0  # fmt: skip
    agg = ff.read(out)
    assert agg.params["flex"]["up"] == [0.0, 1.0, 0.0]
    assert agg.measures["overlapping_fibers"] == 0
    assert np.median(agg.points[:, 1]) < -8  # they lie at the bottom (it spans -15 to 10)


def _code(argv):
    try:
        return main(argv)
    except SystemExit as e:
        return e.code


@pytest.mark.parametrize("args, words", [
    (["--flex", "0"], "stiffness is 0.0"),
    (["--flex", "-1"], "stiffness is -1.0"),
    (["--flex", "nan"], "not a finite number"),
    (["--flex", "inf"], "not a finite number"),
    (["--settle", "up"], "not x, y, z"),
    (["--settle", "1,1,0"], "not x, y, z"),
    (["--settle", "-n", "100000", "--length", "20", "--radius", "0.5"], "holds about"),
])  # fmt: skip
def test_cli_refuses_bad_flex_settings_in_one_line_and_writes_nothing(tmp_path, capsys, args,
                                                                      words):  # fmt: skip
    out = tmp_path / "a.npz"
    assert _code(["fill", "builtin:bowl", *args, "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err
    assert not out.exists()
