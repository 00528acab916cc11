"""Fiber–fiber non-penetration (contact.py): the segment distance against a plain version,
the minimum distance after ``no_overlap`` checked brute force, rigidity, containment, the
misfit policies, and the same result on 1 and 2 threads."""

import copy
import inspect
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import reference

import fiberfill as ff
from fiberfill._threads import using_threads
from fiberfill.beyond.contact import ContactParams, contact_state, resolve_contacts
from fiberfill.fit import FitParams
from fiberfill.kernels import contact as ck

#: Distances are compared with this slack (float rounding of the segment distance).
TOL = 1e-9


# --- plain references -------------------------------------------------------------------


def point_segment(p, a, b):
    """Distance from points ``p (N, 3)`` to segments ``a b (N, 3)``."""
    ab = b - a
    den = np.einsum("ij,ij->i", ab, ab)
    t = np.where(den > 0, np.einsum("ij,ij->i", p - a, ab) / np.where(den > 0, den, 1), 0.0)
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def segment_segment(p0, p1, q0, q1):
    """Distance between segments ``p0 p1`` and ``q0 q1`` (each ``(N, 3)``).

    The squared distance is convex on the square ``(s, t) in [0, 1]^2``: its minimum is the
    interior critical point when there is one inside, or else lies on an edge of the
    square, where it is a point-to-segment distance from an endpoint.
    """
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    b = np.einsum("ij,ij->i", d1, d2)
    c = np.einsum("ij,ij->i", d1, r)
    f = np.einsum("ij,ij->i", d2, r)
    det = a * e - b * b
    ok = det > 1e-12 * np.maximum(a * e, 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (b * f - c * e) / det
        t = (a * f - b * c) / det
    inner = ok & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
    s, t = np.where(inner, s, 0), np.where(inner, t, 0)
    d_in = np.linalg.norm(r + s[:, None] * d1 - t[:, None] * d2, axis=1)
    d_in = np.where(inner, d_in, np.inf)
    return np.min(
        [
            d_in,
            point_segment(p0, q0, q1),
            point_segment(p1, q0, q1),
            point_segment(q0, p0, p1),
            point_segment(q1, p0, p1),
        ],
        axis=0,
    )


def min_distance_between_fibers(points, counts, radii, gap=0.0):
    """Brute force over every pair of segments of different fibers: the smallest
    ``distance - (r_f + r_g + gap)``, and the overlap sum of each fiber."""
    off = np.concatenate([[0], np.cumsum(counts)])
    fib = np.repeat(np.arange(len(counts)), counts)
    first = np.ones(len(points), bool)
    first[off[1:] - 1] = False
    seg = np.flatnonzero(first)
    a, b = points[seg], points[seg + 1]
    f = fib[seg]
    worst = np.inf
    overlap = np.zeros(len(counts))
    for i in range(len(seg)):
        other = f > f[i]
        if not other.any():
            continue
        n = int(other.sum())
        d = segment_segment(
            np.broadcast_to(a[i], (n, 3)), np.broadcast_to(b[i], (n, 3)), a[other], b[other]
        )
        need = radii[f[i]] + radii[f[other]] + gap
        worst = min(worst, float((d - need).min()))
        over = np.maximum(0.0, need - d)
        overlap[f[i]] += over.sum()
        np.add.at(overlap, f[other], over)
    return worst, overlap


def rigid(before, after, counts):
    """Largest change of a pairwise vertex distance within any fiber."""
    off = np.concatenate([[0], np.cumsum(counts)])
    worst = 0.0
    for i in range(len(counts)):
        p, q = before[off[i] : off[i + 1]], after[off[i] : off[i + 1]]
        dp = np.linalg.norm(p[:, None] - p[None], axis=-1)
        dq = np.linalg.norm(q[:, None] - q[None], axis=-1)
        worst = max(worst, float(np.abs(dp - dq).max()))
    return worst


# --- the kernels against the references ------------------------------------------------


def test_segment_distance_matches_reference():
    rng = np.random.default_rng(0)
    n = 3000
    p0, p1, q0, q1 = (rng.normal(size=(n, 3)) for _ in range(4))
    # Parallel, collinear and degenerate cases too.
    q1[:300] = q0[:300] + (p1[:300] - p0[:300]) * rng.uniform(-2, 2, (300, 1))
    q0[300:400] = p0[300:400] + 0.5 * (p1[300:400] - p0[300:400])
    q1[300:400] = p0[300:400] + 2.0 * (p1[300:400] - p0[300:400])
    p1[400:450] = p0[400:450]
    q1[450:500] = q0[450:500]
    want = segment_segment(p0, p1, q0, q1)
    got = ck._seg_dist_many(p0, p1, q0, q1)
    np.testing.assert_allclose(got, want, atol=1e-10)
    # The scalar form gives the same bits.
    assert [ck._seg_dist(*p0[i], *p1[i], *q0[i], *q1[i]) for i in range(0, n, 97)] == list(
        got[::97]
    )


def test_contact_state_matches_brute_force():
    rng = np.random.default_rng(1)
    local, _ = ff.crimped_fibers(40, "t2d", 4.0, n_vertices=9, rng=rng)
    counts = np.full(40, 9)
    from fiberfill.place import placement, random_rotations

    pts = placement(local, counts, rng.uniform(-3, 3, (40, 3)), random_rotations(40, rng))
    radii = rng.uniform(0.05, 0.2, 40)
    overlap, clearance = contact_state(pts, counts, radii, gap=0.03)
    worst, want = min_distance_between_fibers(pts, counts, radii, gap=0.03)
    assert (want > 0).sum() > 5  # the case is not trivial
    np.testing.assert_allclose(overlap, want, atol=1e-9)
    assert clearance.min() == pytest.approx(worst, abs=1e-9)


def test_contact_state_rejects_bad_input():
    with pytest.raises(ff.FiberfillError, match="counts sum to"):
        contact_state(np.zeros((5, 3)), [2, 2], 0.1)
    with pytest.raises(ff.FiberfillError, match="gap"):
        contact_state(np.zeros((4, 3)), [2, 2], 0.1, gap=-1)
    with pytest.raises(ff.FiberfillError, match="radii"):
        contact_state(np.zeros((4, 3)), [2, 2], -0.1)
    with pytest.raises(ff.FiberfillError, match="moves_per_round"):
        ContactParams(moves_per_round=0)


# --- the pass on real aggregates -------------------------------------------------------


@pytest.fixture(scope="module")
def crowded():
    """80 fibers of length 6 and radius 0.15 in a sphere of radius 6: many overlap."""
    shape = ff.Sphere(radius=6.0)
    grid = ff.sdf_grid(shape, resolution=32, max_fiber_length=6.0)
    agg = ff.fill(shape, 80, length=6.0, n_vertices=16, radius=0.15, grid=grid, rng=5,
                  measures="none")  # fmt: skip
    return shape, grid, agg


def test_no_overlap_min_distance_and_rigidity(crowded):
    shape, grid, agg = crowded
    before, _ = min_distance_between_fibers(agg.points, agg.counts, agg.radii)
    assert before < 0  # they did overlap
    res = resolve_contacts(agg.points, agg.counts, agg.lengths, agg.radii, grid,
                           rng=np.random.default_rng(0))  # fmt: skip
    kept = np.repeat(res.keep, agg.counts)
    worst, _ = min_distance_between_fibers(res.points, agg.counts[res.keep], agg.radii[res.keep])
    assert worst >= -TOL
    assert res.min_clearance == pytest.approx(worst, abs=1e-9)
    # Rigid: every pairwise vertex distance within a fiber kept (moves and re-placements).
    assert rigid(agg.points[kept], res.points, agg.counts[res.keep]) < 1e-9
    # Fibers that fitted still fit, by the grid and their margin.
    off = np.concatenate([[0], np.cumsum(agg.counts[res.keep])])
    worst_sdf = np.maximum.reduceat(grid.sample(res.points), off[:-1])
    fits = res.fits[res.keep]
    assert fits.mean() > 0.9
    assert (worst_sdf[fits] <= -agg.radii[res.keep][fits] + 1e-9).all()


def test_gap_is_kept(crowded):
    shape, grid, agg = crowded
    res = resolve_contacts(agg.points, agg.counts, agg.lengths, agg.radii, grid,
                           ContactParams(gap=0.1), rng=np.random.default_rng(0))  # fmt: skip
    worst, _ = min_distance_between_fibers(
        res.points, agg.counts[res.keep], agg.radii[res.keep], gap=0.1
    )
    assert worst >= -TOL


def test_keep_policy_keeps_every_fiber_and_counts_overlaps(crowded):
    shape, grid, agg = crowded
    res = resolve_contacts(agg.points, agg.counts, agg.lengths, agg.radii, grid,
                           ContactParams(max_rounds=2, relax_steps=0), FitParams(misfit="keep"),
                           rng=np.random.default_rng(0))  # fmt: skip
    assert res.keep.all()
    _, overlap = min_distance_between_fibers(res.points, agg.counts, agg.radii)
    np.testing.assert_array_equal(res.overlapping, overlap > 0)
    assert res.overlapping.any()  # two rounds are not enough here


def test_drop_policy_leaves_no_overlap(crowded):
    shape, grid, agg = crowded
    res = resolve_contacts(agg.points, agg.counts, agg.lengths, agg.radii, grid,
                           ContactParams(max_rounds=2, relax_steps=0), FitParams(misfit="drop"),
                           rng=np.random.default_rng(0))  # fmt: skip
    assert not res.keep.all()
    worst, _ = min_distance_between_fibers(res.points, agg.counts[res.keep], agg.radii[res.keep])
    assert worst >= -TOL


def test_fill_no_overlap_reports_measures():
    shape = ff.Sphere(radius=6.0)
    agg = ff.fill(shape, 60, length=6.0, n_vertices=16, radius=0.15, no_overlap=True,
                  resolution=32, rng=2)  # fmt: skip
    m = agg.measures
    assert m["overlapping_fibers"] == 0
    assert m["contact_min_clearance"] >= 0
    assert agg.params["contact"]["gap"] == 0.0
    worst, _ = min_distance_between_fibers(agg.points, agg.counts, agg.radii)
    assert worst >= -TOL
    # Without the option, the paper's path is unchanged: no contact measures.
    plain = ff.fill(shape, 60, length=6.0, n_vertices=16, radius=0.15, resolution=32, rng=2)
    assert "overlapping_fibers" not in plain.measures


def test_fill_no_overlap_reports_progress():
    calls = []
    ff.fill(ff.Sphere(radius=6.0), 60, length=6.0, n_vertices=16, radius=0.15,
            no_overlap=True, resolution=32, rng=2, measures="none",
            progress=lambda stage, f: calls.append((stage, f)))  # fmt: skip
    contact = [f for stage, f in calls if stage == "contact"]
    assert len(contact) >= 2  # each round, then the end
    assert contact[-1] == 1.0
    assert all(0.0 <= f <= 1.0 for f in contact)
    # The contact pass runs after the fit.
    assert [stage for stage, _ in calls].index("contact") > [s for s, _ in calls].index("fit")


SCRIPT = textwrap.dedent(
    """
    import hashlib, numpy as np, fiberfill as ff
    from fiberfill.kernels import contact as ck
    # Every kernel splits its work between the threads, however little it has.
    ck.SERIAL_POINTS = ck.SERIAL_VERTICES = ck.SERIAL_SAMPLES = 0
    agg = ff.fill(ff.Sphere(radius=6.0), 80, length=6.0, n_vertices=16, radius=0.15,
                  no_overlap=True, resolution=32, rng=7, measures="none")
    print(hashlib.sha256(agg.points.tobytes()).hexdigest(), agg.n_fibers,
          agg.measures["contact_rounds"])
    # Short fibers in a larger sphere: many blocks of each colour, moved in parallel.
    agg = ff.fill(ff.Sphere(radius=10.0), 1500, length=3.0, n_vertices=12, radius=0.1,
                  no_overlap=True, resolution=48, rng=3, measures="none")
    m = agg.measures
    print(hashlib.sha256(agg.points.tobytes()).hexdigest(), agg.n_fibers,
          m["contact_rounds"], m["contact_moved"], m["overlapping_fibers"])
    # Two rounds, then the collective relaxation (issue 14).
    from fiberfill.beyond.contact import ContactParams
    agg = ff.fill(ff.Sphere(radius=6.0), 80, length=6.0, n_vertices=16, radius=0.15,
                  no_overlap=True, resolution=32, rng=5, measures="none",
                  contact_params=ContactParams(max_rounds=2))
    print(hashlib.sha256(agg.points.tobytes()).hexdigest(), agg.n_fibers,
          agg.measures["contact_replaced"])
    """
)


def test_same_result_on_one_two_and_three_threads():
    out = []
    for threads in ("1", "2", "3"):
        env = dict(os.environ, FIBERFILL_THREADS=threads)
        run = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                             text=True, timeout=300)  # fmt: skip
        assert run.returncode == 0, run.stderr
        out.append(run.stdout.strip())
    assert out[0] == out[1] == out[2]


