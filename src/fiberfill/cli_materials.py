"""Materials commands and options: ``fiberfill stats AGG.npz``, voxel outputs, density.

Parsing and printing only; the numbers come from ``stats.stats``.
"""

from __future__ import annotations

import json
import sys

from ._util import FiberfillError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "stats",
        help="orientation, crimp, lengths, contacts, local fill, depth and porosity of an "
        "aggregate",
        description="Describe a saved aggregate as a fibrous material: the orientation tensor "
        "of its segments, the crimp as measured against each kind's preset, fiber lengths, "
        "contacts per fiber (coordination number), the local fill fraction on a grid, the "
        "depth below the surface and the porosity of the shape.",
    )
    p.add_argument("file", help="aggregate (.npz)")
    p.add_argument("--json", action="store_true", help="print everything as JSON")
    p.add_argument("--plot", metavar="PNG", help="draw the statistics (.png/.jpg/.svg/.pdf)")
    p.add_argument(
        "--contact-gap",
        type=float,
        metavar="G",
        help="surfaces closer than G touch (default: a tenth of the mean radius + the fill's "
        "--gap)",
    )
    p.add_argument("--cells", type=int, default=16, help="fill grid cells on the longest side")
    p.add_argument("--probes", type=int, default=200_000, help="random points for the porosity")
    p.add_argument("--seed", type=int, default=0, help="seed of the probes (0)")
    p.set_defaults(func=run)


def _line(label, value):
    return f"{label:<28} {value}"


def run(args) -> int:
    from . import io
    from .stats import stats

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
    s = stats(agg, contact_gap=args.contact_gap, cells=args.cells, probes=args.probes,
              rng=args.seed)  # fmt: skip
    if args.plot:
        from .render.material_plots import plot_stats

        plot_stats(agg, s, args.plot, title=args.file)
    if args.json:
        print(json.dumps(s))
        return 0
    out = sys.stdout
    ev = s["orientation"]["eigenvalues"]
    print(f"{args.file}: {s['fibers']} fibers, {s['segments']} segments", file=out)
    print(_line("orientation eigenvalues", " ".join(f"{v:.3f}" for v in ev)), file=out)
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
    c = s["contacts"]
    print(_line("coordination number", f"{c['coordination_number']:.3f} (gap {c['gap']:.3g}, "
                f"{c['pairs']} touching pairs)"), file=out)  # fmt: skip
    if s["fill_grid"]:
        g = s["fill_grid"]
        print(_line("local fill fraction", f"mean {100 * g['mean']:.3f} %, std "
                    f"{100 * g['std']:.3f} % (CV {g['cv']:.3f}) over {g['cells_inside']} cells "
                    f"of {g['cell']:.3g}"), file=out)  # fmt: skip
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
    if args.plot:
        print(f"wrote {args.plot}", file=out)
    return 0


# --- voxel outputs (-o NAME.tif / NAME.npy), shared by fill and convert ------------------


def add_voxel_options(g) -> None:
    g.add_argument(
        "--voxel-size",
        type=float,
        metavar="H",
        help=".npy/.tif voxel images: voxel edge in shape units (default: a fifth of the "
        "smallest fiber radius)",
    )
    g.add_argument(
        "--voxel-shape",
        action="store_true",
        help=".npy/.tif voxel images: label the shape's inside 2 (fibers 1, outside 0)",
    )


def voxel_options(args, shape) -> dict:
    """Writer options of a voxel output from the command line."""
    return {"voxel_size": args.voxel_size, "shape": shape if args.voxel_shape else None}


def check_voxel_outputs(outputs, args, lo, hi, radii) -> None:
    """Refuse, before any work, a voxel output that would not fit in memory.

    ``lo, hi``: the box the image will cover (the shape's box for a fill: its fibers stay
    inside); ``radii``: the fibers' radii.
    """
    from pathlib import Path

    from . import io
    from .voxel import voxel_plan

    if not any(Path(o).suffix.lower() in io.VOXEL_SUFFIXES for o in outputs):
        if args.voxel_size is not None or args.voxel_shape:
            raise FiberfillError(
                "--voxel-size and --voxel-shape apply to .npy and .tif outputs; none was given"
            )
        return
    if getattr(args, "part_recipes", None):  # fill: the parts' recipes set the radii
        from .mixture import load_recipe

        names = [r.strip() for r in args.part_recipes.split(",") if r.strip()]
        radii = [k.radius for n in names for k in load_recipe(n).kinds]
    voxel_plan(lo, hi, radii, args.voxel_size, with_shape=args.voxel_shape)


