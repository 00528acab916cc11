"""Ctrl-C (SIGINT) and SIGTERM in the middle of writes: of several outputs, and of a grid
cache file. Afterwards every output is either all old or all new, the cache holds a whole
grid or none, and no temporary file is left (docs/reliability.md)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import fiberfill as ff
from fiberfill import cache

VICTIM = Path(__file__).with_name("_signal_victim.py")
OUTPUTS = ["o.obj", "o.ply", "o.usda", "o.pbrt"]
CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}


def _big_aggregate(path: Path) -> None:
    """20 000 fibers of 16 vertices: each text output takes a good fraction of a second."""
    rng = np.random.default_rng(0)
    f, n = 20_000, 16
    pts = rng.normal(size=(f * n, 3)) * 10
    ff.write(ff.Aggregate(pts, np.full(f, n), np.full(f, 0.05), np.full(f, 5.0)), path)


def _interrupt(args, folder: Path, watch: Path, sig, after: int, delay: float, env=None):
    """Run the CLI; send ``sig`` ``delay`` s after the ``after``-th temporary file appears in
    ``watch``. Returns (exit code, stderr, whether the signal was sent)."""
    r, w = os.pipe()
    proc = subprocess.Popen(
        [sys.executable, str(VICTIM), str(w), str(watch), *args],
        cwd=folder,
        pass_fds=(w,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=os.environ | (env or {}),
    )
    os.close(w)
    seen, sent = 0, False
    with os.fdopen(r) as notes:
        for _line in notes:
            seen += 1
            if seen == after:
                time.sleep(delay)
                if proc.poll() is None:
                    proc.send_signal(sig)
                    sent = True
                break
    _, err = proc.communicate(timeout=300)
    return proc.returncode, err.decode(), sent


def _temporaries(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if ".tmp-" in p.name]


@pytest.fixture(scope="module")
def big(tmp_path_factory):
    path = tmp_path_factory.mktemp("signals") / "big.npz"
    _big_aggregate(path)
    # Once without a signal, so that the files are in the page cache and the timings of the
    # signals below land in the writes.
    warm = path.parent / "warm"
    warm.mkdir()
    outs = [str(warm / o) for o in OUTPUTS]
    cmd = [sys.executable, "-m", "fiberfill.cli", "convert", str(path), *outs, "-q"]
    run = subprocess.run(cmd, capture_output=True)
    assert run.returncode == 0, run.stderr
    return path


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("after, delay", [(1, 0.05), (4, 0.0)])
def test_outputs_are_all_old_or_all_new(tmp_path, big, sig, after, delay):
    (tmp_path / "big.npz").symlink_to(big)
    for name in OUTPUTS:
        (tmp_path / name).write_bytes(b"old")
    code, err, sent = _interrupt(["convert", "big.npz", *OUTPUTS, "-q"], tmp_path, tmp_path,
                                 sig, after, delay)  # fmt: skip
    assert "Traceback" not in err
    old = {name: (tmp_path / name).read_bytes() == b"old" for name in OUTPUTS}
    assert len(set(old.values())) == 1, old  # all old, or all new
    assert _temporaries(tmp_path) == [], (code, err)
    if code != 0:
        assert sent and code == CODES[sig], (code, err)
        assert len(err.strip().splitlines()) == 1
    if after == 1:  # in the middle of the first of four outputs: really interrupted
        assert sent and code == CODES[sig] and all(old.values()), (code, err)
        assert err.strip() in ("fiberfill: interrupted", "fiberfill: terminated")
    if not all(old.values()):
        assert ff.read(big).n_fibers == 20_000  # the input is intact too
        assert (tmp_path / "o.obj").read_bytes().count(b"\nl ") > 0


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_cache_write_leaves_a_whole_grid_or_none(tmp_path, sig, monkeypatch):
    import trimesh

    folder = tmp_path / "cache"
    trimesh.creation.icosphere(subdivisions=3, radius=20.0).export(tmp_path / "s.obj")
    (tmp_path / "out.npz").write_bytes(b"old")
    args = ["fill", "s.obj", "-n", "4", "--resolution", "128", "--vertices", "8", "--seed",
            "1", "-o", "out.npz"]  # fmt: skip
    folder.mkdir()
    code, err, sent = _interrupt(args, tmp_path, folder, sig, 1, 0.0,
                                 env={cache.ENV: str(folder)})  # fmt: skip
    assert "Traceback" not in err
    assert _temporaries(folder) == []
    monkeypatch.setenv(cache.ENV, str(folder))
    entries = cache.entries()
    meshes = cache.entries("mesh")
    assert len(meshes) <= 1 and len(entries) - len(meshes) <= 1
    if code != 0:
        assert sent and code == CODES[sig], err
        assert (tmp_path / "out.npz").read_bytes() == b"old"
    for entry in entries:  # a whole grid or parsed mesh: its checksum holds
        load = cache.load_mesh if entry in meshes else cache.load_grid
        assert load(entry.name.removesuffix(entry.suffix)) is not None


# --------------------------------------------------------------------- stopping a kernel


def test_stop_when_is_looked_at_inside_kernels_and_stops_them():
    """A fill with no progress callback: every call of ``stop_when``'s check comes from the
    kernels themselves, between their chunks of work (before, it was never called). Once
    it raises, the running kernel stops and the call raises that exception at once."""
    import threading

    class Stop(Exception):
        pass

    calls = []
    asked = threading.Event()

    def check():  # the crimp's kernel runs on a thread beside the fill's (_threads.Beside)
        calls.append((threading.get_ident(), time.perf_counter()))
        if asked.is_set():
            raise Stop

    def fill(n):
        return ff.fill(ff.Sphere(25.0), n, n_vertices=16, resolution=32, rng=1,
                       measures="none", threads=1)  # fmt: skip

    with ff.stop_when(check):
        t0 = time.perf_counter()
        fill(300_000)
        whole = time.perf_counter() - t0
    assert len(calls) >= 5, (len(calls), whole)  # one look every 50 ms at most a thread
    for thread in {t for t, _ in calls}:
        assert np.diff([c for t, c in calls if t == thread]).min(initial=1) >= 0.049
    calls.clear()
    timer = threading.Timer(whole / 2, asked.set)
    timer.start()
    t0 = time.perf_counter()
    with pytest.raises(Stop), ff.stop_when(check):
        fill(300_000)
    stopped = time.perf_counter() - t0
    timer.join()
    assert stopped < whole / 2 + 0.25, (stopped, whole)
    # Outside the block nothing is looked at, and what a fill makes does not change.
    assert np.array_equal(fill(2000).points, ff.fill(ff.Sphere(25.0), 2000, n_vertices=16,
                          resolution=32, rng=1, measures="none").points)  # fmt: skip


def test_beside_returns_raises_and_is_stopped_by_cancel_or_by_the_caller_s_check():
    """``_threads.Beside``: work on a thread beside the caller, with its kernel threads
    and its ``stop_when`` check; ``cancel`` stops a running kernel between two chunks."""
    import threading

    from fiberfill._threads import Beside, threads, using_threads
    from fiberfill.kernels import fit as _kernels

    for n in (1, 2):  # one thread: at once, in the caller's (a fill on one core)
        with using_threads(n):
            got, ident = Beside(lambda: (threads(), threading.get_ident())).wait()
            assert got == n and (ident == threading.get_ident()) == (n == 1)
            with pytest.raises(ZeroDivisionError):
                Beside(lambda: 1 / 0).wait()
    rng = np.random.default_rng(1)
    count = 3_000_000  # about 1 s of crimp on two threads
    theta, phi, seg = rng.random((count, 6)), rng.random((count, 6)), np.ones(count)
    with using_threads(2):
        t0 = time.perf_counter()
        job = Beside(_kernels.crimp_polylines, theta, phi, seg, 8)
        time.sleep(0.2)
        job.cancel()
        assert time.perf_counter() - t0 < 0.6 and job.wait() is None

    class Stop(Exception):
        pass

    asked = threading.Event()

    def check():
        if asked.is_set():
            raise Stop

    with using_threads(2), ff.stop_when(check):
        job = Beside(_kernels.crimp_polylines, theta, phi, seg, 8)
    threading.Timer(0.2, asked.set).start()
    t0 = time.perf_counter()
    with pytest.raises(Stop):
        job.wait()
    assert time.perf_counter() - t0 < 0.6


#: A grid build of about 9 s here on one thread: from 3 s on, scipy's distance transform
#: (one call of 2.5 s, waited for by _threads.interruptible) and the far field's kernel.
VICTIM_GRID = ["fill", "builtin:spot", "--length", "0.5", "--resolution", "300", "--no-cache",
               "-n", "10", "--threads", "1", "-o", "out.npz"]  # fmt: skip


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_a_running_kernel_within_a_second(tmp_path, sig):
    """Ctrl-C or SIGTERM while a kernel runs on the main thread: the kernel looks for the
    signal between its chunks of work, so the command ends within a second (it used to end
    only when the kernel returned), with the old output kept."""
    (tmp_path / "out.npz").write_bytes(b"old")
    proc = subprocess.Popen([sys.executable, "-m", "fiberfill.cli", *VICTIM_GRID],
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env=os.environ | {cache.ENV: str(tmp_path / "cache")})  # fmt: skip
    time.sleep(3.0)  # start-up and the mesh: then in the grid build (its distance transform)
    assert proc.poll() is None, proc.stderr.read()
    t = time.perf_counter()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    latency = time.perf_counter() - t
    assert proc.returncode == CODES[sig], err
    assert latency < 1.0, (latency, err)
    assert err.decode().strip() in ("fiberfill: interrupted", "fiberfill: terminated")
    assert (tmp_path / "out.npz").read_bytes() == b"old"
    assert _temporaries(tmp_path) == []
