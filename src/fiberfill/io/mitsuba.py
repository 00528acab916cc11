"""Mitsuba 3 scenes: the fibers as ``linearcurve`` shapes and an XML scene that frames them.

``write(aggregate, "scene.xml")`` writes the scene and, beside it, one curve file per fiber
colour (``scene_curves.txt``, or ``scene_curves_0.txt`` … for several colours): one
``x y z radius`` line per control point, a blank line between curves, the layout
Mitsuba's ``linearcurve`` plugin reads. Render it with ``mitsuba scene.xml`` or
``fiberfill render``, which builds its scene with this module.

The scene: a path tracer, a white environment (the white background of the paper's
figures) and a large soft key light above and behind the camera, a hair BSDF (Chiang et
al. 2016) or a dark diffuse material, and optionally the shape as a faint ghost.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._util import MAX_RADIUS, FiberfillError, atomic_path
from ..aggregate import Aggregate

__all__ = [
    "MATERIALS",
    "SceneOptions",
    "curves_text",
    "flat_scene_xml",
    "ghost_mesh",
    "scene_document",
    "scene_xml",
    "write",
]

MATERIALS = ("hair", "diffuse")

#: Why a ghost cannot be drawn (every renderer says it in these words).
NO_GHOST = (
    "a ghost needs the filled shape's mesh, and this aggregate records none "
    "(built-in shape, or the mesh file moved); render without the ghost"
)

#: Default fiber colours (linear RGB): dark grey-brown lint for "hair", near-black ink for
#: "diffuse", like the dark fibers of the paper's figures.
_DEFAULT_COLOR = {"hair": (0.12, 0.09, 0.07), "diffuse": (0.03, 0.03, 0.035)}
_HAIR_BETA_N = 0.3  # azimuthal roughness of the hair BSDF


@dataclass(frozen=True)
class SceneOptions:
    """How the scene looks.

    Parameters
    ----------
    view : str or (3,) float
        A named view (``render.VIEWS``) or a direction from the object to the camera.
    up : str
        World axis shown upwards: ``"x"``, ``"y"`` or ``"z"``.
    width, height : int
        Image size in pixels.
    samples : int
        Samples per pixel.
    material : str
        ``"hair"`` or ``"diffuse"``.
    color : (3,) float or None
        Linear RGB of the fibers in [0, 1]; None: the aggregate's colours or the default.
    radius : float or None
        Override of every fiber's radius; None: the aggregate's radii.
    min_pixel_width : float
        Fibers are drawn at least this many pixels wide (at the target's distance), so
        thin fibers do not vanish in small images; 0 disables it.
    ghost : bool
        Show the filled shape as a faint transparent surface (needs its mesh).
    fov : float
        Vertical field of view, degrees.
    max_depth : int
        Path length cap of the integrator.
    """

    view: str | tuple[float, float, float] = "front"
    up: str = "y"
    width: int = 800
    height: int = 600
    samples: int = 64
    material: str = "hair"
    color: tuple[float, float, float] | None = None
    radius: float | None = None
    min_pixel_width: float = 0.8
    ghost: bool = False
    fov: float = 30.0
    max_depth: int = 8

    def __post_init__(self):
        from ..camera import check_image_size, view_direction

        check_image_size(self.width, self.height)
        view_direction(self.view)
        if self.material not in MATERIALS:
            raise FiberfillError(
                f"material is {self.material!r}; choose one of {', '.join(MATERIALS)}"
            )
        s = self.samples
        if isinstance(s, bool) or not isinstance(s, int | np.integer) or not 1 <= s <= 1 << 16:
            raise FiberfillError(f"samples per pixel is {s!r}; it must be a whole number >= 1")
        if self.color is not None:
            c = np.asarray(self.color, float)
            if c.shape != (3,) or not np.all((c >= 0) & (c <= 1)):
                raise FiberfillError(
                    f"fiber colour is {self.color!r}; give three numbers in [0, 1] (linear RGB)"
                )
        if self.radius is not None and not (0 < self.radius <= MAX_RADIUS):
            raise FiberfillError(
                f"fiber radius is {self.radius!r}; it must be a number > 0 and <= {MAX_RADIUS:g}"
            )
        if not (math.isfinite(self.min_pixel_width) and self.min_pixel_width >= 0):
            raise FiberfillError(f"minimum pixel width is {self.min_pixel_width!r}; need >= 0")
        if not 1 <= self.max_depth <= 64:
            raise FiberfillError(f"max depth is {self.max_depth!r}; it must be in [1, 64]")


def curves_text(points: np.ndarray, counts: np.ndarray, radii: np.ndarray) -> str:
    """The ``linearcurve`` text of fibers.

    Parameters
    ----------
    points : (V, 3) float
    counts : (F,) int
        Vertices per fiber.
    radii : (F,) float
        Radius of each fiber.

    Returns
    -------
    str
        One ``x y z radius`` line per vertex, a blank line after each fiber.
    """
    counts = np.asarray(counts, np.int64)
    r = np.repeat(np.asarray(radii, float), counts)
    arr = np.column_stack([np.asarray(points, float).reshape(-1, 3), r])
    last = np.zeros(len(arr), bool)
    last[np.cumsum(counts) - 1] = True
    line = "%.7g %.7g %.7g %.6g\n"
    fmt = "".join(np.where(last, line + "\n", line).tolist())
    return fmt % tuple(arr.ravel().tolist())


def ghost_mesh(aggregate: Aggregate):
    """The filled shape's mesh, in the aggregate's coordinates, or None where unknown.

    Rebuilds the shape from ``params["shape"]`` (``shapes.shape_from_description``): the
    mesh file it names, scaled as recorded, or a shipped built-in mesh (``builtin:spot``).
    A mesh file that is there but changed or cannot be read is an error, not a missing
    ghost.

    Returns
    -------
    (vertices (V, 3) float64, faces (F, 3) int64) or None
    """
    from ..shapes import Mesh, shape_from_description

    desc = aggregate.params.get("shape", {}) if isinstance(aggregate.params, dict) else {}
    shape = shape_from_description(desc)
    if not isinstance(shape, Mesh):
        return None
    return shape.vertices, shape.faces


def _hair_sigma_a(color) -> np.ndarray:
    """Hair absorption (per fiber radius) that makes a lone fiber look about ``color``.

    Chiang et al.'s colour-to-absorption map is calibrated for dense hair, where light
    scatters through many fibers; these aggregates are sparse, so a single fiber's
    transmission must carry the colour, which takes a few times more absorption.
    """
    return -np.log(np.clip(np.asarray(color, float), 1e-3, 1.0)) * 1.5


def _bsdf_xml(material: str, color) -> str:
    if material == "hair":
        s = ", ".join(f"{x:.6g}" for x in _hair_sigma_a(color))
        return (
            '<bsdf type="hair">'
            f'<rgb name="sigma_a" value="{s}"/>'
            '<float name="longitudinal_roughness" value="0.35"/>'
            f'<float name="azimuthal_roughness" value="{_HAIR_BETA_N}"/>'
            "</bsdf>"
        )
    c = ", ".join(f"{x:.6g}" for x in color)
    return f'<bsdf type="diffuse"><rgb name="reflectance" value="{c}"/></bsdf>'


def _vec(v) -> str:
    return ", ".join(f"{float(x):.7g}" for x in v)


def fiber_groups(aggregate: Aggregate, options: SceneOptions) -> list[tuple[np.ndarray, tuple]]:
    """Fibers split by colour: ``[(fiber indices (k,), rgb), ...]`` (at most 16 colours)."""
    if options.color is not None or aggregate.colors is None:
        color = options.color or _DEFAULT_COLOR[options.material]
        return [(np.arange(aggregate.n_fibers), tuple(float(x) for x in color))]
    q = np.round(np.clip(aggregate.colors, 0, 1) * 15).astype(np.int64)
    keys, inverse = np.unique(q, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    return [
        (np.flatnonzero(inverse == k), tuple(float(x) for x in keys[k] / 15.0))
        for k in range(len(keys))
    ]


def scene_document(
    camera,
    *,
    comment: str,
    max_depth: int,
    samples: int,
    size: float,
    environment,
    shapes=(),
    curves=(),
    ghost=None,
    hide_emitters: bool = False,
    pixel_format: str = "rgb",
    lens: tuple[float, float] | None = None,
    aovs: str | None = None,
    pixel_filter: str = "gaussian",
) -> str:
    """The Mitsuba 3 scene XML: the one builder of every scene fiberfill writes (the flat
    scene of ``render.mitsuba`` and the export, and each look of ``render.looks``).

    Parameters
    ----------
    camera : render.Camera
    comment : str
        What wrote it (the XML comment after "written by fiberfill:").
    max_depth, samples : int
        The path tracer's path length cap, and samples per pixel.
    size : float
        Size of the scene: the far clip is 100 times the camera distance plus it.
    environment : (3,) float
        Linear RGB radiance of the uniform environment light.
    shapes : sequence of str
        Lights and other shapes (a floor), XML, after the environment.
    curves : sequence of (filename, bsdf xml)
        ``linearcurve`` files and the material of their fibers.
    ghost : (filename, opacity, (3,) float), optional
        A PLY mesh drawn as a faint ghost: a mask of that opacity over a diffuse
        reflectance.
    hide_emitters : bool
        Emitters seen directly render as background (the looks' alpha).
    pixel_format : str
        ``"rgb"`` or ``"rgba"`` (the looks composite a backdrop behind the alpha).
    lens : (aperture_radius, focus_distance), optional
        A thin lens instead of a pinhole.
    aovs : str, optional
        Render these Mitsuba ``aov`` channels of the first hits instead of the path
        tracer's light (``"al:albedo,nn:sh_normal"``: the denoiser's guides).
    pixel_filter : str
        The film's reconstruction filter: ``"gaussian"`` (smooth), or ``"box"`` (one
        pixel: the noise of neighbouring pixels stays apart, as a denoiser needs).
    """
    from xml.sax.saxutils import quoteattr  # here: it imports urllib and http (20 ms)

    dist = float(np.linalg.norm(np.subtract(camera.target, camera.origin)))
    hide = '<boolean name="hide_emitters" value="true"/>' if hide_emitters else ""
    path = f'<integer name="max_depth" value="{max_depth}"/>{hide}'
    if aovs:  # alone: an aov integrator around a path tracer takes twice as long
        aov = f'<string name="aovs" value={quoteattr(aovs)}/>'
        integrator = f'  <integrator type="aov">{aov}</integrator>'
    else:
        integrator = f'  <integrator type="path">{path}</integrator>'
    parts = [
        '<?xml version="1.0" encoding="utf-8"?>',
        f"<!-- written by fiberfill: {comment} -->",
        '<scene version="3.0.0">',
        integrator,
        f'  <sensor type="{"thinlens" if lens else "perspective"}">',
        f'    <float name="fov" value="{camera.fov:.7g}"/>',
        '    <string name="fov_axis" value="y"/>',
        f'    <float name="near_clip" value="{max(1e-4, 1e-3 * dist):.7g}"/>',
        f'    <float name="far_clip" value="{100 * (dist + size):.7g}"/>',
    ]
    if lens:
        parts += [
            f'    <float name="aperture_radius" value="{lens[0]:.7g}"/>',
            f'    <float name="focus_distance" value="{lens[1]:.7g}"/>',
        ]
    parts += [
        '    <transform name="to_world">',
        f'      <lookat origin="{_vec(camera.origin)}" target="{_vec(camera.target)}" '
        f'up="{_vec(camera.up)}"/>',
        "    </transform>",
        f'    <sampler type="independent"><integer name="sample_count" '
        f'value="{samples}"/></sampler>',
        '    <film type="hdrfilm">',
        f'      <integer name="width" value="{camera.width}"/>',
        f'      <integer name="height" value="{camera.height}"/>',
        f'      <rfilter type="{pixel_filter}"/>',
        f'      <string name="pixel_format" value="{pixel_format}"/>',
        "    </film>",
        "  </sensor>",
        f'  <emitter type="constant"><rgb name="radiance" value="{_vec(environment)}"/></emitter>',
        *shapes,
    ]
    for i, (name, bsdf) in enumerate(curves):
        parts += [
            f'  <shape type="linearcurve" id="fibers{i}">',
            f'    <string name="filename" value={quoteattr(name)}/>',
            f"    {bsdf}",
            "  </shape>",
        ]
    if ghost is not None:
        name, opacity, reflectance = ghost
        parts += [
            '  <shape type="ply" id="ghost">',
            f'    <string name="filename" value={quoteattr(name)}/>',
            f'    <bsdf type="mask"><float name="opacity" value="{opacity:.7g}"/>',
            f'      <bsdf type="diffuse"><rgb name="reflectance" value="{_vec(reflectance)}"/>'
            "</bsdf>",
            "    </bsdf>",
            "  </shape>",
        ]
    parts.append("</scene>")
    return "\n".join(parts) + "\n"


def _key_light_sphere(camera) -> str:
    """The flat scene's light: a big soft sphere above, left of and behind the camera
    (soft shadows, no glare), bright enough that its irradiance at the target is about
    1.2 times that of the white environment."""
    right, up, forward = camera.basis()
    eye = np.asarray(camera.origin)
    target = np.asarray(camera.target)
    dist = float(np.linalg.norm(target - eye))
    center = eye + (-0.6 * right + 1.2 * up - 0.4 * forward) * dist
    radius = 0.35 * dist
    key = 1.2 * (float(np.linalg.norm(center - target)) / radius) ** 2
    return "\n".join([
        '  <shape type="sphere">',
        f'    <point name="center" value="{_vec(center)}"/>',
        f'    <float name="radius" value="{radius:.7g}"/>',
        f'    <emitter type="area"><rgb name="radiance" value="{key:.6g}, {key:.6g}, '
        f'{key * 0.97:.6g}"/></emitter>',
        "  </shape>",
    ])  # fmt: skip


#: The flat scene's ghost: mostly transparent and slightly grey, so the shape reads as a
#: faint shadow on the white background without hiding the fibers inside.
_FLAT_GHOST = (0.06, (0.3, 0.32, 0.36))


def flat_scene_xml(
    camera,
    curves,
    *,
    max_depth: int,
    samples: int,
    extent: float = 50.0,
    ghost_file: str | None = None,
    aovs: str | None = None,
    pixel_filter: str = "gaussian",
) -> str:
    """The flat scene (the ``flat`` look, ``render.mitsuba``, the ``.xml`` export): a
    white environment and one soft key light; ``curves``, ``aovs`` and ``pixel_filter``
    as for ``scene_document``."""
    return scene_document(
        camera,
        comment="fibers as linear curves",
        max_depth=max_depth,
        samples=samples,
        size=extent,
        environment=(1.0, 1.0, 1.0),
        shapes=[_key_light_sphere(camera)],
        curves=curves,
        ghost=None if ghost_file is None else (ghost_file, *_FLAT_GHOST),
        aovs=aovs,
        pixel_filter=pixel_filter,
    )


def scene_xml(
    camera,
    curve_files: list[tuple[str, tuple]],
    options: SceneOptions,
    ghost_file: str | None = None,
    extent: float = 50.0,
) -> str:
    """The Mitsuba 3 scene XML of ``options`` (``flat_scene_xml``).

    Parameters
    ----------
    camera : render.Camera
    curve_files : list of (filename, rgb)
        Curve files (relative to the XML file or absolute) and their fiber colour.
    options : SceneOptions
    ghost_file : str, optional
        A PLY mesh shown as a faint ghost.
    extent : float
        Size of the scene (the far clip).
    """
    curves = [(name, _bsdf_xml(options.material, color)) for name, color in curve_files]
    return flat_scene_xml(camera, curves, max_depth=options.max_depth, samples=options.samples,
                          extent=extent, ghost_file=ghost_file)  # fmt: skip


def scene_camera(aggregate: Aggregate, options: SceneOptions, ghost=None):
    """The camera framing the fibers (and the ghost mesh, when shown)."""
    from ..camera import framing_camera

    pts = aggregate.points
    if ghost is not None:
        pts = np.concatenate([pts, ghost[0]])
    return framing_camera(
        pts,
        view=options.view,
        up=options.up,
        width=options.width,
        height=options.height,
        fov=options.fov,
    )


def scene_files(aggregate: Aggregate, stem: str, options: SceneOptions, camera, ghost=None):
    """The files beside a scene ``STEM.xml``: its curve files, by colour, and the ghost.

    Parameters
    ----------
    ghost : (vertices (V, 3), faces (F, 3)), optional
        The shape's mesh (``ghost_mesh``).

    Returns
    -------
    files : dict of name -> str or bytes
    curves : list of (filename, bsdf xml)
    ghost_name : str or None
    """
    radii = (
        aggregate.radii if options.radius is None else np.full(aggregate.n_fibers, options.radius)
    )
    if options.min_pixel_width > 0:
        radii = np.maximum(radii, 0.5 * options.min_pixel_width / camera.pixels_per_unit_at_target)
    groups = fiber_groups(aggregate, options)
    files, curves = {}, []
    for i, (fibers, color) in enumerate(groups):
        suffix = "" if len(groups) == 1 else f"_{i}"
        name = f"{stem}_curves{suffix}.txt"
        if len(groups) == 1:
            pts = aggregate.points
        else:
            keep = np.repeat(np.isin(np.arange(aggregate.n_fibers), fibers), aggregate.counts)
            pts = aggregate.points[keep]
        files[name] = curves_text(pts, aggregate.counts[fibers], radii[fibers])
        curves.append((name, _bsdf_xml(options.material, color)))
    ghost_name = None
    if ghost is not None:
        import trimesh

        ghost_name = f"{stem}_ghost.ply"
        files[ghost_name] = trimesh.Trimesh(ghost[0], ghost[1], process=False).export(
            file_type="ply"
        )
    return files, curves, ghost_name


def scene_extent(aggregate: Aggregate) -> float:
    """The largest side of the fibers' box: the flat scene's size."""
    return float(np.ptp(aggregate.points, axis=0).max())


def write_scene(
    aggregate: Aggregate, path: str | os.PathLike, options: SceneOptions, camera=None
) -> list[Path]:
    """Write the scene XML at ``path`` and its curve (and ghost) files beside it.

    Returns
    -------
    list of Path
        Every file written, the XML first.
    """
    path = Path(path)
    if aggregate.n_fibers == 0:
        raise FiberfillError("the aggregate has no fibers; there is nothing to render")
    ghost = ghost_mesh(aggregate) if options.ghost else None
    if options.ghost and ghost is None:
        raise FiberfillError(NO_GHOST)
    if camera is None:
        camera = scene_camera(aggregate, options, ghost)
    files, curves, ghost_name = scene_files(aggregate, path.stem, options, camera, ghost)
    xml = flat_scene_xml(camera, curves, max_depth=options.max_depth, samples=options.samples,
                         extent=scene_extent(aggregate), ghost_file=ghost_name)  # fmt: skip
    written = [path]
    for name, data in files.items():
        target = path.with_name(name)
        with atomic_path(target) as tmp:
            if isinstance(data, str):
                tmp.write_text(data)
            else:
                tmp.write_bytes(data)
        written.append(target)
    with atomic_path(path) as tmp:
        tmp.write_text(xml)
    return written


def write(aggregate: Aggregate, path, **options) -> None:
    """Write a Mitsuba 3 scene (``.xml``) and its curve files beside it.

    Parameters
    ----------
    aggregate : Aggregate
    path : path-like
        The scene file; curve files are named after it (``NAME_curves.txt``).
    **options
        Fields of ``SceneOptions``: view, up, width, height, samples, material, color,
        radius, min_pixel_width, ghost, fov, max_depth.
    """
    try:
        opts = SceneOptions(**options)
    except TypeError as exc:
        raise FiberfillError(f"Mitsuba scene options: {exc}") from None
    write_scene(aggregate, path, opts)
