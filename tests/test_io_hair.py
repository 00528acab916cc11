"""HAIR format: the reader against bytes built here with struct, the writer against both.

The layout, from Cem Yuksel's published description of the format: a 128-byte header
(``"HAIR"``, strand count, point count, array bit flags, default segments, default
thickness, default transparency, default colour, 88 bytes of information), then the
segments (uint16 per strand), points (3 float32 per point), thickness, transparency
(float32 per point) and colour (3 float32 per point) arrays, each only where its bit is set.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest
from _io_cases import helix_aggregate

import fiberfill as ff
from fiberfill.io import hair

SEGMENTS, POINTS, THICKNESS, TRANSPARENCY, COLORS = 1, 2, 4, 8, 16


def _header(n_strands, n_points, flags, d_seg=0, d_thick=1.0, d_transp=0.0, d_color=(1, 1, 1)):
    info = b"made by the test".ljust(88, b"\0")
    out = b"HAIR" + struct.pack("<III", n_strands, n_points, flags)
    out += struct.pack("<I", d_seg) + struct.pack("<ff", d_thick, d_transp)
    out += struct.pack("<fff", *d_color) + info
    assert len(out) == 128
    return out


def test_reader_reads_every_array_built_with_struct(tmp_path):
    # Two strands: 3 points and 2 points.
    pts = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (5, 5, 5), (5, 6, 5)]
    thick = [0.2, 0.3, 0.4, 0.6, 0.7]
    transp = [0.0, 0.1, 0.2, 0.3, 0.4]
    cols = [(1, 0, 0)] * 3 + [(0, 0, 1)] * 2
    data = _header(2, 5, SEGMENTS | POINTS | THICKNESS | TRANSPARENCY | COLORS)
    data += struct.pack("<2H", 2, 1)
    data += struct.pack("<15f", *np.ravel(pts))
    data += struct.pack("<5f", *thick)
    data += struct.pack("<5f", *transp)
    data += struct.pack("<15f", *np.ravel(cols))
    path = tmp_path / "two.hair"
    path.write_bytes(data)
    agg = hair.read(path)
    assert agg.counts.tolist() == [3, 2]
    np.testing.assert_allclose(agg.points, pts)
    np.testing.assert_allclose(agg.radii, [0.1, 0.3])  # half the root thickness
    np.testing.assert_allclose(agg.colors, [(1, 0, 0), (0, 0, 1)])
    np.testing.assert_allclose(agg.lengths, [2.0, 1.0])


def test_reader_uses_header_defaults_without_segments_or_thickness(tmp_path):
    data = _header(2, 4, POINTS, d_seg=1, d_thick=0.5)
    data += struct.pack("<12f", 0, 0, 0, 0, 0, 3, 1, 1, 1, 1, 1, 2)
    path = tmp_path / "defaults.hair"
    path.write_bytes(data)
    agg = hair.read(path)
    assert agg.counts.tolist() == [2, 2]
    np.testing.assert_allclose(agg.radii, [0.25, 0.25])
    np.testing.assert_allclose(agg.lengths, [3.0, 1.0])
    assert agg.colors is None


def _parse(data: bytes) -> dict:
    """The test's own decoding of a HAIR file, straight from the layout above."""
    sig = data[:4]
    n_strands, n_points, flags, d_seg = struct.unpack_from("<4I", data, 4)
    d_thick, d_transp = struct.unpack_from("<2f", data, 20)
    d_color = struct.unpack_from("<3f", data, 28)
    info = data[40:128]
    pos, out = 128, {}
    for bit, name, fmt, count in [
        (SEGMENTS, "segments", "H", n_strands),
        (POINTS, "points", "f", 3 * n_points),
        (THICKNESS, "thickness", "f", n_points),
        (TRANSPARENCY, "transparency", "f", n_points),
        (COLORS, "colors", "f", 3 * n_points),
    ]:
        if flags & bit:
            out[name] = struct.unpack_from(f"<{count}{fmt}", data, pos)
            pos += struct.calcsize(f"<{count}{fmt}")
    assert pos == len(data), "file longer or shorter than its header says"
    return dict(
        sig=sig, n_strands=n_strands, n_points=n_points, flags=flags, d_seg=d_seg,
        d_thick=d_thick, d_transp=d_transp, d_color=d_color, info=info, **out,
    )  # fmt: skip


def test_writer_bytes_follow_the_published_layout(tmp_path):
    agg = helix_aggregate()
    path = tmp_path / "fibers.hair"
    ff.write(agg, path)
    f = _parse(path.read_bytes())
    assert f["sig"] == b"HAIR"
    assert (f["n_strands"], f["n_points"]) == (agg.n_fibers, len(agg.points))
    assert f["flags"] == SEGMENTS | POINTS | THICKNESS | COLORS
    assert f["info"].startswith(b"fiberfill") and f["info"].endswith(b"\0")
    assert list(f["segments"]) == (agg.counts - 1).tolist()
    np.testing.assert_allclose(np.reshape(f["points"], (-1, 3)), agg.points, rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(f["thickness"], np.repeat(2 * agg.radii, agg.counts), rtol=1e-6)
    np.testing.assert_allclose(
        np.reshape(f["colors"], (-1, 3)), np.repeat(agg.colors, agg.counts, axis=0)
    )


def test_writer_without_colours_sets_no_colour_bit(tmp_path):
    agg = helix_aggregate(colors=False)
    path = tmp_path / "plain.hair"
    ff.write(agg, path)
    f = _parse(path.read_bytes())
    assert f["flags"] == SEGMENTS | POINTS | THICKNESS and "colors" not in f


def test_hair_round_trip_through_reader_and_io_read(tmp_path):
    agg = helix_aggregate()
    path = tmp_path / "round.hair"
    ff.write(agg, path)
    back = ff.read(path)
    assert back.counts.tolist() == agg.counts.tolist()
    np.testing.assert_allclose(back.points, agg.points, rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(back.radii, agg.radii, rtol=1e-6)
    np.testing.assert_allclose(back.lengths, agg.lengths, rtol=1e-5)
    np.testing.assert_allclose(back.colors, agg.colors)


def test_hair_rejects_too_long_fibers_and_bad_files(tmp_path):
    long = ff.Aggregate(np.zeros((70000, 3)), [70000], 0.1, 1.0)
    with pytest.raises(ff.FiberfillError, match="at most 65536"):
        ff.write(long, tmp_path / "long.hair")
    assert list(tmp_path.iterdir()) == []
    bad = tmp_path / "bad.hair"
    bad.write_bytes(b"NOPE" + b"\0" * 124)
    with pytest.raises(ff.FiberfillError, match="starts with"):
        hair.read(bad)
    short = tmp_path / "short.hair"
    short.write_bytes(_header(1, 10, POINTS, d_seg=9) + b"\0" * 12)
    with pytest.raises(ff.FiberfillError, match="truncated"):
        hair.read(short)
