"""Placement and adjustment (paper §3.2.1–3.2.2): the kernel against the plain version,
rigidity, containment, the misfit policies, reproducibility across thread counts."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from reference import covered, fit_one, pose, trilinear

import fiberfill as ff
from fiberfill.crimp import crimped_fibers
from fiberfill.fit import fit, spatial_order
from fiberfill.kernels import fit as _kernels
from fiberfill.place import random_rotations


@pytest.fixture(scope="module")
def sphere_grid():
    shape = ff.Sphere(radius=8.0)
    return shape, ff.sdf_grid(shape, resolution=24, max_fiber_length=10.0)


@pytest.mark.parametrize("levels", [(1.0,), (4.0, 1.0), (3.0, 2.0, 0.5)])
def test_fit_kernel_matches_reference(sphere_grid, levels):
    shape, grid = sphere_grid
    rng = np.random.default_rng(4)
    local, lengths = crimped_fibers(12, "t2d", 6.0, n_vertices=9, rng=rng)
    counts = np.full(12, 9)
    centers = rng.uniform(-7.5, 7.5, (12, 3))
    posed = np.concatenate(
        [
            pose(f, c, r)
            for f, c, r in zip(local.reshape(12, 9, 3), centers, random_rotations(12, rng))
        ]
    )
    offsets = np.arange(13) * 9
    steps = lengths / 8
    rots = steps / (lengths / 2)
    pts = posed.copy()
    moves, status = _kernels.fit_fibers(
        pts,
        offsets,
        np.arange(12),
        counts // 2,
        steps,
        rots,
        np.zeros(12),
        grid.values,
        grid.origin,
        grid.h,
        300,
        np.array(levels),
        np.zeros((12, 0), np.int32),
    )
    sdf = lambda p: trilinear(grid.values, grid.origin, grid.h, p)  # noqa: E731
    assert moves.sum() > 10  # the case exercises the search, not only fitted fibers
    for f in range(12):
        ref_pts, ref_moves, ref_status = fit_one(
            posed[9 * f : 9 * f + 9], sdf, steps[f], rots[f], 0.0, 300, levels
        )
        assert (moves[f], status[f]) == (ref_moves, ref_status)
        np.testing.assert_allclose(pts[9 * f : 9 * f + 9], ref_pts, atol=1e-8)


def test_pose_kernel_matches_reference():
    rng = np.random.default_rng(0)
    local, _ = crimped_fibers(5, "t1j", 4.0, n_vertices=7, rng=rng)
    centers, rots = rng.standard_normal((5, 3)), random_rotations(5, rng)
    got = ff.place.placement(local, np.full(5, 7), centers, rots)
    want = np.concatenate([pose(f, c, r) for f, c, r in zip(local.reshape(5, 7, 3), centers, rots)])
    np.testing.assert_allclose(got, want, atol=1e-12)
    np.testing.assert_allclose(got.reshape(5, 7, 3)[:, 3], centers, atol=1e-12)


def test_pose_in_place_is_the_same_pose():
    rng = np.random.default_rng(1)
    local, _ = crimped_fibers(40, "t2d", 6.0, n_vertices=11, rng=rng)
    centers, rots = rng.standard_normal((40, 3)), random_rotations(40, rng)
    want = ff.place.placement(local, np.full(40, 11), centers, rots)
    got = ff.place.placement(local, np.full(40, 11), centers, rots, out=local)
    assert got is local
    np.testing.assert_array_equal(got, want)
    with pytest.raises(ff.FiberfillError, match="placement out"):
        ff.place.placement(local, np.full(40, 11), centers, rots, out=local[:, :2])


def test_fiber_worst_is_the_sampled_maximum(sphere_grid):
    shape, grid = sphere_grid
    rng = np.random.default_rng(2)
    counts = rng.integers(2, 12, 300)
    offsets = np.concatenate([[0], np.cumsum(counts)])
    points = rng.uniform(-11.0, 11.0, (offsets[-1], 3))  # some beyond the grid's box
    margins = rng.uniform(-0.5, 0.5, 300)
    d = trilinear(grid.values, grid.origin, grid.h, points)
    pick = np.sort(rng.choice(len(points), 100, replace=False))
    worst, inside, near, picked = grid.fiber_worst(points, offsets, margins, 1.5, pick)
    want = [np.max(d[a:b] + m) for a, b, m in zip(offsets[:-1], offsets[1:], margins)]
    np.testing.assert_allclose(worst, want, atol=1e-9)
    np.testing.assert_array_equal(inside, [np.sum(d[a:b] <= 0) for a, b in
                                           zip(offsets[:-1], offsets[1:])])  # fmt: skip
    np.testing.assert_array_equal(near, np.abs(grid.sample(points)) <= 1.5)
    np.testing.assert_array_equal(picked, grid.sample(points[pick]))
    assert grid.fiber_worst(points, offsets, margins)[0].tolist() == worst.tolist()
    # Every vertex, without an index array of them (the fast measures).
    every = grid.fiber_worst(points, offsets, margins, 1.5, "all")
    np.testing.assert_array_equal(every[3], grid.sample(points))
    listed = grid.fiber_worst(points, offsets, margins, 1.5, np.arange(len(points)))
    np.testing.assert_array_equal(every[3], listed[3])
    assert every[0].tolist() == worst.tolist() and np.array_equal(every[2], near)
    with pytest.raises(ValueError):
        grid.fiber_worst(points, offsets, margins, 1.5, "some")


def test_fit_does_not_depend_on_the_order_of_the_fibers(sphere_grid):
    # The fit takes fibers in space order (fit.spatial_order); each is fitted on its own,
    # so shuffling the input shuffles the output and changes nothing else.
    shape, grid = sphere_grid
    rng = np.random.default_rng(3)
    local, lengths = crimped_fibers(500, "t2d", 6.0, n_vertices=9, rng=rng)
    counts = np.full(500, 9)
    posed = ff.place.placement(local, counts, rng.uniform(-7.5, 7.5, (500, 3)),
                               random_rotations(500, rng))  # fmt: skip
    params = ff.FitParams(misfit="keep")
    a = fit(posed, counts, lengths, grid, params, rng=rng, margins=np.zeros(500))
    perm = rng.permutation(500)
    rows = (perm[:, None] * 9 + np.arange(9)).ravel()
    b = fit(posed[rows], counts, lengths[perm], grid, params, rng=rng, margins=np.zeros(500))
    assert a.moves.sum() > 500
    np.testing.assert_array_equal(b.points, a.points[rows])
    np.testing.assert_array_equal(b.moves, a.moves[perm])
    order = spatial_order(rng.uniform(-5, 5, (1000, 3)), np.full(3, -5.0), 0.5)
    np.testing.assert_array_equal(np.sort(order), np.arange(1000))


def test_rotations_are_uniform_and_proper():
    r = random_rotations(20000, np.random.default_rng(0))
    np.testing.assert_allclose(
        np.einsum("nij,nkj->nik", r, r), np.broadcast_to(np.eye(3), r.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(r), 1, atol=1e-12)
    # Uniform on SO(3): each rotated axis is uniform on the sphere, mean ~ 0.
    assert np.abs(r[:, :, 2].mean(axis=0)).max() < 0.03


def _pairwise(points):
    return np.linalg.norm(points[:, :, None] - points[:, None, :], axis=-1)


def test_fit_moves_fibers_rigidly():
    shape = ff.builtin("torus")
    agg = ff.fill(shape, 300, crimp="t1j", length=10.0, rng=7, resolution=48, measures="none")
    local, _ = crimped_fibers(300, "t1j", 10.0, rng=np.random.default_rng(7))
    assert agg.measures["adjusted"] > 50
    np.testing.assert_allclose(
        _pairwise(agg.points.reshape(300, 32, 3)), _pairwise(local.reshape(300, 32, 3)), atol=1e-9
    )


@pytest.mark.parametrize("policy", ["keep", "replace", "drop"])
def test_containment_rises_and_policies(policy):
    shape = ff.builtin("torus")  # thin: many fibers start half outside
    agg = ff.fill(
        shape, 400, length=10.0, rng=3, resolution=48, fit_params=ff.FitParams(misfit=policy)
    )
    m = agg.measures
    assert m["vertex_containment"] > m["grid_vertex_containment_before"] + 0.05
    assert m["vertex_containment"] > 0.99
    if policy == "drop":
        assert m["fiber_containment"] > 0.995 and agg.n_fibers == 400 - m["dropped"]
    else:
        assert agg.n_fibers == 400
    if policy == "replace":
        assert m["fiber_containment"] >= 0.995


def test_a_fiber_that_cannot_fit_stops():
    # A 30-unit straight fiber in a sphere of radius 8 can never fit: it stops on the
    # paper's repeated-pose rule (or the cap), and "drop" removes it.
    shape = ff.Sphere(radius=8.0)
    p = ff.FitParams(misfit="drop", max_moves=500)
    agg = ff.fill(shape, 5, crimp="t1a", length=30.0, rng=1, resolution=24, fit_params=p)
    assert agg.n_fibers == 0 or agg.measures["fiber_containment"] == 1.0
    assert agg.measures["dropped"] == 5
    assert agg.measures["I"] < 500


SCRIPT = textwrap.dedent(
    """
    import hashlib, fiberfill as ff
    agg = ff.fill(ff.builtin("blob"), 3000, crimp="t2d", length=10.0, rng=11, resolution=48,
                  measures="none")
    print(hashlib.sha256(agg.points.tobytes()).hexdigest())
    """
)


def test_same_seed_same_aggregate_on_1_2_and_3_threads():
    outs = []
    for threads in ("1", "2", "3"):
        env = dict(os.environ, FIBERFILL_THREADS=threads)
        run = subprocess.run(
            [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True
        )
        assert run.returncode == 0, run.stderr
        outs.append(run.stdout.strip())
    assert outs[0] == outs[1] == outs[2]


def test_explicit_rotation_step_is_honoured_by_kernel_and_reference(sphere_grid):
    # 45 degrees, beyond the 0.5 rad cap of the default (derived) rotation step: the
    # kernel turns by exactly what was asked, as the plain version does.
    shape, grid = sphere_grid
    rng = np.random.default_rng(8)
    local, lengths = crimped_fibers(6, "t2d", 6.0, n_vertices=9, rng=rng)
    centers = rng.uniform(-7.5, 7.5, (6, 3))
    posed = np.concatenate(
        [
            pose(f, c, r)
            for f, c, r in zip(local.reshape(6, 9, 3), centers, random_rotations(6, rng))
        ]
    )
    params = ff.FitParams(rot_step=np.radians(45.0), schedule=(1.0,))
    steps, rots, margins = params.per_fiber(lengths, np.full(6, 9), np.zeros(6))
    np.testing.assert_allclose(rots, np.radians(45.0))
    pts = posed.copy()
    moves, status = _kernels.fit_fibers(
        pts, np.arange(7) * 9, np.arange(6), np.full(6, 4), steps, rots, margins, grid.values,
        grid.origin, grid.h, 300, np.array([1.0]), np.zeros((6, 0), np.int32),
    )  # fmt: skip
    sdf = lambda p: trilinear(grid.values, grid.origin, grid.h, p)  # noqa: E731
    for f in range(6):
        ref_pts, ref_moves, _ = fit_one(posed[9 * f : 9 * f + 9], sdf, steps[f], rots[f], 0.0, 300)
        assert moves[f] == ref_moves
        np.testing.assert_allclose(pts[9 * f : 9 * f + 9], ref_pts, atol=1e-8)


@pytest.mark.parametrize("levels", [(1.0,), (4.0, 1.0)])
def test_fibers_that_keep_their_axis_turn_only_about_it_as_the_reference_does(sphere_grid,
                                                                              levels):  # fmt: skip
    # The kernel's search with spin (orientation kept) against the plain one, coarse-to-fine
    # and single-level; the fibers' axes do not move, free ones beside them still turn.
    from fiberfill.beyond.orientation import fiber_axes

    shape, grid = sphere_grid
    rng = np.random.default_rng(11)
    local, lengths = crimped_fibers(8, "t2d", 9.0, n_vertices=9, rng=rng)
    centers = rng.uniform(-7.5, 7.5, (8, 3))
    rots = random_rotations(8, rng)
    posed = np.concatenate([pose(f, c, r) for f, c, r in zip(local.reshape(8, 9, 3), centers,
                                                             rots)])  # fmt: skip
    counts = np.full(8, 9)
    spin = fiber_axes(posed, counts)
    spin[::2] = 0.0  # every other fiber turns freely
    params = ff.FitParams(schedule=levels)
    steps, rsteps, margins = params.per_fiber(lengths, counts, np.zeros(8))
    pts = posed.copy()
    moves, status = _kernels.fit_fibers(
        pts, np.arange(9) * 9, np.arange(8), np.full(8, 4), steps, rsteps, margins,
        grid.values, grid.origin, grid.h, 300, np.array(levels), np.zeros((8, 0), np.int32),
        spin,
    )  # fmt: skip
    assert moves[1::2].sum() > 0
    sdf = lambda p: trilinear(grid.values, grid.origin, grid.h, p)  # noqa: E731
    for f in range(8):
        u = None if f % 2 == 0 else spin[f]
        ref, ref_moves, _ = fit_one(posed[9 * f : 9 * f + 9], sdf, steps[f], rsteps[f], 0.0,
                                    300, levels, spin=u)  # fmt: skip
        assert moves[f] == ref_moves
        np.testing.assert_allclose(pts[9 * f : 9 * f + 9], ref, atol=1e-8)
    after = fiber_axes(pts, counts)
    np.testing.assert_allclose(np.abs(np.einsum("fi,fi->f", after, spin)[1::2]), 1.0, atol=1e-9)


def test_default_rotation_step_is_capped_and_named():
    from fiberfill.fit import DEFAULT_ROT_STEP_MAX

    # 4 vertices: one segment is l/3, so l/3 / (l/2) = 0.67 rad > the cap.
    steps, rots, margins = ff.FitParams().per_fiber(np.array([9.0, 9.0]), np.array([4, 32]))
    np.testing.assert_allclose(steps, [3.0, 9.0 / 31])
    np.testing.assert_allclose(rots, [DEFAULT_ROT_STEP_MAX, (9.0 / 31) / 4.5])
    assert margins is None
    _, _, margins = ff.FitParams(margin=0.2).per_fiber(np.ones(2), np.array([4, 4]), np.ones(2))
    np.testing.assert_allclose(margins, 0.2)


def test_rotation_step_out_of_range_is_refused():
    with pytest.raises(ff.FiberfillError, match="rotation step"):
        ff.FitParams(rot_step=np.radians(200.0))


def test_fit_takes_margins_by_name(sphere_grid):
    # A negative margin (fuzz) lets a fiber stick out; it is passed by name, not through
    # the radii.
    _, grid = sphere_grid
    from fiberfill.fit import fit

    local, lengths = crimped_fibers(20, "t2d", 6.0, n_vertices=9, rng=1)
    counts = np.full(20, 9)
    posed = ff.place.placement(
        local, counts, np.zeros((20, 3)), random_rotations(20, np.random.default_rng(2))
    )
    res = fit(posed, counts, lengths, grid, rng=np.random.default_rng(0), margins=np.full(20, -1.0))
    assert res.fits.all()
    with pytest.raises(ff.FiberfillError, match="radii or margins"):
        fit(posed, counts, lengths, grid, rng=np.random.default_rng(0))


def test_coarse_steps_keep_the_outline():
    # The default (4, 1) schedule hands over to the fine step within a step of fitting and
    # backs a fiber out after a coarse fitting move, so fibers stop as close to the
    # surface as the paper's single-step search: the same surface coverage
    # within its sampling error, and the same depth distribution within its noise.
    shape = ff.builtin("blob")
    grid = ff.sdf_grid(shape, max_fiber_length=10.0)
    got = {}
    for sched in ((4.0, 1.0), (1.0,)):
        cov, ks = [], []
        for seed in (1, 2):
            m = ff.fill(shape, 1024, grid=grid, rng=seed, measures="full",
                        fit_params=ff.FitParams(schedule=sched)).measures  # fmt: skip
            cov.append(m["surface_coverage"])
            ks.append(m["depth_ks"])
            se = m["surface_coverage_se"]
        got[sched] = (np.mean(cov), np.mean(ks), se)
    (c4, k4, se), (c1, k1, _) = got[(4.0, 1.0)], got[(1.0,)]
    assert abs(c4 - c1) < 4 * se, got
    assert abs(k4 - k1) < 0.03, got


def test_kernels_give_the_same_result_on_any_number_of_threads():
    # Every kernel of _kernels cuts its items into chunks on threads: each item is computed
    # alone, so one thread, two and three give the same bytes. The inputs are above each
    # kernel's serial threshold.
    from fiberfill._threads import using_threads

    shape = ff.builtin("blob")
    grid = ff.sdf_grid(shape, max_fiber_length=10.0)
    queries = np.random.default_rng(5).uniform(-20, 20, (1 << 15, 3))
    got = []
    for threads in (1, 2, 3):
        with using_threads(threads):
            agg = ff.fill(shape, 3000, grid=grid, rng=7, measures="none")
            hits = _kernels.covered(agg.points, queries, 1.0)
            many = np.repeat(agg.points, 3, axis=0)  # above SERIAL_BELOW points
            depth = _kernels.sample_grid(grid.values, grid.origin, grid.h, many)
            offsets = np.arange(0, len(many) + 1, 32)
            worst = grid.fiber_worst(many, offsets, np.full(len(offsets) - 1, 0.1), 1.0,
                                     np.arange(0, len(many), 5))  # fmt: skip
            rotations = random_rotations(9000, np.random.default_rng(1))
            posed = ff.place.placement(many, np.full(len(offsets) - 1, 32), queries[:9000],
                                       rotations)  # fmt: skip
        got.append((agg.points, agg.counts, hits, depth, *worst, posed))
    assert len(many) >= _kernels.SERIAL_BELOW
    for one, other in zip(got[0], got[1], strict=True):
        np.testing.assert_array_equal(one, other)
    for one, other in zip(got[0], got[2], strict=True):
        np.testing.assert_array_equal(one, other)
    assert 0 < got[0][2].mean() < 1


def _share_of_time_counted(call):
    """``call()`` on this thread while another Python thread counts: how much the counting
    thread counted during the call, against what it counts in the same time while this
    thread sleeps (about 1 where the call releases the GIL; where it held the GIL, the
    counting thread ran only between its Python parts), and how long the call took."""
    import threading
    import time

    stop = threading.Event()
    count = [0]

    def counting():
        while not stop.is_set():
            count[0] += 1

    counter = threading.Thread(target=counting)
    counter.start()
    try:
        time.sleep(0.02)
        c0, t0 = count[0], time.perf_counter()
        time.sleep(0.1)
        c1, t1 = count[0], time.perf_counter()
        call()
        c2, t2 = count[0], time.perf_counter()
    finally:
        stop.set()
        counter.join()
    rate = (c1 - c0) / (t1 - t0)
    return (c2 - c1) / (rate * (t2 - t1)), t2 - t1


@pytest.fixture(scope="module")
def long_calls(sphere_grid):
    """Makers of a call of each kernel of _kernels on an input ``k`` times a base size."""
    _, grid = sphere_grid
    rng = np.random.default_rng(6)
    local, lengths = crimped_fibers(500, "t2d", 6.0, n_vertices=32, rng=rng)
    counts = np.full(500, 32)
    posed = ff.place.placement(local, counts, rng.uniform(-9, 9, (500, 3)),
                               random_rotations(500, rng))  # fmt: skip
    steps, rots, margins = ff.FitParams(schedule=(1.0,)).per_fiber(lengths, counts,
                                                                   np.zeros(500))  # fmt: skip

    def fit(k):
        f = 500 * k
        pts = np.tile(posed, (k, 1))
        args = (np.arange(f + 1) * 32, np.arange(f), np.full(f, 16), np.tile(steps, k),
                np.tile(rots, k), np.tile(margins, k), grid.values, grid.origin, grid.h, 500,
                np.array([1.0]), np.zeros((f, 0), np.int32))  # fmt: skip
        return lambda: _kernels.fit_fibers(pts.copy(), *args)  # a copy: the fit moves them

    def worst(k):
        pts = np.tile(posed, (20 * k, 1))
        off = np.arange(len(pts) // 32 + 1) * 32
        margins = np.zeros(len(off) - 1)
        return lambda: grid.fiber_worst(pts, off, margins, 1.0)

    def pose(k):
        f = 10000 * k
        pts, off, mids = np.tile(posed, (20 * k, 1)), np.arange(f + 1) * 32, np.full(f, 16)
        centers, rotations = np.zeros((f, 3)), np.tile(np.eye(3), (f, 1, 1))
        return lambda: _kernels.pose_fibers(pts, off, mids, centers, rotations, out=pts)

    def crimp(k):
        theta = rng.uniform(-0.5, 0.5, (10000 * k, 30))
        seg = np.ones(len(theta))
        return lambda: _kernels.crimp_polylines(theta, theta, seg, 32)

    def covered(k):
        pts = rng.uniform(-10, 10, (100000, 3))
        queries = rng.uniform(-10, 10, (50000 * k, 3))
        return lambda: _kernels.covered(pts, queries, 0.5)

    def sample(k):
        pts = np.tile(posed, (20 * k, 1))
        return lambda: grid.sample(pts)

    return {"fit_fibers": fit, "fiber_worst": worst, "pose_fibers": pose,
            "crimp_polylines": crimp, "covered": covered, "sample_grid": sample}  # fmt: skip


@pytest.mark.parametrize(
    "kernel",
    ["fit_fibers", "fiber_worst", "pose_fibers", "crimp_polylines", "covered", "sample_grid"],
)
def test_kernels_release_the_gil(long_calls, kernel):
    # A caller's other threads (Blender's UI, a batch worker, the studio's server) keep
    # running while a kernel works: a Python thread counting beside a long kernel call
    # counts about as much as beside a sleep. Were the GIL held, it would count only
    # while the wrapper's Python code runs.
    import time

    from fiberfill._threads import using_threads

    make = long_calls[kernel]
    k = 1
    with using_threads(1):
        while True:
            base = make(min(k, 8))  # beyond 8, the same call k / 8 times
            call = base if k <= 8 else (lambda base=base, r=k // 8: [base() for _ in range(r)])
            t0 = time.perf_counter()
            call()
            if time.perf_counter() - t0 >= 0.15 or k >= 64:
                break
            k *= 2
        for _ in range(3):  # a busy machine may deschedule the counting thread a while
            share, took = _share_of_time_counted(call)
            if share > 0.3:
                break
    assert share > 0.3, (kernel, share, took)


def test_a_forked_child_fills_on_its_own_threads():
    # No pool lives on after a kernel returns (the compiled kernels start and join their
    # threads within the call), so a forked child (multiprocessing's default start on
    # Linux) fills on threads of its own and never waits on its parent's.
    import multiprocessing

    shape = ff.builtin("blob")
    ff.fill(shape, 600, rng=1, measures="none")  # the parent has filled on its threads
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(1) as pool:
        got = pool.apply_async(_fill_count, (600,)).get(timeout=120)
    assert got == 600


def _fill_count(n):
    return ff.fill(ff.builtin("blob"), n, rng=2, measures="none").n_fibers


def test_fills_on_several_threads_at_once_agree():
    # The studio and batch workers fill from their own threads; each kernel call starts
    # its own threads, and every result is the one a lone fill gives.
    import threading

    shape = ff.builtin("blob")
    grid = ff.sdf_grid(shape, max_fiber_length=10.0)
    alone = ff.fill(shape, 3000, grid=grid, rng=5, measures="none").points
    got = {}

    def one(k):
        got[k] = ff.fill(shape, 3000, grid=grid, rng=5, measures="none").points

    workers = [threading.Thread(target=one, args=(k,)) for k in range(4)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(timeout=120)
    assert len(got) == 4
    for points in got.values():
        np.testing.assert_array_equal(points, alone)


def test_threads_setting_reaches_the_kernels(monkeypatch):
    # fill(threads=), set_threads (the CLI's --threads) and FIBERFILL_THREADS, in that order.
    from fiberfill import _threads

    seen = []
    real = _threads.threads
    monkeypatch.setattr(_kernels, "threads", lambda: seen.append(real()) or seen[-1])
    monkeypatch.setenv("FIBERFILL_THREADS", "3")
    assert _threads.threads() == 3
    _threads.set_threads(2)
    try:
        assert _threads.threads() == 2
        with _threads.using_threads(1):
            assert _threads.threads() == 1
        ff.fill(ff.builtin("sphere"), 8, rng=1, measures="none", threads=1)
        assert seen and set(seen) == {1}
        assert _threads.threads() == 2
    finally:
        _threads.set_threads(None)
    for bad in (0, -1, 1.5, "2", True, float("nan"), 257):
        with pytest.raises(ff.FiberfillError, match="threads"):
            ff.fill(ff.builtin("sphere"), 8, rng=1, threads=bad)


def test_covered_matches_reference():
    rng = np.random.default_rng(12)
    points = rng.uniform(-5, 5, (3000, 3))
    for distance in (0.3, 1.0, 7.0):
        queries = rng.uniform(-7, 7, (2000, 3))
        queries[:50] = points[:50] + distance * 0.999 * _unit(rng, 50)  # just within
        queries[50:100] = points[50:100] + distance * 1.001 * _unit(rng, 50)  # nearly
        got = _kernels.covered(points, queries, distance)
        np.testing.assert_array_equal(got, covered(points, queries, distance))
        assert got[:50].all()
    assert not _kernels.covered(points[:0], queries, 1.0).any()
    assert _kernels.covered(points, queries[:0], 1.0).shape == (0,)


def _unit(rng, n):
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _fit_args(sphere_grid, **change):
    """fit_fibers' arguments for 3 fibers of 5 vertices, with ``change`` replacing some."""
    _, grid = sphere_grid
    args = dict(
        points=np.random.default_rng(0).uniform(-3, 3, (15, 3)), offsets=np.arange(4) * 5,
        which=np.arange(3), mids=np.full(3, 2), steps=np.full(3, 0.3), rot_steps=np.full(3, 0.1),
        margins=np.zeros(3), values=grid.values, origin=grid.origin, h=grid.h, max_moves=50,
        levels=np.array([4.0, 1.0]), hist=np.zeros((3, 4), np.int32),
    )  # fmt: skip
    args.update(change)
    return args


