"""Small shared helpers: the one memory reading every guard uses."""

import numpy as np
import pytest

import fiberfill as ff
from fiberfill import _util, pipeline
from fiberfill.beyond import voxel


def test_every_memory_guard_reads_mem_available(tmp_path, monkeypatch):
    """A fill, a voxel image and an .npz read all size memory by ``MemAvailable`` (here 1 MB,
    with far more free): one helper, not three readings that drift apart."""
    info = tmp_path / "meminfo"
    info.write_text("MemTotal:       24000000 kB\nMemFree:        20000000 kB\n"
                    "MemAvailable:       1000 kB\n")  # fmt: skip
    monkeypatch.setattr(_util, "MEMINFO", str(info))
    assert _util.available_memory() == 1000 * 1024
    with pytest.raises(ff.FiberfillError, match="GiB of memory is available"):
        pipeline.check_memory(1, 10_000)
    with pytest.raises(ff.FiberfillError, match="half the available memory"):
        voxel.check_voxel_budget((1000, 1000, 1))
    counts = np.full(15_000, 2)
    agg = ff.Aggregate(np.zeros((30_000, 3)), counts, 0.1, 1.0)
    ff.write(agg, tmp_path / "a.npz")
    with pytest.raises(ff.FiberfillError, match="GiB to read"):
        ff.read(tmp_path / "a.npz")


def test_one_json_conversion_for_every_writer(tmp_path):
    """The .npz writer takes what the other writers take (numpy scalars and arrays, NaN)
    through the one ``json_safe``."""
    value = {"n": np.int64(3), "x": np.float32(0.5), "t": float("nan"), "v": np.arange(2.0),
             "pair": (1, float("inf")), 7: "seven"}  # fmt: skip
    want = {"n": 3, "x": 0.5, "t": None, "v": [0.0, 1.0], "pair": [1, None], "7": "seven"}
    assert _util.json_safe(value) == want
    agg = ff.Aggregate(np.zeros((2, 3)), [2], 0.1, 1.0, params={"extra": value})
    ff.write(agg, tmp_path / "a.npz")
    assert ff.read(tmp_path / "a.npz").params["extra"] == want


def test_writes_never_set_the_process_umask(tmp_path, monkeypatch):
    """``os.umask`` is process-wide: swapping it to read it (umask(0), then back) would let
    another thread (the studio's, a batch's) create a file world-writable meanwhile."""
    import os

    def refuse(mask):
        raise AssertionError(f"os.umask({mask:#o}) called while writing")

    umask = os.umask(0o022)  # (the test reads it the racy way, before the write)
    os.umask(umask)
    want = 0o666 & ~umask
    monkeypatch.setattr(os, "umask", refuse)
    agg = ff.Aggregate(np.zeros((2, 3)), [2], 0.1, 1.0)
    path = ff.write(agg, tmp_path / "a.npz")
    assert path.stat().st_mode & 0o777 == want
    assert _util._umask_from_proc(str(tmp_path / "absent")) is None
    status = tmp_path / "status"
    status.write_text("Name:\tpython\nUmask:\t0027\nState:\tR (running)\n")
    assert _util._umask_from_proc(str(status)) == 0o027
