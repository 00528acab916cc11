"""A recipe per closed part of a mesh (parts.py), on two real meshes joined into one."""

import numpy as np
import pytest
from conftest import mesh_path

import fiberfill as ff
from fiberfill.beyond.parts import fill_parts, mesh_parts
from fiberfill.cli import main


@pytest.fixture(scope="module")
def two_parts(tmp_path_factory):
    """The closed bunny (30 units) and, 40 units along +x, spot the cow (20 units)."""
    a = ff.load_mesh(mesh_path("stanford-bunny-closed-3k.off"), scale_to=30)
    b = ff.load_mesh(mesh_path("spot.obj"), scale_to=20)
    va = a.vertices - a.vertices.mean(axis=0)
    vb = b.vertices - b.vertices.mean(axis=0) + [40.0, 0, 0]
    mesh = ff.Mesh(np.vstack([va, vb]), np.vstack([a.faces, b.faces + len(va)]), "two")
    path = tmp_path_factory.mktemp("parts") / "two.obj"
    import trimesh

    trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(path)
    return ff.load_mesh(path)


def test_each_part_gets_its_recipe(two_parts):
    parts = mesh_parts(two_parts)
    assert len(parts) == 2
    assert parts[0].bounds[1][0] < 20 < parts[1].bounds[0][0]  # the bunny is the larger
    agg = fill_parts(two_parts, ["house-dust", "wool-tuft"], fill_fraction=0.002, rng=1,
                     resolution=48, measures="none")  # fmt: skip
    dust = {k.name for k in ff.load_recipe("house-dust").kinds}
    names = np.array([k["name"] for k in agg.params["kinds"]])[agg.kinds]
    mids = agg.points[agg.offsets[:-1] + agg.counts // 2]
    in_bunny = mids[:, 0] < 20
    assert in_bunny.sum() > 50 and (~in_bunny).sum() > 20
    assert set(names[in_bunny]) <= dust
    assert set(names[~in_bunny]) == {k.name for k in ff.load_recipe("wool-tuft").kinds}
    assert agg.measures["volume_fraction"] == pytest.approx(0.002, rel=0.1)
    assert [p["recipe"] for p in agg.params["parts"]] == ["house-dust", "wool-tuft"]


def test_cli_part_recipes(two_parts, tmp_path, capsys):
    out = tmp_path / "two.npz"
    args = ["fill", str(two_parts.source), "--fill", "0.001", "--resolution", "48", "-q"]
    assert main([*args, "--part-recipes", "house-dust,wool-tuft", "-o", str(out)]) == 0
    agg = ff.read(out)
    assert len(agg.params["parts"]) == 2 and agg.colors is not None
    assert main([*args, "--part-recipes", "house-dust"]) == 2
    assert "2 closed parts" in capsys.readouterr().err
    assert main([*args, "--part-recipes", "house-dust,wool-tuft", "--radius", "1"]) == 2
    assert "--radius" in capsys.readouterr().err
    assert main(["fill", "builtin:sphere", "--part-recipes", "house-dust"]) == 2
    assert "mesh" in capsys.readouterr().err