def test_replace_policy_re_places_rigidly_and_leaves_no_overlap(crowded):
    shape, grid, agg = crowded
    res = resolve_contacts(agg.points, agg.counts, agg.lengths, agg.radii, grid,
                           ContactParams(max_rounds=2, relax_steps=0), FitParams(replace_tries=3),
                           rng=np.random.default_rng(0))  # fmt: skip
    assert res.replaced > 0
    kept = np.repeat(res.keep, agg.counts)
    worst, _ = min_distance_between_fibers(res.points, agg.counts[res.keep], agg.radii[res.keep])
    assert worst >= -TOL
    assert rigid(agg.points[kept], res.points, agg.counts[res.keep]) < 1e-9


# --- the collective relaxation (issue 14) ------------------------------------------------


def test_segment_closest_points_match_reference():
    rng = np.random.default_rng(4)
    p0, p1, q0, q1 = (rng.normal(size=(400, 3)) for _ in range(4))
    q1[:40] = q0[:40]  # a point against a segment
    p1[40:60] = p0[40:60] + 1e-3 * (q1[40:60] - q0[40:60])  # nearly parallel, short
    want = segment_segment(p0, p1, q0, q1)
    s, t = ck._seg_closest_many(p0, p1, q0, q1)
    assert ((s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)).all()
    got = np.linalg.norm(p0 + s[:, None] * (p1 - p0) - q0 - t[:, None] * (q1 - q0), axis=1)
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert ck._seg_closest(*p0[7], *p1[7], *q0[7], *q1[7]) == (s[7], t[7])


