"""Plain numpy versions of the compiled kernels, for the tests (slow, obvious, checked by eye)."""

from __future__ import annotations

import numpy as np


def trilinear(values, origin, h, points):
    """Trilinear sample with the outside extension: boundary value + distance to the box."""
    values = np.asarray(values, np.float64)
    dims = np.array(values.shape)
    g = (np.asarray(points, float) - origin) / h
    clamped = np.clip(g, 0, dims - 1)
    ext = h * np.linalg.norm(g - clamped, axis=1)
    i = np.minimum(np.floor(clamped).astype(int), dims - 2)
    f = clamped - i
    out = np.zeros(len(g))
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                w = (
                    (f[:, 0] if dx else 1 - f[:, 0])
                    * (f[:, 1] if dy else 1 - f[:, 1])
                    * (f[:, 2] if dz else 1 - f[:, 2])
                )
                out += w * values[i[:, 0] + dx, i[:, 1] + dy, i[:, 2] + dz]
    return out + ext


def _rot(axis, angle):
    c, s = np.cos(angle), np.sin(angle)
    if axis == 0:
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == 1:
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _rot_about(u, angle):
    """Rotation by ``angle`` about the unit vector ``u`` (Rodrigues' formula)."""
    k = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _turn(axis, angle, spin):
    return _rot(axis, angle) if spin is None else _rot_about(spin, angle)


def fit_one(points, sdf, step, rot_step, margin, max_moves, levels=(1.0,), spin=None):
    """The paper's greedy 12-move search for one fiber, written plainly, run once per
    step multiplier in ``levels`` (coarse to fine). With ``spin`` (a unit vector: the
    fiber's own axis) the six turns are two, about it (the orientation is kept).

    ``sdf`` is a function of ``(N, 3)`` points. Returns ``(points, moves, status)``.
    """
    mid = len(points) // 2
    c = points[mid].copy()
    R = np.eye(3)
    q = points - c
    moves, status = 0, 2
    if sdf(points).max() <= -margin:
        return points.copy(), 0, 0
    base_step, base_rot = step, rot_step
    for i, level in enumerate(levels):
        step = base_step * level
        # Coarse levels turn faster too, up to 0.5 rad, never below the fine turn.
        rot_step = max(base_rot, min(base_rot * level, 0.5)) if level > 1 else base_rot * level
        seen = [(c.copy(), R.copy())]
        fine = None if i == len(levels) - 1 else (base_step * levels[-1], base_rot * levels[-1])
        c, R, moves, status = _search(
            c, R, q, sdf, step, rot_step, margin, max_moves, moves, seen, fine, spin
        )
        if status == 0 or moves >= max_moves:
            break
    return c + q @ R.T, moves, status


def _search(c, R, q, sdf, step, rot_step, margin, max_moves, moves, seen, fine=None, spin=None):
    status = 2
    while moves < max_moves:
        # A coarse level hands over to the fine one within a fine step of fitting.
        if fine is not None and sdf(c + q @ R.T).max() + margin < fine[0]:
            break
        cands = []
        for m in range(6):
            axis, sign = m // 2, (1 if m % 2 == 0 else -1)
            t = np.zeros(3)
            t[axis] = sign * step
            cands.append((c + t, R))
        for m in range(6 if spin is None else 2):
            axis, sign = m // 2, (1 if m % 2 == 0 else -1)
            cands.append((c, _turn(axis, sign * rot_step, spin) @ R))
        scores = [-sdf(cc + q @ RR.T).sum() for cc, RR in cands]
        best = int(np.argmax(scores))
        nc, nR = cands[best]
        if any(
            np.abs(sc - nc).max() < 1e-3 * step and np.abs(sR - nR).max() <= 1e-3 * rot_step
            for sc, sR in seen
        ):
            status = 1
            break
        c, R = nc, nR
        moves += 1
        seen.append((c.copy(), R.copy()))
        if sdf(c + q @ R.T).max() <= -margin:
            status = 0
            if fine is not None:  # a coarse move: back out by fine steps while it fits
                c, R = _back_out(c, R, q, sdf, best, step, rot_step, fine, margin, spin)
            break
    return c, R, moves, status


