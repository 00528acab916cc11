"""Looks: lit Mitsuba scenes that read as photographs of fibers.

A look is a small frozen bundle of settings (``Look``): where the camera sits, how wide it
sees, which lights shine from where, what is behind the fibers and whether they rest on a
floor. Four ship:

``studio``
    A soft key light above and left of the camera, a weaker cool fill from the right,
    a rim light from behind that makes the fiber edges glow, a dim environment, a grey
    backdrop.
``floor``
    The aggregate resting on a floor at its lowest point, seen from a little above; a
    large soft light overhead casts contact shadows under it.
``macro``
    A close-up of the aggregate's front with a thin lens: the fibers at the focus are
    sharp, the ones behind blur (depth of field); raking key light, dark backdrop.
``flat``
    The scene of ``render.mitsuba`` (white environment, one soft key light): the
    geometry, unlit by art.

Fibers are Mitsuba ``linearcurve`` tubes with their own radius and a hair BSDF (Chiang et
al. 2016) per fiber kind: its absorption comes from the kind's colour, or from its
melanin where the recipe gives one. The backdrop is composited behind the render's alpha,
so its colour does not light the scene; the environment light is set apart.

Every setting of a look can be overridden (``look("studio", samples=64, fov=20)``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, fields

import numpy as np

from .._util import MAX_COORDINATE, FiberfillError
from ..aggregate import Aggregate
from ..camera import _UP, Camera, check_image_size, framing_camera, view_direction
from ..io import mitsuba as mitsuba_io

__all__ = [
    "LOOKS",
    "Look",
    "fiber_materials",
    "floor_height",
    "focus_distance",
    "look",
    "look_camera",
    "look_scene_xml",
]

log = logging.getLogger(__name__)

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class Look:
    """The settings of one look; ``look(name, **overrides)`` builds a checked one.

    Parameters
    ----------
    name : str
        ``"studio"``, ``"floor"``, ``"macro"`` or ``"flat"``.
    view : str or (3,) float
        A named view (``render.VIEWS``) or a direction from the aggregate to the camera.
    fov : float
        Vertical field of view, degrees.
    zoom : float
        1 frames the whole aggregate; ``k`` moves the camera ``k`` times closer (macro).
    lift : float
        Shift of the default target up the image, as a fraction of the framed half-height:
        the macro look aims at the aggregate's upper edge, where fibers stand out
        against the backdrop.
    margin : float
        Empty border around the framed aggregate, a fraction of the image half-size.
    samples : int
        Samples per pixel.
    background : (3,) float
        Linear RGB seen behind the fibers (not a light).
    environment : (3,) float
        Linear RGB radiance of the uniform environment light (the fill from all around).
    key, fill, rim : float
        Strength of each light: the radiance a white matte card facing it would reflect.
        0 turns a light off.
    key_color, fill_color, rim_color : (3,) float
        Light colours, linear RGB.
    key_size : float
        Side of the (square) key light, in units of the aggregate's size: larger is softer.
    floor : bool
        Put a floor under the aggregate at its lowest point.
    floor_color : (3,) float
        Linear RGB albedo of the floor.
    aperture : float
        Lens radius as a fraction of the focus distance; 0 is a pinhole (all sharp).
    focus_distance : float or None
        Distance from the camera to the sharp plane; None: the fibers nearest the image
        centre (the macro look's focus).
    exposure : float
        Linear scale of the image before the sRGB conversion.
    min_pixel_width : float
        Fibers are drawn at least this many pixels wide; 0: their real radius.
    max_depth : int
        Path length cap (light fibers scatter light through many bounces).
    material : str
        ``"hair"`` (the hair BSDF) or ``"diffuse"``.
    matte : float
        In [0, 1]: the share of the hair BSDF replaced by diffuse reflection in the
        fiber's colour (textile fibers are rough; 0 is pure hair).
    """

    name: str
    view: str | tuple[float, float, float] = "front"
    fov: float = 30.0
    zoom: float = 1.0
    lift: float = 0.0
    margin: float = 0.06
    samples: int = 64
    background: RGB = (1.0, 1.0, 1.0)
    environment: RGB = (0.25, 0.25, 0.25)
    key: float = 1.0
    key_color: RGB = (1.0, 0.97, 0.92)
    fill: float = 0.3
    fill_color: RGB = (0.85, 0.92, 1.0)
    rim: float = 0.0
    rim_color: RGB = (1.0, 1.0, 1.0)
    key_size: float = 0.8
    floor: bool = False
    floor_color: RGB = (0.3, 0.3, 0.3)
    aperture: float = 0.0
    focus_distance: float | None = None
    exposure: float = 1.0
    min_pixel_width: float = 0.5
    max_depth: int = 12
    material: str = "hair"
    matte: float = 0.5

    def __post_init__(self):
        if self.name not in LOOKS:
            raise FiberfillError(f"look is {self.name!r}; use one of {', '.join(LOOKS)}")
        view_direction(self.view)
        if not 1.0 <= self.fov <= 150.0:
            raise FiberfillError(f"field of view is {self.fov} degrees; it must be in [1, 150]")
        s = self.samples
        if isinstance(s, bool) or not isinstance(s, int | np.integer) or not 1 <= s <= 1 << 16:
            raise FiberfillError(f"samples per pixel is {s!r}; it must be a whole number >= 1")
        for key in ("zoom", "key_size", "exposure"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0):
                raise FiberfillError(f"{key.replace('_', ' ')} is {v!r}; it must be > 0")
        for key in ("key", "fill", "rim", "aperture", "min_pixel_width"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0):
                raise FiberfillError(f"{key.replace('_', ' ')} is {v!r}; it must be >= 0")
        if not 0 <= self.matte <= 1:
            raise FiberfillError(f"matte is {self.matte!r}; it must be in [0, 1]")
        if not 0 <= self.margin < 0.9:
            raise FiberfillError(f"margin is {self.margin!r}; it must be in [0, 0.9)")
        for key in ("background", "environment", "key_color", "fill_color", "rim_color",
                    "floor_color"):  # fmt: skip
            c = np.asarray(getattr(self, key), float)
            if c.shape != (3,) or not np.all(np.isfinite(c) & (c >= 0)):
                raise FiberfillError(
                    f"{key.replace('_', ' ')} is {getattr(self, key)!r}; give three numbers "
                    ">= 0 (linear RGB)"
                )
        if max(self.floor_color) > 1:
            raise FiberfillError(f"floor colour is {self.floor_color!r}; albedo must be <= 1")
        if self.focus_distance is not None and not (
            math.isfinite(self.focus_distance) and self.focus_distance > 0
        ):
            raise FiberfillError(f"focus distance is {self.focus_distance!r}; it must be > 0")
        if not 1 <= self.max_depth <= 64:
            raise FiberfillError(f"max depth is {self.max_depth!r}; it must be in [1, 64]")
        if self.material not in mitsuba_io.MATERIALS:
            raise FiberfillError(
                f"material is {self.material!r}; choose one of {', '.join(mitsuba_io.MATERIALS)}"
            )


#: The shipped looks, by name; ``flat`` is ``render.mitsuba``'s scene.
LOOKS = ("studio", "floor", "macro", "flat")
#: The settings of a look that the flat look (render.mitsuba's plain scene) has not.
FLAT_IGNORES = frozenset(
    {"background", "environment", "key", "fill", "rim", "key_color", "fill_color",
     "rim_color", "key_size", "floor", "floor_color", "aperture", "focus_distance", "matte"}
)  # fmt: skip

_LOOKS: dict[str, dict] = {
    "studio": dict(
        view=(0.35, 0.25, 1.0),
        samples=64,
        background=(0.05, 0.05, 0.055),
        environment=(0.14, 0.14, 0.15),
        key=1.3,
        fill=0.35,
        rim=1.2,
    ),
    "floor": dict(
        view=(0.3, 0.55, 1.0),
        margin=0.22,
        samples=64,
        background=(0.5, 0.5, 0.5),
        environment=(0.16, 0.17, 0.19),
        key=1.4,
        key_size=1.6,
        fill=0.25,
        rim=0.5,
        floor=True,
        floor_color=(0.28, 0.19, 0.12),
    ),
    "macro": dict(
        view=(0.25, 0.15, 1.0),
        fov=25.0,
        zoom=2.2,
        lift=0.62,
        samples=64,
        background=(0.02, 0.02, 0.025),
        environment=(0.05, 0.05, 0.055),
        key=1.5,
        key_size=0.5,
        fill=0.2,
        rim=1.5,
        aperture=0.03,
    ),
    "flat": dict(samples=64, max_depth=8, min_pixel_width=0.8),
}


def look(name: str = "studio", **overrides) -> Look:
    """The look ``name`` with some of its settings replaced.

    Parameters
    ----------
    name : str
        One of ``LOOKS``.
    **overrides
        Fields of ``Look``; None values are ignored (not given).

    Returns
    -------
    Look

    Examples
    --------
    >>> look("macro", samples=16).samples
    16
    """
    if name not in _LOOKS:
        raise FiberfillError(f"look is {name!r}; use one of {', '.join(LOOKS)}")
    known = {f.name for f in fields(Look)} - {"name"}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise FiberfillError(f"unknown look settings {unknown}; known: {', '.join(sorted(known))}")
    given = {k: v for k, v in overrides.items() if v is not None}
    ignored = sorted(set(given) & FLAT_IGNORES) if name == "flat" else []
    if ignored:
        raise FiberfillError(
            f"the flat look is plain white geometry and has no {', '.join(ignored)}; use "
            "the studio, floor or macro look for lights, a backdrop and a lens"
        )
    for k, v in given.items():
        if isinstance(v, list | np.ndarray):
            given[k] = tuple(float(x) for x in v)
    return Look(name=name, **(_LOOKS[name] | given))


def _up_vector(up) -> np.ndarray:
    if isinstance(up, str):
        if up.lower() not in _UP:
            raise FiberfillError(f"up axis is {up!r}; use x, y or z")
        return np.array(_UP[up.lower()])
    v = np.asarray(up, float)
    return v / np.linalg.norm(v)


def floor_height(aggregate: Aggregate, up="y") -> float:
    """Height along ``up`` of the floor the aggregate rests on: its lowest point.

    The lowest of the fibers' vertices (less their radius) and of the shape's recorded
    bounds, so that no fiber pokes through the floor.
    """
    u = _up_vector(up)
    pts = np.asarray(aggregate.points, float)
    h = float(np.min(pts @ u)) - float(np.max(aggregate.radii, initial=0.0))
    bounds = (aggregate.params or {}).get("shape", {}).get("bounds")
    if bounds is not None:
        lo, hi = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
        corners = np.array([[(lo, hi)[(i >> k) & 1][k] for k in range(3)] for i in range(8)])
        h = min(h, float(np.min(corners @ u)))
    return h


def look_camera(
    aggregate: Aggregate,
    settings: Look,
    *,
    width: int = 800,
    height: int = 600,
    up="y",
    origin=None,
    target=None,
) -> Camera:
    """The camera of a look: framing the aggregate from the look's view, or where told.

    Parameters
    ----------
    aggregate : Aggregate
    settings : Look
    width, height : int
        Image size in pixels.
    up : str or (3,) float
        The world axis shown upwards.
    origin, target : (3,) float, optional
        Camera position and the point it looks at; default: the look's framing (target:
        the centre of the aggregate's framing).

    Returns
    -------
    Camera
    """
    check_image_size(width, height)
    base = framing_camera(
        aggregate.points,
        view=settings.view,
        up=up,
        width=width,
        height=height,
        fov=settings.fov,
        margin=settings.margin,
    )
    if target is None:
        half = base.height / (2.0 * base.pixels_per_unit_at_target)
        tgt = np.asarray(base.target, float) + settings.lift * half * np.asarray(base.up, float)
    else:
        tgt = np.asarray(target, float)
    if origin is None:
        back = np.subtract(base.origin, base.target)
        eye = tgt + back / settings.zoom
    else:
        eye = np.asarray(origin, float)
    for what, v in (("camera target", tgt), ("camera position", eye)):
        if v.shape != (3,) or not np.isfinite(v).all():
            raise FiberfillError(f"{what} is {v.tolist()!r}; give three finite numbers")
        # Beyond it, the framing's offset is lost to rounding (position == target).
        if not np.abs(v).max() <= MAX_COORDINATE:
            raise FiberfillError(
                f"{what} is {v.tolist()!r}; give coordinates of at most {MAX_COORDINATE:g}"
            )
    d = tgt - eye
    if not np.linalg.norm(d) > 1e-9:
        raise FiberfillError("camera position and target are the same point; move one")
    up_v = _up_vector(up)
    if abs(float(np.dot(up_v, d))) > 0.99 * np.linalg.norm(d):
        up_v = np.asarray(base.up, float)
        if abs(float(np.dot(up_v, d))) > 0.99 * np.linalg.norm(d):
            up_v = np.roll(up_v, 1)
    return Camera(
        origin=tuple(float(x) for x in eye),
        target=tuple(float(x) for x in tgt),
        up=tuple(float(x) for x in up_v),
        fov=settings.fov,
        width=int(width),
        height=int(height),
    )


def focus_distance(aggregate: Aggregate, camera: Camera) -> float:
    """Distance to the fibers nearest the camera around the image centre.

    The 10th percentile of the depth of the vertices that project into the central fifth
    of the image; the target's distance where none does.
    """
    uv, depth = camera.project(aggregate.points)
    cx, cy = 0.5 * camera.width, 0.5 * camera.height
    r = 0.1 * min(camera.width, camera.height)
    near = (np.abs(uv[:, 0] - cx) < 2 * r) & (np.abs(uv[:, 1] - cy) < r) & (depth > 0)
    if near.sum() < 8:
        return float(np.linalg.norm(np.subtract(camera.target, camera.origin)))
    return float(np.percentile(depth[near], 10))


_vec = mitsuba_io._vec  # one number format in every scene


def _hair_xml(color=None, melanin=None, matte: float = 0.0) -> str:
    """A hair BSDF coloured by linear RGB ``color`` or by ``melanin`` (eu, pheo), blended
    with a share ``matte`` of diffuse reflection in ``color``."""
    if melanin is not None:
        eu, pheo = melanin
        absorb = (
            f'<float name="eumelanin" value="{eu:.6g}"/>'
            f'<float name="pheomelanin" value="{pheo:.6g}"/>'
        )
    else:
        s = _vec(mitsuba_io._hair_sigma_a(color))
        absorb = f'<rgb name="sigma_a" value="{s}"/>'
    hair = (
        f'<bsdf type="hair">{absorb}'
        '<float name="longitudinal_roughness" value="0.3"/>'
        '<float name="azimuthal_roughness" value="0.35"/></bsdf>'
    )
    if matte <= 0 or color is None:
        return hair
    # Textile fibers are rough ribbons, not glossy hair: part of the light comes back
    # diffusely from the surface, in the fiber's colour.
    return (
        f'<bsdf type="blendbsdf"><float name="weight" value="{matte:.4g}"/>{hair}'
        f'<bsdf type="diffuse"><rgb name="reflectance" value="{_vec(color)}"/></bsdf></bsdf>'
    )


def _kind_melanin(kind: dict):
    """``(eumelanin, pheomelanin)`` from a recipe kind's dict, or None when it has none."""
    m = kind.get("melanin")
    if m is None and ("eumelanin" in kind or "pheomelanin" in kind):
        m = (kind.get("eumelanin", 0.0), kind.get("pheomelanin", 0.0))
    if m is None:
        return None
    m = np.atleast_1d(np.asarray(m, float))
    return (float(m[0]), float(m[1]) if len(m) > 1 else 0.0)


def fiber_materials(
    aggregate: Aggregate, color=None, material="hair", matte: float = 0.0
) -> list[tuple]:
    """Fibers split by material: ``[(fiber indices (k,), bsdf xml), ...]``.

    One group per recipe kind (its colour, or its melanin), else per colour; ``color``
    overrides all of them.
    """
    kinds = (aggregate.params or {}).get("kinds") or []
    if color is None and aggregate.kinds is not None and len(kinds) > 1:
        groups = []
        for k, kind in enumerate(kinds):
            idx = np.flatnonzero(aggregate.kinds == k)
            if len(idx) == 0:
                continue
            rgb = kind.get("color")
            if rgb is None and aggregate.colors is not None:
                rgb = aggregate.colors[idx[0]]
            rgb = tuple(float(x) for x in (rgb if rgb is not None else (0.3, 0.3, 0.3)))
            groups.append((idx, rgb, _kind_melanin(kind)))
    else:
        opts = mitsuba_io.SceneOptions(material=material, color=color, width=8, height=8)
        groups = [(idx, rgb, None) for idx, rgb in mitsuba_io.fiber_groups(aggregate, opts)]
        if len(kinds) == 1 and color is None:
            groups = [(g[0], g[1], _kind_melanin(kinds[0])) for g in groups]
    out = []
    for idx, rgb, mel in groups:
        if material == "diffuse":
            xml = f'<bsdf type="diffuse"><rgb name="reflectance" value="{_vec(rgb)}"/></bsdf>'
        else:
            xml = _hair_xml(rgb, mel, matte)
        out.append((idx, xml))
    return out


def _frame(camera: Camera, up) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(right, up, back)`` around the target: world up, the camera's horizontal right,
    and the horizontal direction towards the camera."""
    u = _up_vector(up)
    right, _, forward = camera.basis()
    back = -forward - np.dot(-forward, u) * u
    if np.linalg.norm(back) < 1e-6:  # looking straight down or up
        back = np.cross(right, u)
    back /= np.linalg.norm(back)
    return np.cross(u, back), u, back


def _light_xml(center, target, size, radiance, up_hint) -> str:
    up_hint = np.asarray(up_hint, float)
    if abs(np.dot(up_hint, np.subtract(target, center))) > 0.99 * np.linalg.norm(
        np.subtract(target, center)
    ):
        up_hint = np.roll(up_hint, 1)
    h = 0.5 * size
    return (
        '  <shape type="rectangle">\n'
        f'    <transform name="to_world"><scale x="{h:.7g}" y="{h:.7g}"/>'
        f'<lookat origin="{_vec(center)}" target="{_vec(target)}" up="{_vec(up_hint)}"/>'
        "</transform>\n"
        f'    <emitter type="area"><rgb name="radiance" value="{_vec(radiance)}"/></emitter>\n'
        "  </shape>"
    )


def look_scene_xml(
    aggregate: Aggregate,
    camera: Camera,
    settings: Look,
    curve_files: list[tuple[str, str]],
    *,
    up="y",
    focus: float | None = None,
    ghost: str | None = None,
) -> str:
    """The Mitsuba 3 scene of a look (``io.mitsuba.scene_document``; ``flat`` is the
    scene of ``render.mitsuba``, ``io.mitsuba.flat_scene_xml``).

    Parameters
    ----------
    aggregate : Aggregate
        Only its bounds are used (light placement, the floor, the far clip).
    camera : Camera
    settings : Look
    curve_files : list of (filename, bsdf xml)
        ``linearcurve`` files and the material of their fibers.
    up : str or (3,) float
    focus : float, optional
        Focus distance of the thin lens (used when ``settings.aperture > 0``).
    ghost : str, optional
        A PLY mesh of the shape, drawn as a faint ghost.
    """
    if settings.name == "flat":
        return mitsuba_io.flat_scene_xml(
            camera, curve_files, max_depth=settings.max_depth, samples=settings.samples,
            extent=mitsuba_io.scene_extent(aggregate), ghost_file=ghost,
        )  # fmt: skip
    pts = np.asarray(aggregate.points, float)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    center = 0.5 * (lo + hi)
    size = max(float(np.linalg.norm(hi - lo)), 1e-6)
    dist = float(np.linalg.norm(np.subtract(camera.target, camera.origin)))
    r, u, b = _frame(camera, up)
    lens = None
    if settings.aperture > 0:
        f = focus if focus is not None else dist
        lens = (settings.aperture * f, f)
    # Lights relative to the camera: key above-left-front, fill right-front, rim behind.
    # A square light of side s at distance d facing the target gives irradiance
    # ~ L s^2 / d^2; a white matte card facing it reflects E / pi = strength.
    lights = [
        (settings.key, settings.key_color, -0.6 * r + 1.3 * u + 0.7 * b, settings.key_size),
        (settings.fill, settings.fill_color, 1.0 * r + 0.25 * u + 0.8 * b, 1.2),
        (settings.rim, settings.rim_color, 0.35 * r + 0.9 * u - 1.0 * b, 0.6),
    ]
    shapes = []
    for strength, color, direction, side in lights:
        if strength <= 0:
            continue
        d = 2.2 * size
        c = center + d * direction / np.linalg.norm(direction)
        s = side * size
        radiance = np.asarray(color, float) * strength * math.pi * d**2 / s**2
        shapes.append(_light_xml(c, center, s, radiance, u))
    if settings.floor:
        h = floor_height(aggregate, up)
        fc = center - (float(center @ u) - h) * u
        half = 60.0 * (dist + size)
        shapes.append("\n".join([
            '  <shape type="rectangle" id="floor">',
            f'    <transform name="to_world"><scale x="{half:.7g}" y="{half:.7g}"/>'
            f'<lookat origin="{_vec(fc)}" target="{_vec(fc + u)}" up="{_vec(b)}"/></transform>',
            f'    <bsdf type="diffuse"><rgb name="reflectance" '
            f'value="{_vec(settings.floor_color)}"/></bsdf>',
            "  </shape>",
        ]))  # fmt: skip
    return mitsuba_io.scene_document(
        camera,
        comment=f"look {settings.name}",
        max_depth=settings.max_depth,
        samples=settings.samples,
        size=size,
        environment=settings.environment,
        shapes=shapes,
        curves=curve_files,
        ghost=None if ghost is None else (ghost, *_LOOK_GHOST),
        hide_emitters=True,
        pixel_format="rgba",
        lens=lens,
    )


#: The looks' ghost: a little more opaque and greyer than the flat scene's, against their
#: darker backdrops.
_LOOK_GHOST = (0.08, (0.5, 0.5, 0.5))
