"""Placement and adjustment (paper §3.2.1–3.2.2): the kernel against the plain version,
rigidity, containment, the misfit policies, reproducibility across thread counts."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from reference import fit_one, pose, trilinear

import fiberfill as ff
from fiberfill import _kernels
from fiberfill.crimp import crimped_fibers
from fiberfill.fit import fit, spatial_order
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


def test_same_seed_same_aggregate_on_1_and_2_threads():
    outs = []
    for threads in ("1", "2"):
        env = dict(os.environ, NUMBA_NUM_THREADS=threads)
        run = subprocess.run(
            [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True
        )
        assert run.returncode == 0, run.stderr
        outs.append(run.stdout.strip())
    assert outs[0] == outs[1]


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
    # fit_fibers, crimp_polylines and covered cut their items into chunks on threads:
    # every item is computed alone, so one thread and two give the same bytes.
    import numba

    shape = ff.builtin("blob")
    grid = ff.sdf_grid(shape, max_fiber_length=10.0)
    queries = np.random.default_rng(5).uniform(-20, 20, (1 << 15, 3))
    got = []
    for threads in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
        numba.set_num_threads(threads)
        try:
            agg = ff.fill(shape, 3000, grid=grid, rng=7, measures="none")
            hits = _kernels.covered(agg.points, queries, 1.0)
            many = np.repeat(agg.points, 3, axis=0)  # above SERIAL_BELOW points
            depth = _kernels.sample_grid(grid.values, grid.origin, grid.h, many)
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        got.append((agg.points, hits, depth))
    assert len(many) >= _kernels.SERIAL_BELOW
    for one, two in zip(*got, strict=True):
        np.testing.assert_array_equal(one, two)
    assert 0 < got[0][1].mean() < 1


def test_threaded_kernels_release_the_gil():
    # A caller's other threads (Blender's UI, a batch worker) run while a fill works.
    ranges = (_kernels._fit_range, _kernels._crimp_range, _kernels._covered_range,
              _kernels._pose_range)  # fmt: skip
    for kernel in ranges:
        assert kernel.targetoptions.get("nogil") is True, kernel


def test_a_forked_child_fills_on_its_own_threads():
    # The thread pool does not survive fork(); a child (multiprocessing's default start on
    # Linux) must not wait on its parent's threads.
    import multiprocessing

    shape = ff.builtin("blob")
    ff.fill(shape, 600, rng=1, measures="none")  # the parent's pool exists
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(1) as pool:
        got = pool.apply_async(_fill_count, (600,)).get(timeout=120)
    assert got == 600


def _fill_count(n):
    return ff.fill(ff.builtin("blob"), n, rng=2, measures="none").n_fibers


def test_fills_on_several_threads_at_once_share_the_pool():
    # The studio and batch workers fill from their own threads; each call takes chunks
    # itself and shares the pool, and every result is the one a lone fill gives.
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
    for bad in (0, -1, 1.5, "2", True, float("nan")):
        with pytest.raises(ff.FiberfillError, match="threads"):
            ff.fill(ff.builtin("sphere"), 8, rng=1, threads=bad)
