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
from fiberfill import _sdf_kernels, sdf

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
