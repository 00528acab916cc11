"""Size distributions of fiber lengths and radii (beyond the paper, which uses one length).

One class, :class:`Sizes`, draws both (``crimp.Lengths`` is its name for lengths):

- ``constant`` ``a``;
- ``uniform`` between ``a`` and ``b``;
- ``lognormal``: median ``a``, log-space standard deviation ``b``, clipped to
  ``[lo, hi]`` (``hi`` defaults to the 4-sigma point ``a exp(4 b)``);
- ``normal``: mean ``a``, standard deviation ``b``, clipped to ``a ± 4 b`` (and to
  ``[lo, hi]`` when given); refused when ``a - 4 b <= 0``, which would allow sizes <= 0;
- ``table``: the ``values`` drawn with probability proportional to their ``weights``.

Text forms (the command line, batch jobs, recipes, the API): a number,
``uniform:MIN:MAX``, ``lognormal:MEDIAN:SIGMA``, ``normal:MEAN:SD`` and ``table:FILE.csv``
(lines ``value,weight``, or ``value`` alone for weight 1). See docs/materials.md, "Size
distributions", for the formulas and :func:`ks_distance` for how a drawn set is compared
with its distribution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ._util import FiberfillError, check_regular

__all__ = ["Sizes", "ks_distance", "read_table", "FORMS", "MAX_SIGMA", "MAX_TABLE_BYTES"]

#: The widest log-normal spread: beyond it exp(sigma^2 / 2) overflows for nothing.
MAX_SIGMA = 10.0
#: Normal and log-normal sizes are clipped this many standard deviations from the centre.
CLIP_SIGMAS = 4.0
#: The largest table file read (bytes).
MAX_TABLE_BYTES = 1 << 20
#: The text forms, as the errors and the help name them.
FORMS = "a number, uniform:MIN:MAX, lognormal:MEDIAN:SIGMA, normal:MEAN:SD or table:FILE.csv"
_KINDS = ("constant", "uniform", "lognormal", "normal", "table")


def _finite(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class Sizes:
    """A distribution of fiber sizes (lengths or radii), in shape units.

    ``kind`` is ``"constant"`` (``a``), ``"uniform"`` (between ``a`` and ``b``),
    ``"lognormal"`` (median ``a``, log-space standard deviation ``b``), ``"normal"``
    (mean ``a``, standard deviation ``b``; clipped at ``a ± 4 b``) or ``"table"``
    (``values`` with probabilities proportional to ``weights``). ``lo`` and ``hi`` clip
    the log-normal and the normal. ``what`` names the size in errors. Real staple fibers
    have roughly log-normal lengths.

    Examples
    --------
    >>> Sizes.of("normal:10:1").max
    14.0
    >>> Sizes.of((5, 15)).mean
    10.0
    """

    kind: str = "constant"
    a: float = 10.0
    b: float = 0.0
    lo: float | None = None
    hi: float | None = None
    values: tuple[float, ...] = ()
    weights: tuple[float, ...] = ()
    what: str = field(default="fiber length", compare=False, repr=False)

    def __post_init__(self):
        w = self.what
        if self.kind not in _KINDS:
            raise FiberfillError(
                f"{w} distribution {self.kind!r} is unknown; use constant, uniform, lognormal, "
                "normal or table"
            )
        if self.kind == "table":
            self._check_table()
            return
        names = {"constant": ("value", "value"), "uniform": ("min", "max"),
                 "lognormal": ("median", "sigma"), "normal": ("mean", "SD")}[self.kind]  # fmt: skip
        for key, name in zip(("a", "b"), names, strict=True):
            v = getattr(self, key)
            if not _finite(v):
                raise FiberfillError(f"{w} {name} is {v!r}; it must be a finite number")
        # A constant radius of 0 is a line (nothing to export as a tube); lengths are > 0.
        zero_ok = self.kind == "constant" and self.what == "fiber radius"
        if self.kind == "uniform" and not (0 < self.a <= self.b):
            raise FiberfillError(f"{w} range is [{self.a}, {self.b}]; it needs 0 < min <= max")
        if self.a < 0 or (self.a == 0 and not zero_ok):
            raise FiberfillError(f"{w} is {self.a}; it must be {'>=' if zero_ok else '>'} 0")
        if self.kind == "lognormal" and not 0 <= self.b <= MAX_SIGMA:
            raise FiberfillError(
                f"lognormal {w} sigma is {self.b}; it must be in [0, {MAX_SIGMA:g}]"
            )
        if self.kind == "normal" and not (self.b >= 0 and self.a - CLIP_SIGMAS * self.b > 0):
            raise FiberfillError(
                f"normal {w} has mean {self.a:g} and SD {self.b:g}; it needs SD >= 0 and "
                f"mean - 4 SD > 0 (clipped at 4 SD, it would make {w}s <= 0)"
            )
        for key in ("lo", "hi"):
            v = getattr(self, key)
            if v is not None and not _finite(v):
                raise FiberfillError(f"{w} clip {key} is {v!r}; it must be a finite number")
        if self.lo is not None and self.hi is not None and not (0 < self.lo <= self.hi):
            raise FiberfillError(f"{w} clip range is [{self.lo}, {self.hi}]; it needs 0 < lo <= hi")
        if self.kind == "normal" and self.min > self.max:
            raise FiberfillError(
                f"normal {w} clipped to [{self.min:g}, {self.max:g}] (4 SD and min, max) holds "
                "no size; it needs min <= max"
            )

    def _check_table(self):
        w = self.what
        values = tuple(float(v) for v in self.values)
        weights = tuple(float(v) for v in self.weights)
        if not values or len(values) != len(weights):
            raise FiberfillError(
                f"{w} table has {len(values)} values and {len(weights)} weights; it needs at "
                "least one value, each with its weight"
            )
        bad = [v for v in values if not (math.isfinite(v) and v > 0)]
        if bad:
            raise FiberfillError(f"{w} table has value {bad[0]!r}; values must be finite and > 0")
        bad = [v for v in weights if not (math.isfinite(v) and v >= 0)]
        if bad:
            raise FiberfillError(f"{w} table has weight {bad[0]!r}; weights must be finite, >= 0")
        if not sum(weights) > 0:
            raise FiberfillError(f"{w} table's weights are all 0; at least one must be > 0")
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "weights", weights)

    @classmethod
    def of(cls, value, what: str = "fiber length") -> Sizes:
        """Coerce a number (constant), a ``(min, max)`` pair (uniform), a text form
        (:data:`FORMS`) or a Sizes."""
        if isinstance(value, Sizes):
            return value
        if isinstance(value, int | float | np.floating | np.integer) and not isinstance(
            value, bool
        ):
            return cls("constant", float(value), what=what)
        if isinstance(value, str):
            return cls.parse(value, what)
        try:
            lo, hi = (float(v) for v in value)
        except (TypeError, ValueError):
            raise FiberfillError(
                f"{what} is {value!r}; give a number, a (min, max) pair, {FORMS.split(', ', 1)[1]}"
            ) from None
        return cls("constant", lo, what=what) if lo == hi else cls("uniform", lo, hi, what=what)

    @classmethod
    def parse(cls, text: str, what: str = "fiber length") -> Sizes:
        """A text form: ``10``, ``uniform:5:15``, ``lognormal:10:0.3``, ``normal:10:1`` or
        ``table:FILE.csv`` (the file is read now)."""
        name, _, rest = text.strip().partition(":")
        name = name.strip().lower()
        if not rest:
            try:
                return cls("constant", float(text), what=what)
            except ValueError:
                raise FiberfillError(f"{what} {text!r} is not a size; give {FORMS}") from None
        if name == "table":
            values, weights = read_table(rest, what)
            return cls("table", values=values, weights=weights, what=what)
        if name not in ("uniform", "lognormal", "normal"):
            raise FiberfillError(f"{what} {text!r} has an unknown distribution; give {FORMS}")
        parts = rest.split(":")
        try:
            a, b = (float(p) for p in parts)
        except ValueError:
            names = {"uniform": "MIN:MAX", "lognormal": "MEDIAN:SIGMA", "normal": "MEAN:SD"}
            raise FiberfillError(
                f"{what} {text!r} needs two numbers: {name}:{names[name]}"
            ) from None
        return cls(name, a, b, what=what)

    @classmethod
    def from_dict(cls, d: dict, what: str = "fiber length") -> Sizes:
        """The distribution ``as_dict`` wrote (an aggregate's ``params``)."""
        keys = ("kind", "a", "b", "lo", "hi", "values", "weights")
        kw = {k: d[k] for k in keys if d.get(k) is not None}
        for k in ("values", "weights"):
            if k in kw:
                kw[k] = tuple(kw[k])
        return cls(**kw, what=what)

    @property
    def _clip_hi(self) -> float:
        if self.kind == "lognormal":
            return self.a * math.exp(CLIP_SIGMAS * self.b)
        return self.a + CLIP_SIGMAS * self.b

    @property
    def max(self) -> float:
        """The largest size this distribution can produce (a bound used for padding)."""
        if self.kind == "constant":
            return self.a
        if self.kind == "uniform":
            return self.b
        if self.kind == "table":
            return max(v for v, w in zip(self.values, self.weights, strict=True) if w > 0)
        if self.hi is not None:
            return self.hi if self.kind == "lognormal" else min(self.hi, self._clip_hi)
        return self._clip_hi  # 4 sigma: beyond it, sizes are clipped

    @property
    def min(self) -> float:
        """The smallest size it produces (a log-normal without ``lo``: its 4-sigma point,
        below which a share of 3e-5 lies)."""
        if self.kind in ("constant", "uniform"):
            return self.a
        if self.kind == "table":
            return min(v for v, w in zip(self.values, self.weights, strict=True) if w > 0)
        if self.kind == "lognormal":
            return self.lo if self.lo is not None else self.a * math.exp(-CLIP_SIGMAS * self.b)
        return max(self.lo or 0.0, self.a - CLIP_SIGMAS * self.b)

    def _table_p(self) -> np.ndarray:
        w = np.asarray(self.weights, float)
        return w / w.sum()

    @property
    def mean(self) -> float:
        """The expected size, clips included; a log-normal's as unclipped,
        ``a exp(b^2 / 2)`` (what the count of ``--fill`` has always used for lengths)."""
        if self.kind == "constant":
            return self.a
        if self.kind == "uniform":
            return 0.5 * (self.a + self.b)
        if self.kind == "table":
            return float(self._table_p() @ np.asarray(self.values))
        if self.kind == "normal":
            return self._clipped_moment(1)
        return self.a * math.exp(0.5 * self.b**2)

    @property
    def mean_square(self) -> float:
        """The expected square of the size, ``E[x^2]``, clips included (a tube's
        cross-section is ``pi E[r^2]``)."""
        if self.kind == "constant":
            return self.a**2
        if self.kind == "uniform":
            return (self.a**2 + self.a * self.b + self.b**2) / 3.0
        if self.kind == "table":
            return float(self._table_p() @ np.square(self.values))
        return self._clipped_moment(2)

    def _clipped_moment(self, k: int) -> float:
        """``E[x^k]`` (k = 1, 2) of a normal or log-normal clipped to ``[min, max]``: the
        clips' atoms ``lo^k F(lo) + hi^k (1 - F(hi))`` plus the partial moment between."""
        if self.b == 0:
            return self.a**k
        lo = self.min if self.kind == "normal" else (self.lo or 0.0)
        hi = self.max
        if self.kind == "lognormal":
            m, s = math.log(self.a), self.b
            al = (math.log(lo) - m) / s if lo > 0 else -math.inf
            be = (math.log(hi) - m) / s
            inner = math.exp(k * m + 0.5 * (k * s) ** 2) * (_phi(be - k * s) - _phi(al - k * s))
        else:
            mu, s = self.a, self.b
            al, be = (lo - mu) / s, (hi - mu) / s
            dens_a, dens_b = _density(al), _density(be)
            mass = _phi(be) - _phi(al)
            if k == 1:
                inner = mu * mass + s * (dens_a - dens_b)
            else:
                inner = mu**2 * mass + 2 * mu * s * (dens_a - dens_b)
                inner += s**2 * (mass + al * dens_a - be * dens_b)
        return lo**k * _phi(al) + inner + hi**k * (1.0 - _phi(be))

    def sample(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """Draw ``count`` sizes, shape ``(count,)``; a constant draws no random number."""
        if self.kind == "constant":
            return np.full(count, self.a)
        if self.kind == "uniform":
            return rng.uniform(self.a, self.b, count)
        if self.kind == "table":
            return np.asarray(self.values)[rng.choice(len(self.values), count, p=self._table_p())]
        if self.kind == "normal":
            sizes = self.a + self.b * rng.standard_normal(count)
            return np.clip(sizes, self.min, self.max)
        sizes = self.a * np.exp(self.b * rng.standard_normal(count))
        return np.clip(sizes, self.lo or 0.0, self.max)

    def cdf(self, x, *, left: bool = False) -> np.ndarray:
        """``F(x) = P(size <= x)`` of the sizes drawn, clips included (``left``: the
        limit from the left, ``P(size < x)``); ``x`` any shape."""
        from scipy.special import ndtr

        x = np.asarray(x, float)
        below = np.less if left else np.less_equal
        if self.kind == "constant":
            return below(self.a, x).astype(float)
        if self.kind == "table":
            order = np.argsort(self.values, kind="stable")
            v, cum = np.asarray(self.values)[order], np.cumsum(self._table_p()[order])
            n = np.searchsorted(v, x, side="left" if left else "right")  # values counted
            return np.where(n > 0, cum[np.maximum(n - 1, 0)], 0.0)
        if self.kind == "uniform" and self.b > self.a:
            return np.clip((x - self.a) / (self.b - self.a), 0.0, 1.0)
        if self.kind == "uniform":  # MIN = MAX: every size is MIN
            return below(self.a, x).astype(float)
        lo = self.min if self.kind == "normal" else (self.lo or 0.0)
        hi = self.max
        if self.kind == "normal":
            inner = ndtr((x - self.a) / self.b) if self.b > 0 else (x >= self.a) * 1.0
        else:
            with np.errstate(divide="ignore"):
                z = np.log(np.maximum(x, 0.0) / self.a)
            inner = ndtr(z / self.b) if self.b > 0 else (z >= 0) * 1.0
        out = np.where(x <= lo if left else x < lo, 0.0, inner)
        # The clip's atoms: everything below lo sits at lo, everything above hi at hi.
        return np.where(below(hi, x), 1.0, out)

    def scaled(self, factor: float) -> Sizes:
        """The same distribution of sizes multiplied by ``factor`` (> 0): a log-normal's
        ``b`` is a log-space spread, so scale-free; everything else is a size."""

        def times(v):
            return None if v is None else v * factor

        if self.kind == "table":
            return replace(self, values=tuple(v * factor for v in self.values))
        b = self.b if self.kind == "lognormal" else self.b * factor
        return replace(self, a=self.a * factor, b=b, lo=times(self.lo), hi=times(self.hi))

    @property
    def text(self) -> str | None:
        """The text form (:data:`FORMS`) that makes this distribution again; None where
        there is none (a clip, a table: ``as_dict`` records those)."""
        if self.kind == "table" or self.lo is not None or self.hi is not None:
            return None
        if self.kind == "constant":
            return f"{self.a!r}"
        return f"{self.kind}:{self.a!r}:{self.b!r}"

    def __str__(self) -> str:
        return self.text or f"{self.kind} distribution"

    def as_dict(self) -> dict:
        if self.kind == "table":
            return {"kind": "table", "values": list(self.values), "weights": list(self.weights)}
        return {"kind": self.kind, "a": self.a, "b": self.b, "lo": self.lo, "hi": self.hi}


def _phi(z: float) -> float:
    """The standard normal CDF."""
    return 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))