def test_relax_step_opens_a_crossing_rigidly():
    """Two straight fibers crossing at their middles, deep in a sphere: one step moves
    both apart along the common normal, rigidly, and reports the depth."""
    grid = ff.sdf_grid(ff.Sphere(radius=10.0), resolution=24)
    x = np.linspace(-2, 2, 9)
    a = np.stack([x, np.zeros(9), np.zeros(9)], axis=1)
    b = np.stack([np.zeros(9), x, np.full(9, 0.1)], axis=1)
    points = np.concatenate([a, b])
    counts = np.array([9, 9])
    offsets = np.array([0, 9, 18])
    radii = np.full(2, 0.1)
    mids = ck.midpoints(points, offsets)
    pad = radii + 0.25
    lo = points.min(axis=0) - 1e-9
    start, seg, fib, dat = ck.segment_hash(mids, offsets, pad, lo, 1.0, np.array([5, 5, 1]))
    out = points.copy()
    depth, touched, hit = np.zeros(2), np.zeros(2, bool), np.zeros(2, bool)
    ck.relax_step(points, out, offsets, counts // 2, np.arange(2), mids, start, seg, fib, dat,
                  lo, 1.0, np.array([5, 5, 1]), pad, radii, 1.0, 0.0, 0.0, radii,
                  np.ones(2, bool), grid.values, grid.origin, float(grid.h), np.full(2, 1.0),
                  1.0, depth, touched, hit)  # fmt: skip
    assert touched.all() and hit.all()
    assert depth[0] == pytest.approx(depth[1]) and depth[0] > 0
    moved = out - points
    assert (moved[:9, 2] < 0).all() and (moved[9:, 2] > 0).all()  # apart along z
    assert rigid(points, out, counts) < 1e-12
    worst_before, _ = min_distance_between_fibers(points, counts, radii)
    worst_after, _ = min_distance_between_fibers(out, counts, radii)
    assert worst_after > worst_before


