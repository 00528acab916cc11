"""The one scene builder of every look, flat included: a look's Mitsuba scene written to a
temporary folder, path-traced and developed (``develop``) into the picture."""

from __future__ import annotations

import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .._util import FiberfillError
from ..camera import Camera
from ..io import mitsuba as mitsuba_io
from . import develop
from .looks import (
    LIT_FIBER_COLOR,
    Look,
    fiber_colors,
    fiber_materials,
    floor_albedo,
    focus_distance,
    look_scene_xml,
    mean_albedo,
)
from .mitsuba import _import_mitsuba, choose_variant, load_scene

__all__ = ["LookScene"]


def _write_curves(aggregate, folder: Path, settings: Look, camera: Camera, groups, radius):
    """Curve files for the fibers, one per material: ``[(filename, bsdf xml), ...]``."""
    radii = aggregate.radii if radius is None else np.full(aggregate.n_fibers, float(radius))
    if settings.min_pixel_width > 0:
        radii = np.maximum(radii, 0.5 * settings.min_pixel_width / camera.pixels_per_unit_at_target)
    fiber_of_vertex = np.repeat(np.arange(aggregate.n_fibers), aggregate.counts)
    out = []
    for i, (idx, bsdf) in enumerate(groups):
        keep = np.isin(fiber_of_vertex, idx)
        name = f"curves_{i}.txt"
        text = mitsuba_io.curves_text(aggregate.points[keep], aggregate.counts[idx], radii[idx])
        (folder / name).write_text(text)
        out.append((name, bsdf))
    return out


def _materials(aggregate, settings: Look, color):
    """The fibers' groups with their BSDF, and the settings with the floor's colour chosen
    against the fibers' albedo where the look leaves it to the fibers."""
    if settings.name == "flat":  # render.mitsuba's materials: hair or ink, no matte
        opts = mitsuba_io.SceneOptions(material=settings.material, color=color, width=8, height=8)
        groups = mitsuba_io.fiber_groups(aggregate, opts)
        return [(i, mitsuba_io._bsdf_xml(settings.material, c)) for i, c in groups], settings
    colours = fiber_colors(aggregate, color, settings.material, LIT_FIBER_COLOR)
    if settings.floor and settings.floor_color is None:
        settings = replace(settings, floor_color=floor_albedo(mean_albedo(colours)))
    groups = fiber_materials(aggregate, color, settings.material, settings.matte,
                             default=LIT_FIBER_COLOR)  # fmt: skip
    return groups, settings


_GUIDES = "al:albedo,nn:sh_normal"  # the denoiser's guides, as Mitsuba's aov names them
#: Samples per pixel of the denoiser's guides, prefiltered by the denoiser. More samples
#: taken as clean cost more than they give at 800x600 (bench_denoise): 16 samples denoised
#: came to 9.63 levels RMS from 512 samples with 16 clean guides and 9.35 with 32, against
#: 9.81 with these, for 14 % and 47 % more time (the guides' first hits on the curves cost
#: about as much as the render's rays).
GUIDE_SAMPLES = 8


