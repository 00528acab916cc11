"""The two baselines fiberfill is measured against, written plainly with numpy.

``paper_fill``: the paper's algorithm as its GPU version ran it: the nearest-vertex signed
distance (``d(x) = a |x - v|``, ``v`` the nearest surface vertex, ``a = +1`` if
``(x - v) . n_v < 0``) and synchronous rounds: every unfinished fiber evaluates its 12
moves, then all move, round after round, until no fiber moves.

``rejection_fill``: whole-fiber poses (uniform centre inside, uniform orientation) drawn
until every vertex is inside; the unbiased reference for fully contained fibers.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial import cKDTree

from fiberfill.place import interior_points, random_rotations


class NearestVertexSDF:
    """The paper's signed distance (§3.2.1) over a mesh's vertices and vertex normals."""

    def __init__(self, mesh):
        import trimesh

        tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
        self.vertices = np.asarray(tm.vertices)
        self.normals = np.asarray(tm.vertex_normals)
        self.tree = cKDTree(self.vertices)

    def __call__(self, x):
        dist, idx = self.tree.query(x, workers=-1)
        a = np.where(np.einsum("ij,ij->i", x - self.vertices[idx], self.normals[idx]) < 0, 1, -1)
        return -a * dist  # fiberfill's convention: negative inside


def _rots(axis, angles):
    """Rotation matrices ``(A, 3, 3)`` about ``axis`` by ``angles (A,)``."""
    c, s = np.cos(angles), np.sin(angles)
    one, zero = np.ones_like(c), np.zeros_like(c)
    rows = {
        0: [[one, zero, zero], [zero, c, -s], [zero, s, c]],
        1: [[c, zero, s], [zero, one, zero], [-s, zero, c]],
        2: [[c, -s, zero], [s, c, zero], [zero, zero, one]],
    }[axis]
    return np.moveaxis(np.array(rows), -1, 0)


def paper_fill(posed, n, lengths, sdf, *, max_rounds=2000):
    """Synchronous rounds over all fibers. ``posed (F*n, 3)``; returns points, I, seconds."""
    t0 = time.perf_counter()
    f = len(posed) // n
    pts = posed.reshape(f, n, 3).copy()
    step = lengths / (n - 1)
    rot = step / (0.5 * lengths)
    mid = n // 2
    done = np.zeros(f, bool)
    # A pose is known by three of its vertices: first, middle, last.
    history = [[pts[i, [0, mid, n - 1]].copy()] for i in range(f)]
    rounds = 0
    for _ in range(max_rounds):
        act = np.flatnonzero(~done)
        if not len(act):
            break
        d = sdf(pts[act].reshape(-1, 3)).reshape(len(act), n)
        fitted = d.max(axis=1) <= 0
        done[act[fitted]] = True
        act = act[~fitted]
        if not len(act):
            break
        p = pts[act]
        c = p[:, mid : mid + 1]
        cands = []
        for axis in range(3):
            for sign in (1, -1):
                t = np.zeros(3)
                t[axis] = sign
                cands.append(p + (step[act, None, None] * t))
        for axis in range(3):
            for sign in (1, -1):
                r = _rots(axis, sign * rot[act])
                cands.append(np.einsum("aij,anj->ani", r, p - c) + c)
        cands = np.stack(cands, axis=1)  # (A, 12, n, 3)
        score = -sdf(cands.reshape(-1, 3)).reshape(len(act), 12, n).sum(axis=2)
        best = np.argmax(score, axis=1)
        moved = 0
        for k, i in enumerate(act):
            new = cands[k, best[k]]
            key = new[[0, mid, n - 1]]
            if any(np.abs(key - old).max() < 1e-3 * step[i] for old in history[i]):
                done[i] = True  # the paper's rule: it would return to a pose it had
                continue
            history[i].append(key.copy())
            pts[i] = new
            moved += 1
        if moved == 0:
            break
        rounds += 1
    return pts.reshape(-1, 3), rounds, time.perf_counter() - t0


def rejection_fill(local, n, grid, bounds, rng, *, max_draws_per_fiber=20000, batch=64):
    """Re-pose each fiber until all its vertices are inside the grid's shape.

    Returns points (of the accepted fibers), accepted mask, draws, seconds.
    """
    try:
        from fiberfill.kernels import fit as _kernels
    except ImportError:  # a tree from before fiberfill.kernels
        from fiberfill import _kernels

    t0 = time.perf_counter()
    f = len(local) // n
    lo, hi = bounds
    pending = np.arange(f)
    out = np.empty_like(local)
    accepted = np.zeros(f, bool)
    draws = 0
    tries = 0
    while len(pending) and tries < max_draws_per_fiber:
        m = len(pending)
        centers = interior_points(grid, lo, hi, m * batch, rng)
        rots = random_rotations(m * batch, rng)
        shapes = np.repeat(local.reshape(f, n, 3)[pending], batch, axis=0).reshape(-1, 3)
        offs = np.arange(0, (m * batch + 1) * n, n)
        cand = _kernels.pose_fibers(shapes, offs, np.full(m * batch, n // 2), centers, rots)
        ok = (grid.sample(cand).reshape(m, batch, n) <= 0).all(axis=2)
        first = np.where(ok.any(axis=1), ok.argmax(axis=1), -1)
        draws += int(np.where(first >= 0, first + 1, batch).sum())
        got = first >= 0
        c3 = cand.reshape(m, batch, n, 3)
        for k in np.flatnonzero(got):
            i = pending[k]
            out[i * n : (i + 1) * n] = c3[k, first[k]]
            accepted[i] = True
        pending = pending[~got]
        tries += batch
    keep = np.repeat(accepted, n)
    return out[keep], accepted, draws, time.perf_counter() - t0


def crimp_numpy(theta, phi, seg, n):
    """Fiber generation as the first version did it: numpy, one batched 3x3 product per
    joint for all fibers at once (kept to measure the numba kernel against)."""
    count = len(theta)
    points = np.zeros((count, n, 3))
    frame = np.broadcast_to(np.eye(3), (count, 3, 3)).copy()
    points[:, 1] = seg[:, None] * frame[:, :, 1]
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)
    for j in range(n - 2):
        m = np.empty((count, 3, 3))
        m[:, 0, 0] = cp[:, j] * ct[:, j]
        m[:, 0, 1] = -cp[:, j] * st[:, j]
        m[:, 0, 2] = sp[:, j]
        m[:, 1, 0] = st[:, j]
        m[:, 1, 1] = ct[:, j]
        m[:, 1, 2] = 0.0
        m[:, 2, 0] = -sp[:, j] * ct[:, j]
        m[:, 2, 1] = sp[:, j] * st[:, j]
        m[:, 2, 2] = cp[:, j]
        frame = np.matmul(frame, m)
        points[:, j + 2] = points[:, j + 1] + seg[:, None] * frame[:, :, 1]
    return points.reshape(-1, 3)
