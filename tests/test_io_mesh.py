"""PLY, OBJ and glTF/GLB lines and tube meshes, read back with trimesh (and pygltflib)."""

from __future__ import annotations

import numpy as np
import pytest
from _io_cases import helix_aggregate

import fiberfill as ff
from fiberfill.io.tubes import tube_mesh

trimesh = pytest.importorskip("trimesh")


def _polylines(path_obj):
    """Each trimesh path entity as an ``(n, 3)`` array, sorted by first vertex."""
    lines = [path_obj.vertices[e.points] for e in path_obj.entities]
    return sorted(lines, key=lambda p: tuple(np.round(p[0], 3)))


def _fibers(agg):
    lines = [agg.fiber(i) for i in range(agg.n_fibers)]
    return sorted(lines, key=lambda p: tuple(np.round(p[0], 3)))


def _same_polylines(got, want, atol=1e-4):
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        if not (g.shape == w.shape and np.allclose(g, w, atol=atol)):
            # A path entity may run tip to root.
            assert g.shape == w.shape and np.allclose(g[::-1], w, atol=atol)


@pytest.mark.parametrize("binary", [True, False])
def test_ply_vertex_and_edge_elements_read_by_trimesh(tmp_path, binary):
    agg = helix_aggregate()
    path = tmp_path / "fibers.ply"
    ff.write(agg, path, binary=binary)
    loaded = trimesh.load(path)
    assert isinstance(loaded, trimesh.path.Path3D)
    _same_polylines(_polylines(loaded), _fibers(agg))
    raw = loaded.metadata["_ply_raw"]
    assert raw["edge"]["length"] == len(agg.points) - agg.n_fibers
    vert = raw["vertex"]["data"]
    col = {k: np.ravel(vert[k]) for k in ("radius", "fiber", "red", "green", "blue")}
    np.testing.assert_allclose(col["radius"], np.repeat(agg.radii, agg.counts), rtol=1e-6)
    assert col["fiber"].tolist() == np.repeat(np.arange(agg.n_fibers), agg.counts).tolist()
    rgb = np.stack([col["red"], col["green"], col["blue"]], axis=1)
    want = np.rint(np.repeat(agg.colors, agg.counts, axis=0) * 255)
    np.testing.assert_array_equal(rgb, want)


@pytest.mark.parametrize("same_counts", [False, True])
def test_obj_polylines_vertices_by_trimesh_and_l_elements(tmp_path, same_counts):
    agg = helix_aggregate(colors=False)
    if same_counts:  # the writer's block-formatted path
        pts = np.random.default_rng(1).normal(size=(7 * 32, 3))
        agg = ff.Aggregate(pts, np.full(7, 32), 0.05, 10.0)
    path = tmp_path / "fibers.obj"
    ff.write(agg, path)
    # trimesh's OBJ reader keeps the vertices but skips ``l`` elements (a point cloud);
    # the ``l`` lines are checked here and by scripts/blender_import.py in Blender.
    loaded = trimesh.load(path)
    np.testing.assert_allclose(loaded.vertices, agg.points, rtol=1e-6, atol=1e-5)
    lines = [ln.split()[1:] for ln in path.read_text().splitlines() if ln.startswith("l ")]
    got = [loaded.vertices[np.array(ln, int) - 1] for ln in lines]
    _same_polylines(got, [agg.fiber(i) for i in range(agg.n_fibers)])


def test_tube_mesh_is_closed_outward_and_has_the_prism_volume():
    agg = helix_aggregate(n_fibers=6, colors=False)
    sides = 8
    v, f, c = tube_mesh(agg, sides=sides)
    assert c is None
    assert v.shape == (len(agg.points) * sides, 3)
    assert len(f) == (len(agg.points) - agg.n_fibers) * 2 * sides + agg.n_fibers * 2 * (sides - 2)
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    # A ring polygon has area sides/2 r^2 sin(2 pi / sides); the tubes bend a little.
    prism = (sides / 2 * np.sin(2 * np.pi / sides) * agg.radii**2 * agg.lengths).sum()
    assert mesh.volume == pytest.approx(prism, rel=0.03)
    # Every ring vertex is one radius from its fiber vertex.
    dist = np.linalg.norm(v - np.repeat(agg.points, sides, axis=0), axis=1)
    np.testing.assert_allclose(dist, np.repeat(agg.radii, agg.counts * sides), rtol=1e-9)
    open_v, open_f, _ = tube_mesh(agg, sides=3, caps=False)
    assert not trimesh.Trimesh(open_v, open_f, process=False).is_watertight


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".glb", ".gltf"])
def test_tubes_written_and_read_back_by_trimesh(tmp_path, suffix):
    agg = helix_aggregate(n_fibers=8)
    path = tmp_path / f"tubes{suffix}"
    ff.write(agg, path, tubes=True, sides=5)
    loaded = trimesh.load(path, force="mesh", process=False)
    v, f, c = tube_mesh(agg, sides=5)
    assert len(loaded.faces) == len(f)
    assert loaded.is_watertight
    scale = 0.01 if suffix in (".glb", ".gltf") else 1.0  # glTF node scale: metres
    assert loaded.volume == pytest.approx(trimesh.Trimesh(v, f).volume * scale**3, rel=1e-4)
    colors = loaded.visual.vertex_colors[:, :3]
    np.testing.assert_allclose(colors, np.rint(c * 255), atol=1)


