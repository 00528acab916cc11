"""fiberfill batch on Dask: a real scheduler and two real workers on 127.0.0.1 (separate
processes), and the LocalCluster default. Every job's aggregate must equal a
single-process ``fiberfill fill`` of the same settings, bit for bit."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import MESHES, mesh_path

import fiberfill as ff
from fiberfill import cache
from fiberfill.batch import RECORD, TMP, expand_jobs, load_jobs
from fiberfill.cli import main

pytest.importorskip("distributed", reason="fiberfill batch needs dask and distributed")
pq = pytest.importorskip("pyarrow.parquet", reason="the index is parquet where pyarrow is")

DASK = Path(sys.executable).with_name("dask")
SMALL = """
[defaults]
count = 64
resolution = 24
length = 4.0
"""
# Jobs of the cluster test: long enough that the batch is still running at the kill.
CLUSTER = """
[defaults]
count = 256
resolution = 32
length = 4.0
"""


def _env():
    # One kernel thread per worker process: two workers share this machine's cores. The
    # workers run in another folder: they import the fiberfill under test by its absolute
    # path (a relative PYTHONPATH=src would not reach it from there).
    path = [str(Path(ff.__file__).resolve().parents[1])]
    path += [
        str(Path(p).resolve()) for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p
    ]
    return os.environ | {"FIBERFILL_THREADS": "1", "PYTHONUNBUFFERED": "1",
                         "PYTHONPATH": os.pathsep.join(path)}  # fmt: skip


def _stop(procs):
    """Stop the workers, then the scheduler: a worker whose scheduler has gone first waits
    to reconnect (the module's teardown took 10 s)."""
    for group in (procs[1:], procs[:1]):
        for p in group:
            if p.poll() is None:
                p.terminate()
        for p in group:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """``dask scheduler`` and two ``dask worker`` processes started in a folder of their own
    (not the tests' working folder); yields (address, workers, {name: address}, folder)."""
    from distributed import Client

    folder = tmp_path_factory.mktemp("dask")
    sfile = folder / "scheduler.json"
    procs = []
    try:
        procs.append(
            subprocess.Popen(
                [
                    DASK,
                    "scheduler",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    "0",
                    "--no-dashboard",
                    "--scheduler-file",
                    sfile,
                ],  # fmt: skip
                env=_env(),
                cwd=folder,
                stdout=subprocess.DEVNULL,
                stderr=open(folder / "scheduler.log", "w"),
            )
        )
        deadline = time.monotonic() + 60
        while not sfile.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(sfile.read_text())["address"]
        workers = []
        for i in range(2):
            workers.append(
                subprocess.Popen(
                    [
                        DASK,
                        "worker",
                        address,
                        "--host",
                        "127.0.0.1",
                        "--nthreads",
                        "1",
                        "--no-nanny",
                        "--no-dashboard",
                        "--name",
                        f"w{i}",
                    ],  # fmt: skip
                    env=_env(),
                    cwd=folder,
                    stdout=subprocess.DEVNULL,
                    stderr=open(folder / f"worker{i}.log", "w"),
                )
            )
        procs += workers
        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=90)
            # Load the numba kernels in both workers, so both take jobs from the start.
            c.run(lambda: ff.fill(ff.builtin("sphere"), 8, resolution=16, rng=0) and None)
            names = {a: w["name"] for a, w in c.scheduler_info()["workers"].items()}
        yield address, workers, {names[a]: a for a in names}, folder
    finally:
        _stop(procs)


def _jobs_file(folder: Path, torus_crimp="t1h") -> Path:
    # An open sheet: read, sized and checked at expansion like any mesh, it fails in its
    # worker, where the grid finds no inside (a file that cannot be read is refused before
    # any job starts: test_fuzz's r4-batch-broken-mesh).
    (folder / "broken.obj").write_text("v 0 0 0\nv 40 0 0\nv 40 40 0\nv 0 40 40\nf 1 2 3\n"
                                       "f 1 3 4\n")  # fmt: skip
    text = (
        CLUSTER
        + f"""
[[job]]
name = "sphere"
shape = "builtin:sphere"

[[job]]
name = "torus"
shape = "builtin:torus"
crimp = "{torus_crimp}"

[[job]]
name = "spot"
shape = "{mesh_path("spot.obj")}"
scale_to = 40
outputs = ["npz", "ply"]

[[job]]
name = "broken"
shape = "broken.obj"
seed = 0

[sweep]
seeds = "0..11"
"""
    )
    path = folder / "jobs.toml"
    path.write_text(text)
    return path


