"""Flexible fibers (issue 23): the packing ladder, rigid against flexible, and a thin slab
(settling: ``bench_settle.py``). Writes ``benchmarks/results/flex.md``.

Packing: the holed bunny scaled to 50, t2d, l = 10, r = 0.1, ``--no-overlap`` rigid and
with ``--flex 1`` both ways: inserted one at a time (``FlexParams.insert``, the default)
and relaxed all at once (``insert=False``, the earlier default), at each asked fill
fraction (seed 1, grid 128); and the box at 8 % (t1a, l = 25, r = 0.2, seed 1). Each row
reports the fraction reached, the overlapping fibers left, the closest gap over 2r, the
fibers dropped, the largest stretch, the largest and the mean (over fibers) bend change,
what is left beyond the allowance, the outline and the evenness (surface coverage,
uniformity CV, depth KS: SPEC §7), and the seconds. Thin part: a slab 0.8 thick (40 x 40),
400 fibers t1j, l = 10, r = 0.1, misfits dropped: the share kept.

Usage::

    python benchmarks/bench_flex.py                       # 5 %, 8 % and 10 %
    python benchmarks/bench_flex.py --fractions 0.05 --together-up-to 0.05
"""

from __future__ import annotations

import argparse
import time

from _common import mesh, table, write_section

import fiberfill as ff
from fiberfill.beyond.contact import contact_state
from fiberfill.beyond.flex import FlexParams

#: The 10 % row, run by hand (it takes minutes): the same fill through the CLI.
MANUAL_10 = """

Earlier, with every fiber relaxed at once (before the insertion), run by hand (the same fill, `fiberfill fill ../shared/meshes/stanford-bunny.ply --scale-to 50 --crimp t2d --length 10 --radius 0.1 --fill 0.1 --no-overlap --flex 1 --seed 1`, with the relaxation then capped at 2000 steps): 10 % reached 0.09998 with 7,952 fibers, none overlapping, 1 dropped, in 531 s (flex 155 s, then the rigid contact pass 376 s). Rigid fibers alone stop near 5 % (issue 23: asking 8 % did not finish within 600 s). The issue's speed target (2048 flexible fibers in 5 s) is not met. With three rounds of lengths and wall a step, the largest stretch at 8 % was 1.5e-3, over the 0.1 % asked; five rounds (now) keep it under.

Earlier, relaxed at once: the box at 8 % (issue 23: `fiberfill fill builtin:box --crimp t1a --length 25 --radius 0.2 --fill 0.08 --no-overlap --flex 1 --seed 1`), rerun by hand at 9d0a00a (2026-12-25, load about 1.5): 5.01 % reached (803 fibers kept, 480 dropped by the contact pass after 1500 relaxation steps that did not converge), 86 s; the earlier figure was 4.97 % in 197 s. With `--flex-allowance 180` 4.97 % (485 dropped, 85 s), with `--flex 0.1` 4.89 % (499, 69 s), and with 5000 relaxation steps (through the API) 4.74 % (522, 131 s): neither the allowance, the stiffness nor more steps is what holds it below 8 %."""  # noqa: E501


#: The bend allowance held (--flex-allowance, default 45), before and after, run by hand.
ALLOWANCE = """

The bend allowance (`--flex-allowance`, default 45 degrees) held rather than only reported: main at f4c5974 (before) and this branch (after) ran this script back to back, after at load 2.5 to 2.0, before at 2.0 to 1.7 (an earlier before run at load 3.9 to 3.8 gave the same rows, slower). Packing: the same rows within noise (5 %: bend 17 both, 1151 relaxation steps both, flex 45.8 s after against 29.5 before, which a back-to-back pair of that fill alone at load 2.9 put at 40.3 against 44.8; 8 %: bend 45, 0.02 beyond, against 44; flex 71.0 s against 68.5; gap / 2r 1.003 against 1.006). Slab: 394 kept both, 13 degrees against 12. Noodles: before they folded flat (180 degrees from rest); now within 45 (0.10 beyond, the slack), stretch 2.1e-4 and 2.7e-4; kept 82 of 100 (before 80) and 159 of 200 (152); they pile higher, median y -10.5 and 95 % -4.9 for 100 (before -13.2 and -11.2), -8.9 and -1.1 for 200 (-12.4 and -9.0); flex 24.9 s against 24.3 and 61.7 against 61.7."""  # noqa: E501


def _packing(label, shape, grid, frac, flex, **fibers):
    t = time.perf_counter()
    agg = ff.fill(shape, fill_fraction=frac, rng=1, no_overlap=True, flex=flex, grid=grid,
                  measures="fast", **fibers)  # fmt: skip
    seconds = time.perf_counter() - t
    _, clear = contact_state(agg.points, agg.counts, agg.radii)
    m = agg.measures
    way = "rigid" if flex is None else ("flex 1, inserted" if flex.insert else "flex 1, at once")
    dropped = m["dropped"] + m.get("contact_dropped", 0) + m.get("flex_dropped", 0)
    return [label, f"{frac:g}", way, agg.n_fibers, f"{m['volume_fraction']:.4f}",
            m["overlapping_fibers"], f"{1 + clear.min() / (2 * agg.radii.min()):.3f}", dropped,
            f"{m.get('flex_stretch_max', 0):.1e}", f"{m.get('flex_bend_max_deg', 0):.0f}",
            f"{m.get('flex_bend_mean_deg', 0):.1f}", _beyond(m),
            f"{m['surface_coverage']:.3f}", f"{m['uniformity_cv']:.3f}", f"{m['depth_ks']:.3f}",
            f"{m.get('flex_seconds', 0):.1f}", f"{m.get('contact_seconds', 0):.1f}",
            f"{seconds:.1f}"]  # fmt: skip


