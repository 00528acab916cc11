"""Flexible fibers checked against an outside rod model (issue 23, part 7): fibers settled
under gravity by fiberfill's ``relax`` and by PyElastica's Cosserat rods, rest shapes
compared.

The cases (fibers of radius r = 0.5 with segments of 1, so a fiber of length L has L + 1
vertices, let go straight and horizontal):

- ``drape``: one fiber, L = 30, along x, laid across a ridge (a half-cylinder of radius 3
  lying along z on the floor of the built-in box, 50 x 36 x 28, floor at y = -18): at
  gamma = 10 its ends hang free (two cantilevers: the shape is the elastic law's alone),
  at 50 they just reach the floor, at 500 most of it lies on the floor and only the part
  near the ridge is bent.
- ``bowl``: one fiber, L = 30, let go in the built-in sphere (radius 25) at gamma = 20; it
  sags onto the bowl (here the wall sets most of the shape).
- ``bundle``: three fibers in the sphere, two side by side and one in the groove between
  them: without friction the groove's wedge pushes the lower two apart and all three end
  side by side on the bottom, pressed together.
- ``cross``: two fibers in the sphere, one along x, one along z across it: the upper one
  bends over the lower one.

fiberfill's fibers touch each other with ``contacts=True``; PyElastica's with
``RodRodContact`` between every pair.

Matching the two models. A rest shape depends only on the ratio of gravity to bending
stiffness, gamma = q L^3 / B (q the weight per length, B = E I the bending stiffness,
I = pi r^4 / 4; gamma is quoted for L = 30). PyElastica is given rho = 1, g = 9.81 and
E = 4 rho g (B / q) / r^2. In fiberfill, with segments of length s, a joint bent by theta
costs ``k theta^2`` and a vertex ``weight * h / r``; the discrete rod's bending energy at
a joint is ``(B / 2) (theta / s)^2 s = B theta^2 / (2 s)`` and its gravity ``q s h`` a
vertex, so the two energies are proportional (same minimisers) when
``k / (weight / r) = (B / (2 s)) / (q s)``, that is ``k = weight (B / q) / (2 s^2 r)``
(weight = 0.02). The mapping is exact; nothing is fitted. What is not matched:

- fiberfill gives every vertex the same weight, the two ends too; a continuous rod's
  (and PyElastica's) end nodes carry half a segment each. A fiber of n vertices weighs
  n / (n - 1) of the rod, the extra at its ends. The ``+ end loads`` rows add that half a
  segment's weight to PyElastica's end nodes to show how much of the difference it is;
- contacts: fiberfill's wall is hard (vertices projected back r inside the signed
  distance grid, trilinear), its fiber contacts soft (``(depth / r)^2``, aiming at 5 % of
  a radius of clearance); PyElastica's plane, ridge and rod contacts are penalty springs
  (a penetration of about 1 % of r under a segment's weight), its plane acting on
  element midpoints (a fiber's end vertex may dip below r), the ridge (written here, a
  ``NoForces``) on nodes;
- fiberfill's rod is inextensible (lengths by projection), PyElastica's shears and
  stretches (negligibly here: below 1e-3);
- fiberfill minimises the energy (heavy-ball descent, quasi-static); PyElastica integrates
  the dynamics with a linear damper until the fibers stop (max speed below 1e-3, or 60
  time units). Neither has friction, and several rests are not strict minima: a fiber on
  the ridge may slide along x (unstable or neutral), the fibers in the bowl may turn about
  the vertical. fiberfill's projections sweep its segments in a fixed order, so it drifts
  into such a mode after enough steps: its step counts are set where the shape had
  stopped changing and before the drift (the ``aligned`` columns take out the rest of any
  slide, each fiber moved horizontally onto the other model's mean). ``relax``'s own
  convergence test does not stop it here (it reports ``converged`` only where no vertex
  moved 1e-6 r in a step, and a stiff fiber's gravity step is about that small).

Writes ``benchmarks/results/elastica.md`` and ``docs/flex_elastica.png``.

Usage::

    python benchmarks/bench_elastica.py
    python benchmarks/bench_elastica.py --cases drape-50
"""

from __future__ import annotations

import argparse
import contextlib
import io
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from _common import table, write_section

