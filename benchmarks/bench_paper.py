"""The paper's Tables 2-4 (SPEC §6): every row, beside the paper's own t1, t2, I.

Models scaled to 50 units (SPEC §6's assumption). Two settings per row:
- "paper setting": Δ fixed at 10/31 for every length, δ = Δ/(l/2), one step size
  (schedule 1), misfit policy keep (the paper has none), the paper's stopping rule;
- "default": fiberfill's defaults (Δ = one segment, schedule 4 then 1, replace).
t2 is the adjustment time divided by I (fibers run independent loops in parallel).
"""

from __future__ import annotations

import numpy as np
from _common import mesh, table, write_section

import fiberfill as ff

# case, model, crimp, length, count, paper t1, paper t2, paper I
ROWS = [
    ("Fig 7a", "bunny", "t2a", 10, 2048, 0.015, 0.835, 35),
    ("Fig 7b", "bunny", "t2b", 10, 2048, 0.016, 0.860, 54),
    ("Fig 7c", "bunny", "t2c", 10, 2048, 0.016, 0.850, 37),
    ("Fig 7d", "bunny", "t2d", 10, 2048, 0.016, 0.840, 31),
    ("Fig 7e", "dragon", "t2a", 10, 2048, 0.016, 1.20, 28),
    ("Fig 7f", "dragon", "t2b", 10, 2048, 0.016, 1.21, 37),
    ("Fig 7g", "dragon", "t2c", 10, 2048, 0.016, 1.22, 27),
    ("Fig 7h", "dragon", "t2d", 10, 2048, 0.016, 1.21, 30),
    ("Fig 8a", "bunny", "t2d", 20, 2048, 0.016, 0.863, 71),
    ("Fig 8b", "bunny", "t2d", 5, 2048, 0.016, 0.859, 17),
    ("Fig 9a", "bunny", "t2d", 10, 1024, 0.016, 0.444, 31),
    ("Fig 9b", "bunny", "t2d", 10, 512, 0.016, 0.209, 32),
]
MODELS = {"bunny": "stanford-bunny.ply", "dragon": "stanford-dragon-res3.obj"}
SEEDS = (1, 2, 3, 4, 5)


def med(runs, key):
    return float(np.median([r.measures[key] for r in runs]))


def cont(runs):
    v, f = med(runs, "vertex_containment"), med(runs, "fiber_containment")
    return f"{100 * v:.3f} / {100 * f:.2f}"


def main():
    shapes = {}
    for name, file in MODELS.items():
        shape = ff.load_mesh(mesh(file), scale_to=50)
        shapes[name] = (shape, ff.sdf_grid(shape, resolution=128, max_fiber_length=20.0))
    ff.fill(shapes["bunny"][0], 64, grid=shapes["bunny"][1], rng=0)  # compile
    rows, trend = [], {}
    for case, model, crimp, length, count, pt1, pt2, pI in ROWS:
        shape, grid = shapes[model]
        step = 10.0 / 31
        paper = ff.FitParams(
            step=step, rot_step=step / (0.5 * length), misfit="keep", schedule=(1.0,)
        )
        pr = [
            ff.fill(shape, count, crimp=crimp, length=length, grid=grid, rng=s, fit_params=paper)
            for s in SEEDS
        ]
        dr = [ff.fill(shape, count, crimp=crimp, length=length, grid=grid, rng=s) for s in SEEDS]
        trend[case] = med(pr, "I")
        trend[case + " t2"] = med(pr, "t2")
        rows.append(
            [
                case,
                model,
                crimp,
                length,
                count,
                f"{pt1} / {pt2} / {pI}",
                f"{1000 * med(pr, 't1'):.2f} / {1000 * med(pr, 't2'):.3f} / {med(pr, 'I'):.0f}",
                cont(pr),
                f"{med(pr, 'worst_protrusion'):.3f}",
                f"{med(dr, 'I'):.0f}",
                f"{1000 * med(dr, 'fill_seconds'):.1f}",
                cont(dr),
                f"{med(dr, 'depth_ks'):.3f}",
                f"{med(dr, 'uniformity_cv'):.3f}",
            ]
        )
    tab = table(
        [
            "case",
            "model",
            "crimp",
            "l",
            "count",
            "paper t1 (s) / t2 (s) / I",
            "paper setting: t1 (ms) / t2 (ms) / I",
            "vertex / fiber cont. (%)",
            "worst protr.",
            "default: I",
            "fill (ms)",
            "vertex / fiber cont. (%)",
            "depth KS",
            "uniformity CV",
        ],
        rows,
    )
    r20 = trend["Fig 8a"] / trend["Fig 7d"]
    r5 = trend["Fig 8b"] / trend["Fig 7d"]
    counts = [trend["Fig 7d"], trend["Fig 9a"], trend["Fig 9b"]]
    t2s = [1000 * trend[f"{c} t2"] for c in ("Fig 7d", "Fig 9a", "Fig 9b")]

    def fmt(d):
        return " / ".join(f"{v:.0f}" for v in d.values())

    bunny_I = {c: trend[f"Fig 7{x}"] for c, x in zip(["t2a", "t2b", "t2c", "t2d"], "abcd")}
    dragon_I = {c: trend[f"Fig 7{x}"] for c, x in zip(["t2a", "t2b", "t2c", "t2d"], "efgh")}
    body = f"""
Bunny = `stanford-bunny.ply` (holed), dragon = `stanford-dragon-res3.obj` (non-manifold),
both scaled so the largest side is 50 (SPEC §6: the paper gives no size). Medians over
seeds {SEEDS}; grid 128 (fiberfill) — the paper used a GTX 570 with OpenCL. Containment by
the exact signed distance.

{tab}

Do the paper's trends hold (paper setting)?

- I grows with fiber length: I(l=20) / I(l=10) = {r20:.2f} (paper 2.3), I(l=5) / I(l=10) =
  {r5:.2f} (paper 0.55).
- I does not depend on the count: I = {counts[0]:.0f}, {counts[1]:.0f}, {counts[2]:.0f}
  for 2048, 1024, 512 fibers (paper 31, 31, 32). I is a maximum over fibers, so it creeps
  up with the count as the tail of the distribution is sampled further.
- t2 grows with the count: t2 = {t2s[0]:.3f}, {t2s[1]:.3f}, {t2s[2]:.3f} ms for 2048, 1024,
  512 fibers (paper 0.840, 0.444, 0.209 s).
- The one-way-curved crimp (t2b) needs the most rounds: I by crimp t2a / t2b / t2c / t2d,
  bunny {fmt(bunny_I)}, dragon {fmt(dragon_I)} (paper: bunny 35 / 54 / 37 / 31, dragon
  28 / 37 / 27 / 30).

Times on this shared 2-core machine are noisy (other jobs ran beside this one); the round
counts and containment are exact for the seeds. The paper-setting fibers that cannot fit
stay where they stop (its rule), which is what the lower containment of that column
counts; the default re-places them.
"""
    write_section(
        "paper", "The paper's tables reproduced", body, "python benchmarks/bench_paper.py"
    )


if __name__ == "__main__":
    main()
