"""porespy's ``cylinders`` beside fiberfill's voxel images: orientation and time (issue 24).

Three orientation settings, each made by both generators in a cube of ``--size`` voxels
per side at the same porosity (default 0.9), fiber radius (3 voxels) and length (100
voxels), and measured by one analysis of the image, the gradient structure tensor of
``_common.image_orientation_tensor``:

- porespy: ``porespy.generators.cylinders(shape, r, porosity=, phi_max=, theta_max=,
  length=, seed=1)``. Each cylinder's elevation out of the xy plane is drawn uniformly
  in +-phi_max and its azimuth about z, from x, uniformly in +-theta_max (porespy's
  ``_cylinders``); the cylinders overlap, and ``porosity`` is reached counting the
  overlaps once.
- fiberfill: ``fiberfill fill CUBE.obj --crimp straight --orientation MODE ...
  -o sample.npy`` in a 50-unit cube (a mesh; the built-in box is not a cube), voxel
  size 50 / size. ``--fill`` counts overlaps twice; overlapping random fibers cover
  ``1 - exp(-fill)`` of the volume (a Boolean model), so ``--fill -ln(porosity)``.
  The image, cropped to the cube, is ``size^3`` voxels like porespy's.

The ``--orientation`` option is younger than this script: where the fiberfill in use
lacks it, only the isotropic fill (the default) runs and the section says so.

Usage::

    python benchmarks/bench_porespy.py
    python benchmarks/bench_porespy.py --size 100 --repeats 1     # quick
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import image_orientation_tensor, timed, write_section

import fiberfill as ff
from fiberfill.beyond.voxel import FIBER, voxelize

CUBE = 50.0  # the fiberfill cube's side, shape units

#: (name, porespy phi_max, porespy theta_max, fiberfill --orientation)
SETTINGS = (
    ("isotropic", 90, 90, "isotropic"),
    ("planar (xy)", 0, 90, "planar:z"),
    ("aligned (x, 30 deg)", 30, 30, "axis:x:30"),
)


def _mean_cos2(a_deg: float) -> float:
    """<cos^2 t> for t uniform in [-a, a]."""
    a = np.radians(a_deg)
    return 1.0 if a == 0 else 0.5 + np.sin(2 * a) / (4 * a)


def porespy_law(phi_max: float, theta_max: float) -> np.ndarray:
    """The diagonal of E[d d^T] for porespy's directions d = (cos p cos t, cos p sin t,
    sin p), p uniform in +-phi_max, t in +-theta_max (off-diagonal terms vanish)."""
    cp, ct = _mean_cos2(phi_max), _mean_cos2(theta_max)
    return np.array([cp * ct, cp * (1 - ct), 1 - cp])


def fiberfill_law(mode: str) -> np.ndarray:
    """The diagonal of E[d d^T] that ``--orientation mode`` asks for (the three used)."""
    if mode == "isotropic":
        return np.full(3, 1 / 3)
    if mode == "planar:z":
        return np.array([0.5, 0.5, 0.0])
    axis, spread = mode.split(":")[1:]
    c = np.cos(np.radians(float(spread)))
    along = (1 + c + c * c) / 3  # cos uniform on [c, 1]: the uniform spherical cap
    law = np.full(3, (1 - along) / 2)
    law["xyz".index(axis)] = along
    return law


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(ff.__file__).resolve().parents[1])
    return env


def has_orientation() -> bool:
    """Whether this fiberfill's ``fill`` takes ``--orientation``."""
    cmd = [sys.executable, "-m", "fiberfill.cli", "fill", "--help"]
    out = subprocess.run(cmd, capture_output=True, text=True, env=_env(), check=True).stdout
    return "--orientation" in out


def porespy_image(size, r, length, porosity, phi_max, theta_max):
    """porespy's cylinders; True on the solid voxels (porespy's True is void)."""
    try:
        import porespy as ps
    except ImportError:
        sys.exit("bench_porespy needs porespy: pip install 'porespy>=2.4' (fiberfill[test])")
    ps.settings.tqdm["disable"] = True
    im = ps.generators.cylinders(
        shape=[size] * 3, r=r, porosity=porosity, phi_max=phi_max, theta_max=theta_max,
        length=length, seed=1,
    )  # fmt: skip
    return ~im