import fiberfill as ff
from fiberfill.beyond.flex import FlexParams, relax
from fiberfill.sdf import SDFGrid

R = 0.5  # fiber radius
SEG = 1.0  # segment length
FLOOR = -18.0  # the built-in box's floor
RIDGE = 3.0  # the ridge's radius (its axis on the floor, along z, at x = 0)
SPHERE = 25.0  # the built-in sphere's radius (centred at 0)
L_REF = 30.0  # the length gamma is quoted for
RHO, G = 1.0, 9.81
WEIGHT = 0.02  # fiberfill's gravity a vertex
Q = RHO * G * np.pi * R**2  # PyElastica's weight per length
IMAGE = Path(__file__).resolve().parents[1] / "docs" / "flex_elastica.png"


@dataclass(frozen=True)
class Case:
    """One comparison: ``rods`` as ``(start (3,), direction (3,), length)``, ``where``
    ``"ridge"`` (the box with the ridge) or ``"bowl"`` (the sphere)."""

    name: str
    gamma: float
    rods: tuple
    where: str
    iterations: int = 100_000
    momentum: float = 0.95
    t_max: float = 60.0


def drape(gamma, iterations, *, length=L_REF):
    """One fiber along x laid on the ridge (touching it) with its middle over the axis."""
    start = (-length / 2, FLOOR + RIDGE + R, 0.0)
    return Case(f"drape-{gamma:g}", gamma, ((start, (1, 0, 0), length),), "ridge", iterations)


def bowl(gamma, iterations, *, fibers="one"):
    """Fibers of L = 30 let go in the built-in sphere, high enough to fit: ``"one"`` along
    x; ``"bundle"``: three along x, two side by side (0.2 apart), the third in the groove
    between them, 0.2 up; ``"cross"``: one along x, one along z across it, 0.2 up."""
    y0 = -np.sqrt((SPHERE - R) ** 2 - (L_REF / 2) ** 2) + 0.1
    x, z = (1, 0, 0), (0, 0, 1)
    if fibers == "one":
        rods = (((-L_REF / 2, y0, 0.0), x, L_REF),)
    elif fibers == "bundle":
        w = R + 0.1
        y1 = y0 + np.sqrt((2 * R) ** 2 - w**2) + 0.2
        rods = (
            ((-L_REF / 2, y0, -w), x, L_REF),
            ((-L_REF / 2, y0, w), x, L_REF),
            ((-L_REF / 2, y1, 0.0), x, L_REF),
        )
    else:
        rods = (((-L_REF / 2, y0, 0.0), x, L_REF), ((0.0, y0 + 2 * R + 0.2, -L_REF / 2), z, L_REF))
    name = "bowl" if fibers == "one" else fibers
    return Case(f"{name}-{gamma:g}", gamma, rods, "bowl", iterations, 0.9)


# Steps: where the shape had stopped changing and before the slide (module notes) set in.
CASES = {
    c.name: c
    for c in (
        drape(10.0, 60_000),
        drape(50.0, 20_000),
        drape(500.0, 20_000),
        bowl(20.0, 40_000),
        bowl(100.0, 40_000, fibers="bundle"),
        bowl(100.0, 40_000, fibers="cross"),
    )
}


def stiffness(gamma, weight=WEIGHT):
    """fiberfill's bending stiffness ``k`` for ``gamma = q L_REF^3 / B`` (module notes)."""
    return weight * (L_REF**3 / gamma) / (2 * SEG**2 * R)


def youngs_modulus(gamma):
    """PyElastica's E for ``gamma``: ``B / q = L_REF^3 / gamma``, ``E = 4 rho g (B/q) / r^2``."""
    return 4 * RHO * G * (L_REF**3 / gamma) / R**2


def vertices(case):
    """The cases' straight fibers as fiberfill wants them: ``points (V, 3)``, ``counts (F,)``."""
    parts = []
    for start, direction, length in case.rods:
        n = round(length / SEG) + 1
        parts.append(np.asarray(start) + np.outer(np.linspace(0, length, n), direction))
    return np.concatenate(parts), np.array([len(p) for p in parts])


