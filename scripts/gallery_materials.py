"""Gallery image of a density profile: a dense core and a fluffy shell in the bunny.

Fills the holed bunny scaled to 50 with short fibers whose middle vertices follow
``--profile 0:0.15,3:0.15,8:1``, and draws a slab through the middle (fibers whose middle
vertex lies within 2 units of the bunny's mid-plane) beside the density by depth reached
against the one asked. Writes ``docs/gallery/density_profile.png`` and its caption in
``docs/gallery/captions.json`` / ``README.md`` (the format of ``scripts/gallery.py``).

Usage: ``python scripts/gallery_materials.py`` (about a minute on 2 cores).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

import fiberfill as ff
from fiberfill.render import preview_image
from fiberfill.render.material_plots import _depth_panel
from fiberfill.render.plots import _pyplot, _save
from fiberfill.stats import depth_profile

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "gallery"
MESH = ROOT.parent / "shared" / "meshes" / "stanford-bunny.ply"
PROFILE = "0:0.15,3:0.15,8:1"
LENGTH, FILL, SEED, SLAB = 4.0, 0.012, 1, 1.5


def main():
    if not MESH.is_file():
        sys.exit(f"needs {MESH} (../shared/meshes beside the repository)")
    shape = ff.load_mesh(MESH, scale_to=50)
    prof = ff.DepthProfile.parse(PROFILE)
    t = time.perf_counter()
    agg = ff.fill(shape, length=LENGTH, fill_fraction=FILL, density_field=prof, rng=SEED,
                  crimp="t2d", measure=False)  # fmt: skip
    seconds = time.perf_counter() - t
    d = depth_profile(agg, shape=shape, probes=100_000)
    mids = agg.points[agg.offsets[:-1] + agg.counts // 2]
    lo, hi = shape.bounds
    zc = 0.5 * (lo[2] + hi[2])
    keep = np.flatnonzero(np.abs(mids[:, 2] - zc) < SLAB)
    o = agg.offsets
    idx = np.concatenate([np.arange(o[i], o[i + 1]) for i in keep])
    slab = ff.Aggregate(agg.points[idx], agg.counts[keep], agg.radii[keep], agg.lengths[keep])
    img = preview_image(slab, view="front", width=900, height=860, ink=2.2, depth_cue=0.3)
    plt = _pyplot()
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(12, 5.4), gridspec_kw={"width_ratios": [1.1, 1]})
    try:
        a0.imshow(img)
        a0.set_axis_off()
        a0.set_title(f"slab of {2 * SLAB:g} units through the middle: {len(keep)} of "
                     f"{agg.n_fibers} fibers", fontsize=10)  # fmt: skip
        _depth_panel(a1, d)
        a1.set_title(f"--profile {PROFILE}: density by depth (largest miss below "
                     f"{d['profile_compared_from_depth']:g}: "
                     f"{d['centres_profile_error']:.2f})", fontsize=10)  # fmt: skip
        fig.suptitle("Dense core, fluffy shell: the bunny (scaled to 50), l = 4, t2d, mean fill "
                     f"{100 * FILL:g} %", fontsize=11)  # fmt: skip
        fig.tight_layout()
        _save(fig, OUT / "density_profile.png", 100)
    finally:
        plt.close(fig)
    name = "density_profile.png"
    caption = {
        "title": "Density in space: a dense core and a fluffy shell (beyond the paper)",
        "panels": [
            {
                "panel": "left",
                "what": f"fibers whose middle vertex lies within {SLAB:g} of the "
                "bunny's mid-plane (z), seen from the front",
            },
            {
                "panel": "right",
                "what": "density of middle vertices (and of all vertices) by "
                "depth over a uniform fill's, against the asked profile (dashed)",
            },
        ],  # fmt: skip
        "note": f"`fiberfill fill ../shared/meshes/stanford-bunny.ply --scale-to 50 --length "
        f"{LENGTH:g} --fill {FILL:g} --profile {PROFILE} --seed {SEED}`: {agg.n_fibers} "
        f"fibers, {seconds:.0f} s (grid from the cache) on the shared 2-core machine. Within "
        "half a fiber length "
        "of the surface (grey band) the fit pushes fibers a little deeper; below it the "
        "profile is followed. Made by `scripts/gallery_materials.py`.",
    }
    index = OUT / "captions.json"
    captions = json.loads(index.read_text())
    captions[name] = caption
    index.write_text(json.dumps(captions, indent=1) + "\n")
    readme = OUT / "README.md"
    text = readme.read_text()
    head = f"## {caption['title']}"
    lines = [head, "", f"![{name}]({name})", "", "| panel | what |", "|---|---|"]
    lines += [f"| {p['panel']} | {p['what']} |" for p in caption["panels"]]
    lines += ["", caption["note"], ""]
    block = "\n".join(lines)
    if head in text:
        start = text.index(head)
        end = text.find("\n## ", start + 1)
        end = text.find("\nPaper I:", start) if end < 0 else end
        text = text[:start] + block + "\n" + text[end + 1 :]
    else:
        tail = text.index("Paper I:")
        text = text[:tail] + block + "\n" + text[tail:]
    readme.write_text(text)
    print(f"wrote {OUT / name} ({agg.n_fibers} fibers, {seconds:.1f} s)")


if __name__ == "__main__":
    main()
