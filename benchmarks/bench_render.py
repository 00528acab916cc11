"""Render and preview times: writes benchmarks/results/render.md.

- the Mitsuba render of one Fig. 7 bunny panel (2048 fibers, T2 a..d, l = 10) at the
  gallery's committed panel size and sample count, for each of the four crimps;
- the line preview of the same 2048 fibers at 800x600 (median of 7 runs after a warm-up).

Usage: ``python benchmarks/bench_render.py [--samples 64] [--variant auto]``. The
aggregates come from the gallery cache (out/gallery-cache/) when present, else are filled.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))

import gallery  # noqa: E402
from _common import cpu_model  # noqa: E402

from fiberfill.render import preview_image  # noqa: E402
from fiberfill.render.mitsuba import render_image  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--samples", type=int, default=64)
    parser.add_argument("--variant", default="auto")
    parser.add_argument("--no-scalar", action="store_true", help="skip the scalar comparison")
    args = parser.parse_args(argv)
    import drjit
    import mitsuba

    rows = []
    variant = None
    for crimp in ("t2a", "t2b", "t2c", "t2d"):
        agg = gallery.aggregate("bunny", crimp=crimp)
        w, h = gallery.PANEL
        t = time.perf_counter()
        result = render_image(
            agg, width=w, height=h, samples=args.samples, view="front", variant=args.variant
        )
        wall = time.perf_counter() - t
        variant = result.variant
        rows.append((crimp, agg.n_fibers, result.seconds, wall))
    scalar = None
    if variant != "scalar_rgb" and not args.no_scalar:
        # The same first panel on the scalar variant, for comparison.
        agg = gallery.aggregate("bunny", crimp="t2a")
        w, h = gallery.PANEL
        scalar = render_image(
            agg, width=w, height=h, samples=args.samples, view="front", variant="scalar_rgb"
        ).seconds
    agg = gallery.aggregate("bunny", crimp="t2d")
    preview_image(agg, width=800, height=600)
    times = []
    for _ in range(7):
        t = time.perf_counter()
        preview_image(agg, width=800, height=600)
        times.append(time.perf_counter() - t)
    llvm = "-"
    if variant == "llvm_ad_rgb":
        llvm = ".".join(map(str, drjit.detail.llvm_version()))
    lines = [
        "## Rendering (`benchmarks/bench_render.py`)",
        "",
        f"Machine: {cpu_model()}, {os.cpu_count()} logical cores, shared with other jobs "
        "(the numbers are noisy: take them as a guide, not a measurement to the percent). "
        f"Python {platform.python_version()}, Mitsuba {mitsuba.__version__}, drjit "
        f"{drjit.__version__}, variant `{variant}`"
        + (f" (libLLVM {llvm})" if llvm != "-" else "")
        + ".",
        "",
        f"Command: `python benchmarks/bench_render.py --samples {args.samples}`",
        "",
        f"Fig. 7 bunny panels (`docs/gallery/fig7_bunny.jpg`), {gallery.PANEL[0]}x"
        f"{gallery.PANEL[1]} px, {args.samples} samples per pixel, hair BSDF, 2048 fibers x "
        "32 vertices:",
        "",
        "| crimp | fibers | scene load + render (s) | with scene export (s) |",
        "|---|---|---|---|",
    ]
    lines += [f"| {c} | {n} | {s:.2f} | {w:.2f} |" for c, n, s, w in rows]
    if scalar is not None:
        lines += ["", f"The t2a panel on `scalar_rgb` instead: {scalar:.2f} s."]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines += [
        "",
        f"Load average when the run ended: {load:.1f} on {os.cpu_count()} cores.",
        "",
        f"Line preview (`fiberfill fill --preview`), 2048 fibers, 800x600: median "
        f"{1000 * statistics.median(times):.0f} ms, best {1000 * min(times):.0f} ms over "
        f"{len(times)} runs (numpy only, after one warm-up call).",
        "",
    ]
    out = ROOT / "benchmarks" / "results" / "render.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
