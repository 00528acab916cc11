"""The measures of SPEC §7: surface coverage against a brute-force count, the levels."""

import numpy as np
import pytest
from conftest import mesh_path

import fiberfill as ff
from fiberfill.measure import (
    COVERAGE_DISTANCE,
    ks_distance,
    surface_coverage,
    surface_points,
)


def _coverage_brute(points, surface, distance):
    d = np.sqrt(((surface[:, None, :] - points[None, :, :]) ** 2).sum(-1)).min(axis=1)
    return float(np.mean(d <= distance))


def test_surface_coverage_matches_brute_force():
    shape = ff.builtin("sphere")
    rng = np.random.default_rng(0)
    surface = surface_points(shape, 500, rng)
    points = rng.uniform(-25, 25, (3000, 3))
    for dist in (0.5, 2.0, 4.0):
        assert surface_coverage(shape, points, surface, distance=dist) == _coverage_brute(
            points, surface, dist
        )
    default = COVERAGE_DISTANCE * 50.0
    assert surface_coverage(shape, points, surface) == _coverage_brute(points, surface, default)


@pytest.mark.parametrize("name", ["sphere", "box", "torus", "blob"])
def test_surface_points_lie_on_the_surface_and_spread_by_area(name):
    shape = ff.builtin(name)
    pts = surface_points(shape, 4000, np.random.default_rng(1))
    assert len(pts) == 4000
    assert np.abs(shape.sdf(pts)).max() < 1e-3 * 50
    if name == "sphere":  # uniform by area: each octant holds an eighth
        octant = (pts > 0) @ np.array([1, 2, 4])
        share = np.bincount(octant, minlength=8) / 4000
        assert np.abs(share - 1 / 8).max() < 0.025


def test_surface_points_of_a_mesh_lie_on_its_triangles():
    shape = ff.load_mesh(mesh_path("stanford-bunny-closed-3k.off"), scale_to=50)
    pts = surface_points(shape, 2000, np.random.default_rng(2))
    assert np.abs(shape.sdf(pts)).max() < 1e-6


def test_ks_distance_is_scipys_statistic():
    from scipy.stats import ks_2samp

    rng = np.random.default_rng(3)
    a, b = np.round(rng.normal(size=700), 1), np.round(rng.normal(0.2, size=500), 1)
    assert ks_distance(a, b) == pytest.approx(ks_2samp(a, b).statistic, abs=1e-12)


def test_measure_levels_agree_within_their_errors():
    shape = ff.builtin("torus")
    grid = ff.sdf_grid(shape, max_fiber_length=10.0)
    full = ff.fill(shape, 512, grid=grid, rng=4, measures="full").measures
    fast = ff.fill(shape, 512, grid=grid, rng=4, measures="fast").measures
    none = ff.fill(shape, 512, grid=grid, rng=4, measures="none").measures
    assert full["measures_level"] == "full" and fast["measures_level"] == "fast"
    # Simple analytic shapes: the fast level reads the exact distance too.
    assert fast["distance_source"] == "exact"
    assert fast["vertex_containment"] == full["vertex_containment"]
    assert (
        abs(fast["surface_coverage"] - full["surface_coverage"]) < 4 * fast["surface_coverage_se"]
    )
    assert (
        abs(fast["depth_ks"] - full["depth_ks"]) < fast["depth_ks_noise"] + full["depth_ks_noise"]
    )
    assert "vertex_containment" not in none and none["fibers"] == 512


def test_the_blob_is_measured_by_its_grid_at_the_fast_level():
    m = ff.fill(ff.builtin("blob"), 128, rng=1, resolution=48).measures
    assert m["distance_source"] == "grid" and m["vertex_containment"] > 0.99


def test_fast_measures_of_a_mesh_read_the_grid_and_say_so(bunny50):
    shape, grid = bunny50
    m = ff.fill(shape, 256, grid=grid, rng=1, length=10.0).measures
    assert m["distance_source"] == "grid"
    assert 0 < m["grid_error"] < grid.h
    assert m["vertex_containment"] > 0.99
    assert 0 < m["surface_coverage"] < m["surface_coverage_uniform"]


def test_the_random_fibers_reference_is_what_random_placement_gives():
    """The uniformity CV of fibers at random positions (compound Poisson) is what the
    unfitted random placement measures, well above the CV of independent points."""
    import fiberfill as ff

    shape = ff.shape_from_spec("builtin:spot")
    placed = ff.fill(shape, 2048, rng=1, fit_params=ff.FitParams(max_moves=1, misfit="keep"))
    m = placed.measures
    assert abs(m["uniformity_cv"] / m["uniformity_cv_random_fibers"] - 1) < 0.1
    assert m["uniformity_cv_random_fibers"] > 2 * m["uniformity_cv_poisson"]


def test_every_printed_measure_of_fit_says_what_good_looks_like(capsys):
    from fiberfill import cli
    from fiberfill.measure import verdicts

    assert cli.main(["fill", "builtin:sphere", "-n", "300", "--seed", "1"]) == 0
    text = capsys.readouterr().out
    for label in ("vertex containment", "uniformity CV", "depth KS", "surface coverage"):
        line = next(x for x in text.splitlines() if x.startswith(label))
        assert any(w in line for w in ("good", "lower is", "higher", "0 is")), line
    m = {"uniformity_cv": 0.2, "uniformity_cv_random_fibers": 0.4}
    assert "more even than random fibers" in verdicts(m)["uniformity_cv"]


def test_fast_measures_without_a_grid_say_they_ran_at_full():
    shape = ff.builtin("sphere")
    agg = ff.fill(shape, 32, resolution=16, rng=2, measures="none")
    m = ff.fit_measures(shape, agg.points, agg.counts, agg.lengths, level="fast")
    assert m["measures_level"] == "full" and m["measures_level_asked"] == "fast"
    assert "no grid" in m["measures_level_reason"]
    grid = ff.sdf_grid(shape, resolution=16, max_fiber_length=10.0)
    m = ff.fit_measures(shape, agg.points, agg.counts, agg.lengths, level="fast", grid=grid)
    assert m["measures_level"] == "fast" and "measures_level_asked" not in m
    with pytest.raises(ff.FiberfillError, match="use full or fast"):
        ff.fit_measures(shape, agg.points, agg.counts, agg.lengths, level="none")
