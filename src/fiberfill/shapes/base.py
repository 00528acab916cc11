"""The shape interface (``Shape``: ``sdf``, ``bounds``, ``describe``) and the checks
every shape shares: finite coordinates, extents in range."""

from __future__ import annotations

import dataclasses
import hashlib
import math

import numpy as np

from .._util import MAX_COORDINATE, FiberfillError

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")


class Shape:
    """A solid to fill. Subclasses give ``sdf`` and ``bounds``."""

    name: str = "shape"
    #: Whether ``sdf`` costs a few arithmetic operations a point (the fast measures then
    #: read it for every vertex; else they read the grid).
    cheap_sdf = True

    def sdf(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of ``points (N, 3)``: ``(N,)``, negative inside."""
        raise NotImplementedError

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)``, each ``(3,)``: the axis-aligned bounding box."""
        raise NotImplementedError

    @property
    def exact_volume(self) -> float | None:
        """The volume in closed form, or None where only a grid estimate exists."""
        return None

    def describe(self) -> dict:
        """What rebuilds the shape (``shape_from_description``), JSON-ready: its ``name``,
        its class as ``type``, and every parameter of an analytic shape (the dataclass
        fields). A shape of another class is described but not rebuilt."""
        out = {"name": self.name, "type": type(self).__name__}
        for f in dataclasses.fields(self) if dataclasses.is_dataclass(self) else ():
            if f.name != "name":
                out[f.name] = _plain(getattr(self, f.name))
        return out

    def digest(self) -> str:
        """SHA-256 of the shape's class and parameters: the grid cache key's part."""
        h = hashlib.sha256(type(self).__name__.encode())
        for f in dataclasses.fields(self) if dataclasses.is_dataclass(self) else ():
            value = getattr(self, f.name)
            h.update(f.name.encode())
            if isinstance(value, np.ndarray):
                h.update(np.ascontiguousarray(value, np.float64).tobytes())
            else:
                h.update(repr(value).encode())
        return h.hexdigest()


def _plain(value):
    """``value`` as JSON-ready lists and Python numbers (numpy arrays and tuples to lists)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _norm(v):
    return np.sqrt(np.einsum("...i,...i->...", v, v))


#: The sizes fiberfill works with: a shape's largest side, in units (a mesh or --scale-to).
#: Outside it the grid's float32 distances, the volume (side**3) and the winding number's
#: squared distances lose their meaning or overflow, so it is refused before any kernel.
SIZE_RANGE = (1e-6, 1e9)


def check_extent(what: str, lo: np.ndarray, hi: np.ndarray) -> None:
    """Refuse a bounding box ``lo, hi (3,)`` outside ``SIZE_RANGE`` or ``MAX_COORDINATE``."""
    with np.errstate(over="ignore", invalid="ignore"):
        reach = float(np.max(np.abs(np.concatenate([lo, hi]))))
        side = float(np.max(hi - lo))
    if not reach <= MAX_COORDINATE:
        raise FiberfillError(
            f"{what} has coordinates up to {reach:.3g}; fiberfill accepts coordinates up "
            f"to {MAX_COORDINATE:g}: rescale or recentre it in the file"
        )
    if not SIZE_RANGE[0] <= side <= SIZE_RANGE[1]:
        raise FiberfillError(
            f"{what} is {side:.3g} units across; fiberfill reads shapes "
            f"{SIZE_RANGE[0]:g} to {SIZE_RANGE[1]:g} units across (--scale-to rescales one "
            "of those; outside it the coordinates are mostly rounding): rescale it in the file"
        )


def _scaled_about_centre(points, bounds, size):
    """``points (N, 3)`` scaled about the centre of ``bounds`` so the largest side is ``size``."""
    if not (isinstance(size, int | float) and math.isfinite(size) and size > 0):
        raise FiberfillError(f"--scale-to is {size!r}; it must be a number > 0")
    if not SIZE_RANGE[0] <= size <= SIZE_RANGE[1]:
        raise FiberfillError(
            f"--scale-to is {size:g}; it must be between {SIZE_RANGE[0]:g} and {SIZE_RANGE[1]:g}"
        )
    lo, hi = bounds
    centre = 0.5 * (lo + hi)
    return centre + (points - centre) * (size / float((hi - lo).max()))
