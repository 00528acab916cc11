"""Pictures that fit any mesh (issue 28): the looks' framing, exposure, backdrop and ghost on
five shapes (four real meshes and a box) of 2048 fibers, as a user fills them, rendered
small and fast (96 x 72 pixels, 4 samples per pixel, denoised)."""

import logging
import subprocess
import sys

import numpy as np
import pytest
from conftest import mesh_path

import fiberfill as ff

pytest.importorskip("mitsuba")

from scipy import ndimage  # noqa: E402

from fiberfill.render import develop  # noqa: E402
from fiberfill.render.look_render import (  # noqa: E402
    _settings_and_camera,
    render_look,
    turntable_cameras,
)

MESHES = {
    "bunny": "stanford-bunny.ply",
    "dragon": "stanford-dragon-res3.obj",
    "teapot": "teapot.obj",
    "spot": "spot.obj",
    "box": None,
}
SMALL = {"width": 96, "height": 72, "samples": 4}


@pytest.fixture(scope="module")
def aggregates():
    out = {}

    def get(name):
        if name not in out:
            src = MESHES[name]
            shape = ff.builtin("box") if src is None else ff.load_mesh(mesh_path(src), scale_to=50)
            out[name] = ff.fill(shape, 2048, rng=1, resolution=48)
        return out[name]

    return get


