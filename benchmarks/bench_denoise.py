"""Render looks, denoised: which sample count the denoiser needs (issue 28).

Writes benchmarks/results/denoise.md. The default render, `fiberfill render A.npz -o
A.png` (800x600, studio look), of the Stanford bunny filled with 2048 fibers by the
default recipe: plain renders (no denoiser) and denoised ones at a few sample counts,
against a 512-sample plain render with another seed. All share the camera, the exposure
and the backdrop of the default render, so only the noise differs. The error is the RMS
difference of the 8-bit sRGB images; "alone" removes the reference's own noise, a^2/512,
with ``a`` fitted to the plain rows (e(N)^2 = a^2 (1/N + 1/512)), as in bench_looks.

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

BUNNY = ROOT.parent / "shared" / "meshes" / "stanford-bunny.ply"
PLAIN = [16, 32, 256]
DENOISED = [8, 16, 32]


def rms(a, b) -> float:
    return float(np.sqrt(np.mean((a.astype(float) - b.astype(float)) ** 2)))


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
    rows = []
    for spp, denoise in [(n, False) for n in PLAIN] + [(n, True) for n in DENOISED]:
        t = time.perf_counter()
        r = render_look(agg, "studio", samples=spp, denoise=denoise, seed=1, **fixed)
        rows.append([spp, denoise, rms(r.image, ref.image), time.perf_counter() - t])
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
    header = ["samples per pixel", "denoised", "RMS vs reference (8-bit levels)",
              "alone (reference's noise removed)", "seconds"]  # fmt: skip
    body = f"""
Mitsuba variant `{default.variant}`, Intel Open Image Denoise through pyoidn (albedo and
normal guides from Mitsuba's aov integrator, 8 samples, prefiltered by the denoiser).
{size[0]}x{size[1]}, studio look, the bunny with {agg.n_fibers} fibers (default recipe).
Reference: {reference} samples per pixel, plain, {ref.seconds:.1f} s; its own noise is
about {math.sqrt(own):.2f} levels RMS (plain noise a = {math.sqrt(a2):.1f} / sqrt(N)
levels). Times are scene load, render, guides and denoiser, one run each; load average
{os.getloadavg()[0]:.1f} when the run ended (other jobs shared the two cores).

{table(header, body_rows)}

The default render (16 samples per pixel, denoised, auto-exposure): {default_s:.1f} s.
Each denoised row is worth as many plain samples as give the same error alone
(a^2 / e^2): {worth}. The target of issue 28, 2 levels RMS from the 512-sample render,
is not met by any of these counts: the fibers are about a pixel wide, and what the
denoiser takes away at these counts is partly their detail.
"""
    write_section(
        "denoise" + ("-quick" if args.quick else ""),
        "Render looks, denoised: the default sample count (issue 28)",
        body,
        "python benchmarks/bench_denoise.py" + (" --quick" if args.quick else ""),
    )


if __name__ == "__main__":
    main()
