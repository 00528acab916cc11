"""Voxel images (voxel.py, io/voxels.py): kernel against the naive reference, solid
fraction against the aggregate's volume, files readable by tifffile and porespy."""

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import reference

import fiberfill as ff
from fiberfill.beyond.stats import stats
from fiberfill.beyond.voxel import FIBER, INSIDE, voxelize
from fiberfill.cli import main

ROOT = Path(__file__).resolve().parent.parent


def test_voxelize_matches_the_naive_reference():
    gen = np.random.default_rng(1)
    f, n = 12, 6
    pts = (np.cumsum(gen.normal(size=(f, n, 3)) * 0.7, axis=1)).reshape(-1, 3)
    pts[:n] = [[0, 0, z] for z in np.linspace(-1, 1, n)]  # one fiber along z (a column)
    pts[n : 2 * n, 2] = 0.3  # one in an xy plane
    radii = gen.uniform(0.15, 0.5, f)
    agg = ff.Aggregate(pts, np.full(f, n), radii, 3.0)
    im = voxelize(agg, 0.09)
    want = reference.voxelize_capsules(im.values.shape, pts, np.full(f, n), radii, im.origin, 0.09)
    assert want.sum() > 1000
    np.testing.assert_array_equal(im.values, want)


def test_a_capsule_has_its_volume():
    agg = ff.Aggregate([[0.1, 0.2, 0.3], [2.1, 1.2, 0.8]], [2], 0.4, 1.0)
    length = np.linalg.norm([2, 1, 0.5])
    want = np.pi * 0.4**2 * length + 4 / 3 * np.pi * 0.4**3
    for h in (0.08, 0.04):  # r/5, r/10
        im = voxelize(agg, h)
        assert (im.values == FIBER).sum() * h**3 == pytest.approx(want, rel=0.02)


@pytest.fixture(scope="module")
def box_fill():
    """Straight fibers without overlap in a box: the union of their capsules is their
    volume plus the end caps, exactly."""
    return ff.fill(ff.builtin("box"), crimp="t1a", length=25.0, radius=0.5, fill_fraction=0.02,
                   no_overlap=True, rng=2, measures="none")  # fmt: skip


def test_solid_fraction_matches_the_volume_fraction(box_fill):
    agg = box_fill
    assert agg.measures["overlapping_fibers"] == 0
    shape = ff.builtin("box")
    im = voxelize(agg, shape=shape)  # the default voxel: a fifth of the radius
    assert im.voxel_size == pytest.approx(0.1)
    caps = np.sum(4 / 3 * np.pi * agg.radii**3) / shape.exact_volume
    want = agg.measures["volume_fraction"] + caps
    # Discretisation: voxel centres sample each capsule's volume; at h = r/5 the error
    # of one capsule is about a percent, and it averages out over many fibers.
    assert im.solid_fraction() == pytest.approx(want, rel=0.01)
    inside = np.count_nonzero(im.values == INSIDE) + np.count_nonzero(im.values == FIBER)
    assert inside * im.voxel_size**3 == pytest.approx(shape.exact_volume, rel=0.01)
    # The same union of capsules by random probes (stats): two independent estimates.
    p = stats(agg, probes=200_000, rng=3)["porosity"]
    assert im.solid_fraction() == pytest.approx(p["solid_fraction_probed"], abs=4 * p["stderr"])


def test_porespy_reads_the_porosity(box_fill, tmp_path):
    ps = pytest.importorskip("porespy", reason="porespy is an optional test dependency")
    tifffile = pytest.importorskip("tifffile")
    path = tmp_path / "box.tif"
    ff.write(box_fill, path, voxel_size=0.25, shape=ff.builtin("box"))
    zyx = tifffile.imread(path)
    meta = json.loads((tmp_path / "box.json").read_text())
    assert zyx.shape == tuple(meta["dims"][::-1])
    with tifffile.TiffFile(path) as tif:
        assert tif.imagej_metadata["spacing"] == pytest.approx(0.25)
    # porespy's convention: 1 void, 0 solid, 2 ignored (here: outside the shape).
    porosity = ps.metrics.porosity(np.choose(zyx, [2, 0, 1]))
    assert porosity == pytest.approx(1 - meta["solid_fraction"], abs=1e-9)
    assert porosity == pytest.approx(1 - box_fill.measures["volume_fraction"], abs=0.005)


