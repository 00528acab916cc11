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
