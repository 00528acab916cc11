"""fill() as the paper's steps: one home for defaults, settings honoured or refused, the
memory guard, the shipped mesh, the aggregate's summary."""

import numpy as np
import pytest

import fiberfill as ff
from fiberfill import pipeline
from fiberfill.aggregate import fiber_offsets, vertex_index, vertex_ranges


def test_fit_params_none_means_the_defaults():
    a = ff.fill(ff.builtin("sphere"), 64, rng=1, fit_params=None, resolution=32, measures="none")
    b = ff.fill(ff.builtin("sphere"), 64, rng=1, fit_params=ff.FitParams(), resolution=32,
                measures="none")  # fmt: skip
    np.testing.assert_array_equal(a.points, b.points)
    assert a.params["fit"] == ff.FitParams().as_dict()


def test_defaults_live_in_the_library():
    agg = ff.fill(ff.builtin("sphere"), resolution=32, rng=1, measures="none")
    kind = ff.FiberKind()
    assert agg.n_fibers == pipeline.DEFAULT_COUNT
    assert agg.params["kinds"] == [kind.as_dict()]
    assert agg.params["resolution"] == 32
    with pytest.raises(ff.FiberfillError, match="not both"):
        ff.fill(ff.builtin("sphere"), 8, kinds=[kind], radius=0.1)


def test_contact_gap_is_honoured_or_refused():
    shape = ff.builtin("sphere")
    agg = ff.fill(shape, 32, radius=0.2, no_overlap=True, resolution=32, rng=1, measures="none",
                  contact_params=ff.ContactParams(gap=0.1))  # fmt: skip
    assert agg.params["contact"]["gap"] == 0.1
    agg = ff.fill(shape, 32, radius=0.2, no_overlap=True, resolution=32, rng=1, measures="none",
                  gap=0.05)  # fmt: skip
    assert agg.params["contact"]["gap"] == 0.05
    with pytest.raises(ff.FiberfillError, match="give one"):
        ff.fill(shape, 32, no_overlap=True, gap=0.05, contact_params=ff.ContactParams(gap=0.1))


