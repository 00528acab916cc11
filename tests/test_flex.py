"""Flexible fibers (beyond/flex.py, ``--flex``, ``--settle``): the elastic energy and its
gradient against the plain reference, and the relaxation's rules."""

import numpy as np
import pytest
from reference import flex_energy, flex_gradient, joint_angles, keep_bends, keep_lengths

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


def _bent(n_fibers, crimp, n, noise, seed):
    """Crimped fibers ``(rest, x, offsets)``, x the rest moved by ``noise``."""
    rng = np.random.default_rng(seed)
    rest, _ = crimped_fibers(n_fibers, crimp, 5.0, n_vertices=n, rng=rng)
    return rest, rest + rng.normal(0, noise, rest.shape), np.arange(n_fibers + 1) * n


@pytest.mark.parametrize("crimp", ["t2d", "helix"])
def test_the_allowance_barrier_and_its_gradient_are_the_references(crimp):
    rest, x, off = _bent(3, crimp, 9, 0.08, 2)
    angles = fk.flex_rest(rest, off)
    change = np.abs(joint_angles(x[:9])[0] - joint_angles(rest[:9])[0])[1:-1]
    allow = float(np.sort(change)[2:4].mean())  # joints on both sides, none at its kink
    for kb, kt, kl in ((0.0, 0.0, 3.0), (1.0, 0.77, 2.0)):
        energy, grad = fk.flex_energy(x, off, angles, kb, kt, kl, allow)
        for f in range(3):
            rows = slice(9 * f, 9 * f + 9)
            want = flex_energy(x[rows], rest[rows], kb, kt, kl, allow)
            assert energy[f] == pytest.approx(want, abs=1e-12) and want > 0
            np.testing.assert_allclose(grad[rows], flex_gradient(x[rows], rest[rows], kb, kt, kl,
                                                                 allow), atol=1e-6)  # fmt: skip
    # no barrier where nothing is beyond: an allowance of pi is the plain energy
    np.testing.assert_array_equal(fk.flex_energy(x, off, angles, 1.0, 0.5, 9.0, np.pi)[0],
                                  fk.flex_energy(x, off, angles, 1.0, 0.5)[0])  # fmt: skip


def test_the_step_projections_are_the_references():
    # No descent (eta 0), no momentum, no wall (a margin far inside out): the step is five
    # rounds of the bend allowance's projection and the lengths' sweeps.
    from fiberfill.beyond.contact_pass import segment_lengths, snapshot

    rest, x, off = _bent(3, "t2d", 12, 0.1, 4)
    angles = fk.flex_rest(rest, off)
    seg = np.linalg.norm(np.diff(rest[:12], axis=0), axis=1).mean() * np.ones(3)
    grid = ff.sdf_grid(ff.Box(half=(50.0, 50.0, 50.0)), resolution=16)
    radii, allow = np.full(3, 0.1), np.radians(10.0)
    mids, hsh = snapshot(x, off, radii + 0.5 * segment_lengths(x, off), 5.0)
    out, zero = x.copy(), np.zeros(3)
    _, _, _, _, strain, excess = fk.flex_step(
        x, x, out, off, np.arange(3), mids, *hsh.args(), radii, 0.0, 0.0, False, np.full(3, -1e3),
        grid.values, grid.origin, grid.h, angles, seg, 1.0, 0.77, zero, allow, zero, zero,
        np.ones(3), zero, 0.0, 4, True,
    )  # fmt: skip
    for f in range(3):
        rows = slice(12 * f, 12 * f + 12)
        th0 = joint_angles(rest[rows])[0]
        y = x[rows]
        assert (np.abs(joint_angles(y)[0] - th0) > allow).any()  # something to project
        for _ in range(5):
            y = keep_lengths(keep_bends(y, th0, allow), seg[f], 4)
        np.testing.assert_allclose(out[rows], y, atol=1e-9)
        lengths = np.linalg.norm(np.diff(y, axis=0), axis=1)
        assert strain[f] == pytest.approx(np.abs(lengths / seg[f] - 1).max(), abs=1e-9)
        beyond = max(0.0, (np.abs(joint_angles(y)[0] - th0) - allow)[1:-1].max())
        assert excess[f] == pytest.approx(beyond, abs=1e-9) and excess[f] < np.radians(1.0)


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


