"""Shared pieces of the benchmark scripts: machine description, timing, mesh paths.

Each ``bench_*.py`` writes one markdown section to ``benchmarks/results/<name>.md``;
``run_all.py`` (``make bench``) runs them and joins the sections into BENCHMARKS.md.
"""

from __future__ import annotations

import datetime
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
MESHES = ROOT.parent / "shared" / "meshes"


def mesh(name: str) -> Path:
    path = MESHES / name
    if not path.is_file():
        sys.exit(f"benchmark needs {path} (../shared/meshes beside the repository); it is absent")
    return path


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def machine() -> str:
    from fiberfill import _threads

    return (
        f"{cpu_model()}, {os.cpu_count()} cores, {_threads.threads()} kernel threads, "
        f"Python {platform.python_version()}, compiled core (C++17, nanobind), "
        f"{datetime.date.today().isoformat()}"
    )


def load_average() -> str:
    """The 1, 5 and 15 minute load averages, ``"1.2, 1.0, 0.9"``."""
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
        ).stdout.strip()
    except OSError:
        return "?"


def timed(fn, repeats: int = 5):
    """Run ``fn`` ``repeats`` times; return (median seconds, all seconds, last result)."""
    times, result = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), times, result


def write_section(name: str, title: str, body: str, command: str) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.md"
    text = (
        f"## {title}\n\n"
        f"Machine: {machine()}; commit {commit()}.  \n"
        f"Reproduce: `{command}`\n\n{body.strip()}\n"
    )
    path.write_text(text)
    print(text)
    return path


def table(header: list[str], rows: list[list]) -> str:
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def image_orientation_tensor(solid, *, sigma: float = 1.0, rho: float = 3.0):
    """The second-order orientation tensor of the fiber axes in a binary voxel image.

    The gradient structure tensor: with ``g = grad(G_sigma * I)`` the gradient of the
    image ``I`` (1 solid, 0 void) smoothed by a Gaussian of ``sigma`` voxels, and
    ``J = G_rho * (g g^T)`` its outer product averaged by a Gaussian of ``rho`` voxels
    (about a fiber radius, so that the window spans the fiber's cross-section), the
    surface normals of a fiber lie across its axis: ``J``'s eigenvector ``a`` of the
    smallest eigenvalue is the local fiber axis. The tensor is ``A = mean(a a^T)`` over
    the solid voxels, so each fiber counts by its voxel volume (overlaps once), as the
    aggregate's own tensor counts by length. ``trace(A) = 1``; one cylinder along x gives
    ``diag(1, 0, 0)``, random directions on the sphere ``I / 3``.

    Parameters
    ----------
    solid : (nx, ny, nz) bool
        True on the fiber voxels, axes in the order of ``A``'s rows.
    sigma, rho : float
        Gradient and window scales, in voxels.

    Returns
    -------
    A : (3, 3) float64

    Examples
    --------
    >>> x, y, z = np.indices((48, 48, 48)) - 23.5
    >>> float(np.round(image_orientation_tensor(y**2 + z**2 <= 9)[0, 0], 2))
    1.0
    """
    f = np.asarray(solid, np.float32)
    mask = np.asarray(solid, bool)
    g = [ndimage.gaussian_filter(f, sigma, order=[int(i == k) for i in range(3)]) for k in range(3)]
    J = np.empty((np.count_nonzero(mask), 3, 3))
    for i in range(3):
        for k in range(i, 3):
            J[:, i, k] = J[:, k, i] = ndimage.gaussian_filter(g[i] * g[k], rho)[mask]
    del g
    axes = np.linalg.eigh(J)[1][:, :, 0]  # eigenvalues ascending: the axis is the first
    return axes.T @ axes / max(len(axes), 1)