def fiberfill_fill(cube: Path, out: Path, *, size, r, length, porosity, orientation):
    """One ``fiberfill fill`` into ``out`` (sample.npy, sample.npz); returns its
    ``--json`` record. ``orientation`` None leaves the option out."""
    h = CUBE / size
    cmd = [
        sys.executable, "-m", "fiberfill.cli", "fill", str(cube), "--crimp", "straight",
        "--radius", f"{r * h:g}", "--length", f"{length * h:g}",
        "--fill", f"{-np.log(porosity):.6f}", "--voxel-size", f"{h:g}", "--voxel-shape",
        "--seed", "1", "--measures", "none", "-q", "--json",
        "-o", str(out / "sample.npy"), "-o", str(out / "sample.npz"),
    ]  # fmt: skip
    if orientation is not None:
        cmd += ["--orientation", orientation]
    run = subprocess.run(cmd, capture_output=True, text=True, env=_env())
    if run.returncode:
        sys.exit(f"fiberfill fill failed ({run.returncode}): {' '.join(cmd)}\n{run.stderr}")
    return json.loads(run.stdout)


def fiberfill_image(out: Path, size: int) -> np.ndarray:
    """The written image cropped to the cube; True on the fiber voxels."""
    im = np.load(out / "sample.npy")
    side = json.loads((out / "sample.json").read_text())
    h = side["voxel_size"]
    lo = np.rint((-CUBE / 2 - np.array(side["origin"])) / h).astype(int)
    im = im[lo[0] : lo[0] + size, lo[1] : lo[1] + size, lo[2] : lo[2] + size]
    return im == FIBER


def _tensor_cells(A):
    diag = " ".join(f"{v:.2f}" for v in np.diag(A))
    off = " ".join(f"{A[i, k]:+.2f}" for i, k in ((0, 1), (0, 2), (1, 2)))
    eig = " ".join(f"{v:.2f}" for v in np.linalg.eigvalsh(A)[::-1])
    return [diag, off, eig]


def _line(*cells):
    return "| " + " | ".join(cells) + " |"


def _row(setting, generator, args, law, A, porosity, seconds):
    law = " ".join(f"{v:.2f}" for v in law)
    return _line(setting, generator, args, law, *_tensor_cells(A), porosity, seconds)


HEAD = [
    "| setting | generator | asked | law's diag | analysed diag xx yy zz | xy xz yz "
    "| eigenvalues | porosity | time (s) |",
    "|---|---|---|---|---|---|---|---|---|",
]


def capsules_image(n, r, length, count, phi_max, theta_max, rng):
    """``count`` capsules of radius ``r`` and ``length`` (voxels), centres uniform in the
    image grown by half a length, directions by porespy's law, voxel centres within ``r``
    of a segment solid; returns the image (n, n, n) bool and the volume-weighted tensor
    of the directions drawn (each capsule by its voxels, overlaps counted in both)."""
    im = np.zeros((n, n, n), bool)
    truth, total = np.zeros((3, 3)), 0
    half = length / 2
    for _ in range(count):
        p, t = np.radians([phi_max, theta_max]) * rng.uniform(-1, 1, 2)
        d = np.array([np.cos(p) * np.cos(t), np.cos(p) * np.sin(t), np.sin(p)])
        a = rng.uniform(-half, n + half, 3) - half * d
        lo = np.clip(np.floor(np.minimum(a, a + length * d) - r), 0, n).astype(int)
        hi = np.clip(np.ceil(np.maximum(a, a + length * d) + r) + 1, 0, n).astype(int)
        if np.any(hi <= lo):
            continue
        g = np.stack(np.meshgrid(*map(np.arange, lo, hi), indexing="ij"), -1) + 0.5 - a
        s = np.clip(g @ d, 0, length)
        inside = np.sum((g - s[..., None] * d) ** 2, -1) <= r * r
        im[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] |= inside
        truth += inside.sum() * np.outer(d, d)
        total += inside.sum()
    return im, truth / total


