"""Gallery images of materials features: a density profile, and a recipe per part.

``density_profile.png``: a dense core and a fluffy shell in the bunny.

Fills the holed bunny scaled to 50 with short fibers whose middle vertices follow
``--profile 0:0.15,3:0.15,8:1``, and draws a slab through the middle (fibers whose middle
vertex lies within 2 units of the bunny's mid-plane) beside the density by depth reached
against the one asked.

``two_part_mixture.png``: the closed bunny and spot the cow joined into one mesh of two
closed parts, filled with ``--part-recipes house-dust,wool-tuft``.

Writes the images and their captions in ``docs/gallery/captions.json`` / ``README.md``
(the format of ``scripts/gallery.py``).

``wool_lock.jpg``: the wool-lock recipe beside the same fibers drawn isotropically, in the
studio look (Mitsuba).

``noodles_felt.jpg``: noodles settled in the bowl beside a felt layer laid down in a box.

Usage: ``python scripts/gallery_materials.py`` (a few minutes on 2 cores), or
``python scripts/gallery_materials.py wool-lock`` (or ``noodles``) for that image alone.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

import fiberfill as ff
from fiberfill.beyond.stats import depth_profile
from fiberfill.render import preview_image
from fiberfill.render.material_plots import _depth_panel
from fiberfill.render.plots import _pyplot, _save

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
                  crimp="t2d", measures="none")  # fmt: skip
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
    _caption(name, caption)
    print(f"wrote {OUT / name} ({agg.n_fibers} fibers, {seconds:.1f} s)")


def _caption(name, caption):
    index = OUT / "captions.json"
    captions = json.loads(index.read_text())
    captions[name] = caption
    index.write_text(json.dumps(captions, indent=1) + "\n")
    readme = OUT / "README.md"
    text = readme.read_text()
    head = f"## {caption['title']}"
    keys = list(caption["panels"][0])
    lines = [head, "", f"![{name}]({name})", "", "| " + " | ".join(keys) + " |"]
    lines += ["|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(str(p[k]) for k in keys) + " |" for p in caption["panels"]]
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


def two_parts():
    import tempfile

    import trimesh

    from fiberfill.beyond.parts import fill_parts

    a = ff.load_mesh(MESH.parent / "stanford-bunny-closed-3k.off", scale_to=50)
    b = ff.load_mesh(MESH.parent / "spot.obj", scale_to=45)
    va = a.vertices - a.vertices.mean(axis=0)
    vb = b.vertices - b.vertices.mean(axis=0)
    vb = np.c_[vb[:, 2], vb[:, 1], -vb[:, 0]] + [58.0, -6.0, 0]  # side on: head along +x
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bunny-and-spot.obj"
        faces = np.vstack([a.faces, b.faces + len(va)])
        trimesh.Trimesh(np.vstack([va, vb]), faces, process=False).export(path)
        mesh = ff.load_mesh(path)
        t = time.perf_counter()
        agg = fill_parts(mesh, ["house-dust", "wool-tuft"], fill_fraction=0.004, rng=SEED,
                         measures="none")  # fmt: skip
        seconds = time.perf_counter() - t
    img = preview_image(agg, view="front", width=1400, height=620, ink=1.4, depth_cue=0.5)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(12, 5.8))
    try:
        ax.imshow(img)
        ax.set_axis_off()
        parts = agg.params["parts"]
        ax.set_title(
            f"one mesh, two closed parts: {parts[0]['recipe']} in the bunny, "
            f"{parts[1]['recipe']} in the cow ({agg.n_fibers} fibers, fill 0.4 % in each)",
            fontsize=11,
        )
        fig.tight_layout()
        _save(fig, OUT / "two_part_mixture.png", 100)
    finally:
        plt.close(fig)
    _caption(
        "two_part_mixture.png",
        {
            "title": "A recipe per closed part: house dust in the bunny, wool in the cow "
            "(beyond the paper)",
            "panels": [
                {
                    "part": p["recipe"],
                    "volume": f"{p['volume']:.0f}",
                    "fibers": p["params"]["count"],
                }
                for p in agg.params["parts"]
            ],  # fmt: skip
            "note": "The closed bunny (stanford-bunny-closed-3k.off, 50 units) and spot "
            "(spot.obj, 45 units, turned side on) joined into one OBJ of two closed parts; "
            "`fiberfill fill "
            "bunny-and-spot.obj --part-recipes house-dust,wool-tuft --fill 0.004 --seed 1`, "
            f"{seconds:.0f} s with the grids built; line preview in each kind's recipe "
            "colour. Made by `scripts/gallery_materials.py`.",
        },
    )
    print(f"wrote {OUT / 'two_part_mixture.png'} ({agg.n_fibers} fibers, {seconds:.1f} s)")


def _side_by_side(name, aggs, rows, title, note, **look):
    """Render ``aggs`` in the studio look side by side into ``OUT / name`` and caption it:
    ``rows`` describe the panels (left, right), ``note(variant, seconds)`` says how it was
    made from the Mitsuba variant and the seconds both renders took."""
    from PIL import Image

    from fiberfill.render.look_render import render_look

    results = [render_look(agg, "studio", **look) for agg in aggs]
    seconds = sum(r.seconds for r in results)
    image = np.concatenate([r.image for r in results], axis=1)
    Image.fromarray(image).save(OUT / name, quality=90, optimize=True)
    panels = [{"panel": side, **row} for side, row in zip(("left", "right"), rows, strict=True)]
    _caption(name, {"title": title, "panels": panels,
                    "note": note(results[-1].variant, seconds)})  # fmt: skip
    print(f"wrote {OUT / name} ({seconds:.1f} s)")


def wool_lock(width=560, height=400, samples=32, count=1500):
    """``wool_lock.jpg``: the wool-lock recipe (combed along the shape's long axis) beside
    the same fibers drawn isotropically, in the studio look."""
    import dataclasses

    from fiberfill.beyond.orientation import axis_tensor, fiber_axes

    shape = ff.builtin("ellipsoid")
    kinds = ff.load_recipe("wool-lock").kinds
    tuft = [dataclasses.replace(k, orientation="isotropic") for k in kinds]
    aggs, rows = [], []
    for label, ks in (("wool-lock (axis:long:8)", kinds), ("the same fibers, isotropic", tuft)):
        agg = ff.fill(shape, count, kinds=ks, rng=SEED, measures="none")
        a = axis_tensor(fiber_axes(agg.points, agg.counts), agg.lengths)
        aggs.append(agg)
        diag = f"{a[0, 0]:.2f} {a[1, 1]:.2f} {a[2, 2]:.2f}"
        rows.append({"what": label, "axis tensor A11 A22 A33": diag})
    _side_by_side(
        "wool_lock.jpg", aggs, rows,
        "Orientation: a combed wool lock beside a random tuft of the same fibers (beyond the "
        "paper)",
        lambda variant, seconds: (
            f"`fiberfill fill builtin:ellipsoid --recipe wool-lock -n {count} --seed {SEED} -o "
            "lock.npz` (left) and the same with `--orientation isotropic` (right), each "
            f"`fiberfill render ... --look studio --width {width} --height {height} --samples "
            f"{samples}`; Mitsuba `{variant}`, {seconds:.0f} s for both on the shared 2-core "
            "machine. The recipe's fibers (t1j and t1e crimp, 15-40 long) keep their axes "
            "within 8 degrees of the ellipsoid's long axis through the fit. Made by "
            "`scripts/gallery_materials.py`."),
        width=width, height=height, samples=samples,
    )  # fmt: skip


#: The noodles in the bowl: about as many as it holds laid down (issue 23's 500).
NOODLES = 500


def noodles_and_felt(width=560, height=420, samples=32):
    """``noodles_felt.jpg``: noodles settled in builtin:bowl beside a felt layer laid down in
    builtin:box (``--settle``), in the studio look."""
    fills = [("noodles", dict(shape=ff.builtin("bowl"), count=NOODLES,
                              kinds=ff.load_recipe("noodles").kinds)),
             ("felt", dict(shape=ff.builtin("box"), count=300, crimp="t1e", length=20.0,
                           radius=0.25, color=(0.55, 0.5, 0.45)))]  # fmt: skip
    aggs, rows = [], []
    for label, kw in fills:
        t = time.perf_counter()
        agg = ff.fill(kw.pop("shape"), kw.pop("count"), settle="y", rng=SEED, measures="none",
                      **kw)  # fmt: skip
        aggs.append(agg)
        rows.append({"what": label,
                     "fibers kept": f"{agg.n_fibers} (no room: "
                                    f"{agg.measures.get('flex_dropped', 0)})",
                     "settle (s)": f"{time.perf_counter() - t:.0f}"})  # fmt: skip
    _side_by_side(
        "noodles_felt.jpg", aggs, rows,
        "Fibers that bend and settle: noodles in a bowl, a felt layer in a box (beyond the "
        "paper: the paper's next step)",
        lambda variant, seconds: (
            f"`fiberfill fill builtin:bowl --recipe noodles --settle -n {NOODLES} --seed "
            f"{SEED}` "
            "(left) and `fiberfill fill builtin:box --crimp t1e --length 20 --radius 0.25 "
            f"--settle -n 300 --seed {SEED}` (right), each `fiberfill render ... --look studio "
            f"--view iso --width {width} --height {height} --samples {samples}`; Mitsuba "
            f"`{variant}`, {seconds:.0f} s to render both on the shared 2-core machine. "
            "Fibers are laid down one at a time: each falls down y onto the ones below it, "
            "bends over them and touches them without crossing; one that finds no room is "
            "laid down again from a new pose (docs/flex.md). Made by "
            "`scripts/gallery_materials.py`."),
        width=width, height=height, samples=samples, view="iso",
    )  # fmt: skip


if __name__ == "__main__":
    one = {"wool-lock": wool_lock, "noodles": noodles_and_felt}
    if len(sys.argv) == 2 and sys.argv[1] in one:
        one[sys.argv[1]]()
        sys.exit()
    main()
    two_parts()
    wool_lock()
    noodles_and_felt()
