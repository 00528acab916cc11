"""pbrt-v4 scene: its syntax checked by a small tokenizer and parser written from pbrt's
file-format description (directives, then ``"type name" value`` or ``[ values ]``)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from _io_cases import helix_aggregate

import fiberfill as ff
from fiberfill.io.pbrt import bezier_control_points

_TOKEN = re.compile(r'\s+|#[^\n]*|"[^"\n]*"|\[|\]|[^\s\[\]"#]+')
_DIRECTIVES = {
    "LookAt": 9,
    "Scale": 3,
    "Camera": 1,
    "Sampler": 1,
    "Integrator": 1,
    "Film": 1,
    "WorldBegin": 0,
    "LightSource": 1,
    "AttributeBegin": 0,
    "AttributeEnd": 0,
    "Material": 1,
    "Shape": 1,
}
_TYPES = {"integer", "float", "point3", "string", "rgb", "bool", "normal", "point2", "vector3"}


def tokenize(text: str) -> list[str]:
    pos, out = 0, []
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        assert m, f"cannot tokenize at {text[pos : pos + 30]!r}"
        tok = m.group()
        if not (tok.isspace() or tok.startswith("#")):
            out.append(tok)
        pos = m.end()
    return out


def parse(text: str) -> list[tuple[str, list, dict]]:
    """``[(directive, positional args, {name: (type, values)})]``; asserts on bad syntax."""
    toks, i, out = tokenize(text), 0, []
    while i < len(toks):
        name = toks[i]
        assert name in _DIRECTIVES, f"unknown directive {name!r}"
        i += 1
        args = []
        for _ in range(_DIRECTIVES[name]):
            args.append(toks[i].strip('"') if toks[i].startswith('"') else float(toks[i]))
            i += 1
        params = {}
        while i < len(toks) and toks[i].startswith('"'):
            decl = toks[i].strip('"').split()
            assert len(decl) == 2 and decl[0] in _TYPES, f"bad parameter {toks[i]}"
            i += 1
            values = []
            if toks[i] == "[":
                i += 1
                while toks[i] != "]":
                    values.append(toks[i])
                    i += 1
                i += 1
            else:
                values.append(toks[i])
                i += 1
            if decl[0] in ("string",):
                assert all(v.startswith('"') for v in values)
                values = [v.strip('"') for v in values]
            elif decl[0] == "integer":
                values = [int(v) for v in values]
            else:
                values = [float(v) for v in values]
            params[decl[1]] = (decl[0], values)
        out.append((name, args, params))
    return out


def _bezier(cp: np.ndarray, t: float) -> np.ndarray:
    u = 1 - t
    return u**3 * cp[0] + 3 * u * u * t * cp[1] + 3 * u * t * t * cp[2] + t**3 * cp[3]


@pytest.mark.parametrize("smooth", [True, False])
def test_pbrt_scene_parses_and_holds_one_curve_per_fiber(tmp_path, smooth):
    agg = helix_aggregate()
    path = tmp_path / "fibers.pbrt"
    ff.write(agg, path, smooth=smooth)
    statements = parse(path.read_text())
    names = [s[0] for s in statements]
    assert names.count("WorldBegin") == 1
    assert names.index("Camera") < names.index("WorldBegin") < names.index("Shape")
    assert (
        names.count("AttributeBegin")
        == names.count("AttributeEnd")
        == len(np.unique(agg.colors, axis=0))
    )
    shapes = [s for s in statements if s[0] == "Shape"]
    assert len(shapes) == agg.n_fibers and all(s[1] == ["curve"] for s in shapes)
    seen = []
    for _, _, p in shapes:
        assert p["type"] == ("string", ["cylinder"])
        assert p["basis"] == ("string", ["bezier"]) and p["degree"] == ("integer", [3])
        cp = np.reshape(p["P"][1], (-1, 3))
        assert p["P"][0] == "point3" and (len(cp) - 1) % 3 == 0  # pbrt's rule, degree 3
        assert p["width0"][1] == p["width1"][1]
        seen.append((cp, p["width0"][1][0]))
    # Every Bézier segment starts and ends on the fiber's vertices.
    by_start = {tuple(np.round(cp[0], 3)): (cp, w) for cp, w in seen}
    for i in range(agg.n_fibers):
        fiber = agg.fiber(i)
        cp, width = by_start[tuple(np.round(fiber[0], 3))]
        assert len(cp) == 3 * (len(fiber) - 1) + 1
        np.testing.assert_allclose(cp[0::3], fiber, rtol=1e-5, atol=1e-4)
        assert width == pytest.approx(2 * agg.radii[i], rel=1e-5)
        if not smooth:  # the exact polyline: the segment midpoint is the chord's midpoint
            mid = _bezier(cp[0:4], 0.5)
            np.testing.assert_allclose(mid, (fiber[0] + fiber[1]) / 2, atol=1e-4)


def test_smooth_bezier_is_c1_through_the_vertices():
    p = helix_aggregate(n_fibers=3).fiber(1)[None]
    cp = bezier_control_points(p, smooth=True)[0]
    # C1: at each inner vertex the incoming and outgoing handles are collinear and equal.
    for j in range(1, p.shape[1] - 1):
        k = 3 * j
        np.testing.assert_allclose(cp[k] - cp[k - 1], cp[k + 1] - cp[k], atol=1e-12)


def test_pbrt_shapes_only_and_camera_sees_the_aggregate(tmp_path):
    agg = helix_aggregate(colors=False)
    path = tmp_path / "shapes.pbrt"
    ff.write(agg, path, scene=False)
    names = [s[0] for s in parse(path.read_text())]
    assert "WorldBegin" not in names and "Camera" not in names
    assert names.count("Shape") == agg.n_fibers

    full = tmp_path / "full.pbrt"
    ff.write(agg, full, fov=30, resolution=(640, 640))
    look = next(s for s in parse(full.read_text()) if s[0] == "LookAt")[1]
    eye, target, up = np.array(look[:3]), np.array(look[3:6]), np.array(look[6:9])
    # Every vertex lands inside the image of that camera.
    from fiberfill.camera import Camera

    cam = Camera(tuple(eye), tuple(target), tuple(up), 30.0, 640, 640)
    uv, depth = cam.project(agg.points)
    assert (depth > 0).all() and (uv >= 0).all() and (uv <= 640).all()


def test_pbrt_parser_rejects_bad_syntax():
    with pytest.raises(AssertionError):
        parse('Shape "curve" "float width" [ 1 ] "P" [ 0 0 0 ]')
    with pytest.raises(AssertionError):
        parse("Frobnicate")


def test_pbrt_many_colours_get_a_material_per_fiber(tmp_path):
    rng = np.random.default_rng(5)
    n = 300  # more distinct colours than the writer groups
    pts = np.cumsum(rng.normal(size=(n * 4, 3)), axis=0)
    agg = ff.Aggregate(pts, np.full(n, 4), 0.05, 1.0, colors=rng.random((n, 3)))
    path = tmp_path / "many.pbrt"
    ff.write(agg, path)
    statements = parse(path.read_text())
    names = [s[0] for s in statements]
    assert names.count("AttributeBegin") == names.count("Material") == names.count("Shape") == n
    # Each Shape follows its own Material, whose colour is that fiber's.
    for k, (name, _, params) in enumerate(statements):
        if name != "Shape":
            continue
        material = statements[k - 1][2]["reflectance"][1]
        start = np.reshape(params["P"][1], (-1, 3))[0]
        fiber = int(np.argmin(np.linalg.norm(pts[::4] - start, axis=1)))
        np.testing.assert_allclose(material, agg.colors[fiber], atol=1e-4)


def test_pbrt_camera_is_the_preview_and_mitsuba_framing(tmp_path):
    # One camera for every renderer (fiberfill.camera, below io and render): the pbrt
    # scene's LookAt is the framing camera's eye and target, its fov pbrt's shorter side,
    # after the Scale -1 1 1 that turns pbrt's left-handed camera into the others' view.
    from fiberfill.camera import framing_camera

    agg = ff.fill(ff.builtin("sphere"), 32, rng=1, resolution=24, measures="none")
    for res in ((640, 480), (300, 600)):
        path = tmp_path / "s.pbrt"
        ff.io.pbrt.write(agg, path, resolution=res, fov=30.0)
        items = parse(path.read_text())
        names = [d for d, _, _ in items]
        assert names.index("Scale") < names.index("LookAt") < names.index("Camera")
        look = next(a for d, a, _ in items if d == "LookAt")
        cam = framing_camera(agg.points, view="front", up="y", width=res[0], height=res[1],
                             fov=30.0)  # fmt: skip
        np.testing.assert_allclose(look[:3], cam.origin, rtol=1e-5, atol=1e-4)
        np.testing.assert_allclose(look[3:6], cam.target, rtol=1e-5, atol=1e-4)
        fov = next(p for d, _, p in items if d == "Camera")["fov"][1][0]
        want = 30.0 if res[0] >= res[1] else np.degrees(2 * np.arctan(np.tan(np.radians(15)) / 2))
        assert fov == pytest.approx(want, rel=1e-5)
