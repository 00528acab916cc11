"""The statistics of an aggregate (``stats.stats``) as one sheet of plots."""

from __future__ import annotations

import logging
import os

import numpy as np

from ..aggregate import Aggregate
from .plots import _pyplot, _save

__all__ = ["plot_stats", "plot_profile"]

log = logging.getLogger(__name__)


def _angle_panel(ax, values, fibers, kind_of, entries, key, range_key, label):
    for k, e in enumerate(entries):
        sel = kind_of[fibers] == k
        v = values[sel]
        if key == "twist" and e.get("twist_period_deg"):
            lo, hi = e["twist_range_deg"]
            c, p = 0.5 * (lo + hi), e["twist_period_deg"]
            v = c + np.mod(v - c + 0.5 * p, p) - 0.5 * p
        if len(v) and np.ptp(v) < 1e-6:  # one value (a constant preset): a line, not a spike
            x = round(float(v[0]), 2) + 0.0  # + 0.0: no "-0"
            ax.axvline(x, color=f"C{k}", lw=1.4, label=f"{e['kind']} (all {x:g})")
        elif len(v):
            ax.hist(v, bins=48, histtype="step", lw=1.4, label=e["kind"], density=True,
                    color=f"C{k}")  # fmt: skip
        if e.get(range_key):
            lo, hi = e[range_key]
            ax.axvspan(lo - 0.15, hi + 0.15, color=f"C{k}", alpha=0.12, lw=0)
    ax.set_xlabel(label)
    ax.set_yticks([])


def _depth_panel(ax, d):
    edges = np.asarray(d["edges"])
    mid = 0.5 * (edges[1:] + edges[:-1])
    share = np.asarray(d["uniform_share"])
    keep = share >= 0.005  # the deepest bins hold almost no volume: noise
    for key, label in (("vertices_relative", "all vertices"),
                       ("centres_relative", "middle vertices")):  # fmt: skip
        y = np.array([np.nan if v is None else v for v in d[key]])
        ax.plot(mid[keep], y[keep], lw=1.5, label=label)
    if "asked_relative" in d:
        ax.plot(mid[keep], np.asarray(d["asked_relative"])[keep], "k--", lw=1.2,
                label="asked profile")  # fmt: skip
        if d.get("profile_compared_from_depth"):
            ax.axvspan(0, d["profile_compared_from_depth"], color="0.9", lw=0,
                       label="within half a fiber of the surface")  # fmt: skip
    ax.axhline(1.0, color="0.6", lw=0.8)
    ax.set_xlabel("depth below the surface")
    ax.set_ylabel("density / uniform")
    ax.legend(frameon=False, fontsize=7)
    ax.set_title("fiber density by depth", fontsize=9)


