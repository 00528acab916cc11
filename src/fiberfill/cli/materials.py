"""Materials commands and options: ``fiberfill stats AGG.npz``, voxel outputs, density.

Parsing and printing only; the numbers come from ``stats.stats``.
"""

from __future__ import annotations

import sys

import numpy as np

from .. import settings
from .._util import FiberfillError, json_text


def add_parser(sub) -> None:
    p = sub.add_parser(
        "stats",
        help="orientation, crimp, lengths, radii, contacts, local fill, depth and porosity of "
        "an aggregate",
        description="Describe a saved aggregate as a fibrous material: the orientation tensor "
        "of its segments, the crimp as measured against each kind's preset, fiber lengths and "
        "radii against each kind's distribution (Kolmogorov-Smirnov distance), "
        "contacts per fiber (coordination number), the local fill fraction on a grid, the "
        "depth below the surface and the porosity of the shape.",
    )
    settings.add_arguments(p, "stats")
    p.set_defaults(func=run)


def _line(label, value):
    return f"{label:<28} {value}"


def _size_line(d) -> str:
    """One kind's sizes against the distribution asked, in a line."""
    if not d["n"]:
        return "no fibers"
    got = f"mean {d['mean']:.4g}, std {d['std']:.3g}, [{d['min']:.4g}, {d['max']:.4g}]"
    if d["asked"] is None:
        return f"{got} (the distribution asked is not recorded)"
    asked = d["asked_text"] or d["asked"]["kind"]
    return f"{got}; asked {asked} (mean {d['asked_mean']:.4g}): KS distance {d['ks']:.4f}"


