"""Alembic writer and reader, checked with the alembic3d bindings' own readers; ``--units``.

Blender's Alembic importer reads the same files in tests/test_blender.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from _io_cases import helix_aggregate

import fiberfill as ff
from fiberfill.cli import main

alembic3d = pytest.importorskip(
    "alembic3d", reason="alembic3d is not installed (pip install alembic3d)"
)
Abc, AbcGeom = alembic3d.Abc, alembic3d.AbcGeom


def _curves(path):
    archive = Abc.IArchive(str(path))
    xform = AbcGeom.IXform(archive.getTop(), "fibers")
    curves = AbcGeom.ICurves(xform, "curves")
    return archive, xform, curves


def _param(curves, cls, name):
    arb = curves.getSchema().getArbGeomParams()
    sample = getattr(AbcGeom, cls)(arb, name).getExpandedValue()
    return np.asarray(sample.getVals()), str(sample.getScope()).rsplit(".", 1)[-1]


def test_alembic_curves_and_groom_attributes_read_by_alembic3d(tmp_path):
    agg = helix_aggregate()
    path = tmp_path / "fibers.abc"
    ff.write(agg, path)
    archive, xform, curves = _curves(path)
    scale = xform.getSchema().getValue().getScale()
    assert tuple(scale) == pytest.approx((0.01, 0.01, 0.01))  # the default, cm
    sample = curves.getSchema().getValue()
    assert str(sample.getType()).endswith("kLinear")
    assert str(sample.getBasis()).endswith("kNoBasis")  # what Blender's importer reads
    assert np.asarray(sample.getCurvesNumVertices()).tolist() == agg.counts.tolist()
    pts = np.asarray(sample.getPositions())
    np.testing.assert_allclose(pts, agg.points, rtol=1e-6, atol=1e-5)
    widths = curves.getSchema().getWidthsParam().getExpandedValue()
    assert str(widths.getScope()).endswith("kVertexScope")
    np.testing.assert_allclose(widths.getVals(), np.repeat(2 * agg.radii, agg.counts), rtol=1e-6)
    assert _param(curves, "IInt16GeomParam", "groom_version_major") == ([1], "kConstantScope")
    assert _param(curves, "IInt16GeomParam", "groom_version_minor") == ([5], "kConstantScope")
    groom_width, scope = _param(curves, "IFloatGeomParam", "groom_width")
    assert scope == "kVertexScope"
    np.testing.assert_allclose(groom_width, np.repeat(2 * agg.radii, agg.counts), rtol=1e-6)
    color, scope = _param(curves, "IC3fGeomParam", "groom_color")
    assert scope == "kUniformScope"
    np.testing.assert_allclose(np.reshape(color, (-1, 3)), agg.colors, rtol=1e-6)
    group, scope = _param(curves, "IInt32GeomParam", "groom_group_id")
    assert scope == "kUniformScope" and group.tolist() == agg.kinds.tolist()


def test_alembic_round_trip_through_fiberfill_read(tmp_path):
    agg = helix_aggregate()
    path = tmp_path / "fibers.abc"
    ff.write(agg, path, meters_per_unit=0.001)
    back = ff.read(path)
    assert back.counts.tolist() == agg.counts.tolist()
    np.testing.assert_allclose(back.points, agg.points, rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(back.radii, agg.radii, rtol=1e-6)
    np.testing.assert_allclose(back.lengths, agg.lengths, rtol=1e-6)
    np.testing.assert_allclose(back.colors, agg.colors, rtol=1e-6)
    assert back.kinds.tolist() == agg.kinds.tolist()
    assert back.params == {**agg.params}
    assert back.measures["I"] == 17 and back.measures["t2"] is None  # NaN is stored as null


def test_alembic_without_colours_or_kinds(tmp_path):
    agg = helix_aggregate(colors=False)
    path = tmp_path / "plain.abc"
    ff.write(agg, path)
    back = ff.read(path)
    assert back.colors is None and back.kinds is None
    arb = _curves(path)[2].getSchema().getArbGeomParams()
    assert arb.getPropertyHeader("groom_color") is None


def test_alembic_write_refuses_bad_scale_and_leaves_no_file(tmp_path):
    with pytest.raises(ff.FiberfillError, match="meters_per_unit"):
        ff.write(helix_aggregate(), tmp_path / "x.abc", meters_per_unit=0)
    assert list(tmp_path.iterdir()) == []


def test_alembic_read_of_a_non_alembic_file_is_one_error(tmp_path):
    path = tmp_path / "not.abc"
    path.write_bytes(b"not an archive at all")
    with pytest.raises(ff.FiberfillError, match="not an Alembic archive"):
        ff.read(path)


def test_convert_abc_to_npz_and_units_reach_usd_and_alembic(tmp_path, capsys):
    pxr = pytest.importorskip("pxr")
    agg = helix_aggregate()
    ff.write(agg, tmp_path / "a.npz")
    argv = ["convert", str(tmp_path / "a.npz"), str(tmp_path / "a.abc"), str(tmp_path / "a.usda")]
    assert main([*argv, "--units", "mm", "-q"]) == 0
    stage = pxr.Usd.Stage.Open(str(tmp_path / "a.usda"))
    assert pxr.UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.001)
    _, xform, _ = _curves(tmp_path / "a.abc")
    assert tuple(xform.getSchema().getValue().getScale()) == pytest.approx((0.001,) * 3)
    # And back: Alembic in, npz out, same fibers.
    assert main(["convert", str(tmp_path / "a.abc"), str(tmp_path / "b.npz"), "-q"]) == 0
    back = ff.read(tmp_path / "b.npz")
    assert back.counts.tolist() == agg.counts.tolist()
    np.testing.assert_allclose(back.radii, agg.radii, rtol=1e-6)
    assert main([*argv[:2], str(tmp_path / "m.usda"), "--units", "m", "-q"]) == 0
    stage = pxr.Usd.Stage.Open(str(tmp_path / "m.usda"))
    assert pxr.UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(1.0)


def test_units_and_meters_per_unit_together_is_one_error(tmp_path, capsys):
    ff.write(helix_aggregate(n_fibers=2), tmp_path / "a.npz")
    argv = ["convert", str(tmp_path / "a.npz"), str(tmp_path / "a.abc"), "--units", "m"]
    assert main([*argv, "--meters-per-unit", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "fiberfill: error: give either --units or --meters-per-unit, not both"
    assert not (tmp_path / "a.abc").exists()


def test_fill_units_reach_the_usd_stage(tmp_path):
    pxr = pytest.importorskip("pxr")
    out = tmp_path / "f.usda"
    argv = ["fill", "builtin:sphere", "-n", "8", "--seed", "1", "-q", "--resolution", "24"]
    assert main([*argv, "--units", "m", "-o", str(out)]) == 0
    stage = pxr.Usd.Stage.Open(str(out))
    assert pxr.UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(1.0)
