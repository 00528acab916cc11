"""The native .npz reloads exactly; OBJ polylines hold every fiber as one ``l`` element."""

import numpy as np
import pytest
import trimesh

import fiberfill as ff


@pytest.fixture(scope="module")
def agg():
    kinds = [
        ff.FiberKind("t2d", 10.0, 32, 0.05, (0.8, 0.7, 0.6), 2.0, "cotton"),
        ff.FiberKind("t1h", (3.0, 6.0), 12, 0.02, (0.1, 0.1, 0.1), 1.0, "hair"),
    ]
    return ff.fill(ff.builtin("blob"), 90, kinds=kinds, rng=2, resolution=32)


def test_npz_round_trip_is_exact(agg, tmp_path):
    path = ff.write(agg, tmp_path / "a.npz")
    back = ff.read(path)
    for key in ("points", "counts", "radii", "lengths", "colors", "kinds", "convergence"):
        assert np.array_equal(getattr(back, key), getattr(agg, key)), key
    assert back.params == agg.params and back.measures == agg.measures


def test_npz_members_are_np_savez_s_and_the_measures_can_come_last(agg, tmp_path, monkeypatch):
    """The writer writes numpy's members one by one, the arrays first, so that the command
    line can write the vertices while the measures are still read (``measured``)."""
    from fiberfill.io import npz

    order = []
    member = npz._member
    monkeypatch.setattr(npz, "_member", lambda zf, key, value: (order.append(key),
                                                               member(zf, key, value)))  # fmt: skip
    late = ff.Aggregate(**{k: getattr(agg, k) for k in ("points", "counts", "radii", "lengths",
                           "colors", "kinds", "convergence", "params")}, measures={})  # fmt: skip

    def measured():
        order.append("measured")
        late.measures.update(agg.measures, late=1.5)

    npz.write(late, tmp_path / "a.npz", measured=measured)
    assert order.index("measured") == order.index("params") - 1
    assert order.index("points") < order.index("measured") < order.index("measures")
    back = ff.read(tmp_path / "a.npz")
    assert back.measures == {**agg.measures, "late": 1.5}
    np.savez(tmp_path / "b.npz", points=agg.points, counts=agg.counts)
    with np.load(tmp_path / "a.npz") as a, np.load(tmp_path / "b.npz") as b:
        assert np.array_equal(a["points"], b["points"]) and a["points"].dtype == b["points"].dtype


def test_mixture_counts_and_colours(agg):
    assert np.bincount(agg.kinds).tolist() == [60, 30]
    assert sorted(set(agg.counts.tolist())) == [12, 32]
    np.testing.assert_allclose(agg.colors[agg.kinds == 1], 0.1)


def test_obj_polylines(agg, tmp_path):
    path = ff.write(agg, tmp_path / "a.obj")
    lines = path.read_text().splitlines()
    v = np.array([[float(x) for x in ln.split()[1:]] for ln in lines if ln.startswith("v ")])
    polys = [[int(i) - 1 for i in ln.split()[1:]] for ln in lines if ln.startswith("l ")]
    assert len(polys) == agg.n_fibers
    np.testing.assert_allclose(v, agg.points, rtol=1e-6, atol=1e-5)
    assert [len(p) for p in polys] == agg.counts.tolist()
    assert np.array_equal(np.concatenate(polys), np.arange(len(agg.points)))
    # trimesh reads the vertices of an OBJ line file (it has no polyline element).
    assert len(trimesh.load(path).vertices) == len(agg.points)


def test_failed_write_leaves_nothing(agg, tmp_path):
    class Boom(Exception):
        pass

    bad = ff.Aggregate(agg.points, agg.counts, agg.radii, agg.lengths, params={"x": Boom})
    with pytest.raises(TypeError):
        ff.write(bad, tmp_path / "a.npz")  # params are not JSON: fails mid-write
    assert list(tmp_path.iterdir()) == []


def test_written_files_follow_the_umask(agg, tmp_path):
    import os

    old = os.umask(0o022)
    try:
        path = ff.write(agg, tmp_path / "mode.npz")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o644


# --- the fixed-point text of the OBJ and pbrt writers (io/_text.py) ------------------------


def _text_values(gen, decimals):
    """Random magnitudes over the writer's whole range, ties, near-ties and edge values."""
    lim = 9e18 / 10.0**decimals
    scale = 10.0**decimals
    k = gen.integers(-(10**7), 10**7, 3000)
    v = np.concatenate([
        gen.normal(size=3000) * 10.0 ** gen.uniform(-25, np.log10(lim) - 0.01, 3000),
        (k + 0.5) / scale,  # ties (where the quotient is exact)
        k / scale,
        (k + 0.5 + gen.uniform(-1e-7, 1e-7, 3000)) / scale,  # near ties
        [0.0, -0.0, 5e-324, -5e-324, 1e-300, -1e-300, 0.5 / scale, -0.5 / scale,
         0.49999999999999994 / scale, np.nextafter(lim, 0), -np.nextafter(lim, 0), 2.0**53,
         2.0**53 + 2, 1.0, -1.0, 0.1, 0.2, 0.3, 1 / 3, -2 / 3, 123456789.125, 0.125, 2.5],
    ])  # fmt: skip
    return v[np.abs(v) * scale < 9e18]


