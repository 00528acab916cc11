"""The kernels of the flexible relaxation (``beyond/flex.py``): checked arguments in,
outputs allocated here, the compiled ``fiberfill._core.flex_*`` called with the GIL
released. ``tests/reference.py`` holds the plain energy (``flex_energy``) the tests
compare them with.
"""

from __future__ import annotations

import numpy as np

from .. import _core
from .._threads import threads
from .contact import _F64, _below, _hash, _index, _inplace, _offsets, _rows, _vec
from .fit import _grid_args


def _rods(radii, margins, values, origin, h, rest, seg_len, n, nf):
    """The rods' arguments of ``flex_step`` and ``flex_drop``, checked: ``radii``,
    ``margins``, the grid ``(values, origin, h)``, the rest ``(theta, psi, w)`` and
    ``seg_len``."""
    radii = _vec(radii, "radii", nf)
    if nf and radii.min() <= 0:
        raise ValueError("flexible fibers need radii > 0")
    rest = tuple(_vec(r, name, n) for r, name in zip(rest, ("theta", "psi", "w")))
    return (radii, _vec(margins, "margins", nf), _grid_args(values, origin, h), rest,
            _vec(seg_len, "seg_len", nf))  # fmt: skip


def flex_rest(points, offsets):
    """The rest angles of each fiber of ``points (V, 3)``: ``(theta, psi, w)``, each
    ``(V,)`` indexed by vertex: the bend at each inner vertex, the twist between the bends
    at j and j + 1 (at j), and the twist's weight ``(sin(theta_j) sin(theta_{j+1}))^2``; 0 at
    the vertices that have none."""
    points = _rows(points, "points")
    offsets, _, _ = _offsets(offsets, points.shape[0])
    n = points.shape[0]
    theta, psi, w = np.empty(n), np.empty(n), np.empty(n)
    _core.flex_rest(points, offsets, theta, psi, w, threads())
    return theta, psi, w


def flex_energy(points, offsets, rest, k_bend, k_twist, k_limit=0.0, allowance=np.pi):
    """Each fiber's elastic energy ``(F,)`` against ``rest`` (``flex_rest``'s output) and its
    gradient ``(V, 3)``: ``k_bend sum (theta - rest)^2 + k_twist sum w wrap(psi - rest)^2``
    ``+ k_limit sum max(0, |theta - rest| - allowance)^2`` (``allowance`` in radians)."""
    points = _rows(points, "points")
    offsets, nf, _ = _offsets(offsets, points.shape[0])
    theta, psi, w = (_vec(r, name, points.shape[0]) for r, name in zip(rest, ("theta", "psi", "w")))
    energy = np.empty(nf)
    grad = np.empty_like(points)
    _core.flex_energy(points, offsets, theta, psi, w, float(k_bend), float(k_twist),
                      float(k_limit), float(allowance), energy, grad, threads())  # fmt: skip
    return energy, grad


def flex_step(points, prev, out, offsets, which, mids, start, seg, fib, dat, lo, cell, dims,
              pad, radii, gap, extra, contacts, margins, values, origin, h, rest, seg_len,
              k_bend, k_twist, k_limit, allowance, gravity, eta, contact_w, fall_w, beta,
              sweeps, project=True):  # fmt: skip
    """One step of the fibers ``which`` (Jacobi: each reads the snapshot ``points`` and
    writes only its own vertices of ``out``; the others' rows of ``out`` are left as they
    are): the heavy-ball step ``beta (x - prev) - eta[f] grad``
    of the elastic energy against ``rest`` (with the barrier ``k_limit[f]`` on a bend beyond
    ``rest +- allowance``, radians), the contacts with the other fibers of the
    snapshot's hash (where ``contacts``: ``contact_w[f] (depth / r)^2`` a pair of segments
    closer than
    ``r_f + r_g + gap + extra``, the extra clearance aimed at so that the contacts open for
    good; the depth reported is beyond ``r_f + r_g + gap``) and gravity (``fall_w[f]
    gravity (3,)`` over the radius, a vertex), at most
    half a radius a vertex; then, by turns, with ``project`` each bend turned back within
    ``rest +- allowance`` (none at ``allowance >= pi``), the segments kept at ``seg_len[f]``
    (``sweeps`` sweeps) and the vertices inside by ``margins[f]``. ``k_limit (F,)``: each
    fiber's barrier stiffness. Returns ``(energy, depth,
    protrusion, moved, strain, excess)``, each ``(len(which),)``: the elastic energy before
    the step, the deepest contact, the largest ``sdf + margin`` after it, the largest move of
    a vertex, the largest ``abs(segment length / seg_len - 1)`` and the largest bend beyond
    the allowance (radians; 0 within it, or at ``allowance >= pi``)."""
    points = _rows(points, "points")
    n = points.shape[0]
    prev = _rows(prev, "prev", n)
    _inplace(out, "out", _F64, (n, 3))
    if np.may_share_memory(out, points) or np.may_share_memory(out, prev):
        raise ValueError("out must not share memory with points or prev")
    offsets, nf, _ = _offsets(offsets, n)
    which = _index(which, "which")
    _below(which, nf, "which", "fibers")
    mids = _rows(mids, "mids", n)
    hsh = _hash(start, seg, fib, dat, lo, cell, dims, pad, n, nf)
    radii, margins, (values, origin, h), (theta, psi, w), seg_len = _rods(
        radii, margins, values, origin, h, rest, seg_len, n, nf
    )
    gravity = _vec(gravity, "gravity", 3)
    eta = _vec(eta, "eta", nf)
    contact_w = _vec(contact_w, "contact_w", nf)
    k_limit = _vec(k_limit, "k_limit", nf)
    fall_w = _vec(fall_w, "fall_w", nf)
    outs = [np.empty(which.shape[0]) for _ in range(6)]
    _core.flex_step(points, prev, out, offsets, which, mids, *hsh, radii, float(gap), float(extra),
                    bool(contacts),
                    margins, values, origin, h, theta, psi, w, seg_len, float(k_bend),
                    float(k_twist), k_limit, float(allowance), gravity, eta, contact_w, fall_w,
                    float(beta),
                    int(sweeps), bool(project), *outs,
                    threads())  # fmt: skip
    return tuple(outs)