def _beyond(m):
    """The largest bend beyond the allowance (45 degrees), "-" for rigid fibers."""
    return "-" if "flex_bend_excess_deg" not in m else f"{m['flex_bend_excess_deg']:.2f}"


def _slab():
    slab = ff.Box(half=(20.0, 20.0, 0.4))
    rows = []
    for flex in (None, 2.0):
        t = time.perf_counter()
        agg = ff.fill(slab, 400, crimp="t1j", length=10.0, radius=0.1, rng=5, flex=flex,
                      fit_params=ff.FitParams(misfit="drop"), measures="fast")  # fmt: skip
        rows.append(["rigid" if flex is None else f"flex {flex:g}", agg.n_fibers,
                     f"{agg.measures['surface_coverage']:.3f}",
                     f"{agg.measures.get('flex_bend_max_deg', 0):.0f}", _beyond(agg.measures),
                     f"{agg.measures.get('flex_stretch_max', 0):.1e}",
                     f"{time.perf_counter() - t:.1f}"])  # fmt: skip
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fractions", type=float, nargs="+", default=[0.05, 0.08, 0.1])
    ap.add_argument("--rigid-up-to", type=float, default=0.05,
                    help="rigid fills only up to this fraction (the bunny's rigid 8 %% did not "
                    "finish within 600 s, issue 23)")  # fmt: skip
    ap.add_argument("--together-up-to", type=float, default=0.08,
                    help="relax all at once only up to this fraction (the bunny's 10 %% took "
                    "531 s so)")  # fmt: skip
    a = ap.parse_args()
    bunny = ff.load_mesh(mesh("stanford-bunny.ply"), scale_to=50)
    grid = ff.sdf_grid(bunny, resolution=128, max_fiber_length=10.0)
    fibers = dict(crimp="t2d", length=10.0, radius=0.1)
    rows = []
    ways = (None, FlexParams(stiffness=1.0), FlexParams(stiffness=1.0, insert=False))
    for frac in a.fractions:
        for flex in ways:
            skip = ("rigid-up-to" if flex is None and frac > a.rigid_up_to else
                    "together-up-to" if flex is not None and not flex.insert
                    and frac > a.together_up_to else "")  # fmt: skip
            if skip:
                rows.append(["bunny", f"{frac:g}", "rigid" if flex is None else
                             "flex 1, at once", f"not run: beyond --{skip}"]
                            + [""] * 14)  # fmt: skip
                continue
            rows.append(_packing("bunny", bunny, grid, frac, flex, **fibers))
            print(rows[-1], flush=True)
    box = ff.builtin("box")
    for flex in ways[1:]:
        rows.append(_packing("box", box, None, 0.08, flex, crimp="t1a", length=25.0,
                             radius=0.2))  # fmt: skip
        print(rows[-1], flush=True)
    body = ("Packing without overlap, the bunny scaled to 50, t2d, l = 10, r = 0.1, seed 1, "
            "and the box (t1a, l = 25, r = 0.2). `gap / 2r`: the closest surface-to-surface "
            "distance over a diameter, plus 1 (1: touching; the issue asks >= 0.98)."
            "\n\n")  # fmt: skip
    body += table(["shape", "asked", "fibers are", "fibers", "reached", "overlapping",
                   "gap / 2r", "dropped", "stretch", "bend change (deg)", "mean bend (deg)",
                   "beyond 45 (deg)", "surface coverage", "uniformity CV", "depth KS",
                   "flex (s)", "contact (s)", "total (s)"], rows)  # fmt: skip
    body += MANUAL_10
    body += ("\n\nA thin part: a slab 0.8 thick (40 x 40), 400 fibers t1j, l = 10, "
             "r = 0.1, `--misfit drop`: the fibers kept and the outline (surface "
             "coverage).\n\n")  # fmt: skip
    body += table(["fibers are", "kept of 400", "surface coverage", "bend change (deg)",
                   "beyond 45 (deg)", "stretch", "total (s)"], _slab())  # fmt: skip
    body += (
        '\n\nSettling (`--settle`, noodles in the bowl): the section "Settling: the '
        'lay-down against relaxing every fiber at once" (`bench_settle.py`).'
    )
    body += ALLOWANCE
    write_section("flex", "Flexible fibers: packing and thin parts (issue 23)", body,
                  "python benchmarks/bench_flex.py")  # fmt: skip


if __name__ == "__main__":
    main()