def test_porespy_tortuosity_of_a_fiberfill_tif(box_fill, tmp_path):
    """docs/materials.md: ``ps.simulations.tortuosity_fd`` on the void of the TIFF, in the
    venv that has openpnm (``make openpnm-venv``; docs/materials.md says why apart)."""
    python = ROOT / ".venv-openpnm" / "bin" / "python"
    if not python.is_file():
        pytest.skip(f"the openpnm venv {python.parent.parent} is absent: run make openpnm-venv")
    path = tmp_path / "box.tif"
    ff.write(box_fill, path, voxel_size=0.5)
    script = (
        "import sys, porespy as ps, tifffile\n"
        "void = tifffile.imread(sys.argv[1]) == 0  # [z, y, x]\n"
        "print(ps.simulations.tortuosity_fd(void, axis=2).tortuosity)\n"
    )
    run = subprocess.run([str(python), "-c", script, str(path)], capture_output=True,
                         text=True, timeout=600)  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]
    tortuosity = float(run.stdout.strip().splitlines()[-1])
    # 98 % void with thin straight fibers: the paths through it are nearly straight.
    assert 1.0 <= tortuosity < 1.2


def test_npy_output_and_sidecar(tmp_path, box_fill):
    path = tmp_path / "agg.npy"
    ff.write(box_fill, path, voxel_size=0.5)
    im = np.load(path)
    meta = json.loads((tmp_path / "agg.json").read_text())
    assert list(im.shape) == meta["dims"] and meta["axes"] == "xyz"
    assert set(np.unique(im)) == {0, 1}
    assert meta["voxel_size"] == 0.5


