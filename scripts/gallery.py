"""Reproduce the paper's figures on the real meshes: ``make gallery`` -> docs/gallery/.

Sakurai & Miyata's Fig. 2 (single fibers of the Table 1 presets), Figs. 5-6 (initial
placement and adjustment progress on the bunny), Fig. 7 (the four Table 2 crimps on the
bunny and the dragon), Fig. 8 (fiber length 20 and 5) and Fig. 9 (1024 and 512 fibers).
Meshes come from ../shared/meshes/ and are scaled so that the largest side of the
bounding box is 50 units (SPEC §6: the paper does not give the models' size; this is an
assumption). Every panel's parameters go into docs/gallery/README.md.

Usage::

    python scripts/gallery.py                 # everything (several minutes on 2 cores)
    python scripts/gallery.py --only fig7     # one figure
    python scripts/gallery.py --samples 16    # quicker, noisier renders
    python scripts/gallery.py --only looks    # the looks row, from the default commands

Aggregates are cached in out/gallery-cache/ so that re-rendering does not refill.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

import fiberfill as ff
from fiberfill.render.mitsuba import render_image
from fiberfill.render.plots import plot_convergence, plot_fibers

ROOT = Path(__file__).resolve().parent.parent
MESHES = ROOT.parent / "shared" / "meshes"
OUT = ROOT / "docs" / "gallery"
CACHE = ROOT / "out" / "gallery-cache"
SHAPES = {"bunny": "stanford-bunny.ply", "dragon": "stanford-dragon-res3.obj"}
SCALE = 50.0
RESOLUTION = 96  # signed distance grid cells on the longest side
SEED = 1
PANEL = (480, 400)  # pixels of one render panel

log = logging.getLogger("gallery")
CAPTIONS: dict[str, dict] = {}
_shapes: dict = {}


def shape_and_grid(name):
    if name not in _shapes:
        shape = ff.load_mesh(MESHES / SHAPES[name], scale_to=SCALE)
        t = time.perf_counter()
        # Padded for the longest fibers used here (l = 20), shared by every fill.
        grid = ff.sdf_grid(shape, resolution=RESOLUTION, max_fiber_length=20.0)
        log.info("%s: grid %s in %.1f s", name, grid.values.shape, time.perf_counter() - t)
        _shapes[name] = (shape, grid)
    return _shapes[name]


def aggregate(name, *, count=2048, crimp="t2d", length=10.0, max_moves=2000, misfit="keep"):
    """A fill of mesh ``name``, cached on disk by its parameters."""
    key = f"{name}-n{count}-{crimp}-l{length:g}-m{max_moves}-{misfit}-s{SEED}-r{RESOLUTION}"
    path = CACHE / f"{key}.npz"
    if path.is_file():
        return ff.read(path)
    shape, grid = shape_and_grid(name)
    t = time.perf_counter()
    agg = ff.fill(
        shape,
        count,
        crimp=crimp,
        length=length,
        # The paper's single-step search (schedule 1), so rounds compare with its figures.
        fit_params=ff.FitParams(max_moves=max_moves, misfit=misfit, schedule=(1.0,)),
        grid=grid,
        rng=SEED,
        measures="full",  # the captions' containment is by the exact distance
    )
    log.info("%s: filled in %.1f s, I = %s", key, time.perf_counter() - t, agg.measures["I"])
    CACHE.mkdir(parents=True, exist_ok=True)
    ff.write(agg, path)
    return agg


def panel(agg, label, samples, **options):
    opts = {"width": PANEL[0], "height": PANEL[1], "samples": samples, "view": "front"}
    opts |= options
    result = render_image(agg, **opts)
    log.info("rendered %s in %.1f s (%s)", label, result.seconds, result.variant)
    return result


def montage(images, labels, path, columns):
    """Panels side by side with a label under each; written as JPEG (or PNG) to ``path``."""
    from PIL import Image, ImageDraw, ImageFont

    h, w = images[0].shape[:2]
    band = 28
    rows = -(-len(images) // columns)
    sheet = Image.new("RGB", (columns * w, rows * (h + band)), "white")
    draw = ImageDraw.Draw(sheet)
    try:
        font = ImageFont.load_default(size=15)
    except TypeError:  # Pillow < 10.1
        font = ImageFont.load_default()
    for i, (img, text) in enumerate(zip(images, labels, strict=True)):
        x, y = (i % columns) * w, (i // columns) * (h + band)
        sheet.paste(Image.fromarray(img), (x, y))
        tw = draw.textlength(text, font=font)
        draw.text((x + (w - tw) / 2, y + h + 5), text, fill=(20, 20, 20), font=font)
    path = OUT / path
    if path.suffix == ".png":
        sheet.save(path, optimize=True)
    else:
        sheet.save(path, quality=88, optimize=True)
    log.info("wrote %s (%d kB)", path.relative_to(ROOT), path.stat().st_size // 1024)


#: Rounds I the paper reports (SPEC §6), by figure panel.
PAPER_I = {
    ("bunny", "t2a", 10.0, 2048): 35,
    ("bunny", "t2b", 10.0, 2048): 54,
    ("bunny", "t2c", 10.0, 2048): 37,
    ("bunny", "t2d", 10.0, 2048): 31,
    ("dragon", "t2a", 10.0, 2048): 28,
    ("dragon", "t2b", 10.0, 2048): 37,
    ("dragon", "t2c", 10.0, 2048): 27,
    ("dragon", "t2d", 10.0, 2048): 30,
    ("bunny", "t2d", 20.0, 2048): 71,
    ("bunny", "t2d", 5.0, 2048): 17,
    ("bunny", "t2d", 10.0, 1024): 31,
    ("bunny", "t2d", 10.0, 512): 32,
}


def describe(agg, label):
    """One table row of a panel's parameters and results."""
    m, p = agg.measures, agg.params
    kind = p["kinds"][0]
    c = kind["crimp"]
    length = float(kind["length"]["a"])
    mesh = Path(p["shape"].get("source") or "").name
    short = "bunny" if "bunny" in mesh else "dragon"
    paper = PAPER_I.get((short, c.get("name"), length, int(p["count"])))
    if p["fit"]["max_moves"] < 2000:
        paper = None  # an intermediate stage, not a steady state
    return {
        "panel": label,
        "mesh": mesh,
        "crimp": f"{c.get('name')}: phi [{c['phi_min']:g}, {c['phi_max']:g}], "
        f"theta [{c['theta_min']:g}, {c['theta_max']:g}]",
        "l": f"{length:g}",
        "fibers": str(agg.n_fibers),
        "moves cap": str(p["fit"]["max_moves"]),
        "I": str(m.get("I")),
        "paper I": "-" if paper is None else str(paper),
        "vertices inside": f"{100 * m['vertex_containment']:.3f} %",
        "fibers inside": f"{100 * m['fiber_containment']:.2f} %",
        # Whether the fill draws the outline (SPEC §7 and beyond: measure.surface_coverage).
        "surface coverage": "-"
        if m.get("surface_coverage") is None
        else f"{m['surface_coverage']:.3f} (uniform {m['surface_coverage_uniform']:.3f})",
    }