def validation(rho: float) -> list[str]:
    """The analysis on single cylinders of radius 3 in 64^3 voxels, and on crossing
    capsules of porespy's 30-degree law beside the tensor of their directions."""
    n = 64
    p = np.stack(np.indices((n, n, n)), -1) - (n - 1) / 2
    lines = []
    for name, d in (("x", (1, 0, 0)), ("(1, 1, 1) / sqrt 3", (1, 1, 1))):
        d = np.asarray(d, float) / np.linalg.norm(d)
        A = image_orientation_tensor(np.sum(np.cross(p, d) ** 2, -1) <= 9, rho=rho)
        lines.append(_line(f"one cylinder along {name}", "analysed", *_tensor_cells(A)))
    im, truth = capsules_image(128, 3, 64, 400, 30, 30, np.random.default_rng(1))
    name = f"400 capsules (r 3, l 64) in 128^3, porespy's 30-degree law, solid {im.mean():.2f}"
    for what, A in (("analysed", image_orientation_tensor(im, rho=rho)), ("drawn", truth)):
        lines.append(_line(name, what, *_tensor_cells(A)))
    return lines


def porespy_rows(a, setting, phi_max, theta_max) -> list[str]:
    """porespy's image of one setting: its analysed tensor, porosity and median time."""
    med, times, solid = timed(
        lambda: porespy_image(a.size, a.radius, a.length, a.porosity, phi_max, theta_max),
        a.repeats,
    )
    A = image_orientation_tensor(solid, rho=a.radius)
    law = porespy_law(phi_max, theta_max)
    asked = f"phi_max {phi_max}, theta_max {theta_max}"
    return [_row(setting, "porespy", asked, law, A, f"{1 - solid.mean():.3f}",
                 f"{med:.2f} (min {min(times):.2f})")]  # fmt: skip


def fiberfill_rows(a, cube: Path, tmp: Path, setting, mode, oriented) -> list[str]:
    """fiberfill's fill of one setting: the analysed tensor of its image, porosity, the
    command's median time, and the aggregate's own ``stats`` tensor."""
    kw = dict(size=a.size, r=a.radius, length=a.length, porosity=a.porosity,
              orientation=mode if oriented else None)  # fmt: skip
    fiberfill_fill(cube, tmp, **kw)  # warm-up: the cube's grid into the cache
    walls, rec = [], None
    for _ in range(a.repeats):
        t = time.perf_counter()
        rec = fiberfill_fill(cube, tmp, **kw)
        walls.append(time.perf_counter() - t)
    agg = ff.read(tmp / "sample.npz")
    shape = ff.load_mesh(cube)
    vox = timed(lambda: voxelize(agg, CUBE / a.size, shape=shape), 1)[0]
    solid = fiberfill_image(tmp, a.size)
    A = image_orientation_tensor(solid, rho=a.radius)
    secs = (f"{np.median(walls):.2f} (min {min(walls):.2f}; "
            f"fill {rec['measures']['total_seconds']:.2f}, "
            f"voxelise {vox:.2f})")  # fmt: skip
    asked = f"`--orientation {mode}`" if oriented else "(default: isotropic)"
    asked += f", {agg.n_fibers} fibers"
    law = fiberfill_law(mode)
    S = np.array(ff.stats(agg, probes=1000)["orientation"]["tensor"])
    return [
        _row(setting, "fiberfill", asked, law, A, f"{1 - solid.mean():.3f}", secs),
        _row(setting, "fiberfill `stats`", "its fibers' tensor", law, S, "", ""),
    ]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=200, help="voxels per side")
    ap.add_argument("--radius", type=int, default=3, help="fiber radius, voxels")
    ap.add_argument("--length", type=int, default=100, help="fiber length, voxels")
    ap.add_argument("--porosity", type=float, default=0.9)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    oriented = has_orientation()
    if not oriented:
        print(
            "bench_porespy: this fiberfill's `fill` has no --orientation option: only its "
            "isotropic fill (the default) runs; rerun once --orientation is there",
            file=sys.stderr,
        )
    load = [os.getloadavg()[0]]
    porespy_image(40, a.radius, 20, a.porosity, 90, 90)  # warm-up: numba compiles porespy's
    rows, missing = [], []
    with tempfile.TemporaryDirectory() as tmp:
        import trimesh

        cube = Path(tmp) / "cube.obj"
        trimesh.creation.box(extents=(CUBE,) * 3).export(cube)
        for setting, phi_max, theta_max, mode in SETTINGS:
            rows += porespy_rows(a, setting, phi_max, theta_max)
            if oriented or mode == "isotropic":
                rows += fiberfill_rows(a, cube, Path(tmp), setting, mode, oriented)
            else:
                missing.append(f"`--orientation {mode}`")
    load.append(os.getloadavg()[0])
    write_section(
        "porespy",
        "Side by side with porespy's cylinders: orientation and time (issue 24)",
        body(a, rows, missing, load),
        "python benchmarks/bench_porespy.py",
    )


