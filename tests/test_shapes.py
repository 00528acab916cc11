"""Shapes: a point cloud filled end to end, and every shape rebuilt from its description."""

import json

import numpy as np
import pytest
import trimesh

import fiberfill as ff
from fiberfill.cli import main


def _cloud_ply(path, subdivisions=2, radius=12.0):
    """A PLY point cloud with normals (``x y z nx ny nz``, no faces): the paper's input."""
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    with open(path, "w") as f:
        f.write(f"ply\nformat ascii 1.0\nelement vertex {len(s.vertices)}\n")
        f.write("".join(f"property float {n}\n" for n in ("x", "y", "z", "nx", "ny", "nz")))
        f.write("end_header\n")
        for p, n in zip(s.vertices, s.vertex_normals, strict=True):
            f.write(" ".join(f"{v:.7g}" for v in (*p, *n)) + "\n")
    return path


def test_a_point_cloud_fills_and_saves_through_the_api(tmp_path):
    cloud = ff.load_mesh(_cloud_ply(tmp_path / "cloud.ply"))
    assert isinstance(cloud, ff.PointCloud)
    agg = ff.fill(cloud, 24, length=3.0, resolution=24, rng=1, sdf_cache=False)
    assert agg.params["shape"]["points"] == len(cloud.points)
    ff.write(agg, tmp_path / "cloud.npz")
    back = ff.read(tmp_path / "cloud.npz")
    np.testing.assert_array_equal(back.points, agg.points)
    assert back.params["shape"]["name"] == "cloud"


def test_a_point_cloud_fills_through_the_cli(tmp_path, capsys):
    ply, npz = _cloud_ply(tmp_path / "cloud.ply"), tmp_path / "c.npz"
    args = ["fill", str(ply), "-n", "24", "--length", "3", "--resolution", "24", "--seed", "2"]
    assert main([*args, "-o", str(npz)]) == 0, capsys.readouterr().err
    back = ff.read(npz)
    assert back.n_fibers == 24 and back.params["shape"]["source"] == str(ply)


def _ball(tmp_path, suffix):
    """A small closed mesh file (an icosphere, 42 vertices) written by trimesh."""
    path = tmp_path / f"ball{suffix}"
    trimesh.creation.icosphere(subdivisions=1, radius=10.0).export(path)
    return path


#: Every kind of shape, each with parameters other than its defaults: name -> maker(tmp).
SHAPES = {
    "blob": lambda tmp: ff.Blob(
        centers=np.array([[0.0, 0.0, 0.0], [6.0, 1.0, -2.0]]),
        radii=np.array([7.0, 4.5]),
        smoothness=2.5,
    ),
    "sphere": lambda tmp: ff.Sphere(radius=5.0, center=(1.0, -2.0, 0.5)),
    "ellipsoid": lambda tmp: ff.Ellipsoid(radii=(9.0, 5.0, 3.0), center=(0.0, 1.0, 0.0)),
    "box": lambda tmp: ff.Box(half=(4.0, 6.0, 2.5), center=(3.0, 0.0, -1.0)),
    "torus": lambda tmp: ff.Torus(major=9.0, minor=2.5, center=(0.0, 0.0, 2.0)),
    "capsule": lambda tmp: ff.Capsule(a=(0.0, -5.0, 0.0), b=(2.0, 6.0, 1.0), radius=3.0),
    "builtin-spot": lambda tmp: ff.builtin("spot"),
    "spot-scaled": lambda tmp: ff.builtin("spot").scaled_to(12.0),
    "obj": lambda tmp: ff.load_mesh(_ball(tmp, ".obj")),
    "ply": lambda tmp: ff.load_mesh(_ball(tmp, ".ply")),
    "stl": lambda tmp: ff.load_mesh(_ball(tmp, ".stl")),
    "off": lambda tmp: ff.load_mesh(_ball(tmp, ".off")),
    "glb": lambda tmp: ff.load_mesh(_ball(tmp, ".glb")),
    "obj-scale-to": lambda tmp: ff.load_mesh(_ball(tmp, ".obj"), scale_to=33.0),
    "points": lambda tmp: ff.load_mesh(_cloud_ply(tmp / "cloud.ply", subdivisions=1)),
    "points-scale-to": lambda tmp: ff.load_point_cloud(_cloud_ply(tmp / "c.ply"), scale_to=7.0),
}


def _same_distance(a, b):
    """Exactly equal signed distances at 1000 random points in ``a``'s bounds (padded by
    a fifth of its size): the rebuild reads the same parameters or the same vertex bits,
    so the same arithmetic runs on the same numbers."""
    lo, hi = (np.asarray(x, float) for x in a.bounds)
    pad = 0.2 * (hi - lo).max()
    p = np.random.default_rng(3).uniform(lo - pad, hi + pad, (1000, 3))
    assert type(b) is type(a)
    np.testing.assert_array_equal(b.sdf(p), a.sdf(p))


@pytest.mark.parametrize("kind", SHAPES)
def test_every_shape_comes_back_from_its_description(kind, tmp_path):
    shape = SHAPES[kind](tmp_path)
    desc = json.loads(json.dumps(shape.describe()))  # as it is saved
    _same_distance(shape, ff.shapes.shape_from_description(desc))


@pytest.mark.parametrize("kind", SHAPES)
def test_every_shape_comes_back_from_a_saved_aggregate(kind, tmp_path):
    from fiberfill.beyond.stats import saved_shape

    shape = SHAPES[kind](tmp_path)
    lo, hi = shape.bounds
    length = 0.1 * float(np.max(hi - lo))
    agg = ff.fill(shape, 4, length=length, resolution=16, rng=1, measures="none",
                  sdf_cache=False)  # fmt: skip
    ff.write(agg, tmp_path / "a.npz")
    _same_distance(shape, saved_shape(ff.read(tmp_path / "a.npz")))


def test_a_changed_or_moved_mesh_file_is_not_taken_for_the_filled_one(tmp_path):
    path = _ball(tmp_path, ".obj")
    desc = ff.load_mesh(path, scale_to=20.0).describe()
    trimesh.creation.icosphere(subdivisions=2, radius=10.0).export(path)
    with pytest.raises(ff.FiberfillError, match="changed since the fill"):
        ff.shapes.shape_from_description(desc)
    path.unlink()
    assert ff.shapes.shape_from_description(desc) is None
    made = ff.Mesh(trimesh.creation.box().vertices * 5, trimesh.creation.box().faces)
    assert ff.shapes.shape_from_description(made.describe()) is None  # no file holds it


def test_descriptions_written_before_the_type_was_recorded_still_rebuild():
    old = {"name": "sphere", "radius": 5.0, "center": [0.0, 1.0, 0.0]}
    assert ff.shapes.shape_from_description(old) == ff.Sphere(radius=5.0, center=(0.0, 1.0, 0.0))
    assert isinstance(ff.shapes.shape_from_description({"name": "blob", "spheres": 8}), ff.Blob)