def fig2(args):
    names = [f"t1{c}" for c in "abcdefghij"]
    fibers = [ff.crimped_fibers(1, n, 10.0, rng=SEED)[0] for n in names]
    titles = [f"({n[-1]}) {ff.PRESETS[n].look}" for n in names]
    plot_fibers(fibers, OUT / "fig2_presets.png", titles=titles, columns=5)
    CAPTIONS["fig2_presets.png"] = {
        "title": "Fig. 2: single fibers of the ten Table 1 presets",
        "panels": [
            {
                "panel": t,
                "crimp": f"{n}: phi [{ff.PRESETS[n].phi_min:g}, {ff.PRESETS[n].phi_max:g}], "
                f"theta [{ff.PRESETS[n].theta_min:g}, {ff.PRESETS[n].theta_max:g}]",
            }
            for n, t in zip(names, titles, strict=True)
        ],
        "note": "32 vertices, length 10, seed 1; drawn in each fiber's own frame seen "
        "25 degrees off its first bending plane (darker = nearer).",
    }


def fig5_6(args):
    stages = [(0, "initial placement"), (4, "after 4 rounds"), (12, "after 12 rounds")]
    aggs = [aggregate("bunny", max_moves=k) for k, _ in stages]
    final = aggregate("bunny")
    aggs.append(final)
    labels = [t for _, t in stages] + [f"steady state (I = {final.measures['I']})"]
    # One camera for every stage (framed on the initial placement and the mesh), so the
    # panels line up.
    first = panel(aggs[0], labels[0], args.samples, ghost=True)
    results = [first] + [
        panel(a, t, args.samples, ghost=True, camera=first.camera)
        for a, t in zip(aggs[1:], labels[1:], strict=True)
    ]
    montage([results[0].image], [labels[0]], "fig5_placement_bunny.jpg", 1)
    full = [
        f"{t}: {100 * a.measures['vertex_containment']:.2f} % inside"
        for a, t in zip(aggs, labels, strict=True)
    ]
    montage([r.image for r in results], full, "fig6_adjustment_bunny.jpg", 2)
    CAPTIONS["fig5_placement_bunny.jpg"] = {
        "title": "Fig. 5: initial placement on the bunny (middle vertices inside, fibers "
        "stick out), the mesh shown as a faint ghost",
        "panels": [describe(aggs[0], labels[0])],
        "render": render_note(results[0], ghost=True),
    }
    CAPTIONS["fig6_adjustment_bunny.jpg"] = {
        "title": "Figs. 5-6: adjustment progress on the bunny: the same fibers after 0, 4, "
        "12 rounds and at the steady state (misfit policy 'keep', as the paper)",
        "panels": [describe(a, t) for a, t in zip(aggs, labels, strict=True)],
        "render": render_note(results[0], ghost=True),
    }
    plot_convergence(
        final, OUT / "convergence_bunny.png", labels=["bunny, 2048 fibers, T2 d, l = 10"]
    )
    CAPTIONS["convergence_bunny.png"] = {
        "title": "Share of vertices inside (fitting grid) per adjustment round, Fig. 6's fill",
        "panels": [describe(final, "bunny")],
    }


