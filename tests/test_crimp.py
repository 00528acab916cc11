"""Fibers (paper §3.1): lengths, straightness, planarity, constant curvature and torsion."""

import numpy as np
import pytest

import fiberfill as ff
from fiberfill.crimp import Crimp, FiberKind, Lengths, crimped_fibers, split_count


def _fibers(crimp, count=20, length=10.0, n=32, seed=3):
    pts, lens = crimped_fibers(count, crimp, length, n_vertices=n, rng=seed)
    return pts.reshape(count, n, 3), lens


def _turning(d):
    """Angles (degrees) between consecutive segment directions ``d (..., S, 3)``."""
    u = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip((u[..., 1:, :] * u[..., :-1, :]).sum(-1), -1, 1)))


def _dihedral(d):
    """Angles (degrees) between consecutive bending planes of directions ``d (S, 3)``."""
    b = np.cross(d[:-1], d[1:])
    b /= np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip((b[1:] * b[:-1]).sum(-1), -1, 1)))


@pytest.mark.parametrize("name", list(ff.PRESETS))
def test_every_segment_has_length_l_over_n_minus_1(name):
    pts, lens = _fibers(name, length=(5.0, 15.0))
    seg = np.linalg.norm(np.diff(pts, axis=1), axis=2)
    np.testing.assert_allclose(seg, np.repeat(lens[:, None] / 31, 31, axis=1), rtol=1e-12)


def test_first_segment_on_plus_y_and_vertex_count():
    pts, _ = _fibers("t1j", n=17)
    assert pts.shape == (20, 17, 3)
    np.testing.assert_allclose(pts[:, 0], 0)
    d = pts[:, 1] - pts[:, 0]
    np.testing.assert_allclose(d / np.linalg.norm(d, axis=1, keepdims=True), [[0, 1, 0]] * 20)


@pytest.mark.parametrize("name", ["t1a", "t2a", "straight"])
def test_straight_presets_are_straight(name):
    pts, lens = _fibers(name)
    np.testing.assert_allclose(np.linalg.norm(pts[:, -1] - pts[:, 0], axis=1), lens, rtol=1e-12)


@pytest.mark.parametrize("name", ["t1b", "t1c", "t1g", "t1h", "t1i", "t2b", "t2c", "wavy"])
def test_theta_only_presets_are_planar(name):
    pts, _ = _fibers(name)
    for fiber in pts:
        centred = fiber - fiber.mean(axis=0)
        smallest = np.linalg.svd(centred, compute_uv=False)[-1]
        assert smallest < 1e-9, smallest


@pytest.mark.parametrize("name", ["t1b", "t1c", "t1d", "t1e", "t1f"])
def test_constant_angles_give_constant_curvature_and_torsion(name):
    c = ff.preset(name)
    pts, _ = _fibers(name, count=3)
    d = np.diff(pts, axis=1)
    np.testing.assert_allclose(_turning(d), c.theta_max, atol=1e-9)
    if c.phi_max > 0:
        for fiber_d in d:
            np.testing.assert_allclose(_dihedral(fiber_d), c.phi_max, atol=1e-7)


def test_angle_ranges_bound_the_bend():
    pts, _ = _fibers("t2c", count=50)
    turn = _turning(np.diff(pts, axis=1))
    assert turn.max() <= 10.8 + 1e-9
    assert turn.max() > 9.0  # the range is used, not only its middle


def test_presets_are_the_papers_tables():
    assert ff.preset("t1j") == Crimp(21.0, 39.6, -3.6, 18.0, name="t1j", look="strongly crimped")
    assert ff.preset("T2D").phi_max == 36 and ff.preset("t2d").theta_max == 10.8
    assert {f"t1{c}" for c in "abcdefghij"} | {f"t2{c}" for c in "abcd"} <= set(ff.PRESETS)


