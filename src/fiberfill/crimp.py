"""Crimped fibers: crimp parameters, the paper's presets, fiber generation (paper §3.1).

A fiber is a polyline of ``n`` vertices and length ``l``; every segment has length
``s = l / (n - 1)``. The first segment lies on +y of the fiber's local frame. At each
following joint ``j = 1 .. n-2`` two angles are drawn uniformly, in degrees:

- ``theta_j`` in ``[theta_min, theta_max]``: the **bend**, a turn of the next segment within
  the current bending plane (rotation about the local z axis): discrete curvature;
- ``phi_j`` in ``[phi_min, phi_max]``: the **twist**, a turn of the bending plane about the
  segment (rotation about the local y axis): discrete torsion.

The frame is carried along, ``F_j = F_(j-1) R_y(phi_j) R_z(theta_j)``, and
``v_(j+1) = v_j + s F_j e_y``. The paper calls phi "elevation" and theta "azimuth"; only
"theta bends, phi twists" reproduces the looks it reports (see SPEC.md §2). Constant theta
and phi give a helix.
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
from dataclasses import dataclass

import numpy as np

from ._threads import Beside
from ._util import MAX_RADIUS, FiberfillError, as_rng
from .beyond.orientation import Orientation
from .kernels import fit as _kernels
from .sizes import MAX_SIGMA, Sizes

__all__ = [
    "Crimp",
    "Lengths",
    "FiberKind",
    "PRESETS",
    "preset",
    "crimped_fibers",
    "split_count",
    "MAX_SIGMA",
]


@dataclass(frozen=True)
class Crimp:
    """Ranges of the per-joint angles, in degrees.

    Parameters
    ----------
    phi_min, phi_max : float
        Range of the twist (rotation of the bending plane about the segment).
    theta_min, theta_max : float
        Range of the bend (turn of the next segment within the bending plane).
    name, look : str
        Optional preset name and a few words on how such fibers look.
    """

    phi_min: float = 0.0
    phi_max: float = 0.0
    theta_min: float = 0.0
    theta_max: float = 0.0
    name: str = ""
    look: str = ""

    def __post_init__(self):
        for key in ("phi_min", "phi_max", "theta_min", "theta_max"):
            value = getattr(self, key)
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise FiberfillError(f"crimp {key} is {value!r}; it must be a finite number")
            if abs(value) > 180:
                raise FiberfillError(f"crimp {key} is {value} degrees; it must lie in [-180, 180]")
        if self.phi_min > self.phi_max:
            raise FiberfillError(
                f"crimp phi range is [{self.phi_min}, {self.phi_max}]; min must be <= max"
            )
        if self.theta_min > self.theta_max:
            raise FiberfillError(
                f"crimp theta range is [{self.theta_min}, {self.theta_max}]; min must be <= max"
            )

    def as_dict(self) -> dict:
        return {
            "phi_min": self.phi_min,
            "phi_max": self.phi_max,
            "theta_min": self.theta_min,
            "theta_max": self.theta_max,
            "name": self.name,
        }


def _table(rows):
    return {
        name: Crimp(p0, p1, t0, t1, name=name, look=look) for name, p0, p1, t0, t1, look in rows
    }


#: The paper's Table 1 (a–j) and Table 2 (a–d), then a few named by look.
PRESETS: dict[str, Crimp] = _table(
    [
        ("t1a", 0, 0, 0, 0, "straight"),
        ("t1b", 0, 0, 3.6, 3.6, "arc"),
        ("t1c", 0, 0, 7.2, 7.2, "tighter arc"),
        ("t1d", 3.6, 3.6, 3.6, 3.6, "gentle helix"),
        ("t1e", 7.2, 7.2, 3.6, 3.6, "helix"),
        ("t1f", 10.8, 10.8, 3.6, 3.6, "stretched helix"),
        ("t1g", 0, 0, -3.6, 3.6, "slightly wavy"),
        ("t1h", 0, 0, -7.2, 7.2, "wavy"),
        ("t1i", 0, 0, -3.6, 7.2, "wavy, drifting one way"),
        ("t1j", 21.0, 39.6, -3.6, 18.0, "strongly crimped"),
        ("t2a", 0, 0, 0, 0, "straight"),
        ("t2b", 0, 0, 0, 10.8, "curved one way"),
        ("t2c", 0, 0, -10.8, 10.8, "wavy"),
        ("t2d", 0, 36, 0, 10.8, "swirl (the paper's default for Figs. 8-9)"),
        # Named by look: the same angles as the table rows they copy.
        ("straight", 0, 0, 0, 0, "straight (= t2a)"),
        ("curved", 0, 0, 0, 10.8, "curved one way (= t2b)"),
        ("wavy", 0, 0, -10.8, 10.8, "wavy (= t2c)"),
        ("swirl", 0, 36, 0, 10.8, "swirl (= t2d)"),
        ("helix", 7.2, 7.2, 3.6, 3.6, "helix (= t1e)"),
        ("kinky", 21.0, 39.6, -3.6, 18.0, "strongly crimped (= t1j)"),
    ]
)


def preset(name: str) -> Crimp:
    """The crimp preset called ``name`` (``t1a`` … ``t1j``, ``t2a`` … ``t2d``, or a look)."""
    try:
        return PRESETS[name.lower()]
    except KeyError:
        raise FiberfillError(
            f"unknown crimp preset {name!r}; known presets: {', '.join(PRESETS)}"
        ) from None


#: The largest relative share of a kind; keeps the sum over kinds finite.
MAX_PROPORTION = 1e9

#: The distribution of fiber lengths: ``sizes.Sizes`` (one class for lengths and radii).
Lengths = Sizes


def _angles(lo_deg, hi_deg, shape, rng):
    """Uniform angles in radians; a constant range draws nothing."""
    lo, hi = math.radians(lo_deg), math.radians(hi_deg)
    if lo == hi:
        return np.full(shape, lo)
    return rng.uniform(lo, hi, shape)


#: Fibers a block of ``crimp_beside``: their angles, 2 x 7.5 MB at 30 joints, are drawn
#: while the kernel crimps the block before.
CRIMP_BLOCK = 1 << 15
#: The most bytes of drawn angles waiting for the kernel (a slower kernel holds the drawing
#: back instead of growing the queue to the whole fill's angles).
MAX_QUEUED_BYTES = 256 << 20


def _skips_ahead(rng: np.random.Generator) -> bool:
    """Whether a copy of ``rng``'s generator can be moved past draws it would make, to the
    same numbers: numpy's default PCG64, with no half-used 32-bit draw kept."""
    bg = rng.bit_generator
    return type(bg) is np.random.PCG64 and not bg.state["has_uint32"]


