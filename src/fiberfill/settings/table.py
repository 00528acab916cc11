"""The table of every setting (``ALL``), in the order the front-ends show them, and the
readers of the library's defaults it points to."""

from __future__ import annotations

from .setting import Setting

__all__ = ["ALL", "GROUP_TITLES", "RECIPE_KIND_KEYS", "COUNTS", "formats_help"]


# --- the library's defaults, read where they live ----------------------------------------


def _kind_field(name):
    def read():
        from ..crimp import FiberKind

        value = getattr(FiberKind(), name)
        if name == "length":
            return value.a
        if name == "crimp":
            return value.name
        return value

    return read


def _kind_orientation():
    from ..crimp import FiberKind

    return FiberKind().orientation.text


def _dataclass_default(module, cls, name):
    def read():
        import importlib

        owner = getattr(importlib.import_module(f"fiberfill.{module}"), cls)
        value = owner.__dataclass_fields__[name].default
        return list(value) if isinstance(value, tuple) else value

    return read


def _constant(module, name):
    def read():
        import importlib

        return getattr(importlib.import_module(f"fiberfill.{module}"), name)

    return read


def _presets():
    from ..crimp import PRESETS

    return tuple(PRESETS)


def _misfits():
    from ..fit import MISFIT_POLICIES

    return MISFIT_POLICIES


def _sdf_methods():
    from ..sdf import METHODS

    return METHODS


def _measure_levels():
    from ..measure import MEASURE_LEVELS

    return MEASURE_LEVELS


def _units():
    from ..units import UNITS

    return tuple(UNITS)


def formats_help() -> str:
    """The output formats and the files each writes beside it, from the io records."""
    from .. import io

    sides = "; ".join(
        f"{'/'.join(f.suffixes)}: also {', '.join(n.format(stem='NAME') for n in f.side_files)}"
        for f in io.RECORDS
        if f.side_files
    )
    return ", ".join(sorted(io.WRITERS)) + (f" ({sides})" if sides else "")


_KIND = ("crimp", "phi", "theta", "length", "radius", "vertices")
COUNTS = ("count", "fill", "density")
F, FC, R = ("fill",), ("fill", "convert"), ("render",)

