"""Initial placement (paper §3.2.1, SPEC §4).

Points are drawn uniformly in the shape's bounding box and kept where the signed distance
is negative; each fiber gets a uniformly random orientation (uniform on SO(3)) and is
moved so that its middle vertex (index ``n // 2``) sits on its point. Only the middle
vertex is tested: testing all vertices would reject every fiber on a thin shape.
"""

from __future__ import annotations

import numpy as np

from ._util import FiberfillError
from .aggregate import fiber_offsets
from .kernels import fit as _kernels

__all__ = ["interior_points", "random_rotations", "placement"]


def interior_points(grid, lo, hi, count: int, rng: np.random.Generator, density=None) -> np.ndarray:
    """``count`` points ``(count, 3)`` uniform inside the shape, by rejection in its box.

    ``density``: a field of ``density.py`` (beyond the paper); the points then follow it.
    """
    if density is not None:
        return weighted_interior_points(grid, lo, hi, count, rng, density)
    out = np.empty((count, 3))
    got = 0
    tries = 0
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    batch = max(1024, 2 * count)
    while got < count:
        pts = rng.uniform(lo, hi, (batch, 3))
        keep = pts[grid.sample(pts) < 0]
        take = min(len(keep), count - got)
        out[got : got + take] = keep[:take]
        got += take
        tries += batch
        if got == 0 and tries >= 50 * batch:
            raise FiberfillError(
                "no point of the shape's bounding box lies inside it after "
                f"{tries} tries; the shape has no inside to fill"
            )
        batch = int(min(2**22, max(1024, 1.2 * (count - got) * tries / max(got, 1))))
    return out


def weighted_interior_points(grid, lo, hi, count: int, rng: np.random.Generator, field):
    """``count`` points ``(count, 3)`` inside the shape with density proportional to
    ``field(points, sdf)``: uniform interior points kept with probability ``w / max w``.

    Raises FiberfillError when the field is 0 wherever the shape is (nothing is kept).
    """
    out = np.empty((count, 3))
    got, tried = 0, 0
    wmax = field.max
    first = batch = max(1024, 2 * count)
    while got < count:
        pts = interior_points(grid, lo, hi, batch, rng)
        w = field(pts, grid.sample(pts))
        keep = pts[rng.random(len(pts)) * wmax < w]
        take = min(len(keep), count - got)
        out[got : got + take] = keep[:take]
        got += take
        tried += batch
        if got == 0:
            if tried >= 20 * first:
                raise FiberfillError(
                    "the density field is 0 (or nearly) wherever the shape is: no point kept "
                    f"out of {tried}; check the profile's depths or the volume's bounds"
                )
            continue
        batch = int(min(2**22, max(1024, 1.2 * (count - got) * tried / got)))
    return out


def random_rotations(count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` rotation matrices ``(count, 3, 3)`` uniform on SO(3) (normalised Gaussian
    quaternions)."""
    q = rng.standard_normal((count, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def placement(
    local: np.ndarray,
    counts: np.ndarray,
    centers: np.ndarray,
    rotations: np.ndarray,
    *,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Pose fibers given in their local frames.

    Parameters
    ----------
    local : (V, 3) float64
        Vertices in each fiber's local frame.
    counts : (F,) int64
        Vertices per fiber.
    centers : (F, 3) float64
        Where each fiber's middle vertex goes.
    rotations : (F, 3, 3) float64
        Each fiber's orientation.
    out : (V, 3) float64 C-contiguous, optional
        Where to write the posed vertices; it may be ``local`` itself (each fiber reads its
        middle vertex before it writes), saving a ``(V, 3)`` array.

    Returns
    -------
    points : (V, 3) float64
    """
    offsets = fiber_offsets(counts)
    mids = np.asarray(counts, np.int64) // 2
    local = np.ascontiguousarray(local, np.float64)
    if out is not None and (out.shape != local.shape or out.dtype != np.float64
                            or not out.flags.c_contiguous):  # fmt: skip
        raise FiberfillError(f"placement out is {out.dtype} {out.shape}; need float64 "
                             f"{local.shape}, C-contiguous")  # fmt: skip
    return _kernels.pose_fibers(
        local,
        offsets,
        mids,
        np.ascontiguousarray(centers, np.float64),
        np.ascontiguousarray(rotations, np.float64),
        out,
    )
