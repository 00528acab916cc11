"""Density that varies in space (density.py): profiles by depth and volumes from files."""

import json

import numpy as np
import pytest

import fiberfill as ff
from fiberfill.beyond.density import DepthProfile, VolumeDensity, load_density_volume
from fiberfill.cli import main
from fiberfill.place import interior_points

SPHERE = ff.builtin("sphere")  # radius 25: depths 0 to 25


@pytest.fixture(scope="module")
def grid():
    return ff.sdf_grid(SPHERE, resolution=96, max_fiber_length=4.0)


def _relative(depth, ref, edges):
    """Density by depth band over a uniform fill's (both normalised to shares)."""
    h = np.histogram(depth, edges)[0] / len(depth)
    u = np.histogram(ref, edges)[0] / len(ref)
    return h / u, u


def test_parse_and_weights():
    p = DepthProfile.parse(" 0:0.2, 1:1 ,5:1")
    np.testing.assert_allclose(p.weights(np.array([-1.0, 0.0, 0.5, 1.0, 9.0])),
                               [0.0, 0.2, 0.6, 1.0, 1.0])  # fmt: skip
    assert DepthProfile.from_dict(p.as_dict()) == p


@pytest.mark.parametrize(
    "text, words",
    [("0:0.2,1", "DEPTH:DENSITY"), ("a:1", "DEPTH:DENSITY"), ("0:1,0:2", "increase"),
     ("-1:1", "negative"), ("0:-1,2:1", "negative"), ("0:0,5:0", "all 0"),
     ("0:nan", "finite")],
)  # fmt: skip
def test_bad_profiles_are_one_line_errors_before_work(text, words, tmp_path, capsys):
    out = tmp_path / "a.npz"
    assert main(["fill", "builtin:sphere", f"--profile={text}", "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fiberfill: error:") and "\n" not in err and words in err
    assert not out.exists()


def test_placement_follows_the_profile(grid):
    prof = DepthProfile.parse("0:0.2,5:0.2,15:1")
    lo, hi = SPHERE.bounds
    rng = np.random.default_rng(1)
    c = interior_points(grid, lo, hi, 100_000, rng, density=prof)
    u = interior_points(grid, lo, hi, 100_000, rng)
    edges = np.arange(0.0, 26.0, 2.5)
    rel, share = _relative(-SPHERE.sdf(c), -SPHERE.sdf(u), edges)
    asked = prof.weights(0.5 * (edges[1:] + edges[:-1]))
    asked = asked / np.sum(asked * share)
    big = share > 0.02
    # Rejection sampling is exact: only counting noise (a few percent per band) is left.
    np.testing.assert_allclose(rel[big], asked[big], rtol=0.06)


def test_fill_honours_the_profile_below_half_a_fiber(tmp_path):
    """The stated tolerance: below half a fiber length (the fit pushes shallower fibers
    in), the middle vertices' density over a uniform fill's, averaged over bands 2.5
    deep, is within 10 % of the asked profile; with --fill, the fraction is the mean."""
    prof = DepthProfile.parse("0:0.2,5:0.2,15:1")
    agg = ff.fill(SPHERE, length=4.0, fill_fraction=0.008, radius=0.05, density_field=prof,
                  rng=2, measures="none")  # fmt: skip
    assert agg.params["density_field"] == prof.as_dict()
    assert agg.measures["volume_fraction"] == pytest.approx(0.008, rel=0.01)
    mids = agg.points[agg.offsets[:-1] + agg.counts // 2]
    ref = interior_points(ff.sdf_grid(SPHERE, resolution=64), *SPHERE.bounds, 200_000,
                          np.random.default_rng(3))  # fmt: skip
    edges = np.arange(2.5, 26.0, 2.5)
    rel, share = _relative(-SPHERE.sdf(mids), -SPHERE.sdf(ref), np.r_[0.0, edges])
    asked = prof.weights(0.5 * (edges[1:] + edges[:-1]))
    asked_all = np.r_[prof.weights([1.25]), asked]
    asked_all = asked_all / np.sum(asked_all * share)
    big = share > 0.02
    big[0] = False  # the first band, within half a fiber of the surface
    assert agg.n_fibers > 15000
    np.testing.assert_allclose(rel[big], asked_all[big], rtol=0.10)
    # The stats report the same comparison.
    d = ff.stats(agg, probes=50_000)["depth"]
    assert d["centres_profile_error"] < 0.5


def test_uniform_path_is_unchanged(grid):
    lo, hi = SPHERE.bounds
    a = interior_points(grid, lo, hi, 1000, np.random.default_rng(4))
    b = interior_points(grid, lo, hi, 1000, np.random.default_rng(4), density=None)
    np.testing.assert_array_equal(a, b)
    f1 = ff.fill(SPHERE, 100, rng=5, measures="none")
    f2 = ff.fill(SPHERE, 100, rng=5, measures="none", density_field=None)
    np.testing.assert_array_equal(f1.points, f2.points)
    assert "density_field" not in f1.params


def _gradient_volume(tmp_path, name="rho"):
    """Density growing along x over the sphere's box, as .npy + .json of bounds."""
    vol = np.tile(np.linspace(0.0, 1.0, 20)[:, None, None], (1, 6, 5))
    np.save(tmp_path / f"{name}.npy", vol)
    lo, hi = (np.asarray(b).tolist() for b in SPHERE.bounds)
    (tmp_path / f"{name}.json").write_text(json.dumps({"bounds": [lo, hi]}))
    return tmp_path / f"{name}.npy"


def test_volume_density_correlates_with_its_volume(tmp_path, grid):
    field = load_density_volume(_gradient_volume(tmp_path), shape=SPHERE)
    lo, hi = SPHERE.bounds
    c = interior_points(grid, lo, hi, 50_000, np.random.default_rng(6), density=field)
    u = interior_points(grid, lo, hi, 50_000, np.random.default_rng(7))
    edges = np.linspace(-20, 20, 11)
    rel = np.histogram(c[:, 0], edges)[0] / np.histogram(u[:, 0], edges)[0]
    want = field.sample(np.c_[0.5 * (edges[1:] + edges[:-1]), np.zeros((10, 2))])
    assert np.corrcoef(rel, want)[0, 1] > 0.98
    # End to end: the fibers' middle vertices lean to +x.
    agg = ff.fill(SPHERE, 3000, length=4.0, density_field=field, rng=8, measures="none")
    mids = agg.points[agg.offsets[:-1] + agg.counts // 2]
    assert mids[:, 0].mean() > 5.0


def test_tiff_volume_stretches_over_the_shape(tmp_path, grid):
    tifffile = pytest.importorskip("tifffile")
    zyx = np.zeros((8, 4, 4), np.float32)
    zyx[4:] = 1.0  # only the upper half (z > 0) has density
    tifffile.imwrite(tmp_path / "rho.tif", zyx, photometric="minisblack")
    field = load_density_volume(tmp_path / "rho.tif", shape=SPHERE)
    assert field.values.shape == (4, 4, 8)
    c = interior_points(grid, *SPHERE.bounds, 2000, np.random.default_rng(9), density=field)
    assert c[:, 2].min() > -SPHERE.bounds[1][2] / 8  # within one cell's blend of z = 0


@pytest.mark.parametrize(
    "values, bounds, words",
    [(-np.ones((2, 2, 2)), None, "negative"), (np.zeros((2, 2, 2)), None, "0 everywhere"),
     (np.ones((2, 2)), None, "3D"), (np.ones((2, 2, 2)), [[100, 100, 100], [200, 200, 200]],
     "does not meet"), (np.ones((2, 2, 2)), [[0, 0, 0], [0, 1, 1]], "empty")],
)  # fmt: skip
def test_bad_volumes_are_one_line_errors(values, bounds, words, tmp_path, capsys):
    np.save(tmp_path / "v.npy", values)
    lo, hi = (np.asarray(b).tolist() for b in SPHERE.bounds)
    (tmp_path / "v.json").write_text(json.dumps({"bounds": bounds or [lo, hi]}))
    out = tmp_path / "a.npz"
    code = main(["fill", "builtin:sphere", "--density-volume", str(tmp_path / "v.npy"),
                 "-o", str(out), "-q"])  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and words in err, err
    assert not out.exists()


def test_volume_without_bounds_is_refused(tmp_path, capsys):
    np.save(tmp_path / "v.npy", np.ones((2, 2, 2)))
    assert main(["fill", "--density-volume", str(tmp_path / "v.npy")]) == 2
    assert "bounds" in capsys.readouterr().err
    with pytest.raises(ff.FiberfillError, match="suffix"):
        load_density_volume(tmp_path / "v.raw")
    with pytest.raises(ff.FiberfillError, match="is 0 .or nearly. wherever"):
        far = VolumeDensity(np.ones((2, 2, 2)), [24.9, 24.9, 24.9], [30, 30, 30])
        ff.fill(SPHERE, 10, density_field=far, rng=1, measures="none")


def test_cli_profile_with_fill_reports_and_plots(tmp_path, capsys):
    png = tmp_path / "p.png"
    code = main(["fill", "builtin:sphere", "--length", "4", "--radius", "0.2", "--fill", "0.002",
                 "--profile", "0:0.2,5:1", "--profile-plot", str(png), "--seed", "1"])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0 and "profile: middle vertices within" in out
    assert png.stat().st_size > 10_000
    assert main(["fill", "--profile-plot", str(png)]) == 2
    assert "--profile" in capsys.readouterr().err


def test_re_placed_fibers_follow_the_field_too():
    lo, hi = (np.asarray(b, float) for b in SPHERE.bounds)
    part = VolumeDensity(np.ones((1, 1, 1)), [5.0, lo[1], lo[2]], hi)  # only x > 5
    # Few moves allowed: many fibers cannot fit where first put and are re-placed.
    agg = ff.fill(SPHERE, 3000, length=20.0, density_field=part, rng=10, measures="none",
                  fit_params=ff.FitParams(max_moves=3, replace_tries=3))  # fmt: skip
    assert agg.measures["replaced"] > 100
    mids = agg.points[agg.offsets[:-1] + agg.counts // 2]
    assert mids[:, 0].min() > 4.0  # uniform re-placement would put some anywhere