# fmt: off
ALL = [
    # fill: the shape
    Setting("shape", (), "file", "mesh file or builtin:NAME", "shape",
            parse_default="builtin:blob", nargs="?", studio=False),
    # fill: fibers
    Setting("count", ("-n", "--count"), "count", "number of fibers", "fibers", unit="fibers",
            low=1, default=_constant("pipeline", "DEFAULT_COUNT"), conflicts=("fill", "density"),
            studio=True),
    Setting("length", ("--length",), "size", "fiber length: L; MIN MAX (drawn uniformly); or "
            "a distribution: lognormal:MEDIAN:SIGMA, normal:MEAN:SD (clipped at 4 SD), "
            "uniform:MIN:MAX or table:FILE.csv (lines value,weight)", "fibers",
            unit="shape units", low=0, default=_kind_field("length"), nargs="+", metavar="L",
            studio=True),
    Setting("crimp", ("--crimp",), "text", "crimp preset (see `presets`)", "fibers",
            default=_kind_field("crimp"), conflicts=("phi", "theta"), studio=True),
    Setting("phi", ("--phi",), "numbers", "twist range (torsion): each joint's bending plane "
            "turns by an angle drawn from [MIN, MAX]", "fibers", unit="degrees", nargs=2,
            metavar=("MIN", "MAX"), conflicts=("crimp",), studio=True),
    Setting("theta", ("--theta",), "numbers", "bend range (curvature): each joint bends by an "
            "angle drawn from [MIN, MAX]", "fibers", unit="degrees", nargs=2,
            metavar=("MIN", "MAX"), conflicts=("crimp",), studio=True),
    Setting("vertices", ("--vertices",), "count", "vertices per fiber", "fibers", low=3,
            default=_kind_field("n_vertices"), studio=True),
    Setting("radius", ("--radius",), "size", "fiber radius for export, render and "
            "--no-overlap: R, or a distribution as --length's (lognormal:MEDIAN:SIGMA, ...)",
            "fibers", unit="shape units", low=0, default=_kind_field("radius"), studio=True),
    Setting("orientation", ("--orientation",), "text", "how the fibers' axes are drawn "
            "(beyond the paper; docs/materials.md): isotropic, planar[:AXIS], "
            "axis:AXIS[:SPREAD_DEG], beta:B[:AXIS], tensor:A11,A22,A33[,A12,A13,A23], "
            "field:FILE.npy (a .json of bounds beside it) or surface; AXIS is x, y, z, long "
            "(the shape's longest axis) or a unit vector a,b,c. The fit then turns each fiber "
            "only about its own axis", "fibers", default=_kind_orientation, metavar="MODE",
            studio=True),
    Setting("recipe", ("--recipe",), "file", "a mixture of fiber kinds: a TOML recipe file or a "
            "shipped recipe name (see `fiberfill recipes`); replaces the crimp, length, vertex "
            "and radius options (not --orientation, which then applies to every kind)", "fibers",
            replaces=_KIND, studio=True),
    # fill: contact and count
    Setting("no_overlap", ("--no-overlap",), "flag", "move fibers until no two are closer than "
            "the sum of their radii (+ --gap)", "contact and count", studio=True),
    Setting("gap", ("--gap",), "number", "extra clearance for --no-overlap", "contact and count",
            unit="shape units", low=0,
            default=_dataclass_default("beyond.contact", "ContactParams", "gap"), studio=True),
    Setting("fill", ("--fill",), "number", "choose the count so that fiber volume (length x pi "
            "r^2) is this share of the shape's volume (replaces -n)", "contact and count",
            unit="volume fraction", low=0, high=1, metavar="FRACTION",
            conflicts=("count", "density"), studio=True),
    Setting("density", ("--density",), "number", "choose the count: N fibers per unit volume",
            "contact and count", unit="fibers per unit volume", low=0, metavar="N",
            conflicts=("count", "fill"), studio=True),
    # fill: flexible fibers
    Setting("flex", ("--flex",), "number", "fibers that bend: after the fit they relax as "
            "inextensible elastic rods of this bending stiffness, against their own crimp, "
            "bending where they touch (with --no-overlap) and at the wall (a joint bent by one "
            "radian costs as much as an overlap of one fiber radius: 0.1 floppy, 10 springy; "
            "docs/flex.md)", "flexible fibers", metavar="STIFFNESS", low=0, studio=True,
            slider=(0.1, 10.0)),
    Setting("settle", ("--settle",), "text", "fibers fall under gravity and pile up in the "
            "shape, laid down one at a time, each bending over the ones below, touching but "
            "not crossing (one that finds no room is dropped): down AXIS, the up direction "
            "(x, y, z, -x, -y, -z or a unit vector a,b,c; y when given bare); --flex sets "
            "their stiffness (default 1)", "flexible fibers", nargs="?", const="y",
            metavar="AXIS", studio=True),
    Setting("flex_allowance", ("--flex-allowance",), "number", "with --flex or --settle: how "
            "far a joint may bend from its crimped rest, so that it stays within the crimp's "
            "theta range widened by this; what the wall leaves beyond it is reported "
            "(flex_bend_excess_deg); 180: no limit", "flexible fibers", unit="degrees", low=0,
            high=180, default=_dataclass_default("beyond.flex", "FlexParams", "allowance"),
            metavar="DEG", studio=True, slider=(1.0, 180.0)),
    Setting("strict", ("--strict",), "flag", "exit with code 3, writing no output, when the "
            "--fill fraction cannot be reached without overlap", "contact and count"),
    Setting("fuzz", ("--fuzz",), "numbers", "let this share of the fibers stick out of the "
            "surface by up to DEPTH", "contact and count", nargs=2, metavar=("SHARE", "DEPTH"),
            studio=True),
    # fill: shape and grid
    Setting("scale_to", ("--scale-to",), "number", "rescale the mesh so its largest side is S",
            "shape and grid", unit="shape units", low=0, studio=True),
    Setting("resolution", ("--resolution",), "count", "grid cells on the longest side", "shape "
            "and grid", unit="cells", low=8, default=_constant("sdf", "DEFAULT_RESOLUTION"),
            studio=True),
    Setting("sdf", ("--sdf",), "choice", "mesh signed distance: exact (default for meshes) or "
            "the paper's nearest-vertex formula (always used for point clouds)", "shape and grid",
            choices=_sdf_methods, studio=True),
    Setting("no_cache", ("--no-cache",), "flag", "parse the mesh file and build its grid "
            "afresh; cache neither", "shape and grid"),
    # fill: adjustment
    Setting("step", ("--step",), "number", "translation step (default: one fiber segment)",
            "adjustment", unit="shape units", low=0, studio=True),
    Setting("rot_step", ("--rot-step",), "number", "rotation step (default: step / (l/2) rad)",
            "adjustment", unit="degrees", low=0, studio=True),
    Setting("schedule", ("--schedule",), "numbers", "step multipliers, coarse to fine "
            "(`--schedule 1` is the paper's single-step search)", "adjustment",
            default=_dataclass_default("fit", "FitParams", "schedule"), nargs="+", metavar="K",
            studio=True),
    Setting("max_moves", ("--max-moves",), "count", "move cap per fiber", "adjustment",
            unit="moves", low=1, default=_dataclass_default("fit", "FitParams", "max_moves"),
            studio=True),
    Setting("margin", ("--margin",), "number", "inside margin (default: the fiber radius)",
            "adjustment", unit="shape units", studio=True),
    Setting("misfit", ("--misfit",), "choice", "fibers that cannot fit: re-place them, keep "
            "them (paper) or drop them", "adjustment", choices=_misfits,
            default=_dataclass_default("fit", "FitParams", "misfit"), studio=True),
    Setting("seed", ("--seed",), "seed", "random seed (default: drawn and reported)", "adjustment",
            low=0, studio=True),
    # fill: output
    Setting("output", ("-o", "--output"), "output", "output file (repeatable); the suffix picks "
            "the format: {formats}; all are written, or none (an existing file stays as it was)",
            "output", parse_default=[], batch=False),
    Setting("preview", ("--preview",), "output", "also draw a fast line preview (.png/.jpg)",
            "output", metavar="PNG", batch=False),
    Setting("preview_view", ("--preview-view",), "text", "preview view", "output",
            parse_default="front"),
    Setting("threads", ("--threads",), "count", "worker threads (default: all cores)", "output",
            low=1),
    Setting("measures", ("--measures",), "choice", "fast: sized to cost about what the fill "
            "does, with their errors; full: by exact distance on up to 262k vertices; none",
            "output", choices=_measure_levels, parse_default="fast"),
    Setting("json", ("--json",), "flag", "print the measures as JSON", "output", batch=False),
    Setting("quiet", ("-q", "--quiet"), "flag", "print nothing but errors", "output",
            commands=FC, batch=False),
    # export (fill and convert)
    Setting("tubes", ("--tubes",), "flag", "write .obj/.ply/.glb/.gltf as triangle meshes of "
            "thin cylinders, not lines", "export", commands=FC, studio=True),
    Setting("tube_sides", ("--tube-sides",), "count", "sides of each tube (at least 3)", "export",
            commands=FC, low=3, parse_default=6, metavar="N", studio=True),
    Setting("no_caps", ("--no-caps",), "flag", "leave the tube ends open", "export", commands=FC,
            studio=True),
    Setting("with_shape", ("--with-shape",), "flag", "USD: add the shape's mesh as a second prim",
            "export", commands=FC, studio=True),
    Setting("up_axis", ("--up-axis",), "choice", "USD up axis", "export", commands=FC,
            choices=("Y", "Z"), parse_default="Y", studio=True),
    Setting("units", ("--units",), "choice", "the shape's length unit, written to USD's "
            "metersPerUnit, glTF's metres and the Alembic transform's scale (a 50-unit shape is "
            "50 cm in cm)", "export", commands=FC, choices=_units,
            default=_constant("units", "DEFAULT_UNITS"), conflicts=("meters_per_unit",)),
    Setting("meters_per_unit", ("--meters-per-unit",), "number", "the same as a number: metres "
            "per shape unit (--units cm is 0.01)", "export", commands=FC, unit="m", low=0,
            metavar="M", conflicts=("units",), studio=True),
    Setting("voxel_size", ("--voxel-size",), "number", ".npy/.tif voxel images: voxel edge "
            "(default: a fifth of the smallest fiber radius)", "export", commands=FC,
            unit="shape units", low=0, metavar="H", studio=True),
    Setting("voxel_shape", ("--voxel-shape",), "flag", ".npy/.tif voxel images: label the "
            "shape's inside 2 (fibers 1, outside 0)", "export", commands=FC, studio=True),
    # fill: density in space
    Setting("profile", ("--profile",), "text", "relative density by depth below the surface, "
            'piecewise linear: "0:0.2,5:1" is a fluffy shell over a dense core (depths in shape '
            "units)", "density in space", metavar="D:W,...", conflicts=("density_volume",)),
    Setting("density_volume", ("--density-volume",), "file", "relative density from a 3D "
            'volume: .npy with FILE.json of bounds ({"bounds": [[x0,y0,z0],[x1,y1,z1]]}), or a '
            "3D .tif (bounds: its .json or the shape's box)", "density in space", metavar="FILE",
            conflicts=("profile",)),
    Setting("part_recipes", ("--part-recipes",), "file", "a mesh of several closed parts: fill "
            "each with its own recipe (names or TOML files), largest part first", "density in "
            "space", metavar="R1,R2,...", replaces=("recipe",) + _KIND),
    Setting("profile_plot", ("--profile-plot",), "output", "with --profile: plot the density by "
            "depth reached against the one asked", "density in space", metavar="PNG"),
    # render: the camera and the fibers
    Setting("view", ("--view",), "text", "front, back, left, right, top, bottom, iso, or a "
            "direction x,y,z from the object to the camera (default: the look's, turned to the "
            "side that shows the aggregate largest)", "render",
            commands=R),
    Setting("up", ("--up",), "choice", "up axis", "render", commands=R, choices=("x", "y", "z"),
            parse_default="y"),
    Setting("width", ("--width",), "count", "image width", "render", commands=R, unit="pixels",
            low=1, parse_default=800),
    Setting("height", ("--height",), "count", "image height", "render", commands=R, unit="pixels",
            low=1, parse_default=600),
    Setting("samples", ("--samples",), "count", "samples per pixel (default: the look's, "
            "16, denoised)", "render", commands=R, low=1),
    Setting("material", ("--material",), "choice", "fiber material (default: the look's)",
            "render", commands=R, choices=("hair", "diffuse")),
    Setting("color", ("--color",), "numbers", "fiber colour, linear RGB in [0, 1]", "render",
            commands=R, low=0, high=1, nargs=3, metavar=("R", "G", "B")),
    Setting("radius", ("--radius",), "number", "fiber radius (default: the aggregate's)", "render",
            commands=R, unit="shape units", low=0),
    Setting("ghost", ("--ghost",), "flag", "show the shape as a faint ghost", "render",
            commands=R),
    Setting("fov", ("--fov",), "number", "vertical field of view (default: the look's)", "render",
            commands=R, unit="degrees", low=0, high=180),
    Setting("variant", ("--variant",), "choice", "Mitsuba variant (auto: LLVM where it works, "
            "else scalar)", "render", commands=R, parse_default="auto",
            choices=("auto", "scalar_rgb", "llvm_ad_rgb")),
    Setting("quiet", ("-q", "--quiet"), "flag", "print nothing but errors", "render", commands=R),
    # render: the look
    Setting("look", ("--look",), "text", "studio (key, fill and rim light, a backdrop), "
            "floor (resting on a floor, contact shadows), macro (close-up, depth of field) or "
            "flat (white, the plain geometry render)", "looks", commands=R, parse_default="studio"),
    Setting("camera", ("--camera",), "numbers", "eye position", "looks", commands=R, nargs=3,
            metavar=("X", "Y", "Z")),
    Setting("target", ("--target",), "numbers", "look-at point", "looks", commands=R, nargs=3,
            metavar=("X", "Y", "Z")),
    Setting("light_strength", ("--light-strength",), "number", "scale all lights by K", "looks",
            commands=R, low=0, metavar="K"),
    Setting("light_color", ("--light-color",), "numbers", "key light colour", "looks", commands=R,
            nargs=3, metavar=("R", "G", "B")),
    Setting("background", ("--background",), "numbers", "backdrop, linear RGB (default: dark "
            "behind a light aggregate, light behind a dark one)", "looks",
            commands=R, nargs=3, metavar=("R", "G", "B")),
    Setting("floor_color", ("--floor-color",), "numbers", "floor albedo (default: set apart "
            "from the fibers' albedo)", "looks", commands=R,
            nargs=3, metavar=("R", "G", "B")),
    Setting("aperture", ("--aperture",), "number", "lens radius / focus distance (0: all sharp)",
            "looks", commands=R, low=0),
    Setting("focus", ("--focus",), "number", "focus distance from the camera", "looks", commands=R,
            unit="shape units", low=0, metavar="D"),
    Setting("exposure", ("--exposure",), "number", "image brightness factor (default: auto, "
            "the aggregate's median to mid-grey with under 1 % of it clipped; flat: 1)", "looks",
            commands=R, low=0),
    Setting("fit", ("--fit",), "choice", "framing: tight (the aggregate and its ghost fill the "
            "frame; a few stray fiber ends may cross its edge) or loose (room around them)",
            "looks", commands=R, choices=("tight", "loose"), parse_default="tight"),
    Setting("denoise", ("--denoise",), "choice", "denoise the render with Intel Open Image "
            "Denoise (pyoidn), guided by Mitsuba's albedo and normal", "looks", commands=R,
            choices=("on", "off"), parse_default="on"),
    Setting("preview", ("--preview",), "output", "first draw the fast line preview with the "
            "same camera (seconds, not minutes)", "looks", commands=R, metavar="PNG"),
    Setting("turntable", ("--turntable",), "count", "render N frames around the aggregate; -o "
            "must then end in .gif or .mp4", "looks", commands=R, low=1, metavar="N"),
    Setting("fps", ("--fps",), "number", "turntable frames per second", "looks", commands=R,
            unit="frames per second", low=0, parse_default=12.0),
    # batch: the command's own options (a job's settings are fill's)
    Setting("scheduler", ("--scheduler",), "text", "a Dask scheduler (tcp://host:port); "
            "default: a LocalCluster on this machine", "batch", commands=("batch",),
            metavar="ADDRESS", conflicts=("workers", "threads_per_worker")),
    Setting("workers", ("--workers",), "count", "LocalCluster worker processes (default: one "
            "per core)", "batch", commands=("batch",), low=1, metavar="N"),
    Setting("threads_per_worker", ("--threads-per-worker",), "count", "LocalCluster threads "
            "per worker (default 1)", "batch", commands=("batch",), low=1, metavar="K"),
    Setting("index", ("--index",), "choice", "index format (default: parquet where pyarrow is "
            "installed, else csv)", "batch", commands=("batch",), choices=("parquet", "csv")),
    Setting("quiet", ("-q", "--quiet"), "flag", "print nothing but errors", "batch",
            commands=("batch",)),
    # stats: describe a saved aggregate as a material
    Setting("file", (), "file", "aggregate (.npz)", "stats", commands=("stats",), batch=False),
    Setting("json", ("--json",), "flag", "print everything as JSON", "stats",
            commands=("stats",), batch=False),
    Setting("plot", ("--plot",), "output", "draw the statistics (.png/.jpg/.svg/.pdf)", "stats",
            commands=("stats",), metavar="PNG", batch=False),
    Setting("contact_gap", ("--contact-gap",), "number", "surfaces closer than G touch "
            "(default: a tenth of the mean radius + the fill's --gap)", "stats",
            commands=("stats",), unit="shape units", low=0, metavar="G", batch=False),
    Setting("cells", ("--cells",), "count", "local fill grid cells on the longest side (2 to "
            "256)", "stats", commands=("stats",), unit="cells", low=2, high=256,
            default=_constant("beyond.stats", "DEFAULT_CELLS"), batch=False),
    Setting("probes", ("--probes",), "count", "random points for the porosity (100 to 10^7)",
            "stats", commands=("stats",), low=100, high=10_000_000,
            default=_constant("beyond.stats", "DEFAULT_PROBES"), batch=False),
    Setting("seed", ("--seed",), "seed", "seed of the probes", "stats", commands=("stats",),
            default=_constant("beyond.stats", "DEFAULT_SEED"), batch=False),
    # a batch job's own keys
    Setting("name", (), "text", "the job's folder under OUTDIR (letters, digits, . _ + -)", "job",
            commands=("job",)),
    Setting("outputs", (), "text", 'formats the job writes besides npz, e.g. ["usdc", "obj"]',
            "job", commands=("job",)),
    Setting("preview", (), "flag", "also draw <name>.png, the fast line preview", "job",
            commands=("job",)),
]
# fmt: on

#: Group titles of the command line's help, where longer than the group's name.
GROUP_TITLES = {
    "contact and count": "contact and count (beyond the paper)",
    "density in space": "density in space (beyond the paper: uniform by default)",
    "flexible fibers": "flexible fibers (beyond the paper: rigid by default)",
    "looks": "looks (defaults come from the look; see docs/render.md)",
}
#: The keys of a recipe's ``[[kind]]``: the fiber settings a recipe may set, its name, its
#: share of the fibers and its colour.
RECIPE_KIND_KEYS = (
    "name",
    "proportion",
    "crimp",
    "length",
    "vertices",
    "radius",
    "color",
    "orientation",
)