class LookScene:
    """A look's scene, written to a temporary folder; ``render(camera)`` path-traces it
    and develops the picture (``develop``: exposure, backdrop, denoiser, ghost).

    The curve files are written once; each camera gets its own scene file (the lights
    follow the camera), so a turntable keeps the light on the aggregate's front. Every
    look, flat included, is built here by ``look_scene_xml``.
    """

    def __init__(self, aggregate, settings, *, up, color, radius, ghost, variant, camera):
        self.aggregate, self.up = aggregate, up
        self.mi = _import_mitsuba()
        self.variant = choose_variant(variant)
        self._tmp = tempfile.TemporaryDirectory(prefix="fiberfill-look-")
        self.folder = Path(self._tmp.name)
        groups, self.settings = _materials(aggregate, settings, color)
        self.curves = _write_curves(aggregate, self.folder, settings, camera, groups, radius)
        self.ghost = None
        if ghost:
            mesh = mitsuba_io.ghost_mesh(aggregate)
            if mesh is None:
                raise FiberfillError(mitsuba_io.NO_GHOST)
            import trimesh

            self.ghost = "ghost.ply"
            data = trimesh.Trimesh(mesh[0], mesh[1], process=False).export(file_type="ply")
            (self.folder / self.ghost).write_bytes(data)

    def close(self):
        self._tmp.cleanup()

    def _trace(self, xml: str, samples: int, seed: int, progress=None, passes=1) -> np.ndarray:
        """Load ``xml`` and render it in ``passes`` passes (progress after each); the same
        passes with or without progress, so that the image does not depend on it."""
        path = self.folder / "scene.xml"
        path.write_text(xml)
        scene = load_scene(self.mi, path)
        passes = min(samples, passes)
        done, total = 0, None
        for i in range(passes):
            n = samples * (i + 1) // passes - done
            img = np.array(self.mi.render(scene, spp=n, seed=seed * 8 + i), dtype=np.float32)
            total = img * n if total is None else total + img * n
            done += n
            if progress is not None:
                progress(done, samples)
        return total / samples

    def _pass(self, camera, lens, ghost: bool = False) -> np.ndarray:
        """The fibers alone, or the ghost alone, as first hits of a white surface (2
        samples): ``(H, W, 4)``, their coverage and the shading normal."""
        white = '<bsdf type="diffuse"><rgb name="reflectance" value="1, 1, 1"/></bsdf>'
        shapes, curves = [], [(name, white) for name, _ in self.curves]
        if ghost:
            shapes = [f'  <shape type="ply"><string name="filename" value="{self.ghost}"/>'
                      f"{white}</shape>"]  # fmt: skip
            curves = []
        xml = mitsuba_io.scene_document(
            camera, comment="coverage pass", max_depth=1, samples=2, size=self._size,
            environment=(0.0, 0.0, 0.0), shapes=shapes, curves=curves, lens=lens,
            aovs="al:albedo,nn:sh_normal", pixel_filter="box",
        )  # fmt: skip
        raw = self._trace(xml, 2, 0)
        return np.concatenate([np.clip(raw[..., :1], 0.0, 1.0), raw[..., 3:6]], axis=-1)

    @property
    def _size(self) -> float:
        lo, hi = self.aggregate.bounds()
        return max(float(np.linalg.norm(np.subtract(hi, lo))), 1e-6)

    def render(self, camera: Camera, seed: int = 0, progress=None) -> dict:
        """Develop the scene seen by ``camera``: ``{"linear": (H, W, 3) float32,
        "seconds", "coverage": (H, W), "exposure", "background", "denoised"}``."""
        s = self.settings
        t0 = time.perf_counter()
        focus = s.focus_distance
        if s.aperture > 0 and focus is None and s.name != "flat":  # flat has no lens
            focus = focus_distance(self.aggregate, camera)
        lens = (s.aperture * focus, focus) if s.aperture > 0 and s.name != "flat" else None
        xml = look_scene_xml(self.aggregate, camera, s, self.curves, up=self.up, focus=focus)
        raw = self._trace(xml, s.samples, seed, progress, passes=8)
        lit = s.name != "flat"
        rgb = raw[..., :3]
        alpha = np.clip(raw[..., 3], 0.0, 1.0) if lit else np.ones(rgb.shape[:2], np.float32)
        if s.floor or not lit:  # the render's alpha holds more than the fibers
            coverage = self._pass(camera, lens)[..., 0]
        else:
            coverage = alpha
        exposure = s.exposure or develop.auto_exposure(rgb, alpha, coverage)
        rgb = rgb * np.float32(exposure)
        background = None
        if lit:
            background = s.background or develop.backdrop_for(rgb, alpha, coverage)
            rgb = rgb + (1.0 - alpha[..., None]) * np.asarray(background, np.float32)
        denoised = False
        if s.denoise:
            # The denoiser's guides: the first hits' albedo and normal (fewer samples leave
            # the fibers' edges noisy in the guides, which the denoiser then keeps).
            guides = replace(s, samples=GUIDE_SAMPLES)
            xml = look_scene_xml(self.aggregate, camera, guides, self.curves,
                                 up=self.up, focus=focus, aovs=_GUIDES)  # fmt: skip
            aux = self._trace(xml, GUIDE_SAMPLES, seed)
            albedo = aux[..., :3]
            if lit:
                albedo = albedo + (1.0 - alpha[..., None]) * np.asarray(background, np.float32)
            clean = develop.denoise(rgb, albedo, aux[..., 3:6])
            if clean is not None:
                rgb, denoised = clean, True
        if self.ghost is not None:
            g = self._pass(camera, lens, ghost=True)
            back = background if lit else (1.0, 1.0, 1.0)
            rgb = develop.ghost_over(rgb, g[..., 0], g[..., 1:4], camera.basis()[2], back)
        return dict(linear=np.asarray(rgb, np.float32), seconds=time.perf_counter() - t0,
                    coverage=coverage, exposure=float(exposure), background=background,
                    denoised=denoised)  # fmt: skip