@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_gltf_lines_read_by_trimesh_and_pygltflib(tmp_path, suffix):
    pygltflib = pytest.importorskip("pygltflib")
    agg = helix_aggregate()
    path = tmp_path / f"fibers{suffix}"
    ff.write(agg, path)
    scene = trimesh.load(path)
    (geom,) = scene.geometry.values()
    np.testing.assert_allclose(geom.vertices, agg.points, rtol=1e-6, atol=1e-5)

    doc = pygltflib.GLTF2().load(str(path))
    (prim,) = doc.meshes[0].primitives
    assert prim.mode == pygltflib.LINES
    assert doc.nodes[0].scale == [0.01, 0.01, 0.01]
    assert doc.scenes[0].extras["fiberfill"]["measures"]["I"] == 17
    data = (
        doc.binary_blob() if suffix == ".glb" else doc.get_data_from_buffer_uri(doc.buffers[0].uri)
    )

    def array(index, dtype, width):
        acc = doc.accessors[index]
        view = doc.bufferViews[acc.bufferView]
        start = view.byteOffset + acc.byteOffset
        return np.frombuffer(data, dtype, acc.count * width, start).reshape(acc.count, width)

    pos = array(prim.attributes.POSITION, "<f4", 3)
    acc = doc.accessors[prim.attributes.POSITION]
    np.testing.assert_allclose(acc.min, pos.min(axis=0))
    np.testing.assert_allclose(acc.max, pos.max(axis=0))
    idx = array(prim.indices, "<u4", 1).reshape(-1, 2)
    np.testing.assert_array_equal(idx, agg.segments())
    col = array(prim.attributes.COLOR_0, "<f4", 3)
    np.testing.assert_allclose(col, np.repeat(agg.colors, agg.counts, axis=0))


def test_gltf_line_strips_one_primitive_per_fiber(tmp_path):
    pygltflib = pytest.importorskip("pygltflib")
    agg = helix_aggregate(n_fibers=5)
    path = tmp_path / "strips.glb"
    ff.write(agg, path, strips=True)
    doc = pygltflib.GLTF2().load(str(path))
    prims = doc.meshes[0].primitives
    assert [p.mode for p in prims] == [pygltflib.LINE_STRIP] * agg.n_fibers
    blob = doc.binary_blob()
    for i, p in enumerate(prims):
        acc = doc.accessors[p.attributes.POSITION]
        start = doc.bufferViews[acc.bufferView].byteOffset + acc.byteOffset
        pts = np.frombuffer(blob, "<f4", acc.count * 3, start).reshape(-1, 3)
        np.testing.assert_allclose(pts, agg.fiber(i), rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(acc.min, pts.min(axis=0))


def test_tube_options_are_checked():
    agg = helix_aggregate(n_fibers=2)
    with pytest.raises(ff.FiberfillError, match="sides"):
        tube_mesh(agg, sides=2)
    with pytest.raises(ff.FiberfillError, match="strips or tubes"):
        ff.write(agg, "never.glb", strips=True, tubes=True)


def test_fill_in_the_real_bunny_to_tubes_and_usd_with_its_mesh(tmp_path):
    from pathlib import Path

    src = Path(__file__).resolve().parents[1] / ".." / "shared" / "meshes" / "stanford-bunny.ply"
    if not src.is_file():
        pytest.skip(f"shared mesh {src} is absent")
    shape = ff.load_mesh(src, scale_to=50)
    agg = ff.fill(shape, 32, rng=3, resolution=32)
    path = tmp_path / "bunny-tubes.ply"
    ff.write(agg, path, tubes=True, sides=4)
    loaded = trimesh.load(path, process=False)
    assert loaded.is_watertight
    assert len(loaded.vertices) == len(agg.points) * 4
    pytest.importorskip("pxr")
    from pxr import Usd, UsdGeom

    from fiberfill.io import usd

    usd_path = tmp_path / "bunny.usdc"
    ff.write(agg, usd_path, shape=shape)
    stage = Usd.Stage.Open(str(usd_path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Fibers/Shape"))
    assert len(mesh.GetFaceVertexCountsAttr().Get()) == len(shape.faces)
    assert usd.validate(usd_path) == []


def test_segment_pairs_match_the_aggregate_segments():
    from fiberfill.aggregate import segment_pairs

    agg = helix_aggregate()
    np.testing.assert_array_equal(segment_pairs(agg.counts), agg.segments())
    assert segment_pairs(agg.counts, np.uint32).dtype == np.uint32
    # Against a plain loop: each fiber's consecutive vertices.
    off = np.concatenate([[0], np.cumsum(agg.counts)])
    plain = [(v, v + 1) for a, b in zip(off[:-1], off[1:], strict=True) for v in range(a, b - 1)]
    np.testing.assert_array_equal(agg.segments(), np.array(plain))
