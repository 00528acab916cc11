"""USD writer, read back with pxr and checked by every UsdValidation validator."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _io_cases import helix_aggregate

import fiberfill as ff
from fiberfill.io import usd

pxr = pytest.importorskip("pxr", reason="usd-core is not installed (pip install usd-core)")
from pxr import Usd, UsdGeom  # noqa: E402


def _curves(path):
    stage = Usd.Stage.Open(str(path))
    assert stage, f"pxr could not open {path}"
    return stage, UsdGeom.BasisCurves(stage.GetPrimAtPath("/Fibers/Curves"))


@pytest.mark.parametrize("suffix", [".usda", ".usdc", ".usd"])
def test_usd_curves_read_back_by_pxr(tmp_path, suffix):
    agg = helix_aggregate()
    path = tmp_path / f"fibers{suffix}"
    ff.write(agg, path)
    stage, curves = _curves(path)
    assert curves, "no BasisCurves prim at /Fibers/Curves"
    assert stage.GetDefaultPrim().GetPath() == "/Fibers"
    assert UsdGeom.GetStageUpAxis(stage) == "Y"
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.01)
    assert curves.GetTypeAttr().Get() == "linear"
    assert list(curves.GetCurveVertexCountsAttr().Get()) == agg.counts.tolist()
    pts = np.array(curves.GetPointsAttr().Get())
    np.testing.assert_allclose(pts, agg.points, rtol=1e-6, atol=1e-5)
    widths = np.array(curves.GetWidthsAttr().Get())
    assert curves.GetWidthsInterpolation() == "vertex"
    np.testing.assert_allclose(widths, np.repeat(2 * agg.radii, agg.counts), rtol=1e-6)
    color = curves.GetDisplayColorPrimvar()
    assert color.GetInterpolation() == "uniform"
    np.testing.assert_allclose(np.array(color.Get()), agg.colors)
    api = UsdGeom.PrimvarsAPI(curves.GetPrim())
    np.testing.assert_allclose(api.GetPrimvar("fiberLength").Get(), agg.lengths, rtol=1e-6)
    assert list(api.GetPrimvar("fiberKind").Get()) == agg.kinds.tolist()
    t = Usd.TimeCode.Default()
    assert curves.ComputeVertexDataSize(t) == len(widths) == len(agg.points)
    assert curves.ComputeUniformDataSize(t) == len(color.Get()) == agg.n_fibers
    assert sum(curves.ComputeSegmentCounts(t)) == len(agg.points) - agg.n_fibers
    lo, hi = np.array(curves.GetExtentAttr().Get())
    assert (pts >= lo - 1e-4).all() and (pts <= hi + 1e-4).all()
    assert usd.validate(path) == []


def test_usd_metadata_holds_params_and_measures(tmp_path):
    agg = helix_aggregate()
    path = tmp_path / "meta.usda"
    ff.write(agg, path)
    stage = Usd.Stage.Open(str(path))  # the stage must outlive its prims
    prim = stage.GetPrimAtPath("/Fibers")
    data = prim.GetCustomData()["fiberfill"]
    assert json.loads(data["paramsJson"]) == agg.params
    measures = json.loads(data["measuresJson"])
    assert measures["I"] == 17 and measures["t2"] is None  # NaN becomes null: strict JSON
    assert data["fibers"] == agg.n_fibers
    assert data["params"]["seed"] == 0
    assert data["measures"]["vertex_containment"] == pytest.approx(0.995)
    assert Usd.ModelAPI(prim).GetKind() == "component"


def test_usd_without_colours_authors_no_display_color(tmp_path):
    agg = helix_aggregate(colors=False)
    path = tmp_path / "plain.usdc"
    ff.write(agg, path, up_axis="Z", meters_per_unit=1.0)
    stage, curves = _curves(path)
    assert not curves.GetDisplayColorPrimvar().HasAuthoredValue()
    assert UsdGeom.GetStageUpAxis(stage) == "Z"
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert usd.validate(path) == []


def test_usd_shape_prim_from_analytic_shape_and_from_arrays(tmp_path):
    agg = helix_aggregate()
    path = tmp_path / "with-shape.usdc"
    ff.write(agg, path, shape=ff.builtin("sphere"))
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Fibers/Shape"))
    assert mesh, "no shape prim"
    v = np.array(mesh.GetPointsAttr().Get())
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 25.0, atol=0.5)  # sphere radius 25
    assert set(np.array(mesh.GetFaceVertexCountsAttr().Get()).tolist()) == {3}
    assert usd.validate(path) == []

    tri = (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), np.array([[0, 1, 2]]))
    path2 = tmp_path / "tri.usda"
    ff.write(agg, path2, shape=tri)
    stage2 = Usd.Stage.Open(str(path2))
    mesh = UsdGeom.Mesh(stage2.GetPrimAtPath("/Fibers/Shape"))
    assert list(mesh.GetFaceVertexIndicesAttr().Get()) == [0, 1, 2]


def test_usd_validation_reports_a_broken_stage(tmp_path):
    """The validator is live: a stage without defaultPrim and units fails it."""
    path = tmp_path / "bad.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.BasisCurves.Define(stage, "/C")
    stage.Save()
    errors = usd.validate(path)
    assert any("defaultPrim" in e for e in errors)
    assert any("metersPerUnit" in e for e in errors)


def test_usd_from_a_real_fill(tmp_path, filled):
    path = tmp_path / "filled.usdc"
    ff.write(filled, path, shape=ff.builtin("sphere"))
    _, curves = _curves(path)
    assert len(curves.GetCurveVertexCountsAttr().Get()) == filled.n_fibers
    assert usd.validate(path) == []


@pytest.mark.parametrize(
    "options, message",
    [({"up_axis": "X"}, "up_axis"), ({"meters_per_unit": 0}, "meters_per_unit")],
)
def test_usd_bad_options_raise_and_write_nothing(tmp_path, options, message):
    with pytest.raises(ff.FiberfillError, match=message):
        ff.write(helix_aggregate(), tmp_path / "x.usdc", **options)
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def filled():
    return ff.fill(ff.builtin("sphere"), 64, rng=1)