def fig7(args):
    looks = {"t2a": "straight", "t2b": "curved one way", "t2c": "wavy", "t2d": "swirl"}
    for name in ("bunny", "dragon"):
        aggs = [aggregate(name, crimp=c) for c in looks]
        labels = [
            f"({c[-1]}) T2 {c[-1]}: {look}, I = {a.measures['I']}"
            for (c, look), a in zip(looks.items(), aggs, strict=True)
        ]
        size = PANEL if name == "bunny" else (560, 360)  # the dragon is wide
        results = [
            panel(a, t, args.samples, width=size[0], height=size[1])
            for a, t in zip(aggs, labels, strict=True)
        ]
        montage([r.image for r in results], labels, f"fig7_{name}.jpg", 2)
        CAPTIONS[f"fig7_{name}.jpg"] = {
            "title": f"Fig. 7: the four Table 2 crimps in the {name}, 2048 fibers, l = 10",
            "panels": [describe(a, t) for a, t in zip(aggs, labels, strict=True)],
            "render": render_note(results[0]),
        }
        plot_convergence(
            aggs,
            OUT / f"convergence_{name}_crimps.png",
            labels=list(looks.values()),
            title=f"{name}: 2048 fibers, l = 10",
        )
        CAPTIONS[f"convergence_{name}_crimps.png"] = {
            "title": f"Convergence of the four Fig. 7 fills of the {name}",
            "panels": [describe(a, t) for a, t in zip(aggs, labels, strict=True)],
        }


def fig8(args):
    aggs = [aggregate("bunny", length=20.0), aggregate("bunny", length=5.0)]
    labels = [f"(a) l = 20, I = {aggs[0].measures['I']}", f"(b) l = 5, I = {aggs[1].measures['I']}"]
    results = [panel(a, t, args.samples) for a, t in zip(aggs, labels, strict=True)]
    montage([r.image for r in results], labels, "fig8_length_bunny.jpg", 2)
    CAPTIONS["fig8_length_bunny.jpg"] = {
        "title": "Fig. 8: fiber length 20 and 5 in the bunny (2048 fibers, T2 d)",
        "panels": [describe(a, t) for a, t in zip(aggs, labels, strict=True)],
        "render": render_note(results[0]),
    }


