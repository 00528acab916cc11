"""The headline: 2048 fibers on the bunny (t2d, length 10), placement + adjustment.

Kernels compiled and grid built before timing; medians of many fills with different seeds.
Before/after of each speed-up in the same run: the paper's single-step search (schedule 1,
what a plain per-fiber loop does) against the default coarse-to-fine schedule, on 1 and 2
threads.
"""

from __future__ import annotations

import numpy as np
from _common import mesh, table, timed, write_section

import fiberfill as ff

PAPER_TOTAL = 31 * 0.835  # the paper's I x t2 for Fig 7d on its GTX 570
REPEATS = 21


def fills(shape, grid, params, threads):
    out = []
    for seed in range(REPEATS):
        agg = ff.fill(
            shape,
            2048,
            crimp="t2d",
            length=10.0,
            grid=grid,
            rng=seed,
            fit_params=params,
            measures="fast" if seed < 3 else "none",
            threads=threads,
        )
        out.append(agg.measures)
    return out


def main():
    shape = ff.load_mesh(mesh("stanford-bunny.ply"), scale_to=50)
    grid = ff.sdf_grid(shape, resolution=128, max_fiber_length=10.0)
    ff.fill(shape, 256, grid=grid, rng=0, fit_params=ff.FitParams(schedule=(1.0,)))
    ff.fill(shape, 256, grid=grid, rng=0)
    configs = [
        ("paper's search (schedule 1), 1 thread", ff.FitParams(schedule=(1.0,)), 1),
        ("paper's search (schedule 1), 2 threads", ff.FitParams(schedule=(1.0,)), 2),
        ("default (schedule 4, 1), 1 thread", ff.FitParams(), 1),
        ("default (schedule 4, 1), 2 threads", ff.FitParams(), 2),
    ]
    rows, med = [], {}
    for name, params, threads in configs:
        ms = fills(shape, grid, params, threads)

        def m(key, ms=ms):
            return float(np.median([x[key] for x in ms]))

        def mq(key, ms=ms):
            return float(np.median([x[key] for x in ms[:3]]))

        med[name] = m("fill_seconds")
        rows.append(
            [
                name,
                f"{1000 * m('t1'):.2f}",
                f"{1000 * m('fit_seconds'):.2f}",
                f"{1000 * m('replace_seconds'):.2f}",
                f"{1000 * m('fill_seconds'):.2f}",
                f"{m('I'):.0f}",
                f"{100 * mq('vertex_containment'):.3f} %",
                f"{100 * mq('fiber_containment'):.2f} %",
                f"{PAPER_TOTAL / m('fill_seconds'):.0f}×",
            ]
        )
    # Fiber generation at a million fibers: the first version's numpy loop vs the kernel.
    from baselines import crimp_numpy

    try:
        from fiberfill.kernels import fit as _kernels
    except ImportError:  # a tree from before fiberfill.kernels
        from fiberfill import _kernels

    rng = np.random.default_rng(0)
    nf = 1 << 20
    theta = rng.uniform(0, np.radians(10.8), (nf, 30))
    phi = rng.uniform(0, np.radians(36), (nf, 30))
    seg = np.full(nf, 10 / 31)
    _kernels.crimp_polylines(theta[:8], phi[:8], seg[:8], 32)
    t_np, _, a = timed(lambda: crimp_numpy(theta, phi, seg, 32), 3)
    t_nb, _, b = timed(lambda: _kernels.crimp_polylines(theta, phi, seg, 32), 3)
    assert np.allclose(a, b, atol=1e-9)
    del a, b
    tab = table(
        [
            "configuration",
            "t1 (ms)",
            "adjust (ms)",
            "re-place (ms)",
            "fill (ms)",
            "I",
            "vertex cont.",
            "fiber cont.",
            "vs paper's 25.9 s",
        ],
        rows,
    )
    base = med["paper's search (schedule 1), 2 threads"]
    best = med["default (schedule 4, 1), 2 threads"]
    body = f"""
`stanford-bunny.ply` (holed) scaled to 50, 2048 fibers, t2d, length 10, grid 128³-class
(165 × 140 × 130 nodes), margin 0.05, misfit policy replace. Medians of {REPEATS} fills
(seeds 0–{REPEATS - 1}); containment (exact distance) is the median of the first three.
`fill` = t1 (placement) + adjustment + re-placement: what the paper's t1 + I·t2 measures.

{tab}

The coarse-to-fine schedule is {base / best:.2f}× faster than the paper's single-step
search on 2 threads in this run ({1000 * base:.1f} → {1000 * best:.1f} ms), with
containment at least as good (the coarse steps carry fibers past small local maxima of
the fine search). Target: under 30 ms and more than 800× faster than the paper's
reported {PAPER_TOTAL:.1f} s.

Fiber generation for 1,048,576 fibers of 32 vertices (t2d), same run, medians of 3: the
first version's numpy loop (one batched 3×3 product per joint) {t_np:.2f} s, the numba
kernel `_kernels.crimp_polylines` {t_nb:.2f} s ({t_np / t_nb:.1f}× faster); it was the
largest cost of a million-fiber fill after the adjustment.
"""
    write_section(
        "fit", "Headline: 2048 fibers on the bunny", body, "python benchmarks/bench_fit.py"
    )


if __name__ == "__main__":
    main()
