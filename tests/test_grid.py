"""The signed distance grid of the core (SPEC §3): accuracy against analytic shapes,
the outside extension, the sign on the holed bunny, the sampling kernel."""

import numpy as np
import pytest
from reference import trilinear

import fiberfill as ff


@pytest.mark.parametrize("name", ["sphere", "torus", "capsule"])
def test_grid_matches_analytic_distance(name):
    # Bound stated in docs/method.md: within two cells of the surface the trilinear grid is
    # within 0.05 h of the exact distance on smooth shapes; anywhere inside the box, 0.6 h
    # (the largest errors sit on the medial axis, where the distance has a kink).
    shape = ff.builtin(name)
    grid = ff.sdf_grid(shape, resolution=64, max_fiber_length=10.0)
    lo, hi = grid.bounds
    p = np.random.default_rng(0).uniform(lo, hi, (100_000, 3))
    exact = shape.sdf(p)
    err = np.abs(grid.sample(p) - exact)
    assert err[np.abs(exact) < 2 * grid.h].max() < 0.05 * grid.h
    assert err.max() < 0.6 * grid.h


def test_grid_is_padded_for_the_fibers():
    shape = ff.builtin("sphere")
    grid = ff.sdf_grid(shape, resolution=50, max_fiber_length=12.0)
    lo, hi = grid.bounds
    slo, shi = shape.bounds
    assert np.all(slo - lo >= 6.0 + 2 * grid.h - 1e-9)
    assert np.all(hi - shi >= 6.0 + 2 * grid.h - 1e-9)


def test_outside_the_grid_the_value_keeps_growing():
    shape = ff.builtin("sphere")
    grid = ff.sdf_grid(shape, resolution=32)
    direction = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    t = np.linspace(0, 500, 2001)
    values = grid.sample(t[:, None] * direction)
    assert np.all(np.diff(values) > 0)
    far = t[:, None] * direction
    # An upper bound of the true distance, never below it: a fiber tip is pulled back.
    assert np.all(values >= shape.sdf(far) - 1e-3)


def test_sampling_kernel_matches_reference():
    rng = np.random.default_rng(2)
    values = rng.standard_normal((7, 9, 5)).astype(np.float32)
    origin = np.array([-1.0, 2.0, 0.5])
    grid = ff.SDFGrid(values, origin, 0.7)
    lo, hi = grid.bounds
    p = rng.uniform(lo - 3, hi + 3, (5000, 3))
    np.testing.assert_allclose(grid.sample(p), trilinear(values, origin, 0.7, p), atol=1e-9)
    # At the nodes, the grid returns the node values exactly.
    idx = np.array([[0, 0, 0], [6, 8, 4], [3, 4, 2]])
    np.testing.assert_allclose(grid.sample(origin + 0.7 * idx), values[tuple(idx.T)], atol=1e-6)


def test_sign_of_the_holed_bunny(bunny50):
    shape, grid = bunny50
    rng = np.random.default_rng(1)
    lo, hi = grid.bounds
    p = rng.uniform(lo, hi, (40_000, 3))
    exact = shape.sdf(p)
    g = grid.sample(p)
    # Across the open holes of the base the sign flips on the holes' disks, away from any
    # triangle; "deep" and "far" are therefore more than 2.5 units (5 % of the size) away.
    deep, far = exact < -2.5, exact > 2.5
    assert deep.sum() > 1000 and far.sum() > 1000
    assert np.all(g[deep] < 0)
    assert np.all(g[far] > 0)
    # Far outside the grid box, in every direction.
    d = rng.standard_normal((500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    assert np.all(grid.sample(0.5 * (lo + hi) + 200 * d) > 100)


def test_flat_meshes_are_rejected():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    with pytest.raises(ff.FiberfillError, match="flat"):
        ff.Mesh(v, [[0, 1, 2], [1, 3, 2]])


def test_scale_to_sets_the_largest_side(tmp_path):
    from conftest import mesh_path

    mesh = ff.load_mesh(mesh_path("stanford-bunny-closed-3k.off"), scale_to=50)
    lo, hi = mesh.bounds
    assert (hi - lo).max() == pytest.approx(50.0)