def fig9(args):
    aggs = [aggregate("bunny", count=1024), aggregate("bunny", count=512)]
    labels = [
        f"(a) 1024 fibers, I = {aggs[0].measures['I']}",
        f"(b) 512 fibers, I = {aggs[1].measures['I']}",
    ]
    results = [panel(a, t, args.samples) for a, t in zip(aggs, labels, strict=True)]
    montage([r.image for r in results], labels, "fig9_count_bunny.jpg", 2)
    CAPTIONS["fig9_count_bunny.jpg"] = {
        "title": "Fig. 9: 1024 and 512 fibers in the bunny (T2 d, l = 10)",
        "panels": [describe(a, t) for a, t in zip(aggs, labels, strict=True)],
        "render": render_note(results[0]),
    }


def dust(args):
    """Beyond the paper: the house-dust recipe in the bunny, fibers touching, never crossing."""
    shape, grid = shape_and_grid("bunny")
    recipe = ff.load_recipe("house-dust")
    count = 3000
    agg = ff.fill(shape, count, kinds=recipe.kinds, grid=grid, rng=SEED, no_overlap=True)
    m = agg.measures
    label = (  # short enough for the panel's width; the caption has the rest
        f"{agg.n_fibers} fibers, {len(recipe.kinds)} kinds, no overlap: "
        f"{100 * m['vertex_containment']:.2f} % inside, coverage {m['surface_coverage']:.2f}"
    )
    result = panel(agg, label, args.samples, material="diffuse")
    montage([result.image], [label], "dust_bunny.jpg", 1)
    kinds = ", ".join(
        f"{k.name} {100 * k.proportion:.0f} % ({k.crimp.name}, radius {k.radius:g})"
        for k in recipe.kinds
    )
    note = render_note(result)
    note["material"] = "diffuse, each kind in its recipe colour"
    CAPTIONS["dust_bunny.jpg"] = {
        "title": "Beyond the paper: a house-dust mixture in the bunny (recipe house-dust)",
        "note": f"`ff.fill(bunny, {count}, kinds=ff.load_recipe('house-dust').kinds, "
        f"no_overlap=True, rng={SEED})`, default fit (coarse-to-fine, replace). Kinds: "
        f"{kinds}. No two segments of different fibers closer than the sum of their radii; "
        f"volume fraction {100 * m['volume_fraction']:.3f} %; surface coverage "
        f"{m['surface_coverage']:.3f} (uniform random vertices "
        f"{m['surface_coverage_uniform']:.3f}; fast measures).",
        "render": note,
    }


#: The aggregates of issue 13's looks (bench_looks.py measures their convergence): (fill
#: command, the library call it makes).
LOOK_SHOTS = {
    "dust": (
        "../shared/meshes/stanford-bunny.ply --scale-to 50 --recipe house-dust -n 4000 "
        "--no-overlap --resolution 96 --seed 1",
        dict(shape="bunny", recipe="house-dust", count=4000, no_overlap=True),
    ),
    "cotton": (
        "builtin:sphere --recipe cotton-ball -n 8000 --seed 1",
        dict(shape="builtin:sphere", recipe="cotton-ball", count=8000, no_overlap=False),
    ),
    "wool": (
        "builtin:ellipsoid --recipe wool-tuft -n 5000 --seed 1",
        dict(shape="builtin:ellipsoid", recipe="wool-tuft", count=5000, no_overlap=False),
    ),
}