def _back_out(c, R, q, sdf, move, step, rot_step, fine, margin, spin=None):
    axis, sign = (move % 6) // 2, (1 if move % 2 == 0 else -1)
    if move < 6:
        n, back = int(step / fine[0] + 0.5) - 1, np.zeros(3)
        back[axis] = -sign * fine[0]
        for _ in range(n):
            if sdf(c + back + q @ R.T).max() > -margin:
                break
            c = c + back
    else:
        n, turn = int(rot_step / fine[1] + 0.5) - 1, _turn(axis, -sign * fine[1], spin)
        for _ in range(n):
            if sdf(c + q @ (turn @ R).T).max() > -margin:
                break
            R = turn @ R
    return c, R


def pose(local, center, rotation):
    """One fiber's vertices rotated about its middle vertex and moved onto ``center``."""
    mid = local[len(local) // 2]
    return center + (local - mid) @ rotation.T


def crimp(theta, phi, seg, n):
    """Fibers in their local frames by carrying the frame with 3x3 products (SPEC §2):
    ``F_j = F_(j-1) R_y(phi_j) R_z(theta_j)``, ``v_(j+1) = v_j + s F_j e_y``."""
    out = np.zeros((len(theta), n, 3))
    for f in range(len(theta)):
        frame = np.eye(3)
        out[f, 1] = [0, seg[f], 0]
        for j in range(n - 2):
            frame = frame @ _rot(1, phi[f, j]) @ _rot(2, theta[f, j])
            out[f, j + 2] = out[f, j + 1] + seg[f] * frame[:, 1]
    return out.reshape(-1, 3)


def covered(points, queries, distance):
    """Whether some point lies within ``distance`` of each query, by brute force."""
    out = np.zeros(len(queries), bool)
    for i, q in enumerate(queries):
        d = points - q
        out[i] = bool(
            (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2] <= distance * distance).any()
        )
    return out


# --- materials (stats.py, voxel.py) -------------------------------------------------------