def run(args) -> int:
    from .. import io
    from ..beyond.size_stats import size_distributions
    from ..beyond.stats import stats

    if args.plot:
        from pathlib import Path

        suffix = Path(args.plot).suffix.lower()
        if suffix not in (".png", ".jpg", ".jpeg", ".svg", ".pdf"):
            raise FiberfillError(f"--plot {args.plot!r} must end in .png, .jpg, .svg or .pdf")
        if str(Path(args.plot).parent) and not Path(args.plot).parent.is_dir():
            raise FiberfillError(
                f"output folder {str(Path(args.plot).parent)!r} does not exist; create it first"
            )
    agg = io.read(args.file)
    given = {"cells": args.cells, "probes": args.probes, "rng": args.seed}
    given = {k: v for k, v in given.items() if v is not None}  # the rest: the library's
    s = stats(agg, contact_gap=args.contact_gap, **given)
    s["sizes"] = size_distributions(agg)
    if args.plot:
        from ..render.material_plots import plot_stats

        plot_stats(agg, s, args.plot, title=args.file)
    if args.json:
        print(json_text(s))
        return 0
    _print_stats(args.file, s, sys.stdout)
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def _print_stats(name, s, out) -> None:
    """``fiberfill stats``' table of ``s`` (``stats.stats`` with ``sizes``)."""
    ev = s["orientation"]["eigenvalues"]
    print(f"{name}: {s['fibers']} fibers, {s['segments']} segments", file=out)
    print(_line("orientation eigenvalues", " ".join(f"{v:.3f}" for v in ev)), file=out)
    _print_axes(s["axes"], out)
    for e in s["crimp"]:
        b, t = e["bend_deg"], e["twist_deg"]
        rng_b = e.get("bend_range_deg")
        rng_t = e.get("twist_range_deg")
        bend = f"mean {b['mean']:.2f} in [{b['min']:.2f}, {b['max']:.2f}]"
        if rng_b:
            bend += f" (preset [{rng_b[0]:g}, {rng_b[1]:g}]: {100 * e['bend_in_range']:.1f} % in)"
        print(_line(f"{e['kind']}: bend (deg)", bend), file=out)
        if t["n"]:
            tw = f"mean {t['mean']:.2f} in [{t['min']:.2f}, {t['max']:.2f}]"
            if rng_t and e.get("twist_in_range") is not None:
                tw += f" (preset [{rng_t[0]:g}, {rng_t[1]:g}]"
                tw += " mod 180" if e["twist_period_deg"] == 180 else ""
                tw += f": {100 * e['twist_in_range']:.1f} % in)"
            print(_line(f"{e['kind']}: twist (deg)", tw), file=out)
        st = e["straightness"]
        print(_line(f"{e['kind']}: end-to-end/contour", f"{st['mean']:.3f} ± {st['std']:.3f}"),
              file=out)  # fmt: skip
    ln = s["length"]
    print(_line("length", f"mean {ln['mean']:.4g}, std {ln['std']:.3g}, "
                f"[{ln['min']:.4g}, {ln['max']:.4g}]"), file=out)  # fmt: skip
    for e in s["sizes"]:
        for key in ("length", "radius"):
            print(_line(f"{e['kind']}: {key}", _size_line(e[key])), file=out)
    c = s["contacts"]
    print(_line("coordination number", f"{c['coordination_number']:.3f} (gap {c['gap']:.3g}, "
                f"{c['pairs']} touching pairs)"), file=out)  # fmt: skip
    if s["deformation"]:
        d = s["deformation"]
        beyond = d.get("flex_bend_excess_deg")  # absent from fills saved before it was kept
        print(_line("flex: bend change (deg)", f"largest {d['flex_bend_max_deg']:.2f}, mean per "
                    f"fiber {d['flex_bend_mean_deg']:.2f}"
                    + ("" if beyond is None else f", beyond the allowance {beyond:.2f}")),
              file=out)  # fmt: skip
        print(_line("flex: stretch, energy", f"largest stretch {d['flex_stretch_max']:.2e}, "
                    f"mean elastic energy {d['flex_energy_mean']:.4g}"), file=out)  # fmt: skip
    if s["fill_grid"]:
        g = s["fill_grid"]
        if g["mean"] is None:  # no cell wholly inside the shape
            text = f"no cell of {g['cell']:.3g} lies wholly inside the shape (try more --cells)"
        else:  # CV: none where every inner cell is empty (fibers settled along the walls)
            cv = "-" if g["cv"] is None else f"{g['cv']:.3f}"
            text = (f"mean {100 * g['mean']:.3f} %, std {100 * g['std']:.3f} % (CV {cv}) over "
                    f"{g['cells_inside']} cells of {g['cell']:.3g}")  # fmt: skip
        print(_line("local fill fraction", text), file=out)
    if s["depth"]:
        d = s["depth"]
        print(_line("mean depth", f"{d['vertices_mean']:.3g} (uniform fill "
                    f"{d['uniform_mean']:.3g})"), file=out)  # fmt: skip
        if "centres_profile_error" in d:
            print(_line("profile: largest miss", f"{d['centres_profile_error']:.3f} (relative "
                        "density of middle vertices)"), file=out)  # fmt: skip
    if s["porosity"]:
        p = s["porosity"]
        print(_line("porosity", f"{100 * p['porosity']:.3f} % ± {100 * p['stderr']:.3f} "
                    f"(nominal {100 * p['porosity_nominal']:.3f} %)"), file=out)  # fmt: skip
    else:
        print(_line("shape", f"not found: {s['shape_note']}"), file=out)


def _print_axes(axes, out) -> None:
    """The fibers' axis tensor beside the one ``--orientation`` asked for."""

    def comps(t):
        t = np.asarray(t)
        return " ".join(f"{t[i, j]:.3f}" for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2),
                                                       (1, 2)))  # fmt: skip

    print(_line("fiber axes A11..A23", comps(axes["tensor"])), file=out)
    asked = axes["asked"]
    how = ", ".join(axes["modes"])
    if asked is None:
        why = ("set by where the fibers are" if {"field", "surface"} & {m.split(":")[0]
               for m in axes["modes"]} else "not recorded in this file")  # fmt: skip
        print(_line("  asked", f"{how}: {why}"), file=out)
    else:
        print(_line("  asked", f"{comps(asked)} ({how}; largest difference "
                    f"{axes['max_difference']:.3f})"), file=out)  # fmt: skip
