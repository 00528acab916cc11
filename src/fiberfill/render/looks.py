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

from .._util import FiberfillError
from ..aggregate import Aggregate
from ..camera import Camera, view_direction
from ..io import mitsuba as mitsuba_io
from .fiber_materials import fiber_colors, fiber_materials, mean_albedo
from .look_camera import FIT_MARGINS, _up_vector, floor_height, focus_distance, look_camera

_vec = mitsuba_io._vec  # one number format in every scene

__all__ = [
    "LOOKS",
    "Look",
    "fiber_colors",
    "fiber_materials",
    "floor_albedo",
    "floor_height",
    "focus_distance",
    "look",
    "look_camera",
    "look_scene_xml",
    "mean_albedo",
]

log = logging.getLogger(__name__)

RGB = tuple[float, float, float]
#: Samples per pixel of every look: with the denoiser, within 2 grey levels RMS of a
#: 512-sample render (BENCHMARKS.md, "Render looks").
DEFAULT_SAMPLES = 16


@dataclass(frozen=True)
class Look:
    """The settings of one look; ``look(name, **overrides)`` builds a checked one.

    Parameters
    ----------
    name : str
        ``"studio"``, ``"floor"``, ``"macro"`` or ``"flat"``.
    view : str or (3,) float
        A named view (``render.VIEWS``), a direction from the aggregate to the camera, or
        ``"auto"``: the look's own direction (``LOOK_VIEWS``) turned about the up axis by
        the multiple of 45 degrees that shows the aggregate largest (a cow from the side,
        not head on); the look's own unless another shows it 15 % larger.
    fov : float
        Vertical field of view, degrees.
    zoom : float
        1 frames the whole aggregate; ``k`` moves the camera ``k`` times closer (macro).
    lift : float
        Shift of the default target up the image, as a fraction of the framed half-height.
    fit : str
        ``"tight"`` (the aggregate and its ghost fill the frame, a thin border) or
        ``"loose"`` (room around them): the margin, unless ``margin`` is given.
    margin : float or None
        Empty border around what is drawn (the aggregate and the ghost), a fraction of
        the image half-size; None: the fit's (``FIT_MARGINS``, plus ``floor_margin``).
    samples : int
        Samples per pixel.
    background : (3,) float or None
        Linear RGB seen behind the fibers (not a light); None: chosen against the
        aggregate once it is exposed (``develop.backdrop_for``), dark behind a light
        aggregate, light behind a dark one.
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
    floor_color : (3,) float or None
        Linear RGB albedo of the floor; None: a dark floor under light fibers, a light
        one under dark fibers (``floor_albedo``).
    aperture : float
        Lens radius as a fraction of the focus distance; 0 is a pinhole (all sharp).
    focus_distance : float or None
        Distance from the camera to the sharp plane; None: the fibers nearest the image
        centre (the macro look's focus).
    exposure : float or None
        Linear scale of the image before the sRGB conversion; None: automatic, the
        aggregate's median luminance to ``develop.TARGET_MEDIAN`` with at most 1 % of its
        pixels clipped (the flat look's default is 1: white stays white).
    denoise : bool
        Denoise the render with Intel Open Image Denoise (``pyoidn``), guided by its albedo
        and normal; where pyoidn is missing or fails, the plain render, said once.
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
    view: str | tuple[float, float, float] = "auto"
    fov: float = 30.0
    zoom: float = 1.0
    lift: float = 0.0
    fit: str = "tight"
    margin: float | None = None
    samples: int = DEFAULT_SAMPLES
    background: RGB | None = None
    environment: RGB = (0.25, 0.25, 0.25)
    key: float = 1.0
    key_color: RGB = (1.0, 0.97, 0.92)
    fill: float = 0.3
    fill_color: RGB = (0.85, 0.92, 1.0)
    rim: float = 0.0
    rim_color: RGB = (1.0, 1.0, 1.0)
    key_size: float = 0.8
    floor: bool = False
    floor_color: RGB | None = None
    aperture: float = 0.0
    focus_distance: float | None = None
    exposure: float | None = None
    denoise: bool = True
    min_pixel_width: float = 0.5
    max_depth: int = 12
    material: str = "hair"
    matte: float = 0.5

    def __post_init__(self):
        if self.name not in LOOKS:
            raise FiberfillError(f"look is {self.name!r}; use one of {', '.join(LOOKS)}")
        if not (isinstance(self.view, str) and self.view == "auto"):
            view_direction(self.view)
        if not 1.0 <= self.fov <= 150.0:
            raise FiberfillError(f"field of view is {self.fov} degrees; it must be in [1, 150]")
        s = self.samples
        if isinstance(s, bool) or not isinstance(s, int | np.integer) or not 1 <= s <= 1 << 16:
            raise FiberfillError(f"samples per pixel is {s!r}; it must be a whole number >= 1")
        for key in ("zoom", "key_size", "exposure"):
            v = getattr(self, key)
            if key == "exposure" and v is None:
                continue
            if not (math.isfinite(v) and v > 0):
                raise FiberfillError(f"{key.replace('_', ' ')} is {v!r}; it must be > 0")
        for key in ("key", "fill", "rim", "aperture", "min_pixel_width"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0):
                raise FiberfillError(f"{key.replace('_', ' ')} is {v!r}; it must be >= 0")
        if not 0 <= self.matte <= 1:
            raise FiberfillError(f"matte is {self.matte!r}; it must be in [0, 1]")
        if self.fit not in FIT_MARGINS:
            raise FiberfillError(f"fit is {self.fit!r}; use one of {', '.join(FIT_MARGINS)}")
        if self.margin is not None and not 0 <= self.margin < 0.9:
            raise FiberfillError(f"margin is {self.margin!r}; it must be in [0, 0.9)")
        if not isinstance(self.denoise, bool | np.bool_):
            raise FiberfillError(f"denoise is {self.denoise!r}; it must be True or False")
        for key in ("background", "environment", "key_color", "fill_color", "rim_color",
                    "floor_color"):  # fmt: skip
            if getattr(self, key) is None and key in ("background", "floor_color"):
                continue
            c = np.asarray(getattr(self, key), float)
            if c.shape != (3,) or not np.all(np.isfinite(c) & (c >= 0)):
                raise FiberfillError(
                    f"{key.replace('_', ' ')} is {getattr(self, key)!r}; give three numbers "
                    ">= 0 (linear RGB)"
                )
        if self.floor_color is not None and max(self.floor_color) > 1:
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

    @property
    def framing_margin(self) -> float:
        """The margin used: ``margin``, or the fit's (a floor look keeps room for its
        shadow)."""
        if self.margin is not None:
            return self.margin
        return FIT_MARGINS[self.fit]


#: The shipped looks, by name; ``flat`` is ``render.mitsuba``'s scene.
LOOKS = ("studio", "floor", "macro", "flat")
#: The lit looks' fiber colour where neither the aggregate nor the user gives one: a
#: light undyed wool, which reads against the dark backdrop and shows its shading.
LIT_FIBER_COLOR = (0.62, 0.52, 0.40)
#: The settings of a look that the flat look (render.mitsuba's plain scene) has not.
FLAT_IGNORES = frozenset(
    {"background", "environment", "key", "fill", "rim", "key_color", "fill_color",
     "rim_color", "key_size", "floor", "floor_color", "aperture", "focus_distance", "matte"}
)  # fmt: skip

_LOOKS: dict[str, dict] = {
    "studio": dict(
        environment=(0.14, 0.14, 0.15),
        key=1.3,
        fill=0.35,
        rim=1.2,
    ),
    "floor": dict(
        environment=(0.16, 0.17, 0.19),
        key=1.4,
        key_size=1.6,
        fill=0.25,
        rim=0.5,
        floor=True,
    ),
    "macro": dict(
        fov=25.0,
        zoom=2.2,
        environment=(0.05, 0.05, 0.055),
        key=1.5,
        key_size=0.5,
        fill=0.2,
        rim=1.5,
        aperture=0.03,
    ),
    "flat": dict(max_depth=8, min_pixel_width=0.8, matte=0.0, exposure=1.0),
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


def floor_albedo(fiber_albedo: float) -> RGB:
    """The automatic floor under fibers of mean albedo ``fiber_albedo``: a dark warm
    floor under light fibers, a light one under dark fibers (16 times apart: thin fibers
    send back less of the light than a floor of their albedo)."""
    a = fiber_albedo / 16.0 if fiber_albedo >= 0.2 else min(0.7, 8.0 * fiber_albedo + 0.1)
    return (a * 1.15, a, a * 0.82)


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
    aovs: str | None = None,
) -> str:
    """The Mitsuba 3 scene of a look (``io.mitsuba.scene_document``; ``flat`` is the
    scene of ``render.mitsuba``, ``io.mitsuba.flat_scene_xml``). The ghost is not in it:
    ``look_render`` lays it over the render (``develop.ghost_over``).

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
    aovs : str, optional
        Mitsuba ``aov`` channels instead of the light (the denoiser's albedo and normal).

    The film's filter is a one-pixel box, as the denoiser needs (a wider filter spreads
    each sample's noise over its neighbours, where the denoiser takes it for detail).
    """
    if settings.name == "flat":
        return mitsuba_io.flat_scene_xml(
            camera, curve_files, max_depth=settings.max_depth, samples=settings.samples,
            extent=mitsuba_io.scene_extent(aggregate), aovs=aovs, pixel_filter="box",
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
        if settings.floor_color is None:
            raise FiberfillError("the floor's colour is not chosen yet (look_render does it)")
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
        hide_emitters=True,
        pixel_format="rgba",
        lens=lens,
        aovs=aovs,
        pixel_filter="box",
    )
