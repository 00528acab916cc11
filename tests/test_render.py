"""Camera framing, the line preview and the plots: tiny images, real properties."""

import numpy as np
import pytest

from fiberfill import Aggregate, FiberfillError
from fiberfill.render import framing_camera, preview, preview_image, view_direction
from fiberfill.render.camera import VIEWS, Camera


def make_aggregate(seed=0, n=12, colors=None):
    """Straight and bent fibers in a 20-unit box, built by hand (no pipeline)."""
    rng = np.random.default_rng(seed)
    fibers = []
    for _ in range(n):
        start = rng.uniform(-10, 10, 3)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        t = np.linspace(0, 6, 8)[:, None]
        bend = 0.05 * t**2 * np.cross(d, [0.0, 0.0, 1.0])
        fibers.append(start + t * d + bend)
    pts = np.concatenate(fibers)
    return Aggregate(
        points=pts,
        counts=np.full(n, 8),
        radii=0.15,
        lengths=6.0,
        colors=colors,
        params={"shape": {"name": "test"}},
        convergence=np.linspace(0.8, 1.0, 10),
    )


def segment_mask(camera, agg, dilate=1):
    """Pixels within ``dilate`` pixels of the projected fiber segments (naive reference)."""
    uv, _ = camera.project(agg.points)
    mask = np.zeros((camera.height, camera.width), bool)
    for a, b in agg.segments():
        for t in np.linspace(0, 1, 64):
            u, v = uv[a] + t * (uv[b] - uv[a])
            i, j = int(np.floor(u)), int(np.floor(v))
            mask[max(j - dilate, 0) : j + dilate + 1, max(i - dilate, 0) : i + dilate + 1] = True
    return mask


def test_project_target_is_image_centre():
    cam = Camera((0, 0, 10), (0, 0, 0), (0, 1, 0), 30.0, 64, 48)
    uv, depth = cam.project(np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]]))
    assert np.allclose(uv[0], [32, 24])
    assert uv[1, 0] > 32 and np.isclose(uv[1, 1], 24)  # +x is right
    assert uv[2, 1] < 24 and np.isclose(uv[2, 0], 32)  # +y is up
    assert np.allclose(depth, 10)


@pytest.mark.parametrize("view", list(VIEWS) + ["1,2,3"])
def test_framing_fits_all_points_with_margin(view):
    agg = make_aggregate()
    cam = framing_camera(agg.points, view=view, width=80, height=60)
    uv, depth = cam.project(agg.points)
    assert (depth > 0).all()
    assert uv[:, 0].min() >= 0 and uv[:, 0].max() <= 80
    assert uv[:, 1].min() >= 0 and uv[:, 1].max() <= 60
    # Tight: the points span most of the limiting image side.
    span = np.ptp(uv, axis=0) / [80, 60]
    assert span.max() > 0.8


def test_bad_view_and_size_are_clear_errors():
    with pytest.raises(FiberfillError, match="view is 'sideways'"):
        view_direction("sideways")
    with pytest.raises(FiberfillError, match="non-zero"):
        view_direction("0,0,0")
    with pytest.raises(FiberfillError, match="width is 2"):
        framing_camera(np.zeros((2, 3)) + [[0, 0, 0], [1, 1, 1]], width=2, height=10)


def test_preview_draws_fibers_where_they_project(tmp_path):
    agg = make_aggregate()
    cam = framing_camera(agg.points, view="iso", width=96, height=72)
    img = preview_image(agg, camera=cam)
    assert img.shape == (72, 96, 3) and img.dtype == np.uint8
    dark = img.mean(axis=2) < 235
    assert dark.sum() > 100  # not blank
    on = segment_mask(cam, agg, dilate=0)
    assert dark[on].mean() > 0.8  # the pixels the fibers project to are drawn
    near = segment_mask(cam, agg, dilate=1)
    assert (dark & ~near).sum() <= 0.02 * dark.sum()  # and nothing elsewhere
    assert (img[~segment_mask(cam, agg, dilate=2)] == 255).all()  # white background


def test_preview_depth_cue_and_colours(tmp_path):
    agg = make_aggregate(colors=np.tile([0.9, 0.1, 0.1], (12, 1)))
    img = preview_image(agg, width=64, height=48).astype(int)
    ink = img < 250
    assert ink.any()
    # Red fibers absorb green and blue more than red.
    assert (img[..., 0][ink.any(axis=2)] >= img[..., 1][ink.any(axis=2)]).all()
    out = tmp_path / "p.png"
    preview(agg, out, width=64, height=48)
    assert out.stat().st_size > 100


