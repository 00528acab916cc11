"""How the fibers are oriented (beyond the paper: ``--orientation``, docs/materials.md).

The paper draws each fiber's orientation uniformly (``isotropic``, the default, which
keeps that code path and its results bit for bit). The other modes draw the direction of
each fiber's **axis** (the principal axis of its vertices, ``fiber_axes``: for a straight
fiber its direction, for a crimped one the line it wanders along) from a distribution on
the sphere of lines; the fiber is then turned about that axis by a uniform angle:

- ``planar[:AXIS]``: isotropic in the plane normal to AXIS (z by default);
- ``axis:AXIS[:SPREAD_DEG]``: uniform on the cap within SPREAD_DEG of the AXIS line;
- ``beta:B[:AXIS]``: Ohser and Schladitz's one-parameter anisotropy (GeoDict's), the
  density ``p(theta) = B / (4 pi (1 + (B^2 - 1) cos^2 theta)^(3/2))`` about AXIS
  (``B = 1`` isotropic, ``B -> 0`` along AXIS, ``B -> inf`` in the plane);
- ``tensor:A11,A22,A33[,A12,A13,A23]``: the angular central Gaussian whose second-order
  tensor ``E[d d^T]`` is the one given (symmetric, positive semi-definite, trace 1);
- ``field:FILE.npy``: a direction per voxel ``(nx, ny, nz, 3)``, with ``FILE.json``
  beside it giving ``{"bounds": [[x0, y0, z0], [x1, y1, z1]]}``, read at each fiber's
  centre (the voxel that holds it);
- ``surface``: isotropic in the plane tangent to the nearest surface (normal to the
  signed distance's gradient at the fiber's centre).

AXIS is ``x``, ``y``, ``z``, a unit vector ``a,b,c``, or ``long``: the shape's longest
principal axis (of its inside on the grid). The fit keeps each fiber's axis: it turns
only about it (``kernels.fit.fit_fibers``' ``spin``), and a fiber that cannot fit so is
re-placed with a new direction from the same distribution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._util import FiberfillError

__all__ = ["MODES", "Orientation", "fiber_axes", "axis_tensor", "axes_stats", "Orienter", "Kept"]

MODES = ("isotropic", "planar", "axis", "beta", "tensor", "field", "surface")
_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
_USAGE = ("isotropic, planar[:AXIS], axis:AXIS[:SPREAD_DEG], beta:B[:AXIS], "
          "tensor:A11,A22,A33[,A12,A13,A23], field:FILE.npy or surface")  # fmt: skip
#: The largest direction field read (bytes), and the tolerance of a tensor's checks.
MAX_FIELD_BYTES = 1 << 31
TENSOR_TOL = 1e-6


def _fail(text, why):
    raise FiberfillError(f"orientation {text!r}: {why}")


def _axis(token: str, text: str):
    """``x``, ``y``, ``z``, ``long`` or a unit vector ``a,b,c`` (within 1e-3, normalised)."""
    token = token.strip().lower()
    if token in _AXES:
        return _AXES[token]
    if token == "long":
        return "long"
    try:
        v = np.array([float(t) for t in token.split(",")])
    except ValueError:
        v = np.zeros(0)
    if v.shape != (3,) or not np.isfinite(v).all() or abs(np.linalg.norm(v) - 1) > 1e-3:
        _fail(text, f"axis {token!r} is not x, y, z, long or a unit vector a,b,c")
    return tuple(float(t) for t in v / np.linalg.norm(v))


def _number(token, text, what):
    try:
        v = float(token)
    except ValueError:
        _fail(text, f"{what} {token!r} is not a number")
    if not math.isfinite(v):
        _fail(text, f"{what} is {token}; it must be finite")
    return v


def _check_tensor(values, text) -> np.ndarray:
    """The 3 x 3 tensor of 3 (diagonal), 6 (A11, A22, A33, A12, A13, A23) or 9 values:
    symmetric, positive semi-definite, trace 1 (within ``TENSOR_TOL``)."""
    v = np.asarray(values, float)
    if v.size == 3:
        a = np.diag(v)
    elif v.size == 6:
        a11, a22, a33, a12, a13, a23 = v
        a = np.array([[a11, a12, a13], [a12, a22, a23], [a13, a23, a33]])
    elif v.size == 9:
        a = v.reshape(3, 3)
    else:
        _fail(text, f"a tensor has 3, 6 or 9 components, not {v.size}")
    if not np.isfinite(a).all():
        _fail(text, "the tensor has a non-finite component")
    if np.abs(a - a.T).max() > TENSOR_TOL:
        _fail(text, "the tensor is not symmetric")
    if abs(np.trace(a) - 1) > TENSOR_TOL:
        _fail(text, f"the tensor's trace is {np.trace(a):.9g}; it must be 1 (within 1e-6)")
    least = np.linalg.eigvalsh(a).min()
    if least < -TENSOR_TOL:
        _fail(text, f"the tensor has eigenvalue {least:.6g} < 0; it must be positive "
                    "semi-definite")  # fmt: skip
    return 0.5 * (a + a.T)


@dataclass(frozen=True)
class Orientation:
    """A fiber kind's orientation distribution: ``Orientation.parse("axis:z:15")``.

    Attributes
    ----------
    mode : str
        One of ``MODES``.
    axis : (3,) tuple of float or "long"
        The mode's axis (planar: the plane's normal).
    spread : float
        ``axis``: the cap's half-angle in degrees, in [0, 90].
    beta : float
        ``beta``: B > 0.
    tensor : tuple of 9 float or None
        ``tensor``: the asked ``E[d d^T]``, row-major.
    field : str or None
        ``field``: the ``.npy`` file.
    """

    mode: str = "isotropic"
    axis: tuple | str = (0.0, 0.0, 1.0)
    spread: float = 0.0
    beta: float = 1.0
    tensor: tuple | None = None
    field: str | None = None

    @classmethod
    def parse(cls, text) -> Orientation:
        """Read ``--orientation``'s text (or return an Orientation as it is)."""
        if isinstance(text, Orientation):
            return text
        if not isinstance(text, str) or not text.strip():
            raise FiberfillError(f"orientation is {text!r}; use {_USAGE}")
        mode, _, rest = text.strip().partition(":")
        mode = mode.strip().lower()
        parts = rest.split(":") if rest else []
        if mode not in MODES:
            _fail(text, f"mode {mode!r} is unknown; use {_USAGE}")
        most = {"isotropic": 0, "surface": 0, "planar": 1, "axis": 2, "beta": 2, "tensor": 1}
        if mode in most and len(parts) > most[mode]:
            _fail(text, f"{mode} takes at most {most[mode]} ':' argument(s)")
        if mode == "planar":
            return cls("planar", _axis(parts[0], text) if parts else _AXES["z"])
        if mode == "axis":
            if not parts:
                _fail(text, "axis needs an AXIS (axis:z, axis:0,0,1:15)")
            spread = _number(parts[1], text, "spread") if len(parts) > 1 else 0.0
            if not 0 <= spread <= 90:
                _fail(text, f"spread is {spread:g} degrees; it must be in [0, 90]")
            return cls("axis", _axis(parts[0], text), spread=spread)
        if mode == "beta":
            if not parts:
                _fail(text, "beta needs B (beta:0.3, beta:2:x)")
            b = _number(parts[0], text, "B")
            if b <= 0:
                _fail(text, f"B is {b:g}; it must be > 0")
            return cls("beta", _axis(parts[1], text) if len(parts) > 1 else _AXES["z"], beta=b)
        if mode == "tensor":
            if not parts:
                _fail(text, "tensor needs its components (tensor:0.6,0.2,0.2)")
            vals = [_number(t, text, "component") for t in parts[0].split(",")]
            return cls("tensor", tensor=tuple(_check_tensor(vals, text).ravel().tolist()))
        if mode == "field":
            path = rest.strip()
            if not path:
                _fail(text, "field needs a FILE.npy")
            return cls("field", field=path)
        return cls(mode)

    @property
    def isotropic(self) -> bool:
        return self.mode == "isotropic"

    @property
    def text(self) -> str:
        """The ``--orientation`` text that gives this orientation."""
        ax = self.axis if isinstance(self.axis, str) else _axis_text(self.axis)
        if self.mode == "planar":
            return f"planar:{ax}"
        if self.mode == "axis":
            return f"axis:{ax}:{self.spread:g}"
        if self.mode == "beta":
            return f"beta:{self.beta:g}:{ax}"
        if self.mode == "tensor":
            a = np.asarray(self.tensor).reshape(3, 3)
            vals = (a[0, 0], a[1, 1], a[2, 2], a[0, 1], a[0, 2], a[1, 2])
            return "tensor:" + ",".join(f"{v:.9g}" for v in vals)
        if self.mode == "field":
            return f"field:{self.field}"
        return self.mode

    def as_dict(self) -> dict:
        return {"mode": self.mode, "text": self.text}

    @classmethod
    def from_dict(cls, d) -> Orientation:
        return cls.parse(d["text"] if isinstance(d, dict) else d)


