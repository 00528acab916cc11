"""Rendering a look: the camera and settings checked, the scene (``scene.LookScene``)
rendered and developed, its line preview, turntables and their videos (``fiberfill
render``)."""

from __future__ import annotations

import logging
import math
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from .._util import MAX_RADIUS, FiberfillError, atomic_path
from ..aggregate import Aggregate
from ..camera import Camera
from ..io import mitsuba as mitsuba_io
from .look_camera import turned
from .looks import (
    Look,
    _up_vector,
    look,
    look_camera,
)
from .mitsuba import RenderResult
from .preview import _to_srgb8, check_image_path, preview_image, save_png
from .scene import LookScene

__all__ = [
    "VIDEO_SUFFIXES",
    "TurntableResult",
    "check_output_path",
    "check_video_path",
    "look_preview",
    "render_look",
    "render_look_file",
    "render_turntable",
    "turntable_cameras",
    "write_video",
]

log = logging.getLogger(__name__)


def _check_common(aggregate: Aggregate, color, radius) -> None:
    if aggregate.n_fibers == 0:
        raise FiberfillError("the aggregate has no fibers; there is nothing to render")
    if color is not None:
        c = np.asarray(color, float)
        if c.shape != (3,) or not np.all((c >= 0) & (c <= 1)):
            raise FiberfillError(
                f"fiber colour is {color!r}; give three numbers in [0, 1] (linear RGB)"
            )
    if radius is not None and not (math.isfinite(radius) and 0 < radius <= MAX_RADIUS):
        raise FiberfillError(
            f"fiber radius is {radius!r}; it must be a number > 0 and <= {MAX_RADIUS:g}"
        )