def segment_distance(p0, p1, q0, q1):
    """Distance between segments, each row a pair: ``(N, 3)`` arrays in, ``(N,)`` out.

    Minimum of the convex quadratic ``|p0 + s d1 - q0 - t d2|^2`` over the unit square:
    the interior stationary point where it lies inside, else the best of the four edges
    (each a point-to-segment distance).
    """
    p0, p1, q0, q1 = (np.atleast_2d(np.asarray(x, float)) for x in (p0, p1, q0, q1))
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("ij,ij->i", d1, d1)
    b = np.einsum("ij,ij->i", d1, d2)
    e = np.einsum("ij,ij->i", d2, d2)
    c = np.einsum("ij,ij->i", d1, r)
    f = np.einsum("ij,ij->i", d2, r)
    den = a * e - b * b
    best = np.full(len(a), np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = (b * f - c * e) / den
        t = (a * f - b * c) / den
        ok = (den > 1e-12 * np.maximum(a * e, 1e-300)) & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
        inner = np.linalg.norm(r + s[:, None] * d1 - t[:, None] * d2, axis=1)
    best[ok] = inner[ok]
    for pt, a0, a1 in ((p0, q0, q1), (p1, q0, q1), (q0, p0, p1), (q1, p0, p1)):
        best = np.minimum(best, point_segment_distance(pt, a0, a1))
    return best


def point_segment_distance(x, a, b):
    """``(N,)`` distance of points ``x`` to segments ``a b`` (rows)."""
    d = b - a
    dd = np.einsum("ij,ij->i", d, d)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(dd > 0, np.einsum("ij,ij->i", x - a, d) / dd, 0.0)
    t = np.clip(t, 0, 1)
    return np.linalg.norm(x - a - t[:, None] * d, axis=1)


def contact_pairs(points, counts, radii, gap):
    """Every pair of fibers with two segments closer than ``r_f + r_g + gap``, by brute
    force over all segment pairs: a set of ``(f, g)``, ``f < g``."""
    counts = np.asarray(counts)
    starts, fib = [], []
    o = 0
    for f, c in enumerate(counts):
        starts += list(range(o, o + c - 1))
        fib += [f] * (c - 1)
        o += c
    starts, fib = np.array(starts), np.array(fib)
    i, j = np.triu_indices(len(starts), 1)
    keep = fib[i] != fib[j]
    i, j = i[keep], j[keep]
    d = segment_distance(points[starts[i]], points[starts[i] + 1], points[starts[j]],
                         points[starts[j] + 1])  # fmt: skip
    hit = d <= radii[fib[i]] + radii[fib[j]] + gap
    return {(min(a, b), max(a, b)) for a, b in zip(fib[i][hit], fib[j][hit])}


def points_in_fibers(query, points, counts, radii):
    """``(Q,)`` bool: query points within a fiber's radius of one of its segments."""
    out = np.zeros(len(query), bool)
    o = 0
    for f, c in enumerate(counts):
        for k in range(o, o + c - 1):
            a = np.broadcast_to(points[k], query.shape)
            b = np.broadcast_to(points[k + 1], query.shape)
            out |= point_segment_distance(query, a, b) <= radii[f]
        o += c
    return out


def voxelize_capsules(dims, points, counts, radii, origin, h):
    """``dims`` uint8 image: 1 where a voxel centre is within a fiber's radius of one of
    its segments (every voxel against every segment)."""
    idx = np.stack(np.meshgrid(*[np.arange(d) for d in dims], indexing="ij"), -1).reshape(-1, 3)
    centres = np.asarray(origin, float) + (idx + 0.5) * h
    return points_in_fibers(centres, points, counts, radii).reshape(dims).astype(np.uint8)


# --- the contact pass (contact.py, _contact_kernels) ---------------------------------------------


def contact_midpoints(points, counts):
    """``(V, 3)``: row ``v`` the midpoint of vertices ``v`` and ``v + 1`` of one fiber; a
    fiber's last row 0."""
    points = np.asarray(points, float)
    out = np.zeros_like(points)
    o = 0
    for c in counts:
        out[o : o + c - 1] = 0.5 * (points[o : o + c - 1] + points[o + 1 : o + c])
        o += c
    return out


def contact_segment_hash(mids, counts, pad, lo, cell, dims):
    """The segment hash by a stable sort: ``(start, seg, fib, dat)`` as
    ``_contact_kernels.segment_hash`` documents them. A segment's cell on each axis is
    ``int((x - lo) * (1 / cell))`` clamped to the grid (the kernel's own arithmetic, so that
    the cells agree where a midpoint lies on a cell wall)."""
    seg = np.concatenate(
        [np.arange(o, o + c - 1) for o, c in zip(np.cumsum(counts) - counts, counts)]
    )
    fib = np.repeat(np.arange(len(counts)), np.asarray(counts) - 1)
    dims = np.asarray(dims)
    ijk = np.clip(np.trunc((mids[seg] - lo) * (1.0 / cell)), 0, dims - 1).astype(np.int64)
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    order = np.argsort(key, kind="stable")
    start = np.concatenate([[0], np.cumsum(np.bincount(key, minlength=int(np.prod(dims))))])
    dat = np.concatenate([mids[seg[order]], np.asarray(pad)[fib[order], None]], axis=1)
    return start, seg[order], fib[order], dat


def contact_neighbours(points, counts, radii, gap, active, which):
    """For each fiber in ``which``, the set of other active fibers with a pair of segments
    closer than ``r_f + r_g + gap`` (every segment against every segment)."""
    counts = np.asarray(counts)
    off = np.concatenate([[0], np.cumsum(counts)])
    out = []
    for f in which:
        a = np.arange(off[f], off[f + 1] - 1)
        found = set()
        for g in np.flatnonzero(active):
            if g == f:
                continue
            b = np.arange(off[g], off[g + 1] - 1)
            i, j = np.repeat(a, len(b)), np.tile(b, len(a))
            d = segment_distance(points[i], points[i + 1], points[j], points[j + 1])
            if (d < radii[f] + radii[g] + gap).any():
                found.add(int(g))
        out.append(found)
    return out


def contact_independent_set(which, neighbours, rank, nf):
    """Greedy: visit ``which[rank[i]]`` in order, take each fiber that no taken fiber
    overlaps (``neighbours[t]`` the fibers that overlap ``which[t]``)."""
    chosen = np.zeros(nf, bool)
    blocked = np.zeros(nf, bool)
    for t in rank:
        if not blocked[which[t]]:
            chosen[which[t]] = True
            blocked[list(neighbours[t])] = True
    return chosen


def contact_protrusion(values, origin, h, points, counts, margins, which):
    """Sum over each fiber's vertices of ``max(0, sdf + margin)``, for the fibers ``which``."""
    off = np.concatenate([[0], np.cumsum(counts)])
    d = trilinear(values, origin, h, points)
    return np.array([np.maximum(0.0, d[off[f] : off[f + 1]] + margins[f]).sum() for f in which])


def joint_angles(x):
    """The bend ``theta[j]`` at each inner vertex j (1 to n - 2: the angle between the
    segments into and out of it) and the twist ``psi[j]`` (1 to n - 3: the signed dihedral
    angle between the planes of the bends at j and j + 1) of a polyline ``x (n, 3)``;
    the other entries 0."""
    n = len(x)
    e = np.diff(x, axis=0)
    theta, psi = np.zeros(n), np.zeros(n)
    for j in range(1, n - 1):
        a, b = e[j - 1], e[j]
        theta[j] = np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b)
    for j in range(1, n - 2):
        b1, b2, b3 = e[j - 1], e[j], e[j + 1]
        n1, n2 = np.cross(b1, b2), np.cross(b2, b3)
        m = np.cross(n1, b2 / np.linalg.norm(b2))
        psi[j] = np.arctan2(m @ n2, n1 @ n2)
    return theta, psi


