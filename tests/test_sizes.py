"""Size distributions of fiber lengths and radii (issue 24, part 3): each text form from
the command line to the fibers of the fill, recipes' per-kind distributions, the count
of --fill, the stats' Kolmogorov-Smirnov distances, every bad input, and the round trip
through a saved aggregate."""

import json
import math

import numpy as np
import pytest
import scipy.stats as st

import fiberfill as ff
from fiberfill import settings
from fiberfill.beyond.count import count_for
from fiberfill.beyond.mixture import load_recipe, size_entry
from fiberfill.cli import main
from fiberfill.sizes import MAX_TABLE_BYTES, Sizes, ks_distance
from fiberfill.sizing import scaled_kinds

FAST = ["--resolution", "24", "--measures", "none", "--seed", "3", "-q"]
#: Above the 99.9 % point of the KS distance of 2000 draws (1.95 / sqrt(2000) = 0.044).
KS_2000 = 0.045


def _fill(tmp_path, *options, name="a.npz"):
    out = tmp_path / name
    code = main(["fill", "builtin:sphere", *options, *FAST, "-o", str(out)])
    assert code == 0
    return ff.read(out)


def _table(tmp_path, text, name="sizes.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


# --- each form from the command line to the fill -----------------------------------------

#: (text, the scipy distribution it should follow, or None for a discrete one)
FORMS = [
    ("lognormal:5:0.3", st.lognorm(0.3, scale=5.0)),
    ("normal:6:1", st.norm(6.0, 1.0)),
    ("uniform:4:9", st.uniform(4.0, 5.0)),
]


@pytest.mark.parametrize("text,reference", FORMS)
def test_a_length_distribution_reaches_the_fibers(tmp_path, text, reference):
    agg = _fill(tmp_path, "-n", "2000", "--length", text)
    asked = Sizes.of(text)
    d = ks_distance(agg.lengths, asked)
    assert d < KS_2000
    # An independent reference: scipy's one-sample KS test of the same lengths.
    assert d == pytest.approx(st.kstest(agg.lengths, reference.cdf).statistic, abs=1e-3)
    assert agg.params["kinds"][0]["length"] == asked.as_dict()
    assert np.all(agg.radii == agg.radii[0])  # the radius stays one number


@pytest.mark.parametrize("text", ["lognormal:0.05:0.3", "normal:0.06:0.01", "uniform:0.04:0.09"])
def test_a_radius_distribution_reaches_the_fibers(tmp_path, text):
    agg = _fill(tmp_path, "-n", "2000", "--radius", text)
    asked = Sizes.of(text, "fiber radius")
    assert ks_distance(agg.radii, asked) < KS_2000
    assert agg.radii.min() > 0 and agg.radii.max() <= asked.max
    assert agg.params["kinds"][0]["radius"] == asked.as_dict()
    assert np.all(agg.lengths == 10.0)


def test_a_table_is_drawn_in_proportion_to_its_weights(tmp_path):
    path = _table(tmp_path, "value,weight\n# radii in shape units\n0.03,1\n0.05,2\n\n0.08,1\n")
    agg = _fill(tmp_path, "-n", "2000", "--radius", f"table:{path}", "--length", f"table:{path}")
    values, counts = np.unique(agg.radii, return_counts=True)
    assert values.tolist() == [0.03, 0.05, 0.08]
    assert counts / 2000 == pytest.approx([0.25, 0.5, 0.25], abs=0.03)
    asked = agg.params["kinds"][0]["radius"]
    assert asked == {"kind": "table", "values": [0.03, 0.05, 0.08], "weights": [1.0, 2.0, 1.0]}
    assert ks_distance(agg.radii, Sizes.from_dict(asked)) < KS_2000
    assert set(np.unique(agg.lengths).tolist()) == {0.03, 0.05, 0.08}


def test_a_one_column_table_weighs_each_value_once(tmp_path):
    path = _table(tmp_path, "4\n4\n8\n")
    s = Sizes.of(f"table:{path}")
    assert s.values == (4.0, 4.0, 8.0) and s.mean == pytest.approx(16 / 3)


def test_length_min_max_and_plain_numbers_keep_working(tmp_path):
    agg = _fill(tmp_path, "-n", "300", "--length", "5", "15", "--radius", "0.07")
    assert agg.params["kinds"][0]["length"]["kind"] == "uniform"
    assert agg.lengths.min() >= 5 and agg.lengths.max() <= 15
    assert agg.params["kinds"][0]["radius"] == 0.07 and np.all(agg.radii == 0.07)


def test_constant_sizes_draw_no_random_number():
    """A constant radius given as a number, as text or as a Sizes is the same fill."""
    shape = ff.builtin("sphere")
    a = ff.fill(shape, 200, radius=0.05, rng=4, measures="none")
    b = ff.fill(shape, 200, radius="0.05", rng=4, measures="none")
    c = ff.fill(shape, 200, radius=Sizes("constant", 0.05), length=Sizes.of(10.0), rng=4,
                measures="none")  # fmt: skip
    assert np.array_equal(a.points, b.points) and np.array_equal(a.points, c.points)
    assert a.params["kinds"] == b.params["kinds"] == c.params["kinds"]


# --- recipes ------------------------------------------------------------------------------

RECIPE = """
name = "sized"
[[kind]]
name = "short"
length = "normal:4:0.5"
radius = { median = 0.03, sigma = 0.2 }
[[kind]]
name = "long"
length = { mean = 8.0, sd = 1.0 }
radius = "table:radii.csv"
[[kind]]
name = "listed"
length = { values = [6.0, 9.0], weights = [3.0, 1.0] }
radius = [0.02, 0.04]
"""


def test_recipe_kinds_have_their_own_distributions(tmp_path):
    _table(tmp_path, "0.04,1\n0.06,1\n", name="radii.csv")
    recipe = tmp_path / "sized.toml"
    recipe.write_text(RECIPE)
    short, long_, listed = load_recipe(recipe).kinds
    assert short.length == Sizes("normal", 4.0, 0.5) and short.radius.kind == "lognormal"
    assert long_.radius.values == (0.04, 0.06)  # the table beside the recipe, read now
    assert listed.length.kind == "table" and listed.radius.kind == "uniform"
    agg = _fill(tmp_path, "-n", "3000", "--recipe", str(recipe))
    report = {d["kind"]: d for d in ff.size_distributions(agg)}
    for name in ("short", "long", "listed"):
        n = report[name]["fibers"]
        assert n == 1000
        for key in ("length", "radius"):
            assert report[name][key]["ks"] < 1.95 / math.sqrt(n), (name, key)
    # Each recipe value a size_entry writes reads back to the same distribution.
    for k in (short, long_, listed):
        for sizes in (k.length, k.radius):
            assert Sizes.from_dict(sizes.as_dict()) == sizes
            assert size_entry(sizes) is not None


def test_a_recipe_with_a_bad_distribution_names_its_line(tmp_path, capsys):
    recipe = tmp_path / "bad.toml"
    recipe.write_text('[[kind]]\nname = "a"\nradius = "normal:0.05:0.02"\n')
    out = tmp_path / "a.npz"
    assert main(["fill", "--recipe", str(recipe), *FAST, "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "line 3" in err[0] and "mean - 4 SD" in err[0], err
    assert not out.exists()


# --- the count of --fill ------------------------------------------------------------------


def test_fill_fraction_with_distributions_is_reached(tmp_path):
    """The count comes from E[l] pi E[r^2]: with a log-normal radius of sigma 0.5 the
    mean square is e^(0.25) = 1.28 times the square of the mean, so a count from the mean
    radius alone would overshoot by 28 %."""
    agg = _fill(tmp_path, "--fill", "0.05", "--radius", "lognormal:0.2:0.5", "--length",
                "normal:5:1")  # fmt: skip
    reached = float(np.sum(agg.lengths * np.pi * agg.radii**2)) / ff.builtin("sphere").exact_volume
    assert reached == pytest.approx(0.05, rel=0.1)
    kind = ff.FiberKind(length="normal:5:1", radius="lognormal:0.2:0.5")
    # E[r^2] of the log-normal clipped at 4 sigma: a hair under 0.2^2 exp(2 0.5^2).
    square = kind.radius_sizes.mean_square
    assert square == pytest.approx(0.2**2 * math.exp(2 * 0.5**2), rel=2e-3)
    per = 5.0 * math.pi * square
    assert count_for(1000.0, [kind], fill_fraction=0.05) == round(0.05 * 1000.0 / per)
    assert agg.n_fibers == count_for(ff.builtin("sphere").exact_volume, [kind], fill_fraction=0.05)


# --- stats -------------------------------------------------------------------------------


def test_stats_reports_the_distance_of_each_size(tmp_path, capsys):
    agg_path = tmp_path / "a.npz"
    assert main(["fill", "builtin:sphere", "-n", "2000", "--radius", "normal:0.05:0.01",
                 *FAST, "-o", str(agg_path)]) == 0  # fmt: skip
    capsys.readouterr()
    assert main(["stats", str(agg_path), "--probes", "1000", "--json"]) == 0
    (kind,) = json.loads(capsys.readouterr().out)["sizes"]
    assert kind["length"]["ks"] == 0.0  # a constant that every fiber has
    assert 0 < kind["radius"]["ks"] < KS_2000
    assert kind["radius"]["asked"] == Sizes("normal", 0.05, 0.01).as_dict()
    assert main(["stats", str(agg_path), "--probes", "1000"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "KS distance" in ln]
    assert len(lines) == 2 and "asked normal:0.05:0.01" in lines[1]


def test_a_saved_aggregate_round_trips_its_distributions(tmp_path):
    path = _table(tmp_path, "2,1\n3,0\n5,4\n")
    agg = _fill(tmp_path, "-n", "500", "--length", f"table:{path}", "--radius",
                "lognormal:0.04:0.25")  # fmt: skip
    path.unlink()  # stats needs no file: the table's values are in the params
    again = ff.read(tmp_path / "a.npz")
    kind = again.params["kinds"][0]
    assert Sizes.from_dict(kind["length"]) == Sizes("table", values=(2, 3, 5), weights=(1, 0, 4))
    assert Sizes.from_dict(kind["radius"]) == Sizes("lognormal", 0.04, 0.25)
    assert ff.size_distributions(again) == ff.size_distributions(agg)
    assert 3.0 not in again.lengths  # a weight of 0 is never drawn


# --- bad input: one line, exit 2, nothing written ----------------------------------------


BAD_TABLES = {
    "negative weight": ("1,1\n2,-1\n", "weight"),
    "all-zero weights": ("1,0\n2,0\n", "all 0"),
    "a value of 0": ("0,1\n2,1\n", "> 0"),
    "a negative value": ("-2,1\n", "> 0"),
    "a value nan": ("nan,1\n", "finite"),
    "a weight inf": ("1,inf\n", "finite"),
    "a bad line": ("1,1\n2;1\n", "line 2"),
    "three columns": ("1,1\n2,1,3\n", "line 2"),
    "no rows": ("# nothing\n", "no rows"),
}


BAD_TEXTS = [
    ("--length", "normal:1:1", "mean - 4 SD"),
    ("--length", "normal:5:-1", "SD >= 0"),
    ("--length", "lognormal:5:11", "sigma"),
    ("--length", "lognormal:5", "two numbers"),
    ("--length", "uniform:3:1", "min <= max"),
    ("--length", "uniform:0:1", "min <= max"),
    ("--length", "weibull:1:2", "unknown distribution"),
    ("--length", "normal:x:1", "two numbers"),
    ("--length", "nan", "finite"),
    ("--radius", "normal:0.05:0.02", "mean - 4 SD"),
    ("--radius", "lognormal:0.05:-1", "sigma"),
    ("--radius", "uniform:0:0.1", "min <= max"),
    ("--radius", "lognormal:2e9:0", "<= 1e+09"),
    ("--radius", "-1", ">= 0"),
    ("--length", "table:missing.csv", "does not exist"),
]


def _assert_refused(capsys, tmp_path, argv, needle):
    out = tmp_path / "out.npz"
    try:
        code = main(["fill", "builtin:sphere", "-n", "10", *argv, *FAST, "-o", str(out)])
    except SystemExit as exc:  # argparse's own exit, after its one line
        code = exc.code
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert "Traceback" not in err and needle in lines[0], lines[0]
    assert not out.exists()


@pytest.mark.parametrize("flag,text,needle", BAD_TEXTS)
def test_a_bad_distribution_is_refused_in_one_line(tmp_path, capsys, monkeypatch, flag, text,
                                                   needle):  # fmt: skip
    monkeypatch.chdir(tmp_path)
    _assert_refused(capsys, tmp_path, [flag, text], needle)


@pytest.mark.parametrize("case", list(BAD_TABLES))
@pytest.mark.parametrize("flag", ["--length", "--radius"])
def test_a_bad_table_is_refused_in_one_line(tmp_path, capsys, case, flag):
    text, needle = BAD_TABLES[case]
    path = _table(tmp_path, text)
    _assert_refused(capsys, tmp_path, [flag, f"table:{path}"], needle)


def test_a_huge_or_odd_table_file_is_refused(tmp_path, capsys):
    big = tmp_path / "big.csv"
    big.write_text("1,1\n" * (MAX_TABLE_BYTES // 4 + 1))
    _assert_refused(
        capsys, tmp_path, ["--radius", f"table:{big}"], f"the limit is {MAX_TABLE_BYTES}"
    )
    _assert_refused(capsys, tmp_path, ["--length", f"table:{tmp_path}"], "folder")
    binary = tmp_path / "bin.csv"
    binary.write_bytes(b"\xff\xfe\x00")
    _assert_refused(capsys, tmp_path, ["--length", f"table:{binary}"], "cannot read")


def test_two_values_with_a_distribution_are_refused(tmp_path, capsys):
    _assert_refused(capsys, tmp_path, ["--length", "normal:10:1", "5"], "--length takes")


# --- the library and the schema ----------------------------------------------------------


def test_ks_distance_matches_a_brute_force_sup_for_atoms():
    """A table and a clipped log-normal have atoms; compare with the sup of |F_emp - F|
    taken over a fine grid and at each point from both sides."""
    rng = np.random.default_rng(0)
    for dist in (Sizes("table", values=(1, 2, 4), weights=(1, 1, 2)),
                 Sizes("lognormal", 6.0, 0.5, 4.0, 9.0)):  # fmt: skip
        x = dist.sample(300, rng)
        grid = np.concatenate([np.linspace(0, 12, 20001), x, np.nextafter(x, -np.inf)])
        emp = np.searchsorted(np.sort(x), grid, side="right") / len(x)
        brute = np.abs(emp - dist.cdf(grid)).max()
        assert ks_distance(x, dist) == pytest.approx(brute, abs=1e-12)
    assert ks_distance([3.0, 3.0], Sizes.of(3.0)) == 0.0
    assert ks_distance([3.0, 4.0], Sizes.of(3.0)) == 0.5
    assert ks_distance([5.0] * 3, Sizes.of("uniform:5:5")) == 0.0
    # A long table against many fibers: no (values x fibers) matrix.
    big = Sizes("table", values=tuple(range(1, 100_001)), weights=(1.0,) * 100_000)
    assert ks_distance(big.sample(200_000, rng), big) < 0.01


def test_moments_bounds_and_scaling():
    with pytest.raises(ff.FiberfillError, match="holds no size"):
        Sizes("normal", 10.0, 1.0, lo=15.0)
    n = Sizes.of("normal:10:2")
    assert (n.min, n.max) == (2.0, 18.0)
    assert n.mean == pytest.approx(10.0) and n.mean_square == pytest.approx(104.0, rel=1e-3)
    # Moments with the clips' atoms, against draws (4 million: errors of about 0.05 %).
    for d in (Sizes("normal", 10.0, 2.0, 9.0, 11.0), Sizes("lognormal", 6.0, 0.5, 2.0, 20.0),
              Sizes("lognormal", 5.0, 0.5, None, 6.0)):  # fmt: skip
        x = d.sample(4_000_000, np.random.default_rng(2))
        assert d.mean_square == pytest.approx(np.mean(x**2), rel=2e-3), d
        if d.kind == "normal":
            assert d.mean == pytest.approx(np.mean(x), rel=2e-3)
    u = Sizes.of("uniform:1:3")
    assert u.mean_square == pytest.approx(np.mean(np.linspace(1, 3, 200001) ** 2), rel=1e-6)
    ln = Sizes.of("lognormal:2:0.5")
    draws = ln.sample(400_000, np.random.default_rng(1))
    assert ln.mean_square == pytest.approx(np.mean(draws**2), rel=0.02)
    kind = ff.FiberKind(length="normal:10:2", radius="lognormal:0.1:0.3")
    (big,) = scaled_kinds([kind], 2.0)
    assert big.length == Sizes("normal", 20.0, 4.0)
    assert big.radius == Sizes("lognormal", 0.2, 0.3)  # sigma is scale-free


def test_fiber_kind_radius_forms():
    assert ff.FiberKind(radius=0.05).as_dict()["radius"] == 0.05
    assert ff.FiberKind(radius=Sizes("constant", 0.07)).radius == 0.07  # kept a number
    k = ff.FiberKind(radius="uniform:0.01:0.03")
    assert k.radius_sizes.mean == pytest.approx(0.02) and k.as_dict()["radius"]["kind"] == "uniform"
    with pytest.raises(ff.FiberfillError, match="fiber radius"):
        ff.FiberKind(radius="lognormal:0.05")
    assert ff.Lengths is Sizes and ff.Lengths.of((5, 5)) == Sizes("constant", 5.0)


def test_the_schema_parses_the_text_forms_for_every_front_end():
    args = settings.parser("fill").parse_args(["--radius", "normal:0.05:0.01", "--length",
                                               "lognormal:10:0.3"])  # fmt: skip
    assert args.radius == Sizes("normal", 0.05, 0.01) and args.length == [
        Sizes.of("lognormal:10:0.3")
    ]
    assert settings.argv({"radius": "normal:0.05:0.01", "length": "4 8"}) == [
        "--length", "4", "8", "--radius", "normal:0.05:0.01"]  # fmt: skip
    with pytest.raises(ff.FiberfillError, match="fiber radius 'gamma:1:2'"):
        settings.parser("fill").parse_args(["--radius", "gamma:1:2"])
    fields = {f["dest"]: f for f in settings.panel()}
    assert fields["radius"]["kind"] == "number" and fields["length"]["kind"] == "numbers"
    assert settings.default("radius") == 0.05 and settings.default("length") == 10.0


def test_a_batch_job_reads_its_table_beside_the_jobs_file(tmp_path, monkeypatch):
    from fiberfill.batch import load_jobs

    folder = tmp_path / "jobs"
    folder.mkdir()
    _table(folder, "0.03,1\n0.06,3\n", name="radii.csv")
    (folder / "jobs.toml").write_text(
        '[[job]]\nname = "t"\nshape = "builtin:sphere"\ncount = 50\nradius = "table:radii.csv"\n'
        'length = "normal:8:1"\n'
    )
    monkeypatch.chdir(tmp_path)  # not the jobs' folder
    (job,) = load_jobs(folder / "jobs.toml")
    assert job.settings["radius"] == f"table:{(folder / 'radii.csv').resolve()}"
    args = settings.parser("fill").parse_args(settings.argv(job.settings))
    assert args.radius.values == (0.03, 0.06) and args.length == [Sizes("normal", 8.0, 1.0)]


def test_per_fiber_radii_reach_no_overlap_and_the_exports(tmp_path):
    """Thick and thin fibers side by side: --no-overlap keeps each pair apart by the sum of
    its own radii, and the exports carry each fiber's radius."""
    from fiberfill.beyond.contact import contact_state

    hair, npy = tmp_path / "a.hair", tmp_path / "a.npy"
    agg = _fill(tmp_path, "-n", "300", "--length", "4", "--radius", "uniform:0.1:0.4",
                "--no-overlap", "--voxel-size", "0.25", "-o", str(hair),
                "-o", str(npy))  # fmt: skip
    assert agg.radii.max() > 2 * agg.radii.min()
    overlap, _ = contact_state(agg.points, agg.counts, agg.radii)
    assert overlap.max() == 0.0
    assert np.allclose(ff.read(hair).radii, agg.radii, rtol=1e-6)
    image = np.load(npy)
    assert image.any()