BAD_FITS = {
    "points float32": dict(points=np.zeros((15, 3), np.float32)),
    "points not contiguous": dict(points=np.zeros((15, 6))[:, ::2]),
    "points (15, 2)": dict(points=np.zeros((15, 2))),
    "points a list": dict(points=[[0.0, 0.0, 0.0]] * 15),
    "offsets past the points": dict(offsets=np.array([0, 5, 10, 16])),
    "offsets below 0": dict(offsets=np.array([-1, 5, 10, 15])),
    "offsets falling": dict(offsets=np.array([0, 10, 5, 15])),
    "offsets empty": dict(offsets=np.zeros(0, np.int64), which=np.zeros(0, np.int64)),
    "offsets float": dict(offsets=np.arange(4) * 5.0),
    "which past the fibers": dict(which=np.array([0, 3])),
    "which negative": dict(which=np.array([-1])),
    "mid past its fiber": dict(mids=np.array([2, 5, 2])),
    "mid negative": dict(mids=np.array([2, -1, 2])),
    "mids short": dict(mids=np.full(2, 2)),
    "steps short": dict(steps=np.full(2, 0.3)),
    "margins long": dict(margins=np.zeros(4)),
    "levels empty": dict(levels=np.zeros(0)),
    "hist int64": dict(hist=np.zeros((3, 4), np.int64)),
    "hist rows": dict(hist=np.zeros((2, 4), np.int32)),
    "hist 1-d": dict(hist=np.zeros(3, np.int32)),
    "grid spacing 0": dict(h=0.0),
    "grid origin nan": dict(origin=np.array([np.nan, 0.0, 0.0])),
    "grid values 2-d": dict(values=np.zeros((4, 4))),
    "spin not unit": dict(spin=np.ones((3, 3))),
    "spin rows": dict(spin=np.zeros((2, 3))),
    "spin nan": dict(spin=np.full((3, 3), np.nan)),
}


