"""Fiber–fiber non-penetration (contact.py): the segment distance against a plain version,
the minimum distance after ``no_overlap`` checked brute force, rigidity, containment, the
misfit policies, and the same result on 1 and 2 threads."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import fiberfill as ff
from fiberfill import _contact_kernels as ck
from fiberfill.contact import ContactParams, contact_state, resolve_contacts
from fiberfill.fit import FitParams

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
    got = np.array([ck._seg_dist(*p0[i], *p1[i], *q0[i], *q1[i]) for i in range(n)])
    np.testing.assert_allclose(got, want, atol=1e-10)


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
    from fiberfill.contact import ContactParams
    agg = ff.fill(ff.Sphere(radius=6.0), 80, length=6.0, n_vertices=16, radius=0.15,
                  no_overlap=True, resolution=32, rng=5, measures="none",
                  contact_params=ContactParams(max_rounds=2))
    print(hashlib.sha256(agg.points.tobytes()).hexdigest(), agg.n_fibers,
          agg.measures["contact_replaced"])
    """
)


def test_same_result_on_one_and_two_threads():
    out = []
    for threads in ("1", "2"):
        env = dict(os.environ, NUMBA_NUM_THREADS=threads)
        run = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                             text=True, timeout=300)  # fmt: skip
        assert run.returncode == 0, run.stderr
        out.append(run.stdout.strip())
    assert out[0] == out[1]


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
    got = np.empty(len(p0))
    for i in range(len(p0)):
        s, t = ck._seg_closest(*p0[i], *p1[i], *q0[i], *q1[i])
        assert 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0
        got[i] = np.linalg.norm(p0[i] + s * (p1[i] - p0[i]) - q0[i] - t * (q1[i] - q0[i]))
    np.testing.assert_allclose(got, want, atol=1e-12)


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
