"""Render looks: which sample count converges, and what a full-HD frame costs.

Writes benchmarks/results/looks.md. Kept short (a few minutes) for a shared 2-core
machine:

- convergence: the house-dust bunny of the gallery (4000 fibers, no overlap) in the
  floor look, and the cotton ball in the studio look, at 192x108 for 8..128 samples per
  pixel, against a 512-sample reference with another seed: the RMS difference in 8-bit
  sRGB levels. Per-pixel noise depends on the samples, not on the image size, so the
  sample count that converges here converges at 1920x1080 too.
- time: one 1920x1080 frame of the floor look at the default sample count, the same at
  960x540 and 480x270 (the time scales with the pixel count), and the line preview of
  the same framing at 1920x1080.

Usage: ``python benchmarks/bench_looks.py [--quick]``; the aggregates come from the
gallery cache (out/gallery-cache/) when present, else are filled (about a minute).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))

import gallery  # noqa: E402
import numpy as np  # noqa: E402
from _common import table, write_section  # noqa: E402

from fiberfill.render.looks import look, look_camera, look_preview, render_look  # noqa: E402

SPP = [8, 16, 32, 64, 128]
REFERENCE = 512


def srgb(linear):
    x = np.clip(linear, 0, 1)
    return 255 * np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def convergence(agg, look_name, size):
    ref = render_look(agg, look_name, width=size[0], height=size[1], samples=REFERENCE, seed=99)
    rows = []
    for spp in SPP:
        r = render_look(agg, look_name, width=size[0], height=size[1], samples=spp, seed=1)
        err = srgb(r.linear) - srgb(ref.linear)
        rms = float(np.sqrt(np.mean(err**2)))
        p99 = float(np.percentile(np.abs(err), 99))
        rows.append([spp, rms, p99, r.seconds])
    return rows, ref.seconds, ref.variant


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="skip the 1920x1080 frame")
    args = parser.parse_args(argv)
    dust = gallery.look_aggregate("dust")
    cotton = gallery.look_aggregate("cotton")
    small = (192, 108)
    conv_dust, ref_dust, variant = convergence(dust, "floor", small)
    conv_cotton, ref_cotton, _ = convergence(cotton, "studio", small)
    default = look("floor").samples
    times = []
    sizes = [(480, 270), (960, 540)] + ([] if args.quick else [(1920, 1080)])
    for w, h in sizes:
        r = render_look(dust, "floor", width=w, height=h)
        times.append([f"{w}x{h}", default, r.seconds, 1e6 * r.seconds / (w * h)])
    cam = look_camera(dust, look("floor"), width=1920, height=1080)
    look_preview(dust, cam)
    t = time.perf_counter()
    look_preview(dust, cam)
    preview_s = time.perf_counter() - t
    header = ["samples per pixel", "RMS error (8-bit levels)", "99th pct |error|", "render (s)"]
    body = f"""
Mitsuba variant `{variant}`. Error: RMS difference of the sRGB image (0..255) from a
{REFERENCE}-sample render with another seed ({small[0]}x{small[1]} px; the reference itself
carries noise of about RMS(N=512), so the error floor is not 0). The default of the
studio, floor and macro looks is **{default} samples per pixel**: past it the error falls
only as 1/sqrt(N) while the time doubles, and the remaining grain is below what JPEG
compression keeps.

House-dust bunny ({dust.n_fibers} fibers), floor look (reference: {ref_dust:.1f} s):

{table(header, conv_dust)}

Cotton ball ({cotton.n_fibers} fibers), studio look (reference: {ref_cotton:.1f} s):

{table(header, conv_cotton)}

Frame time of the floor look on the dust bunny at {default} samples per pixel (scene load
and render, one run each; the machine is shared, so take them as a guide):

{table(["size", "samples", "seconds", "us per pixel"], times)}

The line preview of the same framing (`fiberfill render --preview`) at 1920x1080:
{1000 * preview_s:.0f} ms.
"""
    write_section(
        "looks",
        "Render looks: converged sample count and frame time (issue 13)",
        body,
        "python benchmarks/bench_looks.py",
    )


if __name__ == "__main__":
    main()
