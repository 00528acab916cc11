"""Denser packing without overlap (issue 14): the packing ladder and the box case, before
and after, on one machine, alternating, with porespy's overlapping voxel cylinders beside.

Writes ``benchmarks/results/packing.md``. Each fill runs in its own process; ``--before
SRC`` names the ``src`` folder of an older checkout, run with ``PYTHONPATH=SRC``, one rung
of it before the same rung of this checkout.

    .venv/bin/python benchmarks/bench_packing.py --before /tmp/old/src
    .venv/bin/python benchmarks/bench_packing.py --quick     # one rung a radius
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from _common import load_average, machine

ROOT = Path(__file__).resolve().parents[1]
BUNNY = ROOT.parent / "shared" / "meshes" / "stanford-bunny.ply"
GRID = Path("/tmp/fiberfill_bench_bunny128.npz")

#: Rungs per radius: the old ladder's doublings, then half the rod packing bound
#: (5.4 / (l / 2r), Philipse 1996) and above; each version stops at its first failed rung.
RUNGS = {
    0.05: [0.01, 0.02, 0.027, 0.032],
    0.1: [0.02, 0.04, 0.054, 0.064],
    0.2: [0.04, 0.08, 0.108, 0.128, 0.16],
}
#: Box rungs (straight fibers, l = 25) per radius.
BOX_RUNGS = {0.2: [0.03, 0.04, 0.045, 0.05], 0.5: [0.05, 0.1, 0.15]}

NOTES = [
    "### Notes",
    "",
    "- What changed: where the pass of issue 7 (greedy 12-move rounds, then random",
    "  re-placements) leaves fibers overlapping, a collective rigid relaxation follows:",
    "  every fiber at once takes the least-squares rigid step that opens its contacts",
    "  (docs/contact.md). Fibers stay rigid (rotations applied exactly) and inside (the",
    "  fit's margin by the grid, with the same measure as before). Fibers it cannot free",
    "  are shed: the most overlapping eighth dropped, the rest relaxed, again.",
    "- Ladder: every rung asked was reached, up to 59 % of the rod packing bound at all",
    "  three radii (3.2 %, 6.4 %, 12.8 %), so those are lower bounds; at r = 0.2 the",
    "  next rung (16 %) kept 11.2 %. That ladder ran before shedding was added (it only",
    "  acts on rungs not reached); the 16 % rung alone, after, with it: 2713 fibers,",
    "  13.64 % (63 % of the bound), 468 dropped, none overlapping, all inside, 142 s at",
    "  load 3.6 (16:12 UTC, the worker of this script). The older pass reached 2.67 %,",
    "  3.99 % and 7.40 %",
    "  (its best rung at r = 0.05 is 2.7 % asked, 103 fibers dropped). The dense rungs",
    "  take minutes: a relaxation step costs about a round of moves and they need a few",
    "  hundred (r = 0.05 at 3.2 %: 10,180 fibers, about 5 minutes on this busy machine).",
    "- Low rungs: where the first pass frees every fiber (r = 0.05 at 1 %) the fill is",
    "  bit for bit the older one (checked by hash). Where it leaves a few (r = 0.1",
    "  at 2 %, r = 0.2 at 4 %), the relaxation frees them where they are instead of",
    "  re-placing them at random: the same count, none dropped, all inside, a different",
    "  aggregate.",
    "- Box: straight fibers of length 25 in a box whose shortest side is 28. At r = 0.2",
    "  the relaxation holds 4 % (the older pass 3 %); the issue's 5 % is not reached:",
    "  shedding (drop the most overlapping eighth, relax, again) keeps about 3.9 %",
    "  (older 2.3 %; 2.5 % in the first version of this change, which dropped the",
    "  leftovers at once). At r = 0.5 it holds 10 % (older 5 %), and of 15 % keeps",
    "  10.5 % (older 4.5 %). Orientations stay near",
    "  isotropic (eigenvalues about 0.37, 0.33, 0.30); nothing aligns the fibers.",
    "- porespy's cylinders overlap freely, so they reach any solid fraction at once; they",
    "  are voxels, not fibers, and their length is set by the image.",
    "",
]

WORKER = """
import json, sys, time
import numpy as np
sys.path.insert(0, {bench!r})
import fiberfill as ff
from fiberfill.fit import FitParams
task = json.loads(sys.argv[1])
if task["case"] == "bunny":
    from bench_contact import bunny_grid
    from pathlib import Path
    shape, grid = bunny_grid(Path(task["grid"]))
    kw = dict(length=10.0, grid=grid)