def plot_profile(depth: dict, path: str | os.PathLike, *, title: str | None = None) -> None:
    """Draw the density by depth (``stats.depth_profile``) against the asked profile."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    try:
        _depth_panel(ax, depth)
        if depth.get("centres_profile_error") is not None:
            ax.set_title(
                f"{title + ': ' if title else ''}largest miss {depth['centres_profile_error']:.2f}",
                fontsize=9,
            )
        _save(fig, path, 110)
    finally:
        plt.close(fig)
    log.info("wrote profile plot %s", path)


def plot_stats(
    agg: Aggregate, summary: dict, path: str | os.PathLike, *, title: str | None = None
) -> None:
    """Draw ``summary = stats.stats(agg)`` as a sheet of eight panels.

    Orientation eigenvalues against isotropy (1/3); bend per joint and twist per kind,
    against each preset's range (shaded); fiber lengths; straightness (end-to-end over
    contour); fibers touched per fiber; a slice of the local fill fraction; fiber density
    by depth relative to a uniform fill (with the asked profile where there is one).

    Parameters
    ----------
    agg : Aggregate
    summary : dict
        What ``stats.stats(agg)`` returned.
    path : path-like
        ``.png``, ``.jpg``, ``.svg`` or ``.pdf``.
    title : str, optional
    """
    from ..beyond.stats import joint_angles

    plt = _pyplot()
    angles = joint_angles(agg.points, agg.counts)
    kind_of = agg.kinds if agg.kinds is not None else np.zeros(agg.n_fibers, np.int32)
    entries = summary["crimp"]
    # Entries skip kinds without fibers; map kind ids to entry positions by name order.
    names = [k.get("name", f"kind {i}") for i, k in enumerate(agg.params.get("kinds") or [{}])]
    pos = {n: i for i, n in enumerate(e["kind"] for e in entries)}
    remap = np.array([pos.get(n, -1) for n in names] or [0])
    kind_pos = remap[kind_of]
    fig, axes = plt.subplots(2, 4, figsize=(15, 6.6))
    try:
        _shape_panels(axes[0], summary, angles, kind_pos, entries)
        _material_panels(fig, axes[1], summary)
        p = summary.get("porosity")
        head = title or f"{agg.params.get('shape', {}).get('name', 'aggregate')}"
        head += f": {agg.n_fibers} fibers"
        if p:
            solid = 100 * p["solid_fraction_probed"]
            head += f", porosity {100 * p['porosity']:.2f} % (solid {solid:.3g}"
            head += f" ± {100 * p['stderr']:.2g} %)"
        fig.suptitle(head, fontsize=11)
        fig.tight_layout()
        _save(fig, path, 100)
    finally:
        plt.close(fig)
    log.info("wrote stats plot %s", path)


def _shape_panels(axes, summary, angles, kind_pos, entries) -> None:
    """The top row: orientation, bend, twist and straightness."""
    ax = axes[0]
    ev = summary["orientation"]["eigenvalues"]
    ax.bar(["λ1", "λ2", "λ3"], ev, color="0.45")
    ax.axhline(1 / 3, color="C3", lw=1, ls="--", label="isotropic 1/3")
    ax.set_ylim(0, 1)
    ax.set_title("orientation tensor eigenvalues", fontsize=9)
    ax.legend(frameon=False, fontsize=7)

    ax = axes[1]
    _angle_panel(ax, angles["bend"], angles["bend_fiber"], kind_pos, entries, "bend",
                 "bend_range_deg", "bend per joint |θ| (deg)")  # fmt: skip
    ax.set_title("bend (shaded: preset range)", fontsize=9)
    ax.legend(frameon=False, fontsize=7)

    ax = axes[2]
    _angle_panel(ax, angles["twist"], angles["twist_fiber"], kind_pos, entries, "twist",
                 "twist_range_deg", "twist φ (deg)")  # fmt: skip
    ax.set_title("twist (shaded: preset range)", fontsize=9)
    ax.legend(frameon=False, fontsize=7)

    ax = axes[3]
    for k, e in enumerate(entries):
        sel = kind_pos == k
        ax.hist(angles["straightness"][sel], bins=40, histtype="step", lw=1.4,
                label=e["kind"], density=True, color=f"C{k}")  # fmt: skip
    ax.set_xlabel("end-to-end / contour length")
    ax.set_yticks([])
    ax.set_title("straightness", fontsize=9)


def _material_panels(fig, axes, summary) -> None:
    """The bottom row: lengths, contacts, the local fill and the depths."""
    ax = axes[0]
    hist = summary["length"]["histogram"]
    edges = np.asarray(hist["edges"])
    ax.stairs(hist["counts"], edges, fill=True, color="0.6")
    ax.set_xlabel("fiber length")
    ax.set_ylabel("fibers")
    ax.set_title(f"lengths: mean {summary['length']['mean']:.3g}", fontsize=9)

    ax = axes[1]
    c = summary["contacts"]
    ax.bar(np.arange(len(c["histogram"])), c["histogram"], color="0.45")
    ax.set_xlabel(f"fibers touched (gap {c['gap']:.3g})")
    ax.set_ylabel("fibers")
    ax.set_title(f"coordination number {c['coordination_number']:.3g}", fontsize=9)

    ax = axes[2]
    g = summary.get("fill_grid")
    if g:
        img = np.array([[np.nan if v is None else v for v in row] for row in g["slice"]])
        x0, y0 = g["slice_origin"]
        ext = [x0, x0 + g["cell"] * img.shape[0], y0, y0 + g["cell"] * img.shape[1]]
        im = ax.imshow(100 * img.T, origin="lower", extent=ext, cmap="viridis")
        fig.colorbar(im, ax=ax, shrink=0.8, label="fill fraction (%)")
        mean = "-" if g["mean"] is None else f"{100 * g['mean']:.3g} %"
        cv = "-" if g["cv"] is None else f"{g['cv']:.2f}"  # every inner cell empty
        ax.set_title(f"local fill, z = {g['slice_z']:.3g}: mean {mean}, CV {cv}", fontsize=9)
    else:
        ax.text(0.5, 0.5, "no shape", ha="center", va="center")
        ax.set_axis_off()

    ax = axes[3]
    if summary.get("depth"):
        _depth_panel(ax, summary["depth"])
    else:
        ax.set_axis_off()