def test_relaxation_frees_the_crowd_without_re_placements(crowded):
    shape, grid, agg = crowded
    # Two rounds of moves leave fibers overlapping (test_keep_policy_...); the
    # relaxation frees them all without re-placing or dropping any.
    res = resolve_contacts(agg.points, agg.counts, agg.lengths, agg.radii, grid,
                           ContactParams(max_rounds=2), rng=np.random.default_rng(0))  # fmt: skip
    assert res.keep.all() and res.replaced == 0
    worst, _ = min_distance_between_fibers(res.points, agg.counts, agg.radii)
    assert worst >= -TOL
    assert rigid(agg.points, res.points, agg.counts) < 1e-9
    assert (np.maximum.reduceat(grid.sample(res.points), np.r_[0, np.cumsum(agg.counts)[:-1]])
            <= -agg.radii + 1e-9)[res.fits].all()  # fmt: skip


@pytest.fixture(scope="module")
def dense_box():
    """Straight fibers (l = 6, r = 0.15, aspect 20) at 12 % of a 12 x 10 x 8 box: more
    than the pass without relaxation holds (it keeps about 6 %)."""
    shape = ff.Box(half=(6.0, 5.0, 4.0))
    grid = ff.sdf_grid(shape, resolution=32, max_fiber_length=6.0)
    kw = dict(length=6.0, n_vertices=16, radius=0.15, crimp="t1a", grid=grid, rng=3,
              no_overlap=True, fill_fraction=0.12, measures="none")  # fmt: skip
    return shape, grid, kw


def test_dense_fill_has_no_overlap_and_stays_inside(dense_box):
    shape, grid, kw = dense_box
    agg = ff.fill(shape, **kw)
    m = agg.measures
    assert not m["fill_fraction_short"] and m["contact_dropped"] == 0
    assert m["volume_fraction"] == pytest.approx(0.12, abs=0.002)
    worst, _ = min_distance_between_fibers(agg.points, agg.counts, agg.radii)
    assert worst >= -TOL
    # Inside as the fit measures it (every vertex r inside by the grid), and truly inside.
    off = np.r_[0, np.cumsum(agg.counts)[:-1]]
    assert (np.maximum.reduceat(grid.sample(agg.points), off) <= -agg.radii + 1e-9).all()
    assert (shape.sdf(agg.points) < 0).all()
    # Rigid: every fiber is still a straight fiber of its length.
    ends = agg.points[np.r_[off, np.cumsum(agg.counts) - 1].reshape(2, -1)]
    np.testing.assert_allclose(np.linalg.norm(ends[1] - ends[0], axis=1), agg.lengths)


