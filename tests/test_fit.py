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
    agg = ff.fill(shape, 300, crimp="t1j", length=10.0, rng=7, resolution=48, measure=False)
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
                  measure=False)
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