def test_same_seed_same_fibers():
    a, _ = crimped_fibers(10, "t2d", 10, rng=5)
    b, _ = crimped_fibers(10, "t2d", 10, rng=5)
    c, _ = crimped_fibers(10, "t2d", 10, rng=6)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(phi_min=5, phi_max=1), "phi range"),
        (dict(theta_min=5, theta_max=1), "theta range"),
        (dict(theta_min=float("nan")), "finite"),
        (dict(phi_max=400), "[-180, 180]"),
    ],
)
def test_bad_crimp_ranges(kwargs, message):
    with pytest.raises(ff.FiberfillError, match=message.replace("[", r"\[").replace("]", r"\]")):
        Crimp(**kwargs)


def test_bad_lengths_and_presets():
    with pytest.raises(ff.FiberfillError, match="must be > 0"):
        Lengths.of(-1.0)
    with pytest.raises(ff.FiberfillError, match="min <= max"):
        Lengths.of((5.0, 2.0))
    with pytest.raises(ff.FiberfillError, match="unknown crimp preset"):
        ff.preset("t3z")
    with pytest.raises(ff.FiberfillError, match="vertices per fiber"):
        FiberKind(n_vertices=2)


def test_length_distributions():
    rng = np.random.default_rng(1)
    u = Lengths.of((5.0, 15.0)).sample(10000, rng)
    assert 5 <= u.min() and u.max() <= 15 and abs(u.mean() - 10) < 0.2
    ln = Lengths("lognormal", 10.0, 0.3, lo=4.0, hi=20.0).sample(10000, rng)
    assert 4 <= ln.min() and ln.max() <= 20 and abs(np.median(ln) - 10) < 0.3


def test_split_count_is_exact():
    assert split_count(10, [1, 1, 1]).tolist() == [4, 3, 3]
    assert split_count(2048, [0.5, 0.3, 0.2]).sum() == 2048


def test_crimp_kernel_matches_reference():
    from reference import crimp

    from fiberfill.kernels import fit as _kernels

    rng = np.random.default_rng(9)
    theta, phi = rng.uniform(-0.5, 0.5, (7, 10)), rng.uniform(-1, 1, (7, 10))
    seg = rng.uniform(0.1, 2, 7)
    np.testing.assert_allclose(
        _kernels.crimp_polylines(theta, phi, seg, 12), crimp(theta, phi, seg, 12), atol=1e-12
    )


def test_crimp_kernel_on_one_two_and_three_threads_agree():
    # Above SERIAL_BELOW vertices the kernel cuts its fibers into chunks on threads.
    from fiberfill._threads import using_threads
    from fiberfill.kernels import fit as _kernels

    rng = np.random.default_rng(3)
    count = _kernels.SERIAL_BELOW // 16 + 300
    theta, phi = rng.uniform(-0.5, 0.5, (count, 14)), rng.uniform(-1, 1, (count, 14))
    seg = rng.uniform(0.1, 2, count)
    with using_threads(1):
        alone = _kernels.crimp_polylines(theta, phi, seg, 16)
    for threads in (2, 3):
        with using_threads(threads):
            np.testing.assert_array_equal(_kernels.crimp_polylines(theta, phi, seg, 16), alone)


def test_crimp_kernel_refuses_bad_input():
    from fiberfill.kernels import fit as _kernels

    theta = np.zeros((3, 4))
    bad = [
        (theta, theta, np.ones(3), 1),
        (theta, theta, np.ones(3), 7),  # 5 joints, 4 angles a fiber
        (theta, theta[:, :3], np.ones(3), 5),
        (theta, theta, np.ones(2), 5),
        (theta[0], theta[0], np.ones(3), 5),
        (theta, theta, np.ones(3), 2.5),
    ]
    for args in bad:
        with pytest.raises(ValueError):
            _kernels.crimp_polylines(*args)
    # Wider angle arrays than the joints are read by row, as before.
    wide = np.random.default_rng(1).uniform(-1, 1, (3, 9))
    np.testing.assert_array_equal(_kernels.crimp_polylines(wide, wide, np.ones(3), 5),
                                  _kernels.crimp_polylines(wide[:, :3], wide[:, :3],
                                                           np.ones(3), 5))  # fmt: skip
    assert _kernels.crimp_polylines(theta[:0], theta[:0], np.ones(0), 5).shape == (0, 3)