def case_grid(where, resolution=200):
    """The signed distance grid of the box less the ridge (``"ridge"``) or the sphere."""
    if where == "bowl":
        return ff.sdf_grid(ff.builtin("sphere"), resolution=resolution, cache=False)
    grid = ff.sdf_grid(ff.builtin("box"), resolution=resolution, cache=False)
    xs, ys = (grid.origin[i] + grid.h * np.arange(grid.values.shape[i]) for i in (0, 1))
    cyl = np.hypot(xs[:, None], ys[None, :] - FLOOR) - RIDGE
    values = np.maximum(grid.values, -cyl[:, :, None].astype(np.float32))
    return SDFGrid(values, grid.origin, grid.h, method="analytic, less a ridge")


def fiberfill_up():
    """The ``up`` that makes ``relax`` pull fibers toward -y: ``"y"`` as documented; the
    code at hand (its gravity's sign) may need ``"-y"``, which is then what is returned."""
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    grid = ff.sdf_grid(ff.Box(half=(5.0, 5.0, 5.0)), resolution=20, cache=False)
    res = relax(
        x,
        np.array([3]),
        np.array([R]),
        grid,
        np.array([R]),
        FlexParams(up="y", weight=1.0, iterations=5, tolerance=1e-9),
    )
    return "y" if res.points[:, 1].mean() < 0 else "-y"


def fiberfill_settle(case, up, grid=None, drop=True):
    """``(fibers: list of (n, 3), relax's FlexResult)``: laid down one at a time (``drop``,
    ``--settle``'s way, each fiber given the case's steps to rest) or relaxed all at once."""
    points, counts = vertices(case)
    grid = case_grid(case.where) if grid is None else grid
    radii = np.full(len(counts), R)
    params = FlexParams(
        stiffness=stiffness(case.gamma),
        up=up,
        weight=WEIGHT,
        iterations=case.iterations,
        momentum=case.momentum,
        tolerance=1e-6,
        drop=drop,
        drop_steps=case.iterations,
    )
    res = relax(points, counts, radii, grid, radii, params, contacts=len(counts) > 1)
    return np.split(res.points, np.cumsum(counts)[:-1]), res


def _round_contact():
    import elastica as ea

    class RoundContact(ea.NoForces):
        """A penalty spring with damping on the nodes: out of a cylinder along z (the
        ridge, ``inside=False``) or into a sphere (the bowl, ``inside=True``)."""

        def __init__(self, center, radius, inside, k, nu):
            super().__init__()
            self.c, self.radius, self.inside, self.k, self.nu = center, radius, inside, k, nu
            self.axes = 3 if inside else 2  # the sphere's distance in 3D, the ridge's in xy

        def apply_forces(self, system, time=0.0):
            m = self.axes
            p, v = system.position_collection[:m], system.velocity_collection[:m]
            d = p - np.asarray(self.c[:m])[:, None]
            dist = np.linalg.norm(d, axis=0)
            r = system.radius[0]
            pen = dist - (self.radius - r) if self.inside else self.radius + r - dist
            hit = pen > 0
            n = d[:, hit] / dist[hit] * (-1.0 if self.inside else 1.0)  # the push
            vn = (v[:, hit] * n).sum(axis=0)
            system.external_forces[:m, hit] += (self.k * pen[hit] - self.nu * vn) * n

    return RoundContact