def test_memory_guard_reads_mem_available(tmp_path):
    info = tmp_path / "meminfo"
    info.write_text("MemTotal:       24000000 kB\nMemFree:          100000 kB\n"
                    "MemAvailable:   20000000 kB\n")  # fmt: skip
    assert pipeline.available_memory(str(info)) == 20000000 * 1024
    have = pipeline.available_memory(str(info))
    per = pipeline.fiber_memory_bytes(1)
    pipeline.check_memory(10, have // per, have=have)  # just fits
    with pytest.raises(ff.FiberfillError, match="GiB of memory is available"):
        pipeline.check_memory(10, have // per + 1, have=have)
    assert pipeline.available_memory(str(tmp_path / "absent")) is not None  # sysconf fallback


def test_fill_refuses_more_than_memory_holds(monkeypatch):
    monkeypatch.setattr(pipeline, "available_memory", lambda: 10**6)
    with pytest.raises(ff.FiberfillError, match="need about"):
        ff.fill(ff.builtin("sphere"), 1000, resolution=32)


def test_offset_helpers_match_loops():
    counts = np.array([3, 1, 4, 2])
    off = fiber_offsets(counts)
    assert off.tolist() == [0, 3, 4, 8, 10]
    fibers = np.array([2, 0, 3])
    want = np.concatenate([np.arange(off[f], off[f + 1]) for f in fibers])
    np.testing.assert_array_equal(vertex_index(off, counts, fibers), want)
    np.testing.assert_array_equal(
        vertex_ranges(np.array([7, 0]), np.array([2, 3])), [7, 8, 0, 1, 2]
    )
    assert vertex_index(off, counts, np.array([], int)).size == 0


def test_aggregate_prints_a_short_summary():
    agg = ff.fill(ff.builtin("sphere"), 500, resolution=32, rng=5)
    text = repr(agg)
    assert text.count("\n") == 0 and len(text) < 300
    assert "500 fibers" in text and "16000 vertices" in text and "seed 5" in text


def test_builtin_spot_ships_and_fills():
    spot = ff.builtin("spot")
    lo, hi = spot.bounds
    assert max(hi - lo) == pytest.approx(50.0)
    agg = ff.fill(spot, 300, length=8.0, rng=2)
    assert agg.measures["vertex_containment"] > 0.99
    assert agg.params["shape"]["builtin"] == "spot"
    rebuilt = ff.shapes.shape_from_description(agg.params["shape"])
    np.testing.assert_allclose(rebuilt.vertices, spot.vertices)
    from fiberfill.io.mitsuba import ghost_mesh

    v, f = ghost_mesh(agg)
    assert len(f) == 5856


def test_a_broken_mesh_is_an_error_not_a_missing_ghost(tmp_path):
    from fiberfill.io.mitsuba import ghost_mesh

    mesh = tmp_path / "m.obj"
    mesh.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    agg = ff.fill(ff.load_mesh(mesh, scale_to=20), 4, length=2.0, rng=1, measures="none")
    assert ghost_mesh(agg) is not None
    mesh.write_bytes(b"\x00garbage")
    with pytest.raises(ff.FiberfillError):
        ghost_mesh(agg)
    mesh.unlink()
    assert ghost_mesh(agg) is None


def test_small_pages_turns_numpy_huge_pages_off_and_back(monkeypatch):
    # fill() allocates without numpy's huge-page advice (slow first touch where
    # the kernel compacts memory for it), then restore numpy's setting; a person's own
    # NUMPY_MADVISE_HUGEPAGE is left alone.
    from numpy._core.multiarray import _set_madvise_hugepage as setting

    from fiberfill._util import HUGEPAGE_ENV, small_pages

    monkeypatch.delenv(HUGEPAGE_ENV, raising=False)
    before = setting(True)
    try:
        with small_pages():
            assert setting(False) is False  # off inside (and reading it leaves it off)
        assert setting(True) is True  # restored
        monkeypatch.setenv(HUGEPAGE_ENV, "1")
        with small_pages():
            assert setting(True) is True  # the person's choice stands
    finally:
        setting(before)


def test_measure_and_measures_are_never_one_silently_over_the_other():
    shape = ff.builtin("sphere")
    with pytest.raises(ff.FiberfillError, match="give only measures"):
        ff.fill(shape, 8, resolution=16, rng=1, measures="full", measure=False)
    with pytest.warns(DeprecationWarning, match="measures='none'") as caught:
        agg = ff.fill(shape, 8, resolution=16, rng=1, measure=False)
    assert caught[0].filename == __file__  # points at the caller, past the decorators
    assert "vertex_containment" not in agg.measures
    assert ff.fill(shape, 8, resolution=16, rng=1).measures["measures_level"] == "fast"


def test_measures_later_are_a_plain_fill_s_and_the_command_line_writes_them(tmp_path):
    """``fill_staged`` (the studio) and ``fiberfill fill`` (which reads the measures while
    it writes the vertices) give a plain fill's measures, to the last digit; their whole
    time counts the measures, as a plain fill's does."""
    from fiberfill.cli import main

    timing = ("seconds", "t1", "t2", "grid_cached")
    plain = ff.fill(ff.builtin("blob"), 300, rng=4, resolution=32).measures
    agg, measure = ff.fill_staged(ff.builtin("blob"), 300, rng=4, resolution=32)
    before = agg.measures["total_seconds"]
    later = measure()
    assert later["total_seconds"] == before + later["measure_seconds"]
    assert main(["fill", "builtin:blob", "-n", "300", "--seed", "4", "--resolution", "32",
                 "-o", str(tmp_path / "a.npz"), "-q"]) == 0  # fmt: skip
    written = ff.read(tmp_path / "a.npz").measures
    # One thread: nothing beside (the measures, then the file), the same fibers and measures.
    assert main(["fill", "builtin:blob", "-n", "300", "--seed", "4", "--resolution", "32",
                 "-o", str(tmp_path / "b.npz"), "-q", "--threads", "1"]) == 0  # fmt: skip
    alone = ff.read(tmp_path / "b.npz")
    assert np.array_equal(alone.points, ff.read(tmp_path / "a.npz").points)
    for got in (later, written, alone.measures):
        assert got.keys() == plain.keys()
        assert {k: v for k, v in got.items() if not k.endswith(timing)} == {
            k: v for k, v in plain.items() if not k.endswith(timing)
        }
