"""``fiberfill render``: looks, camera and light overrides, turntables (parsing and printing).

The looks, their defaults and every check live in ``render.looks``; this module only
turns the command line into its arguments and prints what was written.
"""

from __future__ import annotations

import sys


def _light_overrides(args, settings_of):
    """Look fields from --light-strength and --light-color, on top of the look's own."""
    out = {}
    if args.light_strength is not None or args.light_color is not None:
        base = settings_of()
        k = 1.0 if args.light_strength is None else args.light_strength
        if k < 0:
            from .._util import FiberfillError

            raise FiberfillError(f"--light-strength is {k:g}; it must be >= 0")
        out.update(key=base.key * k, fill=base.fill * k, rim=base.rim * k)
        if args.light_color is not None:
            out["key_color"] = tuple(args.light_color)
    return out


#: The render options that set a look's field (``render.looks.Look``), by option.
_LOOK_FIELDS = {"light_strength": "key", "light_color": "key_color", "background": "background",
                "floor_color": "floor_color", "aperture": "aperture",
                "focus": "focus_distance"}  # fmt: skip


def cmd_render(args) -> int:
    from .. import io
    from ..render import look_render, looks

    if args.look == "flat":  # say which option the flat look has not, by its flag
        from .. import settings as schema

        given = [schema.setting(option, "render").flag for option, field in _LOOK_FIELDS.items()
                 if getattr(args, option) is not None and field in looks.FLAT_IGNORES]  # fmt: skip
        if given:
            from .._util import FiberfillError

            raise FiberfillError(
                f"the flat look is plain white geometry and takes no {', '.join(given)}; use "
                "--look studio, floor or macro for lights, a backdrop and a lens"
            )
    from ..camera import check_image_size

    check_image_size(args.width, args.height)  # before the aggregate is read
    turntable = args.turntable is not None
    look_render.check_output_path(args.output, turntable=turntable)
    if args.preview:
        look_render.check_output_path(args.preview)
    overrides = dict(
        view=args.view,
        samples=args.samples,
        material=args.material,
        fov=args.fov,
        background=args.background,
        floor_color=args.floor_color,
        aperture=args.aperture,
        focus_distance=args.focus,
        exposure=args.exposure,
        fit=args.fit,
        denoise=args.denoise == "on",
    )
    settings = looks.look(args.look, **overrides)
    overrides |= _light_overrides(args, lambda: settings)
    settings = looks.look(args.look, **overrides)
    # The image, video and preview are outputs like any other: never the input, never a
    # device or a folder, written all or none.
    from ..io._atomic import plan_outputs, writing

    plan = plan_outputs([], images=[args.output, args.preview], inputs=[args.file])
    agg = io.read(args.file)
    with writing(plan):
        return _render(args, agg, settings, looks)


def _render(args, agg, settings, looks) -> int:
    from ..render import look_render

    turntable = args.turntable is not None
    common = dict(
        width=args.width,
        height=args.height,
        up=args.up,
        origin=args.camera,
        target=args.target,
        color=tuple(args.color) if args.color else None,
        radius=args.radius,
        ghost=args.ghost,
        variant=args.variant,
    )
    if args.preview:
        camera = looks.look_camera(
            agg, settings, width=args.width, height=args.height, up=args.up,
            origin=args.camera, target=args.target,
        )  # fmt: skip
        from ..render.preview import save_png

        save_png(look_render.look_preview(agg, camera, common["color"]), args.preview)
        if not args.quiet:
            print(f"wrote {args.preview} (preview of the same framing)")
    if turntable:
        bar = _progress_bar(args, args.turntable, "turntable", "frame")
        try:
            result = look_render.render_turntable(
                agg,
                args.output,
                args.turntable,
                settings,
                fps=args.fps,
                progress=(lambda done, total: bar.update(done - bar.n)) if bar else None,
                **common,
            )
        finally:
            if bar is not None:
                bar.close()
        if not args.quiet:
            print(
                f"wrote {args.output} ({args.turntable} frames, {args.width}x{args.height}, "
                f"{settings.samples} spp, look {settings.name}, Mitsuba {result.variant}, "
                f"{result.seconds:.1f} s)"
            )
        return 0
    bar = _progress_bar(args, settings.samples, "render", "sample")
    try:
        result = look_render.render_look_file(
            agg, args.output, look_name=settings,
            progress=(lambda done, total: bar.update(done - bar.n)) if bar else None, **common,
        )  # fmt: skip
    finally:
        if bar is not None:
            bar.close()
    if not args.quiet:
        denoised = ", denoised" if result.denoised else ""
        print(
            f"wrote {args.output} ({args.width}x{args.height}, {settings.samples} spp{denoised}, "
            f"look {settings.name}, exposure {result.exposure:.3g}, Mitsuba {result.variant}, "
            f"{result.seconds:.2f} s)"
        )
    return 0


def _progress_bar(args, total: int, what: str, unit: str):
    """A progress bar with the time left on stderr, shown once a render has run 2 s (on a
    terminal, unless --quiet)."""
    if args.quiet or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=what, unit=unit, leave=False, delay=2.0)
