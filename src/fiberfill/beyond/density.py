"""Placement density that varies in space (beyond the paper, which places uniformly).

A density field gives a relative weight ``w(x) >= 0`` to every point inside the shape;
middle vertices are drawn uniformly inside (``place.interior_points``) and kept with
probability ``w / max w`` (rejection sampling), so they follow ``w``. Two fields:

- ``DepthProfile``: ``w`` as a piecewise-linear function of the depth below the surface
  (``-sdf``), from text such as ``"0:0.2,1:1,5:1"`` (depth:weight pairs, shape units);
  constant beyond the last depth. A fluffy shell and a dense core: ``"0:0.2,5:1"``.
- ``VolumeDensity``: ``w`` read from a 3D scalar volume (a CT scan, a painted volume):
  ``.npy`` with ``NAME.json`` beside it giving ``{"bounds": [[x0, y0, z0], [x1, y1,
  z1]]}`` (the box the array's cells fill, array indexed ``[x, y, z]``), or a 3D TIFF
  (pages along z; bounds from ``NAME.json`` when present, else the shape's box).

The count still comes from ``-n``, ``--fill`` or ``--density``: a field moves fibers, so
with ``--fill`` the fill fraction asked is the mean over the shape.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._util import FiberfillError, check_regular, read_regular

#: The largest NAME.json of bounds read beside a density volume (bytes).
MAX_SIDECAR_BYTES = 1 << 20

__all__ = ["DepthProfile", "VolumeDensity", "load_density_volume"]


@dataclass(frozen=True)
class DepthProfile:
    """Relative density by depth below the surface, piecewise linear.

    Parameters
    ----------
    depths : tuple of float
        Increasing depths >= 0, shape units.
    values : tuple of float
        Relative density at each depth, >= 0, not all 0. Constant before the first and
        after the last depth.

    Examples
    --------
    >>> p = DepthProfile.parse("0:0.2,1:1,5:1")
    >>> p.weights(np.array([0.0, 0.5, 3.0])).round(6).tolist()
    [0.2, 0.6, 1.0]
    """

    depths: tuple
    values: tuple

    def __post_init__(self):
        d = np.asarray(self.depths, float)
        v = np.asarray(self.values, float)
        if d.ndim != 1 or len(d) == 0 or len(d) != len(v):
            raise FiberfillError("a depth profile needs depth:density pairs, at least one")
        if not (np.all(np.isfinite(d)) and np.all(np.isfinite(v))):
            raise FiberfillError("depth profile values must be finite numbers")
        if d.min() < 0:
            raise FiberfillError(f"profile depth {d.min():g} is negative; depths must be >= 0")
        if np.any(np.diff(d) <= 0):
            raise FiberfillError(
                f"profile depths {', '.join(f'{x:g}' for x in d)} must increase strictly"
            )
        if v.min() < 0:
            raise FiberfillError(f"profile density {v.min():g} is negative; it must be >= 0")
        if v.max() <= 0:
            raise FiberfillError("profile densities are all 0; at least one must be > 0")

    @classmethod
    def parse(cls, text: str) -> DepthProfile:
        """From ``"DEPTH:DENSITY,DEPTH:DENSITY,..."``, e.g. ``"0:0.2,1:1,5:1"``."""
        pairs = []
        for part in str(text).split(","):
            bits = part.strip().split(":")
            try:
                if len(bits) != 2:
                    raise ValueError
                pairs.append((float(bits[0]), float(bits[1])))
            except ValueError:
                raise FiberfillError(
                    f"--profile {text!r}: {part.strip()!r} is not DEPTH:DENSITY; give pairs "
                    "such as 0:0.2,1:1,5:1"
                ) from None
        return cls(tuple(p[0] for p in pairs), tuple(p[1] for p in pairs))

    def weights(self, depth: np.ndarray) -> np.ndarray:
        """``(N,)`` relative density at depths ``(N,)`` (0 outside: negative depth)."""
        depth = np.asarray(depth, float)
        w = np.interp(depth, self.depths, self.values)
        return np.where(depth >= 0, w, 0.0)

    @property
    def max(self) -> float:
        return float(max(self.values))

    def __call__(self, points: np.ndarray, sdf: np.ndarray) -> np.ndarray:
        return self.weights(-np.asarray(sdf, float))

    def check_shape(self, shape) -> None:
        """A profile meets every shape (its depth 0 is the surface)."""

    def as_dict(self) -> dict:
        return {"kind": "profile", "points": [[d, v] for d, v in zip(self.depths, self.values)]}

    @classmethod
    def from_dict(cls, d: dict) -> DepthProfile:
        pts = d["points"]
        return cls(tuple(float(p[0]) for p in pts), tuple(float(p[1]) for p in pts))


@dataclass(frozen=True, eq=False)
class VolumeDensity:
    """Relative density from a 3D scalar volume.

    Parameters
    ----------
    values : (nx, ny, nz) float64
        ``>= 0``, not all 0. Cell ``(i, j, k)`` fills ``lo + (i, j, k) * (hi - lo) / n``
        to the next corner; read by trilinear interpolation between cell centres (the
        border cells' value extends to the box's edge), 0 outside the box.
    lo, hi : (3,) float64
        The box the volume covers.
    source : str
        Where it came from (recorded in the aggregate's parameters).
    """

    values: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    source: str = ""

    def __post_init__(self):
        v = np.asarray(self.values)
        if v.ndim != 3 or min(v.shape) < 1:
            raise FiberfillError(
                f"density volume {self.source!r} has shape {v.shape}; it must be a 3D array"
            )
        if not np.issubdtype(v.dtype, np.number) or np.issubdtype(v.dtype, np.complexfloating):
            raise FiberfillError(f"density volume {self.source!r} is not a real-valued array")
        v = v.astype(np.float64)
        if not np.all(np.isfinite(v)):
            raise FiberfillError(f"density volume {self.source!r} has NaN or infinite values")
        if v.min() < 0:
            raise FiberfillError(
                f"density volume {self.source!r} has negative values (min {v.min():g}); "
                "densities must be >= 0"
            )
        if v.max() <= 0:
            raise FiberfillError(f"density volume {self.source!r} is 0 everywhere")
        lo, hi = np.asarray(self.lo, float).ravel(), np.asarray(self.hi, float).ravel()
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite([*lo, *hi])):
            raise FiberfillError(
                f"density volume {self.source!r}: bounds must be two finite [x, y, z] corners"
            )
        if np.any(hi <= lo):
            raise FiberfillError(
                f"density volume {self.source!r}: bounds {lo.tolist()} to {hi.tolist()} are "
                "empty; each upper corner must exceed the lower"
            )
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @property
    def max(self) -> float:
        return float(self.values.max())

    def sample(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` density at ``points (N, 3)``."""
        from scipy.ndimage import map_coordinates

        p = np.asarray(points, float).reshape(-1, 3)
        n = np.array(self.values.shape)
        g = (p - self.lo) / (self.hi - self.lo) * n - 0.5  # cell-centre coordinates
        out = map_coordinates(self.values, g.T, order=1, mode="nearest")
        inside = np.all((p >= self.lo) & (p <= self.hi), axis=1)
        return np.where(inside, out, 0.0)

    def __call__(self, points: np.ndarray, sdf: np.ndarray) -> np.ndarray:
        return self.sample(points)

    def check_shape(self, shape) -> None:
        """Refuse a volume whose box does not meet the shape's box."""
        s_lo, s_hi = (np.asarray(b, float) for b in shape.bounds)
        if np.any(self.hi <= s_lo) or np.any(self.lo >= s_hi):
            raise FiberfillError(
                f"density volume {self.source!r} covers {self.lo.tolist()} to "
                f"{self.hi.tolist()}, which does not meet the shape's box {s_lo.tolist()} to "
                f"{s_hi.tolist()}; give bounds in the shape's units and place"
            )

    def as_dict(self) -> dict:
        return {
            "kind": "volume",
            "source": self.source,
            "dims": list(self.values.shape),
            "bounds": [self.lo.tolist(), self.hi.tolist()],
        }


def sidecar_bounds(path: Path, what: str = "density volume sidecar"):
    """The ``bounds`` of ``NAME.json`` beside ``path`` as ``(lo, hi)``, or None when there
    is no such file."""
    side = path.with_suffix(".json")
    if not os.path.lexists(side):
        return None
    text = read_regular(side, what, MAX_SIDECAR_BYTES)
    try:
        meta = json.loads(text)
        lo, hi = meta["bounds"]
        return np.asarray(lo, float), np.asarray(hi, float)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise FiberfillError(
            f'{what} {str(side)!r} is not JSON with "bounds": [[x0, y0, z0], [x1, y1, z1]] ({exc})'
        ) from None


def load_density_volume(path: str | os.PathLike, *, shape=None) -> VolumeDensity:
    """Read a density volume: ``.npy`` + ``NAME.json`` bounds, or a 3D TIFF.

    Parameters
    ----------
    path : path-like
        ``.npy`` (array ``[x, y, z]``; ``NAME.json`` beside it must give ``bounds``) or
        ``.tif``/``.tiff`` (pages along z, read as ``[z, y, x]`` and turned to
        ``[x, y, z]``; bounds from ``NAME.json`` or else ``shape``'s box).
    shape : Shape, optional
        Its box is the TIFF's default bounds, and the bounds must meet it.

    Returns
    -------
    VolumeDensity
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".npy", ".tif", ".tiff"):
        raise FiberfillError(
            f"density volume {str(path)!r} has suffix {suffix or '(none)'!r}; use .npy (with a "
            ".json of bounds) or a 3D .tif"
        )
    check_regular(path, "density volume")
    bounds = sidecar_bounds(path)
    try:
        if suffix == ".npy":
            values = np.load(path, allow_pickle=False)
            if bounds is None:
                raise FiberfillError(
                    f"density volume {str(path)!r} needs {str(path.with_suffix('.json'))!r} "
                    'beside it with "bounds": [[x0, y0, z0], [x1, y1, z1]]'
                )
        else:
            try:
                import tifffile
            except ImportError:
                raise FiberfillError(
                    "a TIFF density volume needs tifffile: pip install tifffile"
                ) from None
            values = np.asarray(tifffile.imread(path))
            if values.ndim == 3:
                values = values.transpose(2, 1, 0)
            if bounds is None:
                if shape is None:
                    raise FiberfillError(
                        f"density volume {str(path)!r} has no .json of bounds and no shape "
                        "to stretch over"
                    )
                bounds = tuple(np.asarray(b, float) for b in shape.bounds)
    except (OSError, ValueError) as exc:
        if isinstance(exc, FiberfillError):
            raise
        raise FiberfillError(f"cannot read density volume {str(path)!r}: {exc}") from None
    field = VolumeDensity(values, bounds[0], bounds[1], source=str(path))
    if shape is not None:
        field.check_shape(shape)
    return field
