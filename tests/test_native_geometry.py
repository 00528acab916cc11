"""The core's shared geometry (src/native/common.hpp): one segment distance for the contact
pass and the stats, right on near-parallel segments, where the guards of the copies it
replaced differed (``denom > 0`` against ``denom > 1e-14 a e``)."""

from __future__ import annotations

import numpy as np

from fiberfill.kernels import contact as ck
from fiberfill.kernels import material as mk


def _brute(p0, p1, q0, q1, n=2001):
    s = np.linspace(0.0, 1.0, n)
    a = p0 + s[:, None] * (p1 - p0)
    b = q0 + s[:, None] * (q1 - q0)
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    return d.min()


def _pairs(rng, n):
    """Segment pairs, many of them parallel or within 1e-9 rad of it."""
    p0 = rng.normal(size=(n, 3))
    d1 = rng.normal(size=(n, 3))
    d2 = d1 * rng.uniform(0.2, 2.0, (n, 1))
    d2[::3] += rng.normal(size=(len(d2[::3]), 3)) * 1e-9  # nearly parallel
    d2[1::3] = rng.normal(size=(len(d2[1::3]), 3))  # general position
    q0 = p0 + rng.normal(size=(n, 3)) * 0.5
    return p0, p0 + d1, q0, q0 + d2


def test_one_segment_distance_for_contact_and_stats():
    p0, p1, q0, q1 = _pairs(np.random.default_rng(1), 300)
    contact = ck._seg_dist_many(p0, p1, q0, q1)
    stats = mk.segment_distance(p0, p1, q0, q1)
    np.testing.assert_array_equal(contact, stats)


def test_near_parallel_segments_get_their_distance():
    p0, p1, q0, q1 = _pairs(np.random.default_rng(2), 60)
    got = ck._seg_dist_many(p0, p1, q0, q1)
    want = np.array([_brute(*r) for r in zip(p0, p1, q0, q1, strict=True)])
    # The brute force samples 2001 points a segment: it is at most a step's length above.
    # Segments within 1e-9 rad of parallel take s = 0 (the guard): off by about that angle
    # times their length, far below any gap the contact pass or the stats read.
    step = np.maximum(np.linalg.norm(p1 - p0, axis=1), np.linalg.norm(q1 - q0, axis=1)) / 2000
    assert np.all(got <= want + 1e-8) and np.all(want - got <= step)