def _axis_text(v) -> str:
    for name, a in _AXES.items():
        if tuple(v) == a:
            return name
    return ",".join(f"{t:.9g}" for t in v)


# --- fiber axes and tensors ------------------------------------------------------------------


def fiber_axes(points: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Each fiber's axis ``(F, 3)``: the unit principal direction of its vertices (the
    eigenvector of their covariance with the largest eigenvalue), sign fixed so that it
    points from the first vertex's side to the last's; a rigid turn turns it with the fiber.
    """
    counts = np.asarray(counts, np.int64)
    out = np.zeros((len(counts), 3))
    start = np.concatenate([[0], np.cumsum(counts)])
    for n in np.unique(counts):
        which = np.flatnonzero(counts == n)
        if n < 2 or not len(which):
            continue
        idx = start[which][:, None] + np.arange(n)
        p = np.asarray(points, np.float64)[idx]  # (k, n, 3)
        p = p - p.mean(axis=1, keepdims=True)
        cov = np.einsum("kni,knj->kij", p, p)
        _, vec = np.linalg.eigh(cov)
        ax = vec[:, :, 2]
        flip = np.einsum("ki,ki->k", ax, p[:, -1] - p[:, 0]) < 0
        ax[flip] *= -1
        out[which] = ax
    return out


def axis_tensor(axes: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """``sum w a a^T / sum w`` of unit axes ``(F, 3)`` (weights: e.g. the fibers' lengths)."""
    axes = np.asarray(axes, float)
    w = np.ones(len(axes)) if weights is None else np.asarray(weights, float)
    if not len(axes) or w.sum() <= 0:
        return np.full((3, 3), np.nan)
    return np.einsum("f,fi,fj->ij", w, axes, axes) / w.sum()


def axes_stats(agg) -> dict:
    """For ``stats``: the second-order tensor of an Aggregate's fiber axes (``fiber_axes``,
    weighed by length), what ``--orientation`` asked (``params["orientation_asked"]``; None for
    ``field``, ``surface``, or a fill before orientations), and their largest difference
    per component."""
    tens = axis_tensor(fiber_axes(agg.points, agg.counts), agg.lengths)
    kinds = (agg.params or {}).get("kinds") or [{}]
    modes = sorted({(k.get("orientation") or {}).get("text", "isotropic") for k in kinds})
    asked = (agg.params or {}).get("orientation_asked")
    if asked is None and modes == ["isotropic"]:
        asked = (np.eye(3) / 3).tolist()
    diff = None if asked is None else float(np.abs(tens - np.asarray(asked)).max())
    return {"tensor": tens.tolist(), "eigenvalues": sorted(np.linalg.eigvalsh(tens))[::-1],
            "asked": asked, "modes": modes, "max_difference": diff}  # fmt: skip


def _frame(axis) -> np.ndarray:
    """A rotation ``(3, 3)`` whose third column is ``axis``."""
    z = np.asarray(axis, float)
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


#: Nodes of ``_acg_moments``' integral over ``x = log t``: the integrand is smooth in x and
#: falls off as ``exp(x)`` below and at least ``exp(-x / 2)`` above, so the trapezoid rule
#: on this range agrees with adaptive quadrature to 1e-13.
_LOG_T = np.linspace(-40.0, 80.0, 6001)


def _acg_moments(a: np.ndarray) -> np.ndarray:
    """``E[x_i^2]`` of ``x = g * sqrt(a) / |g * sqrt(a)|``, g standard normal (the angular
    central Gaussian along its principal axes): ``int_0^inf a_i / (1 + 2 a_i t)
    prod_j (1 + 2 a_j t)^(-1/2) dt``, by the trapezoid rule in ``log t``."""
    a = np.asarray(a, float)
    t = np.exp(_LOG_T)[:, None]
    common = t[:, 0] / np.sqrt(np.prod(1 + 2 * a * t, axis=1))
    f = a / (1 + 2 * a * t) * common[:, None]
    dx = _LOG_T[1] - _LOG_T[0]  # the trapezoid rule by hand: numpy < 2 (Blender's) has no
    total = dx * (f.sum(axis=0) - 0.5 * (f[0] + f[-1]))  # np.trapezoid
    return np.where(a > 0, total, 0.0)


def _acg_for(eigenvalues: np.ndarray) -> np.ndarray:
    """The angular central Gaussian's ``a (3,)`` whose moments are ``eigenvalues``."""
    lam = np.clip(eigenvalues, 0, None)
    lam = lam / lam.sum()
    a = np.where(lam > 1e-12, lam, 0.0)
    for _ in range(500):
        m = _acg_moments(a)
        if np.abs(m - lam).max() < 1e-10:
            break
        a = np.where(a > 0, a * lam / np.maximum(m, 1e-300), 0.0)
        a /= a.sum()
    return a


def expected_tensor(o: Orientation, axis=None) -> np.ndarray | None:
    """``E[d d^T]`` of the mode's directions (None for ``field`` and ``surface``, which
    depend on where the fibers are); ``axis``: the resolved axis for ``long``."""
    if axis is None and o.axis != "long":
        axis = o.axis
    ax = None if axis is None else np.asarray(axis, float)
    if o.mode == "isotropic":
        return np.eye(3) / 3
    if o.mode == "tensor":
        return np.asarray(o.tensor, float).reshape(3, 3)
    if o.mode in ("field", "surface") or ax is None:
        return None
    if o.mode == "planar":
        return 0.5 * (np.eye(3) - np.outer(ax, ax))
    if o.mode == "axis":
        c = math.cos(math.radians(o.spread))
        along = (1 + c + c * c) / 3
    else:  # beta: the angular central Gaussian (1, 1, 1 / B^2) about the axis
        along = float(_acg_moments(np.array([1.0, 1.0, 1.0 / o.beta**2]))[2])
    return along * np.outer(ax, ax) + 0.5 * (1 - along) * (np.eye(3) - np.outer(ax, ax))


# --- drawing directions and rotations ---------------------------------------------------------


def aligning_rotations(u: np.ndarray, d: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Rotations ``(K, 3, 3)`` taking the unit axes ``u (K, 3)`` onto the lines of ``d
    (K, 3)`` (onto ``d`` or ``-d``, whichever is nearer), then about ``d`` by a uniform
    angle."""
    u = np.asarray(u, float)
    d = np.where((np.einsum("ki,ki->k", u, d) < 0)[:, None], -d, d)
    v = np.cross(u, d)
    c = np.einsum("ki,ki->k", u, d)
    vx = _skew(v)
    align = np.eye(3) + vx + vx @ vx / (1 + c)[:, None, None]
    psi = rng.uniform(0, 2 * np.pi, len(u))
    dx = _skew(d)
    spin = (np.eye(3) + np.sin(psi)[:, None, None] * dx
            + (1 - np.cos(psi))[:, None, None] * (dx @ dx))  # fmt: skip
    return spin @ align


def _skew(v):
    z = np.zeros(len(v))
    x, y, w = v.T
    return np.stack([np.stack([z, -w, y], -1), np.stack([w, z, -x], -1),
                     np.stack([-y, x, z], -1)], axis=1)  # fmt: skip


def _in_plane(normals: np.ndarray, rng) -> np.ndarray:
    """Unit directions ``(K, 3)`` uniform in the planes normal to ``normals (K, 3)``."""
    helper = np.where((np.abs(normals[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    e1 = np.cross(normals, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(normals, e1)
    t = rng.uniform(0, 2 * np.pi, len(normals))[:, None]
    return np.cos(t) * e1 + np.sin(t) * e2


def _cap(axis, spread_deg, count, rng) -> np.ndarray:
    """Directions ``(count, 3)`` uniform on the cap within ``spread_deg`` of ``axis``."""
    c = math.cos(math.radians(spread_deg))
    z = rng.uniform(c, 1.0, count)
    t = rng.uniform(0, 2 * np.pi, count)
    s = np.sqrt(np.clip(1 - z * z, 0, None))
    return np.stack([s * np.cos(t), s * np.sin(t), z], -1) @ _frame(axis).T


def _acg(frame, a, count, rng) -> np.ndarray:
    """Angular central Gaussian directions ``(count, 3)``: ``frame @ (g sqrt(a))``,
    normalised (a row of zeros, where every ``a`` is 0 but one, is that axis)."""
    g = rng.standard_normal((count, 3)) * np.sqrt(a)
    g /= np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
    return g @ frame.T


def long_axis(grid) -> np.ndarray:
    """The shape's longest principal axis ``(3,)``: of the grid's cells inside (every
    ``s``-th cell along each axis, at most about 64 a side)."""
    v = np.asarray(grid.values)
    s = max(1, max(v.shape) // 64)
    ijk = np.argwhere(v[::s, ::s, ::s] < 0).astype(float) * s
    if len(ijk) < 2:
        raise FiberfillError("orientation axis 'long': the shape has no inside on its grid")
    p = ijk - ijk.mean(axis=0)
    return np.linalg.eigh(p.T @ p)[1][:, 2]


def _normals(grid, points) -> np.ndarray:
    """Unit gradients ``(K, 3)`` of the signed distance at ``points`` (central differences
    of half a cell); z where the gradient vanishes."""
    e = 0.5 * float(grid.h)
    g = np.stack([grid.sample(points + e * d) - grid.sample(points - e * d)
                  for d in np.eye(3)], -1)  # fmt: skip
    n = np.linalg.norm(g, axis=1, keepdims=True)
    return np.where(n > 1e-12, g / np.maximum(n, 1e-300), [0.0, 0.0, 1.0])


@dataclass(frozen=True)
class DirectionField:
    """A direction per voxel: cell ``(i, j, k)`` of ``values (nx, ny, nz, 3)`` covers
    ``lo + (i, j, k) * (hi - lo) / n`` to the next corner; a point takes the cell that
    holds it (clamped to the box)."""

    values: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    source: str = ""

    @classmethod
    def load(cls, path, shape=None) -> DirectionField:
        """Read ``FILE.npy`` and its ``FILE.json`` of bounds (refusing what does not fit)."""
        from .._util import check_regular
        from .density import sidecar_bounds

        path = Path(path)
        what = f"orientation field {str(path)!r}"
        if path.suffix.lower() != ".npy":
            raise FiberfillError(f"{what} has suffix {path.suffix or '(none)'!r}; it must be "
                                 "a .npy of (nx, ny, nz, 3) directions")  # fmt: skip
        size = check_regular(path, "orientation field", MAX_FIELD_BYTES)
        bounds = sidecar_bounds(path, "orientation field sidecar")
        if bounds is None:
            raise FiberfillError(f"{what} needs {str(path.with_suffix('.json'))!r} beside it "
                                 'with "bounds": [[x0, y0, z0], [x1, y1, z1]]')  # fmt: skip
        try:
            v = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise FiberfillError(f"cannot read {what} ({size} bytes): {exc}") from None
        return cls.checked(v, *bounds, source=str(path), shape=shape)

    @classmethod
    def checked(cls, v, lo, hi, *, source="", shape=None) -> DirectionField:
        what = f"orientation field {source!r}"
        v = np.asarray(v)
        if v.ndim != 4 or v.shape[3] != 3 or min(v.shape[:3]) < 1:
            raise FiberfillError(f"{what} has shape {v.shape}; (nx, ny, nz, 3) is required")
        if not np.issubdtype(v.dtype, np.floating) and not np.issubdtype(v.dtype, np.integer):
            raise FiberfillError(f"{what} is {v.dtype}; real numbers are required")
        v = v.astype(np.float64)
        norm = np.linalg.norm(v, axis=3)
        if not np.isfinite(norm).all():
            raise FiberfillError(f"{what} holds NaN or infinite directions")
        if (norm <= 1e-12).any():
            raise FiberfillError(f"{what} holds {int((norm <= 1e-12).sum())} zero vectors; "
                                 "every voxel needs a direction")  # fmt: skip
        lo, hi = np.asarray(lo, float).ravel(), np.asarray(hi, float).ravel()
        if lo.shape != (3,) or hi.shape != (3,) or not np.isfinite([*lo, *hi]).all() \
                or (hi <= lo).any():  # fmt: skip
            raise FiberfillError(f"{what}: bounds must be two finite corners, each upper one "
                                 "above the lower")  # fmt: skip
        if shape is not None:
            s_lo, s_hi = (np.asarray(b, float) for b in shape.bounds)
            if (hi <= s_lo).any() or (lo >= s_hi).any():
                raise FiberfillError(f"{what} covers {lo.tolist()} to {hi.tolist()}, which "
                                     f"does not meet the shape's box {s_lo.tolist()} to "
                                     f"{s_hi.tolist()}")  # fmt: skip
        return cls(v / norm[..., None], lo, hi, source)

    def at(self, points) -> np.ndarray:
        n = np.array(self.values.shape[:3])
        ijk = np.floor((np.asarray(points, float) - self.lo) / (self.hi - self.lo) * n)
        ijk = np.clip(ijk, 0, n - 1).astype(np.int64)
        return self.values[ijk[:, 0], ijk[:, 1], ijk[:, 2]]


class Orienter:
    """The orientations of one fill's fiber kinds, resolved against its grid and shape:
    ``poses`` gives each fiber its rotation and the axis it keeps."""

    def __init__(self, orientations, grid, shape=None):
        self.grid = grid
        self.kinds = [None if o.isotropic else o for o in orientations]
        self.axes = {}
        self.fields = {}
        for k, o in enumerate(self.kinds):
            if o is None:
                continue
            if o.mode == "field":
                self.fields[k] = DirectionField.load(o.field, shape)
            elif o.axis == "long":
                self.axes[k] = long_axis(grid)
            else:
                self.axes[k] = np.asarray(o.axis, float)
        self._acg = {}

    @classmethod
    def of(cls, orientations, grid, shape=None) -> Orienter | None:
        """An Orienter, or None where every kind is isotropic (the paper's draw)."""
        orientations = [Orientation.parse(o) for o in orientations]
        if all(o.isotropic for o in orientations):
            return None
        return cls(orientations, grid, shape)

    def expected(self, k) -> np.ndarray | None:
        o = self.kinds[k]
        if o is None:
            return np.eye(3) / 3
        return expected_tensor(o, self.axes.get(k))

    def asked(self, kinds, lengths) -> np.ndarray | None:
        """The axis tensor ``(3, 3)`` the fibers of ``kinds (F,)`` and ``lengths (F,)`` were
        asked for: each kind's ``E[d d^T]`` weighed by its share of the length (None where
        a kind's depends on where its fibers are: ``field``, ``surface``)."""
        kinds, lengths = np.asarray(kinds), np.asarray(lengths, float)
        total, out = lengths.sum(), np.zeros((3, 3))
        for k in range(len(self.kinds)):
            share = lengths[kinds == k].sum() / total if total > 0 else 0.0
            if share == 0:
                continue
            e = self.expected(k)
            if e is None:
                return None
            out += share * e
        return out

    def draw(self, k, centers, rng) -> np.ndarray:
        """Unit directions ``(K, 3)`` of kind ``k``'s distribution, for fibers centred at
        ``centers (K, 3)``."""
        o, n = self.kinds[k], len(centers)
        if o.mode == "planar":
            return _in_plane(np.tile(self.axes[k], (n, 1)), rng)
        if o.mode == "axis":
            return _cap(self.axes[k], o.spread, n, rng)
        if o.mode == "field":
            return self.fields[k].at(centers)
        if o.mode == "surface":
            return _in_plane(_normals(self.grid, centers), rng)
        if k not in self._acg:
            if o.mode == "beta":
                self._acg[k] = (_frame(self.axes[k]), np.array([1.0, 1.0, 1.0 / o.beta**2]))
            else:
                lam, vec = np.linalg.eigh(np.asarray(o.tensor, float).reshape(3, 3))
                self._acg[k] = (vec, _acg_for(lam))
        return _acg(*self._acg[k], n, rng)

    def poses(self, axes, kinds, centers, rng) -> tuple[np.ndarray, np.ndarray]:
        """Rotations ``(K, 3, 3)`` for fibers whose axes are ``axes (K, 3)`` now, of kinds
        ``kinds (K,)``, centred at ``centers``; and the axis each then keeps ``(K, 3)``
        (zero rows for the isotropic kinds, which turn freely)."""
        from ..place import random_rotations

        kinds = np.asarray(kinds)
        rot = np.empty((len(kinds), 3, 3))
        spin = np.zeros((len(kinds), 3))
        for k, o in enumerate(self.kinds):
            w = np.flatnonzero(kinds == k)
            if not len(w):
                continue
            if o is None:
                rot[w] = random_rotations(len(w), rng)
                continue
            d = self.draw(k, centers[w], rng)
            rot[w] = aligning_rotations(axes[w], d, rng)
            spin[w] = np.einsum("kij,kj->ki", rot[w], axes[w])
        norm = np.linalg.norm(spin, axis=1, keepdims=True)
        spin = np.where(norm > 0, spin / np.maximum(norm, 1e-300), 0.0)
        return rot, spin


@dataclass
class Kept:
    """The orientation each fiber of a fill keeps: the ``orienter`` of its kinds, each
    fiber's kind ``(F,)`` and the axis it turns about ``spin (F, 3)`` (a zero row: an
    isotropic kind's fiber, which turns freely). ``spin`` changes in place as fibers are
    re-placed."""

    orienter: Orienter
    kinds: np.ndarray
    spin: np.ndarray

    def draw(self, which, centers, rng) -> tuple[np.ndarray, np.ndarray]:
        """Rotations ``(K, 3, 3)`` that re-pose the posed fibers ``which (K,)`` at
        ``centers``, with new axes from their kinds' distributions, and those axes."""
        return self.orienter.poses(self.spin[which], self.kinds[which], centers, rng)

    def subset(self, which) -> Kept:
        """The fibers ``which`` (a mask or indices) alone."""
        return Kept(self.orienter, self.kinds[which], self.spin[which])