def test_dense_fill_needs_the_relaxation(dense_box):
    shape, grid, kw = dense_box
    agg = ff.fill(shape, contact_params=ContactParams(relax_steps=0), **kw)
    assert agg.measures["fill_fraction_short"]
    assert agg.measures["volume_fraction"] < 0.09


def test_relax_steps_must_be_a_whole_number():
    with pytest.raises(ff.FiberfillError, match="relax_steps"):
        ContactParams(relax_steps=-1)
    with pytest.raises(ff.FiberfillError, match="relax_patience"):
        ContactParams(relax_patience=0)


def test_a_fraction_too_high_sheds_to_about_what_relaxation_holds(dense_box):
    """20 % asked: not held; shedding the most overlapping fibers and relaxing the rest
    keeps more than the 12 % held whole (dropping every leftover at once kept 6 %)."""
    shape, grid, kw = dense_box
    agg = ff.fill(shape, **(kw | {"fill_fraction": 0.2}))
    m = agg.measures
    assert m["fill_fraction_short"]
    assert m["volume_fraction"] > 0.12
    worst, _ = min_distance_between_fibers(agg.points, agg.counts, agg.radii)
    assert worst >= -TOL
    off = np.r_[0, np.cumsum(agg.counts)[:-1]]
    assert (shape.sdf(agg.points) < 0).all()
    assert (np.maximum.reduceat(grid.sample(agg.points), off) <= -agg.radii + 1e-9).mean() > 0.95


# --- the compiled kernels: plain references, thread counts, guards ----------------------------

KERNELS = ("midpoints", "bounds", "segment_hash", "overlap_state", "pose_overlap",
           "conflict_graph", "independent_set", "sweep", "protrusion", "relax_step")  # fmt: skip


@pytest.fixture(scope="module")
def kernel_calls(crowded):
    """The arguments of the first two calls of each contact kernel in real passes over the
    crowded sphere: a re-placement try then the largest free set, and shedding with the
    relaxation."""
    shape, grid, agg = crowded
    calls = {}
    original = {name: getattr(ck, name) for name in KERNELS}

    def recorder(name):
        def call(*args):
            if len(calls.setdefault(name, [])) < 2:
                calls[name].append(copy.deepcopy(args))
            return original[name](*args)

        return call

    mp = pytest.MonkeyPatch()
    for name in KERNELS:
        mp.setattr(ck, name, recorder(name))
    try:
        for params, fit_params in (
            (ContactParams(max_rounds=2, relax_steps=0), FitParams(replace_tries=1)),
            (ContactParams(max_rounds=2), FitParams(misfit="drop")),
        ):
            resolve_contacts(agg.points, agg.counts, agg.lengths, agg.radii, grid, params,
                             fit_params, rng=np.random.default_rng(0))  # fmt: skip
    finally:
        mp.undo()
    assert set(calls) == set(KERNELS)
    return calls


def _bits(result, args):
    """The bytes of a kernel's result and of every array argument (those it writes too)."""
    out = []
    for x in (result if isinstance(result, tuple) else (result,)) + tuple(args):
        if isinstance(x, np.ndarray):
            out.append((x.dtype.str, x.shape, x.tobytes()))
    return out


def test_kernels_give_the_same_bits_on_1_2_and_3_threads(kernel_calls, monkeypatch):
    for key in ("SERIAL_POINTS", "SERIAL_VERTICES", "SERIAL_SAMPLES"):
        monkeypatch.setattr(ck, key, 0)  # split the work however little there is
    for name, calls in kernel_calls.items():
        for args in calls:
            runs = []
            for n in (1, 2, 3):
                a = copy.deepcopy(args)
                with using_threads(n):
                    runs.append(_bits(getattr(ck, name)(*a), a))
            assert runs[0] == runs[1] == runs[2], name


def test_midpoints_bounds_and_hash_match_the_references(kernel_calls):
    for points, offsets in kernel_calls["midpoints"]:
        want = reference.contact_midpoints(points, np.diff(offsets))
        np.testing.assert_array_equal(ck.midpoints(points, offsets), want)
    for (points,) in kernel_calls["bounds"]:
        lo, hi = ck.bounds(points)
        np.testing.assert_array_equal(lo, points.min(axis=0))
        np.testing.assert_array_equal(hi, points.max(axis=0))
    for mids, offsets, pad, lo, cell, dims in kernel_calls["segment_hash"]:
        got = ck.segment_hash(mids, offsets, pad, lo, cell, dims)
        want = reference.contact_segment_hash(mids, np.diff(offsets), pad, lo, cell, dims)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)


