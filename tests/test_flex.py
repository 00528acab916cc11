"""Flexible fibers (beyond/flex.py, ``--flex``, ``--settle``): the elastic energy and its
gradient against the plain reference, and the relaxation's rules."""

import numpy as np
import pytest
from reference import flex_energy, flex_gradient, joint_angles

from fiberfill.crimp import crimped_fibers
from fiberfill.kernels import flex as fk


@pytest.mark.parametrize("crimp", ["t2d", "t1j", "helix", "straight"])
def test_the_energy_and_its_gradient_are_the_references(crimp):
    rng = np.random.default_rng(1)
    rest, _ = crimped_fibers(4, crimp, 5.0, n_vertices=9, rng=rng)
    counts = np.full(4, 9)
    off = np.arange(5) * 9
    angles = fk.flex_rest(rest, off)
    for f in range(4):
        th, ps = joint_angles(rest[9 * f : 9 * f + 9])
        np.testing.assert_allclose(angles[0][9 * f : 9 * f + 9], th, atol=1e-12)
        np.testing.assert_allclose(angles[1][9 * f : 9 * f + 9], ps, atol=1e-12)
    x = rest + rng.normal(0, 0.05, rest.shape)
    for kb, kt in ((1.0, 0.0), (0.0, 1.0), (2.5, 0.8)):
        energy, grad = fk.flex_energy(x, off, angles, kb, kt)
        for f in range(len(counts)):
            rows = slice(9 * f, 9 * f + 9)
            assert energy[f] == pytest.approx(flex_energy(x[rows], rest[rows], kb, kt), abs=1e-12)
            np.testing.assert_allclose(grad[rows], flex_gradient(x[rows], rest[rows], kb, kt),
                                       atol=1e-6)  # fmt: skip
    energy, grad = fk.flex_energy(rest, off, angles, 1.0, 1.0)  # at rest: nothing to undo
    assert np.abs(energy).max() < 1e-20 and np.abs(grad).max() < 1e-9
