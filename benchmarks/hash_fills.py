"""Hashes of the fills that must stay bit-identical when kernels change.

Prints one line a case: its name and the sha1 of the points, counts, colours, measures and
(where the case builds one) the grid values. Run it before and after a change, on the old
tree and the new (``PYTHONPATH=OLD/src python benchmarks/hash_fills.py``), and diff the two.
Real meshes are read from ../shared/meshes; a case whose mesh is absent says so.

    python benchmarks/hash_fills.py [--quick] [--threads N] [CASE ...]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MESHES = ROOT.parent / "shared" / "meshes"


def _digest(*arrays) -> str:
    h = hashlib.sha1()
    for a in arrays:
        if a is None:
            h.update(b"none")
            continue
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


#: Measures that are timings or say where the grid came from: not part of the result.
_NOT_RESULTS = ("t1", "t2", "grid_cached", "uniformity_cv_random_fibers")


def _measures(agg) -> str:
    m = agg.measures
    items = sorted(
        (k, v) for k, v in m.items() if not k.endswith("seconds") and k not in _NOT_RESULTS
    )
    return repr([(k, v if not isinstance(v, float) else float.hex(v)) for k, v in items])


def cases(quick: bool):
    import fiberfill as ff

    bunny = MESHES / "stanford-bunny.ply"
    dragon = MESHES / "stanford-dragon-res3.obj"

    def mesh(path, size):
        if not path.is_file():
            return None
        return ff.load_mesh(path, scale_to=size)

    yield "blob-2048", lambda: ff.fill(ff.builtin("blob"), 2048, crimp="t2d", length=10, rng=1)
    yield "sphere-fuzz", lambda: ff.fill(ff.Sphere(radius=8), 500, rng=3, fuzz=(0.5, 0.2))
    yield (
        "mixture",
        lambda: ff.fill(
            ff.builtin("blob"),
            600,
            kinds=[
                ff.FiberKind(crimp=ff.preset("t1a"), color=(0.8, 0.2, 0.1)),
                ff.FiberKind(
                    crimp=ff.preset("t2d"), length=ff.Lengths("uniform", 6, 12), proportion=2.0
                ),
            ],
            rng=5,
        ),
    )
    yield (
        "box-no-overlap",
        lambda: ff.fill(
            ff.Box(half=(10.0, 10.0, 10.0)),
            None,
            radius=0.2,
            fill_fraction=0.02,
            no_overlap=True,
            rng=2,
        ),
    )

    # Straight fibers: parallel segments, the near-parallel branch of the segment distance
    # (the contact pass and the stats' contacts).
    def straight():
        straight = ff.Crimp(0.0, 0.0, 0.0, 0.0, name="straight")
        return ff.fill(ff.Box(half=(6.0, 6.0, 6.0)), 400, crimp=straight, length=4.0,
                       radius=0.15, no_overlap=True, rng=3)  # fmt: skip

    yield "straight-no-overlap", straight
    yield "straight-stats", lambda: ff.stats(straight(), probes=20_000)
    b = mesh(bunny, 50)
    if b is not None:
        yield "bunny-100", lambda: ff.fill(b, 100, rng=7, sdf_cache=False)
        yield "bunny-2048", lambda: ff.fill(b, 2048, rng=7, sdf_cache=False)
        yield (
            "bunny-paper",
            lambda: ff.fill(
                b, 2048, rng=7, fit_params=ff.FitParams(schedule=(1.0,)), sdf_cache=False
            ),
        )
        yield (
            "bunny-no-overlap",
            lambda: ff.fill(
                b, None, radius=0.1, fill_fraction=0.01, no_overlap=True, rng=4, sdf_cache=False
            ),
        )
        if not quick:
            yield "bunny-50k", lambda: ff.fill(b, 50_000, rng=7, sdf_cache=False)
            yield (
                "bunny-full-measures",
                lambda: ff.fill(b, 512, rng=8, measures="full", sdf_cache=False),
            )
    if b is not None:
        yield "bunny-grid", lambda: ff.sdf_grid(b, resolution=128, max_fiber_length=10.0)
    t = mesh(MESHES / "teapot.obj", 50)
    if t is not None:
        yield "teapot-grid", lambda: ff.sdf_grid(t, resolution=96, max_fiber_length=10.0)
    d = mesh(dragon, 50)
    if d is not None and not quick:
        yield "dragon-2048", lambda: ff.fill(d, 2048, rng=9, sdf_cache=False)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("only", nargs="*")
    ap.add_argument("--quick", action="store_true", help="skip the 50k, full-measure and dragon")
    ap.add_argument("--threads", type=int, default=None)
    a = ap.parse_args(argv)
    import fiberfill as ff

    if a.threads:
        try:
            from fiberfill import _threads

            _threads.set_threads(a.threads)
        except ImportError:  # the numba tree
            import numba

            numba.set_num_threads(a.threads)
    print(f"# fiberfill from {Path(ff.__file__).parent}", flush=True)
    for name, make in cases(a.quick):
        if a.only and name not in a.only:
            continue
        t = time.perf_counter()
        agg = make()
        if isinstance(agg, ff.SDFGrid):
            print(f"{name:22s} grid {_digest(agg.values, agg.origin)}", flush=True)
            continue
        if isinstance(agg, dict):  # statistics
            agg = {k: v for k, v in agg.items() if k != "seconds"}
            text = json.dumps(agg, sort_keys=True, default=str)
            print(f"{name:22s} stats {hashlib.sha1(text.encode()).hexdigest()[:16]}", flush=True)
            continue
        print(
            f"{name:22s} points {_digest(agg.points, agg.counts)} colors {_digest(agg.colors)}"
            f" measures {hashlib.sha1(_measures(agg).encode()).hexdigest()[:16]}"
            f"   ({time.perf_counter() - t:.1f} s)",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
