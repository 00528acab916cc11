"""Plots where one would rather look than read: convergence of fills, single fibers.

matplotlib is imported inside each function (Agg backend, no display needed).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence

import numpy as np

from .._util import FiberfillError, atomic_path
from ..aggregate import Aggregate

__all__ = ["plot_convergence", "plot_fibers"]

log = logging.getLogger(__name__)


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
    except ImportError:
        raise FiberfillError(
            "plots need matplotlib: pip install matplotlib (or fiberfill[render])"
        ) from None
    return plt


def _save(fig, path, dpi):
    suffix = os.fspath(path).lower().rsplit(".", 1)[-1]
    if suffix not in ("png", "jpg", "jpeg", "svg", "pdf"):
        raise FiberfillError(f"plot {os.fspath(path)!r} must end in .png, .jpg, .svg or .pdf")
    fmt = "jpeg" if suffix == "jpg" else suffix
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi, bbox_inches="tight", facecolor="white")


def plot_convergence(
    aggregates: Aggregate | Sequence[Aggregate],
    path: str | os.PathLike,
    *,
    labels: Sequence[str] | None = None,
    title: str | None = None,
    dpi: int = 110,
) -> None:
    """Plot the share of vertices inside per adjustment round, one line per aggregate.

    Parameters
    ----------
    aggregates : Aggregate or sequence of Aggregate
        Each needs ``convergence (R,)``: share of vertices inside after each round.
    path : path-like
        ``.png``, ``.jpg``, ``.svg`` or ``.pdf``.
    labels : sequence of str, optional
        Legend entries; default: shape and fiber count.
    title : str, optional
    dpi : int
    """
    if isinstance(aggregates, Aggregate):
        aggregates = [aggregates]
    aggregates = list(aggregates)
    if labels is not None and len(labels) != len(aggregates):
        raise FiberfillError(f"{len(labels)} labels for {len(aggregates)} aggregates")
    for a in aggregates:
        if a.convergence is None or len(a.convergence) == 0:
            raise FiberfillError(
                "an aggregate has no convergence history (it was not fitted, or was saved "
                "without one); there is nothing to plot"
            )
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    try:
        for i, a in enumerate(aggregates):
            conv = np.asarray(a.convergence, float)
            if labels is not None:
                label = labels[i]
            else:
                label = f"{a.params.get('shape', {}).get('name', 'shape')}, {a.n_fibers} fibers"
            rounds = np.arange(len(conv))
            ax.plot(rounds, 100.0 * conv, lw=1.6, label=label)
        ax.set_xlabel("adjustment round")
        ax.set_ylabel("vertices inside (%)")
        ax.set_ylim(top=100.5)
        ax.grid(alpha=0.3)
        if title:
            ax.set_title(title)
        ax.legend(frameon=False, fontsize="small")
        _save(fig, path, dpi)
    finally:
        plt.close(fig)
    log.info("wrote convergence plot %s", path)


def _oblique(points: np.ndarray, yaw: float = 25.0, pitch: float = 20.0) -> np.ndarray:
    """``(N, 3)`` points seen from slightly off +z: returns ``(N, 3)`` (x, y, depth)."""
    a, b = np.radians(yaw), np.radians(pitch)
    ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    return points @ (rx @ ry).T


def plot_fibers(
    fibers: Sequence[np.ndarray],
    path: str | os.PathLike,
    *,
    titles: Sequence[str] | None = None,
    columns: int = 5,
    title: str | None = None,
    dpi: int = 110,
) -> None:
    """Draw single fibers side by side, each seen slightly off its bending plane.

    Each fiber is drawn in its own local frame (first segment along +y, bending in the
    xy plane), turned a little so that twist (out-of-plane crimp) shows; line shade
    follows depth. Use it for a gallery of crimp presets (the paper's Fig. 2).

    Parameters
    ----------
    fibers : sequence of (n_i, 3) float
        Vertices of each fiber.
    path : path-like
    titles : sequence of str, optional
        One caption per fiber.
    columns : int
    title : str, optional
    dpi : int
    """
    fibers = [np.asarray(f, float).reshape(-1, 3) for f in fibers]
    if not fibers:
        raise FiberfillError("no fibers to plot")
    if titles is not None and len(titles) != len(fibers):
        raise FiberfillError(f"{len(titles)} titles for {len(fibers)} fibers")
    plt = _pyplot()
    from matplotlib.collections import LineCollection

    columns = max(1, min(columns, len(fibers)))
    rows = -(-len(fibers) // columns)
    views = [_oblique(f - f.mean(axis=0)) for f in fibers]
    half = max(float(np.abs(v[:, :2]).max()) for v in views) * 1.08
    fig, axes = plt.subplots(rows, columns, figsize=(1.9 * columns, 2.3 * rows), squeeze=False)
    try:
        for ax in axes.ravel():
            ax.set_axis_off()
        for i, v in enumerate(views):
            ax = axes.ravel()[i]
            seg = np.stack([v[:-1, :2], v[1:, :2]], axis=1)
            z = 0.5 * (v[:-1, 2] + v[1:, 2])
            span = max(float(np.ptp(v[:, 2])), 1e-9)
            shade = 0.05 + 0.55 * (z.max() - z) / span  # near: dark, far: grey
            lc = LineCollection(seg, colors=[(s, s, s) for s in shade], linewidths=2.0)
            lc.set_capstyle("round")
            ax.add_collection(lc)
            ax.set_xlim(-half, half)
            ax.set_ylim(-half, half)
            ax.set_aspect("equal")
            if titles is not None:
                ax.set_title(titles[i], fontsize=8)
        if title:
            fig.suptitle(title, fontsize=10)
        _save(fig, path, dpi)
    finally:
        plt.close(fig)
    log.info("wrote fiber plot %s", path)