def _settings_and_camera(
    aggregate, look_name, overrides, width, height, up, origin, target, ghost, turns=1
):
    """The look's settings and its camera, framing the fibers, the ghost when drawn, and
    for a turntable of ``turns`` frames every turned copy of them."""
    if isinstance(look_name, Look):
        if overrides:
            raise FiberfillError(f"settings {sorted(overrides)} given beside a Look; set them "
                                 "in look() instead")  # fmt: skip
        settings = look_name
    else:
        settings = look(look_name, **overrides)
    pts = [aggregate.points[:: max(1, len(aggregate.points) // 20_000)]]
    if ghost:
        mesh = mitsuba_io.ghost_mesh(aggregate)
        if mesh is None:
            raise FiberfillError(mitsuba_io.NO_GHOST)
        pts.append(mesh[0])
    pts = np.concatenate(pts)
    also = pts
    if turns > 1 and origin is None and target is None:
        lo, hi = aggregate.bounds()
        c = 0.5 * (np.asarray(lo, float) + np.asarray(hi, float))
        u = _up_vector(up)
        angles = np.linspace(0.0, 2.0 * math.pi, min(turns, 32), endpoint=False)
        also = np.concatenate([c + turned(pts - c, u, a) for a in angles])
    camera = look_camera(
        aggregate, settings, width=width, height=height, up=up, origin=origin, target=target,
        also=also,
    )  # fmt: skip
    if turns > 1 and origin is None and target is None:
        # The target on the turn's axis, so that the aggregate's centre stays put.
        tgt = np.asarray(camera.target, float)
        shift = c + float((tgt - c) @ u) * u - tgt
        camera = replace(camera, target=tuple(float(x) for x in tgt + shift),
                         origin=tuple(float(x) for x in np.add(camera.origin, shift)))  # fmt: skip
    return settings, camera


def render_look(
    aggregate: Aggregate,
    look_name: str | Look = "studio",
    *,
    width: int = 800,
    height: int = 600,
    up="y",
    origin=None,
    target=None,
    camera: Camera | None = None,
    color=None,
    radius: float | None = None,
    ghost: bool = False,
    variant: str = "auto",
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
    **overrides,
) -> RenderResult:
    """Path-trace ``aggregate`` in a look and develop the picture.

    The camera frames the fibers and the ghost (when drawn); the exposure puts the
    aggregate's median at mid-grey unless given, the backdrop is chosen against it unless
    given, and the denoiser cleans the render unless ``denoise=False`` (``develop``).

    Parameters
    ----------
    aggregate : Aggregate
    look_name : str or Look
        One of ``LOOKS``, or settings from ``look()``.
    width, height : int
        Image size in pixels (up to 8192; 1920 x 1080 is a full-HD frame).
    up : str or (3,) float
        World axis shown upwards (and the floor's normal).
    origin, target : (3,) float, optional
        Camera position and the point it looks at (default: the look's framing).
    camera : Camera, optional
        Use this camera as is (overrides width, height, origin, target).
    color : (3,) float, optional
        Linear RGB of every fiber; default: each kind's colour.
    radius : float, optional
        Every fiber's radius; default: the aggregate's.
    ghost : bool
        The filled shape as a faint ghost (needs its mesh file).
    variant : str
        Mitsuba variant (``render.choose_variant``).
    seed : int
        Sampler seed.
    progress : callable, optional
        ``progress(samples done, samples)`` after each of up to 8 passes.
    **overrides
        Fields of ``Look`` (samples, fov, view, fit, exposure, denoise, background, ...).

    Returns
    -------
    RenderResult
    """
    _check_common(aggregate, color, radius)
    settings, cam = _settings_and_camera(
        aggregate, look_name, overrides, width, height, up, origin, target, ghost
    )
    camera = camera or cam
    scene = LookScene(
        aggregate,
        settings,
        up=up,
        color=color,
        radius=radius,
        ghost=ghost,
        variant=variant,
        camera=camera,
    )
    try:
        out = scene.render(camera, seed, progress)
    finally:
        scene.close()
    log.info(
        "rendered look %s %dx%d at %d spp with %s in %.2f s (exposure %.3g%s)",
        settings.name,
        camera.width,
        camera.height,
        settings.samples,
        scene.variant,
        out["seconds"],
        out["exposure"],
        ", denoised" if out["denoised"] else "",
    )
    linear = out.pop("linear")
    return RenderResult(_to_srgb8(linear), linear, scene.variant, camera=camera, **out)


def look_preview(aggregate: Aggregate, camera: Camera, color=None) -> np.ndarray:
    """The fast depth-cued line preview (``preview_image``) with a look's camera.

    Returns
    -------
    (H, W, 3) uint8
    """
    return preview_image(aggregate, camera=camera, color=color)


VIDEO_SUFFIXES = ("gif", "mp4")
#: The most frames of a turntable (ten minutes at 16 frames a second).
MAX_TURNTABLE_FRAMES = 10_000
#: The most samples of a turntable in all, frames x pixels x samples per pixel (2^40: 3600
#: frames of 1920 x 1080 at 128 spp).
MAX_TURNTABLE_SAMPLES = 2**40


def check_turntable_cost(frames: int, width: int, height: int, samples: int) -> None:
    """Refuse, before anything is rendered, a turntable over ``MAX_TURNTABLE_FRAMES``
    frames, over ``MAX_TURNTABLE_SAMPLES`` samples in all, or whose frames (kept in
    memory as 8-bit RGB until the video is written) do not fit in the memory available."""
    from .. import _util

    if isinstance(frames, bool) or not isinstance(frames, int | np.integer) or frames < 1:
        raise FiberfillError(f"turntable frames is {frames!r}; it must be a whole number >= 1")
    came = f"turntable of {frames} frames x {width}x{height} pixels x {samples} samples"
    if frames > MAX_TURNTABLE_FRAMES:
        raise FiberfillError(f"{came}: at most {MAX_TURNTABLE_FRAMES} frames")
    if frames * width * height * samples > MAX_TURNTABLE_SAMPLES:
        raise FiberfillError(
            f"{came} is {frames * width * height * samples:.3g} samples; the limit is "
            f"{MAX_TURNTABLE_SAMPLES:.3g} (fewer frames, pixels or --samples)"
        )
    need, have = frames * width * height * 3, _util.available_memory()
    if have is not None and need > have // 2:
        raise FiberfillError(
            f"{came}: its frames take {need / 2**30:.1f} GiB; only {have / 2**30:.1f} GiB of "
            "memory is available"
        )


def check_video_path(path: str | os.PathLike, what: str = "turntable output") -> str:
    """Refuse a video path before any work: a suffix other than .gif or .mp4, a folder
    that does not exist or cannot be written. Returns the suffix without the dot."""
    p = os.fspath(path)
    suffix = os.path.splitext(p)[1].lower().lstrip(".")
    if suffix not in VIDEO_SUFFIXES:
        raise FiberfillError(f"{what} {p!r} must end in .gif or .mp4")
    _check_writable(p)
    return suffix


def _check_writable(path: str) -> None:
    folder = os.path.dirname(path) or "."
    if not os.path.isdir(folder):
        raise FiberfillError(f"output folder {folder!r} does not exist; create it first")
    if os.path.isdir(path):
        raise FiberfillError(f"output {path!r} is a folder; give a file name")
    # Probe with a real file: os.access says yes to root even where writes fail (/proc).
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".fiberfill-probe-"):
            pass
    except OSError as exc:
        raise FiberfillError(
            f"output folder {folder!r} is not writable ({exc.strerror or exc})"
        ) from None


def check_output_path(path: str | os.PathLike, *, turntable: bool = False) -> str:
    """Refuse an output path (image, or video for a turntable) before any rendering."""
    if turntable:
        return check_video_path(path)
    suffix = check_image_path(path, "render output")
    _check_writable(os.fspath(path))
    return suffix


def turntable_cameras(camera: Camera, frames: int, up="y", center=None) -> list[Camera]:
    """``frames`` cameras around the vertical axis through ``center``: the camera and its
    target turn together, so what stands on the axis stays where it is in the frame.

    Parameters
    ----------
    camera : Camera
        The first frame's camera.
    frames : int
        Number of views, evenly spaced over one full turn.
    up : str or (3,) float
        The axis of the turn.
    center : (3,) float, optional
        A point of the axis: the aggregate's centre (``render_turntable``), so that a
        look's lifted or offset target does not make the aggregate drift; default the
        camera's target.

    Returns
    -------
    list of Camera
    """
    if isinstance(frames, bool) or not isinstance(frames, int | np.integer) or frames < 1:
        raise FiberfillError(f"turntable frames is {frames!r}; it must be a whole number >= 1")
    u = _up_vector(up)
    c = np.asarray(camera.target if center is None else center, float)

    def turned(v, a):  # Rodrigues' rotation of v about u by a
        return v * math.cos(a) + np.cross(u, v) * math.sin(a) + u * np.dot(u, v) * (1 - math.cos(a))

    q = np.asarray(camera.origin, float) - c
    p = np.asarray(camera.target, float) - c
    cup = np.asarray(camera.up, float)
    cams = []
    for i in range(frames):
        a = 2.0 * math.pi * i / frames
        cams.append(replace(camera, origin=tuple(float(x) for x in c + turned(q, a)),
                            target=tuple(float(x) for x in c + turned(p, a)),
                            up=tuple(float(x) for x in turned(cup, a))))  # fmt: skip
    return cams


@dataclass
class TurntableResult:
    """A turntable: the frames and how they were made.

    Attributes
    ----------
    frames : (N, H, W, 3) uint8
    variant : str
    seconds : float
        Total render time.
    cameras : list of Camera
    """

    frames: np.ndarray
    variant: str
    seconds: float
    cameras: list


def render_turntable(
    aggregate: Aggregate,
    path: str | os.PathLike,
    frames: int = 24,
    look_name: str | Look = "studio",
    *,
    fps: float = 12.0,
    width: int = 480,
    height: int = 360,
    up="y",
    origin=None,
    target=None,
    color=None,
    radius: float | None = None,
    ghost: bool = False,
    variant: str = "auto",
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
    **overrides,
) -> TurntableResult:
    """Render ``frames`` views around the aggregate and write them as a GIF or MP4.

    The camera (and its lights) turn about the up axis through the target; the floor
    stays. Options as ``render_look``.

    Parameters
    ----------
    aggregate : Aggregate
    path : path-like
        ``.gif`` (looping) or ``.mp4`` (H.264, through imageio's ffmpeg plugin).
    frames : int
        Number of frames over one full turn.
    fps : float
        Frames per second of the video.
    progress : callable, optional
        ``progress(done, total)`` after each frame.

    Returns
    -------
    TurntableResult
    """
    suffix = check_video_path(path)
    if not (math.isfinite(fps) and 0 < fps <= 120):
        raise FiberfillError(f"frames per second is {fps!r}; it must be in (0, 120]")
    _check_common(aggregate, color, radius)
    settings, camera = _settings_and_camera(
        aggregate, look_name, overrides, width, height, up, origin, target, ghost, turns=frames
    )
    check_turntable_cost(frames, width, height, settings.samples)
    lo, hi = aggregate.bounds()
    cameras = turntable_cameras(camera, frames, up, center=0.5 * (np.asarray(lo) + np.asarray(hi)))
    iio = _import_imageio(suffix)
    scene = LookScene(
        aggregate,
        settings,
        up=up,
        color=color,
        radius=radius,
        ghost=ghost,
        variant=variant,
        camera=camera,
    )
    images, total = [], 0.0
    try:
        for i, cam in enumerate(cameras):
            out = scene.render(cam, seed + i)
            images.append(_to_srgb8(out["linear"]))
            total += out["seconds"]
            if progress is not None:
                progress(i + 1, len(cameras))
    finally:
        scene.close()
    stack = np.stack(images)
    write_video(stack, path, fps=fps, _iio=iio)
    log.info(
        "rendered %d turntable frames of look %s in %.1f s with %s",
        len(cameras),
        settings.name,
        total,
        scene.variant,
    )
    return TurntableResult(stack, scene.variant, total, cameras)


def _import_imageio(suffix: str):
    try:
        import imageio.v3 as iio
    except ImportError:
        raise FiberfillError(
            "turntables need imageio: pip install imageio imageio-ffmpeg (or fiberfill[render])"
        ) from None
    if suffix == "mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise FiberfillError(
                "MP4 turntables need imageio-ffmpeg: pip install imageio-ffmpeg (or write .gif)"
            ) from None
    return iio


def write_video(frames: np.ndarray, path: str | os.PathLike, *, fps: float = 12.0, _iio=None):
    """Write ``frames (N, H, W, 3) uint8`` as a looping GIF or an H.264 MP4, atomically."""
    suffix = check_video_path(path, "video")
    iio = _iio or _import_imageio(suffix)
    frames = np.ascontiguousarray(frames, np.uint8)
    with atomic_path(path) as tmp:
        if suffix == "gif":
            iio.imwrite(tmp, frames, extension=".gif", duration=1000.0 / fps, loop=0)
        else:
            # H.264 in yuv420p needs even sides: drop an odd last row or column.
            h, w = frames.shape[1] // 2 * 2, frames.shape[2] // 2 * 2
            iio.imwrite(
                tmp,
                frames[:, :h, :w],
                extension=".mp4",
                plugin="FFMPEG",
                fps=fps,
                codec="libx264",
                quality=8,
                macro_block_size=1,
            )


def render_look_file(aggregate: Aggregate, path: str | os.PathLike, **options) -> RenderResult:
    """``render_look(**options)`` and write the PNG/JPEG ``path``."""
    check_output_path(path)
    result = render_look(aggregate, **options)
    save_png(result.image, path)
    return result
