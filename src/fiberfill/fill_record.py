"""What a fill records beside its fibers: its measures and the settings it was asked for
(``pipeline.fill`` calls these last)."""

from __future__ import annotations

import contextvars
import logging
import time

import numpy as np

from .beyond.count import fill_fraction_note, fraction_tolerance
from .measure import fit_measures

__all__ = ["LATER", "fill_measures", "fill_params"]

log = logging.getLogger("fiberfill.pipeline")

#: Set by ``staged.fill_staged``: a list that takes the fill's fit measures as a callable
#: instead of their values, so that they can be read after the fibers are shown.
LATER: contextvars.ContextVar[list | None] = contextvars.ContextVar("fiberfill_later", default=None)


def fill_measures(shape, fibers, grid, volume, kinds, result, t1, contact, gen, *,
                   fill_fraction, density, measures, flexed=None) -> dict:  # fmt: skip
    """A fill's measures: counts, timings, the volume fraction and the fit measures (SPEC
    §7) at ``measures``' level, read with ``gen`` (after the fit and contact pass drew)."""
    fiber_volumes = fibers.lengths * np.pi * fibers.radii**2
    out = {
        "fibers": int(len(fibers.counts)),
        "vertices": int(fibers.counts.sum()),
        "grid_seconds": float(grid.build_seconds),
        "grid_cached": bool(grid.info.get("cached", False)),
        "grid_shape": list(grid.values.shape),
        "t1": t1,
        "t2": result.seconds / max(1, result.rounds),
        "I": result.rounds,
        "fit_seconds": result.seconds,
        "replace_seconds": result.replace_seconds,
        "replaced": result.replaced,
        "dropped": int((~result.keep).sum()),
        "adjusted": int((result.moves > 0).sum()),
        "grid_vertex_containment_before": result.inside_before,
        "fill_seconds": t1 + result.seconds + result.replace_seconds,
        "volume_fraction": float(np.sum(fiber_volumes) / volume),
    }
    if flexed is not None:
        out.update(flexed.measures())
        out["fill_seconds"] += flexed.seconds
    if contact is not None:
        out.update(contact.measures())
        out["fill_seconds"] += contact.seconds
    if fill_fraction is not None:
        out["fill_fraction_target"] = float(fill_fraction)
        out["fill_fraction_short"] = bool(
            out["volume_fraction"]
            < float(fill_fraction) - fraction_tolerance(kinds, volume, fiber_volumes)
        )
        if out["fill_fraction_short"]:
            log.warning("fill fraction %.4g not reached %s", fill_fraction,
                        fill_fraction_note(out), extra={"in_result": True})  # fmt: skip
    if density is not None:
        out["density_target"] = float(density)
    if measures != "none":

        def measure() -> dict:  # the same generator, in the same state, now or later
            t_m = time.perf_counter()
            got = fit_measures(shape, fibers.points, fibers.counts, fibers.lengths, rng=gen,
                               level=measures, grid=grid)  # fmt: skip
            got["measure_seconds"] = time.perf_counter() - t_m
            return got

        later = LATER.get()
        if later is None:
            out.update(measure())
        else:
            later.append(measure)
    return out


def fill_params(shape, count, kinds, fit_params, grid, seed, contact_params, fill_fraction,
                 density, fuzz, density_field) -> dict:  # fmt: skip
    """What a fill was asked for, as saved with the aggregate (enough to fill it again)."""
    params = {
        "shape": shape.describe(),
        "count": count,
        "kinds": [k.as_dict() for k in kinds],
        "fit": fit_params.as_dict(),
        "resolution": grid.info.get("resolution"),
        "grid_method": grid.method,
        "seed": seed,
    }
    if contact_params is not None:
        params["contact"] = contact_params.as_dict()
    if fill_fraction is not None:
        params["fill_fraction"] = float(fill_fraction)
    if density is not None:
        params["density"] = float(density)
    if fuzz is not None:
        params["fuzz"] = {"share": fuzz[0], "depth": fuzz[1]}
    if density_field is not None:
        params["density_field"] = density_field.as_dict()
    return params