def _batch_cli(jobs, out, *extra):
    return subprocess.run(
        [sys.executable, "-m", "fiberfill.cli", "batch", str(jobs), "-o", str(out), "-q", *extra],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )


def _index(out):
    return pq.read_table(out / "index.parquet").to_pylist()


def _same_as_fill(job, out, tmp):
    """The job's npz equals a single-process `fiberfill fill` of the same arguments."""
    ref = tmp / f"ref-{job.name}.npz"
    assert main(["fill", *job.argv(), "-o", str(ref), "-q"]) == 0
    a, b = ff.read(out / job.name / f"{job.name}.npz"), ff.read(ref)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.counts, b.counts)
    np.testing.assert_array_equal(a.lengths, b.lengths)
    assert a.params == b.params


def test_batch_on_a_scheduler_with_two_workers(cluster, tmp_path):
    address, workers, addresses, _ = cluster
    jobs_path = _jobs_file(tmp_path)
    jobs = load_jobs(jobs_path)
    assert len(jobs) == 37
    out = tmp_path / "out"
    grids_before = set(cache.entries("grid"))

    # Kill one worker in the middle of the batch; Dask gives its jobs to the other.
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fiberfill.cli",
            "batch",
            str(jobs_path),
            "-o",
            str(out),
            "-q",
            "--scheduler",
            address,
        ],  # fmt: skip
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        records = (
            [json.loads(p.read_text()) for p in out.glob(f"*/{RECORD}")] if out.exists() else []
        )
        if len(records) >= 6 and addresses["w1"] in {r["worker"] for r in records}:
            break
        time.sleep(0.02)
    done_before_kill = len(records)
    workers[1].kill()
    workers[1].wait()
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 1, err  # the broken mesh failed
    assert done_before_kill < len(jobs), "the batch ended before the worker was killed"

    # One grid a shape (sphere, torus, spot), shared by its jobs: the first builds and
    # caches it, the rest read it (analytic grids are cached too).
    assert len(set(cache.entries("grid")) - grids_before) == 3
    rows = {r["job"]: r for r in _index(out)}
    assert len(rows) == 37
    failed = [r for r in rows.values() if r["status"] != "done"]
    assert [r["job"] for r in failed] == ["broken"]
    assert "mesh 'broken' encloses no volume" in failed[0]["error"]
    assert "\n" not in failed[0]["error"]
    assert "job broken failed" in err and "Traceback" not in err
    assert not (out / "broken" / "broken.npz").exists()
    # Its folder keeps the command, the error and the whole traceback.
    error = (out / "broken" / "error.txt").read_text()
    assert error.startswith("fiberfill fill ") and "broken.obj" in error.splitlines()[0]
    assert failed[0]["error"] in error and "Traceback (most recent call last)" in error
    assert {r["worker"] for r in rows.values() if r["status"] == "done"} == set(addresses.values())
    assert not (out / TMP).exists()
    for job in jobs:
        row = rows[job.name]
        assert row["seed"] == job.seed and row["settings_hash"] == job.settings_hash
        if job.name == "broken":
            continue
        assert row["m_fibers"] == 256 and row["m_vertex_containment"] > 0.9
        assert row["t_fill"] > 0 and row["t_run"] >= row["t_fill"]
        for rel in json.loads(row["outputs"]):
            assert (out / rel).is_file()
        assert (out / job.name / f"{job.name}.ply").is_file() == job.name.startswith("spot")
        _same_as_fill(job, out, tmp_path)

    # A second run skips every complete job and reruns only the failed one.
    stamps = {p.name: (p / RECORD).stat().st_mtime_ns for p in out.iterdir() if p.is_dir()}
    run2 = _batch_cli(jobs_path, out, "--scheduler", address)
    assert run2.returncode == 1, run2.stderr
    rows2 = {r["job"]: r for r in _index(out)}
    assert {k for k, r in rows2.items() if not r["reused"]} == {"broken"}
    assert all(
        (out / n / RECORD).stat().st_mtime_ns == t for n, t in stamps.items() if n != "broken"
    )

    # A changed setting reruns only its jobs.
    _jobs_file(tmp_path, torus_crimp="t2b")
    run3 = _batch_cli(jobs_path, out, "--scheduler", address)
    assert run3.returncode == 1, run3.stderr
    rows3 = {r["job"]: r for r in _index(out)}
    ran = {k for k, r in rows3.items() if not r["reused"]}
    assert ran == {f"torus.seed-{s:02d}" for s in range(12)} | {"broken"}
    assert rows3["torus.seed-03"]["crimp"] == "t2b"
    torus = next(j for j in load_jobs(jobs_path) if j.name == "torus.seed-03")
    _same_as_fill(torus, out, tmp_path)


