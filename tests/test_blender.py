"""The Blender extension in the real Blender (``bpy`` from the package index).

``make blender-extension`` builds the zips: ``-py311`` for Blender 4.2 to 5.0 and ``-py313``
for Blender 5.1 and later. tests/blender_checks.py runs once a Blender, in a bpy venv's python
(bpy 5.0 on Python 3.11, ``make blender-venv``; bpy 5.2 on Python 3.13, ``make
blender13-venv``), installs that zip through Blender's extensions API, runs the operator and
records what Blender holds; each test checks one part of it. The extension lives in
build/blender-user-pyXY (Blender's user folder for these runs). Each Blender skips with the
reason when its venv is absent; ``.ci/run`` builds both where it can. The zips' manifests
and wheel tags are checked without Blender.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from _io_cases import helix_aggregate
from conftest import ROOT, mesh_path

import fiberfill as ff
from fiberfill.sizing import relative_sizes

MESH = "spot.obj"
#: Blender's Python: the bpy venv that runs it, its make target, the numpy Blender ships.
BLENDERS = {
    "py311": (ROOT / ".venv-blender" / "bin" / "python", "blender-venv", "1.26"),
    "py313": (ROOT / ".venv-blender13" / "bin" / "python", "blender13-venv", "2."),
}


def _zip(tag: str):
    return ROOT / "dist" / f"fiberfill-blender-{ff.__version__}-linux-x64-{tag}.zip"


@pytest.fixture(scope="session")
def zips():
    """``make blender-extension``, once: the zips that were made."""
    build = subprocess.run(
        ["make", "-s", "blender-extension"], cwd=ROOT, capture_output=True, text=True
    )
    assert build.returncode == 0, build.stdout + build.stderr
    return {tag: _zip(tag) for tag in BLENDERS if _zip(tag).is_file()}


@pytest.fixture(scope="module", params=list(BLENDERS))
def facts(request, tmp_path_factory, zips):
    tag = request.param
    python, target, numpy = BLENDERS[tag]
    if not python.is_file():
        pytest.skip(f"the bpy venv {python.parent.parent} is absent: run make {target}")
    pytest.importorskip("alembic3d", reason="alembic3d is not installed (pip install alembic3d)")
    mesh = mesh_path(MESH)
    assert tag in zips, f"make blender-extension made no {tag} zip"
    zip_path = zips[tag]
    tmp = tmp_path_factory.mktemp("blender")
    abc = tmp / "helix.abc"
    ff.write(helix_aggregate(), abc)
    out = tmp / "facts.json"
    env = dict(os.environ)
    user = ROOT / "build" / f"blender-user-{tag}"
    stamp = user / "extensions" / "fiberfill-test-installed.sha256"
    digest = hashlib.sha256(zip_path.read_bytes()).hexdigest()
    if stamp.is_file() and stamp.read_text() != digest:
        # Blender keeps an installed wheel of the same name and version (fiberfill-0.1.0)
        # when a new zip is installed over it: start from an empty user folder instead.
        shutil.rmtree(user)
    env["BLENDER_USER_RESOURCES"] = str(user)
    env["FIBERFILL_CACHE_DIR"] = str(tmp / "grid-cache")
    env.pop("PYTHONPATH", None)  # Blender must find fiberfill in the extension, not here
    run = subprocess.run(
        [
            str(python),
            str(ROOT / "tests" / "blender_checks.py"),
            str(zip_path),
            str(mesh),
            str(abc),
            str(out),
        ],  # fmt: skip
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    result = json.loads(out.read_text())
    result["stdout"], result["stderr"] = run.stdout, run.stderr
    result["blender_numpy"] = numpy
    return result


def test_extension_installs_through_blenders_api_and_registers(facts):
    assert facts["install"]["enabled"], facts["install"]
    assert facts["install"]["result"] in (["FINISHED"], ["REUSED"], ["ENABLED"])
    assert "/extensions/.local/" in facts["fiberfill_file"]  # the bundled wheel, not ours
    assert facts["numpy"].startswith(facts["blender_numpy"])  # Blender's, not the venv's
    assert facts["registered"] == {"operator": True, "panel": True, "menu": True}


def test_cube_fill_in_world_space_with_relative_defaults(facts):
    cube = facts["cube"]
    assert cube["run"]["result"] == ["FINISHED"] and cube["objects"] == 1
    assert cube["name"] == "Cube fibers" and cube["type"] == "CURVES" and cube["identity"]
    assert cube["curves"] == 200 == cube["fibers_property"]
    assert cube["sizes"] == [16] and cube["points"] == 200 * 16
    # The cube is 2 x 2 x 4 in the world (scale z 2): the length is 4 / 5, the radius follows.
    _, radius = relative_sizes(4.0)
    assert cube["radius"] == pytest.approx([radius, radius], rel=1e-6)
    # Moved to x = 5: every point inside the world-space box [4, 6] x [-1, 1] x [-2, 2].
    assert np.all(np.array(cube["lo"]) >= [4, -1, -2]) and np.all(np.array(cube["hi"]) <= [6, 1, 2])
    assert cube["inside"]["share"] == 1.0 and cube["inside"]["worst"] < 0
    assert cube["material_nodes"] == [
        "ShaderNodeAttribute",
        "ShaderNodeBsdfHairPrincipled",
        "ShaderNodeOutputMaterial",
    ]
    assert cube["hair_color_linked"]


def test_second_run_updates_the_same_object(facts):
    second = facts["cube"]["second"]
    assert second["run"]["result"] == ["FINISHED"]
    assert second["same_object"] and second["objects"] == 1
    assert second["scene_objects_added"] == 0 and second["curves"] == 120


def test_live_refill_on_a_changed_setting_for_small_fills(facts):
    live = facts["cube"]["live"]
    assert live["same_object"] and live["curves"] == 120 and live["moved"]
    # 100000 fibers of 16 vertices are past the live limit: the panel says so, no refill.
    assert live["large_status"].startswith("live refill is for up to")
    assert live["large_curves"] == 120


def test_suzanne_three_parts_open_eyes_with_recipe_colours(facts):
    s = facts["suzanne"]
    assert s["run"]["result"] == ["FINISHED"] and s["parts"] == 3
    assert s["curves"] == 300 == s["fibers_property"]
    kinds = ff.load_recipe("house-dust").kinds
    assert set(s["sizes"]) <= {k.n_vertices for k in kinds}
    assert s["color_domain"] == "CURVE"
    assert {tuple(c) for c in s["colors"]} <= {tuple(c) for c in facts["recipe_colors"]}
    assert len(s["colors"]) >= 3
    # The fit's own rule (SPEC): a grid at resolution 64 keeps the vertices inside to within
    # a fraction of a cell near Suzanne's thin ears; no vertex further out than 1/200 of
    # its size, and at most 0.5 % of them out at all.
    assert s["inside"]["share"] >= 0.995 and s["inside"]["worst"] < 1 / 200, s["inside"]
    assert s["material"] == "Suzanne fibers" and s["hair_color_linked"]


def test_shared_mesh_through_fill_object(facts):
    m = facts["mesh"]
    assert m["objects"] == 1 and m["curves"] == 150 and m["sizes"] == [12]
    _, radius = relative_sizes(m["side"])
    assert m["radius"] == pytest.approx([radius, radius], rel=1e-5)
    assert m["inside"]["share"] == 1.0 and m["inside"]["worst"] < 0
    assert m["same_as_api"]  # fill_object fills the API's fibers


def _cli_error(argv):
    run = subprocess.run(
        [sys.executable, "-m", "fiberfill.cli", *argv], capture_output=True, text=True
    )
    assert run.returncode == 2
    return run.stderr.strip()


def test_errors_are_the_clis_one_line_messages_with_no_traceback(facts):
    errors = facts["errors"]
    for case in ("camera", "plane", "fraction"):
        assert errors[case]["result"] == ["ERROR"], (case, errors[case])
        # A script sees an operator's ERROR report as "Error: <message>".
        assert errors[case]["error"].startswith("Error: fiberfill: error: ")
        assert errors[case]["error"].strip().count("\n") == 0
    assert "needs a mesh object" in errors["camera"]["error"]
    assert "has no inside to fill" in errors["plane"]["error"]
    cli = _cli_error(["fill", "builtin:sphere", "--fill", "1", "-q"])
    assert errors["fraction"]["error"].strip() == f"Error: {cli}"
    assert "Traceback" not in facts["stdout"] + facts["stderr"]


def test_blenders_alembic_importer_reads_fiberfills_abc(facts):
    agg = helix_aggregate()
    abc = facts["alembic"]
    assert abc["result"] == ["FINISHED"] and abc["objects"] == 1
    assert abc["curves"] == agg.n_fibers and abc["points"] == len(agg.points)
    assert abc["sizes_in_order"] == agg.counts.tolist()
    np.testing.assert_allclose(abc["radius_per_point"], np.repeat(agg.radii, agg.counts), rtol=1e-5)
    assert abc["scale"] == pytest.approx([0.01] * 3)  # --units cm, the default


def test_ui_thread_runs_while_a_fill_works_and_a_cancel_stops_it(facts):
    # The fill's kernels release the GIL: Blender's thread keeps ticking every 5 ms.
    ui = facts["ui"]
    assert ui["error"] == [None] * 3 and ui["fibers"] == [20000] * 3, ui
    assert min(ui["max_gap_s"]) < 0.1 and min(ui["ticks"]) > 10, ui
    assert ui["cancel"]["cancelled"] and not ui["cancel"]["running"], ui


def test_each_zip_names_its_blender_python_and_platform(zips):
    import tomllib
    import zipfile

    assert "py311" in zips, "the Blender 4.2-5.0 zip is always made"
    for tag, path in zips.items():
        py = tag[2:]  # "311"
        with zipfile.ZipFile(path) as zf:
            manifest = tomllib.loads(zf.read("blender_manifest.toml").decode())
            names = [n for n in zf.namelist() if n.startswith("wheels/")]
        assert path.stat().st_size < 100 * 2**20
        assert manifest["platforms"] == ["linux-x64"]
        assert sorted(f"./{n}" for n in names) == sorted(manifest["wheels"])
        if py == "311":
            assert (manifest["blender_version_min"], manifest["blender_version_max"]) == (
                "4.2.0",
                "5.1.0",
            )
        else:
            assert manifest["blender_version_min"] == "5.1.0"
            assert "blender_version_max" not in manifest
        own = [n for n in names if n.split("/")[1].startswith("fiberfill-")]
        assert len(own) == 1 and f"-cp{py}-cp{py}-" in own[0] and "x86_64" in own[0], own
        for n in names:  # every compiled wheel is for this Python (or for any: abi3, none)
            tags = n.rsplit("-", 3)[1:]
            assert tags[0] in (f"cp{py}", "py3", "py2.py3") or tags[1] == "abi3", n
        assert not any(n.split("/")[1].lower().startswith(("numba", "llvmlite", "numpy"))
                       for n in names)  # fmt: skip
