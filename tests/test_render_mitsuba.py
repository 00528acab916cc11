"""Mitsuba renders and the .xml scene writer: tiny images checked against the projection."""

import subprocess
import sys

import numpy as np
import pytest
from test_render import make_aggregate, segment_mask

import fiberfill as ff
from fiberfill import FiberfillError
from fiberfill.render import framing_camera

mi = pytest.importorskip("mitsuba")

from fiberfill.render.mitsuba import choose_variant, render, render_image  # noqa: E402


def check_fibers_where_projected(result, agg):
    img = result.image.mean(axis=2)
    dark = img < 200
    assert dark.sum() > 50  # not blank
    assert (img > 250).mean() > 0.5  # white background
    on = segment_mask(result.camera, agg, dilate=0)
    assert dark[on].mean() > 0.6  # fibers cover the pixels they project to
    near = segment_mask(result.camera, agg, dilate=2)
    assert (dark & ~near).sum() <= 0.02 * dark.sum()  # and nothing elsewhere


@pytest.mark.parametrize("variant", ["scalar_rgb", "auto"])
def test_render_puts_fibers_where_they_project(variant):
    agg = make_aggregate()
    result = render_image(
        agg, view="iso", width=64, height=48, samples=8, radius=0.3, variant=variant
    )
    assert result.image.shape == (48, 64, 3)
    assert result.variant in ("scalar_rgb", "llvm_ad_rgb")
    if variant == "scalar_rgb":
        assert result.variant == "scalar_rgb"
    check_fibers_where_projected(result, agg)


def test_render_matches_the_preview_camera():
    agg = make_aggregate(seed=3)
    cam = framing_camera(agg.points, view="front", width=48, height=48)
    result = render_image(agg, camera=cam, samples=4, radius=0.3, material="diffuse")
    assert result.camera == cam
    check_fibers_where_projected(result, agg)


def test_render_colours_and_per_kind_colours():
    colors = np.tile([0.8, 0.1, 0.05], (12, 1))
    colors[6:] = [0.05, 0.1, 0.8]
    agg = make_aggregate(colors=colors)
    lin = render_image(agg, width=48, height=36, samples=8, radius=0.4, material="diffuse").linear
    fiber = lin.mean(axis=2) < 0.6
    r, b = lin[..., 0][fiber], lin[..., 2][fiber]
    assert (r > b + 0.05).any() and (b > r + 0.05).any()  # both kinds show their colour


def test_render_writes_png_and_rejects_bad_input(tmp_path):
    agg = make_aggregate()
    out = tmp_path / "r.png"
    render(agg, out, width=32, height=32, samples=2)
    assert out.stat().st_size > 100
    for bad, msg in [
        ({"view": "nowhere"}, "view is"),
        ({"width": 0}, "width is 0"),
        ({"samples": 0}, "samples per pixel"),
        ({"material": "metal"}, "material is"),
        ({"ghost": True}, "ghost needs"),
        ({"variant": "cuda_rgb"}, "variant is"),
    ]:
        with pytest.raises(FiberfillError, match=msg):
            render(agg, tmp_path / "bad.png", **({"width": 32, "height": 32, "samples": 1} | bad))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.png"]