def elastica_settle(case, *, end_loads=False, vtol=1e-3, damping=2.0):
    """PyElastica's rest: ``(fibers: list of (n, 3), info dict)``."""
    import elastica as ea

    class Sim(ea.BaseSystemCollection, ea.Forcing, ea.Damping, ea.Contact):
        pass

    E = youngs_modulus(case.gamma)
    dt = 0.3 * SEG / np.sqrt(E / RHO)  # a third of an axial wave's crossing of a segment
    k_plane = Q * SEG / (0.01 * R)  # a segment's weight sinks it 1 % of r
    sim, rods = Sim(), []
    plane = ea.Plane(plane_origin=np.array([0.0, FLOOR, 0.0]), plane_normal=np.array([0, 1.0, 0]))
    if case.where == "ridge":
        sim.append(plane)
    for start, direction, length in case.rods:
        normal = np.cross(direction, (0.0, 1.0, 0.0))
        rod = ea.CosseratRod.straight_rod(
            round(length / SEG),
            np.asarray(start, float),
            np.asarray(direction, float),
            normal / np.linalg.norm(normal),
            length,
            R,
            RHO,
            youngs_modulus=E,
            shear_modulus=E / (2 * 1.3),  # Poisson 0.3, as fiberfill's TWIST_RATIO
        )
        sim.append(rod)
        rods.append(rod)
        sim.add_forcing_to(rod).using(ea.GravityForces, acc_gravity=np.array([0.0, -G, 0.0]))
        if end_loads:  # fiberfill's ends weigh as much as its inner vertices
            end = np.array([0.0, -0.5 * Q * SEG, 0.0])
            sim.add_forcing_to(rod).using(ea.EndpointForces, end, end, ramp_up_time=dt)
        if case.where == "ridge":
            sim.add_forcing_to(rod).using(
                _round_contact(),
                center=(0.0, FLOOR),
                radius=RIDGE,
                inside=False,
                k=20 * k_plane,
                nu=5.0,
            )
            sim.detect_contact_between(rod, plane).using(ea.RodPlaneContact, k=k_plane, nu=1.0)
        else:
            sim.add_forcing_to(rod).using(
                _round_contact(),
                center=(0.0, 0.0, 0.0),
                radius=SPHERE,
                inside=True,
                k=k_plane,
                nu=1.0,
            )
        sim.dampen(rod).using(
            ea.AnalyticalLinearDamper, uniform_damping_constant=damping, time_step=dt
        )
    for i, a in enumerate(rods):
        for b in rods[i + 1 :]:
            sim.detect_contact_between(a, b).using(ea.RodRodContact, k=20 * k_plane, nu=150.0)
    sim.finalize()
    stepper, t, chunk = ea.PositionVerlet(), 0.0, 1.0
    t0 = time.perf_counter()
    while True:
        with contextlib.redirect_stdout(io.StringIO()):  # it prints the time reached
            t = ea.integrate(
                stepper, sim, chunk, round(chunk / dt), restart_time=t, progress_bar=False
            )
        speed = max(np.abs(r.velocity_collection).max() for r in rods)
        if speed < vtol or t >= case.t_max:
            break
    info = {
        "seconds": time.perf_counter() - t0,
        "time": t,
        "steps": round(t / dt),
        "speed": speed,
        "stretch": max(np.abs(r.dilatation - 1).max() for r in rods),
    }
    return [r.position_collection.T.copy() for r in rods], info


def resample(fiber, m=121):
    """``fiber (n, 3)`` at ``m`` points evenly spaced in arc length (as a fraction)."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(fiber, axis=0), axis=1))])
    u = np.linspace(0.0, s[-1], m)
    return np.stack([np.interp(u, s, fiber[:, k]) for k in range(3)], axis=1)


def largest_bend(fiber):
    """The largest angle between consecutive segments, degrees."""
    d = np.diff(fiber, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return float(np.degrees(np.arccos(np.clip((d[1:] * d[:-1]).sum(axis=1), -1, 1))).max())


def compare(a, b, *, aligned=False):
    """The fibers ``a`` and ``b`` (lists of (n, 3)): RMS and largest distance between the
    resampled centrelines (pooled), the largest difference of height and of the largest
    bend (degrees), all fibers. ``aligned``: each of ``a`` first moved horizontally (x, z)
    onto the other's mean, taking out the frictionless slide (module notes)."""
    pairs = [(resample(p), resample(q)) for p, q in zip(a, b)]
    if aligned:
        pairs = [(p + (q - p).mean(axis=0) * [1, 0, 1], q) for p, q in pairs]
    d = np.concatenate([np.linalg.norm(p - q, axis=1) for p, q in pairs])
    dh = max(np.abs(p[:, 1] - q[:, 1]).max() for p, q in pairs)
    bend = max(abs(largest_bend(p) - largest_bend(q)) for p, q in zip(a, b))
    return {
        "rms": float(np.sqrt(np.mean(d**2))),
        "max": float(d.max()),
        "height": float(dh),
        "bend": float(bend),
    }


def _bottom(case):
    return FLOOR if case.where == "ridge" else -SPHERE


