"""Signed distance grid: build time before/after, cache hit, accuracy, sign agreement.

Writes ``benchmarks/results/sdf.md``. Usage::

    .venv/bin/python benchmarks/bench_sdf.py [--repeats 3] [--resolution 128]

"Before" is the straightforward route the core package started with: igl.signed_distance
(fast-winding-number sign) at every grid node. "After" is ``sdf_grid(method="exact")``.
Meshes are scaled so their largest side is 50 and the grid is padded for 10-unit fibers,
as a fill of the paper's setup would build it.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
MESHES = ROOT.parent / "shared" / "meshes"
sys.path.insert(0, str(ROOT / "src"))

from _common import commit, machine, timed  # noqa: E402
from _common import mesh as mesh_path  # noqa: E402

import fiberfill as ff  # noqa: E402
from fiberfill import sdf  # noqa: E402

TIMED = ["stanford-bunny.ply", "stanford-dragon-res3.obj", "armadillo.obj"]
ALL = sorted(p.name for p in MESHES.glob("*") if p.suffix in (".ply", ".obj", ".off"))


def before_grid(mesh, resolution):
    """The straightforward route: igl.signed_distance (fast winding number) at every node,
    as the core package built it."""
    import igl

    origin, h, dims = sdf._grid_nodes(*mesh.bounds, resolution, 10.0)
    values = np.empty(tuple(dims), np.float32)
    for i0 in range(0, dims[0], 8):
        i1 = min(dims[0], i0 + 8)
        pts = sdf._node_points(origin, h, dims, i0, i1)
        s = igl.signed_distance(
            pts, mesh.vertices, mesh.faces, sign_type=igl.SIGNED_DISTANCE_TYPE_FAST_WINDING_NUMBER
        )[0]
        values[i0:i1] = s.reshape(i1 - i0, dims[1], dims[2])
    return values


def build_times(res, repeats, log):
    rows = []
    for name in TIMED:
        mesh = ff.load_mesh(mesh_path(name), scale_to=50.0)
        ff.sdf_grid(mesh, resolution=32, cache=False)  # compile the kernels once
        t_before, _, v_before = timed(lambda m=mesh: before_grid(m, res), 1)
        t_after, all_after, g = timed(
            lambda m=mesh: ff.sdf_grid(m, resolution=res, max_fiber_length=10.0, cache=False),
            repeats,
        )
        t_nv, _, _ = timed(
            lambda m=mesh: ff.sdf_grid(
                m, resolution=res, max_fiber_length=10.0, cache=False, method="nearest-vertex"
            ),
            repeats,
        )
        with tempfile.TemporaryDirectory() as tmp:
            os.environ["FIBERFILL_CACHE_DIR"] = tmp
            ff.sdf_grid(mesh, resolution=res, max_fiber_length=10.0)
            t_hit, _, hit = timed(
                lambda m=mesh: ff.sdf_grid(m, resolution=res, max_fiber_length=10.0),
                max(repeats, 5),
            )
            assert hit.info["cached"]
            size = sum(p.stat().st_size for p in Path(tmp).iterdir())
        del os.environ["FIBERFILL_CACHE_DIR"]
        # Both against the exact unsigned distance (libigl's AABB tree) at every node
        # within two cells of the surface.
        import igl

        near = np.argwhere(np.abs(g.values) <= 2 * g.h)
        p = g.origin + g.h * near
        udf = np.sqrt(igl.point_mesh_squared_distance(p, mesh.vertices, mesh.faces)[0])
        err_after = float(np.abs(np.abs(g.values[tuple(near.T)]) - udf).max() / g.h)
        err_before = float(np.abs(np.abs(v_before[tuple(near.T)]) - udf).max() / g.h)
        sign_diff = int(np.count_nonzero(np.sign(g.values) != np.sign(v_before)))
        row = dict(
            name=name,
            faces=len(mesh.faces),
            dims="×".join(map(str, g.shape)),
            before=t_before,
            after=t_after,
            after_all=all_after,
            dist=g.info["distance_seconds"],
            sign=g.info["sign_seconds"],
            wn=g.info["winding_evaluations"],
            nodes=g.info["nodes"],
            nv=t_nv,
            hit=t_hit,
            mib=size / 2**20,
            err_after=err_after,
            err_before=err_before,
            n_near=len(near),
            sign_diff=sign_diff,
        )
        log(f"{name}: before {t_before:.2f} s, after {t_after:.2f} s, hit {t_hit * 1e3:.1f} ms")
        rows.append(row)
    return rows


def accuracy(res, log):
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=5, radius=20.0)
    t = trimesh.creation.torus(
        major_radius=18.0, minor_radius=7.0, major_sections=192, minor_sections=64
    )
    cases = [
        ("sphere r=20 (icosphere, 20480 faces)", ff.Mesh(s.vertices, s.faces), ff.Sphere(20.0)),
        (f"torus 18/7 ({len(t.faces)} faces)", ff.Mesh(t.vertices, t.faces), ff.Torus()),
    ]
    rows = []
    for label, mesh, exact in cases:
        for method in sdf.METHODS:
            g = ff.sdf_grid(mesh, resolution=res, max_fiber_length=10.0, method=method, cache=False)
            lo, hi = g.bounds
            p = lo + np.random.default_rng(0).random((300_000, 3)) * (hi - lo)
            d = exact.sdf(p)
            err = np.abs(g.sample(p) - d)
            near = np.abs(d) <= 2 * g.h
            nodes = g.origin + g.h * np.argwhere(np.ones(g.shape, bool))
            dn = exact.sdf(nodes).reshape(g.shape)
            en = np.abs(g.values - dn)
            nn = np.abs(dn) <= 2 * g.h
            rows.append(
                dict(
                    label=label,
                    method=method,
                    h=g.h,
                    near=err[near].max(),
                    far=err[~near].max(),
                    node_near=en[nn].max(),
                    node_far=en[~nn].max(),
                    levels=g.info.get("loop_levels"),
                )
            )
            log(f"accuracy {label} {method}: near {err[near].max() / g.h:.3f} h")
    return rows


def agreement(res, n, log):
    import igl

    rows = []
    for name in ALL:
        mesh = ff.load_mesh(mesh_path(name), scale_to=50.0)
        rng = np.random.default_rng(11)
        lo, hi = mesh.bounds
        p = lo + rng.random((n, 3)) * (hi - lo)
        inside = igl.winding_number(mesh.vertices, mesh.faces, p) > 0.5
        row = dict(name=name, inside=float(inside.mean()))
        for method in sdf.METHODS:
            g = ff.sdf_grid(mesh, resolution=res, max_fiber_length=10.0, method=method, cache=False)
            row[method] = float(np.mean((g.sample(p) < 0) == inside))
            idx = rng.integers(0, np.array(g.shape), size=(n, 3))
            nodes = g.origin + g.h * idx
            node_in = igl.winding_number(mesh.vertices, mesh.faces, nodes) > 0.5
            row[method + " nodes"] = float(np.mean((g.values[tuple(idx.T)] < 0) == node_in))
            if method == "nearest-vertex":
                row["loop"] = g.info.get("loop_skipped") or f"{g.info.get('loop_levels')} levels"
        log(f"agreement {name}: {row['exact']:.4f} / {row['nearest-vertex']:.4f}")
        rows.append(row)
    return rows


def pct(x):
    return f"{100 * x:.2f} %"


def write(res, repeats, builds, acc, agree, n):
    out = [
        "## Signed distance grid (issue 3)",
        "",
        f"Machine: {machine()}. Commit {commit()}. The machine is shared with other jobs "
        "(2 cores, load average often above 4 while this ran), so times are noisy: each is "
        f"the median of {repeats} runs (cache hits: of {max(repeats, 5)}), the baseline of 1.",
        "",
        "Reproduce: `.venv/bin/python benchmarks/bench_sdf.py "
        f"--repeats {repeats} --resolution {res}`.",
        "",
        f"### Build time at {res} cells on the longest side",
        "",
        "Meshes scaled to 50 units, grid padded for 10-unit fibers (half a fiber plus two "
        "cells). *Before*: igl.signed_distance with fast-winding-number sign at every node "
        '(the core package\'s route). *After*: `method="exact"` — exact distance in a '
        f"{sdf.BAND_CELLS:g}-cell band, feature transform beyond it, winding number on a "
        f"stride-{sdf.SIGN_STRIDE} lattice, refined to stride 2 and then to every node only "
        "in the cells the surface may cross. The baseline's magnitude is libigl's "
        "`(1 - 2w) * distance`, which is off the distance wherever the winding number w is "
        "not 0 or 1 (near the bunny's holes, and slightly everywhere: the fast winding "
        "number is approximate); `Mesh.sdf` no longer uses it.",
        "",
        "| mesh | faces | grid | before (s) | after (s) | speed-up | of which distance / sign"
        " (s) | winding evaluations | nearest-vertex (s) | cache hit (ms) | cache file (MiB) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in builds:
        out.append(
            f"| {r['name']} | {r['faces']} | {r['dims']} | {r['before']:.2f} | {r['after']:.2f} "
            f"| ×{r['before'] / r['after']:.0f} | {r['dist']:.2f} / {r['sign']:.2f} "
            f"| {r['wn']:,} of {r['nodes']:,} nodes | {r['nv']:.2f} | {1e3 * r['hit']:.0f} "
            f"| {r['mib']:.1f} |"
        )
    out += [
        "",
        "Check against the exact unsigned distance (`igl.point_mesh_squared_distance`) at "
        "every node within two cells of the surface — largest error in cells, after / "
        "before — and the number of nodes whose sign differs between the two: "
        + "; ".join(
            f"{r['name']} ({r['n_near']:,} nodes) {r['err_after']:.1e} h / "
            f"{r['err_before']:.1e} h, {r['sign_diff']} nodes"
            for r in builds
        )
        + ".",
        "",
        "Individual 'after' runs (s): "
        + "; ".join(f"{r['name']} " + ", ".join(f"{t:.2f}" for t in r["after_all"]) for r in builds)
        + ".",
        "",
        f"### Accuracy against analytic shapes ({res} cells)",
        "",
        "Largest |grid − analytic| over 300,000 random points in the grid box, read by "
        "trilinear interpolation, split at two cells from the surface; and at the grid nodes "
        "themselves (no interpolation). In cells (h) and, in brackets, units. The meshed "
        "shapes are themselves off the analytic ones by their chord error.",
        "",
        "| shape | method | h | ≤ 2 h from surface | farther | nodes ≤ 2 h | nodes farther |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in acc:
        h = r["h"]
        lev = f" (Loop ×{r['levels']})" if r["levels"] else ""
        out.append(
            f"| {r['label']} | {r['method']}{lev} | {h:.3f} "
            f"| {r['near'] / h:.3f} h ({r['near']:.3f}) | {r['far'] / h:.3f} h ({r['far']:.3f}) "
            f"| {r['node_near'] / h:.3f} h | {r['node_far'] / h:.3f} h |"
        )
    out += [
        "",
        "Far from the surface the interpolated error is mostly the grid's own: trilinear "
        "interpolation cannot follow the kink of the distance at the medial axis (the "
        "sphere's centre, the torus's core circle). The node error there comes from taking "
        "the nearest triangle of the nearest band node, an upper bound within a cell.",
        "",
        f"### Sign agreement with a brute-force winding number ({res} cells)",
        "",
        f"{n} random points in each mesh's box (scaled to 50), sign of the sampled grid "
        "against `igl.winding_number > 1/2` (exact, every triangle); and the same at "
        f"{n} random grid nodes (the build's sign without interpolation).",
        "",
        "| mesh | inside | exact: points | exact: nodes | nearest-vertex: points "
        "| nearest-vertex: nodes | Loop subdivision |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in agree:
        out.append(
            f"| {r['name']} | {pct(r['inside'])} | {pct(r['exact'])} | {pct(r['exact nodes'])} "
            f"| {pct(r['nearest-vertex'])} | {pct(r['nearest-vertex nodes'])} | {r['loop']} |"
        )
    out += [
        "",
        "Points that disagree under the exact method lie within a fraction of a cell of "
        "the surface (checked on lucy and the watertight dragon: all within 0.2 h), where "
        "trilinear interpolation between exact nodes moves the zero crossing; the node "
        "columns show the build's own sign.",
        "",
    ]
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "sdf.md").write_text("\n".join(out))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--points", type=int, default=4000)
    args = ap.parse_args(argv)

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    builds = build_times(args.resolution, args.repeats, log)
    acc = accuracy(args.resolution, log)
    agree = agreement(args.resolution, args.points, log)
    write(args.resolution, args.repeats, builds, acc, agree, args.points)
    log(f"wrote {RESULTS / 'sdf.md'}")


if __name__ == "__main__":
    main()
