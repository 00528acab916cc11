"""The ``fiberfill`` command: argument parsing and printing only.

Every error from bad input prints one line, ``fiberfill: error: ...``, and exits with code 2.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import io as io_text
import json
import math
import os
import re
import sys
from pathlib import Path

from ._util import FiberfillError
from .units import DEFAULT_UNITS, UNITS, meters_per_unit

EPILOG_FILL = """\
examples:
  fiberfill fill                                   # 2048 swirl fibers in the built-in blob
  fiberfill fill builtin:spot -n 2048 --crimp t2d --length 8 -o spot.npz -o spot.obj
  fiberfill fill my-mesh.ply --scale-to 50 -o my-mesh.npz              # any triangle mesh
  fiberfill fill builtin:torus --phi 0 36 --theta 0 10.8 --length 5 15 -o torus.npz
  fiberfill fill builtin:sphere --no-overlap --radius 0.1 --fill 0.02   # touch, never cross
  fiberfill fill --recipe house-dust --fill 0.01 -o dust.npz             # a mixture

shapes: a mesh file (OBJ, PLY, STL, OFF, GLB) or builtin:NAME with NAME one of
blob (default), sphere, ellipsoid, box, torus, capsule, spot (Keenan Crane's cow, a
shipped public-domain mesh); each about 50 units across.
crimp: theta bends each joint (curvature), phi twists the bending plane (torsion);
`fiberfill presets` lists the paper's presets.
"""


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{value} must be > 0")
    return value


def _seed(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 0 <= value < 2**128:
        raise argparse.ArgumentTypeError(f"{value} must be in [0, 2^128)")
    return value


def _number(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (the usage is one ``--help`` away), and a
    negative number in any notation (``-1e6``, ``-.5``) is a value, not an option."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _formats_help() -> str:
    """The output formats, from the io registry (the one place they are listed)."""
    from . import io

    return ", ".join(sorted(io.WRITERS)) + (
        " (.xml: Mitsuba, also writes NAME_curves.txt; .npy/.tif: voxel images, also NAME.json)"
    )


def _default(cls, name):
    """The default of dataclass field ``name``: the library is the one home of defaults."""
    return cls.__dataclass_fields__[name].default


def option_defaults() -> dict:
    """What ``fill``'s options default to, read from the library (the parser's own
    defaults are None, so that "not given" reaches the library): for front-ends that show
    the value, such as the studio's panel."""
    from .contact import ContactParams
    from .crimp import FiberKind
    from .fit import FitParams
    from .pipeline import DEFAULT_COUNT
    from .sdf import DEFAULT_RESOLUTION

    kind = FiberKind()
    return {
        "count": DEFAULT_COUNT,
        "vertices": kind.n_vertices,
        "radius": kind.radius,
        "gap": _default(ContactParams, "gap"),
        "resolution": DEFAULT_RESOLUTION,
        "schedule": list(_default(FitParams, "schedule")),
        "max_moves": _default(FitParams, "max_moves"),
        "misfit": _default(FitParams, "misfit"),
    }


def _add_export_options(g) -> None:
    """Options of the writers (``io``), shared by ``fill`` and ``convert``."""
    g.add_argument(
        "--tubes",
        action="store_true",
        help="write .obj/.ply/.glb/.gltf as triangle meshes of thin cylinders, not lines",
    )
    g.add_argument(
        "--tube-sides",
        type=_positive_int,
        default=6,
        metavar="N",
        help="sides of each tube (6, at least 3)",
    )
    g.add_argument("--no-caps", action="store_true", help="leave the tube ends open")
    g.add_argument(
        "--with-shape", action="store_true", help="USD: add the shape's mesh as a second prim"
    )
    g.add_argument("--up-axis", choices=("Y", "Z"), default="Y", help="USD up axis (Y)")
    g.add_argument(
        "--units",
        choices=tuple(UNITS),
        help=f"the shape's length unit, written to USD's metersPerUnit, glTF's metres and "
        f"the Alembic transform's scale (default {DEFAULT_UNITS}: a 50-unit shape is 50 cm)",
    )
    g.add_argument(
        "--meters-per-unit",
        type=_number,
        metavar="M",
        help="the same as a number: metres per shape unit (--units cm is 0.01)",
    )
    from .cli_materials import add_voxel_options

    add_voxel_options(g)