def test_preview_bad_path_leaves_nothing(tmp_path):
    agg = make_aggregate()
    with pytest.raises(FiberfillError, match="must end in"):
        preview(agg, tmp_path / "p.gif", width=32, height=32)
    with pytest.raises(FiberfillError, match="does not exist"):
        preview(agg, tmp_path / "missing" / "p.png", width=32, height=32)
    assert list(tmp_path.iterdir()) == []


def test_plots_write_images(tmp_path):
    pytest.importorskip("matplotlib")
    from PIL import Image

    from fiberfill.render.plots import plot_convergence, plot_fibers

    agg = make_aggregate()
    plot_convergence([agg, agg], tmp_path / "c.png", labels=["a", "b"])
    fibers = [agg.fiber(i) for i in range(4)]
    plot_fibers(fibers, tmp_path / "f.png", titles=list("abcd"), columns=2)
    for name in ("c.png", "f.png"):
        im = np.asarray(Image.open(tmp_path / name).convert("L"))
        assert im.min() < 100 and im.max() == 255  # lines on white
    agg.convergence = None
    with pytest.raises(FiberfillError, match="no convergence"):
        plot_convergence(agg, tmp_path / "x.png")


def test_cli_fill_preview(tmp_path):
    import subprocess
    import sys

    from PIL import Image

    out = tmp_path / "p.png"
    cmd = [sys.executable, "-m", "fiberfill.cli", "fill", "builtin:sphere", "-n", "32"]
    cmd += ["--resolution", "24", "--seed", "1", "-q"]
    ok = subprocess.run(cmd + ["--preview", str(out)], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    im = np.asarray(Image.open(out).convert("L"))
    assert im.min() < 150 and (im == 255).mean() > 0.5
    bad = subprocess.run(
        cmd + ["--preview", str(tmp_path / "p.gif")], capture_output=True, text=True
    )
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == [
        f"fiberfill: error: --preview {str(tmp_path / 'p.gif')!r} must end in .png, .jpg or .jpeg"
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.png"]


def test_cli_presets_and_info_plots(tmp_path):
    import subprocess
    import sys

    import fiberfill as ff

    agg = make_aggregate()
    ff.write(agg, tmp_path / "a.npz")
    base = [sys.executable, "-m", "fiberfill.cli"]
    for cmd, out in (
        (["presets", "--plot", str(tmp_path / "p.png")], "p.png"),
        (["info", str(tmp_path / "a.npz"), "--plot", str(tmp_path / "c.png")], "c.png"),
    ):
        run = subprocess.run(base + cmd, capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        assert (tmp_path / out).stat().st_size > 1000
    bad = subprocess.run(
        base + ["presets", "--plot", str(tmp_path / "p.gif")], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "must end in" in bad.stderr


def test_the_flat_look_refuses_the_settings_it_has_not(tmp_path, capsys):
    """The flat look is plain geometry: lights, backdrop and lens given with it are refused
    by their flags (the CLI) or their names (the library), not ignored."""
    import fiberfill as ff
    from fiberfill.cli import main
    from fiberfill.render.looks import look

    agg = ff.fill(ff.builtin("sphere"), 20, resolution=16, rng=1, measures="none")
    ff.write(agg, tmp_path / "a.npz")
    argv = ["render", str(tmp_path / "a.npz"), "-o", str(tmp_path / "a.png"), "--look", "flat"]
    assert main([*argv, "--aperture", "0.1", "--light-strength", "2"]) == 2
    err = capsys.readouterr().err
    assert "takes no --light-strength, --aperture" in err and not (tmp_path / "a.png").exists()
    with pytest.raises(ff.FiberfillError, match="has no background"):
        look("flat", background=(0.2, 0.2, 0.2))
    assert look("flat", samples=8).samples == 8


def test_a_turntable_turns_about_the_aggregate_so_it_does_not_drift():
    """A look lifts its target along the image's up, off the axis through the aggregate's
    centre when the camera looks down; the turntable turns camera and target about the
    vertical axis through the centre, which stays at one pixel."""
    from fiberfill.render.look_render import turntable_cameras

    center = np.array([1.0, 2.0, -3.0])
    first = Camera(origin=(30.0, 25.0, 60.0), target=(2.5, 6.0, -1.5), up=(0.0, 1.0, 0.0),
                   fov=30.0, width=80, height=60)  # fmt: skip
    cams = turntable_cameras(first, 8, "y", center=center)
    spots = np.array([c.project(center[None])[0][0] for c in cams])
    assert np.abs(spots - spots[0]).max() < 1e-9
    # About the target, as before, when no centre is given: the centre then drifts.
    old = np.array([c.project(center[None])[0][0] for c in turntable_cameras(first, 8, "y")])
    assert np.abs(old - old[0]).max() > 1.0