def test_conflict_graph_and_independent_set_match_the_references(kernel_calls):
    for args in kernel_calls["conflict_graph"]:
        which, points, _, offsets = args[:4]
        radii, gap, active = args[12:]
        head, nb = ck.conflict_graph(*args)
        want = reference.contact_neighbours(points, np.diff(offsets), radii, gap, active, which)
        assert any(want)  # the case is not trivial
        for t in range(len(which)):
            found = nb[head[t] : head[t + 1]].tolist()
            assert len(found) == len(set(found)) and set(found) == want[t]
        rank = np.argsort(-np.arange(len(which)))
        np.testing.assert_array_equal(
            ck.independent_set(which, head, nb, rank, len(radii)),
            reference.contact_independent_set(which, want, rank, len(radii)),
        )
    for which, head, nb, rank, nf in kernel_calls["independent_set"]:
        lists = [set(nb[head[t] : head[t + 1]].tolist()) for t in range(len(which))]
        np.testing.assert_array_equal(
            ck.independent_set(which, head, nb, rank, nf),
            reference.contact_independent_set(which, lists, rank, nf),
        )


def test_protrusion_and_pose_overlap_match_the_references(crowded, kernel_calls):
    for points, offsets, which, margins, values, origin, h in kernel_calls["protrusion"]:
        want = reference.contact_protrusion(values, origin, h, points, np.diff(offsets),
                                            margins, which)  # fmt: skip
        np.testing.assert_allclose(ck.protrusion(points, offsets, which, margins, values, origin,
                                                 h), want, rtol=1e-12, atol=1e-12)  # fmt: skip
    # The poses of a re-placement try against every segment of the fibers that stay.
    args = kernel_calls["pose_overlap"][0]
    qpoints, qoffsets, qfiber, points = args[:4]
    radii, gap, ignore = args[12:]
    got = ck.pose_overlap(*args)
    counts = crowded[2].counts  # the re-placement try keeps every fiber
    starts = np.concatenate([[0], np.cumsum(counts)])
    keep = np.flatnonzero(~ignore)
    segs = np.concatenate([np.arange(starts[g], starts[g + 1] - 1) for g in keep])
    seg_fiber = np.repeat(keep, counts[keep] - 1)
    for t in range(min(12, len(qfiber))):
        a = np.arange(qoffsets[t], qoffsets[t + 1] - 1)
        i, j = np.repeat(a, len(segs)), np.tile(segs, len(a))
        d = reference.segment_distance(qpoints[i], qpoints[i + 1], points[j], points[j + 1])
        need = radii[qfiber[t]] + radii[np.tile(seg_fiber, len(a))] + gap
        assert got[t] == pytest.approx(np.maximum(0.0, need - d).sum(), abs=1e-9)
    assert (got > 0).any()


@pytest.fixture(scope="module")
def crossing():
    """Valid arguments of every kernel, by parameter name: two straight fibers crossing at
    their middles in a sphere (as test_relax_step_opens_a_crossing_rigidly)."""
    grid = ff.sdf_grid(ff.Sphere(radius=10.0), resolution=16)
    x = np.linspace(-2, 2, 9)
    points = np.concatenate([np.stack([x, 0 * x, 0 * x], axis=1),
                             np.stack([0 * x, x, 0 * x + 0.1], axis=1)])  # fmt: skip
    offsets = np.array([0, 9, 18])
    radii = np.full(2, 0.1)
    pad = radii + 0.25
    mids = ck.midpoints(points, offsets)
    lo, dims = points.min(axis=0) - 1e-9, np.array([5, 5, 1])
    start, seg, fib, dat = ck.segment_hash(mids, offsets, pad, lo, 1.0, dims)
    two = np.arange(2)
    common = dict(points=points, mids=mids, offsets=offsets, start=start, seg=seg, fib=fib,
                  dat=dat, lo=lo, cell=1.0, dims=dims, pad=pad, radii=radii, gap=0.0)  # fmt: skip
    g = dict(values=grid.values, origin=grid.origin, h=float(grid.h))
    per = np.full(2, 0.1)
    args = {
        "midpoints": dict(points=points, offsets=offsets),
        "bounds": dict(points=points),
        "segment_hash": dict(mids=mids, offsets=offsets, pad=pad, lo=lo, cell=1.0, dims=dims),
        "overlap_state": common | dict(which=two),
        "pose_overlap": dict(qpoints=points, qoffsets=offsets, qfiber=two[::-1])
        | common
        | dict(ignore=np.zeros(2, bool)),
        "conflict_graph": dict(which=two) | common | dict(active=np.ones(2, bool)),
        "independent_set": dict(
            which=two, head=np.array([0, 1, 2]), nb=np.array([1, 0]), rank=two, nf=2
        ),
        "sweep": dict(
            points=points,
            mids=mids,
            offsets=offsets,
            fibers=two,
            block_start=np.array([0, 1, 2]),
            colour_start=np.array([0, 1, 2]),
            mid_index=np.array([4, 4]),
            steps=per,
            rot_steps=per,
            margins=per,
            must_fit=np.ones(2, bool),
            reach=per,
        )
        | {
            k: common[k]
            for k in ("start", "seg", "fib", "dat", "lo", "cell", "dims", "pad", "radii", "gap")
        }
        | g
        | dict(k_moves=1, dirty=np.zeros(2, bool), spin=np.array([[0.0, 0, 1], [0, 0, 0]])),
        "protrusion": dict(points=points, offsets=offsets, which=two, margins=per) | g,
        "relax_step": dict(
            points=points,
            out=points.copy(),
            offsets=offsets,
            mid_index=np.array([4, 4]),
            which=two,
            mids=mids,
        )
        | {
            k: common[k]
            for k in ("start", "seg", "fib", "dat", "lo", "cell", "dims", "pad", "radii")
        }
        | dict(scale=1.0, gap=0.0, extra=0.0, margins=radii, must_fit=np.ones(2, bool))
        | g
        | dict(
            cap=np.ones(2),
            damping=1.0,
            depth=np.zeros(2),
            touched=np.zeros(2, bool),
            hit=np.zeros(2, bool),
            spin=np.array([[0.0, 0, 0], [1, 0, 0]]),
        ),
    }
    return args