def silhouette(coverage: np.ndarray) -> np.ndarray:
    """The pixels inside the aggregate's outline: where the fibers cover a tenth of a pixel,
    closed over gaps of a fortieth of the frame's width, holes filled."""
    k = max(2, coverage.shape[1] // 40)
    disk = np.hypot(*np.mgrid[-k : k + 1, -k : k + 1]) <= k
    closed = ndimage.binary_closing(np.pad(coverage > 0.1, k), disk)[k:-k, k:-k]
    return ndimage.binary_fill_holes(closed)


def lum8(image: np.ndarray) -> np.ndarray:
    return image.astype(float) @ [0.2126, 0.7152, 0.0722]


@pytest.mark.parametrize("mesh", list(MESHES))
def test_every_look_frames_and_exposes_the_aggregate(aggregates, mesh):
    agg = aggregates(mesh)
    for name in ("studio", "floor", "macro", "flat"):
        res = render_look(agg, name, **SMALL)
        inside = silhouette(res.coverage)
        share = inside.mean()
        assert share >= (0.60 if name == "macro" else 0.35), (name, share)
        h, w = inside.shape
        assert inside[h // 2 - 1 : h // 2 + 1, w // 2 - 1 : w // 2 + 1].all(), name  # centred
        lum = lum8(res.image)
        fibers = res.coverage > 0.5
        behind = ndimage.binary_erosion(res.coverage < 0.02, iterations=2)  # clear of fibers
        if behind.mean() > 0.02:  # (a macro close-up may leave no backdrop in view)
            gap = abs(lum[fibers].mean() - lum[behind].mean())
            assert gap >= 40, (name, gap)
        clipped = (res.image[fibers].max(axis=1) >= 255).mean()
        assert clipped <= 0.01, (name, clipped)


def test_exposure_override_and_the_backdrop_against_dark_fibers(aggregates):
    agg = aggregates("box")
    auto = render_look(agg, "studio", **SMALL)
    fibers = auto.coverage > 0.5
    median = np.median(develop.luminance(auto.linear[fibers]))
    assert 0.6 * develop.TARGET_MEDIAN < median < 1.5 * develop.TARGET_MEDIAN
    dim = render_look(agg, "studio", exposure=auto.exposure / 8, **SMALL)
    assert dim.exposure == pytest.approx(auto.exposure / 8)
    assert dim.background == develop.LIGHT_BACKDROP  # dark fibers: a light backdrop
    lum = lum8(dim.image)
    assert lum[dim.coverage < 0.02].mean() - lum[dim.coverage > 0.5].mean() >= 40
    bright = render_look(agg, "studio", exposure=auto.exposure * 2, **SMALL)
    assert bright.background == develop.DARK_BACKDROP  # light fibers: a dark backdrop


def test_turntable_keeps_the_centre_put_and_every_frame_in_view(aggregates):
    agg = aggregates("teapot")  # not round: its spout swings out as it turns
    settings, camera = _settings_and_camera(agg, "studio", {}, 96, 72, "y", None, None,
                                            False, turns=12)  # fmt: skip
    lo, hi = agg.bounds()
    centre = 0.5 * (np.asarray(lo) + np.asarray(hi))
    seen = []
    for cam in turntable_cameras(camera, 12, "y", center=centre):
        uv, _ = cam.project(np.vstack([centre, agg.points]))
        seen.append(uv[0])
        inside = (uv[1:, 0] >= 0) & (uv[1:, 0] < 96) & (uv[1:, 1] >= 0) & (uv[1:, 1] < 72)
        assert inside.mean() > 0.99
    assert np.ptp(np.array(seen), axis=0).max() < 0.5  # the centre stays on one pixel


def test_ghost_is_faint_edge_lit_and_shows_on_dark_and_light(aggregates):
    agg = aggregates("bunny")
    for background in (None, (0.8, 0.8, 0.8)):
        kw = SMALL | {"background": background, "exposure": 1.0}
        bare = render_look(agg, "studio", **kw)
        ghost = render_look(agg, "studio", ghost=True, camera=bare.camera, **kw)
        assert ghost.camera == bare.camera  # the camera given, as is
        back = np.asarray(bare.background, np.float32)
        veil = (bare.coverage < 0.02) & (np.abs(ghost.linear - bare.linear).max(axis=2) > 1e-4)
        assert veil.sum() > 100, background  # the ghost shows beside the fibers
        veil = ndimage.binary_erosion(veil)  # not its silhouette's partly covered pixels
        colour = develop.ghost_color(back)
        under = bare.linear[veil]  # the veil is laid over the developed picture
        opacity = (ghost.linear[veil] - under) / (np.asarray(colour, np.float32) - under)
        opacity = opacity.mean(axis=1)
        # 8-25 %, but where the ghost only partly covers a pixel (its inner outlines).
        assert 0.08 < np.median(opacity) < 0.25
        assert np.mean((opacity > 0.07) & (opacity < 0.26)) > 0.75, np.percentile(opacity, (5, 95))
        assert np.percentile(opacity, 95) > np.percentile(opacity, 5) + 0.05  # edge-lit
        assert abs(lum8(ghost.image)[veil].mean() - lum8(bare.image)[veil].mean()) > 8


def test_denoiser_missing_falls_back_with_one_line(aggregates, monkeypatch, caplog):
    agg = aggregates("box")
    monkeypatch.setitem(sys.modules, "pyoidn", None)  # import fails
    monkeypatch.setattr(develop, "_SAID", [])
    with caplog.at_level(logging.WARNING, logger="fiberfill.render.develop"):
        res = render_look(agg, "studio", **SMALL)
        render_look(agg, "studio", **SMALL)
    assert not res.denoised
    said = [r.getMessage() for r in caplog.records if r.name == "fiberfill.render.develop"]
    assert len(said) == 1 and "plain render" in said[0] and "\n" not in said[0]


def test_denoised_render_is_cleaner_and_progress_is_reported(aggregates):
    pytest.importorskip("pyoidn")
    agg = aggregates("box")
    seen = []
    kw = {"width": 96, "height": 72, "exposure": 1.0}
    noisy = render_look(agg, "studio", samples=8, denoise=False, **kw)
    clean = render_look(agg, "studio", samples=8, progress=lambda d, t: seen.append((d, t)), **kw)
    ref = render_look(agg, "studio", samples=128, denoise=False, camera=noisy.camera, **kw)
    assert clean.denoised and not noisy.denoised
    assert seen[-1] == (8, 8) and len(seen) > 1 and seen == sorted(seen)

    def rms(a):
        return float(np.sqrt(np.mean((a.image.astype(float) - ref.image) ** 2)))

    assert rms(clean) < 0.8 * rms(noisy)


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fiberfill.cli", "render", *map(str, args)],
                          capture_output=True, text=True)  # fmt: skip


def test_cli_bad_render_input_is_one_line_and_writes_nothing(aggregates, tmp_path):
    src = tmp_path / "box.npz"
    ff.write(aggregates("box"), src)
    for bad, msg in [
        (["--fit", "wide"], "invalid choice: 'wide'"),
        (["--exposure", "-1"], "exposure is -1"),
        (["--width", "9000"], "image width is 9000"),
        (["--denoise", "maybe"], "invalid choice: 'maybe'"),
        (["--look", "flat", "--background", "1", "1", "1"], "takes no --background"),
        (["--look", "flat", "--aperture", "0.1"], "takes no --aperture"),
    ]:
        res = run_cli(src, "-o", tmp_path / "b.png", *bad)
        assert res.returncode == 2, (bad, res.stderr)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and msg in lines[0], (bad, res.stderr)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["box.npz"]
    ok = run_cli(src, "-o", tmp_path / "a.png", "--fit", "loose", "--denoise", "off",
                 "--width", "48", "--height", "36", "--samples", "2")  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    assert "look studio" in ok.stdout and "denoised" not in ok.stdout


def test_macro_focus_is_sharp_against_the_blurred_rest(aggregates):
    """Gradient energy (squared luminance gradient over squared mean) where the fibers lie
    at the focus distance, against where they lie far behind it."""
    from fiberfill.render import looks

    agg = aggregates("bunny")
    res = render_look(agg, "macro", width=320, height=240, samples=8)
    cam = res.camera
    focus = looks.focus_distance(agg, cam)
    uv, depth = cam.project(agg.points)
    ok = (depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < 320) & (uv[:, 1] >= 0) & (uv[:, 1] < 240)
    near = np.full((240, 320), np.inf)  # the nearest vertex's depth in each pixel
    np.minimum.at(near, (uv[ok, 1].astype(int), uv[ok, 0].astype(int)), depth[ok])
    near = ndimage.grey_erosion(near, size=5)  # also fill the gaps along the fibers
    lum = develop.luminance(res.linear)
    grad = ndimage.sobel(lum, 0) ** 2 + ndimage.sobel(lum, 1) ** 2
    sharp = np.abs(near - focus) < 0.05 * focus
    blurred = np.isfinite(near) & (near > 1.3 * focus)
    assert sharp.sum() > 200 and blurred.sum() > 200
    energy = [grad[m].mean() / lum[m].mean() ** 2 for m in (sharp, blurred)]
    assert energy[0] > 1.15 * energy[1], energy  # 1.4 here; 0.3 with aperture=0 (all sharp)
