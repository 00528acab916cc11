"""The fibers' materials in a look: groups of fibers by colour or melanin, each with its
hair BSDF (Chiang et al. 2016) blended with a share of diffuse reflection."""

from __future__ import annotations

import numpy as np

from ..aggregate import Aggregate
from ..io import mitsuba as mitsuba_io

__all__ = ["fiber_colors", "fiber_materials", "mean_albedo"]

_vec = mitsuba_io._vec  # one number format in every scene


def _hair_xml(color=None, melanin=None, matte: float = 0.0) -> str:
    """A hair BSDF coloured by linear RGB ``color`` or by ``melanin`` (eu, pheo), blended
    with a share ``matte`` of diffuse reflection in ``color``."""
    if melanin is not None:
        eu, pheo = melanin
        absorb = (
            f'<float name="eumelanin" value="{eu:.6g}"/>'
            f'<float name="pheomelanin" value="{pheo:.6g}"/>'
        )
    else:
        s = _vec(mitsuba_io._hair_sigma_a(color))
        absorb = f'<rgb name="sigma_a" value="{s}"/>'
    hair = (
        f'<bsdf type="hair">{absorb}'
        '<float name="longitudinal_roughness" value="0.3"/>'
        '<float name="azimuthal_roughness" value="0.35"/></bsdf>'
    )
    if matte <= 0 or color is None:
        return hair
    # Textile fibers are rough ribbons, not glossy hair: part of the light comes back
    # diffusely from the surface, in the fiber's colour.
    return (
        f'<bsdf type="blendbsdf"><float name="weight" value="{matte:.4g}"/>{hair}'
        f'<bsdf type="diffuse"><rgb name="reflectance" value="{_vec(color)}"/></bsdf></bsdf>'
    )


def _kind_melanin(kind: dict):
    """``(eumelanin, pheomelanin)`` from a recipe kind's dict, or None when it has none."""
    m = kind.get("melanin")
    if m is None and ("eumelanin" in kind or "pheomelanin" in kind):
        m = (kind.get("eumelanin", 0.0), kind.get("pheomelanin", 0.0))
    if m is None:
        return None
    m = np.atleast_1d(np.asarray(m, float))
    return (float(m[0]), float(m[1]) if len(m) > 1 else 0.0)


def fiber_colors(aggregate: Aggregate, color=None, material="hair", default=None) -> list:
    """Fibers split by colour: ``[(fiber indices (k,), rgb (3,), melanin or None), ...]``.

    One group per recipe kind (its colour, or its melanin), else per colour; ``color``
    overrides all of them; ``default`` is the colour of an aggregate that records none
    (else ``io.mitsuba``'s dark default).
    """
    if color is None and aggregate.colors is None and default is not None:
        color = default
    kinds = (aggregate.params or {}).get("kinds") or []
    if color is None and aggregate.kinds is not None and len(kinds) > 1:
        groups = []
        for k, kind in enumerate(kinds):
            idx = np.flatnonzero(aggregate.kinds == k)
            if len(idx) == 0:
                continue
            rgb = kind.get("color")
            if rgb is None and aggregate.colors is not None:
                rgb = aggregate.colors[idx[0]]
            rgb = tuple(float(x) for x in (rgb if rgb is not None else (0.3, 0.3, 0.3)))
            groups.append((idx, rgb, _kind_melanin(kind)))
    else:
        opts = mitsuba_io.SceneOptions(material=material, color=color, width=8, height=8)
        groups = [(idx, rgb, None) for idx, rgb in mitsuba_io.fiber_groups(aggregate, opts)]
        if len(kinds) == 1 and color is None:
            groups = [(g[0], g[1], _kind_melanin(kinds[0])) for g in groups]
    return groups


def mean_albedo(groups: list) -> float:
    """The fibers' mean albedo (luminance of their colour; a melanin's approximately),
    weighted by fiber count, from ``fiber_colors``' groups."""
    total = weight = 0.0
    for idx, rgb, mel in groups:
        a = float(np.dot(rgb, (0.2126, 0.7152, 0.0722)))
        if mel is not None:  # Chiang et al.: absorption ~ 0.42 eu + 0.19 pheo per unit
            a = float(np.exp(-3.0 * (0.42 * mel[0] + 0.19 * mel[1])))
        total, weight = total + a * len(idx), weight + len(idx)
    return total / max(weight, 1.0)


def fiber_materials(
    aggregate: Aggregate, color=None, material="hair", matte: float = 0.0, default=None
) -> list[tuple]:
    """Fibers split by material: ``[(fiber indices (k,), bsdf xml), ...]``
    (``fiber_colors``' groups, each with its BSDF)."""
    out = []
    for idx, rgb, mel in fiber_colors(aggregate, color, material, default):
        if material == "diffuse":
            xml = f'<bsdf type="diffuse"><rgb name="reflectance" value="{_vec(rgb)}"/></bsdf>'
        else:
            xml = _hair_xml(rgb, mel, matte)
        out.append((idx, xml))
    return out
