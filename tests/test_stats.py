"""Statistics of an aggregate (stats.py): orientation, crimp, contacts, fill, porosity."""

import json

import numpy as np
import pytest
import reference

import fiberfill as ff
from fiberfill.beyond.stats import (
    contact_pairs,
    joint_angles,
    orientation_tensor,
    solid_share,
    stats,
)
from fiberfill.cli import main
from fiberfill.crimp import PRESETS, crimped_fibers
from fiberfill.kernels import material as mk
from fiberfill.place import placement, random_rotations


def _posed(preset, count, rng, length=10.0, spread=20.0):
    """``count`` fibers of ``preset`` in random poses (no fit: the crimp is untouched)."""
    gen = np.random.default_rng(rng)
    local, lengths = crimped_fibers(count, preset, length, rng=gen)
    counts = np.full(count, 32, np.int64)
    centers = gen.uniform(-spread, spread, (count, 3))
    pts = placement(local, counts, centers, random_rotations(count, gen))
    kind = ff.FiberKind(preset, length, radius=0.1)
    return ff.Aggregate(pts, counts, 0.1, lengths, kinds=np.zeros(count, np.int32),
                        params={"kinds": [kind.as_dict()]})  # fmt: skip


def test_orientation_tensor_along_x_and_isotropic():
    n = 50
    pts = np.zeros((n * 4, 3))
    pts[:, 0] = np.tile(np.arange(4.0), n)
    pts[:, 1] = np.repeat(np.arange(n), 4)
    agg = ff.Aggregate(pts, np.full(n, 4), 0.1, 3.0)
    np.testing.assert_allclose(orientation_tensor(agg.points, agg.segments()),
                               np.diag([1.0, 0, 0]), atol=1e-12)  # fmt: skip
    iso = _posed("t2a", 20000, 1)
    a = orientation_tensor(iso.points, iso.segments())
    np.testing.assert_allclose(a, np.eye(3) / 3, atol=0.01)
    assert np.trace(a) == pytest.approx(1.0)


@pytest.mark.parametrize("name", [n for n in PRESETS if n.startswith("t")])
def test_measured_crimp_lies_in_the_presets_ranges(name):
    c = PRESETS[name]
    agg = _posed(name, 300, 2)
    (entry,) = stats(agg, shape=ff.builtin("sphere"), probes=1000)["crimp"]
    assert entry["bend_in_range"] == 1.0
    b = entry["bend_deg"]
    lo, hi = entry["bend_range_deg"]
    # The ranges are reached, not merely respected: the extremes come within a degree.
    assert b["max"] > hi - 1.0 and b["min"] < lo + 1.0
    if c.theta_min == c.theta_max:
        assert b["std"] < 1e-6
    t = entry["twist_deg"]
    if c.theta_min == c.theta_max == 0:
        assert t["n"] == 0  # straight joints have no bending plane
        assert entry["straightness"]["min"] == pytest.approx(1.0)
        return
    assert entry["twist_in_range"] == 1.0
    if c.phi_max - c.phi_min > 1:
        assert t["max"] > c.phi_max - 1.0 and t["min"] < c.phi_min + 1.0
    else:
        assert t["mean"] == pytest.approx(c.phi_min, abs=1e-6)
    assert 0 < entry["straightness"]["mean"] < 1


def test_twist_sign_follows_the_right_hand_rule():
    # A helix of constant bend and twist: phi = +10 deg measures as +10, not -10.
    agg = _posed("t1f", 5, 3)
    tw = joint_angles(agg.points, agg.counts)["twist"]
    np.testing.assert_allclose(tw, 10.8, atol=1e-6)