def _call(name, args):
    """The kernel ``name`` on ``args`` (taken in signature order)."""
    fn = getattr(ck, name)
    return fn(*[args[p] for p in inspect.signature(fn).parameters])


def test_every_kernel_runs_on_the_valid_arguments(crossing):
    assert set(crossing) == set(KERNELS)
    for name, args in crossing.items():
        _call(name, copy.deepcopy(args))
    assert ck.overlap_state(*[crossing["overlap_state"][k] for k in (
        "points", "mids", "offsets", "start", "seg", "fib", "dat", "lo", "cell", "dims", "pad",
        "radii", "gap", "which")])[0].min() > 0  # fmt: skip


def _bad_out(a):
    a["out"] = a["points"]  # the same array: every fiber reads points


BAD = [
    # offsets: from 0, rising, within the points; integers
    ("midpoints", lambda a: a.update(offsets=np.array([1, 9, 18])), "start at 0"),
    ("midpoints", lambda a: a.update(offsets=np.array([0, 9, 9, 18])), "must increase"),
    ("overlap_state", lambda a: a.update(offsets=np.array([0, 9, 19])), "must increase"),
    ("segment_hash", lambda a: a.update(offsets=np.array([0.0, 9.0, 18.0])), "integers"),
    ("midpoints", lambda a: a.update(points=np.zeros((18, 2))), r"\(N, 3\)"),
    ("segment_hash", lambda a: a.update(pad=np.ones(3)), r"pad has shape"),
    ("segment_hash", lambda a: a.update(cell=0.0), "cell"),
    ("segment_hash", lambda a: a.update(dims=np.array([5, 0, 1])), "dims"),
    # fibers a kernel reads through
    ("overlap_state", lambda a: a.update(which=np.array([0, 2])), "which holds 2"),
    ("overlap_state", lambda a: a.update(which=np.array([-1])), "which holds -1"),
    ("protrusion", lambda a: a.update(which=np.array([5])), "which holds 5"),
    ("conflict_graph", lambda a: a.update(which=np.array([3])), "which holds 3"),
    ("relax_step", lambda a: a.update(which=np.array([0, 7]), depth=np.zeros(2)), "which holds"),
    ("pose_overlap", lambda a: a.update(qfiber=np.array([0, 2])), "qfiber holds 2"),
    ("pose_overlap", lambda a: a.update(ignore=np.zeros(3, bool)), "ignore has shape"),
    # the hash
    ("overlap_state", lambda a: a["seg"].__setitem__(0, 17), "seg holds 17"),
    ("overlap_state", lambda a: a["fib"].__setitem__(3, 2), "fib holds 2"),
    ("overlap_state", lambda a: a["start"].__setitem__(-1, 999), "start holds 999"),
    ("overlap_state", lambda a: a["start"].__setitem__(2, -5), "start holds -5"),
    ("overlap_state", lambda a: a.update(dims=np.array([5, 5, 2])), "start has shape"),
    ("overlap_state", lambda a: a.update(dat=a["dat"][:, :3]), "dat has shape"),
    ("conflict_graph", lambda a: a.update(pad=np.ones(3)), "pad has shape"),
    ("pose_overlap", lambda a: a["seg"].__setitem__(1, -1), "seg holds -1"),
    ("sweep", lambda a: a["fib"].__setitem__(0, 9), "fib holds 9"),
    ("relax_step", lambda a: a["seg"].__setitem__(0, 18), "seg holds 18"),
    (
        "overlap_state",
        lambda a: a.update(
            offsets=np.array([0]), which=np.zeros(0, np.int64), pad=np.zeros(0), radii=np.zeros(0)
        ),
        "fib holds",
    ),
    # the graph
    ("independent_set", lambda a: a.update(rank=np.array([0, 2])), "rank holds 2"),
    ("independent_set", lambda a: a.update(nb=np.array([1, 5])), "nb holds 5"),
    ("independent_set", lambda a: a.update(head=np.array([0, 1, 3])), "head holds 3"),
    ("independent_set", lambda a: a.update(head=np.array([0, 2])), "head has shape"),
    ("independent_set", lambda a: a.update(nf=-1), "nf is -1"),
    # the sweep's blocks and its in-place arrays
    ("sweep", lambda a: a.update(fibers=np.array([0, 2])), "fibers holds 2"),
    ("sweep", lambda a: a.update(block_start=np.array([0, 1, 3])), "block_start holds 3"),
    ("sweep", lambda a: a.update(colour_start=np.array([0, 3])), "colour_start holds 3"),
    ("sweep", lambda a: a.update(block_start=np.array([0, 2, 1])), "must not decrease"),
    ("sweep", lambda a: a.update(mid_index=np.array([4, 9])), "mid_index"),
    ("sweep", lambda a: a.update(points=a["points"].astype(np.float32)), "float64 array"),
    ("sweep", lambda a: a.update(points=np.asfortranarray(a["points"])), "C-contiguous"),
    ("sweep", lambda a: a.update(dirty=np.zeros(2, np.int8)), "dirty is int8"),
    ("sweep", lambda a: a.update(dirty=np.zeros(3, bool)), r"dirty is bool \(3,\)"),
    ("sweep", lambda a: a.update(values=np.zeros((4, 4))), "grid values"),
    ("sweep", lambda a: a.update(steps=np.ones(3)), "steps has shape"),
    ("sweep", lambda a: a.update(spin=np.ones((2, 3))), "unit vectors"),
    ("relax_step", lambda a: a.update(spin=np.zeros((3, 3))), r"spin has shape"),
    # the relaxation's in-place arrays
    ("relax_step", _bad_out, "share memory"),
    ("relax_step", lambda a: a.update(out=np.zeros((18, 3), np.float32)), "out is float32"),
    ("relax_step", lambda a: a.update(depth=np.zeros(3)), r"depth is float64 \(3,\)"),
    ("relax_step", lambda a: a.update(hit=np.zeros(2, np.float64)), "hit is float64"),
    ("relax_step", lambda a: a["touched"].setflags(write=False), "writable"),
    ("relax_step", lambda a: a.update(mid_index=np.array([-1, 4])), "mid_index"),
    ("protrusion", lambda a: a.update(values=np.zeros((1, 4, 4))), "grid values"),
    ("protrusion", lambda a: a.update(h=0.0), "spacing"),
    ("sweep", lambda a: a.update(h=1e-320), "spacing"),  # 1 / h is inf
    ("relax_step", lambda a: a.update(origin=np.array([0.0, np.nan, 0.0])), "origin"),
]