RELATIVE = """
[defaults]
count = 48
resolution = 20
seed = 3

[[job]]
name = "mesh"
shape = "m/spot.obj"
scale_to = 40
length = 4.0
density_volume = "m/density.npy"

[[job]]
name = "recipe"
shape = "builtin:sphere"
recipe = "m/short.toml"
"""
RECIPE = """
name = "short"
[[kind]]
crimp = "t2b"
length = 3.0
radius = 0.05
"""


def test_relative_paths_are_the_clients_not_the_workers(cluster, tmp_path, monkeypatch):
    """The workers run in another folder: a relative OUTDIR, mesh, density volume and
    recipe are all read and written where the client sees them."""
    address, _, _, elsewhere = cluster
    monkeypatch.chdir(tmp_path)
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "spot.obj").write_bytes(mesh_path("spot.obj").read_bytes())
    np.save(tmp_path / "m" / "density.npy", np.linspace(0.2, 1.0, 27).reshape(3, 3, 3))
    (tmp_path / "m" / "density.json").write_text('{"bounds": [[-25, -25, -25], [25, 25, 25]]}')
    (tmp_path / "m" / "short.toml").write_text(RECIPE)
    (tmp_path / "jobs.toml").write_text(RELATIVE)

    assert main(["batch", "jobs.toml", "-o", "out", "-q", "--scheduler", address]) == 0
    rows = {r["job"]: r for r in _index(tmp_path / "out")}
    assert {k: r["status"] for k, r in rows.items()} == {"mesh": "done", "recipe": "done"}
    jobs = load_jobs(tmp_path / "jobs.toml")
    assert jobs[0].settings["density_volume"] == str(tmp_path / "m" / "density.npy")
    for job in jobs:
        _same_as_fill(job, tmp_path / "out", tmp_path)

    # A job made in Python, with a relative mesh.
    job = ff.batch([{"name": "py", "shape": "m/spot.obj", "count": 32, "resolution": 20,
                     "seed": 1}], "out2", client=address)  # fmt: skip
    assert job[0]["status"] == "done" and (tmp_path / "out2" / "py" / "py.npz").is_file()
    assert not (elsewhere / "out").exists() and not (elsewhere / "out2").exists()
    assert not (elsewhere / "m").exists()


