"""The Mitsuba scenes, one builder (``io.mitsuba.scene_document``) behind the flat scene and
every look: each scene's XML, and every file beside it, is what it was before."""

import json

from _scene_cases import GOLDEN, scenes


def test_every_scene_is_the_one_written_before_the_builders_were_joined(tmp_path):
    want = json.loads(GOLDEN.read_text())
    got = scenes(tmp_path)
    assert sorted(got) == sorted(want)
    for name in want:
        assert got[name] == want[name], name


def test_the_flat_look_is_one_look_of_look_scene_xml(tmp_path):
    """``look_scene_xml`` with ``look("flat")`` is the scene ``render.mitsuba`` writes, but
    for the film's one-pixel box filter (the denoiser's)."""
    from _io_cases import helix_aggregate

    from fiberfill.io import mitsuba as mitsuba_io
    from fiberfill.render.looks import look, look_camera, look_scene_xml

    agg = helix_aggregate(10, seed=2)
    flat = look("flat", samples=7)
    camera = look_camera(agg, flat, width=40, height=30)
    options = mitsuba_io.SceneOptions(width=40, height=30, samples=7, max_depth=flat.max_depth)
    mitsuba_io.write_scene(agg, tmp_path / "scene.xml", options, camera=camera)
    _, curves, _ = mitsuba_io.scene_files(agg, "scene", options, camera)
    written = (tmp_path / "scene.xml").read_text()
    assert '<rfilter type="gaussian"/>' in written
    box = written.replace('<rfilter type="gaussian"/>', '<rfilter type="box"/>')
    assert look_scene_xml(agg, camera, flat, curves) == box
