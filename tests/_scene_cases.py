"""Every kind of Mitsuba scene fiberfill writes, captured as text without rendering.

``scenes(folder)`` renders each case with a stand-in for Mitsuba that keeps the scene XML
it is handed (and the SHA-256 of every file beside it: curves, ghost) instead of tracing
it; ``tests/data/mitsuba_scenes.json`` holds what the code gave when the scenes last
changed on purpose (the two scene writers joined; issue 28's framing, box filter and guide
passes). Run ``python tests/_scene_cases.py`` to rewrite that file (only when a scene is
meant to change).
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "data" / "mitsuba_scenes.json"


class _Mitsuba:
    """Takes the place of the ``mitsuba`` module: ``load_file`` keeps the scene's text."""

    def __init__(self):
        self.seen = []

    def load_file(self, path, **_options):
        path = Path(path)
        files = {
            p.name: hashlib.sha256(p.read_bytes()).hexdigest()[:16]
            for p in sorted(path.parent.iterdir())
            if p != path
        }
        xml = path.read_text()
        self.seen.append({"xml": xml, "files": files})
        return xml

    def render(self, scene, spp, seed):
        """Zeros of the film's size, with its channels (RGB, RGBA or the aovs')."""
        import re

        size = [int(re.search(f'name="{k}" value="(\\d+)"', scene)[1]) for k in ("height", "width")]
        aovs = re.search(r'name="aovs" value="([^"]*)"', scene)
        channels = 6 if aovs else 4 if 'value="rgba"' in scene else 3
        return np.zeros((*size, channels), np.float32)


def _aggregates(folder: Path):
    import trimesh
    from _io_cases import helix_aggregate

    plain = helix_aggregate(30, colors=False, seed=4)
    mixed = helix_aggregate(30, seed=5)
    mixed.params["kinds"] = [
        {"name": "light", "color": [0.8, 0.75, 0.7]},
        {"name": "dark", "color": [0.2, 0.2, 0.25], "melanin": [0.6, 0.1]},
        {"name": "red", "eumelanin": 0.3},
    ]
    box = folder / "box.ply"
    trimesh.creation.box(extents=(30, 30, 30)).export(box)
    ghosted = helix_aggregate(12, seed=6)
    # A description in the form every version reads (no type): the file, its bounds.
    ghosted.params["shape"] = {"name": "box", "source": str(box),
                               "bounds": [[-15, -15, -15], [15, 15, 15]]}  # fmt: skip
    return plain, mixed, ghosted


def _cases(plain, mixed, ghosted):
    """``(name, call)`` pairs; each call renders through the stand-in."""
    from fiberfill.render.look_render import render_look
    from fiberfill.render.mitsuba import render_image

    small = {"width": 40, "height": 30, "samples": 3}
    for name in ("studio", "floor", "macro", "flat"):
        yield f"look-{name}", lambda n=name: render_look(plain, n, **small)
        yield f"look-{name}-mixed", lambda n=name: render_look(mixed, n, **small)
        yield f"look-{name}-ghost", lambda n=name: render_look(ghosted, n, ghost=True, **small)
    yield "look-studio-up-z", lambda: render_look(mixed, "studio", up="z", **small)
    yield "look-floor-up-vector", lambda: render_look(plain, "floor", up=(0.2, 1, 0.1), **small)
    yield "look-macro-focus", lambda: render_look(mixed, "macro", focus_distance=30.0, **small)
    yield (
        "look-studio-diffuse-color",
        lambda: render_look(
            mixed, "studio", material="diffuse", color=(0.5, 0.2, 0.1), radius=0.3, **small
        ),
    )
    yield (
        "look-flat-overrides",
        lambda: render_look(
            mixed, "flat", material="diffuse", color=(0.1, 0.2, 0.3), max_depth=5, fov=20, **small
        ),
    )
    yield (
        "look-studio-camera",
        lambda: render_look(
            plain, "studio", origin=(0, 10, 90), target=(0, 2, 0), key=0.5, rim=0, **small
        ),
    )
    yield "render-hair", lambda: render_image(mixed, **small)
    yield "render-diffuse", lambda: render_image(plain, material="diffuse", view="top", **small)
    yield "render-ghost", lambda: render_image(ghosted, ghost=True, up="z", **small)
    yield (
        "render-options",
        lambda: render_image(
            plain,
            min_pixel_width=0,
            radius=0.2,
            max_depth=3,
            fov=45,
            color=(0.4, 0.4, 0.4),
            **small,
        ),
    )


def scenes(folder: Path, monkeypatch=None) -> dict:
    """``{case: [{"xml": text, "files": {name: sha256[:16]}}, ...]}`` for every case, and
    ``{"write-<material>": ...}`` for the scene files ``fiberfill.write`` puts beside."""
    import fiberfill as ff
    from fiberfill.render import mitsuba as render_mitsuba
    from fiberfill.render import scene as look_scene

    fake = _Mitsuba()
    patches = [(look_scene, "_import_mitsuba", lambda: fake),
               (look_scene, "choose_variant", str),
               (render_mitsuba, "_import_mitsuba", lambda: fake),
               (render_mitsuba, "choose_variant", str)]  # fmt: skip
    saved = [(m, k, getattr(m, k)) for m, k, _ in patches]
    for m, k, v in patches:
        setattr(m, k, v)
    out = {}
    try:
        plain, mixed, ghosted = _aggregates(folder)
        for name, call in _cases(plain, mixed, ghosted):
            fake.seen = []
            call()
            out[name] = fake.seen
    finally:
        for m, k, v in saved:
            setattr(m, k, v)
    for material in ("hair", "diffuse"):
        path = folder / f"w-{material}" / "scene.xml"
        path.parent.mkdir()
        ff.write(mixed, path, width=50, height=40, samples=5, material=material)
        out[f"write-{material}"] = [{"xml": path.read_text(), "files": {
            p.name: hashlib.sha256(p.read_bytes()).hexdigest()[:16]
            for p in sorted(path.parent.iterdir()) if p != path}}]  # fmt: skip
    return out


if __name__ == "__main__":
    import tempfile

    sys.path.insert(0, str(HERE))
    with tempfile.TemporaryDirectory() as tmp:
        got = scenes(Path(tmp))
    GOLDEN.parent.mkdir(exist_ok=True)
    GOLDEN.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}: {len(got)} cases")
