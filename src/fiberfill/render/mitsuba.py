"""Physically based renders of an aggregate with Mitsuba 3.

The scene comes from ``io.mitsuba`` (fibers as ``linearcurve`` shapes with their radii, a
hair or dark diffuse material, a white environment and a soft key light, the shape as an
optional ghost), written to a temporary folder and loaded from there, so the ``.xml``
export and the render are the same scene.

Variant: ``"auto"`` takes ``llvm_ad_rgb`` (vectorised, multi-threaded) where drjit finds
a working libLLVM, else ``scalar_rgb``. drjit 1.5 aborts the whole process with LLVM 15
and 16 ("Cannot select ... fminimum"), so auto only takes LLVM from version 19 (tested)
on; ``variant="llvm_ad_rgb"`` or ``FIBERFILL_MITSUBA_VARIANT`` forces a variant.
"""

from __future__ import annotations

import logging
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._util import FiberfillError, outside_write_group
from ..aggregate import Aggregate
from ..camera import Camera
from ..io import mitsuba as mitsuba_io
from .preview import _to_srgb8, check_image_path, save_png

__all__ = ["RenderResult", "choose_variant", "render", "render_image"]

log = logging.getLogger(__name__)

#: Oldest libLLVM the auto choice uses: drjit 1.5 crashes on 15 and 16; 19 is tested.
MIN_LLVM = 19

_VARIANTS = ("auto", "scalar_rgb", "llvm_ad_rgb")


@dataclass
class RenderResult:
    """A render: the image and how it was made.

    Attributes
    ----------
    image : (H, W, 3) uint8
        sRGB.
    linear : (H, W, 3) float32
        Linear RGB radiance.
    variant : str
        The Mitsuba variant that ran.
    seconds : float
        Scene load and render time.
    camera : Camera
    coverage : (H, W) float32 or None
        The fibers' own coverage of each pixel (a look's render; None for ``render``).
    exposure : float
        The exposure applied (chosen, or given).
    background : (3,) float or None
        The backdrop composited behind the fibers (a lit look's).
    denoised : bool
        Whether the denoiser ran.
    """

    image: np.ndarray
    linear: np.ndarray
    variant: str
    seconds: float
    camera: Camera
    coverage: np.ndarray | None = None
    exposure: float = 1.0
    background: tuple | None = None
    denoised: bool = False


def _import_mitsuba():
    try:
        import mitsuba
    except ImportError:
        raise FiberfillError(
            "rendering needs Mitsuba 3: pip install mitsuba (or fiberfill[render])"
        ) from None
    return mitsuba


def load_scene(mi, path) -> object:
    """Load a scene file the same way every time: without Mitsuba's mesh merging, whose
    groups come out in the order of a table keyed by object addresses, so that with
    several area lights the lights' order, and with it which light a sample picks,
    changed from one load to the next (about one render in ten differed for the same
    seed). The scenes here hold a few shapes, so merging saved nothing."""
    return mi.load_file(str(path), optimize=False)


def choose_variant(variant: str = "auto") -> str:
    """Set and return the Mitsuba variant: LLVM where it works, else scalar.

    Parameters
    ----------
    variant : str
        ``"auto"``, ``"scalar_rgb"`` or ``"llvm_ad_rgb"``. ``"auto"`` honours the
        ``FIBERFILL_MITSUBA_VARIANT`` environment variable.
    """
    mi = _import_mitsuba()
    if variant not in _VARIANTS:
        raise FiberfillError(f"Mitsuba variant is {variant!r}; use one of {', '.join(_VARIANTS)}")
    if variant == "auto":
        variant = os.environ.get("FIBERFILL_MITSUBA_VARIANT", "auto") or "auto"
    if variant != "auto":
        if variant not in mi.variants():
            raise FiberfillError(
                f"Mitsuba variant {variant!r} is not in this build; it has {mi.variants()}"
            )
        try:
            mi.set_variant(variant)
        except (ImportError, RuntimeError) as exc:
            raise FiberfillError(f"Mitsuba variant {variant!r} does not load: {exc}") from None
        return variant
    why = "this Mitsuba build has no llvm_ad_rgb"
    if "llvm_ad_rgb" in mi.variants():
        try:
            mi.set_variant("llvm_ad_rgb")
            import drjit

            version = tuple(drjit.detail.llvm_version())
            if version and version[0] >= MIN_LLVM:
                return "llvm_ad_rgb"
            why = f"libLLVM {'.'.join(map(str, version))} is older than {MIN_LLVM}"
        except (ImportError, RuntimeError, AttributeError) as exc:
            why = f"no usable libLLVM ({str(exc).splitlines()[0][:80]})"
    mi.set_variant("scalar_rgb")
    _say_scalar_once(why)
    return "scalar_rgb"


