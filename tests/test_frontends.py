"""Every front-end that fills gives the same fibers for the same settings (an orientation
distribution among them), for every kind of shape: each analytic built-in, the shipped
mesh, a mesh file of each suffix and a point cloud with normals. The API, the CLI, the
studio's export endpoint and a batch on a real Dask scheduler whose workers run in another
folder are compared bit for bit (Blender's ``fill_object`` is compared with the CLI in
tests/test_blender.py, in real bpy)."""

from __future__ import annotations

import numpy as np
import pytest

import fiberfill as ff
from fiberfill.cli import main

trimesh = pytest.importorskip("trimesh")

from test_shapes import _cloud_ply  # noqa: E402  (a PLY point cloud with normals)

try:  # the real scheduler and its two workers in a folder of their own (test_batch's)
    from test_batch import cluster  # noqa: F401
except pytest.skip.Exception as exc:  # no dask here: the batch case says why
    _NO_DASK = str(exc)
else:
    _NO_DASK = None

#: The settings every front-end gets: small, so that the matrix costs seconds.
SETTINGS = {"count": 40, "length": 3.0, "resolution": 24, "seed": 5, "measures": "none",
            "orientation": "beta:0.5:x"}  # fmt: skip
BUILTINS = ["blob", "sphere", "ellipsoid", "box", "torus", "capsule", "bowl", "spot"]
MESH_SUFFIXES = [".obj", ".ply", ".stl", ".off", ".glb"]


@pytest.fixture(scope="module")
def shapes(tmp_path_factory):
    """``{case: spec}``: built-in names and files (absolute paths)."""
    folder = tmp_path_factory.mktemp("shapes")
    out = {f"builtin-{b}": f"builtin:{b}" for b in BUILTINS}
    ball = trimesh.creation.icosphere(subdivisions=1, radius=10.0)
    for suffix in MESH_SUFFIXES:
        path = folder / f"ball{suffix}"
        ball.export(path)
        out[f"mesh{suffix}"] = str(path)
    out["cloud.ply"] = str(_cloud_ply(folder / "cloud.ply"))
    return out


CASES = [f"builtin-{b}" for b in BUILTINS] + [f"mesh{s}" for s in MESH_SUFFIXES] + ["cloud.ply"]


def _api(spec):
    s = SETTINGS
    return ff.fill(ff.shape_from_spec(spec), s["count"], length=s["length"],
                   resolution=s["resolution"], rng=s["seed"], measures=s["measures"],
                   orientation=s["orientation"])  # fmt: skip


def _argv():
    return ff.settings.argv({k: v for k, v in SETTINGS.items()})


def _same(a, b, what):
    for name in ("points", "counts", "radii", "lengths", "kinds", "colors"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), (what, name)
        if x is not None:
            assert x.dtype == y.dtype and np.array_equal(x, y), (what, name)
    assert a.params["shape"]["type"] == b.params["shape"]["type"], what


@pytest.fixture(scope="module")
def reference(shapes):
    return {case: _api(spec) for case, spec in shapes.items()}


@pytest.mark.parametrize("case", CASES)
def test_the_cli_fills_what_the_api_fills(case, shapes, reference, tmp_path):
    out = tmp_path / "cli.npz"
    assert main(["fill", shapes[case], *_argv(), "-q", "-o", str(out)]) == 0
    _same(reference[case], ff.read(out), f"cli {case}")


@pytest.mark.parametrize("case", CASES)
def test_a_saved_aggregate_rebuilds_its_shape(case, shapes, reference, tmp_path):
    """The aggregate's saved shape gives the signed distance of the shape filled."""
    from fiberfill.shapes import shape_from_description

    agg = reference[case]
    ff.write(agg, tmp_path / "a.npz")
    back = shape_from_description(ff.read(tmp_path / "a.npz").params["shape"])
    shape = ff.shape_from_spec(shapes[case])
    lo, hi = (np.asarray(b) for b in shape.bounds)
    pts = np.random.default_rng(0).uniform(lo, hi, (1000, 3))
    np.testing.assert_array_equal(back.sdf(pts), shape.sdf(pts))


@pytest.fixture(scope="module")
def studio_client():
    pytest.importorskip("starlette")
    pytest.importorskip("httpx", reason="starlette's TestClient needs httpx")
    from starlette.testclient import TestClient

    from fiberfill.studio.server import Studio

    s = Studio("builtin:sphere", hosts={"testserver"})
    with TestClient(s.app) as c:
        yield c
    s.close()


@pytest.mark.parametrize("case", CASES)
def test_the_studio_fills_what_the_api_fills(case, shapes, reference, studio_client, tmp_path):
    import json
    from pathlib import Path

    origin = {"origin": "http://testserver"}
    spec = shapes[case]
    if not spec.startswith("builtin:"):
        r = studio_client.post(f"/api/upload?name={Path(spec).name}",
                               content=Path(spec).read_bytes(), headers=origin)  # fmt: skip
        assert r.status_code == 200, r.text
        spec = r.json()["shape"]
    args = {k: v for k, v in SETTINGS.items() if k != "measures"}
    body = {"settings": {"shape": spec, "args": args, "mixture": None}, "format": ".npz"}
    r = studio_client.post("/api/export", content=json.dumps(body), headers=origin)
    assert r.status_code == 200, r.text
    (tmp_path / "s.npz").write_bytes(r.content)
    _same(reference[case], ff.read(tmp_path / "s.npz"), f"studio {case}")


def test_a_batch_on_workers_in_another_folder_fills_what_the_api_fills(
    shapes, reference, tmp_path, monkeypatch, request
):
    """One job per shape kind, mesh files named relative to JOBS.toml and OUTDIR relative to
    the client's folder, on a scheduler whose two workers run in a folder of their own."""
    if _NO_DASK:
        pytest.skip(_NO_DASK)
    from pathlib import Path

    from fiberfill.batch import load_jobs

    address = request.getfixturevalue("cluster")[0]
    jobs = Path(shapes["mesh.obj"]).parent / "jobs.toml"
    lines = ["[defaults]"] + [f"{k} = {v!r}".replace("'", '"') for k, v in SETTINGS.items()]
    for case, spec in shapes.items():
        shape = spec if spec.startswith("builtin:") else Path(spec).name  # relative
        lines += ["", "[[job]]", f'name = "{case}"', f'shape = "{shape}"']
    jobs.write_text("\n".join(lines) + "\n")
    monkeypatch.chdir(tmp_path)
    index = ff.batch(load_jobs(jobs), "out", client=address)
    assert not index.failed, index.failed
    for case in shapes:
        _same(reference[case], ff.read(tmp_path / "out" / case / f"{case}.npz"), f"batch {case}")