@pytest.mark.parametrize("bad", list(BAD_FITS))
def test_fit_kernel_refuses_bad_input(sphere_grid, bad):
    # Every index the kernel reads with is checked before the compiled code runs.
    args = _fit_args(sphere_grid, **BAD_FITS[bad])
    with pytest.raises(ValueError):
        _kernels.fit_fibers(*args.values())


def test_fit_kernel_with_odd_but_valid_input(sphere_grid):
    # A read-only input, NaN vertices and an empty fiber outside ``which``: no crash, and
    # the fibers beside them are fitted as they are alone.
    args = _fit_args(sphere_grid)
    alone = args["points"].copy()
    _kernels.fit_fibers(alone, *list(args.values())[1:])
    args = _fit_args(sphere_grid)
    args["points"][5:10] = np.nan  # fiber 1
    steps = args["steps"]
    steps.setflags(write=False)
    moves, status = _kernels.fit_fibers(*args.values())
    np.testing.assert_array_equal(args["points"][:5], alone[:5])
    np.testing.assert_array_equal(args["points"][10:], alone[10:])
    args = _fit_args(sphere_grid, offsets=np.array([0, 5, 5, 15]), mids=np.array([2, 0, 5]),
                     which=np.array([0, 2]), hist=np.zeros((2, 3), np.int32))  # fmt: skip
    _kernels.fit_fibers(*args.values())
    args = _fit_args(sphere_grid, which=np.zeros(0, np.int64), hist=np.zeros((0, 3), np.int32))
    assert _kernels.fit_fibers(*args.values())[0].shape == (0,)