def body(a, rows, missing, load) -> str:
    import porespy
    import scipy

    size, r, length, rho = a.size, a.radius, a.length, a.radius
    h = CUBE / size
    text = [
        f"Images of {size}^3 voxels, porosity {a.porosity} asked, fiber radius {r} voxels, "
        f"length {length} voxels. porespy {porespy.__version__}: "
        f"`porespy.generators.cylinders(shape=[{size}] * 3, r={r}, porosity={a.porosity}, "
        f"phi_max=..., theta_max=..., length={length}, seed=1)`, overlapping cylinders; each "
        "one's elevation out of the xy plane uniform in +-phi_max and its azimuth about z "
        "uniform in +-theta_max. fiberfill: `fiberfill fill cube.obj --crimp straight "
        f"--radius {r * h:g} --length {length * h:g} --fill {-np.log(a.porosity):.4f} "
        f"--voxel-size {h:g} --voxel-shape --seed 1 -o sample.npy -o sample.npz "
        "--orientation MODE` in a 50-unit cube mesh, straight fibers kept inside it; "
        "`--fill` counts overlaps twice, and random overlapping fibers cover "
        f"1 - exp(-fill), so `--fill -ln {a.porosity}`. Its image cropped to the cube: "
        f"{size}^3 voxels too.",
        "",
        "One analysis for both images: the gradient structure tensor (gradient of the "
        f"solid mask smoothed at 1 voxel, window {rho:g} voxels); its smallest "
        "eigenvalue's eigenvector is the local fiber axis a, and the table gives "
        "A = mean(a a^T) over the solid voxels (each fiber by its volume, overlaps once; "
        "`benchmarks/_common.py`, `image_orientation_tensor`). *law's diag*: what the "
        "generator's direction law gives, per fiber. fiberfill `stats`: the aggregate's "
        "own tensor, from its fibers' segments (`ff.stats(agg)['orientation']['tensor']`).",
        "",
        *HEAD,
        *rows,
        "",
        f"Time: median (and minimum) of {a.repeats} runs after a warm-up. porespy: its "
        "call (the warm-up compiles its numba kernel). fiberfill: the whole `fiberfill "
        "fill` command (start-up, the cube's grid from the cache, fill, voxel image, "
        "files), and in brackets the fill (grid + fill, its `--json`) and a voxelise of "
        f"the same aggregate in-process (`voxelize(agg, {h:g}, shape=cube)`). Both use "
        "the machine's cores (porespy through numba, fiberfill's kernel threads); numpy "
        f"{np.__version__}, "
        f"scipy {scipy.__version__}. The machine is shared: its 1-minute load average was "
        f"{load[0]:.1f} at the start and {load[1]:.1f} at the end.",
        "",
        "Check of the analysis: single cylinders of radius 3 in 64^3 voxels (exact: "
        "diag(1, 0, 0), and every entry 1/3), and crossing capsules drawn exactly (a voxel "
        "solid where its centre is within r of the axis segment), beside the tensor of the "
        "directions drawn, each capsule weighted by its voxels:",
        "",
        "| image | tensor | diag xx yy zz | xy xz yz | eigenvalues |",
        "|---|---|---|---|---|",
        *validation(rho),
        "",
        "Notes:",
        "",
        "- porespy's phi_max = theta_max = 90 is not isotropic: the elevation is uniform "
        "in angle, not in its sine, so directions crowd towards z: E[z^2] = 1/2, not 1/3. "
        "porespy has no setting that draws uniformly on the sphere. Its 30-degree setting "
        "is a square of angles about x (corners 41 degrees off x); fiberfill's "
        "`axis:x:30` is the round cap within 30 degrees.",
        "- The analysis reads aligned fibers a little more aligned than they are where "
        "they cross (about +0.02 on the leading entry for the crossing capsules above, at "
        "10 % solid), so an aligned image may read a few hundredths above its generator's "
        "law. For fiberfill the `stats` row is the tensor of the fibers in the image "
        "(by length, not by voxel).",
        "- fiberfill's fibers stay inside the cube (length half its side); porespy's "
        "cylinders are cut by the image's faces.",
    ]
    if missing:
        text += [
            "- Not run: "
            + ", ".join(missing)
            + ": the fiberfill of this run has no `--orientation` option. Rerun this "
            "script once it has.",
        ]
    return "\n".join(text)


if __name__ == "__main__":
    main()
