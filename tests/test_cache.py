"""The on-disk grid cache: hit, miss on every key part, corrupt files rebuilt, clear, CLI;
and the parsed-mesh cache beside it."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import fiberfill as ff
from fiberfill import cache


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv(cache.ENV, str(folder))
    return folder


@pytest.fixture(scope="module")
def mesh():
    s = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    return ff.Mesh(s.vertices, s.faces, "sphere")


def test_cache_dir_follows_the_environment(cache_dir):
    assert cache.cache_dir() == cache_dir


def test_second_build_is_a_hit(cache_dir, mesh):
    a = ff.sdf_grid(mesh, resolution=24, max_fiber_length=2.0)
    assert a.info["cached"] is False
    assert len(cache.entries()) == 1
    b = ff.sdf_grid(mesh, resolution=24, max_fiber_length=2.0)
    assert b.info["cached"] is True
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.origin, b.origin)
    assert a.h == b.h and a.method == b.method
    assert b.info["winding_evaluations"] == a.info["winding_evaluations"]


def test_every_key_part_misses(cache_dir, mesh):
    ff.sdf_grid(mesh, resolution=24, max_fiber_length=2.0)
    variants = [
        dict(resolution=25, max_fiber_length=2.0),
        dict(resolution=24, max_fiber_length=3.0),
        dict(resolution=24, max_fiber_length=2.0, method="nearest-vertex"),
    ]
    for kw in variants:
        assert ff.sdf_grid(mesh, **kw).info["cached"] is False, kw
    moved = ff.Mesh(mesh.vertices + [0.5, 0.0, 0.0], mesh.faces, "sphere")
    assert ff.sdf_grid(moved, resolution=24, max_fiber_length=2.0).info["cached"] is False
    scaled = mesh.scaled_to(21.0)
    assert ff.sdf_grid(scaled, resolution=24, max_fiber_length=2.0).info["cached"] is False
    assert len(cache.entries()) == 6


def test_no_cache_neither_reads_nor_writes(cache_dir, mesh):
    ff.sdf_grid(mesh, resolution=24, cache=False)
    assert cache.entries() == []
    ff.sdf_grid(mesh, resolution=24)
    assert ff.sdf_grid(mesh, resolution=24, cache=False).info["cached"] is False


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage", "empty", "header"])
def test_corrupt_file_is_rebuilt(cache_dir, mesh, damage):
    good = ff.sdf_grid(mesh, resolution=24)
    (path,) = cache.entries()
    blob = bytearray(path.read_bytes())
    if damage == "truncate":
        blob = blob[: len(blob) - 100]
    elif damage == "flip":
        blob[-7] ^= 0x40  # one bit in the payload
    elif damage == "garbage":
        blob = bytearray(b"not a grid at all" * 10)
    elif damage == "empty":
        blob = bytearray()
    else:
        blob[20:40] = b"x" * 20  # inside the JSON header
    path.write_bytes(bytes(blob))
    again = ff.sdf_grid(mesh, resolution=24)
    assert again.info["cached"] is False
    np.testing.assert_array_equal(again.values, good.values)
    # The rebuilt file is whole again.
    assert ff.sdf_grid(mesh, resolution=24).info["cached"] is True


def test_unwritable_cache_still_builds(tmp_path, monkeypatch, mesh):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache folder should be")
    monkeypatch.setenv(cache.ENV, str(blocker / "sub"))
    g = ff.sdf_grid(mesh, resolution=16)
    assert g.info["cached"] is False and (g.values < 0).any()


def test_analytic_grids_are_cached_by_their_parameters(cache_dir):
    # The blob's grid costs seconds to sample; a second fill loads it.
    first = ff.sdf_grid(ff.builtin("sphere"), resolution=16)
    assert first.info["cached"] is False and len(cache.entries()) == 1
    again = ff.sdf_grid(ff.builtin("sphere"), resolution=16)
    assert again.info["cached"] is True and again.method == "analytic"
    np.testing.assert_array_equal(first.values, again.values)
    other = ff.sdf_grid(ff.Sphere(radius=20.0), resolution=16)
    assert other.info["cached"] is False and len(cache.entries()) == 2


def test_point_cloud_is_cached(cache_dir):
    P = np.random.default_rng(0).normal(size=(500, 3))
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    cloud = ff.PointCloud(10 * P, P)
    assert ff.sdf_grid(cloud, resolution=16).info["cached"] is False
    assert ff.sdf_grid(cloud, resolution=16).info["cached"] is True
    flipped = ff.PointCloud(10 * P, -P)
    assert ff.sdf_grid(flipped, resolution=16).info["cached"] is False


def test_clear_and_cli(cache_dir, mesh, capsys):
    from fiberfill.cli import main

    ff.sdf_grid(mesh, resolution=16)
    ff.sdf_grid(mesh, resolution=20)
    assert main(["cache", "info"]) == 0
    assert "2 cached grids" in capsys.readouterr().out
    assert main(["cache", "clear"]) == 0
    assert "removed 2 cached grids" in capsys.readouterr().out
    assert cache.entries() == []
    assert cache.clear() == (0, 0)


def _icosphere_file(folder, name="ball.ply"):
    path = folder / name
    trimesh.creation.icosphere(subdivisions=2, radius=5.0).export(path)
    return path


def test_mesh_file_is_parsed_once(cache_dir, tmp_path):
    path = _icosphere_file(tmp_path)
    first = ff.load_mesh(path, scale_to=20.0)
    (entry,) = cache.entries("mesh")
    again = ff.load_mesh(path, scale_to=20.0)
    np.testing.assert_array_equal(first.vertices, again.vertices)
    np.testing.assert_array_equal(first.faces, again.faces)
    assert again.name == first.name and again.source == first.source
    # A fresh process reads it from the cache without importing trimesh at all.
    import subprocess
    import sys

    code = (f"import sys, fiberfill as ff; m = ff.load_mesh({str(path)!r}, scale_to=20.0); "
            "print(len(m.vertices), 'trimesh' in sys.modules)")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()  # fmt: skip
    assert out == [str(len(first.vertices)), "False"]
    # Other bytes are another key; no cache neither reads nor writes.
    path.write_bytes(path.read_bytes().replace(b"ply", b"ply\ncomment edited", 1))
    ff.load_mesh(path)
    assert len(cache.entries("mesh")) == 2
    entry.unlink()
    other = path.with_name("other.ply")
    other.write_bytes(path.read_bytes().replace(b"ply", b"ply\ncomment other", 1))
    ff.load_mesh(other, cache=False)
    assert len(cache.entries("mesh")) == 1


@pytest.mark.parametrize("damage", ["truncate", "flip", "header", "indices"])
def test_corrupt_mesh_entry_is_parsed_again(cache_dir, tmp_path, damage):
    path = _icosphere_file(tmp_path)
    good = ff.load_mesh(path)
    (entry,) = cache.entries("mesh")
    blob = bytearray(entry.read_bytes())
    if damage == "truncate":
        blob = blob[:-50]
    elif damage == "flip":
        blob[-3] ^= 0x10
    elif damage == "header":
        blob[20:40] = b"x" * 20
    else:  # a well-formed entry whose faces point past the vertices
        header_len = int.from_bytes(blob[7:15], "little")
        header = __import__("json").loads(blob[15 : 15 + header_len])
        body = bytearray(blob[15 + header_len :])
        body[-8:] = (10**6).to_bytes(8, "little")
        cache._write(entry, {k: header[k] for k in ("key", "vertices", "faces", "meta")},
                     [bytes(body)])  # fmt: skip
        blob = bytearray(entry.read_bytes())
    entry.write_bytes(bytes(blob))
    again = ff.load_mesh(path)
    np.testing.assert_array_equal(again.vertices, good.vertices)
    np.testing.assert_array_equal(again.faces, good.faces)
    assert cache.load_mesh(entry.name[: -len(cache.MESH_SUFFIX)]) is not None  # whole again


def test_point_clouds_and_gltf_are_not_kept_parsed(cache_dir, tmp_path):
    from test_shapes import _cloud_ply

    cloud = _cloud_ply(tmp_path / "cloud.ply", radius=5.0)
    assert isinstance(ff.load_mesh(cloud), ff.PointCloud)
    glb = tmp_path / "ball.glb"
    trimesh.creation.icosphere(subdivisions=2, radius=5.0).export(glb)  # a glTF may read
    # other files: parsed every time
    assert isinstance(ff.load_mesh(glb), ff.Mesh)
    assert cache.entries() == []


def test_cache_cli_counts_meshes(cache_dir, tmp_path, capsys):
    from fiberfill.cli import main

    ff.sdf_grid(ff.load_mesh(_icosphere_file(tmp_path)), resolution=16)
    assert main(["cache", "info"]) == 0
    assert "1 cached grids, 1 parsed meshes" in capsys.readouterr().out
    assert main(["cache", "clear"]) == 0
    assert "removed 2 cached grids and meshes" in capsys.readouterr().out


def test_a_second_fill_of_an_analytic_shape_reads_no_disk_cache(monkeypatch):
    """The process keeps the analytic grids it built or loaded: a batch worker's or the
    studio's next fill of the same shape skips the disk cache (its read and digest cost
    about a quarter of a 2048-fiber fill)."""
    shape = ff.Sphere(radius=7.25)
    first = ff.fill(shape, 20, resolution=24, rng=1, measures="none")
    monkeypatch.setattr(cache, "load_grid", lambda key: pytest.fail("read the disk cache"))
    second = ff.fill(shape, 20, resolution=24, rng=1, measures="none")
    assert second.measures["grid_cached"]
    np.testing.assert_array_equal(first.points, second.points)