else:
    shape = ff.builtin("box")
    grid = ff.sdf_grid(shape, resolution=128, max_fiber_length=25.0)
    kw = dict(length=25.0, crimp="t1a", grid=grid)
# Load the compiled kernels outside the timing.
ff.fill(ff.Sphere(radius=6.0), 40, length=6.0, radius=0.15, no_overlap=True, rng=0,
        resolution=16, measures="none")
t0 = time.perf_counter()
# The ladder as before (2 re-placement tries); the box as the command line (the default 8).
fit = FitParams(replace_tries=2) if task["case"] == "bunny" else FitParams()
agg = ff.fill(shape, radius=task["radius"], rng=1, measures="none", no_overlap=True,
              fill_fraction=task["fraction"], fit_params=fit, **kw)
dt = time.perf_counter() - t0
m = agg.measures
# Inside: every vertex's grid distance below -r (the fit's margin), and the exact one.
sdf = grid.sample(agg.points)
off = np.concatenate([[0], np.cumsum(agg.counts)])
worst = np.maximum.reduceat(sdf, off[:-1])
out = dict(kept=agg.n_fibers, reached=m["volume_fraction"], seconds=dt,
           short=bool(m["fill_fraction_short"]), dropped=m["contact_dropped"],
           overlapping=m["overlapping_fibers"], clearance=m["contact_min_clearance"],
           inside=float(np.mean(worst <= -agg.radii + 1e-9)))
if task["case"] == "box":
    s = ff.stats(agg, shape=shape, probes=20000)
    out["eig"] = [float(x) for x in s["orientation"]["eigenvalues"]]
