"""Signed distance grids of meshes and point clouds: kernels against the naive references,
accuracy against analytic shapes, sign against a brute-force winding number on real meshes,
robustness on bad meshes, rejection of open sheets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import reference_sdf as ref
import trimesh

import fiberfill as ff
from fiberfill import sdf
from fiberfill.kernels import sdf as _sdf_kernels

ROOT = Path(__file__).resolve().parents[1]
MESHES = ROOT.parent / "shared" / "meshes"
ALL_MESHES = [
    "stanford-bunny.ply",
    "stanford-bunny-watertight.obj",
    "stanford-bunny-closed-3k.off",
    "stanford-dragon-res3.obj",
    "stanford-dragon-watertight.obj",
    "spot.obj",
    "armadillo.obj",
    "teapot.obj",
    "fertility.off",
    "kitten.ply",
    "bob.obj",
    "lucy.obj",
]


def mesh_path(name: str) -> Path:
    """A real test mesh from ../shared/meshes, or skip with the reason."""
    path = MESHES / name
    if not path.is_file():
        pytest.skip(f"test mesh {path} is absent (../shared/meshes is not beside the repository)")
    return path


@pytest.fixture(autouse=True)
def _tmp_cache(tmp_path, monkeypatch):
    """Every test here caches into its own tmp folder, never the user's."""
    monkeypatch.setenv("FIBERFILL_CACHE_DIR", str(tmp_path / "cache"))


def _sphere_mesh(subdivisions=5, radius=20.0):
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return ff.Mesh(s.vertices, s.faces, "sphere")


def _torus_mesh():
    t = trimesh.creation.torus(
        major_radius=18.0, minor_radius=7.0, major_sections=192, minor_sections=64
    )
    return ff.Mesh(t.vertices, t.faces, "torus")


# --- kernels against the references -------------------------------------------------------


def test_triangle_distance_matches_reference():
    rng = np.random.default_rng(3)
    p = rng.normal(size=(400, 3)) * 2
    tris = [rng.normal(size=(3, 3)) for _ in range(40)]
    a = rng.normal(size=3)
    tris += [np.array([a, a, a + 1.0]), np.array([a, a + 1.0, a + 2.0]), np.array([a, a, a])]
    for t in tris:
        V = np.ascontiguousarray(t, dtype=np.float64)
        F = np.array([[0, 1, 2]], np.int64)
        got = np.sqrt(_sdf_kernels.point_triangle_dist2(p, V, F, np.zeros(len(p), np.int64)))
        np.testing.assert_allclose(got, ref.triangle_distance(p, *t), rtol=1e-9, atol=1e-9)


def test_band_distance_matches_brute_force():
    mesh = _sphere_mesh(subdivisions=2, radius=5.0)
    origin, h, dims = sdf._grid_nodes(*mesh.bounds, 16, 0.0)
    radius = sdf.BAND_CELLS * h
    dist2, tri = _sdf_kernels.band_distance(
        mesh.vertices, mesh.faces, origin, h, np.asarray(dims, np.int64), radius
    )
    nodes = sdf._node_points(origin, h, dims, 0, dims[0])
    want = ref.mesh_distance(nodes, mesh.vertices, mesh.faces).reshape(tuple(dims))
    band = want <= radius
    assert band.any()
    # Inside the band every node has the exact distance and a triangle at that distance.
    np.testing.assert_allclose(np.sqrt(dist2[band]), want[band], rtol=1e-9, atol=1e-9)
    assert (tri[band] >= 0).all()
    # Outside it, what was found is an upper bound.
    found = np.isfinite(dist2) & ~band
    assert (np.sqrt(dist2[found]) >= want[found] - 1e-9).all()