def crimp_beside(count, crimp, length, *, n_vertices, rng, out):
    """``crimped_fibers`` into ``out ((count * n_vertices, 3) float64)``, the kernel on a
    thread beside the caller (``_threads.Beside``); the same numbers from ``rng``, which
    is left where ``crimped_fibers`` leaves it.

    The angles are drawn a block of fibers at a time, the twists from a copy of the
    generator moved past the bends' draws (``_skips_ahead``; else they are all drawn
    first and crimped at once), and each block is crimped while the next is drawn: a
    million fibers' 500 MB of angles are never held at once, and what the caller draws next
    (the placement) runs beside the kernel's last blocks.

    Returns ``(lengths (count,), pending)``: ``pending.wait()`` returns once ``out`` holds
    the fibers; ``pending.cancel()`` stops the kernel. With one kernel thread it is all
    done before this returns.
    """
    crimp = preset(crimp) if isinstance(crimp, str) else crimp
    rng = as_rng(rng)
    n = int(n_vertices)
    lengths = Lengths.of(length).sample(count, rng)
    seg = lengths / (n - 1)
    joints = n - 2
    theta_lo, theta_hi = crimp.theta_min, crimp.theta_max
    phi_lo, phi_hi = crimp.phi_min, crimp.phi_max
    if Beside.alone() or not _skips_ahead(rng):
        # The angles in a row, as crimped_fibers draws them, then the kernel (at once with
        # one thread, else beside what the caller draws next).
        theta = _angles(theta_lo, theta_hi, (count, joints), rng)
        phi = _angles(phi_lo, phi_hi, (count, joints), rng)
        return lengths, Beside(_kernels.crimp_polylines, theta, phi, seg, n, out)
    blocks = queue.Queue(max(1, MAX_QUEUED_BYTES // (16 * joints * CRIMP_BLOCK + 1)))
    failed = threading.Event()

    def crimp_blocks():
        try:
            while (block := blocks.get()) is not None:
                _kernels.crimp_polylines(*block)
        except BaseException:  # a stop: the drawing ends at its next block
            failed.set()
            while blocks.get() is not None:
                pass
            raise

    pending = Beside(crimp_blocks)
    try:
        bends = count * joints if math.radians(theta_lo) != math.radians(theta_hi) else 0
        twists = count * joints if math.radians(phi_lo) != math.radians(phi_hi) else 0
        ahead = np.random.PCG64()
        ahead.state = rng.bit_generator.state
        ahead.advance(bends)
        twister = np.random.Generator(ahead)
        for lo in range(0, count, CRIMP_BLOCK):
            if failed.is_set():  # pending.wait() raises why
                break
            hi = min(count, lo + CRIMP_BLOCK)
            theta = _angles(theta_lo, theta_hi, (hi - lo, joints), rng)
            phi = _angles(phi_lo, phi_hi, (hi - lo, joints), twister)
            blocks.put((theta, phi, seg[lo:hi], n, out[lo * n : hi * n]))
        rng.bit_generator.advance(twists)
        blocks.put(None)
    except BaseException:
        pending.cancel(join=False)
        blocks.put(None)  # the worker takes blocks until it (stopped, it drops them)
        pending.cancel()
        raise
    return lengths, pending


def crimped_fibers(
    count: int,
    crimp: Crimp | str = "t2d",
    length: Lengths | float | tuple[float, float] = 10.0,
    *,
    n_vertices: int = 32,
    rng: np.random.Generator | int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Generate ``count`` crimped fibers in their local frames.

    Parameters
    ----------
    count : int
        Number of fibers.
    crimp : Crimp or str
        Angle ranges or a preset name.
    length : Lengths, float or (float, float)
        Fiber length(s): a constant, a uniform ``(min, max)`` range or a distribution.
    n_vertices : int
        Vertices per fiber (the paper: 32). Crimp depends on it, not only on the angles.
    rng : Generator, int or None

    Returns
    -------
    points : (count * n_vertices, 3) float64
        Vertex positions, fiber after fiber; vertex 0 at the origin, first segment on +y.
    lengths : (count,) float64
        Each fiber's length.

    Examples
    --------
    >>> points, lengths = crimped_fibers(4, "t1e", 10.0, rng=1)
    >>> points.shape
    (128, 3)
    """
    crimp = preset(crimp) if isinstance(crimp, str) else crimp
    lengths_spec = Lengths.of(length)
    if not isinstance(count, int | np.integer) or count < 0:
        raise FiberfillError(f"fiber count is {count!r}; it must be a whole number >= 0")
    if not isinstance(n_vertices, int | np.integer) or n_vertices < 2:
        raise FiberfillError(f"vertices per fiber is {n_vertices!r}; it must be >= 2")
    rng = as_rng(rng)
    n = int(n_vertices)
    lengths = lengths_spec.sample(count, rng)
    joints = n - 2
    theta = _angles(crimp.theta_min, crimp.theta_max, (count, joints), rng)
    phi = _angles(crimp.phi_min, crimp.phi_max, (count, joints), rng)
    seg = lengths / (n - 1)
    return _kernels.crimp_polylines(theta, phi, seg, n), lengths


@dataclass(frozen=True)
class FiberKind:
    """One kind of fiber in an aggregate: its crimp, lengths, vertex count, radius, colour
    and orientation.

    ``length`` is a ``Lengths`` (``sizes.Sizes``), a number, ``(min, max)`` or a text form
    (``"lognormal:10:0.3"``); ``radius`` a number (kept as it is) or any of those, drawn
    per fiber (``radius_sizes``). ``proportion`` is its share of the fibers in a mixture
    (normalised over the kinds); ``orientation`` an ``Orientation`` or its text
    (``"planar:z"``; default isotropic).
    """

    crimp: Crimp = PRESETS["t2d"]
    length: Lengths = Lengths()
    n_vertices: int = 32
    radius: float | Sizes = 0.05
    color: tuple[float, float, float] | None = None
    proportion: float = 1.0
    name: str = "fiber"
    orientation: Orientation = Orientation()

    def __post_init__(self):
        object.__setattr__(self, "orientation", Orientation.parse(self.orientation))
        if isinstance(self.crimp, str):
            object.__setattr__(self, "crimp", preset(self.crimp))
        object.__setattr__(self, "length", Lengths.of(self.length))
        if not isinstance(self.n_vertices, int | np.integer) or self.n_vertices < 3:
            raise FiberfillError(
                f"vertices per fiber is {self.n_vertices!r}; it must be a whole number >= 3"
            )
        if isinstance(self.radius, str | Sizes):
            self._set_radius_distribution()
        elif not (isinstance(self.radius, int | float) and math.isfinite(self.radius)):
            raise FiberfillError(f"fiber radius is {self.radius!r}; it must be a finite number")
        elif self.radius < 0:
            raise FiberfillError(f"fiber radius is {self.radius}; it must be >= 0")
        if self.radius_sizes.max > MAX_RADIUS:
            raise FiberfillError(
                f"fiber radius is {self.radius_sizes.max:g}; it must be <= {MAX_RADIUS:g}"
            )
        if not (isinstance(self.proportion, int | float) and 0 < self.proportion <= MAX_PROPORTION):
            raise FiberfillError(
                f"proportion of kind {self.name!r} is {self.proportion!r}; it must be > 0 and "
                f"at most {MAX_PROPORTION:g} (proportions are relative shares)"
            )
        if self.color is not None:
            c = tuple(float(v) for v in self.color)
            if len(c) != 3 or not all(0.0 <= v <= 1.0 for v in c):
                raise FiberfillError(
                    f"colour of kind {self.name!r} is {self.color!r}; need 3 values in [0, 1]"
                )
            object.__setattr__(self, "color", c)

    def _set_radius_distribution(self):
        """A radius given as text or a Sizes: a constant is kept as its number (so it
        reads and records as before); any other distribution must stay > 0."""
        sizes = Sizes.of(self.radius, what="fiber radius")
        if sizes.kind == "constant":
            object.__setattr__(self, "radius", sizes.a)
            return
        object.__setattr__(self, "radius", dataclasses.replace(sizes, what="fiber radius"))
        if not sizes.min > 0:
            raise FiberfillError(
                f"fiber radius distribution {sizes.as_dict()} reaches {sizes.min:g}; radii drawn "
                "from a distribution must be > 0"
            )

    @property
    def radius_sizes(self) -> Sizes:
        """The radius as a distribution (a constant for a number): its ``mean``,
        ``mean_square``, ``min``, ``max`` and ``sample``."""
        if isinstance(self.radius, Sizes):
            return self.radius
        return Sizes("constant", float(self.radius), what="fiber radius")

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "crimp": self.crimp.as_dict(),
            "length": self.length.as_dict(),
            "n_vertices": int(self.n_vertices),
            "radius": self.radius.as_dict() if isinstance(self.radius, Sizes) else self.radius,
            "color": list(self.color) if self.color else None,
            "proportion": self.proportion,
            "orientation": self.orientation.as_dict(),
        }


def split_count(count: int, proportions) -> np.ndarray:
    """Whole counts that sum to ``count`` in the given proportions (largest remainder)."""
    p = np.asarray(proportions, float)
    p = p / p.sum()
    raw = count * p
    out = np.floor(raw).astype(np.int64)
    rest = count - int(out.sum())
    order = np.argsort(-(raw - out), kind="stable")
    out[order[:rest]] += 1
    return out
