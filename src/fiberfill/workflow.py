"""``fiberfill fill`` as a library function: settings in, an aggregate and its files out.

Every front-end that fills from settings goes through here: the command line prints what
:func:`run_fill` returns, a batch job runs it on a worker, the studio takes
:func:`fill_kwargs` and :func:`export_options`. The settings are an ``argparse.Namespace``
of the schema's names (``settings.values`` makes one from a dict, ``settings.parser``
from a command line), so each setting means the same everywhere.

>>> from fiberfill import settings, workflow
>>> run = workflow.run_fill(settings.values("fill", shape="builtin:sphere", count=50,
...                                          seed=1, resolution=32, measures="none"))
>>> run.aggregate.n_fibers
50
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from . import settings as schema
from ._util import FiberfillError
from .units import DEFAULT_UNITS, meters_per_unit

__all__ = [
    "FillRun",
    "run_fill",
    "fill_kwargs",
    "recipe_kinds",
    "check_outputs",
    "check_fill_settings",
    "export_options",
    "write_output",
    "saved_shape",
    "check_voxel_outputs",
]

_IMAGE_PLOTS = (".png", ".jpg", ".jpeg", ".svg", ".pdf")

_OUT_OF_MEMORY = {
    "fibers": "making the fibers: -n (or --fill/--density) times --vertices is too large",
    "grid": "building the signed distance grid: lower --resolution, or make the fibers "
    "shorter (--length) or the shape larger (--scale-to)",
    "fit": "fitting the fibers: -n (or --fill/--density) times --vertices is too large",
    "contact": "freeing overlaps: too many fibers for --no-overlap; ask for fewer or thicker",
}


def _given(args, names) -> dict:
    return {n: getattr(args, n, None) for n in names}


def fill_kwargs(args, kinds=None) -> dict:
    """``pipeline.fill``'s keywords (all but the shape and progress) from ``fill`` settings,
    checked against each other. Settings not given stay None: the library's defaults apply.

    ``kinds``: the recipe's fiber kinds, when one was given (``recipe_kinds``).
    """
    from .beyond.orientation import Orientation
    from .crimp import Crimp, Lengths, preset
    from .fit import FitParams

    names = ("crimp", "phi", "theta", "length", "radius", "vertices", "orientation", "count",
             "fill", "density", "part_recipes")  # fmt: skip
    given = _given(args, names)
    given["recipe"] = getattr(args, "recipe", None) or (True if kinds is not None else None)
    schema.check_given(given)
    crimp = length = None
    if args.phi or args.theta:
        phi, theta = args.phi or (0.0, 0.0), args.theta or (0.0, 0.0)
        crimp = Crimp(phi[0], phi[1], theta[0], theta[1], name="custom")
    elif args.crimp:
        crimp = preset(args.crimp)
    if args.length is not None:
        n = len(args.length)
        if n > 2 or (n == 2 and not all(isinstance(v, float | int) for v in args.length)):
            raise FiberfillError(
                f"--length takes 1 or 2 values (L or MIN MAX) or one distribution "
                f"(lognormal:MEDIAN:SIGMA, ...), got {' '.join(str(v) for v in args.length)!r}"
            )
        length = Lengths.of(args.length[0] if n == 1 else tuple(args.length))
    fit = {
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
        orientation=None if args.orientation is None else Orientation.parse(args.orientation),
        kinds=kinds,
        fit_params=FitParams(**{k: v for k, v in fit.items() if v is not None}),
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
        flex=args.flex,
        settle=args.settle,
        flex_allowance=args.flex_allowance,
    )


def recipe_kinds(args):
    """The fiber kinds of ``--recipe`` (None without one)."""
    if not args.recipe:
        return None
    from .beyond.mixture import load_recipe

    return load_recipe(args.recipe).kinds


def check_outputs(outputs, args, *, inputs=(), images=()):
    """The output plan (``io._atomic``): every output and export setting checked before the
    work starts. Resolves ``--units`` into ``args.meters_per_unit``."""
    from . import io
    from .io._atomic import plan_outputs

    plan = plan_outputs(outputs, images=images, inputs=inputs)
    if args.tubes and not any(Path(o).suffix.lower() in io.TUBE_SUFFIXES for o in outputs):
        raise FiberfillError(
            "--tubes applies to .obj, .ply, .glb and .gltf outputs; none was given"
        )
    if args.tube_sides < 3:
        raise FiberfillError(f"--tube-sides is {args.tube_sides}; a tube needs at least 3")
    schema.check_given(_given(args, ("units", "meters_per_unit")), "convert")
    if args.meters_per_unit is None:
        args.meters_per_unit = meters_per_unit(args.units or DEFAULT_UNITS)
    if not args.meters_per_unit > 0:
        raise FiberfillError(f"--meters-per-unit is {args.meters_per_unit:g}; it must be > 0")
    return plan


def check_tube_cost(args, kinds=None) -> None:
    """With --tubes, refuse before the fill a tube mesh of fibers x vertices x
    --tube-sides that would not fit in memory (``io.tubes.check_tube_memory``). A count
    left to --fill or --density is known only after the fill; the writer checks it then."""
    from .crimp import FiberKind
    from .io.tubes import check_tube_memory
    from .pipeline import DEFAULT_COUNT

    if not args.tubes:
        return
    count = args.count
    if count is None:
        if args.fill is not None or args.density is not None:
            return
        count = DEFAULT_COUNT
    if kinds:
        per_fiber = max(k.n_vertices for k in kinds)
    else:
        per_fiber = args.vertices or FiberKind().n_vertices
    check_tube_memory(count, count * per_fiber, args.tube_sides)


def export_options(out, args, shape=None) -> dict:
    """The writer options of output ``out`` (its suffix picks which apply)."""
    from . import io

    record = io.format_of(out)
    takes = () if record is None else record.options  # the format's record says which apply
    opts = {}
    if args.tubes and "tubes" in takes:
        opts.update(tubes=True, sides=args.tube_sides, caps=not args.no_caps)
    if "usd" in takes:
        opts["up_axis"] = args.up_axis
        if args.with_shape:
            opts["shape"] = shape
    if "units" in takes:
        opts["meters_per_unit"] = args.meters_per_unit
    if "voxel" in takes:
        opts.update(voxel_size=args.voxel_size, shape=shape if args.voxel_shape else None)
    return opts


def write_output(agg, out, args, shape, measured=None) -> None:
    """Write one output; out of memory names the output and what made it large.

    ``measured``: called before ``agg.measures`` is read (``_measured_beside``; ``io.write``
    passes it to a writer that writes the fibers first)."""
    from . import io

    try:
        io.write(agg, out, measured=measured, **export_options(out, args, shape))
    except MemoryError:
        tubes = " (--tubes makes vertices times --tube-sides)" if args.tubes else ""
        raise FiberfillError(
            f"out of memory while writing {out!r}: {agg.n_fibers} fibers, "
            f"{len(agg.points)} vertices{tubes}"
        ) from None


@contextmanager
def _measured_beside(measure):
    """``measured()``: the fit measures, read on a thread beside what the block does until
    it is first called (``_threads.Beside``); a block that fails stops them."""
    from ._threads import Beside

    beside = Beside(measure)
    done = False

    def measured():
        nonlocal done
        if not done:
            done = True
            try:
                beside.wait()
            except MemoryError:
                raise FiberfillError("out of memory while measuring the fill") from None

    try:
        yield measured
    except BaseException:
        beside.cancel()
        raise


def saved_shape(agg):
    """The shape an aggregate was filled in (for --with-shape and --voxel-shape)."""
    from .beyond.stats import saved_shape as rebuild

    try:
        return rebuild(agg)
    except FiberfillError as exc:
        raise FiberfillError(f"--with-shape: {exc}") from None


def check_voxel_outputs(outputs, args, lo, hi, radii) -> None:
    """Refuse, before any work, a voxel output that would not fit in memory.

    ``lo, hi``: the box the image will cover (the shape's box for a fill: its fibers stay
    inside); ``radii``: the fibers' radii.
    """
    from . import io
    from .beyond.voxel import voxel_plan

    if not any(Path(o).suffix.lower() in io.VOXEL_SUFFIXES for o in outputs):
        if args.voxel_size is not None or args.voxel_shape:
            raise FiberfillError(
                "--voxel-size and --voxel-shape apply to .npy and .tif outputs; none was given"
            )
        return
    if getattr(args, "part_recipes", None):  # fill: the parts' recipes set the radii
        radii = [r for rec in _part_recipes(args) for k in rec.kinds for r in _extremes(k)]
    voxel_plan(lo, hi, radii, args.voxel_size, with_shape=args.voxel_shape)


def _extremes(kind) -> tuple[float, float]:
    """The smallest and largest radius of a kind (a voxel image is sized by both)."""
    return kind.radius_sizes.min, kind.radius_sizes.max


def _check_plot_path(path, option):
    suffix = Path(path).suffix.lower()
    if suffix not in _IMAGE_PLOTS:
        raise FiberfillError(f"{option} {path!r} must end in .png, .jpg, .svg or .pdf")
    folder = Path(path).parent
    if str(folder) and not folder.is_dir():
        raise FiberfillError(f"output folder {str(folder)!r} does not exist; create it first")


def _check_density(args) -> None:
    schema.check_given(_given(args, ("profile", "density_volume")))
    if args.profile_plot is None:
        return
    if args.profile is None:
        raise FiberfillError("--profile-plot applies to --profile; give --profile too")
    _check_plot_path(args.profile_plot, "--profile-plot")


def _density_field(args, shape):
    from .beyond.density import DepthProfile, load_density_volume

    if args.profile is not None:
        return DepthProfile.parse(args.profile)
    if args.density_volume is not None:
        return load_density_volume(args.density_volume, shape=shape)
    return None


def _check_part_recipes(args) -> None:
    """Refuse a --part-recipes that names no recipe, or has an empty entry ("a.toml,,")."""
    given = getattr(args, "part_recipes", None)
    if given is not None and not all(r.strip() for r in given.split(",")):
        raise FiberfillError(
            f"--part-recipes is {given!r}; give one recipe per part, comma-separated, "
            "with no empty entry"
        )


def _part_recipes(args):
    from .beyond.mixture import load_recipe

    return [load_recipe(r.strip()) for r in args.part_recipes.split(",") if r.strip()]


def _parts_fill(args, shape, fill):
    """``fill``, or with --part-recipes a function of the same call that fills each closed
    part of the mesh with its own recipe (``parts.fill_parts``)."""
    if not args.part_recipes:
        return fill
    from .beyond.parts import fill_parts, mesh_parts
    from .shapes import Mesh

    if not isinstance(shape, Mesh):
        raise FiberfillError("--part-recipes needs a mesh of several closed parts")
    recipes = _part_recipes(args)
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


def _input_file(spec):
    """``spec`` when it names a file (a mesh), None for ``builtin:NAME``."""
    return None if spec is None or spec.startswith("builtin:") else spec


class _Stages:
    """Wraps the progress callback to know the stage running now (to name it when memory
    runs out: the grid comes first, then the fibers are made, then fitted)."""

    def __init__(self, progress):
        self.progress = progress
        self.stage = "grid"

    def __call__(self, stage, fraction):
        self.stage = "fibers" if stage == "grid" and fraction >= 1 else stage
        if self.progress is not None:
            self.progress(stage, fraction)


@dataclass
class FillRun:
    """What :func:`run_fill` did.

    Attributes
    ----------
    aggregate : Aggregate
    shape : Shape
    written : list of str
        The files written, in order (empty when ``refused``).
    notes : list of str
        Lines for the person: what was asked and not reached, the profile's largest miss.
    refused : str or None
        Why nothing was written (``--strict`` and a fill fraction not reached).
    """

    aggregate: object
    shape: object
    written: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    refused: str | None = None


def check_fill_settings(args, kinds=None) -> dict:
    """The fill's own checks that need no shape and write nothing: the settings against
    each other and the library's checks of the fiber kinds and their parameters (a
    radius < 0, a length of 0). Returns ``fill_kwargs``. A batch runs it for every job
    before any worker starts."""
    from .beyond.flex import flex_params
    from .pipeline import fiber_kinds

    _check_part_recipes(args)
    options = fill_kwargs(args, kinds)  # checks the settings against each other
    flex_params(options["flex"], options["settle"], options["flex_allowance"])
    if args.strict and args.fill is None:
        raise FiberfillError("--strict applies to --fill; give --fill FRACTION too")
    _check_density(args)
    fiber_kinds(options["kinds"], crimp=options["crimp"], length=options["length"],
                n_vertices=options["n_vertices"], radius=options["radius"],
                orientation=options["orientation"])  # fmt: skip
    return options


def _checked_before_work(args, kinds) -> tuple:
    options = check_fill_settings(args, kinds)
    images = [args.preview, args.profile_plot]
    inputs = [
        _input_file(args.shape),
        args.recipe,
        args.density_volume,
        options["orientation"] and options["orientation"].field,
    ]
    plan = check_outputs(args.output, args, images=images, inputs=inputs)
    check_tube_cost(args, kinds)
    if args.preview:
        from .camera import view_direction
        from .render.preview import check_image_path

        check_image_path(args.preview, "--preview")
        view_direction(args.preview_view)
    return options, plan


def run_fill(args, progress=None, report=None) -> FillRun:
    """Fill as ``fiberfill fill`` does and write its outputs: every check before the work,
    then all outputs written or none (``io._atomic``).

    ``args``: the ``fill`` settings (``settings.values`` or a parsed command line).
    ``progress``: ``progress(stage, fraction)``, as ``pipeline.fill``'s.
    ``report``: ``report(run)``, called with the finished run after its outputs are written
    and before they replace the old ones (an exception there keeps every old file).
    """
    from . import _threads
    from .crimp import FiberKind
    from .io._atomic import writing
    from .pipeline import fill
    from .shapes import shape_from_spec
    from .staged import fill_staged

    kinds = recipe_kinds(args)
    options, plan = _checked_before_work(args, kinds)
    with _threads.using_threads(args.threads):
        shape = shape_from_spec(args.shape, scale_to=args.scale_to, cache=not args.no_cache)
        field_ = _density_field(args, shape)
        run = _parts_fill(args, shape, fill)
        one = FiberKind() if args.radius is None else FiberKind(radius=args.radius)
        radii = [r for k in (kinds or [one]) for r in _extremes(k)]
        check_voxel_outputs(args.output, args, *shape.bounds, radii)
        stages = _Stages(progress)
        try:
            # The fit measures come later (fill_staged), so that they are read beside
            # the writing of the vertices; a fill of parts measures each part itself.
            if run is fill:
                agg, measure = fill_staged(shape, progress=stages, density_field=field_, **options)
            else:
                agg = run(shape, progress=stages, density_field=field_, **options)
                measure = dict
        except MemoryError:
            where = _OUT_OF_MEMORY.get(stages.stage, stages.stage)
            raise FiberfillError(f"out of memory while {where}") from None
        result = FillRun(agg, shape)
        if agg.measures.get("fill_fraction_short"):
            from .beyond.count import fill_fraction_note

            note = f"fill fraction {args.fill:g} not reached {fill_fraction_note(agg.measures)}"
            if args.strict:
                result.refused = f"{note} (--strict: nothing written)"
                return result
            result.notes.append(note)
        with writing(plan) as written, _measured_beside(measure) as measured:
            for out in args.output:
                write_output(agg, out, args, shape, measured)
            measured()
            if args.preview:
                from .render import preview

                preview(agg, args.preview, view=args.preview_view)
            if args.profile is not None:
                result.notes[:0] = _profile_notes(agg, shape, args)
            result.written = [str(t) for t in written.targets]
            if report is not None:
                report(result)
    return result


def _profile_notes(agg, shape, args) -> list[str]:
    """After a fill with --profile: the largest miss (and the plot, when asked)."""
    from .beyond.stats import depth_profile

    d = depth_profile(agg, shape=shape)
    notes = []
    err = d.get("centres_profile_error")
    if err is not None:
        notes.append(
            f"profile: middle vertices within {err:.3f} of the asked relative density below "
            f"depth {d['profile_compared_from_depth']:.3g}"
        )
    if args.profile_plot:
        from .render.material_plots import plot_profile

        plot_profile(d, args.profile_plot, title=f"--profile {args.profile}")
    return notes