def test_exact_grid_nodes_match_brute_force_distance_and_winding():
    mesh = _sphere_mesh(subdivisions=2, radius=5.0)
    g = ff.sdf_grid(mesh, resolution=16, max_fiber_length=4.0, cache=False)
    idx = np.argwhere(np.ones(g.shape, bool))
    # Every node near the surface, a sample of the rest.
    near_idx = idx[np.abs(g.values.reshape(-1)) <= 4 * g.h]
    rest = np.random.default_rng(0).choice(len(idx), 1500, replace=False)
    idx = np.concatenate([near_idx, idx[rest]])
    nodes = g.origin + g.h * idx
    d = ref.mesh_distance(nodes, mesh.vertices, mesh.faces)
    w = ref.winding_number(nodes, mesh.vertices, mesh.faces)
    want = np.where(w > 0.5, -d, d)
    got = g.values[tuple(idx.T)]
    near = np.abs(want) <= sdf.BAND_CELLS * g.h
    assert near.sum() > 500
    np.testing.assert_allclose(got[near], want[near], atol=1e-5)
    # Far from the surface: never below the true distance, within a cell of it.
    err = np.abs(got[~near]) - np.abs(want[~near])
    assert err.min() > -1e-5 and err.max() < g.h
    np.testing.assert_array_equal(np.sign(got), np.sign(want))


def test_winding_reference_matches_igl():
    import igl

    mesh = _sphere_mesh(subdivisions=2, radius=5.0)
    p = np.random.default_rng(0).uniform(-7, 7, size=(300, 3))
    np.testing.assert_allclose(
        ref.winding_number(p, mesh.vertices, mesh.faces),
        igl.winding_number(mesh.vertices, mesh.faces, p),
        atol=1e-9,
    )


def test_nearest_vertex_grid_matches_brute_force():
    rng = np.random.default_rng(5)
    P = rng.normal(size=(300, 3))
    P = 4 * P / np.linalg.norm(P, axis=1, keepdims=True)
    N = P / 4
    cloud = ff.PointCloud(P, N)
    g = ff.sdf_grid(cloud, resolution=16, max_fiber_length=2.0, cache=False)
    nodes = g.origin + g.h * np.argwhere(np.ones(g.shape, bool))
    want = ref.nearest_vertex_sdf(nodes, cloud.points, cloud.normals).reshape(g.shape)
    near = np.abs(want) <= sdf.BAND_CELLS * g.h
    np.testing.assert_allclose(g.values[near], want[near], atol=1e-5)
    err = np.abs(g.values[~near]) - np.abs(want[~near])
    assert err.min() > -1e-5 and err.max() < g.h
    # The shape's own sdf is the same formula, exactly.
    np.testing.assert_allclose(cloud.sdf(nodes[:500]), want.reshape(-1)[:500], atol=1e-9)


def _random_udf(shape, seed):
    return (np.random.default_rng(seed).random(shape) * 3).astype(np.float32)


@pytest.mark.parametrize("shape", [(21, 17, 19), (24, 2, 9), (1, 5, 6)])
@pytest.mark.parametrize("s", [1, 2, 4])
def test_cell_kernels_match_reference(shape, s):
    rng = np.random.default_rng(sum(shape) + s)
    udf = _random_udf(shape, s)
    surf = _sdf_kernels.surface_cells(udf, s, 0.4)
    np.testing.assert_array_equal(surf, ref.surface_cells(udf, s, 0.4))
    np.testing.assert_array_equal(
        _sdf_kernels.cell_nodes(surf, s, *shape), ref.cell_nodes(surf, s, *shape)
    )
    # Corners inside, outside, between, and not evaluated (NaN): two decided cells may then
    # disagree on a shared node, where the serial order's later cell wins.
    wc = rng.choice([0.0, 0.05, 0.5, 0.95, 1.0, np.nan], size=tuple(n + 1 for n in surf.shape))
    for dtype in (np.float32, np.float64):
        got = _sdf_kernels.classify_cells(wc.astype(dtype), surf, s, *shape, 0.4, 0.6)
        assert got.dtype == np.int8
        np.testing.assert_array_equal(got, ref.classify_cells(wc, surf, s, *shape, 0.4, 0.6))