def test_segment_distance_matches_the_reference():
    gen = np.random.default_rng(4)
    p0, p1, q0, q1 = gen.normal(size=(4, 2000, 3))
    q1[:200] = q0[:200] + (p1[:200] - p0[:200]) * 0.7  # parallel pairs
    p1[200:300] = p0[200:300]  # a degenerate segment (a point)
    want = reference.segment_distance(p0, p1, q0, q1)
    got = np.array([mk.segment_distance(*x) for x in zip(p0, p1, q0, q1)])
    np.testing.assert_allclose(got, want, atol=1e-9)


@pytest.mark.parametrize("gap", [0.0, 0.3])
def test_contacts_match_brute_force(gap):
    gen = np.random.default_rng(5)
    f, n = 120, 6
    steps = gen.normal(size=(f, n, 3)) * 0.6
    pts = (np.cumsum(steps, axis=1) + gen.uniform(-4, 4, (f, 1, 3))).reshape(-1, 3)
    counts = np.full(f, n)
    radii = gen.uniform(0.05, 0.3, f)
    agg = ff.Aggregate(pts, counts, radii, 3.0)
    got = {tuple(p) for p in contact_pairs(agg, gap).tolist()}
    want = reference.contact_pairs(pts, counts, radii, gap)
    assert len(want) > 50
    assert got == want


def test_solid_points_match_brute_force():
    gen = np.random.default_rng(6)
    f, n = 40, 5
    pts = (np.cumsum(gen.normal(size=(f, n, 3)) * 0.8, axis=1)).reshape(-1, 3)
    radii = gen.uniform(0.1, 0.5, f)
    agg = ff.Aggregate(pts, np.full(f, n), radii, 3.0)
    q = gen.uniform(-4, 4, (5000, 3))
    want = reference.points_in_fibers(q, pts, np.full(f, n), radii)
    assert 100 < want.sum() < 4900
    np.testing.assert_array_equal(solid_share(agg, q), want)


@pytest.fixture(scope="module")
def sphere_fill():
    return ff.fill(ff.builtin("sphere"), 1500, radius=0.2, rng=7, measures="none")


def test_porosity_and_fill_grid_agree_with_the_volume_fraction(sphere_fill):
    s = stats(sphere_fill, probes=100_000, rng=1)
    p = s["porosity"]
    nominal = p["volume_fraction_nominal"]
    assert p["shape_volume"] == pytest.approx(ff.builtin("sphere").exact_volume)
    # Overlaps make the probed solid a little less than the nominal; never more than
    # the nominal plus four standard errors (and the caps).
    assert nominal * 0.9 - 4 * p["stderr"] < p["solid_fraction_probed"]
    assert p["solid_fraction_probed"] < nominal + 4 * p["stderr"]
    g = s["fill_grid"]
    assert g["cells_inside"] > 100
    assert 0.7 * nominal < g["mean"] < 1.6 * nominal
    d = s["depth"]
    assert sum(d["uniform_share"]) == pytest.approx(1.0)
    assert d["vertices_mean"] > 0
    json.dumps(s)