def test_the_insertion_packs_the_box_at_8_percent_and_is_the_same_on_any_thread_count():
    # Issue 23: rods 25 long, 0.2 thick in the box at 8 %; relaxed at once they kept 5 %.
    box, runs = ff.builtin("box"), []
    for n in (1, 2):
        agg = ff.fill(box, fill_fraction=0.08, crimp="t1a", length=25.0, radius=0.2, rng=1,
                      no_overlap=True, flex=1.0, threads=n, measures="none")  # fmt: skip
        runs.append(agg.points.tobytes())
    m = agg.measures
    assert runs[0] == runs[1]
    assert m["volume_fraction"] >= 0.0799 and not m["fill_fraction_short"]
    assert m["overlapping_fibers"] == 0 and m["flex_dropped"] == 0
    _, clear = contact_state(agg.points, agg.counts, agg.radii)
    assert clear.min() >= 0  # touching at most (>= 0.98 x 2r asked)
    assert m["flex_stretch_max"] <= 1e-3 and m["flex_bend_excess_deg"] <= 0.1 + 1e-9
    grid = ff.sdf_grid(box, resolution=128, max_fiber_length=25.0)
    assert grid.fiber_worst(agg.points, agg.offsets, agg.radii)[0].max() <= 1e-6


def test_thin_parts_keep_more_fibers_when_they_bend():
    # A slab 0.8 thick: crimped fibers 10 long wander more than that; rigid ones that cannot
    # lie flat are dropped, flexible ones flatten in.
    slab = ff.Box(half=(20.0, 20.0, 0.4))
    kept = {}
    for flex in (None, 2.0):
        agg = ff.fill(slab, 400, crimp="t1j", length=10.0, radius=0.1, rng=5, flex=flex,
                      fit_params=ff.FitParams(misfit="drop"), measures="none")  # fmt: skip
        kept[flex] = agg.n_fibers
    assert kept[2.0] > 3 * kept[None], kept  # measured: 397 against 103
    # and not by stretching them: before, this stopped after one step, 17 % stretched
    m = agg.measures
    assert m["flex_stretch_max"] <= 1e-3 and m["flex_converged"] and m["flex_steps"] > 10
    seg = np.linalg.norm(np.diff(agg.points, axis=0), axis=1)
    inner = np.ones(len(seg), bool)
    inner[np.cumsum(agg.counts)[:-1] - 1] = False  # not the gaps between fibers
    assert np.ptp(seg[inner]) <= 2e-3 * seg[inner].max()  # t1j: one segment length
    # and within the allowance (45 degrees): the one step's wall projection had left bends
    # 67 degrees from their rest
    assert m["flex_bend_max_deg"] <= 45.1 and m["flex_bend_excess_deg"] <= 0.1
    assert agg.params["flex"]["allowance"] == 45.0


def test_a_tight_allowance_is_honoured_in_a_thin_slab():
    # The fitted fibers that stick out of the slab bend in, each joint within 5 degrees of
    # its rest (checked here against the reference's angles), every segment within 0.1 %.
    slab = ff.Box(half=(20.0, 20.0, 0.4))
    agg = ff.fill(slab, 60, crimp="t1j", length=10.0, radius=0.1, rng=5,
                  fit_params=ff.FitParams(misfit="keep"), measures="none")  # fmt: skip
    grid = ff.sdf_grid(slab, resolution=128, max_fiber_length=10.0)
    before = grid.fiber_worst(agg.points, agg.offsets, agg.radii)[0]
    assert (before > 1e-3).sum() > 10  # many stick out as fitted
    r = relax(agg.points, agg.counts, agg.radii, grid, agg.radii.copy(),
              FlexParams(stiffness=2.0, allowance=5.0))  # fmt: skip
    assert r.converged and r.bend_excess_deg.max() <= 0.1 and r.stretch.max() < 1e-3
    assert grid.fiber_worst(r.points, agg.offsets, agg.radii)[0].max() <= 1e-6
    worst = 0.0
    for f in range(agg.n_fibers):
        rows = slice(agg.offsets[f], agg.offsets[f + 1])
        change = np.abs(joint_angles(r.points[rows])[0] - joint_angles(agg.points[rows])[0])
        worst = max(worst, np.degrees(change.max()))
    assert 4.0 < worst <= 5.1 and worst == pytest.approx(r.bend_change_deg.max(), abs=1e-6)


@pytest.mark.parametrize("drop", [True, False])
def test_a_fiber_settles_on_the_floor(drop):
    grid = ff.sdf_grid(BOX, resolution=64, max_fiber_length=10)
    x = np.c_[np.linspace(-5, 5, 21), np.zeros(21), np.zeros(21)]
    r = relax(x, np.array([21]), np.array([0.5]), grid, np.array([0.5]),
              FlexParams(up="y", drop=drop), contacts=True)  # fmt: skip
    np.testing.assert_allclose(r.points[:, 1], -18 + 0.5, atol=0.02)  # on the floor, flat
    # (laid down, it is first laid flat: its ends level, here across the fall)
    r = relax(x, np.array([21]), np.array([0.5]), grid, np.array([0.5]),
              FlexParams(up="-x", drop=drop, flat=False), contacts=True)  # fmt: skip
    assert r.points[:, 0].max() <= 25 - 0.5 + 1e-6 and r.points[:, 0].max() > 24.0
    # standing on its end, its full length (its weight squeezed it 8 % before ``finish``)
    assert r.stretch.max() <= 1e-3 and np.ptp(r.points[:, 0]) > 10 * (1 - 1e-3)