def test_an_outdir_the_workers_cannot_see_is_one_clear_error(cluster, tmp_path, monkeypatch,
                                                            capsys):  # fmt: skip
    address, _, _, elsewhere = cluster
    if not Path("/proc/self/cwd").is_dir():
        pytest.skip("needs /proc/self/cwd")
    monkeypatch.chdir(tmp_path)
    # Each process's own working folder: the workers' is not the client's.
    blind = "/proc/self/cwd/out"
    with pytest.raises(ff.FiberfillError, match="not visible to the workers"):
        ff.batch([{"shape": "builtin:sphere", "count": 16, "resolution": 16, "seed": 1}], blind,
                 client=address)  # fmt: skip
    (tmp_path / "jobs.toml").write_text(SMALL)
    assert main(["batch", "jobs.toml", "-o", blind, "-q", "--scheduler", address]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not visible to the workers" in err[0], err
    assert "file system" in err[0]
    assert not (elsewhere / "out").exists()  # and no job ran there
    assert not list((tmp_path / "out").glob("*/job.json"))


def test_unexpected_errors_beside_the_jobs_are_logged(cluster, tmp_path, monkeypatch, caplog):
    """The dashboard's address and the task window are extras: a failure there is logged
    with its traceback and the batch goes on."""
    from distributed import Client

    address = cluster[0]

    def broken(self, *args, **kwargs):
        raise ZeroDivisionError("broken on purpose")

    monkeypatch.setattr(Client, "scheduler_info", broken)
    monkeypatch.setattr(Client, "nthreads", broken)
    (tmp_path / "jobs.toml").write_text(SMALL)
    with caplog.at_level("WARNING", logger="fiberfill.batch"):
        code = main(["batch", str(tmp_path / "jobs.toml"), "-o", str(tmp_path / "out"), "-q",
                     "--scheduler", address])  # fmt: skip
    assert code == 0
    logged = {r.getMessage().split(";")[0]: r.exc_info[0] for r in caplog.records}
    assert logged == {
        "cannot read the dashboard's address": ZeroDivisionError,
        "cannot size the task window": ZeroDivisionError,
    }


def test_local_cluster_default(tmp_path):
    jobs = [
        {"name": "a", "shape": "builtin:box", "count": 48, "resolution": 20, "seed": 5},
        {
            "name": "b",
            "shape": "builtin:capsule",
            "count": 32,
            "resolution": 20,
            "no_overlap": True,
            "radius": 0.2,
            "outputs": ["npz", "obj"],
        },  # fmt: skip
    ]
    index = ff.batch(jobs, tmp_path / "out", workers=1, index_format="csv")
    assert [r["status"] for r in index] == ["done", "done"]
    assert index.path == tmp_path / "out" / "index.csv"
    assert (tmp_path / "out" / "b" / "b.obj").is_file()
    assert index.column("m_overlapping_fibers")[1] == 0
    for job in expand_jobs({"job": jobs}):
        _same_as_fill(job, tmp_path / "out", tmp_path)
    # Unchanged: nothing runs, and no cluster is started.
    again = ff.batch(jobs, tmp_path / "out", client="tcp://127.0.0.1:9")
    assert all(again.column("reused"))


@pytest.mark.parametrize("signum, code, said", [(signal.SIGINT, 130, "interrupted"),
                                                (signal.SIGTERM, 143, "terminated")])  # fmt: skip
def test_ctrl_c_leaves_no_partial_outputs(tmp_path, signum, code, said):
    """Ctrl-C as a terminal sends it, to the whole process group (the workers too), and
    SIGTERM the same way: no worker traceback, the index written, and every job whose
    folder was committed is "done" in it."""
    jobs_path = tmp_path / "jobs.toml"
    jobs_path.write_text(SMALL + '[[job]]\nshape = "builtin:sphere"\n[sweep]\nseeds = "0..199"\n')
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fiberfill.cli",
            "batch",
            str(jobs_path),
            "-o",
            str(out),
            "-q",
            "--workers",
            "1",
        ],  # fmt: skip
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if out.is_dir() and sum((p / RECORD).is_file() for p in out.iterdir()) >= 3:
            break
        time.sleep(0.02)
    os.killpg(proc.pid, signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert said in err and "Traceback" not in err
    assert not (out / TMP).exists()
    folders = [p for p in out.iterdir() if p.is_dir()]
    assert 3 <= len(folders) < 200
    for p in folders:  # every folder is a complete job
        record = json.loads((p / RECORD).read_text())
        assert record["status"] == "done" and (p / f"{p.name}.npz").is_file()
    rows = _index(out)
    assert len(rows) == 200 and {"done", "not run"} >= {r["status"] for r in rows}
    done = {r["job"] for r in rows if r["status"] == "done"}
    assert {p.name for p in folders} == done


def _error(text):
    with pytest.raises(ff.FiberfillError) as info:
        expand_jobs(text, source="jobs.toml")
    return str(info.value)


@pytest.mark.parametrize(
    "text, line, needle",
    [
        ("[defaults]\ncount = 64\ncout = 3\n", 3, "unknown setting 'cout'"),
        ("[defaults]\ncount = 0\n", 2, "count = 0: argument -n/--count: 0 must be > 0"),
        ("[[job]]\nshape = 'builtin:sphere'\n\n[[job]]\nsdf = 'fast'\n", 5, 'sdf = "fast"'),
        ("[[job]]\nmisfit = 'explode'\n", 2, "invalid choice"),
        ("[defaults]\nno_overlap = 1\n", 2, "no_overlap is a switch"),
        ("[defaults]\nlength = [1, 2\n", 2, "not valid TOML"),
        ("[defaults]\ncount = 64\nlength = = 2\n\n", 3, "not valid TOML"),
        ("[sweep]\nseeds = '9..3'\n", 2, "is empty"),
        ("[sweep]\ncount = []\n", 2, "non-empty list"),
        ("[vary]\nlength = {normal = [1, 2]}\n", 2, "uniform"),
        ("[vary]\nlength = {uniform = [5, 1]}\n", 2, "LOW <= HIGH"),
        ("[outputs]\nx = 1\n", 1, "unknown table"),
        ("[defaults]\noutputs = ['npz', 'docx']\n", 2, "output format 'docx'"),
        ("[defaults]\noutput = 'a.npz'\n", 2, "unknown setting 'output'"),
        ("[[job]]\nname = 'a'\n[[job]]\nname = 'a'\n", 3, "two jobs are named 'a'"),
        ("[[job]]\nname = 'a/b'\n", 2, "a job name is"),
        ("[[job]]\nname = 'index.parquet'\n", 2, "writes index.parquet"),
        ("[defaults]\ncount = 4\n[[job]]\nname = 'Index.CSV'\n", 4, "writes index.parquet"),
        ("[batch]\nseed = -1\n", 2, "batch seed"),
        ("[sweep]\nseeds = '0..999999999'\n", 2, "at most 1000000"),
        ("[[job]]\nshape = 'builtin:sphere'\nlength = 1e30\n", 1, "grid would have"),
        ("[[job]]\nshape = 'builtin:sphere'\nradius = -1\n", 1, "radius is -1.0"),
        ("[defaults]\ncount = 4\n\n[[job]]\nlength = 0\n", 4, "length is 0.0"),
        ("[[job]]\nname = 'a'\n[[job]]\nname = 'b'\nvertices = 2\n", 3, "job 'b': vertices"),
        ("[sweep]\nlength = [1, 2]\nseeds = '0..999999'\n", 3, "makes 2000000 jobs"),
    ],
)
def test_jobs_file_errors_name_the_line(text, line, needle):
    message = _error(text)
    assert message.startswith(f"jobs.toml:{line}: "), message
    assert needle in message, message


def test_a_swept_value_the_fill_refuses_names_its_job():
    message = _error("[sweep]\nradius = [0.1, -1]\n")
    assert message == "jobs.toml: job 'job.radius--1': fiber radius is -1.0; it must be >= 0"


def test_settings_the_fill_refuses_start_no_worker(tmp_path, capsys, monkeypatch):
    """Issue 25: radius = -1 started the batch and failed every job (exit 1)."""
    from fiberfill.batch import cluster

    path = tmp_path / "jobs.toml"
    path.write_text("[defaults]\ncount = 4\n\n[[job]]\nshape = 'builtin:sphere'\nradius = -1\n")
    monkeypatch.setattr(cluster, "_client", lambda *a: pytest.fail("a cluster started"))
    assert main(["batch", str(path), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"fiberfill: error: {path}:4: job 'job': "), err
    assert not (tmp_path / "out").exists()


def test_a_second_batch_into_a_folder_in_use_is_refused(tmp_path, capsys, monkeypatch):
    """Issue 25, item 13: two batches in one OUTDIR took each other's temporary folders."""
    import fcntl

    from fiberfill.batch import cluster

    path = tmp_path / "jobs.toml"
    path.write_text("[[job]]\nshape = 'builtin:sphere'\ncount = 4\n")
    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".lock", "w") as held:
        held.write("pid 12345 on elsewhere")
        held.flush()
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        monkeypatch.setattr(cluster, "_client", lambda *a: pytest.fail("a cluster started"))
        assert main(["batch", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "in use by another batch (pid 12345 on elsewhere)" in err[0], err
    assert sorted(p.name for p in out.iterdir()) == [".lock"]


def test_cli_error_is_one_line_and_runs_nothing(tmp_path, capsys):
    path = tmp_path / "jobs.toml"
    path.write_text("[defaults]\ncount = 64\n\n[[job]]\nshape = 'builtin:sphere'\nseeed = 3\n")
    assert main(["batch", str(path), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"fiberfill: error: {path}:6: ")
    assert not (tmp_path / "out").exists()


def test_sweep_vary_and_seeds_are_reproducible():
    text = """
[batch]
seed = 7
[defaults]
shape = "builtin:sphere"
[[job]]
name = "a"
[[job]]
name = "hero"
seed = 42
crimp = "t1a"
[sweep]
seeds = "0..9"
radius = [0.05, 0.1]
[vary]
length = {uniform = [5.0, 15.0]}
count = {uniform = [64, 128]}
crimp = {choice = ["t2b", "t2c", "t2d"]}
"""
    jobs = expand_jobs(text)
    assert len(jobs) == 20 + 2  # a: 10 seeds x 2 radii; hero keeps its seed: 2 radii
    assert jobs[0].name == "a.seed-0.radius-0.05" and jobs[-1].name == "hero.radius-0.1"
    again = expand_jobs(text)
    assert [j.settings for j in jobs] == [j.settings for j in again]
    assert [j.settings_hash for j in jobs] == [j.settings_hash for j in again]
    counts = [j.settings["count"] for j in jobs]
    assert all(isinstance(c, int) and 64 <= c <= 128 for c in counts) and len(set(counts)) > 5
    lengths = [j.settings["length"] for j in jobs]
    assert all(5 <= v <= 15 for v in lengths) and len(set(lengths)) == len(lengths)
    assert {j.settings["crimp"] for j in jobs[:20]} == {"t2b", "t2c", "t2d"}
    assert jobs[-1].settings["crimp"] == "t1a" and jobs[-1].seed == 42
    other = expand_jobs(text.replace("seed = 7", "seed = 8"))
    assert [j.settings["length"] for j in other] != lengths
    # The argv is fill's: it parses, and a float goes through exactly.
    argv = jobs[0].argv()
    i = argv.index("--length")
    assert argv[0] == "builtin:sphere" and argv[i + 1] == repr(jobs[0].settings["length"])
    assert float(argv[i + 1]) == jobs[0].settings["length"]


def test_relative_mesh_paths_are_read_from_the_jobs_folder(tmp_path):
    if not MESHES.is_dir():
        pytest.skip(f"test meshes absent ({MESHES})")
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "spot.obj").write_bytes(mesh_path("spot.obj").read_bytes())
    path = tmp_path / "jobs.toml"
    path.write_text("[[job]]\nshape = 'm/spot.obj'\nscale_to = 40\nseed = 1\n")
    (job,) = load_jobs(path)
    assert job.settings["shape"] == str(tmp_path / "m" / "spot.obj")
    first = job.settings_hash
    (tmp_path / "m" / "spot.obj").write_bytes(b"# changed\n" + mesh_path("spot.obj").read_bytes())
    assert load_jobs(path)[0].settings_hash != first  # the mesh's content is in the hash


def test_analytic_grids_are_built_once_per_process():
    """A batch worker fills one built-in shape many times: its grid is sampled once."""
    # In memory even without the disk cache (which holds analytic grids too).
    blob = ff.builtin("blob")
    a = ff.sdf_grid(blob, resolution=20, max_fiber_length=3.0, cache=False)
    b = ff.sdf_grid(ff.builtin("blob"), resolution=20, max_fiber_length=3.0, cache=False)
    assert b.values is a.values
    c = ff.sdf_grid(blob, resolution=20, max_fiber_length=4.0, cache=False)  # other padding
    assert c.values is not a.values and c.values.shape != a.values.shape
    small = ff.sdf_grid(ff.Sphere(radius=20.0), resolution=20, cache=False)
    other = ff.sdf_grid(ff.Sphere(radius=21.0), resolution=20, cache=False)
    assert small.values is not other.values
    np.testing.assert_array_equal(
        ff.fill(blob, 32, resolution=20, length=3.0, rng=2).points,
        ff.fill(blob, 32, resolution=20, length=3.0, rng=2, grid=a).points,
    )


def test_docs_example_expands_and_every_job_parses(tmp_path):
    import re

    from fiberfill import settings

    if not MESHES.is_dir():
        pytest.skip(f"test meshes absent ({MESHES})")
    # The example's mesh beside its jobs file: expansion reads every job's shape.
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "stanford-bunny.ply").symlink_to(mesh_path("stanford-bunny.ply"))
    text = (Path(__file__).resolve().parents[1] / "docs" / "batch.md").read_text()
    toml = re.search(r"```toml\n(.*?)```", text, re.S).group(1)
    jobs = expand_jobs(toml, base=tmp_path)
    assert len(jobs) == 401 and jobs[-1].name == "reference"
    for job in jobs:
        settings.parser("fill").parse_args(job.argv(tmp_path))