_SAID_SCALAR = []


def _say_scalar_once(why: str) -> None:
    """One warning a process: what the render falls back to, what it costs, how to fix it."""
    if _SAID_SCALAR:
        return
    _SAID_SCALAR.append(why)
    log.warning(
        "Mitsuba renders on scalar_rgb: %s; a render takes about 1.4x as long as on "
        "llvm_ad_rgb (BENCHMARKS.md, Rendering); install libLLVM %d or newer (Debian: "
        "apt-get install libllvm19) for the vectorised variant",
        why,
        MIN_LLVM,
    )


def render_image(
    aggregate: Aggregate,
    *,
    camera: Camera | None = None,
    variant: str = "auto",
    seed: int = 0,
    **options,
) -> RenderResult:
    """Path-trace ``aggregate`` with Mitsuba 3.

    Parameters
    ----------
    aggregate : Aggregate
    camera : Camera, optional
        Default: the camera that frames the fibers (and the ghost) from ``view``.
    variant : str
        ``"auto"`` (LLVM where it works, else scalar), ``"scalar_rgb"`` or ``"llvm_ad_rgb"``.
    seed : int
        Sampler seed.
    **options
        Fields of ``io.mitsuba.SceneOptions``: view, up, width, height, samples, material
        (``"hair"`` or ``"diffuse"``), color, radius, min_pixel_width, ghost, fov, max_depth.

    Returns
    -------
    RenderResult
    """
    try:
        opts = mitsuba_io.SceneOptions(**options)
    except TypeError as exc:
        raise FiberfillError(f"render options: {exc}") from None
    if camera is not None and (camera.width, camera.height) != (opts.width, opts.height):
        opts = mitsuba_io.SceneOptions(
            **(options | {"width": camera.width, "height": camera.height})
        )
    mi = _import_mitsuba()
    used = choose_variant(variant)
    with tempfile.TemporaryDirectory(prefix="fiberfill-render-") as folder:
        scene_path = Path(folder) / "scene.xml"
        ghost = mitsuba_io.ghost_mesh(aggregate) if opts.ghost else None
        if camera is None:
            camera = mitsuba_io.scene_camera(aggregate, opts, ghost)
        with outside_write_group():  # a private scratch file, not one of the outputs
            mitsuba_io.write_scene(aggregate, scene_path, opts, camera=camera)
        t0 = time.perf_counter()
        scene = load_scene(mi, scene_path)
        linear = np.array(mi.render(scene, spp=opts.samples, seed=seed), dtype=np.float32)
        seconds = time.perf_counter() - t0
    linear = linear[..., :3]
    log.info(
        "rendered %dx%d at %d spp with %s in %.2f s",
        opts.width,
        opts.height,
        opts.samples,
        used,
        seconds,
    )
    return RenderResult(_to_srgb8(linear), linear, used, seconds, camera)


def render(aggregate: Aggregate, path: str | os.PathLike, **options) -> RenderResult:
    """Render ``aggregate`` (``render_image(**options)``) and write the PNG/JPEG ``path``.

    Examples
    --------
    >>> import fiberfill as ff
    >>> from fiberfill.render import render
    >>> agg = ff.read("bunny.npz")  # doctest: +SKIP
    >>> render(agg, "bunny.png", view="front", samples=64).variant  # doctest: +SKIP
    'llvm_ad_rgb'
    """
    check_image_path(path, "render output")
    result = render_image(aggregate, **options)
    save_png(result.image, path)
    return result