def _check_outputs(outputs, args, *, inputs=(), images=()):
    """The output plan (``io._atomic``): every output checked before the work starts."""
    from . import io
    from .io._atomic import plan_outputs

    plan = plan_outputs(outputs, images=images, inputs=inputs)
    if args.tubes and not any(Path(o).suffix.lower() in io.TUBE_SUFFIXES for o in outputs):
        raise FiberfillError(
            "--tubes applies to .obj, .ply, .glb and .gltf outputs; none was given"
        )
    if args.tube_sides < 3:
        raise FiberfillError(f"--tube-sides is {args.tube_sides}; a tube needs at least 3")
    if args.units is not None and args.meters_per_unit is not None:
        raise FiberfillError("give either --units or --meters-per-unit, not both")
    if args.meters_per_unit is None:
        args.meters_per_unit = meters_per_unit(args.units or DEFAULT_UNITS)
    if not args.meters_per_unit > 0:
        raise FiberfillError(f"--meters-per-unit is {args.meters_per_unit:g}; it must be > 0")
    return plan


def _print_written(targets) -> None:
    for path in targets:
        print(f"wrote {path}")


def _export_options(out, args, shape=None) -> dict:
    """The writer options for output ``out`` from the command line."""
    from . import io

    suffix = Path(out).suffix.lower()
    opts = {}
    if args.tubes and suffix in io.TUBE_SUFFIXES:
        opts.update(tubes=True, sides=args.tube_sides, caps=not args.no_caps)
    if suffix in (".usda", ".usdc", ".usd"):
        opts.update(up_axis=args.up_axis, meters_per_unit=args.meters_per_unit)
        if args.with_shape:
            opts["shape"] = shape
    if suffix in (".glb", ".gltf", ".abc"):
        opts["meters_per_unit"] = args.meters_per_unit
    if suffix in io.VOXEL_SUFFIXES:
        from .cli_materials import voxel_options

        opts.update(voxel_options(args, shape))
    return opts


def _write(agg, out, args, shape) -> None:
    """Write one output; out of memory names the output and what made it large."""
    from . import io

    try:
        io.write(agg, out, **_export_options(out, args, shape))
    except MemoryError:
        tubes = " (--tubes makes vertices times --tube-sides)" if args.tubes else ""
        raise FiberfillError(
            f"out of memory while writing {out!r}: {agg.n_fibers} fibers, "
            f"{len(agg.points)} vertices{tubes}"
        ) from None


def _saved_shape(agg):
    """The shape an aggregate was filled in, rebuilt from its parameters (for --with-shape
    and --voxel-shape): ``stats.saved_shape``, the one rebuild."""
    from .stats import saved_shape

    try:
        return saved_shape(agg)
    except FiberfillError as exc:
        raise FiberfillError(f"--with-shape: {exc}") from None


