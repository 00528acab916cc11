"""How the defaults of the adjustment were chosen: step sizes and the misfit policy.

The holed bunny scaled to 50, 2048 fibers, t2d, length 10 (the paper's Fig. 7d case).
Containment, fiber containment and I are deterministic for a seed; times are medians.
"""

from __future__ import annotations

import math

import numpy as np
from _common import mesh, table, write_section

import fiberfill as ff

SEEDS = (1, 2, 3)


def run(shape, grid, **kw):
    rows = []
    for seed in SEEDS:
        agg = ff.fill(shape, 2048, crimp="t2d", length=10.0, grid=grid, rng=seed, **kw)
        rows.append(agg.measures)
    med = {
        k: float(np.median([r[k] for r in rows]))
        for k in (
            "vertex_containment",
            "fiber_containment",
            "worst_protrusion",
            "I",
            "fill_seconds",
            "replaced",
            "dropped",
            "depth_ks",
        )
    }
    return med


def main():
    shape = ff.load_mesh(mesh("stanford-bunny.ply"), scale_to=50)
    grid = ff.sdf_grid(shape, resolution=128, max_fiber_length=10.0)
    ff.fill(shape, 64, grid=grid, rng=0)  # compile
    seg = 10.0 / 31
    rows = []
    for scale in (0.25, 0.5, 1.0, 2.0):
        step = scale * seg
        p = ff.FitParams(step=step, rot_step=step / 5.0, misfit="keep", schedule=(1.0,))
        m = run(shape, grid, fit_params=p)
        rows.append(
            [
                f"{scale:g} segment ({step:.3f})",
                f"{math.degrees(step / 5):.2f}",
                f"{100 * m['vertex_containment']:.3f} %",
                f"{100 * m['fiber_containment']:.2f} %",
                m["worst_protrusion"],
                m["I"],
                f"{1000 * m['fill_seconds']:.1f}",
            ]
        )
    steps = table(
        ["Δ", "δ (deg)", "vertex cont.", "fiber cont.", "worst protr.", "I", "fill (ms)"], rows
    )
    rows = []
    for policy in ("keep", "drop", "replace"):
        m = run(shape, grid, fit_params=ff.FitParams(misfit=policy))
        rows.append(
            [
                policy,
                f"{100 * m['vertex_containment']:.3f} %",
                f"{100 * m['fiber_containment']:.2f} %",
                m["worst_protrusion"],
                int(m["dropped"]),
                int(m["replaced"]),
                m["depth_ks"],
                f"{1000 * m['fill_seconds']:.1f}",
            ]
        )
    policies = table(
        [
            "misfit policy",
            "vertex cont.",
            "fiber cont.",
            "worst protr.",
            "dropped",
            "re-placed",
            "depth KS",
            "fill (ms)",
        ],
        rows,
    )
    body = f"""
Bunny (`stanford-bunny.ply`, holed) scaled to 50, 2048 fibers, t2d, length 10, grid 128,
margin = fiber radius 0.05; medians over seeds {SEEDS}. Containment is by the exact signed
distance; δ = Δ / (l/2) so that a fiber's tip moves about Δ.

**Step size Δ** (misfit policy `keep`, the paper's):

{steps}

**Misfit policy** (default steps):

{policies}

Smaller steps fit tighter (a fiber stops within a step of the surface) but take more
rounds; larger steps stop early, farther from a fit. One segment (Δ = l/(n-1)) is the
default: it reproduces the paper's round counts in trend (SPEC §5), and with `replace`
the containment it leaves behind is recovered at little cost. `replace` is the default
policy because it gives the best containment while keeping the requested count.
"""
    write_section(
        "fit_params",
        "Choosing the adjustment defaults",
        body,
        "python benchmarks/bench_fit_params.py",
    )


if __name__ == "__main__":
    main()