def look_aggregate(key):
    """The aggregate of a looks shot, cached in out/gallery-cache/."""
    _, spec = LOOK_SHOTS[key]
    path = CACHE / f"looks-{key}-n{spec['count']}-s{SEED}-r{RESOLUTION}.npz"
    if path.is_file():
        return ff.read(path)
    if spec["shape"] == "bunny":
        shape = ff.load_mesh(MESHES / SHAPES["bunny"], scale_to=SCALE)
    else:
        shape = ff.shape_from_spec(spec["shape"])
    t = time.perf_counter()
    agg = ff.fill(
        shape,
        spec["count"],
        kinds=ff.load_recipe(spec["recipe"]).kinds,
        resolution=RESOLUTION,
        no_overlap=spec["no_overlap"],
        rng=SEED,
    )
    log.info("looks %s: filled in %.1f s", key, time.perf_counter() - t)
    CACHE.mkdir(parents=True, exist_ok=True)
    ff.write(agg, path)
    return agg


#: The looks row (issue 28): the commands a user types, with every default, on the shipped
#: cow and on the bunny: (file, fill command, render options, what it shows).
DEFAULT_SHOTS = [
    ("looks_spot_studio.jpg", "builtin:spot -n 2048 --seed 1", [], "Spot, the studio look"),
    (
        "looks_bunny_studio.jpg",
        "../shared/meshes/stanford-bunny.ply --scale-to 50 -n 2048 --seed 1",
        [],
        "the bunny, the studio look (the default)",
    ),  # fmt: skip
    ("looks_bunny_macro.jpg", None, ["--look", "macro"], "the bunny close up, depth of field"),
    ("looks_bunny_floor.jpg", None, ["--look", "floor"], "the bunny resting on a floor"),
    ("looks_bunny_ghost.jpg", None, ["--ghost"], "the bunny with its mesh as a ghost"),
]


def _cli(*args) -> str:
    """Run ``fiberfill ARGS`` as a user would, from the repository root; its output."""
    import subprocess

    cmd = [sys.executable, "-m", "fiberfill.cli", *map(str, args)]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True)
    return (done.stdout.strip().splitlines() or [""])[-1]


def looks(args):
    """Beyond the paper: the looks from the default commands (issue 28), and a turntable."""
    CACHE.mkdir(parents=True, exist_ok=True)
    fill_cmd = None
    for name, fill, options, what in DEFAULT_SHOTS:
        if fill is not None:
            fill_cmd = fill
            npz = CACHE / f"looks-{Path(name).stem.split('_')[1]}.npz"
            _cli("fill", *fill.split(), "-o", npz, "-q")
        said = _cli("render", npz, "-o", OUT / name, *options)
        log.info("%s: %s", name, said)
        render_cmd = " ".join(["fiberfill render", f"{npz.stem[6:]}.npz", "-o", name, *options])
        CAPTIONS[name] = {
            "title": f"Looks: {what}",
            "note": f"`fiberfill fill {fill_cmd} -o {npz.stem[6:]}.npz` then `{render_cmd}`: "
            "every other setting the default (800x600, 16 samples per pixel denoised, "
            "framing, exposure, fiber colour and backdrop chosen from the aggregate). It "
            f"printed: {said.split('(', 1)[1].rstrip(')')}, on the shared 2-core machine "
            f"(load average {os.getloadavg()[0]:.0f} when it finished).",
        }
    name = "looks_bunny_turntable.gif"
    opts = ["--turntable", "24", "--width", "320", "--height", "240"]
    said = _cli("render", npz, "-o", OUT / name, *opts)
    log.info("%s: %s", name, said)
    CAPTIONS[name] = {
        "title": "Looks: a turntable of the bunny (`--turntable 24`)",
        "note": f"`fiberfill render bunny.npz -o {name} {' '.join(opts)}` (the bunny above): "
        "the camera and its lights turn about the vertical axis through the aggregate's "
        "centre, which stays put; the framing holds every frame. It printed: "
        f"{said.split('(', 1)[1].rstrip(')')} (load average {os.getloadavg()[0]:.0f}).",
    }
    for old in ("looks_dust_floor.jpg", "looks_cotton_ball.jpg", "looks_wool_macro.jpg",
                "looks_dust_turntable.gif"):  # fmt: skip
        RETIRED.add(old)


#: Gallery images no longer made (their captions are dropped from captions.json).
RETIRED: set = set()


