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

__all__ = ["MATERIALS", "SceneOptions", "curves_text", "ghost_mesh", "scene_xml", "write"]

MATERIALS = ("hair", "diffuse")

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


def scene_xml(
    camera,
    curve_files: list[tuple[str, tuple]],
    options: SceneOptions,
    ghost_file: str | None = None,
    extent: float = 50.0,
) -> str:
    """The Mitsuba 3 scene XML.

    Parameters
    ----------
    camera : render.Camera
    curve_files : list of (filename, rgb)
        Curve files (relative to the XML file or absolute) and their fiber colour.
    options : SceneOptions
    ghost_file : str, optional
        A PLY mesh shown as a faint ghost.
    extent : float
        Size of the scene, to place the key light.
    """
    from xml.sax.saxutils import quoteattr  # here: it imports urllib and http (20 ms)

    right, up, forward = camera.basis()
    eye = np.asarray(camera.origin)
    target = np.asarray(camera.target)
    dist = float(np.linalg.norm(target - eye))
    # A big soft light above, left of and behind the camera: soft shadows, no glare.
    light_c = eye + (-0.6 * right + 1.2 * up - 0.4 * forward) * dist
    light_r = 0.35 * dist
    # Irradiance from the key light at the target ~ 1.2x that of the white environment.
    light_d = float(np.linalg.norm(light_c - target))
    key = 1.2 * (light_d / light_r) ** 2
    parts = [
        '<?xml version="1.0" encoding="utf-8"?>',
        "<!-- written by fiberfill: fibers as linear curves -->",
        '<scene version="3.0.0">',
        f'  <integrator type="path"><integer name="max_depth" value="{options.max_depth}"/>'
        "</integrator>",
        '  <sensor type="perspective">',
        f'    <float name="fov" value="{camera.fov:.7g}"/>',
        '    <string name="fov_axis" value="y"/>',
        f'    <float name="near_clip" value="{max(1e-4, 1e-3 * dist):.7g}"/>',
        f'    <float name="far_clip" value="{100 * (dist + extent):.7g}"/>',
        '    <transform name="to_world">',
        f'      <lookat origin="{_vec(camera.origin)}" target="{_vec(camera.target)}" '
        f'up="{_vec(camera.up)}"/>',
        "    </transform>",
        f'    <sampler type="independent"><integer name="sample_count" '
        f'value="{options.samples}"/></sampler>',
        '    <film type="hdrfilm">',
        f'      <integer name="width" value="{camera.width}"/>',
        f'      <integer name="height" value="{camera.height}"/>',
        '      <rfilter type="gaussian"/>',
        '      <string name="pixel_format" value="rgb"/>',
        "    </film>",
        "  </sensor>",
        '  <emitter type="constant"><rgb name="radiance" value="1, 1, 1"/></emitter>',
        '  <shape type="sphere">',
        f'    <point name="center" value="{_vec(light_c)}"/>',
        f'    <float name="radius" value="{light_r:.7g}"/>',
        f'    <emitter type="area"><rgb name="radiance" value="{key:.6g}, {key:.6g}, '
        f'{key * 0.97:.6g}"/></emitter>',
        "  </shape>",
    ]
    for i, (name, color) in enumerate(curve_files):
        parts += [
            f'  <shape type="linearcurve" id="fibers{i}">',
            f'    <string name="filename" value={quoteattr(name)}/>',
            f"    {_bsdf_xml(options.material, color)}",
            "  </shape>",
        ]
    if ghost_file is not None:
        parts += [
            '  <shape type="ply" id="ghost">',
            f'    <string name="filename" value={quoteattr(ghost_file)}/>',
            # Mostly transparent and slightly grey: the shape reads as a faint shadow on
            # the white background without hiding the fibers inside.
            '    <bsdf type="mask"><float name="opacity" value="0.06"/>',
            '      <bsdf type="diffuse"><rgb name="reflectance" value="0.3, 0.32, 0.36"/></bsdf>',
            "    </bsdf>",
            "  </shape>",
        ]
    parts.append("</scene>")
    return "\n".join(parts) + "\n"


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
        raise FiberfillError(
            "a ghost needs the filled shape's mesh, and this aggregate records none "
            "(built-in shape, or the mesh file moved); render without the ghost"
        )
    if camera is None:
        camera = scene_camera(aggregate, options, ghost)
    radii = (
        aggregate.radii if options.radius is None else np.full(aggregate.n_fibers, options.radius)
    )
    if options.min_pixel_width > 0:
        radii = np.maximum(radii, 0.5 * options.min_pixel_width / camera.pixels_per_unit_at_target)
    groups = fiber_groups(aggregate, options)
    written, curve_files = [path], []
    files = {}
    for i, (fibers, color) in enumerate(groups):
        suffix = "" if len(groups) == 1 else f"_{i}"
        name = f"{path.stem}_curves{suffix}.txt"
        if len(groups) == 1:
            pts = aggregate.points
        else:
            keep = np.repeat(np.isin(np.arange(aggregate.n_fibers), fibers), aggregate.counts)
            pts = aggregate.points[keep]
        files[name] = curves_text(pts, aggregate.counts[fibers], radii[fibers])
        curve_files.append((name, color))
    ghost_name = None
    if ghost is not None:
        import trimesh

        ghost_name = f"{path.stem}_ghost.ply"
        data = trimesh.Trimesh(ghost[0], ghost[1], process=False).export(file_type="ply")
        files[ghost_name] = data
    extent = float(np.ptp(aggregate.points, axis=0).max())
    xml = scene_xml(camera, curve_files, options, ghost_name, extent)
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