def _density(z: float) -> float:
    """The standard normal density (0 at an infinite ``z``)."""
    return math.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi) if math.isfinite(z) else 0.0


def read_table(path: str | Path, what: str = "fiber length") -> tuple[tuple, tuple]:
    """``(values, weights)`` of a table file: one ``value,weight`` (or ``value``: weight 1)
    a line; blank lines, ``#`` comments and a first line of column names are skipped.
    At most :data:`MAX_TABLE_BYTES`. Errors name the file and the line."""
    label = f"{what} table"
    check_regular(path, label, MAX_TABLE_BYTES)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise FiberfillError(f"cannot read {label} {str(path)!r}: {exc}") from None
    values, weights = [], []
    first = True
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        cells = [c.strip() for c in line.split(",")]
        try:
            row = [float(c) for c in cells]
        except ValueError:
            row = None
        if row is None and first and len(cells) <= 2 and not any(_numeric(c) for c in cells):
            first = False  # column names
            continue
        first = False
        if row is None or len(row) not in (1, 2):
            raise FiberfillError(
                f"{label} {str(path)!r}, line {n}: {line!r}; each line is value,weight"
            )
        values.append(row[0])
        weights.append(row[1] if len(row) == 2 else 1.0)
    if not values:
        raise FiberfillError(f"{label} {str(path)!r} has no rows; give lines of value,weight")
    for n, (v, w) in enumerate(zip(values, weights, strict=True)):
        if not (math.isfinite(v) and v > 0) or not (math.isfinite(w) and w >= 0):
            raise FiberfillError(
                f"{label} {str(path)!r}: row {n + 1} is {v!r},{w!r}; values must be finite and "
                "> 0, weights finite and >= 0"
            )
    if not sum(weights) > 0:
        raise FiberfillError(f"{label} {str(path)!r}: the weights are all 0; one must be > 0")
    return tuple(values), tuple(weights)


def _numeric(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def ks_distance(sample, dist: Sizes) -> float:
    """The Kolmogorov–Smirnov distance ``sup_x |F_emp(x) - F(x)|`` of the sizes ``sample``
    ``(n,)`` from ``dist``, exact for distributions with atoms (a constant, a table, the
    clips): 0 for a constant when every size equals it.

    Examples
    --------
    >>> ks_distance([10.0, 10.0], Sizes.of(10.0))
    0.0
    """
    x = np.asarray(sample, float).ravel()
    if len(x) == 0:
        raise FiberfillError("no sizes to compare with their distribution")
    u, counts = np.unique(x, return_counts=True)
    emp = np.cumsum(counts) / len(x)  # F_emp on [u_j, u_(j+1))
    at = dist.cdf(u)
    before = dist.cdf(u, left=True)  # F just below u_j
    prev = np.concatenate([[0.0], emp[:-1]])
    d = max(np.abs(emp - at).max(), np.abs(prev - before).max(), 1.0 - at[-1])
    return float(d)
