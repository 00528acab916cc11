"""Flexible fibers against an outside rod model (issue 23, part 7): the case of
benchmarks/bench_elastica.py whose rest is the elastic law's alone, one fiber across the
ridge at gamma = 10 with both ends hanging free, settled by fiberfill's relax and by
PyElastica, the rest shapes compared."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_elastica as be  # noqa: E402


def test_gravity_pulls_fibers_down_up():
    assert be.fiberfill_up() == "y"


def test_two_cantilevers_rest_as_pyelastica_has_them():
    pytest.importorskip(
        "elastica", reason="PyElastica (pyelastica, in the test extra) is not installed"
    )
    case = be.CASES["drape-10"]
    grid = be.case_grid(case.where, resolution=100)
    ours, res = be.fiberfill_settle(case, be.fiberfill_up(), grid)
    theirs, info = be.elastica_settle(case)
    loaded, _ = be.elastica_settle(case, end_loads=True)
    assert info["speed"] < 1e-3 and res.stretch.max() < 1e-4
    # Bent for real: the ends hang about 2.5 below the middle (it sits 3.5 up).
    sag = ours[0][:, 1].max() - ours[0][[0, -1], 1]
    assert (sag > 2.0).all()
    # Measured (grid 100; r = 0.5): 0.088 RMS, 0.185 largest against PyElastica, 0.012 and
    # 0.014 against PyElastica with fiberfill's heavier ends; bends 2.52 / 2.47 deg.
    c, e = be.compare(ours, theirs), be.compare(ours, loaded)
    assert c["rms"] < 0.15 and c["max"] < 0.3, c
    assert e["rms"] < 0.04 and e["max"] < 0.06, e
    assert c["bend"] < 0.3, c
    # The lay-down (--settle's way) and the relaxation of every fiber at once rest on the
    # same shape (measured: 2e-6 apart at most).
    together, _ = be.fiberfill_settle(case, be.fiberfill_up(), grid, drop=False)
    assert abs(together[0] - ours[0]).max() < 1e-3