def test_cli_refuses_a_huge_image_before_work(tmp_path, capsys):
    out = tmp_path / "a.tif"
    code = main(["fill", "builtin:box", "-o", str(out), "--voxel-size", "0.001", "-q"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "GiB" in err and "--voxel-size" in err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_cli_fill_and_convert_write_voxels(tmp_path, capsys):
    npz, tif = tmp_path / "a.npz", tmp_path / "a.tif"
    args = ["fill", "builtin:sphere", "-n", "50", "--radius", "0.5", "--seed", "1", "-q"]
    assert main([*args, "-o", str(npz)]) == 0
    assert main(["convert", str(npz), str(tif), "--voxel-size", "0.3", "--voxel-shape"]) == 0
    meta = json.loads((tmp_path / "a.json").read_text())
    assert 0 < meta["solid_fraction"] < 0.05
    assert main(["convert", str(npz), str(tmp_path / "b.obj"), "--voxel-size", "1"]) == 2
    assert "apply to .npy and .tif" in capsys.readouterr().err


def test_shape_label_on_a_real_mesh():
    import trimesh
    from conftest import mesh_path

    shape = ff.load_mesh(mesh_path("stanford-bunny-closed-3k.off"), scale_to=50)
    agg = ff.fill(shape, 200, rng=4, resolution=64, measures="none")
    im = voxelize(agg, 0.4, shape=shape)
    want = abs(trimesh.Trimesh(shape.vertices, shape.faces).volume)
    got = np.count_nonzero(im.values > 0) * 0.4**3
    assert got == pytest.approx(want, rel=0.01)


def test_voxels_do_not_depend_on_the_thread_count():
    from fiberfill._threads import using_threads

    gen = np.random.default_rng(5)
    f, n = 300, 8
    pts = (np.cumsum(gen.normal(size=(f, n, 3)) * 0.6, axis=1)
           + gen.uniform(-5, 5, (f, 1, 3))).reshape(-1, 3)  # fmt: skip
    agg = ff.Aggregate(pts, np.full(f, n), gen.uniform(0.1, 0.4, f), 3.0)
    shape = ff.builtin("sphere")
    with using_threads(1):
        want = voxelize(agg, 0.13, shape=shape).values
    assert (want == FIBER).sum() > 10_000 and (want == INSIDE).sum() > 10_000
    for t in (2, 3):
        with using_threads(t):
            assert np.array_equal(voxelize(agg, 0.13, shape=shape).values, want)


def test_relabel_boxes_matches_the_reference_on_any_thread_count():
    import reference_materials

    from fiberfill._threads import using_threads
    from fiberfill.kernels import material as mk

    gen = np.random.default_rng(6)
    image = gen.integers(0, 3, (40, 33, 29)).astype(np.uint8)
    los = gen.integers(-8, 45, (500, 3))  # overlapping, clipped and outside boxes
    want = reference_materials.relabel_boxes(image, los, 6, 0, 2)
    for t in (1, 2, 3):
        got = image.copy()
        with using_threads(t):
            mk.relabel_boxes(got, los, 6, np.uint8(0), np.uint8(2))
        assert np.array_equal(got, want)
    got = image.copy()
    mk.relabel_boxes(got, np.zeros((0, 3), np.int64), 6, 0, 2)
    assert np.array_equal(got, image)


def test_voxel_kernels_refuse_bad_images_and_indices():
    from fiberfill.kernels import material as mk

    pts = np.array([[0.0, 0, 0], [1, 1, 1], [2, 0, 1]])
    starts, rad, lo = np.array([0, 1]), np.array([0.3, 0.3]), np.full(3, -1.0)
    image = np.zeros((20, 20, 20), np.uint8)
    mk.voxelize_capsules(image, pts, starts, rad, lo, 0.2, 1)
    assert image.sum() > 100
    calls = [
        lambda: mk.voxelize_capsules(image.astype(np.int32), pts, starts, rad, lo, 0.2, 1),
        lambda: mk.voxelize_capsules(image[:, ::2], pts, starts, rad, lo, 0.2, 1),
        lambda: mk.voxelize_capsules(image[0], pts, starts, rad, lo, 0.2, 1),
        lambda: mk.voxelize_capsules(image, pts, np.array([0, 2]), rad, lo, 0.2, 1),
        lambda: mk.voxelize_capsules(image, pts, np.array([-1, 0]), rad, lo, 0.2, 1),
        lambda: mk.voxelize_capsules(image, pts, starts, rad[:1], lo, 0.2, 1),
        lambda: mk.voxelize_capsules(image, pts, starts, rad, lo[:2], 0.2, 1),
        lambda: mk.voxelize_capsules(image, pts, starts, rad, lo, 0.0, 1),
        lambda: mk.voxelize_capsules(image, pts, starts, rad, lo, np.nan, 1),
        lambda: mk.voxelize_capsules(image, pts, starts, rad, lo, 0.2, 256),
        lambda: mk.relabel_boxes(image, np.zeros((3, 2), np.int64), 4, 0, 2),
        lambda: mk.relabel_boxes(image, np.zeros((3, 3)), 4, 0, 2),
        lambda: mk.relabel_boxes(image, np.full((3, 3), np.iinfo(np.int64).max), 4, 0, 2),
        lambda: mk.relabel_boxes(image, np.zeros((3, 3), np.int64), -1, 0, 2),
        lambda: mk.relabel_boxes(image, np.zeros((3, 3), np.int64), 1 << 62, 0, 2),
        lambda: mk.relabel_boxes(image, np.zeros((3, 3), np.int64), 4, -1, 2),
    ]
    read_only = image.copy()
    read_only.flags.writeable = False
    calls.append(lambda: mk.voxelize_capsules(read_only, pts, starts, rad, lo, 0.2, 1))
    for i, call in enumerate(calls):
        with pytest.raises(ValueError):
            call()
            pytest.fail(f"call {i} did not raise")


def test_voxelize_takes_odd_segments_without_crashing():
    from fiberfill.kernels import material as mk

    pts = np.array([[0.0, 0, 0], [np.nan, 1, 1], [1e300, 0, 1], [2, -1e300, 1], [1, 1, 1],
                    [1, 1, 1], [1, 1, 3]])  # fmt: skip
    starts = np.arange(6)
    rad = np.array([0.3, np.inf, 0.3, np.nan, 0.3, -1.0])
    image = np.zeros((20, 20, 20), np.uint8)
    mk.voxelize_capsules(image, pts, starts, rad, np.full(3, -1.0), 0.2, 1)
    assert 0 < image.sum() < image.size


def test_the_shape_test_grid_follows_the_fill_or_the_library_default(monkeypatch):
    import trimesh

    from fiberfill import sdf
    from fiberfill.beyond.voxel import ShapeTest

    box = trimesh.creation.box(extents=(10.0, 10.0, 10.0))
    mesh = ff.Mesh(box.vertices, box.faces)
    agg = ff.Aggregate(np.zeros((2, 3)), [2], 0.1, 1.0)
    monkeypatch.setattr(sdf, "DEFAULT_RESOLUTION", 20)
    assert ShapeTest.of(agg, mesh).grid.info["resolution"] == 20  # no fill: the default
    agg.params["resolution"] = 24
    assert ShapeTest.of(agg, mesh).grid.info["resolution"] == 24  # the fill's own