@pytest.mark.parametrize(
    ("count", "crimp", "n", "gen"),
    [
        (3 * 2**15 + 17, "t2d", 32, np.random.PCG64),  # blocks; the twists drawn ahead
        (40_000, "t1e", 9, np.random.PCG64),  # constant twists: nothing drawn ahead
        (5000, "t1a", 32, np.random.PCG64),  # straight: no draws at all
        (2**15 + 5, "t2a", 12, np.random.MT19937),  # cannot skip ahead: drawn in a row
    ],
)
def test_crimp_beside_is_crimped_fibers(count, crimp, n, gen):
    """The crimp on a thread beside the caller, its angles drawn a block at a time (the
    twists from a generator copy skipped past the bends): the same fibers and lengths,
    and the generator left where ``crimped_fibers`` leaves it."""
    from fiberfill._threads import using_threads
    from fiberfill.crimp import crimp_beside

    r1 = np.random.Generator(gen(5))
    p1, l1 = crimped_fibers(count, crimp, (5.0, 12.0), n_vertices=n, rng=r1)
    r2 = np.random.Generator(gen(5))
    out = np.full((count * n, 3), np.nan)  # every entry is written
    l2, job = crimp_beside(count, crimp, (5.0, 12.0), n_vertices=n, rng=r2, out=out)
    after = r2.random(3)  # the caller draws on while the kernel runs
    job.wait()
    assert np.array_equal(out, p1) and np.array_equal(l2, l1)
    assert np.array_equal(after, r1.random(3))
    with using_threads(1):  # one thread: all done before it returns
        out[:] = np.nan
        l3, job = crimp_beside(count, crimp, (5.0, 12.0), n_vertices=n,
                               rng=np.random.Generator(gen(5)), out=out)  # fmt: skip
        job.wait()
        assert np.array_equal(out, p1) and np.array_equal(l3, l1)


def test_a_generator_with_a_half_used_draw_is_not_skipped_ahead():
    """A PCG64 holding half of a 64-bit draw (a 32-bit integer drawn before) cannot be
    copied and moved ahead to the same numbers: the angles are drawn in a row."""
    from fiberfill.crimp import _skips_ahead, crimp_beside

    r1, r2 = np.random.default_rng(4), np.random.default_rng(4)
    for r in (r1, r2):
        r.integers(0, 10, dtype=np.int32)
    assert not _skips_ahead(r2) and _skips_ahead(np.random.default_rng(4))
    p1, _ = crimped_fibers(2**15 + 3, "t2d", 10.0, n_vertices=8, rng=r1)
    out = np.empty(((2**15 + 3) * 8, 3))
    _, job = crimp_beside(2**15 + 3, "t2d", 10.0, n_vertices=8, rng=r2, out=out)
    job.wait()
    assert np.array_equal(out, p1) and r1.random() == r2.random()


def test_a_stop_while_the_crimp_runs_beside_ends_the_drawing_and_raises():
    """The caller's ``stop_when`` check raising in the crimp's thread (a superseded studio
    fill): the drawing stops at its next block, and the wait raises the check's error."""
    from fiberfill._threads import stop_when
    from fiberfill.crimp import CRIMP_BLOCK, crimp_beside

    class Stop(Exception):
        pass

    calls = []

    def check():
        calls.append(1)
        raise Stop

    count = 40 * CRIMP_BLOCK  # about 1 s of kernel: it looks at the check every 50 ms
    out = np.empty((count * 32, 3))
    with stop_when(check):
        _, job = crimp_beside(count, "t2d", 10.0, n_vertices=32, rng=1, out=out)
    with pytest.raises(Stop):
        job.wait()
    assert calls