print("RESULT " + json.dumps(out))
"""


def run(task, src=None):
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = str(src)
    code = WORKER.format(bench=str(ROOT / "benchmarks"))
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", code, json.dumps(task)], env=env,
                       capture_output=True, text=True)  # fmt: skip
    line = next((ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")), None)
    if line is None:
        raise SystemExit(f"worker failed ({time.perf_counter() - t0:.0f} s):\n{p.stderr[-3000:]}")
    return json.loads(line[7:])


def row(version, task, res, grid_volume=None):
    r = task["radius"]
    bound = 5.4 / ((10.0 if task["case"] == "bunny" else 25.0) / (2 * r))
    asked = task["fraction"]
    return (
        f"| {r:g} | {version} | {100 * asked:.1f} % | {res['kept']} | "
        f"{100 * res['reached']:.2f} % | {100 * res['reached'] / bound:.0f} % | "
        f"{'no' if res['short'] else 'yes'} | {res['dropped']} | {res['overlapping']} | "
        f"{100 * res['inside']:.1f} % | {res['seconds']:.1f} | {load_average().split(',')[0]} |"
    )


HEAD = [
    "| radius | version | asked | kept | reached | of the bound | reached asked | dropped "
    "| overlapping | inside | time (s) | load |",
    "|---|---|---|---|---|---|---|---|---|---|---|---|",
]


def porespy_row(r_vox, porosity=0.95, size=200):
    import porespy as ps

    t0 = time.perf_counter()
    im = ps.generators.cylinders(shape=[size] * 3, r=r_vox, porosity=porosity, seed=1)
    dt = time.perf_counter() - t0
    solid = 1.0 - float(im.mean())
    return f"| {size}^3 | {r_vox} | {100 * (1 - porosity):.0f} % | {100 * solid:.2f} % | {dt:.1f} |"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path, help="src folder of the older checkout")
    ap.add_argument("--before-label", default="before")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--skip-bunny", action="store_true")
    ap.add_argument("--skip-box", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "packing.md")
    args = ap.parse_args(argv)
    versions = [("after", None)]
    if args.before is not None:
        versions.insert(0, (args.before_label, args.before))
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    command = "python benchmarks/bench_packing.py " + " ".join(sys.argv[1:])
    lines = [
        "## Denser packing without overlap (issue 14)",
        "",
        f"Machine: {machine()}; load average at start {load_average()}. "
        f"Run {started}: `{command}`.",
        "Shared machine: the load column is the 1-minute load average after each fill.",
        f"*{versions[0][0]}* is `PYTHONPATH=<older checkout>/src`, *after* this checkout;",
        "one fill per process, a rung of the older one just before the same rung of this.",
        "",
    ]
    if not args.skip_bunny:
        lines += [
            "### The packing ladder: bunny scaled to 50, crimp t2d, l = 10, seed 1",
            "",
            "`fill(..., no_overlap=True, fill_fraction=f, fit_params=FitParams(replace_tries=2))`,",
            "grid 128. Rungs: the old ladder's doublings, then half the random rod packing",
            "bound (5.4 / (l / 2r)) and above; each version stops at its first rung not",
            "reached. *inside*: fibers with every vertex at least r inside by the grid.",
            "",
            *HEAD,
        ]
        best = {}
        for radius, rungs in RUNGS.items():
            alive = {v for v, _ in versions}
            for f in rungs[:1] if args.quick else rungs:
                for version, src in versions:
                    if version not in alive:
                        continue
                    task = dict(case="bunny", radius=radius, fraction=f, grid=str(GRID))
                    res = run(task, src)
                    lines.append(row(version, task, res))
                    print(lines[-1], flush=True)
                    key = (version, radius)
                    best[key] = max(best.get(key, 0.0), res["reached"])
                    if res["short"]:
                        alive.discard(version)
                if not alive:
                    break
        lines += ["", "Largest reached:", ""]
        for version, _ in versions:
            lines.append(
                f"- {version}: "
                + "; ".join(
                    f"r = {r:g}: {100 * best.get((version, r), 0):.2f} % "
                    f"(half the bound {100 * 2.7 * 2 * r / 10:.1f} %)"
                    for r in RUNGS
                )
            )
        lines.append("")
    if args.skip_bunny and args.out.is_file():
        # Keep the ladder of the last full run (its own header says when it ran).
        text = args.out.read_text()
        a, b = text.find("### The packing ladder"), text.find("### Straight fibers")
        if a >= 0:
            ladder = text[a : b if b > a else len(text)].rstrip()
            lines += [ladder, ""]
            if "(The ladder above is from" not in ladder:
                old_head = next(ln for ln in text.splitlines() if ln.startswith("Machine:"))
                lines += [f"(The ladder above is from the earlier run: {old_head})", ""]
    if not args.skip_box:
        lines += [
            "### Straight fibers in a box: `fill builtin:box --crimp t1a --length 25 --fill "
            "0.05 --no-overlap`",
            "",
            "The built-in box (50 x 36 x 28), grid 128, seed 1, the command line's default",
            "misfit policy (re-place, 8 tries), the issue's 5 % and the",
            "fractions around it, every rung for both versions.",
            "*eigenvalues*: of the",
            "segments' orientation tensor (`fiberfill stats`; 1/3 each for isotropic fibers,",
            "(1, 0, 0) for fibers all along one axis).",
            "",
            "| radius | version | asked | kept | reached | dropped | overlapping | inside "
            "| eigenvalues | time (s) | load |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for radius, fractions in BOX_RUNGS.items():
            for f in fractions:
                for version, src in versions:
                    res = run(dict(case="box", radius=radius, fraction=f), src)
                    eig = ", ".join(f"{x:.2f}" for x in res["eig"])
                    lines.append(
                        f"| {radius:g} | {version} | {100 * f:g} % | {res['kept']} | "
                        f"{100 * res['reached']:.2f} % | {res['dropped']} | "
                        f"{res['overlapping']} | {100 * res['inside']:.1f} % | {eig} | "
                        f"{res['seconds']:.1f} | {load_average().split(',')[0]} |"
                    )
                    print(lines[-1], flush=True)
        lines += [
            "",
            "porespy's voxel cylinders (`porespy.generators.cylinders`, overlapping, seed 1)",
            "for the same 5 % solid:",
            "",
            "| image | cylinder radius (voxels) | solid asked | solid | time (s) |",
            "|---|---|---|---|---|",
        ]
        for r_vox in (2, 5):
            lines.append(porespy_row(r_vox))
            print(lines[-1], flush=True)
        lines.append("")
    lines += NOTES
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