def build_parser() -> argparse.ArgumentParser:
    from . import __version__
    from .crimp import FiberKind
    from .fit import MISFIT_POLICIES, FitParams
    from .measure import MEASURE_LEVELS
    from .pipeline import DEFAULT_COUNT
    from .sdf import DEFAULT_RESOLUTION, METHODS

    kind = FiberKind()
    schedule = " ".join(f"{v:g}" for v in _default(FitParams, "schedule"))

    parser = _Parser(
        prog="fiberfill",
        description="Fill a 3D shape with crimped short fibers (dust, lint, cotton, wool, hair), "
        "after Sakurai & Miyata's aggregate of staple fibers.",
    )
    parser.add_argument("--version", action="version", version=f"fiberfill {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    fill = sub.add_parser(
        "fill",
        help="fill a shape with fibers and write the aggregate",
        description="Generate crimped fibers, place them at random inside the shape, and move "
        "each one rigidly until it fits (the paper's 12-move search). Prints the fit measures.",
        epilog=EPILOG_FILL,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    fill.add_argument(
        "shape", nargs="?", default="builtin:blob", help="mesh file or builtin:NAME (default: blob)"
    )
    g = fill.add_argument_group("fibers")
    g.add_argument(
        "-n", "--count", type=_positive_int, help=f"number of fibers (default {DEFAULT_COUNT})"
    )
    g.add_argument(
        "--length",
        type=_number,
        nargs="+",
        metavar="L",
        help=f"fiber length, or MIN MAX for lengths drawn uniformly (default {kind.length.a:g})",
    )
    g.add_argument(
        "--crimp", default=None, help=f"crimp preset (default {kind.crimp.name}; see `presets`)"
    )
    g.add_argument("--phi", type=_number, nargs=2, metavar=("MIN", "MAX"), help="twist range, deg")
    g.add_argument(
        "--theta", type=_number, nargs=2, metavar=("MIN", "MAX"), help="bend range, degrees"
    )
    g.add_argument("--vertices", type=_positive_int, help=f"vertices per fiber ({kind.n_vertices})")
    g.add_argument(
        "--radius",
        type=_number,
        help=f"fiber radius for export, render and --no-overlap ({kind.radius:g})",
    )
    g.add_argument(
        "--recipe",
        help="a mixture of fiber kinds: a TOML recipe file or a shipped recipe name "
        "(see `fiberfill recipes`); replaces the crimp, length, vertex and radius options",
    )
    g = fill.add_argument_group("contact and count (beyond the paper)")
    g.add_argument(
        "--no-overlap",
        action="store_true",
        help="move fibers until no two are closer than the sum of their radii (+ --gap)",
    )
    g.add_argument("--gap", type=_number, help="extra clearance for --no-overlap (0)")
    g.add_argument(
        "--fill",
        type=_number,
        metavar="FRACTION",
        help="choose the count so that fiber volume (length x pi r^2) is this share of the "
        "shape's volume (replaces -n)",
    )
    g.add_argument(
        "--density", type=_number, metavar="N", help="choose the count: N fibers per unit volume"
    )
    g.add_argument(
        "--strict",
        action="store_true",
        help="exit with code 3, writing no output, when the --fill fraction cannot be "
        "reached without overlap",
    )
    g.add_argument(
        "--fuzz",
        type=_number,
        nargs=2,
        metavar=("SHARE", "DEPTH"),
        help="let this share of the fibers stick out of the surface by up to DEPTH",
    )
    g = fill.add_argument_group("shape and grid")
    g.add_argument("--scale-to", type=_number, help="rescale the mesh so its largest side is S")
    g.add_argument(
        "--resolution",
        type=_positive_int,
        help=f"grid cells on the longest side ({DEFAULT_RESOLUTION})",
    )
    g.add_argument(
        "--sdf",
        choices=METHODS,
        default=None,
        help="mesh signed distance: exact (default for meshes) or the paper's nearest-vertex "
        "formula (always used for point clouds)",
    )
    g.add_argument(
        "--no-cache",
        action="store_true",
        help="parse the mesh file and build its grid afresh; cache neither",
    )
    g = fill.add_argument_group("adjustment")
    g.add_argument("--step", type=_number, help="translation step (default: one fiber segment)")
    g.add_argument(
        "--rot-step", type=_number, help="rotation step in degrees (default: step / (l/2) rad)"
    )
    g.add_argument(
        "--schedule",
        type=_number,
        nargs="+",
        metavar="K",
        help=f"step multipliers, coarse to fine (default {schedule}; `--schedule 1` is the "
        "paper's single-step search)",
    )
    g.add_argument(
        "--max-moves",
        type=_positive_int,
        help=f"move cap per fiber ({_default(FitParams, 'max_moves')})",
    )
    g.add_argument("--margin", type=_number, help="inside margin (default: the fiber radius)")
    g.add_argument(
        "--misfit",
        choices=MISFIT_POLICIES,
        help="fibers that cannot fit: re-place them, keep them (paper) or drop them "
        f"(default {_default(FitParams, 'misfit')})",
    )
    g = fill.add_argument_group("output")
    g.add_argument(
        "-o",
        "--output",
        action="append",
        default=[],
        help="output file (repeatable); the suffix picks the format: "
        + _formats_help()
        + "; all are written, or none (an existing file stays as it was)",
    )
    g.add_argument("--preview", metavar="PNG", help="also draw a fast line preview (.png/.jpg)")
    g.add_argument("--preview-view", default="front", help="preview view (default front)")
    _add_export_options(g)
    g.add_argument("--seed", type=_seed, help="random seed (default: drawn and reported)")
    g.add_argument("--threads", type=_positive_int, help="worker threads (default: all cores)")
    g.add_argument(
        "--measures",
        choices=MEASURE_LEVELS,
        default=MEASURE_LEVELS[0],
        help="fast: sized to cost about what the fill does, with their errors (default); "
        "full: by exact distance on up to 262k vertices; none",
    )
    g.add_argument("--json", action="store_true", help="print the measures as JSON")
    g.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    from .cli_materials import add_density_options

    add_density_options(fill)
    fill.set_defaults(func=cmd_fill)

    presets = sub.add_parser("presets", help="list the crimp presets and their angles")
    presets.add_argument("--json", action="store_true")
    presets.add_argument("--plot", metavar="PNG", help="draw one fiber of each preset")
    presets.set_defaults(func=cmd_presets)

    recipes = sub.add_parser("recipes", help="list the shipped mixture recipes")
    recipes.add_argument("--json", action="store_true")
    recipes.set_defaults(func=cmd_recipes)
    render = sub.add_parser(
        "render",
        help="path-trace a saved aggregate with Mitsuba 3",
        description="Render the fibers as curves with their radius (hair BSDF per fiber "
        "kind) in a look: studio, floor, macro or flat (white, as before), from a camera "
        "that frames them; or a turntable of N frames (.gif/.mp4).",
    )
    render.add_argument("file", help="aggregate (.npz)")
    render.add_argument("-o", "--output", required=True, help="image (.png/.jpg) or video")
    render.add_argument(
        "--view",
        help="front, back, left, right, top, "
        "bottom, iso, or a direction x,y,z from the object to the camera",
    )
    render.add_argument("--up", default="y", choices=("x", "y", "z"), help="up axis (y)")
    render.add_argument("--width", type=_positive_int, default=800, help="pixels (800)")
    render.add_argument("--height", type=_positive_int, default=600, help="pixels (600)")
    render.add_argument("--samples", type=_positive_int, help="per pixel (the look's)")
    render.add_argument("--material", choices=("hair", "diffuse"))
    render.add_argument(
        "--color",
        type=_number,
        nargs=3,
        metavar=("R", "G", "B"),
        help="fiber colour, linear RGB in [0, 1]",
    )
    render.add_argument("--radius", type=_number, help="fiber radius (default: the aggregate's)")
    render.add_argument("--ghost", action="store_true", help="show the shape as a faint ghost")
    render.add_argument("--fov", type=_number, help="vertical field of view, deg (the look's)")
    render.add_argument(
        "--variant",
        default="auto",
        choices=("auto", "scalar_rgb", "llvm_ad_rgb"),
        help="Mitsuba variant (auto: LLVM where it works, else scalar)",
    )
    render.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    from . import _cli_render

    _cli_render.add_look_options(render, _number, _positive_int)
    render.set_defaults(func=_cli_render.cmd_render)

    cache = sub.add_parser(
        "cache",
        help="show or clear the signed distance grid cache",
        description="Mesh grids are cached under the user's cache folder "
        "(or $FIBERFILL_CACHE_DIR) so a second fill of the same mesh skips the build.",
    )
    cache.add_argument("action", choices=("clear", "info"), help="clear it, or show where it is")
    cache.set_defaults(func=cmd_cache)

    info = sub.add_parser("info", help="print the measures of a saved aggregate (.npz)")
    info.add_argument("file")
    info.add_argument("--json", action="store_true")
    info.add_argument("--plot", metavar="PNG", help="plot the convergence of the fill")
    info.set_defaults(func=cmd_info)

    convert = sub.add_parser(
        "convert",
        help="write a saved aggregate (.npz, .hair, .abc) in other formats",
        description="Read a saved aggregate and write it in the formats the output suffixes\n"
        "name: " + _formats_help() + ".",
        epilog="examples:\n  fiberfill convert bunny.npz bunny.usdc bunny.hair bunny.ply\n"
        "  fiberfill convert bunny.npz bunny-tubes.glb --tubes --tube-sides 8",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    convert.add_argument("input", help="aggregate file (.npz, .hair or .abc)")
    convert.add_argument("outputs", nargs="+", metavar="OUTPUT", help="output file(s)")
    _add_export_options(convert.add_argument_group("export"))
    convert.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    convert.set_defaults(func=cmd_convert)

    from . import cli_materials  # materials (issue 14): its own module
    from .batch import add_parser as add_batch_parser

    add_batch_parser(sub)
    cli_materials.add_parser(sub)
    from .studio import add_parser as add_studio_parser

    add_studio_parser(sub)
    return parser


_STAGES = {"grid": "signed distance", "fit": "fitting", "contact": "freeing overlaps"}


class _Progress:
    """tqdm bars on stderr for the grid, the fit and the contact pass, only when writing
    to a terminal."""

    def __init__(self, enabled):
        self.enabled = enabled
        self.bars = {}
        # The stage running now, to name it when memory runs out: the grid comes first,
        # then the fibers are made, then fitted (and freed of overlaps).
        self.stage = "grid"

    def __call__(self, stage, fraction):
        self.stage = "fibers" if stage == "grid" and fraction >= 1 else stage
        if not self.enabled:
            return
        from tqdm import tqdm

        bar = self.bars.get(stage)
        if bar is None:
            label = _STAGES.get(stage, stage)
            bar = self.bars[stage] = tqdm(total=100, desc=label, leave=False, unit="%")
        bar.update(max(0, round(100 * fraction) - bar.n))
        if fraction >= 1:
            bar.close()

    def close(self):
        for bar in self.bars.values():
            bar.close()


def _fmt(value):
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _print_measures(measures: dict, out=None):
    out = out or sys.stdout
    rows = [
        ("fibers", "fibers"),
        ("vertex containment", "vertex_containment"),
        ("fiber containment", "fiber_containment"),
        ("worst protrusion", "worst_protrusion"),
        ("  relative to length", "worst_protrusion_rel"),
        ("uniformity CV (uniform)", None),
        ("depth KS distance", "depth_ks"),
        ("surface coverage (uniform)", "surface_coverage"),
        ("volume fraction", "volume_fraction"),
        ("  asked for", "fill_fraction_target"),
        ("overlapping fibers", "overlapping_fibers"),
        ("contact rounds", "contact_rounds"),
        ("contact dropped", "contact_dropped"),
        ("contact (s)", "contact_seconds"),
        ("grid build (s)", "grid_seconds"),
        ("t1 placement (s)", "t1"),
        ("fit (s)", "fit_seconds"),
        ("re-placement time (s)", "replace_seconds"),
        ("t2 per round (s)", "t2"),
        ("I rounds", "I"),
        ("fibers adjusted", "adjusted"),
        ("re-placements", "replaced"),
        ("dropped", "dropped"),
        ("fill (s)", "fill_seconds"),
        ("measures (s)", "measure_seconds"),
        ("total (s)", "total_seconds"),
    ]
    width = max(len(r[0]) for r in rows)
    for label, key in rows:
        if key is None:
            cv, ref = measures.get("uniformity_cv"), measures.get("uniformity_cv_poisson")
            value = f"{_fmt(cv)} ({_fmt(ref)})"
        elif key == "surface_coverage" and key in measures:
            value = f"{_fmt(measures[key])} ({_fmt(measures.get('surface_coverage_uniform'))})"
        elif key not in measures:
            continue
        elif key == "grid_seconds" and measures.get("grid_cached"):
            label, value = "grid load (s)", f"{_fmt(measures[key])} (from the cache)"
        else:
            value = _fmt(measures[key])
            if key.endswith("containment") and isinstance(measures[key], int | float):
                value = f"{100 * measures[key]:.3f} %"
                if measures.get("distance_source") == "grid":
                    value += f" (by the grid, ±{measures['grid_error']:.2g})"
        print(f"{label:<{width}}  {value}", file=out)


def fill_kwargs(args, kinds=None) -> dict:
    """``pipeline.fill``'s keywords (all but the shape and progress) from parsed ``fill``
    options, checked: the one translation, shared by the CLI and the studio. Options not
    given stay None, so the library's defaults apply.

    ``kinds``: the recipe's fiber kinds, when one was given (loaded by the caller).
    """
    from .crimp import Crimp, Lengths, preset
    from .fit import FitParams

    if args.crimp and (args.phi or args.theta):
        raise FiberfillError("give either --crimp PRESET or --phi/--theta ranges, not both")
    if kinds is not None:
        given = [o for o, v in (("--crimp", args.crimp), ("--phi", args.phi),
                                ("--theta", args.theta), ("--length", args.length),
                                ("--radius", args.radius), ("--vertices", args.vertices))
                 if v is not None]  # fmt: skip
        if given:
            raise FiberfillError(
                f"--recipe sets the fiber kinds; drop {', '.join(given)} or the recipe"
            )
    counts_given = [o for o, v in (("-n", args.count), ("--fill", args.fill),
                                   ("--density", args.density)) if v is not None]  # fmt: skip
    if len(counts_given) > 1:
        raise FiberfillError(f"give one of -n, --fill, --density; got {' and '.join(counts_given)}")
    crimp = length = None
    if args.phi or args.theta:
        phi, theta = args.phi or (0.0, 0.0), args.theta or (0.0, 0.0)
        crimp = Crimp(phi[0], phi[1], theta[0], theta[1], name="custom")
    elif args.crimp:
        crimp = preset(args.crimp)
    if args.length is not None:
        if len(args.length) > 2:
            raise FiberfillError(
                f"--length takes 1 or 2 values (L or MIN MAX), got {len(args.length)}"
            )
        length = Lengths.of(args.length[0] if len(args.length) == 1 else tuple(args.length))
    given = {
        "step": args.step,
        "rot_step": None if args.rot_step is None else math.radians(args.rot_step),
        "max_moves": args.max_moves,
        "margin": args.margin,
        "misfit": args.misfit,
        "schedule": None if args.schedule is None else tuple(args.schedule),
    }
    return dict(
        count=args.count,
        crimp=crimp,
        length=length,
        n_vertices=args.vertices,
        radius=args.radius,
        kinds=kinds,
        fit_params=FitParams(**{k: v for k, v in given.items() if v is not None}),
        resolution=args.resolution,
        sdf_method=args.sdf,
        sdf_cache=not args.no_cache,
        rng=args.seed,
        no_overlap=args.no_overlap,
        gap=args.gap,
        fill_fraction=args.fill,
        density=args.density,
        fuzz=None if args.fuzz is None else tuple(args.fuzz),
        measures=args.measures,
    )


def cmd_fill(args) -> int:
    from .crimp import FiberKind
    from .pipeline import fill
    from .shapes import shape_from_spec

    kinds = None
    if args.recipe:
        from .mixture import load_recipe

        kinds = load_recipe(args.recipe).kinds
    options = fill_kwargs(args, kinds)  # checks the options against each other
    if args.strict and args.fill is None:
        raise FiberfillError("--strict applies to --fill; give --fill FRACTION too")
    from .cli_materials import check_density_options

    check_density_options(args)  # --profile, --density-volume, --part-recipes
    plan = _check_outputs(
        args.output,
        args,
        images=[args.preview, args.profile_plot],
        inputs=[_input_file(args.shape), args.recipe, args.density_volume],
    )
    if args.preview:
        from .camera import view_direction

        _check_image_path(args.preview)
        view_direction(args.preview_view)
    if args.threads:
        from . import _threads

        _threads.set_threads(args.threads)
    shape = shape_from_spec(args.shape, scale_to=args.scale_to, cache=not args.no_cache)
    from .cli_materials import check_voxel_outputs, density_field, parts_fill

    field = density_field(args, shape)
    fill = parts_fill(args, shape, fill)  # --part-recipes: a recipe per closed part
    radius = FiberKind().radius if args.radius is None else args.radius
    radii = [k.radius for k in kinds] if kinds else [radius]
    check_voxel_outputs(args.output, args, *shape.bounds, radii)
    progress = _Progress(sys.stderr.isatty() and not args.quiet and not args.json)
    try:
        agg = _fill_naming_memory(
            progress, fill, shape, progress=progress, density_field=field, **options
        )
    finally:
        progress.close()
    short = agg.measures.get("fill_fraction_short")
    if short:
        msg = (
            f"fill fraction {args.fill:g} not reached without overlap; the largest reached is "
            f"{agg.measures['volume_fraction']:.4g}"
        )
        if args.strict:
            print(f"fiberfill: error: {msg} (--strict: nothing written)", file=sys.stderr)
            return 3
    from .io._atomic import writing

    with writing(plan) as written:
        for out in args.output:
            _write(agg, out, args, shape)
        if args.preview:
            from .render import preview

            preview(agg, args.preview, view=args.preview_view)
        profile_report = io_text.StringIO()
        if args.profile is not None:
            from .cli_materials import report_profile

            report_profile(agg, shape, args, profile_report)
    targets = [str(t) for t in written.targets]
    if args.json:
        print(json.dumps({"measures": agg.measures, "params": agg.params, "outputs": targets}))
    elif not args.quiet:
        print(f"filled {shape.name} with {agg.n_fibers} fibers (seed {agg.params['seed']})")
        _print_measures(agg.measures)
        _print_written(targets)
    print(profile_report.getvalue(), end="")
    if short and not args.quiet and not args.json:
        print(f"note: {msg}")
    return 0


_OUT_OF_MEMORY = {
    "fibers": "making the fibers: -n (or --fill/--density) times --vertices is too large",
    "grid": "building the signed distance grid: lower --resolution, or make the fibers "
    "shorter (--length) or the shape larger (--scale-to)",
    "fit": "fitting the fibers: -n (or --fill/--density) times --vertices is too large",
    "contact": "freeing overlaps: too many fibers for --no-overlap; ask for fewer or thicker",
}


def _fill_naming_memory(stages, fill, /, *args, **kwargs):
    """``fill(*args, **kwargs)``, with an out-of-memory error that names the stage it hit
    (``stages.stage``, from the progress callback)."""
    try:
        return fill(*args, **kwargs)
    except MemoryError:
        stage = stages.stage
        raise FiberfillError(f"out of memory while {_OUT_OF_MEMORY.get(stage, stage)}") from None


def _input_file(spec):
    """``spec`` when it names a file (a mesh), None for ``builtin:NAME``."""
    return None if spec is None or spec.startswith("builtin:") else spec


def cmd_recipes(args) -> int:
    from .mixture import load_recipe, recipe_names

    recipes = [load_recipe(n) for n in recipe_names()]
    if args.json:
        print(json.dumps({r.name: {"description": r.description,
                                   "kinds": [k.as_dict() for k in r.kinds]}
                          for r in recipes}))  # fmt: skip
        return 0
    for r in recipes:
        parts = ", ".join(f"{k.name} {k.proportion:g}" for k in r.kinds)
        print(f"{r.name:<12} {r.description}\n{'':<12} kinds: {parts}")
    return 0


def _check_image_path(path):
    suffix = Path(path).suffix.lower()
    if suffix not in (".png", ".jpg", ".jpeg"):
        raise FiberfillError(f"image {path!r} has suffix {suffix or '(none)'!r}; use .png or .jpg")
    folder = Path(path).parent
    if str(folder) and not folder.is_dir():
        raise FiberfillError(f"output folder {str(folder)!r} does not exist; create it first")


def _image_plan(path, inputs=()):
    from .io._atomic import plan_outputs

    return plan_outputs([], images=[path], inputs=inputs)


def _plot_presets(path):
    from .crimp import PRESETS, crimped_fibers
    from .render.plots import plot_fibers

    names = [n for n in PRESETS if n.startswith("t1")]
    fibers = [crimped_fibers(1, n, 10.0, rng=1)[0] for n in names]
    plot_fibers(fibers, path, titles=[f"{n}: {PRESETS[n].look}" for n in names])


def cmd_presets(args) -> int:
    from .crimp import PRESETS

    if args.plot:
        from .io._atomic import writing

        with writing(_image_plan(args.plot)):
            _plot_presets(args.plot)
    if args.json:
        print(json.dumps({k: v.as_dict() | {"look": v.look} for k, v in PRESETS.items()}))
        return 0
    print(f"{'preset':<9} {'phi (twist)':>14} {'theta (bend)':>14}  look")
    for name, c in PRESETS.items():
        phi = f"[{c.phi_min:g}, {c.phi_max:g}]"
        theta = f"[{c.theta_min:g}, {c.theta_max:g}]"
        print(f"{name:<9} {phi:>14} {theta:>14}  {c.look}")
    return 0


def cmd_info(args) -> int:
    from . import io

    plan = _image_plan(args.plot, inputs=[args.file]) if args.plot else None
    agg = io.read(args.file)
    if args.plot:
        from .io._atomic import writing
        from .render.plots import plot_convergence

        with writing(plan):
            plot_convergence(agg, args.plot, title=args.file)
    if args.json:
        print(json.dumps({"measures": agg.measures, "params": agg.params}))
        return 0
    shape = agg.params.get("shape", {}).get("name", "?")
    print(f"{args.file}: {agg.n_fibers} fibers, {len(agg.points)} vertices, shape {shape}")
    _print_measures(agg.measures)
    return 0


def cmd_convert(args) -> int:
    from . import io
    from .io._atomic import writing

    plan = _check_outputs(args.outputs, args, inputs=[args.input])
    agg = io.read(args.input)
    from .cli_materials import check_voxel_outputs

    check_voxel_outputs(args.outputs, args, *agg.bounds(), agg.radii)
    shape = _saved_shape(agg) if args.with_shape or args.voxel_shape else None
    with writing(plan) as written:
        for out in args.outputs:
            _write(agg, out, args, shape)
    if not args.quiet:
        _print_written(written.targets)
    return 0


def cmd_cache(args) -> int:
    from . import cache

    if args.action == "clear":
        files, nbytes = cache.clear()
        print(
            f"removed {files} cached grids and meshes ({nbytes / 2**20:.1f} MiB) from "
            f"{cache.cache_dir()}"
        )
        return 0
    stale, _ = cache.sweep()
    paths = cache.entries()
    size = sum(p.stat().st_size for p in paths)
    meshes = len(cache.entries("mesh"))
    swept = f" (removed {stale} stale temporary files)" if stale else ""
    print(
        f"{cache.cache_dir()}: {len(paths) - meshes} cached grids, {meshes} parsed meshes, "
        f"{size / 2**20:.1f} MiB{swept}"
    )
    return 0


def _unencodable_safe() -> None:
    """Print a name the terminal cannot encode as escapes instead of failing after the work
    (a unicode ``-o`` on a non-UTF-8 terminal)."""
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is not None:
            with contextlib.suppress(ValueError, OSError):
                reconfigure(errors="backslashreplace")


def _first_line(exc) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else ""


def main(argv=None) -> int:
    """The ``fiberfill`` command; ``argv`` None reads ``sys.argv`` (the command itself)."""
    try:
        return _main(argv)
    finally:
        if argv is None:
            # The process ends next: its last garbage collections would walk every object
            # the imported modules made (numpy, scipy, trimesh); none of them is garbage.
            gc.freeze()


def _main(argv) -> int:
    from ._util import ENV_PROBLEM
    from .io._atomic import Terminated, sigterm_raises

    _unencodable_safe()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if ENV_PROBLEM:
            raise FiberfillError(ENV_PROBLEM)
        with sigterm_raises():
            return args.func(args)
    except FiberfillError as exc:
        print(f"fiberfill: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print(
            "fiberfill: error: out of memory; the largest arrays are the signed distance grid "
            "(--resolution, and the shape's size against --length) and the fibers "
            "(-n x --vertices, --tube-sides for tubes)",
            file=sys.stderr,
        )
        return 2
    except BrokenPipeError:
        return 0
    except OSError as exc:
        name = f" {exc.filename!r}" if getattr(exc, "filename", None) else ""
        print(
            f"fiberfill: error: cannot write or read{name}: {exc.strerror or exc}", file=sys.stderr
        )
        return 2
    except KeyboardInterrupt:
        print("fiberfill: interrupted", file=sys.stderr)
        return 130
    except (OverflowError, FloatingPointError) as exc:
        print(
            f"fiberfill: error: a number is out of range ({exc}); check the sizes given "
            "(--length, --radius, --scale-to, the mesh's coordinates)",
            file=sys.stderr,
        )
        return 2
    except RecursionError:
        print("fiberfill: error: an input is nested too deeply to read", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug: one line, code 70, the traceback on request
        if os.environ.get("FIBERFILL_DEBUG"):
            raise
        print(
            f"fiberfill: internal error: {type(exc).__name__}: {_first_line(exc)} (please "
            "report it; "
            "FIBERFILL_DEBUG=1 shows the traceback)",
            file=sys.stderr,
        )
        return 70
    except Terminated:
        print("fiberfill: terminated", file=sys.stderr)
        return 143


if __name__ == "__main__":
    sys.exit(main())