def flex_drop(points, offsets, order, radii, gap, extra, margins, values, origin, h, rest,
              seg_len, k_bend, k_twist, allowance, up, weight, eta, still, beta, friction, flat,
              most, lo, cell, dims, first=0, last=None, state=None, fall=True):  # fmt: skip
    """The lay-down (``drop_kernels.cpp``): the fibers of ``points (V, 3)`` dropped one at a
    time in ``order`` onto the wall and those dropped before them: each (with ``flat``
    first turned about its centroid so that its ends lie level, and moved up or across
    until it fits inside, where it does) rises along ``up`` out of the pile to the first
    place clear of it (where the wall stops it first it finds no room: a depth > 0), falls
    rigid until it would touch the wall or the pile, then
    bends over what it met by heavy-ball steps (``eta[f]``, ``beta``) of its elastic energy
    against ``rest`` and gravity (``weight`` over the radius, a vertex), each followed by
    rounds of projections (bends within ``rest +- allowance``, radians; lengths
    ``seg_len[f]``; clear of the pile by ``gap + extra``; inside by ``margins[f]``; Coulomb
    friction ``friction`` where the wall or the pile pushed a vertex back), until no
    vertex moves more than ``still[f]`` for ten steps in a row or ``most`` steps. The pile's
    segments are hashed in cells of ``cell`` from ``lo`` (``dims (3,)`` cells). Returns
    ``(points, steps, depth, protrusion, strain, excess)``: the fibers as they lie (those
    not in ``order`` as they came) and, per fiber, its steps, its deepest contact with the
    pile (beyond ``r_f + r_g + gap``), the largest ``sdf + margin``, the largest stretch and
    the largest bend beyond the allowance (radians). In parts: ``order[first:last]`` alone,
    ``points`` and ``state`` (the per-fiber outputs) those of the call that laid down
    ``order[:first]`` (the same result as in one call). Without ``fall`` a fiber is not laid
    flat, raised, dropped or lifted: it bends out of the pile where it is (an insertion)."""
    points = _rows(points, "points")
    n = points.shape[0]
    offsets, nf, _ = _offsets(offsets, n)
    order = _index(order, "order")
    _below(order, nf, "order", "fibers")
    if len(np.unique(order)) != len(order):
        raise ValueError("order must not name a fiber twice")
    radii, margins, (values, origin, h), (theta, psi, w), seg_len = _rods(
        radii, margins, values, origin, h, rest, seg_len, n, nf
    )
    up = _vec(up, "up", 3)
    eta, still = _vec(eta, "eta", nf), _vec(still, "still", nf)
    lo = _vec(lo, "lo", 3)
    dims = np.ascontiguousarray(dims, np.int64)
    if dims.shape != (3,) or dims.min() < 1 or not (cell > 0 and np.isfinite(cell)):
        raise ValueError("the pile's hash needs 3 dims >= 1 and a cell > 0")
    last = len(order) if last is None else int(last)
    if not 0 <= first <= last <= len(order):
        raise ValueError(f"first {first} and last {last} must be within order's {len(order)}")
    out = points.copy()
    if state is None:
        steps, outs = np.zeros(nf, np.int64), [np.zeros(nf) for _ in range(4)]
    else:
        steps, *outs = state
        if len(outs) != 4:
            raise ValueError("state must be an earlier call's (steps, depth, protrusion, "
                             "strain, excess)")  # fmt: skip
        _inplace(steps, "state's steps", np.int64, (nf,))
        outs = [_inplace(o, "state", _F64, (nf,)) for o in outs]
    _core.flex_drop(points, out, offsets, order, radii, float(gap), float(extra), margins,
                    values, origin, h, theta, psi, w, seg_len, float(k_bend), float(k_twist),
                    float(allowance), up, float(weight), eta, still, float(beta),
                    float(friction), bool(flat), bool(fall), int(most), lo,
                    float(cell), dims, int(first), last, steps, *outs)  # fmt: skip
    return (out, steps, *outs)