def test_other_kernels_refuse_bad_input(sphere_grid):
    _, grid = sphere_grid
    pts = np.zeros((10, 3))
    off = np.array([0, 4, 10])
    rot = np.broadcast_to(np.eye(3), (2, 3, 3))
    bad_calls = [
        lambda: grid.fiber_worst(pts, np.array([0, 4, 11]), np.zeros(2)),
        lambda: grid.fiber_worst(pts, np.array([0, 6, 4]), np.zeros(2)),
        lambda: grid.fiber_worst(pts, off, np.zeros(3)),
        lambda: grid.fiber_worst(pts[:, :2], off, np.zeros(2)),
        lambda: _kernels.fiber_worst(
            grid.values, grid.origin, grid.h, pts, off, np.zeros(2), 1.0, np.array([0.5])
        ),  # fmt: skip
        lambda: _kernels.pose_fibers(pts, off, np.array([2, 6]), np.zeros((2, 3)), rot),
        lambda: _kernels.pose_fibers(pts, off, np.array([-1, 2]), np.zeros((2, 3)), rot),
        lambda: _kernels.pose_fibers(
            pts, np.array([0, 4, 12]), np.array([2, 2]), np.zeros((2, 3)), rot
        ),  # fmt: skip
        lambda: _kernels.pose_fibers(pts, off, np.array([2, 2]), np.zeros((1, 3)), rot),
        lambda: _kernels.pose_fibers(pts, off, np.array([2, 2]), np.zeros((2, 3)), rot[:, :2]),
        lambda: _kernels.pose_fibers(
            pts, off, np.array([2, 2]), np.zeros((2, 3)), rot, out=np.zeros((10, 3), np.float32)
        ),  # fmt: skip
        lambda: _kernels.pose_fibers(
            pts, off, np.array([2, 2]), np.zeros((2, 3)), rot, out=np.zeros((9, 3))
        ),  # fmt: skip
        lambda: _kernels.covered(pts, pts, 0.0),
        lambda: _kernels.covered(pts, pts, np.nan),
        lambda: _kernels.covered(pts, pts[:, :2], 1.0),
        lambda: _kernels.covered(np.array([[0.0, 0, 0], [1e6, 1e6, 1e6]]), pts, 1e-3),
        lambda: _kernels.sample_grid(grid.values, grid.origin, -1.0, pts),
    ]
    for call in bad_calls:
        with pytest.raises(ValueError):
            call()
    # An empty fiber needs no middle vertex; NaN vertices are sampled as NaN.
    out = _kernels.pose_fibers(pts, np.array([0, 0, 10]), np.array([0, 5]), np.ones((2, 3)), rot)
    np.testing.assert_array_equal(out[5], [1.0, 1.0, 1.0])
    nan = np.full((4, 3), np.nan)
    assert np.isnan(grid.sample(nan)).all()
    worst, inside, near, picked = grid.fiber_worst(nan, np.array([0, 4]), np.zeros(1), 1.0,
                                                   np.array([1]))  # fmt: skip
    assert inside[0] == 0 and not near.any() and np.isnan(picked).all()
    assert not _kernels.covered(pts, nan, 1.0).any()
    assert not _kernels.covered(nan, pts, 1.0).any()