def _plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = []
    for case, ours, theirs, _ in results:
        if case.name.startswith("cross"):
            panels += [
                (f"{case.name}: the x fiber (x, height)", case, ours[:1], theirs[:1], 0),
                (f"{case.name}: the z fiber (z, height)", case, ours[1:], theirs[1:], 2),
            ]
        else:
            panels.append((f"{case.name}: side (x, height)", case, ours, theirs, 0))
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 1.8 * len(panels)), squeeze=False)
    for ax, (title, case, ours, theirs, axis) in zip(axes[:, 0], panels):
        bottom = _bottom(case)
        if case.where == "ridge":
            t = np.linspace(0, np.pi, 100)
            ax.axhline(0.0, color="0.6", lw=1)
            ax.fill_between(RIDGE * np.cos(t), 0, RIDGE * np.sin(t), color="0.85")
        else:
            u = np.linspace(-16.0, 16.0, 200)
            ax.plot(u, SPHERE - np.sqrt(SPHERE**2 - u**2), color="0.6", lw=1)
        for i, (p, q) in enumerate(zip(ours, theirs)):
            ax.plot(
                q[:, axis],
                q[:, 1] - bottom,
                color="C1",
                lw=4,
                alpha=0.5,
                label="PyElastica" if i == 0 else None,
            )
            ax.plot(
                p[:, axis],
                p[:, 1] - bottom,
                "o-",
                color="C0",
                ms=2,
                lw=1,
                label="fiberfill relax" if i == 0 else None,
            )
        ax.set_title(title, fontsize=9)
        ax.set_ylabel("height")
        ax.set_aspect("equal")
        ax.set_ylim(-0.3, 6.0)
        ax.legend(fontsize=7, loc="upper center")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(case, up):
    """Both models' rests of ``case``: ``(ours, theirs, row values)``."""
    ours, res = fiberfill_settle(case, up)
    theirs, info = elastica_settle(case)
    loaded, _ = elastica_settle(case, end_loads=True)
    c, e = compare(ours, theirs), compare(ours, loaded, aligned=True)
    s = compare(ours, theirs, aligned=True)
    bend = (max(map(largest_bend, ours)), max(map(largest_bend, theirs)))
    b = _bottom(case)
    tips = " ".join(f"{p[0, 1] - b:.3f}/{q[0, 1] - b:.3f}" for p, q in zip(ours, theirs))
    row = [
        case.name,
        f"{case.gamma:g}",
        len(case.rods),
        f"{stiffness(case.gamma):.4g}",
        f"{youngs_modulus(case.gamma):.4g}",
        f"{c['rms']:.3f} ({c['rms'] / R:.2f} r)",
        f"{c['max']:.3f}",
        f"{s['rms']:.3f} / {s['max']:.3f}",
        f"{s['height']:.3f}",
        f"{bend[0]:.2f} / {bend[1]:.2f}",
        f"{e['rms']:.3f} / {e['max']:.3f}",
        tips,
        f"{res.steps} ({'yes' if res.converged else 'no'})",
        f"{res.stretch.max():.1e}",
        f"{res.seconds:.2f}",
        f"{info['time']:.0f} ({info['steps']})",
        f"{info['speed']:.1e}",
        f"{info['stretch']:.1e}",
        f"{info['seconds']:.2f}",
    ]
    return ours, theirs, row


