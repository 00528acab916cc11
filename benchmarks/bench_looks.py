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
import math
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))

import gallery  # noqa: E402
import numpy as np  # noqa: E402
from _common import table, write_section  # noqa: E402

from fiberfill.render.look_render import look_preview, render_look  # noqa: E402
from fiberfill.render.looks import look, look_camera  # noqa: E402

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


def needed(rows, level=3.0):
    """Samples per pixel where the RMS error reaches ``level``, from the 1/sqrt(N) law.

    The measured error e(N) holds the reference's own noise too:
    e(N)^2 = a^2 / N + a^2 / REFERENCE. ``a`` is fitted to every row (least squares in
    e^2); returns (a, the noise of the render alone at each N, N for ``level``).
    """
    n = np.array([r[0] for r in rows], float)
    e2 = np.array([r[1] for r in rows], float) ** 2
    x = 1.0 / n + 1.0 / REFERENCE
    a2 = float(np.sum(x * e2) / np.sum(x * x))
    alone = np.sqrt(a2 / n)
    return math.sqrt(a2), alone, a2 / level**2


def report(conv_dust, ref_dust, conv_cotton, ref_cotton, times, preview_s, variant,
           n_dust, n_cotton, small, default, load) -> str:  # fmt: skip
    """The markdown body of the section from the measured rows."""
    header = [
        "samples per pixel",
        "RMS error (8-bit levels)",
        "99th pct of abs. error",
        "noise alone (fit)",
        "render (s)",
    ]
    parts = []
    for what, rows, ref in (
        (f"House-dust bunny ({n_dust} fibers), floor look", conv_dust, ref_dust),
        (f"Cotton ball ({n_cotton} fibers), studio look", conv_cotton, ref_cotton),
    ):
        a, alone, n3 = needed(rows)
        table_rows = [[r[0], r[1], r[2], float(al), r[3]] for r, al in zip(rows, alone)]
        parts.append(
            f"{what} (reference: {ref:.1f} s); the noise falls as {a:.1f} / sqrt(N) levels, "
            f"so it reaches 3 levels RMS (converged: grain at the limit of 8-bit output) "
            f"at about **{n3:.0f} samples per pixel**:\n\n{table(header, table_rows)}\n"
        )
    return f"""
Mitsuba variant `{variant}`. Error: RMS difference of the sRGB image (0..255) from a
{REFERENCE}-sample render with another seed, at {small[0]}x{small[1]} px to keep the run
short; "noise alone" removes the reference's own noise by fitting e(N)^2 = a^2 (1/N +
1/{REFERENCE}). At larger sizes a pixel covers fewer fibers; the noise per pixel was not
measured there and is assumed about the same.

{parts[0]}
{parts[1]}
The looks' default is {default} samples per pixel, the point where the pictures look right
(the gallery's looks row: fine grain only on close inspection; 4 to 8 levels RMS here);
for converged frames take 128 for the floor look and 256 to 512 for the bright studio
cotton (white fibers scatter light through many bounces, so their paths are long and
noisy).

Frame time of the floor look on the dust bunny at {default} samples per pixel (scene load
and render, one run each, while the cores were shared with other jobs: load average
{load:.0f} when the run ended, so an idle machine is faster; the time grows with the
pixel count and with the samples):

{table(["size", "samples", "seconds", "us per pixel"], times)}

The line preview of the same framing (`fiberfill render --preview`) at 1920x1080:
{1000 * preview_s:.0f} ms.
"""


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
    body = report(conv_dust, ref_dust, conv_cotton, ref_cotton, times, preview_s, variant,
                  dust.n_fibers, cotton.n_fibers, small, default, os.getloadavg()[0])  # fmt: skip
    write_section(
        "looks",
        "Render looks: converged sample count and frame time (issue 13)",
        body,
        "python benchmarks/bench_looks.py",
    )


if __name__ == "__main__":
    main()