@pytest.mark.parametrize("name, spoil, match", BAD, ids=[f"{b[0]}-{i}" for i, b in enumerate(BAD)])
def test_kernels_refuse_bad_arguments(crossing, name, spoil, match):
    args = copy.deepcopy(crossing[name])
    spoil(args)
    with pytest.raises(ValueError, match=match):
        _call(name, args)


def test_kernels_sample_a_nan_point_as_nan(crossing):
    """A NaN vertex (or step) reads no grid node: its sample is NaN, which every comparison
    skips, and the kernels run to the end."""
    a = copy.deepcopy(crossing["protrusion"])
    a["points"] = a["points"].copy()
    a["points"][3, 1] = np.nan
    clean = _call("protrusion", copy.deepcopy(crossing["protrusion"]))
    np.testing.assert_array_equal(_call("protrusion", a), clean)  # NaN > -margin is False
    for spoil in ("points", "steps", "rot_steps"):
        a = copy.deepcopy(crossing["sweep"])
        if spoil == "points":
            a["points"][10, 2] = np.nan
        else:
            a[spoil] = np.full(2, np.nan)
        _call("sweep", a)  # no crash; a NaN pose never wins
    a = copy.deepcopy(crossing["relax_step"])
    a["points"] = a["points"].copy()
    a["points"][2, 0] = np.nan
    _call("relax_step", a)
    assert a["hit"].all()  # the crossing is still found