def test_stats_cli_json_text_and_plot(tmp_path, sphere_fill, capsys):
    path = tmp_path / "s.npz"
    ff.write(sphere_fill, path)
    assert main(["stats", str(path), "--json", "--probes", "2000"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["fibers"] == sphere_fill.n_fibers
    assert s["contacts"]["coordination_number"] > 0
    png = tmp_path / "s.png"
    assert main(["stats", str(path), "--probes", "2000", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "coordination number" in out and "porosity" in out
    assert png.stat().st_size > 20_000


def test_fibers_of_one_length_are_one_bar(sphere_fill):
    """Every fiber is 10 long, to their last bits (7.999999999999993 to 8.000000000000009
    for 8): the length histogram, which the stats plot draws, has one bar, not two either
    side of an edge at the length itself."""
    contour = joint_angles(sphere_fill.points, sphere_fill.counts)["contour"]
    assert 0 < np.ptp(contour) < 1e-9  # one length, but for the last bits
    hist = stats(sphere_fill, probes=1000)["length"]["histogram"]
    counts, edges = np.array(hist["counts"]), np.array(hist["edges"])
    (bar,) = np.flatnonzero(counts)
    assert counts[bar] == sphere_fill.n_fibers
    assert edges[bar] < 10.0 < edges[bar + 1]


def test_stats_cli_bad_input_is_one_line(tmp_path, capsys):
    assert main(["stats", str(tmp_path / "missing.npz")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fiberfill: error:") and "\n" not in err
    assert main(["stats", str(tmp_path / "missing.npz"), "--plot", "x.gif"]) == 2
    assert "--plot" in capsys.readouterr().err


def test_stats_without_the_shape_still_counts(sphere_fill):
    agg = ff.Aggregate(sphere_fill.points, sphere_fill.counts, sphere_fill.radii,
                       sphere_fill.lengths, params={"shape": {"name": "gone"}})  # fmt: skip
    s = stats(agg, probes=1000)
    assert s["porosity"] is None and "gone" in s["shape_note"]
    assert s["contacts"]["pairs"] > 0


def test_stats_on_a_real_mesh(tmp_path):
    from conftest import mesh_path

    shape = ff.load_mesh(mesh_path("stanford-bunny-closed-3k.off"), scale_to=50)
    agg = ff.fill(shape, 300, rng=8, resolution=64, measures="none")
    s = stats(agg, probes=5000)  # the mesh is reloaded from the aggregate's parameters
    assert s["shape_note"] is None
    assert s["porosity"]["shape_volume"] == pytest.approx(shape_volume(shape), rel=0.05)
    assert s["depth"]["vertices_quantiles"][0] >= 0


def shape_volume(mesh):
    import trimesh

    return abs(trimesh.Trimesh(mesh.vertices, mesh.faces).volume)


def test_a_fiber_touching_many():
    # One long fiber along x crossed by 150 short ones: past any fixed per-fiber buffer.
    n = 150
    long = np.c_[np.linspace(0, 150, 301), np.zeros(301), np.zeros(301)]
    x = np.repeat(np.arange(n) + 0.5, 2)
    short = np.c_[x, np.tile([-1.0, 1.0], n), np.tile([0.05, 0.05], n)]
    agg = ff.Aggregate(np.vstack([long, short]), [301] + [2] * n, 0.03, 1.0)
    pairs = contact_pairs(agg, 0.0)
    assert len(pairs) == n and set(pairs[:, 0]) == {0}
    assert sorted(pairs[:, 1]) == list(range(1, n + 1))


def test_segment_distance_takes_rows_and_single_segments():
    gen = np.random.default_rng(9)
    p0, p1, q0, q1 = gen.normal(size=(4, 500, 3))
    rows = mk.segment_distance(p0, p1, q0, q1)
    assert rows.shape == (500,)
    one = [mk.segment_distance(*x) for x in zip(p0[:20], p1[:20], q0[:20], q1[:20])]
    assert all(isinstance(d, float) for d in one)
    np.testing.assert_array_equal(rows[:20], one)
    with pytest.raises(ValueError):
        mk.segment_distance(p0, p1, q0, q1[:3])
    with pytest.raises(ValueError):
        mk.segment_distance(p0[:, :2], p1[:, :2], q0[:, :2], q1[:, :2])


def _random_fibers(seed, f=400, n=8, spread=6.0):
    gen = np.random.default_rng(seed)
    steps = gen.normal(size=(f, n, 3)) * 0.5
    pts = (np.cumsum(steps, axis=1) + gen.uniform(-spread, spread, (f, 1, 3))).reshape(-1, 3)
    return ff.Aggregate(pts, np.full(f, n), gen.uniform(0.05, 0.25, f), 3.0), gen


def test_contacts_and_solid_points_do_not_depend_on_the_thread_count():
    from fiberfill._threads import using_threads

    agg, gen = _random_fibers(10)
    q = gen.uniform(-8, 8, (30_000, 3))
    with using_threads(1):
        pairs, solid = contact_pairs(agg, 0.05), solid_share(agg, q)
    assert len(pairs) > 300 and 1000 < solid.sum() < 29_000
    # Sorted by the first fiber, then the second, each pair once.
    assert np.array_equal(pairs, np.unique(pairs, axis=0)) and (pairs[:, 0] < pairs[:, 1]).all()
    for t in (2, 3):
        with using_threads(t):
            assert np.array_equal(contact_pairs(agg, 0.05), pairs)
            assert np.array_equal(solid_share(agg, q), solid)


def test_segment_hash_is_a_stable_sort_by_cell():
    agg, _ = _random_fibers(11, f=50)
    seg = agg.segments()
    starts = seg[:, 0].copy()
    lo = agg.points.min(axis=0) - 1e-9
    dims = np.array([4, 5, 3], np.int64)
    cell = float((agg.points.max(axis=0) - lo).max()) / 3.0
    order, first = mk.segment_hash(agg.points, starts, lo, cell, dims)
    mid = 0.5 * (agg.points[starts] + agg.points[starts + 1])
    c = np.clip(((mid - lo) / cell).astype(np.int64), 0, dims - 1)
    key = (c[:, 0] * dims[1] + c[:, 1]) * dims[2] + c[:, 2]
    assert np.array_equal(order, np.argsort(key, kind="stable"))
    assert np.array_equal(first, np.r_[0, np.cumsum(np.bincount(key, minlength=60))])


def test_kernels_refuse_bad_indices_before_native_code():
    agg, gen = _random_fibers(12, f=20, n=4)
    pts, seg = agg.points, agg.segments()
    starts = seg[:, 0].copy()
    rs = np.full(len(starts), 0.1)
    lo, cell, dims = pts.min(axis=0), 1.0, np.array([3, 3, 3])
    order, first = mk.segment_hash(pts, starts, lo, cell, dims)
    q = gen.uniform(-3, 3, (10, 3))
    assert mk.points_in_fibers(q, pts, starts, rs, lo, cell, dims, order, first).shape == (10,)
    seg_off = np.arange(0, len(starts) + 1, 3)
    fib = np.repeat(np.arange(20), 3)
    bad_starts = starts.copy()
    bad_starts[5] = len(pts) - 1  # its segment's end vertex would be past the points
    bad_order = order.copy()
    bad_order[0] = len(starts)
    bad_first = first.copy()
    bad_first[-1] = len(starts) + 1
    calls = [
        lambda: mk.segment_hash(pts, bad_starts, lo, cell, dims),
        lambda: mk.segment_hash(pts, starts - 1, lo, cell, dims),
        lambda: mk.segment_hash(pts, starts, lo, cell, [3, 0, 3]),
        lambda: mk.segment_hash(pts, starts, lo, 0.0, dims),
        lambda: mk.segment_hash(pts, starts, lo, np.nan, dims),
        lambda: mk.segment_hash(pts, starts, lo, cell, [1 << 20] * 3),
        lambda: mk.segment_hash(pts, starts.astype(float), lo, cell, dims),
        lambda: mk.segment_hash(pts[:, :2], starts, lo, cell, dims),
        lambda: mk.points_in_fibers(q, pts, starts, rs, lo, cell, dims, bad_order, first),
        lambda: mk.points_in_fibers(q, pts, starts, rs, lo, cell, dims, order, bad_first),
        lambda: mk.points_in_fibers(q, pts, starts, rs, lo, cell, dims, order[:-1], first),
        lambda: mk.points_in_fibers(q, pts, starts, rs, lo, cell, dims, order, first[:-1]),
        lambda: mk.points_in_fibers(q, pts, starts, rs[:-1], lo, cell, dims, order, first),
        lambda: mk.points_in_fibers(q, pts, bad_starts, rs, lo, cell, dims, order, first),
        lambda: mk.contact_pairs(pts, starts, seg_off + 1, fib, rs, 0.0, lo, cell, dims),
        lambda: mk.contact_pairs(pts, starts, seg_off, fib[:-1], rs, 0.0, lo, cell, dims),
        lambda: mk.contact_pairs(pts, starts, seg_off, fib, rs, np.inf, lo, cell, dims),
        lambda: mk.contact_pairs(pts, bad_starts, seg_off, fib, rs, 0.0, lo, cell, dims),
        lambda: mk.contact_pairs(pts, starts, seg_off[:0], fib, rs, 0.0, lo, cell, dims),
        lambda: mk.contact_pairs(pts, starts[:, None], seg_off, fib, rs, 0.0, lo, cell, dims),
    ]
    for i, call in enumerate(calls):
        with pytest.raises(ValueError):
            call()
            pytest.fail(f"call {i} did not raise")
    pairs = mk.contact_pairs(pts, starts, seg_off, fib, rs, 0.0, lo, cell, dims)
    assert pairs.dtype == np.int64 and pairs.shape[1] == 2
    none = mk.contact_pairs(pts, starts, seg_off, fib, rs * 0.0, 0.0, lo, cell, dims)
    assert none.dtype == np.int64 and none.shape == (0, 2)


def test_kernels_take_non_finite_points_without_crashing():
    agg, gen = _random_fibers(13, f=30, n=5)
    pts = agg.points.copy()
    pts[[3, 17, 40]] = [[np.nan, 0, 0], [np.inf, 1, 1], [1e300, -1e300, 0]]
    seg = agg.segments()
    starts = seg[:, 0].copy()
    rs = np.full(len(starts), 0.2)
    lo, cell, dims = np.full(3, -5.0), 1.0, np.array([10, 10, 10])
    order, first = mk.segment_hash(pts, starts, lo, cell, dims)
    assert np.array_equal(np.sort(order), np.arange(len(starts)))
    q = np.vstack([gen.uniform(-5, 5, (100, 3)), [[np.nan, 0, 0], [-np.inf, 0, 0]]])
    hit = mk.points_in_fibers(q, pts, starts, rs, lo, cell, dims, order, first)
    assert not hit[-2:].any()
    seg_off = np.arange(0, len(starts) + 1, 4)
    fib = np.repeat(np.arange(30), 4)
    mk.contact_pairs(pts, starts, seg_off, fib, rs, 0.0, lo, cell, dims)


def test_stats_of_a_settled_flexible_fill(tmp_path, capsys):
    """Fibers settled on a box's floor: every cell wholly inside is empty (no CV, which
    crashed the printed table), and the fill's measures of deformation are shown."""
    from fiberfill import cli

    path = tmp_path / "felt.npz"
    assert cli.main(["fill", "builtin:box", "-n", "30", "--vertices", "16", "--flex", "1",
                     "--settle", "--resolution", "32", "--seed", "2", "-o", str(path),
                     "-q"]) == 0  # fmt: skip
    s = ff.stats(ff.read(path), probes=2000)
    assert s["fill_grid"]["cv"] is None and s["fill_grid"]["mean"] == 0.0
    d = s["deformation"]
    assert d["flex_bend_max_deg"] >= d["flex_bend_mean_deg"] > 0 and d["flex_stretch_max"] < 1e-3
    assert 0 <= d["flex_bend_excess_deg"] <= 0.2 and d["flex_bend_max_deg"] <= 45.2
    png = tmp_path / "felt.png"
    assert cli.main(["stats", str(path), "--probes", "2000", "--plot", str(png)]) == 0
    assert png.stat().st_size > 20_000
    out = capsys.readouterr().out
    assert "(CV -)" in out and "flex: bend change (deg)" in out and "largest stretch" in out
    assert "beyond the allowance" in out
    rigid = ff.fill(ff.builtin("sphere"), 16, rng=1, measures="none")
    assert ff.stats(rigid, probes=2000)["deformation"] is None
