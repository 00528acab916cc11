"""Orientation distributions (issue 24): the tensor asked against the one reached, in a box
and in the bunny, rigid and with ``--no-overlap``, and what the bunny's ears do.

Each fill: 2048 fibers, t2d, l = 10 (box: the built-in 50 x 36 x 28; bunny: the holed
Stanford bunny scaled to 50), seed 1. The reached tensor is that of the fibers' axes
(``orientation.fiber_axes``, weighed by length), as ``fiber stats`` prints it. The ears
are the fibers whose middle vertex lies in the top quarter of the bunny's height. Writes
``benchmarks/results/orientation.md``.

Usage::

    python benchmarks/bench_orientation.py
    python benchmarks/bench_orientation.py --count 500 --modes planar beta:0.3
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import mesh, table, write_section

import fiberfill as ff
from fiberfill.beyond.orientation import axis_tensor, fiber_axes

MODES = ["isotropic", "planar", "axis:z:20", "beta:0.3", "beta:3", "tensor:0.6,0.3,0.1,0.1,0,0"]


def _middles(agg):
    return agg.points[np.cumsum(agg.counts) - agg.counts + agg.counts // 2]


def _row(name, mode, agg, iso, ears):
    s = agg.params.get("orientation_asked")
    asked = np.eye(3) / 3 if s is None else np.asarray(s)
    axes = fiber_axes(agg.points, agg.counts)
    reached = axis_tensor(axes, agg.lengths)
    m = agg.measures
    row = [name, mode, "yes" if "contact" in agg.params else "no",
           " ".join(f"{v:.3f}" for v in reached[[0, 1, 2, 0], [0, 1, 2, 1]]),
           f"{np.abs(reached - asked).max():.3f}", m["replaced"], m["dropped"],
           f"{m['fill_seconds']:.2f}", f"{m['fill_seconds'] / iso:.2f}"]  # fmt: skip
    if ears is not None:
        top = _middles(agg)[:, ears[0]] > ears[1]
        ear = axis_tensor(axes[top], agg.lengths[top])
        row += [int(top.sum()), f"{np.abs(ear - asked).max():.3f}"]
    else:
        row += ["", ""]
    return row


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=2048)
    ap.add_argument("--modes", nargs="+", default=MODES)
    a = ap.parse_args()
    bunny = ff.load_mesh(mesh("stanford-bunny.ply"), scale_to=50)
    lo, hi = (np.asarray(b) for b in bunny.bounds)
    up = 1  # the bunny's ears point along +y
    shapes = [("box", ff.builtin("box"), None, 0.1),
              ("bunny", bunny, (up, hi[up] - 0.25 * (hi[up] - lo[up])), 0.05)]  # fmt: skip
    rows = []
    for name, shape, ears, radius in shapes:
        grid = ff.sdf_grid(shape, resolution=128, max_fiber_length=10.0)
        for no_overlap in (False, True):
            iso = None
            for mode in a.modes:
                agg = ff.fill(shape, a.count, crimp="t2d", length=10, radius=radius, grid=grid,
                              orientation=mode, no_overlap=no_overlap, rng=1,
                              measures="none")  # fmt: skip
                iso = iso or agg.measures["fill_seconds"]
                rows.append(_row(name, mode, agg, iso, ears))
                print(rows[-1], flush=True)
    body = (
        f"{a.count} fibers, t2d, l = 10, r = 0.1 (box) or 0.05 (bunny), seed 1, grid 128. "
        "`reached` is the fibers' axis tensor (A11 A22 A33 A12), `|A - asked|` its largest "
        "difference from the tensor the mode asks for (isotropic: I/3, which the paper's "
        "free rotations do not keep exactly); `time / iso` the fill (fit, re-placement, "
        "contact pass) against the isotropic fill of the same shape and contact setting. "
        "Ears: the fibers whose middle vertex lies in the top quarter of the bunny's height, "
        "and their own tensor's largest difference from the ask.\n\n"
    )
    body += table(["shape", "orientation", "no overlap", "reached", "abs(A - asked)",
                   "re-placed", "dropped", "fill (s)", "time / iso", "ear fibers",
                   "ears abs(A - asked)"], rows)  # fmt: skip
    write_section("orientation", "Orientation distributions: asked against reached (issue 24)",
                  body, "python benchmarks/bench_orientation.py")  # fmt: skip


if __name__ == "__main__":
    main()
