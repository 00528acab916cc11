"""Shapes: a point cloud filled end to end, and every shape rebuilt from its description."""

import numpy as np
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