@pytest.fixture(scope="module")
def poured():
    """60 noodles fitted in the bowl and laid down (``--settle``'s default way)."""
    bowl = ff.builtin("bowl")
    kinds = ff.load_recipe("noodles").kinds
    agg = ff.fill(bowl, 60, kinds=kinds, rng=4, measures="none")
    grid = ff.sdf_grid(bowl, resolution=96, max_fiber_length=34.0)
    return agg, grid


def test_the_lay_down_piles_fibers_without_overlap_within_the_wall_and_the_allowance(poured):
    agg, grid = poured
    r = relax(agg.points, agg.counts, agg.radii, grid, agg.radii.copy(), FlexParams(up="y"),
              contacts=True)  # fmt: skip
    assert (r.depth <= 0).sum() >= 58  # measured: every one found room
    _, clear = contact_state(r.points, agg.counts, agg.radii)
    assert clear[r.depth <= 0].min() >= 0.0  # touching, never crossing
    assert r.stretch.max() <= 1e-3 and r.reverted == 0
    assert grid.fiber_worst(r.points, agg.offsets, agg.radii)[0].max() <= 1e-6
    assert r.bend_change_deg.max() <= 45.2 and r.bend_change_deg.max() > 5.0  # they bent
    # They fell: from all over the bowl (y -15 to 10) to its bottom half, lying flat.
    assert np.median(r.points[:, 1]) < np.median(agg.points[:, 1]) - 5
    assert np.median(r.points[:, 1]) < -8
    ends = r.points[agg.offsets[1:] - 1] - r.points[agg.offsets[:-1]]
    tilt = np.degrees(np.arcsin(np.abs(ends[:, 1]) / np.linalg.norm(ends, axis=1)))
    assert np.median(tilt) < 30  # fitted at random, a median of 30 degrees


def test_the_lay_down_is_the_same_on_any_thread_count(poured):
    agg, grid = poured
    runs = []
    for n in (1, 2):
        with _threads.using_threads(n):
            runs.append(relax(agg.points, agg.counts, agg.radii, grid, agg.radii.copy(),
                              FlexParams(up="y", drop_steps=60), contacts=True).points)  # fmt: skip
    assert runs[0].tobytes() == runs[1].tobytes()


def test_the_lay_down_in_parts_is_the_lay_down_in_one(poured, monkeypatch):
    agg, grid = poured
    runs, seen = [], []
    for parts in (1, 7):
        monkeypatch.setattr("fiberfill.beyond.lay_down.PARTS", parts)
        p = FlexParams(up="y", drop_steps=60)
        r = relax(agg.points, agg.counts, agg.radii, grid, agg.radii.copy(), p, contacts=True,
                  progress=seen.append)  # fmt: skip
        runs.append(r.points)
    assert runs[0].tobytes() == runs[1].tobytes()
    assert seen[0] == 1.0 and len(seen) == 8 and seen[-1] == 1.0 and seen[1] < seen[2]


def test_a_full_shape_drops_what_finds_no_room_and_says_so(caplog):
    # A box 6 deep, 12 across: 100 fibers 10 long, 0.5 thick pile to its lid (the capacity
    # check's bound lets them through); what finds no room is dropped, with one warning.
    box = ff.Box(half=(6.0, 3.0, 6.0))
    with caplog.at_level("WARNING", logger="fiberfill"):
        agg = ff.fill(box, 100, crimp="t1e", length=10.0, radius=0.5, n_vertices=16, rng=2,
                      settle="y", measures="none")  # fmt: skip
    m = agg.measures
    assert 0 < m["flex_dropped"] == 100 - agg.n_fibers
    assert m["overlapping_fibers"] == 0 and m["contact_dropped"] == 0
    said = [r.getMessage() for r in caplog.records if "no room" in r.getMessage()]
    assert len(said) == 1 and f"{m['flex_dropped']} of 100 fibers" in said[0]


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
    # A noodle folded flat (180 degrees from its rest) before the allowance was held.
    assert agg.measures["flex_bend_max_deg"] <= 45.2 and agg.measures["flex_stretch_max"] < 1e-3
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
    (["--flex", "1", "--flex-allowance", "200"], "allowance is 200.0; it must be in [0, 180]"),
    (["--flex", "1", "--flex-allowance", "-1"], "allowance is -1.0; it must be in [0, 180]"),
    (["--settle", "--flex-allowance", "nan"], "not a finite number"),
    (["--flex-allowance", "10"], "applies to fibers that bend"),
])  # fmt: skip
def test_cli_refuses_bad_flex_settings_in_one_line_and_writes_nothing(tmp_path, capsys, args,
                                                                      words):  # fmt: skip
    out = tmp_path / "a.npz"
    assert _code(["fill", "builtin:bowl", *args, "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err
    assert not out.exists()