def render_note(result, ghost=False):
    return {
        "mitsuba_variant": result.variant,
        "panel_pixels": [result.camera.width, result.camera.height],
        "samples": int(ARGS.samples),
        "material": "hair (dark brown)",
        "view": "front (+z, y up)",
        "ghost": ghost,
        "seconds_per_panel": round(result.seconds, 1),
    }


FIGURES = {
    "fig2": fig2,
    "fig5": fig5_6,
    "fig7": fig7,
    "fig8": fig8,
    "fig9": fig9,
    "dust": dust,
    "looks": looks,
}
ARGS = None


def write_readme():
    index = OUT / "captions.json"
    old = json.loads(index.read_text()) if index.is_file() else {}
    old.update(CAPTIONS)
    for name in RETIRED:
        old.pop(name, None)
    index.write_text(json.dumps(old, indent=1) + "\n")
    lines = [
        "# Gallery: the paper's figures reproduced",
        "",
        "Made by `make gallery` (`scripts/gallery.py`). Meshes from `../shared/meshes/`, "
        f"scaled so the largest side of the bounding box is {SCALE:g} units (an assumption, "
        "SPEC §6: the paper does not give the models' size). Signed distance grid "
        f"{RESOLUTION} cells on the longest side; seed {SEED}; 32 vertices per fiber; "
        "adjustment with the paper's single-step search (Δ one segment, δ = Δ / (l/2) "
        "radians, `schedule=(1,)`) and the paper's misfit rule (fibers that cannot fit "
        "stay where they stop). "
        "Renders: Mitsuba 3 path tracer, fibers as linear curves with the fiber "
        "radius (0.05, drawn at least 0.8 px wide), a hair BSDF, white environment and a "
        "soft key light. Containment is by exact signed distance (SPEC §7).",
        "",
    ]
    order = [
        "fig2_presets.png",
        "fig5_placement_bunny.jpg",
        "fig6_adjustment_bunny.jpg",
        "convergence_bunny.png",
        "fig7_bunny.jpg",
        "fig7_dragon.jpg",
        "convergence_bunny_crimps.png",
        "convergence_dragon_crimps.png",
        "fig8_length_bunny.jpg",
        "fig9_count_bunny.jpg",
        "dust_bunny.jpg",
        "looks_spot_studio.jpg",
        "looks_bunny_studio.jpg",
        "looks_bunny_macro.jpg",
        "looks_bunny_floor.jpg",
        "looks_bunny_ghost.jpg",
        "looks_bunny_turntable.gif",
    ]
    for name in sorted(old, key=lambda n: order.index(n) if n in order else len(order)):
        c = old[name]
        lines += [f"## {c['title']}", "", f"![{name}]({name})", ""]
        rows = c.get("panels", [])
        if rows:
            keys = list(rows[0])
            lines.append("| " + " | ".join(keys) + " |")
            lines.append("|" + "---|" * len(keys))
            lines += ["| " + " | ".join(str(r.get(k, "")) for k in keys) + " |" for r in rows]
        if "note" in c:
            lines += ["", c["note"]]
        if "render" in c:
            r = c["render"]
            lines += [
                "",
                f"Rendered with Mitsuba `{r['mitsuba_variant']}`, {r['panel_pixels'][0]}x"
                f"{r['panel_pixels'][1]} px per panel, {r['samples']} samples per pixel, "
                f"{r['material']}, view {r['view']}"
                + (", mesh as a faint ghost" if r.get("ghost") else "")
                + f"; {r['seconds_per_panel']} s per panel on the shared 2-core machine.",
            ]
        lines.append("")
    lines += [
        "Paper I: the rounds the paper reports for the same case (SPEC §6; its models' "
        "scale is unknown, so compare trends, not values).",
        "",
    ]
    (OUT / "README.md").write_text("\n".join(lines))


def main(argv=None):
    global ARGS
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", choices=list(FIGURES), action="append")
    parser.add_argument("--samples", type=int, default=64)
    ARGS = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    OUT.mkdir(parents=True, exist_ok=True)
    for key in ARGS.only or list(FIGURES):
        FIGURES[key](ARGS)
    write_readme()
    return 0


if __name__ == "__main__":
    sys.exit(main())