@pytest.mark.parametrize("shape", [(21, 17, 19), (24, 2, 9), (6, 7, 8)])
def test_sign_kernels_match_reference(shape):
    rng = np.random.default_rng(sum(shape))
    h = 0.7
    udf = _random_udf(shape, 1)
    surf2 = _sdf_kernels.surface_cells(udf, 2, 0.5)
    np.testing.assert_array_equal(
        _sdf_kernels.fine_needs(udf, surf2, h), ref.fine_needs(udf, surf2, h)
    )
    sign = rng.integers(-1, 2, size=shape).astype(np.int8)
    sign[rng.random(shape) < 0.6] = 0
    want = ref.sign_from_corner(udf, sign, h)
    got = sign.copy()
    assert _sdf_kernels.sign_from_corner(udf, got, h) is got
    np.testing.assert_array_equal(got, want)
    wgrid = rng.choice([0.0, 0.2, 0.52, 0.9, 1.0, np.nan], size=shape).astype(np.float32)
    A = rng.random((40, 3)) * np.array(shape) * h
    B = A + rng.normal(size=A.shape)
    B[:2] = A[:2]  # zero-length edges
    want = ref.sign_from_corner_open(udf, sign, wgrid, h, A, B, 0.02)
    got = sign.copy()
    assert _sdf_kernels.sign_from_corner_open(udf, got, wgrid, h, A, B, 0.02) is got
    np.testing.assert_array_equal(got, want)
    assert (got != sign).any()
    for values in (udf.copy(), udf.astype(np.float64)):
        want = np.where(sign < 0, -values, values)
        assert _sdf_kernels.apply_sign(values, sign) is values
        np.testing.assert_array_equal(values, want)