VERDICT = """How close, and why they differ. The rest shapes agree to a few hundredths of a
radius to a few tenths, with the mapping of gamma derived, not fitted. Where the shape is
the elastic law's alone (drape-10, two free cantilevers), fiberfill's ends hang lower
than PyElastica's by about a third of a radius; adding half a segment's weight to
PyElastica's end nodes (`+ end loads`) takes it to about 0.03 r at most: the two
discrete rods bend alike, and the difference is fiberfill's lumping of gravity (every
vertex weighs the same; its n-vertex fiber is n / (n - 1) too heavy, the extra at the
ends). Where the ends touch the floor (drape-50) the largest difference is at the end
vertex: fiberfill holds every vertex r above the floor, PyElastica's plane holds element
midpoints, so its end node dips to about 0.8 r. On the floppy drape and in the sphere the
wall sets most of the shape and both follow it, differing by the penalty contacts'
sinking (about 1 % of r under a segment, more where the ridge carries the fiber) and
fiberfill's 5 % aimed clearance between fibers. The crossing fibers differ most (a few
tenths of r): their rest is not a strict minimum without friction (the pair can turn
about the vertical), PyElastica had not stopped within 60 time units (its rods still
vibrate against each other, by a few thousandths), and the upper fiber's sag over
the lower one depends on the soft contacts. Twist plays no part here (every fiber stays
in a plane), nor do shear and stretch (the stretch columns: a few 1e-3 at most).
fiberfill runs here as `--settle` does, laying the fibers down one at a time
(`FlexParams.drop`, docs/flex.md); one fiber rests on the same shape as when every fiber
relaxes at once (drape-10: 2e-6 apart, `tests/test_elastica.py`). Several do not: the
bundle's three fibers fall together in PyElastica and lie side by side at the bottom
(relaxed at once, fiberfill had them within 0.03 of it), while laid down one after
another the third comes to rest in the groove on top of the first two (its first vertex
5.97 up against 4.93): a pile laid down is not one that fell at once. Timings: a stiff
fiber needs thousands to tens of thousands of steps (the step is bounded by the bending
stiffness, the pull by gravity is not); laid down, a fiber's steps touch only its own
contacts with a still pile, and fiberfill takes 0.01 to 0.5 s a case, 4 to 260 times
less than PyElastica's damped dynamics (relaxed at once: up to 2.5 times more for one
fiber)."""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    a = ap.parse_args()
    up = fiberfill_up()
    results, rows = [], []
    for name in a.cases:
        ours, theirs, row = run(CASES[name], up)
        results.append((CASES[name], ours, theirs, row))
        rows.append(row)
        print(row, flush=True)
    _plot(results, IMAGE)
    note = (
        ""
        if up == "y"
        else "**fiberfill's gravity pulled fibers up `up` at this commit** (its sign in "
        '`relax`), so the fiberfill runs here passed `up="-y"` to fall toward -y.\n\n'
    )
    body = note + (
        "Fibers settled under gravity over a ridge in the built-in box or into the built-in "
        "sphere by fiberfill's `beyond.flex.relax` and by PyElastica's Cosserat rods "
        "(`benchmarks/bench_elastica.py`'s docstring: the cases, the mapping of "
        "gamma = q L^3 / B (L = 30) onto fiberfill's `stiffness` k = weight (B/q) / (2 s^2 r) "
        "and PyElastica's E, exact, nothing fitted, and what is not matched). r = 0.5, "
        "segments 1. Distances between the two centrelines resampled to 121 points evenly "
        "spaced in arc length, pooled over the fibers; `aligned`: each fiber first moved "
        "horizontally onto the other's mean (the frictionless slide taken out); `height` the "
        "largest difference of height along them (aligned); `bend` the largest angle between "
        "consecutive segments, fiberfill / PyElastica; `+ end loads` the aligned RMS / "
        "largest distance to PyElastica with half a segment's weight added at each end "
        "(fiberfill's ends weigh as much as inner vertices); `first vertex` each fiber's "
        "first vertex's height above the floor (or the sphere's bottom), fiberfill / "
        "PyElastica (centrelines rest r = 0.5 up). fiberfill: heavy-ball steps (momentum "
        "0.95 on the ridge, 0.9 in the sphere), a fixed number (the docstring says why), "
        "converged = no vertex moved 1e-6 r in a step; PyElastica: position Verlet, dt a "
        "third of an axial wave's crossing of a segment, a linear damper (2 / time unit), "
        "run in chunks of 1 time unit until the fastest node is below 1e-3 (`speed`: the "
        "fastest at the end) or 60 time units.\n\n"
    )
    body += table(
        [
            "case",
            "gamma",
            "fibers",
            "k",
            "E",
            "RMS distance",
            "max distance",
            "aligned RMS / max",
            "height",
            "bend (deg)",
            "+ end loads",
            "first vertex",
            "fiberfill steps (converged)",
            "fiberfill stretch",
            "fiberfill (s)",
            "PyElastica time (steps)",
            "PyElastica speed",
            "PyElastica stretch",
            "PyElastica (s)",
        ],
        rows,
    )
    body += f"\n\n![fiberfill against PyElastica](../../docs/{IMAGE.name})\n\n" + VERDICT
    write_section(
        "elastica",
        "Flexible fibers against PyElastica (issue 23)",
        body,
        "python benchmarks/bench_elastica.py",
    )


if __name__ == "__main__":
    main()