@pytest.mark.parametrize("decimals", range(16))
def test_format_rows_matches_the_reference_digit_for_digit(decimals):
    import reference_materials

    from fiberfill.io._text import format_rows

    gen = np.random.default_rng(decimals)
    v = _text_values(gen, decimals)
    got = format_rows(v[:, None], [b"", b"\n"], decimals).split(b"\n")[:-1]
    want = [reference_materials.format_number(x, decimals) for x in v]
    assert got == want
    rows = v[: len(v) // 3 * 3].reshape(-1, 3)
    lits = [b"v ", b" ", b"   ", b"\n"]
    want = reference_materials.format_rows(rows, lits, decimals)
    assert format_rows(rows, lits, decimals) == want


def test_format_rows_agrees_with_pythons_formatting_away_from_ties():
    """Where |v| 10**d is further from a tie than a millionth and the float error of
    ``|v| * 10**d + 0.5``, the text is Python's ``%.*f`` without trailing zeros (and
    without the sign of a zero)."""
    from decimal import Decimal

    from fiberfill.io._text import format_rows

    gen = np.random.default_rng(20)
    checked = 0
    for d in range(16):
        v = gen.normal(size=400) * 10.0 ** gen.uniform(-d - 2, 17 - d, 400)
        got = format_rows(v[:, None], [b"", b"\n"], d).decode().split("\n")[:-1]
        for x, text in zip(v.tolist(), got, strict=True):
            frac = (abs(Decimal(x)) * 10**d) % 1
            # The product and the + 0.5 are rounded floats: near a tie, within their error.
            err = max(1e-6, 2.0 * float(np.spacing(abs(x) * 10.0**d)))
            if abs(frac - Decimal("0.5")) < Decimal(err):
                continue
            want = f"{x:.{d}f}"
            want = want.rstrip("0").rstrip(".") if "." in want else want
            want = "0" if want in ("-0", "") else want
            assert text == want, (x, d)
            checked += 1
    assert checked > 5000


def test_format_rows_writes_integers_as_str_and_exact_decimals():
    from fiberfill.io._text import format_rows

    idx = np.arange(1, 200_001).reshape(-1, 8) * 37
    text = format_rows(idx, [b"l "] + [b" "] * 7 + [b"\n"], 0)
    assert text == "".join("l " + " ".join(map(str, r)) + "\n" for r in idx.tolist()).encode()
    # Exact in 10 decimals, and |v| 10**10 + 0.5 is exact below 2**52.
    dyadic = np.random.default_rng(21).integers(-(4 * 10**8), 4 * 10**8, 5000) / 1024.0
    text = format_rows(dyadic[:, None], [b"", b"\n"], 10).decode().split("\n")[:-1]
    assert text == [f"{x:.10f}".rstrip("0").rstrip(".") for x in dyadic.tolist()]


def test_format_rows_edge_shapes_and_refusals():
    from fiberfill._util import FiberfillError
    from fiberfill.io._text import format_rows

    assert format_rows(np.zeros((3, 0)), [b"x\n"], 2) == b"x\nx\nx\n"
    assert format_rows(np.zeros((0, 3)), [b"a", b"b", b"c", b"d"], 2) == b""
    assert format_rows(np.array([[1.5, -2.25]]), [b"", b"", b""], [1, 2]) == b"1.5-2.25"
    assert format_rows(np.array([[-0.0, -0.004, 0.005]]), [b"", b" ", b" ", b""], 2) == b"0 0 0.01"
    assert format_rows(np.array([[0.125, 2.5]]), [b"", b" ", b""], [2, 0]) == b"0.13 3"
    for bad in (np.nan, np.inf, -np.inf):
        with pytest.raises(FiberfillError):
            format_rows(np.array([[1.0, bad]]), [b""] * 3, 3)
    with pytest.raises(ValueError):
        format_rows(np.array([[1.0]]), [b"", b""], 16)
    with pytest.raises(ValueError):
        format_rows(np.array([[1.0]]), [b"", b""], -1)
    with pytest.raises(ValueError):
        format_rows(np.array([[9e18]]), [b"", b""], 0)
    with pytest.raises(ValueError):
        format_rows(np.array([[1e4]]), [b"", b""], 15)
    with pytest.raises(ValueError):
        format_rows(np.array([[1.0]]), [b""], 0)
    with pytest.raises(ValueError):
        format_rows(np.array([1.0]), [b"", b""], 0)
