"""``pipeline.fill``'s flexible step (beyond the paper: ``--flex``, ``--settle``;
docs/flex.md): ``flex.relax`` on the fitted fibers, then what becomes of those that still
stick out or found no room."""

from __future__ import annotations

import logging

import numpy as np

from ..aggregate import fiber_offsets, vertex_index
from .contact_pass import Pass, re_place
from .flex import _one_by_one, relax
from .lay_down import ROUNDS

__all__ = ["flex_fibers"]

log = logging.getLogger(__name__)


def flex_fibers(fibers, grid, params, margins, contacts, gap, fit_params, rng, bounds, density,
                progress=None):  # fmt: skip
    """``relax`` the fitted fibers (with contacts, inserting them one at a time where
    ``params.insert``, those that find no room given new poses by ``_re_placer``), then the
    misfit policy on those that still stick out (``drop``: removed; ``replace``: re-placed by
    the rigid fit, bent as they are). Laid down or inserted, a fiber that sticks out or
    found no room is removed (unless ``keep``): a pile keeps its place, and an insertion has
    tried new poses already. Returns ``(FlexResult, keep (F,) bool, points)``, the points of
    the fibers kept."""
    from ..fit import fit

    again = None
    if contacts:
        again = _re_placer(fibers, grid, margins, gap, fit_params, rng, bounds, density)
    r = relax(fibers.points, fibers.counts, fibers.radii, grid, margins, params,
              contacts=contacts, gap=gap, re_place=again,
              progress=None if progress is None else (lambda f: progress("flex", f)))  # fmt: skip
    points, counts = r.points, fibers.counts
    offsets = fiber_offsets(counts)
    worst = grid.fiber_worst(points, offsets, margins)[0]
    out = worst > 1e-6 * fibers.radii
    keep = np.ones(len(counts), bool)
    one_by_one = _one_by_one(params, contacts, again)
    if one_by_one and fit_params.misfit != "keep":
        keep = ~out & ~r.unplaced & ~r.reverted_fibers
        dropped = int((~keep).sum())
        if dropped and one_by_one == "drop":
            log.warning("settle: %d of %d fibers found no room in the pile and were dropped "
                        "(it reached the top of the shape, or they were squeezed in); ask for "
                        "fewer to keep them all", dropped, len(counts))  # fmt: skip
        elif dropped:
            log.warning("flex: %d of %d fibers found no room in the pack after %d new poses "
                        "each and were dropped; ask for less to keep them all", dropped,
                        len(counts), ROUNDS)  # fmt: skip
    elif out.any() and fit_params.misfit == "drop":
        keep = ~out
    elif out.any() and fit_params.misfit == "replace":
        bad = np.flatnonzero(out)
        rows = vertex_index(offsets, counts, bad)
        fitted = fit(points[rows], counts[bad], fibers.lengths[bad], grid, fit_params, rng=rng,
                     margins=margins[bad], bounds=bounds, density=density)  # fmt: skip
        points[rows] = fitted.points
    r.dropped = int((~keep).sum())
    log.info("flex: %d of %d fibers still stick out (%s)", int(out.sum()), len(counts),
             fit_params.misfit)  # fmt: skip
    return r, keep, points[np.repeat(keep, counts)]


def _re_placer(fibers, grid, margins, gap, fit_params, rng, bounds, density):
    """``again(bad, points)``: new poses, in place, for the fibers ``bad`` of ``points``, as
    the contact pass gives stuck fibers (``contact_pass.re_place``: the best of a few random
    poses, rigid, fitted to the shape, overlapping the others least; with the fibers'
    orientations kept)."""
    steps, rots, _ = fit_params.per_fiber(fibers.lengths, fibers.counts, fibers.radii)
    orient, (lo, hi) = fibers.orient, bounds

    def again(bad, points):
        run = Pass(points, fibers.counts, fibers.radii, margins, steps, rots, gap, 1, grid,
                   None if orient is None else orient.spin)  # fmt: skip
        must_fit = np.ones(len(fibers.counts), bool)
        re_place(points, bad, run, fibers.lengths, grid, fit_params, lo, hi, rng, must_fit,
                 density, orient)  # fmt: skip

    return again
