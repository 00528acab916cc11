"""Render looks, denoised: which sample count the denoiser needs (issue 28).

Writes benchmarks/results/denoise.md. The default render, `fiberfill render A.npz -o
A.png` (800x600, studio look), of the Stanford bunny filled with 2048 fibers by the
default recipe: plain renders (no denoiser) and denoised ones at a few sample counts,
against a 512-sample plain render with another seed. All share the camera, the exposure
and the backdrop of the default render, so only the noise differs. The error is the RMS
difference of the 8-bit sRGB images; "alone" removes the reference's own noise, a^2/512,
with ``a`` fitted to the plain rows (e(N)^2 = a^2 (1/N + 1/512)), as in bench_looks.

Also writes docs/denoise_side_by_side.jpg: the same crop of the 16-sample plain, the
16-sample denoised (the default), the 256-sample plain render and the reference, each with
its RMS difference and time (not with --quick).

Usage: ``python benchmarks/bench_denoise.py [--quick]`` (quick: 400x300, a 128-sample
reference; a few minutes instead of about fifteen on the shared 2-core machine).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402
from _common import table, write_section  # noqa: E402

import fiberfill as ff  # noqa: E402
from fiberfill.render.look_render import render_look  # noqa: E402
from fiberfill.render.scene import GUIDE_SAMPLES  # noqa: E402

BUNNY = ROOT.parent / "shared" / "meshes" / "stanford-bunny.ply"
PLAIN = [16, 32, 256]
DENOISED = [8, 16, 32]
SHEET = """

The same crop of four of them, doubled (nearest), from this run:

![16 samples plain and denoised, 256 plain, the reference](docs/denoise_side_by_side.jpg)"""


def rms(a, b) -> float:
    return float(np.sqrt(np.mean((a.astype(float) - b.astype(float)) ** 2)))


SIDE_BY_SIDE = ROOT / "docs" / "denoise_side_by_side.jpg"


def side_by_side(panels, path: Path, crop=(0.3, 0.25, 0.3, 0.3)) -> None:
    """A 2x2 sheet of the same crop of each ``(image, label)`` panel, doubled in size
    (nearest), with its label under it."""
    from PIL import Image, ImageDraw

    h, w = panels[0][0].shape[:2]
    x0, y0, cw, ch = int(crop[0] * w), int(crop[1] * h), int(crop[2] * w), int(crop[3] * h)
    bar = 26
    sheet = Image.new("RGB", (4 * cw, 2 * (2 * ch + bar)), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for i, (image, label) in enumerate(panels):
        tile = Image.fromarray(image[y0 : y0 + ch, x0 : x0 + cw]).resize(
            (2 * cw, 2 * ch), Image.NEAREST
        )
        x, y = (i % 2) * 2 * cw, (i // 2) * (2 * ch + bar)
        sheet.paste(tile, (x, y))
        draw.text((x + 8, y + 2 * ch + 6), label, fill=(0, 0, 0))
    tmp = path.with_suffix(".tmp.jpg")
    sheet.save(tmp, quality=90)
    tmp.replace(path)


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    size, reference = ((400, 300), 128) if args.quick else ((800, 600), 512)
    agg = ff.fill(ff.load_mesh(BUNNY, scale_to=50), 2048, rng=1)
    t = time.perf_counter()
    default = render_look(agg, "studio", width=size[0], height=size[1])
    default_s = time.perf_counter() - t
    fixed = dict(width=size[0], height=size[1], camera=default.camera,
                 exposure=default.exposure, background=default.background)  # fmt: skip
    ref = render_look(agg, "studio", samples=reference, denoise=False, seed=99, **fixed)
    rows, images = [], {}
    for spp, denoise in [(n, False) for n in PLAIN] + [(n, True) for n in DENOISED]:
        t = time.perf_counter()
        r = render_look(agg, "studio", samples=spp, denoise=denoise, seed=1, **fixed)
        rows.append([spp, denoise, rms(r.image, ref.image), time.perf_counter() - t])
        images[spp, denoise] = r.image
        print(rows[-1], flush=True)
    plain = [(n, e) for n, d, e, _ in rows if not d]
    x = np.array([1 / n + 1 / reference for n, _ in plain])
    e2 = np.array([e for _, e in plain]) ** 2
    a2 = float(np.sum(x * e2) / np.sum(x * x))
    own = a2 / reference
    body_rows = [[n, "yes" if d else "no", e, math.sqrt(max(e * e - own, 0.0)), s]
                 for n, d, e, s in rows]  # fmt: skip
    worth = ", ".join(f"{n} denoised ~ {a2 / max(e * e - own, 1e-9):.0f} plain"
                      for n, d, e, _ in rows if d)  # fmt: skip
    if not args.quick:
        said = {(n, d): f"{n} samples{', denoised' if d else ', plain'}: {e:.1f} levels RMS, "
                f"{t:.1f} s" for n, d, e, t in rows}  # fmt: skip
        side_by_side([(images[16, False], said[16, False]),
                      (images[16, True], said[16, True] + " (the default)"),
                      (images[256, False], said[256, False]),
                      (ref.image, f"reference: {reference} samples, plain, {ref.seconds:.0f} s")],
                     SIDE_BY_SIDE)  # fmt: skip
    need = a2 / 4.0  # plain samples whose noise alone is 2 levels
    err = {(n, d): e for n, d, e, _ in rows}
    header = ["samples per pixel", "denoised", "RMS vs reference (8-bit levels)",
              "alone (reference's noise removed)", "seconds"]  # fmt: skip
    body = f"""
Mitsuba variant `{default.variant}`, Intel Open Image Denoise through pyoidn (albedo and
normal guides from Mitsuba's aov integrator, {GUIDE_SAMPLES} samples, prefiltered by the
denoiser).
{size[0]}x{size[1]}, studio look, the bunny with {agg.n_fibers} fibers (default recipe).
Reference: {reference} samples per pixel, plain, {ref.seconds:.1f} s; its own noise is
about {math.sqrt(own):.2f} levels RMS (plain noise a = {math.sqrt(a2):.1f} / sqrt(N)
levels). Times are scene load, render, guides and denoiser, one run each; load average
{os.getloadavg()[0]:.1f} when the run ended (other jobs shared the two cores).

{table(header, body_rows)}

The default render (16 samples per pixel, denoised, auto-exposure): {default_s:.1f} s.
Each denoised row is worth as many plain samples as give the same error alone
(a^2 / e^2): {worth}.

Issue 28 aims at 32 samples denoised within 2 levels RMS of the {reference}-sample render.
No image can be: that render's own noise is {math.sqrt(own):.1f} levels, so even a
noise-free image is that far from it. Against the noise-free image (the "alone" column),
2 levels takes the noise of about {need:.0f} plain samples per pixel; the denoiser brings
16 samples to what about {a2 / max(err[16, True] ** 2 - own, 1e-9):.0f} plain samples give.
The fibers are about a pixel wide, and what it takes away at these counts is partly their
detail.{"" if args.quick else SHEET}
"""
    write_section(
        "denoise" + ("-quick" if args.quick else ""),
        "Render looks, denoised: the default sample count (issue 28)",
        body,
        "python benchmarks/bench_denoise.py" + (" --quick" if args.quick else ""),
    )


if __name__ == "__main__":
    main()