# --- density that varies in space (fill) -------------------------------------------------


def add_density_options(fill) -> None:
    g = fill.add_argument_group("density in space (beyond the paper: uniform by default)")
    x = g.add_mutually_exclusive_group()
    x.add_argument(
        "--profile",
        metavar="D:W,...",
        help='relative density by depth below the surface, piecewise linear: "0:0.2,5:1" '
        "is a fluffy shell over a dense core (depths in shape units)",
    )
    x.add_argument(
        "--density-volume",
        metavar="FILE",
        help="relative density from a 3D volume: .npy with FILE.json of bounds "
        '({"bounds": [[x0,y0,z0],[x1,y1,z1]]}), or a 3D .tif (bounds: its .json or the '
        "shape's box)",
    )
    g.add_argument(
        "--part-recipes",
        metavar="R1,R2,...",
        help="a mesh of several closed parts: fill each with its own recipe (names or TOML "
        "files), largest part first",
    )
    g.add_argument(
        "--profile-plot",
        metavar="PNG",
        help="with --profile: plot the density by depth reached against the one asked",
    )


def density_field(args, shape):
    """The density field the options ask for (None: the paper's uniform placement)."""
    from .density import DepthProfile, load_density_volume

    if args.profile is not None:
        return DepthProfile.parse(args.profile)
    if args.density_volume is not None:
        return load_density_volume(args.density_volume, shape=shape)
    return None


def check_density_options(args) -> None:
    """Option checks of the density group, before any work."""
    if args.part_recipes:
        given = [o for o, v in (("--recipe", args.recipe), ("--crimp", args.crimp),
                                ("--phi", args.phi), ("--theta", args.theta),
                                ("--length", args.length), ("--radius", args.radius))
                 if v is not None]  # fmt: skip
        if given:
            raise FiberfillError(
                f"--part-recipes sets the fiber kinds of every part; drop {', '.join(given)}"
            )
    if args.profile_plot is None:
        return
    if args.profile is None:
        raise FiberfillError("--profile-plot applies to --profile; give --profile too")
    from pathlib import Path

    suffix = Path(args.profile_plot).suffix.lower()
    if suffix not in (".png", ".jpg", ".jpeg", ".svg", ".pdf"):
        raise FiberfillError(
            f"--profile-plot {args.profile_plot!r} must end in .png, .jpg, .svg or .pdf"
        )
    folder = Path(args.profile_plot).parent
    if str(folder) and not folder.is_dir():
        raise FiberfillError(f"output folder {str(folder)!r} does not exist; create it first")


def report_profile(agg, shape, args, out) -> None:
    """After a fill with --profile: the largest miss, and the plot if asked."""
    from .stats import depth_profile

    d = depth_profile(agg, shape=shape)
    err = d.get("centres_profile_error")
    if not (args.quiet or args.json) and err is not None:
        print(
            f"profile: middle vertices within {err:.3f} of the asked relative density below "
            f"depth {d['profile_compared_from_depth']:.3g}",
            file=out,
        )
    if args.profile_plot:
        from .render.material_plots import plot_profile

        plot_profile(d, args.profile_plot, title=f"--profile {args.profile}")
        if not (args.quiet or args.json):
            print(f"wrote {args.profile_plot}", file=out)


def parts_fill(args, shape, fill):
    """``fill``, or with --part-recipes a function of the same call that fills each closed
    part of the mesh with its own recipe (``parts.fill_parts``)."""
    if not args.part_recipes:
        return fill
    from .mixture import load_recipe
    from .parts import fill_parts, mesh_parts
    from .shapes import Mesh

    if not isinstance(shape, Mesh):
        raise FiberfillError("--part-recipes needs a mesh of several closed parts")
    recipes = [load_recipe(r.strip()) for r in args.part_recipes.split(",") if r.strip()]
    parts = mesh_parts(shape)
    if len(recipes) != len(parts):
        raise FiberfillError(
            f"the mesh has {len(parts)} closed parts; --part-recipes gives {len(recipes)} "
            "recipes (one per part, largest first)"
        )

    def run(shape, count, *, fill_fraction=None, density=None, rng=None, kinds=None,
            crimp=None, length=None, n_vertices=None, radius=None, **options):  # fmt: skip
        whole = count if fill_fraction is None and density is None else None
        return fill_parts(shape, recipes, count=whole, fill_fraction=fill_fraction,
                          density=density, rng=rng, **options)  # fmt: skip

    return run
