"""Issue 2's acceptance case: the holed bunny scaled to 50, 2048 fibers, t2d, length 10."""

import fiberfill as ff


def test_bunny_2048_t2d_contains_99_9_percent(bunny50):
    shape, grid = bunny50
    agg = ff.fill(shape, 2048, crimp="t2d", length=10.0, grid=grid, rng=1)
    m = agg.measures
    assert m["vertex_containment"] >= 0.999, m
    assert m["fiber_containment"] >= 0.99, m
    assert m["worst_protrusion_rel"] < 0.05, m
    assert 5 <= m["I"] <= 500  # the paper reports I = 31 for this case