def test_render_with_ghost_mesh(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    box = trimesh.creation.box(extents=(24, 24, 24))
    path = tmp_path / "box.ply"
    box.export(path)
    agg = make_aggregate()
    agg.params["shape"] = {
        "name": "box",
        "source": str(path),
        "bounds": [[-12, -12, -12], [12, 12, 12]],
    }
    with_ghost = render_image(agg, width=40, height=40, samples=4, ghost=True)
    without = render_image(agg, camera=with_ghost.camera, samples=4)
    # The ghost greys the background inside the box's silhouette a little, not to black.
    diff = without.linear.mean(axis=2) - with_ghost.linear.mean(axis=2)
    corner = without.linear.mean(axis=2)[:2, :2]
    assert np.allclose(corner, 1.0, atol=0.02)
    assert 0.02 < np.median(diff[15:25, 15:25]) < 0.3


def test_xml_writer_curve_file_and_scene_loads(tmp_path):
    agg = make_aggregate()
    out = tmp_path / "scene.xml"
    ff.write(agg, out, width=32, height=24, samples=2)
    curves = tmp_path / "scene_curves.txt"
    assert out.is_file() and curves.is_file()
    blocks = [b for b in curves.read_text().split("\n\n") if b.strip()]
    assert len(blocks) == agg.n_fibers
    first = np.loadtxt(blocks[0].splitlines())
    assert first.shape == (8, 4)
    assert np.allclose(first[:, :3], agg.fiber(0), atol=1e-5)
    assert np.all(first[:, 3] >= agg.radii[0])
    choose_variant("scalar_rgb")
    scene = mi.load_file(str(out))
    (curve,) = [s for s in scene.shapes() if s.id() == "fibers0"]
    bbox = curve.bbox()
    lo, hi = agg.bounds()
    assert np.allclose(np.array(bbox.min), lo, atol=0.5)
    assert np.allclose(np.array(bbox.max), hi, atol=0.5)
    img = np.array(mi.render(scene))
    assert img.shape[:2] == (24, 32) and img.min() < 0.5


def test_cli_render_and_errors(tmp_path):
    agg = make_aggregate()
    src = tmp_path / "a.npz"
    ff.write(agg, src)
    run = [sys.executable, "-m", "fiberfill.cli", "render", str(src)]
    ok = subprocess.run(
        run + ["-o", str(tmp_path / "a.png"), "--width", "32", "--height", "24", "--samples", "2"],
        capture_output=True,
        text=True,
    )
    assert ok.returncode == 0, ok.stderr
    assert "Mitsuba" in ok.stdout and (tmp_path / "a.png").is_file()
    for extra in (
        ["--view", "sideways"],
        ["--width", "4"],
        ["--width", "-3"],
        ["--color", "2", "0", "0"],
    ):
        bad = subprocess.run(
            run + ["-o", str(tmp_path / "b.png"), "--samples", "1"] + extra,
            capture_output=True,
            text=True,
        )
        assert bad.returncode == 2, extra
        last = bad.stderr.strip().splitlines()[-1]  # argparse prints its usage first
        assert last.startswith("fiberfill") and "error:" in last, bad.stderr
    missing = subprocess.run(
        [
            sys.executable,
            "-m",
            "fiberfill.cli",
            "render",
            str(tmp_path / "none.npz"),
            "-o",
            str(tmp_path / "b.png"),
        ],
        capture_output=True,
        text=True,
    )
    assert missing.returncode == 2
    assert missing.stderr.strip().splitlines() == [
        f"fiberfill: error: aggregate file {str(tmp_path / 'none.npz')!r} does not exist"
    ]
    assert not (tmp_path / "b.png").exists()


def test_the_scalar_fallback_says_once_why_what_it_costs_and_the_fix(monkeypatch, caplog):
    import drjit

    from fiberfill.render import mitsuba as render_mitsuba

    monkeypatch.setattr(render_mitsuba, "_SAID_SCALAR", [])
    monkeypatch.setattr(drjit.detail, "llvm_version", lambda: (15, 0, 0))
    monkeypatch.delenv("FIBERFILL_MITSUBA_VARIANT", raising=False)
    with caplog.at_level("WARNING", logger="fiberfill.render.mitsuba"):
        assert render_mitsuba.choose_variant() == "scalar_rgb"
        assert render_mitsuba.choose_variant() == "scalar_rgb"
    (record,) = [r for r in caplog.records if "scalar_rgb" in r.getMessage()]
    text = record.getMessage()
    assert "libLLVM 15.0.0 is older than 19" in text and "1.4x" in text
    assert "apt-get install libllvm19" in text


def test_a_scene_with_several_lights_loads_the_same_every_time(tmp_path):
    """``load_scene`` keeps the lights in the file's order on every load. Mitsuba's mesh
    merging grouped them in a table keyed by object addresses, so their order, and with it
    which light a sample picks, changed from one load to the next (about one in fifteen
    here, after other allocations): the same seed then gave another image."""
    from fiberfill.render.mitsuba import load_scene

    choose_variant("scalar_rgb")
    lights = "".join(
        f'<shape type="rectangle"><transform name="to_world"><translate y="{y}"/></transform>'
        f'<emitter type="area"><rgb name="radiance" value="{y}"/></emitter></shape>'
        for y in (3, 1, 2)
    )
    path = tmp_path / "lights.xml"
    path.write_text(f'<scene version="3.0.0">{lights}</scene>')
    orders, churn = set(), []
    for i in range(60):
        scene = load_scene(mi, path)
        orders.add(tuple(round(float(s.bbox().center()[1])) for s in scene.shapes()))
        churn.append(np.ones(1000 + 997 * i % 50000))  # other work's allocations between
    assert orders == {(3, 1, 2)}