def test_band_nearest_point_matches_brute_force():
    rng = np.random.default_rng(4)
    P = rng.normal(size=(60, 3)) * 2
    P[1] = P[0]  # a tie: the first point wins
    origin, h, dims, radius = np.array([-4.0, -3.0, -5.0]), 0.5, (17, 13, 21), 1.2
    dist2, idx = _sdf_kernels.band_nearest_point(P, origin, h, np.asarray(dims), radius)
    want_d, want_i = ref.band_nearest_point(P, origin, h, dims, radius)
    np.testing.assert_allclose(dist2, want_d, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(idx, want_i)
    assert idx.dtype == np.int32 and not (idx == 1).any()


# --- threads and the GIL --------------------------------------------------------------------


def _grids_on(threads, build):
    from fiberfill import _threads

    out = []
    for n in threads:
        with _threads.using_threads(n):
            out.append(build())
    return out


@pytest.mark.parametrize("which", ["teapot", "sphere", "cloud"])
def test_grid_independent_of_thread_count(which):
    # The teapot is open (sign_from_corner_open), the sphere closed (sign_from_corner), the
    # cloud takes the nearest-vertex kernels; each grid has > 2**15 nodes, so runs threaded.
    if which == "teapot":
        shape = ff.load_mesh(mesh_path("teapot.obj"), scale_to=50)
    elif which == "sphere":
        shape = _sphere_mesh(subdivisions=3)
    else:
        s = trimesh.creation.icosphere(subdivisions=4, radius=20.0)
        shape = ff.PointCloud(s.vertices, s.vertex_normals, "cloud")
    grids = _grids_on([1, 2, 3], lambda: ff.sdf_grid(shape, resolution=40, cache=False))
    assert grids[0].values.size > 2**15
    for g in grids[1:]:
        assert g.values.tobytes() == grids[0].values.tobytes()


def _arrays(result):
    return list(result) if isinstance(result, tuple) else [result]


def test_kernels_independent_of_thread_count():
    rng = np.random.default_rng(8)
    shape = (41, 37, 45)
    udf = _random_udf(shape, 2)
    surf4 = _sdf_kernels.surface_cells(udf, 4, 0.3)
    wc = rng.choice([0.0, 0.5, 1.0, np.nan], size=tuple(n + 1 for n in surf4.shape))
    sign = rng.integers(-1, 2, size=shape).astype(np.int8)
    sign[rng.random(shape) < 0.6] = 0
    wgrid = rng.random(shape).astype(np.float32)
    A = rng.random((50, 3)) * 20
    B = A + rng.normal(size=A.shape)
    p = rng.normal(size=(40_000, 3))
    V = rng.normal(size=(500, 3))
    F = rng.integers(0, 500, size=(300, 3))
    tri = rng.integers(0, 300, size=len(p))
    calls = [
        lambda: _sdf_kernels.surface_cells(udf, 2, 0.3),
        lambda: _sdf_kernels.cell_nodes(surf4, 4, *shape),
        lambda: _sdf_kernels.classify_cells(wc, surf4, 4, *shape, 0.4, 0.6),
        lambda: _sdf_kernels.fine_needs(udf, surf4, 0.5),
        lambda: _sdf_kernels.sign_from_corner(udf, sign.copy(), 0.5),
        lambda: _sdf_kernels.sign_from_corner_open(udf, sign.copy(), wgrid, 0.5, A, B, 0.02),
        lambda: _sdf_kernels.apply_sign(udf.copy(), sign),
        lambda: _sdf_kernels.point_triangle_dist2(p, V, F, tri),
        lambda: _sdf_kernels.band_distance(V, F, -np.ones(3) * 3, 0.1, np.array(shape), 0.3),
        lambda: _sdf_kernels.band_nearest_point(V, -np.ones(3) * 3, 0.1, np.array(shape), 0.3),
        lambda: _sdf_kernels.nearest_vertex_sdf(p, V, V, tri),
    ]
    for call in calls:
        one, *more = _grids_on([1, 2, 3], call)
        for r in more:
            for a, b in zip(_arrays(one), _arrays(r), strict=True):
                assert a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _runs_beside(call):
    """Whether a Python thread kept counting in the middle of ``call()``'s run."""
    import threading
    import time

    stamps = []
    stop = threading.Event()

    def count():
        while not stop.is_set():
            stamps.append(time.perf_counter())

    t = threading.Thread(target=count)
    t.start()
    while not stamps:
        time.sleep(0.001)
    t0 = time.perf_counter()
    call()
    t1 = time.perf_counter()
    stop.set()
    t.join()
    assert t1 - t0 > 0.05, "the call was too short to tell"
    lo, hi = t0 + 0.25 * (t1 - t0), t0 + 0.75 * (t1 - t0)
    return sum(lo < s < hi for s in stamps)


def test_kernels_release_the_gil():
    from fiberfill import _threads

    rng = np.random.default_rng(0)
    p = rng.normal(size=(3_000_000, 3))
    V = rng.normal(size=(3, 3))
    F = np.array([[0, 1, 2]])
    mesh = _sphere_mesh(subdivisions=4)
    origin, h, dims = sdf._grid_nodes(*mesh.bounds, 200, 0.0)
    shape = (40, 40, 40)
    udf = _random_udf(shape, 0) + 2.0
    sign = np.zeros(shape, np.int8)
    wgrid = np.zeros(shape, np.float32)
    A = rng.random((4000, 3)) * 100 + 200
    calls = [
        lambda: _sdf_kernels.point_triangle_dist2(p, V, F, np.zeros(len(p), np.int64)),
        lambda: _sdf_kernels.band_distance(mesh.vertices, mesh.faces, origin, h, dims, 3 * h),
        lambda: _sdf_kernels.sign_from_corner_open(udf, sign, wgrid, 1.0, A, A + 1.0, 0.02),
    ]
    with _threads.using_threads(1):
        for call in calls:
            assert _runs_beside(call) > 100


# --- the kernels' guards ----------------------------------------------------------------------


def test_kernel_guards_reject_bad_input():
    V = np.random.default_rng(0).normal(size=(4, 3))
    F = np.array([[0, 1, 2], [1, 2, 3]])
    p = np.zeros((5, 3))
    origin, dims = np.zeros(3), np.array([4, 5, 6])
    with pytest.raises(ValueError, match="F holds indices"):
        _sdf_kernels.band_distance(V, F + 1, origin, 0.5, dims, 1.0)
    with pytest.raises(ValueError, match="F holds indices"):
        _sdf_kernels.band_distance(V, F - 1, origin, 0.5, dims, 1.0)
    with pytest.raises(ValueError, match="tri holds indices"):
        _sdf_kernels.point_triangle_dist2(p, V, F, np.full(5, 2))
    with pytest.raises(ValueError, match="tri has shape"):
        _sdf_kernels.point_triangle_dist2(p, V, F, np.zeros(4, np.int64))
    with pytest.raises(ValueError, match="dims"):
        _sdf_kernels.band_distance(V, F, origin, 0.5, np.array([4, -5, 6]), 1.0)
    with pytest.raises(ValueError, match="spacing"):
        _sdf_kernels.band_distance(V, F, origin, 0.0, dims, 1.0)
    with pytest.raises(ValueError, match="idx holds indices"):
        _sdf_kernels.nearest_vertex_sdf(p, V, V, np.full(5, 4))
    # far_distance: a nearest band node off the grid, or one without a triangle.
    dist2, tri = _sdf_kernels.band_distance(V, F, origin - 2.0, 0.5, dims, 0.5)
    r2 = 0.25
    far = dist2 > r2
    ix, iy, iz = (np.zeros(dims, np.int32) for _ in range(3))
    good = np.argwhere(~far)[0]
    ix[:], iy[:], iz[:] = good
    _sdf_kernels.far_distance(V, F, origin - 2.0, 0.5, dist2, tri, r2, ix, iy, iz)
    bad = ix.copy()
    bad[far] = dims[0]
    with pytest.raises(ValueError, match="off the grid"):
        _sdf_kernels.far_distance(V, F, origin - 2.0, 0.5, dist2, tri, r2, bad, iy, iz)
    with pytest.raises(ValueError, match="off the grid"):
        _sdf_kernels.far_distance(V, F, origin - 2.0, 0.5, dist2, tri, r2, ix, iy - 1, iz)
    no_tri = np.full(dims, -1, np.int32)
    with pytest.raises(ValueError, match="no triangle"):
        _sdf_kernels.far_distance(V, F, origin - 2.0, 0.5, dist2, no_tri, r2, ix, iy, iz)
    with pytest.raises(ValueError, match="integer"):
        _sdf_kernels.far_distance(V, F, origin - 2.0, 0.5, dist2, tri, r2, ix[:2], iy, iz)
    # nearest_vertex_grid: nodes whose nearest point is -1 (no band) or past the points.
    d2, idx = _sdf_kernels.band_nearest_point(V, origin, 0.5, dims, 0.5)
    for bad_idx in (np.full(dims, -1, np.int32), np.full(dims, 4, np.int32)):
        with pytest.raises(ValueError, match="off the point set"):
            _sdf_kernels.nearest_vertex_grid(V, V, origin, 0.5, d2, bad_idx, 0.25, ix, iy, iz)
    # The cell kernels: a stride of 0, corners too few for the cells.
    udf = _random_udf((6, 7, 8), 0)
    with pytest.raises(ValueError, match="stride"):
        _sdf_kernels.surface_cells(udf, 0, 0.5)
    surf = _sdf_kernels.surface_cells(udf, 2, 0.5)
    with pytest.raises(ValueError, match="corners"):
        _sdf_kernels.classify_cells(np.zeros(surf.shape), surf, 2, 6, 7, 8, 0.4, 0.6)
    # In-place arrays must be the kernel's own (a converted copy would take the writes).
    with pytest.raises(ValueError, match="int8"):
        _sdf_kernels.sign_from_corner(udf, np.zeros(udf.shape, np.int64), 1.0)
    with pytest.raises(ValueError, match="C-contiguous"):
        _sdf_kernels.sign_from_corner(udf, np.zeros((8, 7, 6), np.int8).T, 1.0)
    with pytest.raises(ValueError, match="shape"):
        _sdf_kernels.sign_from_corner(udf, np.zeros((6, 7, 9), np.int8), 1.0)
    frozen = udf.copy()
    frozen.flags.writeable = False
    with pytest.raises(ValueError, match="writeable"):
        _sdf_kernels.apply_sign(frozen, np.zeros(udf.shape, np.int8))
    with pytest.raises(ValueError, match="wgrid"):
        _sdf_kernels.sign_from_corner_open(
            udf, np.zeros(udf.shape, np.int8), udf[:5], 1.0, V, V, 0.02
        )


def test_no_numba():
    import fiberfill.kernels.sdf as mod

    assert "numba" not in Path(mod.__file__).read_text()


# --- accuracy against analytic shapes -----------------------------------------------------

# Largest error over random points, in cells: (within two cells of the surface, farther).
# Measured at resolution 64: exact 0.016/0.47 (sphere), 0.033/0.56 (torus);
# nearest-vertex 0.12/0.31, 0.21/0.53. Far from the surface the grid's own trilinear
# error at the medial axis (the sphere's centre, the torus's core circle) dominates.
BOUNDS = {"exact": (0.08, 0.9), "nearest-vertex": (0.4, 0.9)}


@pytest.mark.parametrize("method", ["exact", "nearest-vertex"])
@pytest.mark.parametrize("which", ["sphere", "torus"])
def test_accuracy_against_analytic(which, method):
    mesh, exact = (
        (_sphere_mesh(), ff.Sphere(20.0)) if which == "sphere" else (_torus_mesh(), ff.Torus())
    )
    g = ff.sdf_grid(mesh, resolution=64, max_fiber_length=10.0, method=method, cache=False)
    lo, hi = g.bounds
    p = lo + np.random.default_rng(0).random((100_000, 3)) * (hi - lo)
    d = exact.sdf(p)
    err = np.abs(g.sample(p) - d) / g.h
    near = np.abs(d) <= 2 * g.h
    near_bound, far_bound = BOUNDS[method]
    assert err[near].max() < near_bound
    assert err[~near].max() < far_bound
    # Outside the grid the value keeps growing (SPEC §3).
    far = np.array([[hi[0] + 30.0, 0.0, 0.0]])
    assert g.sample(far)[0] > g.sample(np.array([[hi[0], 0.0, 0.0]]))[0] + 29.0


def test_nearest_vertex_subdivides_closed_mesh():
    mesh = _sphere_mesh(subdivisions=1, radius=20.0)
    info = {}
    P, N = sdf.dense_surface(mesh, 2.0, info)
    assert info["loop_levels"] >= 1 and info["loop_skipped"] is None
    assert info["mean_edge"] <= 2.0 or info["loop_levels"] == sdf.NV_MAX_LEVELS
    np.testing.assert_allclose(np.linalg.norm(N, axis=1), 1.0)
    # Outward normals on a sphere.
    assert (np.einsum("ij,ij->i", P, N) > 0).all()


def test_nearest_vertex_skips_subdivision_on_boundary():
    s = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    holed = ff.Mesh(s.vertices, s.faces[5:], "holed")
    info = {}
    sdf.dense_surface(holed, 0.1, info)
    assert info["loop_levels"] == 0 and "boundary" in info["loop_skipped"]


# --- real meshes: sign against a brute-force winding number -------------------------------


@pytest.mark.parametrize("name", ALL_MESHES)
def test_sign_agrees_with_winding_number(name):
    import igl

    mesh = ff.load_mesh(mesh_path(name), scale_to=50)
    g = ff.sdf_grid(mesh, resolution=48, max_fiber_length=10.0, cache=False)
    rng = np.random.default_rng(7)
    # Random grid nodes: the build's sign, free of interpolation.
    idx = rng.integers(0, np.array(g.shape), size=(1500, 3))
    nodes = g.origin + g.h * idx
    inside = igl.winding_number(mesh.vertices, mesh.faces, nodes) > 0.5
    node_agree = np.mean((g.values[tuple(idx.T)] < 0) == inside)
    assert node_agree > 0.999, f"{name}: node sign agreement {node_agree:.4f}"
    # Random points in the shape's box, read through the grid (interpolation included).
    lo, hi = mesh.bounds
    p = lo + rng.random((1500, 3)) * (hi - lo)
    inside = igl.winding_number(mesh.vertices, mesh.faces, p) > 0.5
    point_agree = np.mean((g.sample(p) < 0) == inside)
    assert point_agree > 0.98, f"{name}: point sign agreement {point_agree:.4f}"


# --- robustness -----------------------------------------------------------------------------


def _agreement(mesh, g, n=3000, seed=0):
    import igl

    idx = np.random.default_rng(seed).integers(0, np.array(g.shape), size=(n, 3))
    nodes = g.origin + g.h * idx
    inside = igl.winding_number(mesh.vertices, mesh.faces, nodes) > 0.5
    return np.mean((g.values[tuple(idx.T)] < 0) == inside)


def test_triangle_soup_duplicates_and_unreferenced_vertices():
    s = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    # Every face with its own three vertices (a soup), plus junk vertices nobody uses.
    soup_v = s.vertices[s.faces].reshape(-1, 3)
    junk = np.array([[100.0, 100.0, 100.0], [-50.0, 0.0, 0.0]])
    V = np.concatenate([soup_v, junk])
    F = np.arange(len(soup_v)).reshape(-1, 3)
    soup = ff.Mesh(V, F, "soup")
    welded = ff.Mesh(s.vertices, s.faces, "welded")
    a = ff.sdf_grid(soup, resolution=24, cache=False)
    b = ff.sdf_grid(welded, resolution=24, cache=False)
    np.testing.assert_allclose(a.values, b.values, atol=1e-5)
    nv = ff.sdf_grid(soup, resolution=24, cache=False, method="nearest-vertex")
    assert nv.info["loop_levels"] >= 1  # welded before the manifold check


def test_degenerate_faces_and_flipped_patch():
    s = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    F = s.faces.copy()
    F[:20] = F[:20, ::-1]  # a patch with the wrong winding
    a, b, _ = F[100]
    F = np.concatenate([F, [[a, a, b], [b, b, b]]])  # two degenerate faces on the surface
    mesh = ff.Mesh(s.vertices, F, "messy")
    g = ff.sdf_grid(mesh, resolution=24, cache=False)
    assert np.isfinite(g.values).all()
    assert _agreement(mesh, g) > 0.999
    assert g.sample(np.zeros((1, 3)))[0] < -9.0


def test_open_sheet_is_rejected():
    x, y = np.meshgrid(np.linspace(-25, 25, 40), np.linspace(-25, 25, 40), indexing="ij")
    z = 4 * np.sin(x / 5) * np.sin(y / 5)
    V = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    i = np.arange(40 * 40).reshape(40, 40)
    a, b, c, d = i[:-1, :-1].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel(), i[:-1, 1:].ravel()
    F = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    sheet = ff.Mesh(V, F, "sheet")
    for method in sdf.METHODS:
        with pytest.raises(ff.FiberfillError, match="open sheet") as exc:
            ff.sdf_grid(sheet, resolution=24, method=method, cache=False)
        assert "\n" not in str(exc.value)


def test_bad_options_are_rejected():
    mesh = _sphere_mesh(subdivisions=1)
    with pytest.raises(ff.FiberfillError, match="known: exact, nearest-vertex"):
        ff.sdf_grid(mesh, resolution=16, method="fast")
    with pytest.raises(ff.FiberfillError, match="resolution"):
        ff.sdf_grid(mesh, resolution=4)
    with pytest.raises(ff.FiberfillError, match="max_fiber_length"):
        ff.sdf_grid(mesh, resolution=16, max_fiber_length=-1.0)


# --- point clouds ---------------------------------------------------------------------------


def _write_ply(path, P, N):
    with open(path, "w") as f:
        f.write(f"ply\nformat ascii 1.0\nelement vertex {len(P)}\n")
        for name in ("x", "y", "z", "nx", "ny", "nz"):
            f.write(f"property float {name}\n")
        f.write("end_header\n")
        for p, n in zip(P, N, strict=True):
            f.write(" ".join(f"{v:.7g}" for v in (*p, *n)) + "\n")


def test_point_cloud_ply_uses_the_papers_formula(tmp_path):
    s = trimesh.creation.icosphere(subdivisions=4, radius=20.0)
    path = tmp_path / "cloud.ply"
    _write_ply(path, s.vertices, s.vertex_normals)
    cloud = ff.load_mesh(path, scale_to=40.0)
    assert isinstance(cloud, ff.PointCloud) and len(cloud.points) == len(s.vertices)
    g = ff.sdf_grid(cloud, resolution=32, max_fiber_length=5.0, cache=False)
    assert g.method == "nearest-vertex"
    p = np.random.default_rng(1).uniform(-25, 25, size=(20_000, 3))
    d = ff.Sphere(20.0).sdf(p)
    near = np.abs(d) <= 2 * g.h
    assert np.abs(g.sample(p) - d)[near].max() < 0.5 * g.h
    with pytest.raises(ff.FiberfillError, match="point cloud"):
        ff.sdf_grid(cloud, resolution=32, method="exact")


def test_point_cloud_without_normals_is_rejected(tmp_path):
    path = tmp_path / "bare.ply"
    P = np.random.default_rng(0).normal(size=(50, 3))
    with open(path, "w") as f:
        f.write(f"ply\nformat ascii 1.0\nelement vertex {len(P)}\n")
        f.write("property float x\nproperty float y\nproperty float z\nend_header\n")
        for p in P:
            f.write(" ".join(map(str, p)) + "\n")
    with pytest.raises(ff.FiberfillError, match="nx ny nz"):
        ff.load_mesh(path)


def test_cli_sdf_options(tmp_path, capsys):
    from fiberfill.cli import main

    path = mesh_path("stanford-bunny-closed-3k.off")
    args = ["fill", str(path), "--scale-to", "50", "-n", "16", "--resolution", "32"]
    args += ["--seed", "1", "--json"]
    assert main([*args, "--sdf", "nearest-vertex", "--no-cache"]) == 0
    out = capsys.readouterr().out
    assert '"grid_method": "nearest-vertex"' in out
    assert main(args) == 0
    assert '"grid_method": "mesh-exact-winding"' in capsys.readouterr().out


def test_mesh_sdf_is_exact_on_a_holed_mesh():
    # igl.signed_distance with the fast winding number returns (1 - 2w) * distance, which
    # is off near holes; Mesh.sdf (the measures' exact reference) must not be.
    s = trimesh.creation.icosphere(subdivisions=2, radius=5.0)
    holed = ff.Mesh(s.vertices, s.faces[8:], "holed")
    p = np.random.default_rng(2).uniform(-7, 7, size=(2000, 3))
    d = ref.mesh_distance(p, holed.vertices, holed.faces)
    w = ref.winding_number(p, holed.vertices, holed.faces)
    np.testing.assert_allclose(np.abs(holed.sdf(p)), d, atol=1e-9)
    confident = np.abs(w - 0.5) > 0.01
    np.testing.assert_array_equal((holed.sdf(p) < 0)[confident], (w > 0.5)[confident])


@pytest.mark.parametrize("name", ["spot.obj", "stanford-bunny.ply", "teapot.obj"])
def test_sign_shortcuts_give_the_same_signs(name, monkeypatch):
    # spot.obj is closed once its UV-seam duplicates are welded; the bunny and the teapot
    # are open (the shortcut there is bounded by the boundary's Biot-Savart integral).
    mesh = ff.load_mesh(mesh_path(name), scale_to=50)
    rim = sdf._open_edges(mesh)
    assert (len(rim) == 0) == (name == "spot.obj")
    fast = ff.sdf_grid(mesh, resolution=40, cache=False)
    monkeypatch.setattr(sdf, "MAX_OPEN_EDGES", -1)
    monkeypatch.setattr(sdf, "_open_edges", lambda mesh: np.zeros((1, 2, 3)))
    slow = ff.sdf_grid(mesh, resolution=40, cache=False)
    assert fast.info["winding_evaluations"] < slow.info["winding_evaluations"]
    np.testing.assert_array_equal(fast.values, slow.values)


def test_open_edges_of_a_holed_sphere():
    s = trimesh.creation.icosphere(subdivisions=2, radius=5.0)
    holed = ff.Mesh(s.vertices, s.faces[1:], "holed")
    rim = sdf._open_edges(holed)
    assert rim.shape == (3, 2, 3)
    # The rim runs around the missing face, opposite to that face's own edges.
    a, b, c = s.vertices[s.faces[0]]
    want = {tuple(np.round(np.r_[p, q], 9)) for p, q in ((b, a), (c, b), (a, c))}
    assert {tuple(np.round(np.r_[p, q], 9)) for p, q in rim} == want
