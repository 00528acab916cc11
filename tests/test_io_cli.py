"""The writer registry, atomic writes, and the CLI's convert command and export options."""

from __future__ import annotations

import numpy as np
import pytest
from _io_cases import Exploding, helix_aggregate

import fiberfill as ff
from fiberfill import io
from fiberfill.cli import main

# The single-file formats of this module set (other writers, such as Mitsuba's scene plus
# curve file, are tested by their own modules).
ALL = [".npz", ".obj", ".ply", ".usda", ".usdc", ".usd", ".hair", ".pbrt", ".glb", ".gltf"]


def test_every_writer_is_listed_with_a_description():
    assert set(ALL) <= set(io.FORMATS) <= set(io.WRITERS)
    assert io.TUBE_SUFFIXES <= set(io.WRITERS)


@pytest.mark.parametrize("suffix", ALL)
def test_every_format_writes_a_file_and_no_temporary(tmp_path, suffix):
    path = tmp_path / f"out{suffix.upper()}"  # suffixes are matched case-blind
    assert io.write(helix_aggregate(n_fibers=4), path) == path
    assert path.stat().st_size > 0
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


@pytest.mark.parametrize("suffix", [".hair", ".ply", ".usdc", ".glb", ".pbrt", ".npz"])
def test_a_failure_mid_write_leaves_no_file(tmp_path, suffix):
    agg = helix_aggregate(n_fibers=4)
    target = tmp_path / f"out{suffix}"
    target.write_bytes(b"old")  # an earlier result must survive a failed rewrite
    agg.colors = Exploding()  # the colours are written last, or at least after the header
    with pytest.raises((RuntimeError, TypeError, ValueError)):
        io.write(agg, target)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == [target.name]


def test_hair_failure_is_really_mid_write(tmp_path, monkeypatch):
    """Header, points and thickness are on disk when the colour array fails: still nothing."""
    import contextlib

    from fiberfill.io import hair

    sizes, real = [], hair.atomic_path

    @contextlib.contextmanager
    def spy(path):
        with real(path) as tmp:
            try:
                yield tmp
            except BaseException:
                sizes.append(tmp.stat().st_size)
                raise

    monkeypatch.setattr(hair, "atomic_path", spy)
    agg = helix_aggregate(n_fibers=4)
    agg.colors = Exploding()
    with pytest.raises(RuntimeError):
        io.write(agg, tmp_path / "x.hair")
    v, f = len(agg.points), agg.n_fibers
    assert sizes == [128 + 2 * f + 12 * v + 4 * v]
    assert list(tmp_path.iterdir()) == []


def test_unknown_writer_option_is_one_clear_error(tmp_path):
    with pytest.raises(ff.FiberfillError, match=r"\.usdc output takes no option 'tubes'"):
        io.write(helix_aggregate(n_fibers=2), tmp_path / "x.usdc", tubes=True)
    assert list(tmp_path.iterdir()) == []


def test_convert_writes_every_format(tmp_path, capsys):
    src = tmp_path / "agg.npz"
    agg = helix_aggregate(n_fibers=6)
    io.write(agg, src)
    outs = [str(tmp_path / f"c{s}") for s in ALL if s != ".npz"]
    assert main(["convert", str(src), *outs, "-q"]) == 0
    for out in outs:
        assert (tmp_path / out).stat().st_size > 0
    back = io.read(tmp_path / "c.hair")
    np.testing.assert_allclose(back.points, agg.points, rtol=1e-6, atol=1e-5)


def test_convert_tubes_and_shape(tmp_path, capsys):
    pytest.importorskip("pxr")
    trimesh = pytest.importorskip("trimesh")
    from pxr import Usd

    agg = helix_aggregate(n_fibers=6)
    agg.params["shape"] = {"name": "sphere", "radius": 25.0}
    src = tmp_path / "agg.npz"
    io.write(agg, src)
    ply, usdc = tmp_path / "t.ply", tmp_path / "s.usdc"
    args = ["convert", str(src), str(ply), str(usdc), "--tubes", "--tube-sides", "4"]
    assert main([*args, "--no-caps", "--with-shape", "--up-axis", "Z"]) == 0
    assert "wrote" in capsys.readouterr().out
    mesh = trimesh.load(ply, process=False)
    assert len(mesh.vertices) == 4 * len(agg.points) and not mesh.is_watertight  # no caps
    stage = Usd.Stage.Open(str(usdc))
    assert stage.GetPrimAtPath("/Fibers/Shape") and stage.GetMetadata("upAxis") == "Z"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["convert", "{d}/missing.npz", "{d}/x.ply"], "does not exist"),
        (["convert", "{d}/agg.npz", "{d}/x.xyz"], "known formats"),
        (["convert", "{d}/agg.npz", "{d}/x.usdc", "--tubes"], "--tubes applies"),
        (["convert", "{d}/agg.npz", "{d}/nofolder/x.ply"], "does not exist"),
        (["convert", "{d}/agg.npz", "{d}/x.ply", "--meters-per-unit", "-1"], "must be > 0"),
        (["convert", "{d}/agg.npz", "{d}/x.usdc", "--with-shape"], "neither a built-in"),
    ],
)
def test_convert_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, message):
    io.write(helix_aggregate(n_fibers=2), tmp_path / "agg.npz")
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main([a.format(d=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fiberfill: error:") and message in err and "\n" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_fill_writes_several_outputs_with_export_options(tmp_path, capsys):
    pytest.importorskip("pxr")
    from fiberfill.io import usd

    outs = [tmp_path / n for n in ("f.npz", "f.usda", "f.hair", "f.ply", "f.glb")]
    argv = ["fill", "builtin:sphere", "-n", "16", "--seed", "2", "-q", "--resolution", "32"]
    for out in outs:
        argv += ["-o", str(out)]
    assert main([*argv, "--with-shape", "--tubes", "--meters-per-unit", "0.001"]) == 0
    assert all(o.stat().st_size > 0 for o in outs)
    assert usd.validate(outs[1]) == []
    assert "1e-03" in outs[1].read_text() or "0.001" in outs[1].read_text()
