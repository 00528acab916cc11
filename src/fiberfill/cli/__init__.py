"""The ``fiberfill`` command: argument parsing and printing only.

Every error from bad input prints one line, ``fiberfill: error: ...``, and exits with code 2.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import logging
import os
import sys

from .. import settings
from .._util import FiberfillError, json_text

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


class _Parser(settings.Parser):
    """The settings' parser, with a usage error as one line (the usage is one ``--help``
    away) and exit code 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _print_written(targets) -> None:
    for path in targets:
        print(f"wrote {path}")


def build_parser() -> argparse.ArgumentParser:
    """The ``fiberfill`` command's parser: each subcommand's options from the settings
    schema (``fiberfill.settings``), its own positional arguments here."""
    from .. import __version__
    from ..batch import add_parser as add_batch_parser
    from ..studio import add_parser as add_studio_parser
    from . import materials

    parser = _Parser(
        prog="fiberfill",
        description="Fill a 3D shape with crimped short fibers (dust, lint, cotton, wool, hair), "
        "after Sakurai & Miyata's aggregate of staple fibers.",
    )
    parser.add_argument("--version", action="version", version=f"fiberfill {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    _add_fill(sub)
    _add_listings(sub)
    _add_render(sub)
    _add_convert(sub)
    add_batch_parser(sub)
    materials.add_parser(sub)
    add_studio_parser(sub)
    return parser


def _add_fill(sub) -> None:
    fill = sub.add_parser(
        "fill",
        help="fill a shape with fibers and write the aggregate",
        description="Generate crimped fibers, place them at random inside the shape, and move "
        "each one rigidly until it fits (the paper's 12-move search). Prints the fit measures.",
        epilog=EPILOG_FILL,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    settings.add_arguments(fill, "fill")
    fill.set_defaults(func=cmd_fill)


def _add_listings(sub) -> None:
    """presets, recipes, cache and info: the commands that show what there is."""
    presets = sub.add_parser("presets", help="list the crimp presets and their angles")
    presets.add_argument("--json", action="store_true")
    presets.add_argument("--plot", metavar="PNG", help="draw one fiber of each preset")
    presets.set_defaults(func=cmd_presets)

    recipes = sub.add_parser("recipes", help="list the shipped mixture recipes")
    recipes.add_argument("--json", action="store_true")
    recipes.set_defaults(func=cmd_recipes)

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


def _add_render(sub) -> None:
    from . import render as render_command

    render = sub.add_parser(
        "render",
        help="path-trace a saved aggregate with Mitsuba 3",
        description="Render the fibers as curves with their radius (hair BSDF per fiber "
        "kind) in a look: studio, floor, macro or flat (white, as before), from a camera "
        "that frames them; or a turntable of N frames (.gif/.mp4).",
    )
    render.add_argument("file", help="aggregate (.npz)")
    render.add_argument("-o", "--output", required=True, help="image (.png/.jpg) or video")
    settings.add_arguments(render, "render")
    render.set_defaults(func=render_command.cmd_render)


def _add_convert(sub) -> None:
    convert = sub.add_parser(
        "convert",
        help="write a saved aggregate (.npz, .hair, .abc) in other formats",
        description="Read a saved aggregate and write it in the formats the output suffixes\n"
        "name: " + settings.formats_help() + ".",
        epilog="examples:\n  fiberfill convert bunny.npz bunny.usdc bunny.hair bunny.ply\n"
        "  fiberfill convert bunny.npz bunny-tubes.glb --tubes --tube-sides 8",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    convert.add_argument("input", help="aggregate file (.npz, .hair or .abc)")
    convert.add_argument("outputs", nargs="+", metavar="OUTPUT", help="output file(s)")
    settings.add_arguments(convert, "convert")
    convert.set_defaults(func=cmd_convert)


_STAGES = {"grid": "signed distance", "fit": "fitting", "contact": "freeing overlaps"}


class _Progress:
    """tqdm bars on stderr for the grid, the fit and the contact pass, only when writing
    to a terminal."""

    def __init__(self, enabled):
        self.enabled = enabled
        self.bars = {}

    def __call__(self, stage, fraction):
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


_MEASURE_ROWS = [
    ("fibers", "fibers"),
    ("vertex containment", "vertex_containment"),
    ("fiber containment", "fiber_containment"),
    ("worst protrusion", "worst_protrusion"),
    ("  relative to length", "worst_protrusion_rel"),
    ("uniformity CV", "uniformity_cv"),
    ("depth KS distance", "depth_ks"),
    ("surface coverage", "surface_coverage"),
    ("volume fraction", "volume_fraction"),
    ("  asked for", "fill_fraction_target"),
    ("flex steps", "flex_steps"),
    ("  converged", "flex_converged"),
    ("largest bend change", "flex_bend_max_deg"),
    ("  mean per fiber", "flex_bend_mean_deg"),
    ("  beyond the allowance", "flex_bend_excess_deg"),
    ("largest stretch", "flex_stretch_max"),
    ("  kept rigid (stretched)", "flex_reverted"),
    ("flex dropped", "flex_dropped"),
    ("elastic energy", "flex_energy_mean"),
    ("flex (s)", "flex_seconds"),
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


def _print_measures(measures: dict, out=None):
    """The measures, one a line, each with what a good value looks like
    (``measure.verdicts``)."""
    from ..measure import verdicts

    out = out or sys.stdout
    said = verdicts(measures)
    width = max(len(r[0]) for r in _MEASURE_ROWS)
    lines = []
    for label, key in _MEASURE_ROWS:
        if measures.get(key) is None and key != "worst_protrusion":
            continue
        if key not in measures:
            continue
        if key == "grid_seconds" and measures.get("grid_cached"):
            label, value = "grid load (s)", f"{_fmt(measures[key])} (from the cache)"
        else:
            value = _fmt(measures[key])
            if key.endswith("containment") and isinstance(measures[key], int | float):
                value = f"{100 * measures[key]:.3f} %"
                if measures.get("distance_source") == "grid":
                    value += f" (by the grid, ±{measures['grid_error']:.2g})"
        lines.append((label, value, said.get(key, "")))
    vwidth = max((len(v) for _, v, w in lines if w), default=0)
    for label, value, word in lines:
        text = (
            f"{label:<{width}}  {value:<{vwidth}}  {word}" if word else f"{label:<{width}}  {value}"
        )
        print(text.rstrip(), file=out)


def cmd_fill(args) -> int:
    from ..workflow import run_fill

    progress = _Progress(sys.stderr.isatty() and not args.quiet and not args.json)

    def report(run) -> None:
        # Printed before the outputs replace the old ones (_Stdout.before_commit).
        progress.close()
        agg = run.aggregate
        if args.json:
            outputs = {"measures": agg.measures, "params": agg.params, "outputs": run.written}
            print(json_text(outputs))
        elif not args.quiet:
            seed = agg.params["seed"]
            print(f"filled {run.shape.name} with {agg.n_fibers} fibers (seed {seed})")
            _print_measures(agg.measures)
            _print_written(run.written)
            for note in run.notes:
                print(note if note.startswith("profile:") else f"note: {note}")

    try:
        run = run_fill(args, progress=progress, report=report)
    finally:
        progress.close()
    if run.refused:
        print(f"fiberfill: error: {run.refused}", file=sys.stderr)
        return 3
    return 0


def cmd_recipes(args) -> int:
    from ..beyond.mixture import load_recipe, recipe_names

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


def _image_plan(path, inputs=()):
    from ..io._atomic import plan_outputs

    return plan_outputs([], images=[path], inputs=inputs)


def _plot_presets(path):
    from ..crimp import PRESETS, crimped_fibers
    from ..render.plots import plot_fibers

    names = [n for n in PRESETS if n.startswith("t1")]
    fibers = [crimped_fibers(1, n, 10.0, rng=1)[0] for n in names]
    plot_fibers(fibers, path, titles=[f"{n}: {PRESETS[n].look}" for n in names])


def cmd_presets(args) -> int:
    from ..crimp import PRESETS

    if args.plot:
        from ..io._atomic import writing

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
    from .. import io

    plan = _image_plan(args.plot, inputs=[args.file]) if args.plot else None
    agg = io.read(args.file)
    if args.plot:
        from ..io._atomic import writing
        from ..render.plots import plot_convergence

        with writing(plan):
            plot_convergence(agg, args.plot, title=args.file)
    if args.json:
        print(json_text({"measures": agg.measures, "params": agg.params}))
        return 0
    shape = agg.params.get("shape", {}).get("name", "?")
    print(f"{args.file}: {agg.n_fibers} fibers, {len(agg.points)} vertices, shape {shape}")
    _print_measures(agg.measures)
    return 0


def cmd_convert(args) -> int:
    from .. import io
    from ..io._atomic import writing
    from ..workflow import check_outputs, check_voxel_outputs, saved_shape, write_output

    plan = check_outputs(args.outputs, args, inputs=[args.input])
    agg = io.read(args.input)
    check_voxel_outputs(args.outputs, args, *agg.bounds(), agg.radii)
    shape = saved_shape(agg) if args.with_shape or args.voxel_shape else None
    with writing(plan) as written:
        for out in args.outputs:
            write_output(agg, out, args, shape)
        if not args.quiet:
            _print_written(written.targets)
    return 0


def cmd_cache(args) -> int:
    from .. import cache

    problem = cache.folder_problem()
    if problem is not None:
        raise FiberfillError(f"{problem}; set {cache.ENV} to a folder")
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


class _OneLine(logging.Formatter):
    """A library warning as one line, ``fiberfill: warning: ...`` (no traceback)."""

    def format(self, record) -> str:
        return f"fiberfill: warning: {_first_line(record.getMessage())}"


class _Stderr(logging.Handler):
    """Writes to the ``sys.stderr`` of the moment (a test's capture, a redirect)."""

    def emit(self, record) -> None:
        try:
            print(self.format(record), file=sys.stderr)
        except (OSError, ValueError):  # stderr closed or full: a warning is not worth more
            pass


def _warnings_as_lines(quiet: bool = False) -> None:
    """Print the library's warnings as one line each on stderr (none with ``-q``), except
    those whose content the command prints itself (``extra={"in_result": True}``: a fill
    fraction not reached, stats without the shape)."""
    logger = logging.getLogger("fiberfill")
    level = logging.ERROR if quiet else logging.WARNING
    for h in logger.handlers:
        if getattr(h, "_fiberfill_cli", False):
            h.setLevel(level)
            return
    handler = _Stderr()
    handler.setLevel(level)
    handler.setFormatter(_OneLine())
    handler.addFilter(lambda record: not getattr(record, "in_result", False))
    handler._fiberfill_cli = True
    logger.addHandler(handler)


class _Stdout:
    """Standard output for one command: a reader that has gone (``| head``) makes the rest
    of the report vanish, and a stream that cannot take it (a full disk, ``/dev/full``)
    is one line. The report is flushed before outputs replace the old ones
    (``_util.before_commit``), so a report that cannot be written keeps every old file."""

    def __init__(self, stream):
        self.stream = stream
        self.replaced = False  # whether a write group has gone on to rename its files

    def __getattr__(self, name):
        return getattr(self.stream, name)

    def _guarded(self, call, *args):
        try:
            return call(*args)
        except BrokenPipeError:
            with contextlib.suppress(OSError):  # Python's own last flush must not fail
                null = os.open(os.devnull, os.O_WRONLY)
                os.dup2(null, self.stream.fileno())
                os.close(null)
            self.stream = open(os.devnull, "w")  # noqa: SIM115 (lives as long as the command)
            return None
        except OSError as exc:
            done = "the outputs were written" if self.replaced else "no output file was replaced"
            raise FiberfillError(
                f"cannot write to standard output ({exc.strerror or exc}); {done}"
            ) from None

    def write(self, text):
        return self._guarded(self.stream.write, text)

    def flush(self):
        return self._guarded(self.stream.flush)

    def before_commit(self):
        self.flush()
        self.replaced = True


@contextlib.contextmanager
def _guarded_stdout():
    from .._util import before_commit

    real = sys.stdout
    sys.stdout = guarded = _Stdout(real)
    try:
        with before_commit(guarded.before_commit):
            yield
            guarded.flush()
    finally:
        sys.stdout = real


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


#: What an out-of-memory error says, by command: the largest arrays that command makes
#: and the options that size them (only options that command has).
_OUT_OF_MEMORY = {
    "fill": "; the largest arrays are the signed distance grid (--resolution, and the "
    "shape's size against --length) and the fibers (-n x --vertices, --tube-sides for tubes)",
    "stats": " reading or describing the aggregate; the largest arrays are the aggregate's "
    "own, the local fill grid (--cells) and the porosity probes (--probes)",
    "convert": " reading or writing the aggregate; the largest arrays are the aggregate's "
    "own and the outputs' (--tube-sides for tubes, --voxel-size for voxel images)",
    "info": " reading the aggregate",
    "render": " reading or rendering the aggregate (--width x --height, --samples)",
}


def _main(argv) -> int:
    from .._threads import ENV_PROBLEM
    from ..io._atomic import Terminated, sigterm_raises

    _unencodable_safe()
    parser = build_parser()
    args = parser.parse_args(argv)
    _warnings_as_lines(quiet=getattr(args, "quiet", False))
    try:
        if ENV_PROBLEM:
            raise FiberfillError(ENV_PROBLEM)
        with sigterm_raises(), _guarded_stdout():
            return args.func(args)
    except FiberfillError as exc:
        print(f"fiberfill: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        hint = _OUT_OF_MEMORY.get(getattr(args, "command", None), "")
        print(f"fiberfill: error: out of memory{hint}", file=sys.stderr)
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
