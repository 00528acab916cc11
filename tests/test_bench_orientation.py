"""The voxel-image orientation tensor of benchmarks/_common.py (the porespy comparison,
issue 24): single straight cylinders of known axis, one along x and one tilted."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from _common import image_orientation_tensor  # noqa: E402


def _cylinder(axis, n=48, r=3.0):
    p = np.stack(np.indices((n, n, n)), -1) - (n - 1) / 2
    d = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.sum(np.cross(p, d) ** 2, -1) <= r * r, d


@pytest.mark.parametrize("axis", [(1, 0, 0), (0, 0, 1), (1, 1, 1), (0.94, 0.34, 0.0)])
def test_one_cylinder_gives_its_axis(axis):
    solid, d = _cylinder(axis)
    A = image_orientation_tensor(solid)
    assert np.trace(A) == pytest.approx(1.0)
    np.testing.assert_allclose(A, np.outer(d, d), atol=0.01)


def test_crossing_cylinders_average_by_volume():
    x, _ = _cylinder((1, 0, 0))
    y, _ = _cylinder((0, 1, 0))
    A = image_orientation_tensor(x | y)
    # equal volumes, the crossing shared: half along x, half along y, none along z
    np.testing.assert_allclose(np.diag(A), [0.5, 0.5, 0.0], atol=0.03)
    assert abs(A[0, 1]) < 0.01
