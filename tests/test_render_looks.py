"""Render looks (studio, floor, macro, flat) and turntables: tiny real Mitsuba renders."""

import subprocess
import sys

import numpy as np
import pytest

import fiberfill as ff
from fiberfill import FiberfillError

pytest.importorskip("mitsuba")

from fiberfill.render import (
    looks,  # noqa: E402
)
from fiberfill.render.look_render import render_look, render_turntable  # noqa: E402
from fiberfill.render.looks import LOOKS, floor_height, look, look_camera  # noqa: E402


@pytest.fixture(scope="module")
def ball():
    """A dense ball of thick fibers, two kinds (so two materials), resting nowhere."""
    kinds = [
        ff.FiberKind(
            ff.preset("t2d"), ff.Lengths.of(10.0), 16, 0.3, (0.8, 0.75, 0.7), 0.7, "light"
        ),
        ff.FiberKind(ff.preset("t2c"), ff.Lengths.of(8.0), 16, 0.3, (0.2, 0.2, 0.25), 0.3, "dark"),
    ]
    return ff.fill(ff.builtin("sphere"), 500, kinds=kinds, rng=2)


def luminance(img):
    return img[..., :3].astype(float) @ [0.2126, 0.7152, 0.0722]


@pytest.mark.parametrize("name", LOOKS)
def test_each_look_renders_and_is_not_blank(ball, name):
    result = render_look(ball, name, width=64, height=48, samples=4)
    assert result.image.shape == (48, 64, 3) and result.image.dtype == np.uint8
    lum = luminance(result.image)
    assert lum.std() > 8  # something is drawn, not one colour
    # The fibers sit where the camera projects them: the middle differs from the corners
    # (macro's close-up fills the frame, corners included).
    assert result.coverage[18:30, 26:38].mean() > 0.5
    if name != "macro":
        corner = np.median(np.concatenate([lum[:4, :4].ravel(), lum[:4, -4:].ravel()]))
        assert abs(np.median(lum[18:30, 26:38]) - corner) > 10


def test_floor_look_casts_a_shadow_under_the_aggregate(ball):
    settings = look("floor", samples=24, floor_color=(0.3, 0.3, 0.3), exposure=1.0)
    cam = look_camera(ball, settings, width=128, height=64)
    res = render_look(ball, settings, camera=cam)
    lum = luminance(res.linear)
    r, u, b = looks._frame(cam, "y")
    lo, hi = ball.bounds()
    c = 0.5 * (lo + hi)
    radius = 0.5 * float(hi[0] - lo[0])
    foot = c - (float(c @ u) - floor_height(ball)) * u
    # Just in front of the contact point, under the ball's overhang (visible from the
    # camera's height), and the same distance in front but well to the side: open floor.
    shadow, open_floor = foot + 0.4 * radius * b, foot + 0.4 * radius * b + 1.7 * radius * r
    (us, vs), (uo, vo) = cam.project(np.array([shadow, open_floor]))[0].astype(int)
    assert 0 <= uo < 126 and 0 <= us < 126
    dark = lum[vs - 1 : vs + 2, us - 1 : us + 2].mean()
    light = lum[vo - 1 : vo + 2, uo - 1 : uo + 2].mean()
    assert dark < 0.7 * light, (dark, light)


def test_macro_focuses_on_the_near_fibers_and_zooms_in(ball):
    wide = look_camera(ball, look("studio"), width=64, height=48)
    macro = look("macro")
    close = look_camera(ball, macro, width=64, height=48)
    d_wide = np.linalg.norm(np.subtract(wide.target, wide.origin))
    d_close = np.linalg.norm(np.subtract(close.target, close.origin))
    assert d_close < 0.6 * d_wide
    focus = looks.focus_distance(ball, close)
    _, depth = close.project(ball.points)
    assert depth.min() < focus < np.median(depth)
    xml = looks.look_scene_xml(ball, close, macro, [("c.txt", "<bsdf/>")], focus=focus)
    assert 'type="thinlens"' in xml and "aperture_radius" in xml


def test_camera_and_light_overrides(ball):
    cam = look_camera(ball, look("studio", fov=20), width=64, height=48, origin=(0, 10, 120),
                      target=(0, 5, 0))  # fmt: skip
    assert cam.origin == (0.0, 10.0, 120.0) and cam.target == (0.0, 5.0, 0.0) and cam.fov == 20
    fixed = {"width": 48, "height": 36, "samples": 4, "exposure": 1.0, "background": (0, 0, 0)}
    dim = render_look(ball, "studio", key=0.2, fill=0, rim=0, **fixed)
    bright = render_look(ball, "studio", **fixed)
    assert dim.linear.mean() < bright.linear.mean()
    with pytest.raises(ff.FiberfillError, match="flat look .* has no background"):
        render_look(ball, "flat", width=48, height=36, samples=4, background=(1, 0, 0))
    back = render_look(ball, "studio", width=48, height=36, samples=4, background=(0.8, 0, 0))
    behind = back.linear[back.coverage < 0.02]
    assert len(behind) > 50 and back.background == (0.8, 0, 0)
    assert np.median(behind[:, 0]) > 0.5 > np.median(behind[:, 2]) + 0.4  # the backdrop shows