def flex_energy(x, rest, k_bend, k_twist, k_limit=0.0, allowance=np.pi):
    """The elastic energy of polyline ``x`` against its rest shape ``rest`` (both (n, 3)):
    ``k_bend sum_j (theta_j - rest theta_j)^2 + k_twist sum_j w_j d(psi_j)^2`` with
    ``d`` the twist's difference wrapped to (-pi, pi] and ``w_j = (sin(rest theta_j)
    sin(rest theta_{j+1}))^2`` (a straight rest has no bending plane and no twist), plus the
    allowance's barrier ``k_limit sum_j max(0, |theta_j - rest theta_j| - allowance)^2``."""
    th, ps = joint_angles(x)
    th0, ps0 = joint_angles(rest)
    n = len(x)
    e = k_bend * sum((th[j] - th0[j]) ** 2 for j in range(1, n - 1))
    e += k_limit * sum(max(0.0, abs(th[j] - th0[j]) - allowance) ** 2 for j in range(1, n - 1))
    for j in range(1, n - 2):
        w = (np.sin(th0[j]) * np.sin(th0[j + 1])) ** 2
        d = (ps[j] - ps0[j] + np.pi) % (2 * np.pi) - np.pi
        e += k_twist * w * d * d
    return e


def flex_gradient(x, rest, k_bend, k_twist, k_limit=0.0, allowance=np.pi, h=1e-6):
    """``flex_energy``'s gradient ``(n, 3)`` by central differences."""
    g = np.zeros_like(x)
    for i in range(len(x)):
        for k in range(3):
            up, down = x.copy(), x.copy()
            up[i, k] += h
            down[i, k] -= h
            e = [flex_energy(y, rest, k_bend, k_twist, k_limit, allowance) for y in (up, down)]
            g[i, k] = (e[0] - e[1]) / (2 * h)
    return g


def keep_bends(x, rest_theta, allowance):
    """One sweep of the bend allowance's projection over polyline ``x (n, 3)`` (a copy),
    joint by joint from the first: where ``theta_j`` is beyond ``rest_theta[j] +-
    allowance``, its two segments turn about the joint, in their plane, by half the excess
    each, and the three vertices shift back to where their centroid was."""
    y = np.array(x, float)
    for j in range(1, len(y) - 1):
        a, b = y[j] - y[j - 1], y[j + 1] - y[j]
        cr = np.cross(a, b)
        s, c = np.linalg.norm(cr), a @ b
        th = np.arctan2(s, c)
        hi, lo = rest_theta[j] + allowance, rest_theta[j] - allowance
        d = th - hi if th > hi else (th - lo if th < lo else 0.0)
        if d == 0.0 or s <= 1e-12 * np.hypot(s, c):
            continue
        n = cr / s
        turn = np.cos(d / 2), np.sin(d / 2)
        p = y[j] - (a * turn[0] + np.cross(n, a) * turn[1])  # a turned towards b by d / 2
        r = y[j] + (b * turn[0] - np.cross(n, b) * turn[1])  # b turned towards a
        shift = (p - y[j - 1] + r - y[j + 1]) / 3
        y[j - 1], y[j + 1] = p - shift, r - shift
        y[j] -= shift
    return y


def keep_lengths(x, length, sweeps):
    """``sweeps`` sweeps (forward, then back, by turns) of pairwise corrections that bring
    each segment of polyline ``x (n, 3)`` (a copy) to ``length``."""
    y = np.array(x, float)
    n = len(y)
    for sw in range(sweeps):
        for t in range(n - 1):
            i = t if sw % 2 == 0 else n - 2 - t
            d = y[i + 1] - y[i]
            ln = np.linalg.norm(d)
            if ln <= 1e-300:
                continue
            k = 0.5 * (ln - length) / ln
            y[i] += k * d
            y[i + 1] -= k * d
    return y