def test_per_kind_hair_materials(ball):
    groups = looks.fiber_materials(ball)
    assert len(groups) == 2 and sum(len(g[0]) for g in groups) == ball.n_fibers
    assert all('type="hair"' in g[1] and "sigma_a" in g[1] for g in groups)
    assert groups[0][1] != groups[1][1]
    ball.params["kinds"][1]["melanin"] = [1.3, 0.2]
    try:
        assert 'name="eumelanin" value="1.3"' in looks.fiber_materials(ball)[1][1]
    finally:
        del ball.params["kinds"][1]["melanin"]
    one = looks.fiber_materials(ball, color=(0.5, 0.5, 0.5))
    assert len(one) == 1 and len(one[0][0]) == ball.n_fibers


def test_bad_settings_raise(ball, tmp_path):
    for kw, msg in [
        ({"samples": -1}, "samples per pixel"),
        ({"fov": 0.0}, "field of view"),
        ({"key": -1.0}, "key is"),
        ({"background": (1, 2)}, "background is"),
        ({"floor_color": (2, 0, 0)}, "albedo"),
        ({"shine": 1}, "unknown look settings"),
    ]:
        with pytest.raises(FiberfillError, match=msg):
            look("studio", **kw)
    with pytest.raises(FiberfillError, match="look is 'glossy'"):
        look("glossy")
    with pytest.raises(FiberfillError, match="must end in .gif or .mp4"):
        render_turntable(ball, tmp_path / "t.png", 2)
    assert list(tmp_path.iterdir()) == []


def test_turntable_gif_and_mp4_have_n_frames(ball, tmp_path):
    iio = pytest.importorskip("imageio.v3")
    seen = []
    gif = tmp_path / "t.gif"
    res = render_turntable(ball, gif, 3, "flat", width=32, height=24, samples=2,
                           progress=lambda done, total: seen.append((done, total)))  # fmt: skip
    assert seen == [(1, 3), (2, 3), (3, 3)]
    frames = iio.imread(gif, index=None)
    assert frames.shape[:3] == (3, 24, 32)
    assert np.abs(frames[0].astype(int) - frames[1]).mean() > 1  # the view turns
    first, third = res.cameras[0], res.cameras[2]
    assert np.isclose(first.origin[1], third.origin[1]) and first.target == third.target
    pytest.importorskip("imageio_ffmpeg")
    mp4 = tmp_path / "t.mp4"
    render_turntable(ball, mp4, 4, "studio", width=33, height=24, samples=1)
    video = iio.imread(mp4, index=None, plugin="FFMPEG")
    assert video.shape[:3] == (4, 24, 32)  # the odd column dropped for H.264
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.gif", "t.mp4"]


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "fiberfill.cli", "render", *map(str, args)],
        capture_output=True,
        text=True,
    )


def test_cli_looks_preview_turntable_and_errors(ball, tmp_path):
    src = tmp_path / "ball.npz"
    ff.write(ball, src)
    small = ["--width", "40", "--height", "30", "--samples", "2"]
    ok = run_cli(src, "-o", tmp_path / "f.png", "--look", "floor", "--preview",
                 tmp_path / "p.png", "--light-strength", "1.5", "--light-color", "1", "0.9",
                 "0.8", *small)  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    assert "look floor" in ok.stdout
    from PIL import Image

    assert Image.open(tmp_path / "f.png").size == Image.open(tmp_path / "p.png").size == (40, 30)
    tt = run_cli(src, "-o", tmp_path / "t.gif", "--turntable", "2", "--look", "macro", *small)
    assert tt.returncode == 0, tt.stderr
    assert "2 frames" in tt.stdout
    before = sorted(p.name for p in tmp_path.iterdir())
    for bad, msg in [
        (["--samples", "-3"], "-3 must be > 0"),
        (["--look", "glossy"], "look is 'glossy'"),
        (["-o", "/proc/fiberfill-test.png"], "is not writable"),
        (["-o", tmp_path / "missing" / "x.png"], "does not exist"),
        (["-o", tmp_path / "x.png", "--turntable", "3"], "must end in .gif or .mp4"),
        (["--aperture", "-1"], "aperture is"),
    ]:
        args = ["-o", tmp_path / "b.png", *small[:4], *bad]
        res = run_cli(src, *args)
        assert res.returncode == 2, (bad, res.stderr)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and "error:" in lines[0] and msg in lines[0], res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before
