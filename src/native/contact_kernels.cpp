// Port of fiberfill/_contact_kernels.py's numba kernels: the no-overlap contact pass
// (segment hash, overlap, the 12-move sweep, the collective relaxation; see common.hpp for
// the rules).
//
// Segments are named by the index of their first vertex v (the segment v -> v + 1). Every
// kernel keeps the numba code's operations in its order. Parallel loops run over fibers (each
// writes only its own outputs), or in the sweep over spatial blocks of one colour, so no
// result depends on the thread count. The flags that several fibers may set (the sweep's
// dirty, the relaxation's hit) are only ever set to true, with relaxed atomic stores.
#include "contact_common.hpp"

#include <condition_variable>
#include <functional>
#include <limits>
#include <mutex>

namespace ff {
namespace {

// --- midpoints, bounds, the hash ----------------------------------------------------------

void midpoints(CF64 points, CI64 offsets, F64 out, int64_t serial_below, int threads) {
    const double* __restrict__ p = points.data();
    const int64_t* off = offsets.data();
    double* __restrict__ o = out.data();
    const int64_t nf = int64_t(offsets.shape(0)) - 1;
    const int th = threads_for(int64_t(points.shape(0)), serial_below, threads);
    parallel_for(nf, 2, th, [&](int64_t lo, int64_t hi) {
        for (int64_t f = lo; f < hi; ++f) {
            for (int64_t v = off[f], v1 = off[f + 1] - 1; v < v1; ++v) {
                o[3 * v] = 0.5 * (p[3 * v] + p[3 * v + 3]);
                o[3 * v + 1] = 0.5 * (p[3 * v + 1] + p[3 * v + 4]);
                o[3 * v + 2] = 0.5 * (p[3 * v + 2] + p[3 * v + 5]);
            }
        }
    });
}

// lo, hi (3,): the smallest and largest coordinate on each axis, from 64 chunks of rows
// (a fixed split, so the result is the same on any thread count).
void bounds(CF64 points, F64 lo_out, F64 hi_out, int64_t serial_below, int threads) {
    const double* __restrict__ p = points.data();
    const int64_t n = int64_t(points.shape(0));
    constexpr int64_t chunks = 64;
    double part_lo[chunks * 3], part_hi[chunks * 3];
    for (int64_t i = 0; i < chunks * 3; ++i) {
        part_lo[i] = INF;
        part_hi[i] = -INF;
    }
    const int th = threads_for(n, serial_below, threads);
    parallel_for(chunks, 2, th, [&](int64_t c0, int64_t c1) {
        for (int64_t c = c0; c < c1; ++c) {
            double lo[3] = {INF, INF, INF}, hi[3] = {-INF, -INF, -INF};
            for (int64_t i = c * n / chunks; i < (c + 1) * n / chunks; ++i) {
                for (int a = 0; a < 3; ++a) {
                    const double x = p[3 * i + a];
                    if (x < lo[a]) lo[a] = x;
                    if (x > hi[a]) hi[a] = x;
                }
            }
            for (int a = 0; a < 3; ++a) {
                part_lo[3 * c + a] = lo[a];
                part_hi[3 * c + a] = hi[a];
            }
        }
    });
    double* lo = lo_out.data();
    double* hi = hi_out.data();
    for (int a = 0; a < 3; ++a) {
        lo[a] = column_min(part_lo + a, chunks, 3);
        hi[a] = column_max(part_hi + a, chunks, 3);
    }
}

// Counting sort of every segment by the cell of its midpoint; start (ncell + 1,) zeroed by
// the caller, seg, fib (S,), dat (S, 4). Within a cell the segments keep their order.
void segment_hash(CF64 mids, CI64 offsets, CF64 pad, CF64 lo, double cell, CI64 dims, I64 start,
                  I64 seg, I64 fib, F64 dat, int64_t serial_below, int threads) {
    const double* __restrict__ m = mids.data();
    const int64_t* off = offsets.data();
    const double* pd = pad.data();
    const int64_t nf = int64_t(offsets.shape(0)) - 1;
    const int64_t nx = dims.data()[0], ny = dims.data()[1], nz = dims.data()[2];
    const int64_t ncell = nx * ny * nz;
    const int64_t n_seg = off[nf] - nf;
    const double l0 = lo.data()[0], l1 = lo.data()[1], l2 = lo.data()[2];
    const double inv = 1.0 / cell;
    std::vector<int64_t> keys(size_t(std::max<int64_t>(n_seg, 0)));
    int64_t* __restrict__ key = keys.data();
    const int th = threads_for(n_seg, serial_below, threads);
    parallel_for(nf, 2, th, [&](int64_t f0, int64_t f1) {
        for (int64_t f = f0; f < f1; ++f) {
            for (int64_t v = off[f], v1 = off[f + 1] - 1; v < v1; ++v) {
                const int64_t ix = cell_index((m[3 * v] - l0) * inv, nx);
                const int64_t iy = cell_index((m[3 * v + 1] - l1) * inv, ny);
                const int64_t iz = cell_index((m[3 * v + 2] - l2) * inv, nz);
                key[v - f] = (ix * ny + iy) * nz + iz;  // segment v of fiber f is number v - f
            }
        }
    });
    counting_sort(key, n_seg, ncell, start.data(), key);  // key becomes each segment's row
    int64_t* __restrict__ sg = seg.data();
    int64_t* __restrict__ fb = fib.data();
    double* __restrict__ dt = dat.data();
    parallel_for(nf, 2, th, [&](int64_t f0, int64_t f1) {
        for (int64_t f = f0; f < f1; ++f) {
            for (int64_t v = off[f], v1 = off[f + 1] - 1; v < v1; ++v) {
                const int64_t row = key[v - f];
                sg[row] = v;
                fb[row] = f;
                dt[4 * row] = m[3 * v];
                dt[4 * row + 1] = m[3 * v + 1];
                dt[4 * row + 2] = m[3 * v + 2];
                dt[4 * row + 3] = pd[f];
            }
        }
    });
}

// --- overlap -------------------------------------------------------------------------------

void overlap_state(CF64 points, CF64 mids, CI64 offsets, CI64 start, CI64 seg, CI64 fib, CF64 dat,
                   CF64 lo, double cell, CI64 dims, CF64 pad, CF64 radii, double gap,
                   CI64 which, F64 overlap, F64 clearance, int64_t serial_below, int threads) {
    const Hash H = make_hash(start, seg, fib, dat, lo, cell, dims, pad);
    const double* __restrict__ p = points.data();
    const double* __restrict__ md = mids.data();
    const int64_t* off = offsets.data();
    const double* rad = radii.data();
    const int64_t* wh = which.data();
    double* ov = overlap.data();
    double* cl = clearance.data();
    const int64_t m = int64_t(which.shape(0));
    const int th = threads_for(vertices_of(off, wh, m), serial_below, threads);
    parallel_for(m, 2, th, [&](int64_t lo_, int64_t hi_) {
        for (int64_t t = lo_; t < hi_; ++t) {
            const int64_t f = wh[t];
            const double rf = rad[f];
            const double pf = H.pad[f] + gap;
            const double q = pf + H.pad_max;
            double acc = 0.0;
            double best = INF;
            for (int64_t v = off[f], v1 = off[f + 1] - 1; v < v1; ++v) {
                const double mx = md[3 * v], my = md[3 * v + 1], mz = md[3 * v + 2];
                for_near(H, mx, my, mz, q, [&](int64_t k) {
                    const int64_t g = H.fib[k];
                    if (g == f) return;
                    const double* dk = H.dat + 4 * k;
                    const double lim = pf + dk[3];
                    const double dx = mx - dk[0], dy = my - dk[1], dz = mz - dk[2];
                    if (dx * dx + dy * dy + dz * dz >= lim * lim) return;
                    const int64_t u = H.seg[k];
                    const double d = seg_dist_rows(p + 3 * v, p + 3 * u);
                    const double dmin = rf + rad[g] + gap;
                    if (d < dmin) acc += dmin - d;
                    if (d - dmin < best) best = d - dmin;
                });
            }
            ov[t] = acc;
            cl[t] = best;
        }
    });
}

void pose_overlap(CF64 qpoints, CI64 qoffsets, CI64 qfiber, CF64 points, CI64 start, CI64 seg,
                  CI64 fib, CF64 dat, CF64 lo, double cell, CI64 dims, CF64 pad, CF64 radii,
                  double gap, CBool ignore, F64 out, int64_t serial_below, int threads) {
    const Hash H = make_hash(start, seg, fib, dat, lo, cell, dims, pad);
    const double* __restrict__ qp = qpoints.data();
    const double* __restrict__ p = points.data();
    const int64_t* qoff = qoffsets.data();
    const int64_t* qf = qfiber.data();
    const double* rad = radii.data();
    const bool* ign = ignore.data();
    double* o = out.data();
    const int64_t m = int64_t(qoffsets.shape(0)) - 1;
    const int th = threads_for(qoff[m] - qoff[0], serial_below, threads);
    parallel_for(m, 2, th, [&](int64_t lo_, int64_t hi_) {
        for (int64_t t = lo_; t < hi_; ++t) {
            const int64_t f = qf[t];
            const double rf = rad[f];
            const double pf = H.pad[f] + gap;
            const double q = pf + H.pad_max;
            double acc = 0.0;
            for (int64_t v = qoff[t], v1 = qoff[t + 1] - 1; v < v1; ++v) {
                const double* a = qp + 3 * v;
                const double mx = 0.5 * (a[0] + a[3]);
                const double my = 0.5 * (a[1] + a[4]);
                const double mz = 0.5 * (a[2] + a[5]);
                for_near(H, mx, my, mz, q, [&](int64_t k) {
                    const int64_t g = H.fib[k];
                    const double* dk = H.dat + 4 * k;
                    const double lim = pf + dk[3];
                    const double dx = mx - dk[0], dy = my - dk[1], dz = mz - dk[2];
                    if (dx * dx + dy * dy + dz * dz >= lim * lim || ign[g]) return;
                    const int64_t u = H.seg[k];
                    const double d = seg_dist_rows(a, p + 3 * u);
                    const double dmin = rf + rad[g] + gap;
                    if (d < dmin) acc += dmin - d;
                });
            }
            o[t] = acc;
        }
    });
}

// --- the conflict graph and its independent set ---------------------------------------------

// The distinct active fibers that overlap f, in the order found (_neighbours, with room
// for all of them: numba's retry with more room found the same list).
struct Found {
    std::vector<int64_t> list;
    std::vector<int64_t> table;  // open addressing, linear probing; a power of two long

    void clear() {
        list.clear();
        if (table.size() != 256) table.assign(256, -1);
        else std::fill(table.begin(), table.end(), int64_t(-1));
    }
    int64_t* slot_of(int64_t g) {
        const uint64_t mask = table.size() - 1;
        uint64_t slot = (uint64_t(g) * 2654435761u) & mask;
        while (table[slot] != -1 && table[slot] != g) slot = (slot + 1) & mask;
        return &table[slot];
    }
    void add(int64_t* slot, int64_t g) {
        *slot = g;
        list.push_back(g);
        if (2 * list.size() >= table.size()) {
            table.assign(4 * table.size(), -1);
            for (int64_t x : list) *slot_of(x) = x;
        }
    }
};

nb::tuple conflict_graph(CI64 which, CF64 points, CF64 mids, CI64 offsets, CI64 start, CI64 seg,
                         CI64 fib, CF64 dat, CF64 lo, double cell, CI64 dims, CF64 pad,
                         CF64 radii, double gap, CBool active, int64_t serial_below,
                         int threads) {
    const int64_t m = int64_t(which.shape(0));
    std::vector<std::vector<int64_t>> lists(static_cast<size_t>(m));
    std::vector<int64_t> head(static_cast<size_t>(m + 1), 0);
    std::vector<int64_t> out;
    {
        nb::gil_scoped_release release;
        const Hash H = make_hash(start, seg, fib, dat, lo, cell, dims, pad);
        const double* __restrict__ p = points.data();
        const double* __restrict__ md = mids.data();
        const int64_t* off = offsets.data();
        const double* rad = radii.data();
        const bool* act = active.data();
        const int64_t* wh = which.data();
        const int th = threads_for(vertices_of(off, wh, m), serial_below, threads);
        parallel_for(m, 2, th, [&](int64_t lo_, int64_t hi_) {
            Found found;
            for (int64_t t = lo_; t < hi_; ++t) {
                const int64_t f = wh[t];
                found.clear();
                const double pf = H.pad[f] + gap;
                const double q = pf + H.pad_max;
                for (int64_t v = off[f], v1 = off[f + 1] - 1; v < v1; ++v) {
                    const double mx = md[3 * v], my = md[3 * v + 1], mz = md[3 * v + 2];
                    for_near(H, mx, my, mz, q, [&](int64_t j) {
                        const int64_t g = H.fib[j];
                        if (g == f) return;
                        const double* dj = H.dat + 4 * j;
                        const double lim = pf + dj[3];
                        const double dx = mx - dj[0], dy = my - dj[1], dz = mz - dj[2];
                        if (dx * dx + dy * dy + dz * dz >= lim * lim || !act[g]) return;
                        int64_t* slot = found.slot_of(g);
                        if (*slot == g) return;  // already found
                        const int64_t u = H.seg[j];
                        const double d = seg_dist_rows(p + 3 * v, p + 3 * u);
                        if (d >= rad[f] + rad[g] + gap) return;
                        found.add(slot, g);
                    });
                }
                lists[size_t(t)] = found.list;
            }
        });
        for (int64_t t = 0; t < m; ++t)
            head[size_t(t + 1)] = head[size_t(t)] + int64_t(lists[size_t(t)].size());
        out.reserve(size_t(head[size_t(m)]));
        for (auto& l : lists) out.insert(out.end(), l.begin(), l.end());
    }
    return nb::make_tuple(to_numpy(std::move(head)), to_numpy(std::move(out)));
}

void independent_set(CI64 which, CI64 head, CI64 nb_, CI64 rank, Bool chosen) {
    const int64_t* wh = which.data();
    const int64_t* hd = head.data();
    const int64_t* nbr = nb_.data();
    const int64_t* rk = rank.data();
    bool* ch = chosen.data();
    std::vector<char> blocked(size_t(chosen.shape(0)), 0);
    const int64_t n = int64_t(rank.shape(0));
    for (int64_t i = 0; i < n; ++i) {
        const int64_t t = rk[i];
        const int64_t f = wh[t];
        if (blocked[size_t(f)]) continue;
        ch[f] = true;
        for (int64_t j = hd[t]; j < hd[t + 1]; ++j) blocked[size_t(nbr[j])] = 1;
    }
}

// --- the sweep: one round of moves ------------------------------------------------------------

// One fiber's scratch space, kept by a thread for the fibers it moves.
struct Scratch {
    std::vector<int64_t> pa, pu, pg;  // own segment, other segment's first vertex, other fiber
    std::vector<double> pd, pc;       // clearance needed, distance now
    std::vector<double> r, rho, cand, best_r;
};

// The arguments of the sweep that every fiber shares.
template <class T>
struct SweepArgs {
    double* points;
    const double* mids;
    const int64_t* off;
    const double* reach;
    const double* radii;
    double gap;
    Hash H;
    Grid<T> sdf;
    int64_t k_moves;
    bool* dirty;
};

// The pairs (own segment, other segment) of fiber f closer than r_f + r_g + gap + reach_f
// now: _pairs, into S.pa .. S.pg (room for all of them).
template <class T>
void pairs(const SweepArgs<T>& A, int64_t s, int64_t e, int64_t f, Scratch& S) {
    S.pa.clear();
    S.pu.clear();
    S.pd.clear();
    S.pc.clear();
    S.pg.clear();
    const Hash& H = A.H;
    const double* __restrict__ p = A.points;
    const double pf = H.pad[f] + A.gap;
    const double q = pf + H.pad_max;
    for (int64_t a = 0; a < e - s - 1; ++a) {
        const int64_t v = s + a;
        const double mx = A.mids[3 * v], my = A.mids[3 * v + 1], mz = A.mids[3 * v + 2];
        for_near(H, mx, my, mz, q, [&](int64_t k) {
            const int64_t g = H.fib[k];
            if (g == f) return;
            const double* dk = H.dat + 4 * k;
            const double lim = pf + dk[3];
            const double dx = mx - dk[0], dy = my - dk[1], dz = mz - dk[2];
            if (dx * dx + dy * dy + dz * dz >= lim * lim) return;
            const int64_t u = H.seg[k];
            const double d = seg_dist_rows(p + 3 * v, p + 3 * u);
            const double dmin = A.radii[f] + A.radii[g] + A.gap;
            if (d >= dmin + A.reach[f]) return;
            S.pa.push_back(a);
            S.pu.push_back(u);
            S.pd.push_back(dmin);
            S.pc.push_back(d);
            S.pg.push_back(g);
        });
    }
}

// (P, C) of one pose: _penalty. kind 0: the start, 1: a translation by step, 2: a rotation
// by rot, after prior moves.
template <class T>
inline void penalty(const SweepArgs<T>& A, double cx, double cy, double cz, const double* r,
                    int64_t n, double margin, bool must_fit, const Scratch& S, const double* rho,
                    int64_t prior, double step, double rot, int kind, double& P, double& C) {
    double total = 0.0;
    double outside = 0.0;
    for (int64_t i = 0; i < n; ++i) {
        const double d = trilinear(A.sdf, cx + r[3 * i], cy + r[3 * i + 1], cz + r[3 * i + 2]);
        total -= d;
        if (must_fit && d > -margin) outside += d + margin;
    }
    double over = 0.0;
    const int64_t n_pairs = int64_t(S.pa.size());
    const int64_t* pa = S.pa.data();
    const int64_t* pu = S.pu.data();
    const double* pd = S.pd.data();
    const double* pc = S.pc.data();
    const double* p = A.points;
    for (int64_t k = 0; k < n_pairs; ++k) {
        const int64_t a = pa[k];
        if (kind) {
            const double ra = rho[a];
            const double shift =
                double(prior) * std::max(step, ra * rot) + (kind == 1 ? step : ra * rot);
            if (pc[k] - shift >= pd[k]) continue;
        }
        const double* q = p + 3 * pu[k];
        const double* ra = r + 3 * a;
        const double d = seg_dist(cx + ra[0], cy + ra[1], cz + ra[2], cx + ra[3], cy + ra[4],
                                  cz + ra[5], q[0], q[1], q[2], q[3], q[4], q[5]);
        if (d < pd[k]) over += pd[k] - d;
    }
    P = over + outside;
    C = total;
}

// Up to k_moves of the 12-move search for fiber f against the others where they are now:
// _free_one. Returns the moves made.
template <class T>
int64_t free_one(const SweepArgs<T>& A, int64_t f, int64_t mid, double step, double rot_step,
                 double margin, bool must_fit, const double* spin, Scratch& S) {
    // A fiber that keeps its orientation (spin: its own unit axis) turns only about it.
    const int n_moves = spin ? 8 : 12;
    const int64_t s = A.off[f], e = A.off[f + 1];
    const int64_t n = e - s;
    double* p = A.points;
    pairs(A, s, e, f, S);
    const int64_t n_pairs = int64_t(S.pa.size());
    double cx = p[3 * (s + mid)], cy = p[3 * (s + mid) + 1], cz = p[3 * (s + mid) + 2];
    S.r.resize(size_t(3 * n));
    S.rho.resize(size_t(n));
    S.cand.resize(size_t(3 * n));
    S.best_r.resize(size_t(3 * n));
    double* __restrict__ r = S.r.data();
    double* __restrict__ rho = S.rho.data();
    double* __restrict__ cand = S.cand.data();
    double* __restrict__ best_r = S.best_r.data();
    for (int64_t i = 0; i < n; ++i) {
        r[3 * i] = p[3 * (s + i)] - cx;
        r[3 * i + 1] = p[3 * (s + i) + 1] - cy;
        r[3 * i + 2] = p[3 * (s + i) + 2] - cz;
    }
    // How far each segment's vertices are from the middle vertex (rigid moves keep it).
    for (int64_t i = 0; i < n - 1; ++i) {
        const double* a = r + 3 * i;
        const double r0 = std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
        const double r1 = std::sqrt(a[3] * a[3] + a[4] * a[4] + a[5] * a[5]);
        rho[i] = std::max(r0, r1) * (1 + 1e-9);
    }
    const double cs = std::cos(rot_step), sn = std::sin(rot_step);
    double P, C;
    penalty(A, cx, cy, cz, r, n, margin, must_fit, S, rho, 0, step, rot_step, 0, P, C);
    int64_t moves = 0;
    while (moves < A.k_moves && P > 0.0) {
        double best_p = INF, best_c = -INF;
        int best_m = -1;
        for (int m = 0; m < n_moves; ++m) {
            double p_, c_;
            if (m < 6) {
                double tx, ty, tz;
                translated(cx, cy, cz, m, step, tx, ty, tz);
                penalty(A, tx, ty, tz, r, n, margin, must_fit, S, rho, moves, step, rot_step, 1,
                        p_, c_);
            } else {
                const double sign = m % 2 == 0 ? 1.0 : -1.0;
                turn(r, cand, n, spin ? 3 : (m - 6) / 2, spin, cs, sign * sn);
                penalty(A, cx, cy, cz, cand, n, margin, must_fit, S, rho, moves, step, rot_step,
                        2, p_, c_);
            }
            if (p_ < best_p || (p_ == best_p && c_ > best_c)) {
                best_p = p_;
                best_c = c_;
                best_m = m;
                if (m >= 6) std::copy(cand, cand + 3 * n, best_r);
            }
        }
        // best_m is -1 only where every penalty was NaN: numba's _translated(-1) kept the
        // centre (Python's -1 // 2 is -1, no axis).
        if (best_m >= 0 && best_m < 6) {
            translated(cx, cy, cz, best_m, step, cx, cy, cz);
        } else if (best_m >= 6) {
            std::copy(best_r, best_r + 3 * n, r);
        }
        P = best_p;
        moves += 1;
    }
    if (moves) {
        for (int64_t i = 0; i < n; ++i) {
            p[3 * (s + i)] = cx + r[3 * i];
            p[3 * (s + i) + 1] = cy + r[3 * i + 1];
            p[3 * (s + i) + 2] = cz + r[3 * i + 2];
        }
        // Every fiber within reach of the old or the new pose is in the pair list.
        set_flag(A.dirty + f);
        for (int64_t k = 0; k < n_pairs; ++k) set_flag(A.dirty + S.pg[size_t(k)]);
    }
    return moves;
}

// Threads that run one loop after another (the sweep's colours), started once for all of
// them: fn(lo, hi, slot) over contiguous chunks of 0 .. count, as ff::parallel_for, with slot
// the running thread's index (0: the calling thread) for its scratch space. The calling
// thread works too; between loops the others wait on a condition variable.
class Team {
  public:
    explicit Team(int threads) : size_(std::max(threads, 1)) {}
    Team(const Team&) = delete;
    Team& operator=(const Team&) = delete;
    ~Team() {
        {
            std::lock_guard<std::mutex> lock(m_);
            stop_ = true;
        }
        start_.notify_all();
        for (auto& t : workers_) t.join();
    }
    int size() const { return size_; }

    // On `threads` of the team's threads (1: the calling thread alone, at once).
    template <class F>
    void run(int64_t count, int threads, F&& fn) {
        const int n = int(std::min<int64_t>(std::min(threads, size_), count));
        if (count <= 0) return;
        if (n <= 1) {
            fn(int64_t(0), count, 0);
            interrupt_.poll();
            interrupt_.rethrow();
            return;
        }
        std::function<void(int64_t, int64_t, int)> job = std::forward<F>(fn);
        while (int(workers_.size()) < n - 1) {
            const int slot = int(workers_.size()) + 1;
            workers_.emplace_back([this, slot] { serve(slot); });
        }
        {
            std::lock_guard<std::mutex> lock(m_);
            job_ = &job;
            count_ = count;
            chunks_ = int64_t(n) * CHUNKS_PER_THREAD;
            next_.store(0);
            busy_ = int(workers_.size());
            ++generation_;
        }
        start_.notify_all();
        chunks(0);
        {
            std::unique_lock<std::mutex> lock(m_);
            done_.wait(lock, [this] { return busy_ == 0; });
            job_ = nullptr;
        }
        interrupt_.rethrow();  // the workers wait for the next loop, or for ~Team
    }

  private:
    void chunks(int slot) {
        while (!interrupt_.stopped()) {
            const int64_t c = next_.fetch_add(1);
            if (c >= chunks_) return;
            const int64_t lo = count_ * c / chunks_, hi = count_ * (c + 1) / chunks_;
            if (lo < hi) (*job_)(lo, hi, slot);
            if (slot == 0) interrupt_.poll();
        }
    }
    void serve(int slot) {
        Interrupt::mark_worker();
        uint64_t seen = 0;
        for (;;) {
            {
                std::unique_lock<std::mutex> lock(m_);
                start_.wait(lock, [&] { return stop_ || generation_ != seen; });
                if (stop_) return;
                seen = generation_;
            }
            chunks(slot);
            std::lock_guard<std::mutex> lock(m_);
            if (--busy_ == 0) done_.notify_one();
        }
    }

    const int size_;
    std::vector<std::thread> workers_;
    std::mutex m_;
    std::condition_variable start_, done_;
    uint64_t generation_ = 0;
    bool stop_ = false;
    int busy_ = 0;
    const std::function<void(int64_t, int64_t, int)>* job_ = nullptr;
    int64_t count_ = 0, chunks_ = 0;
    std::atomic<int64_t> next_{0};
    Interrupt interrupt_;  // the calling thread (slot 0) looks; a stop ends every loop
};

template <class T>
void sweep(F64 points, CF64 mids, CI64 offsets, CI64 fibers, CI64 block_start, CI64 colour_start,
           CI64 mid_index, CF64 steps, CF64 rot_steps, CF64 margins, CBool must_fit, CF64 reach,
           CI64 start, CI64 seg, CI64 fib, CF64 dat, CF64 lo, double cell, CI64 dims, CF64 pad,
           CF64 radii, double gap, Arr<const T> values, F64 origin, double h, int64_t k_moves,
           CF64 spin, Bool dirty, I64 moves, int64_t serial_below, int threads) {
    const double* sp = spin.shape(0) ? spin.data() : nullptr;  // as in fit_fibers
    const SweepArgs<T> A{points.data(), mids.data(), offsets.data(), reach.data(), radii.data(),
                         gap, make_hash(start, seg, fib, dat, lo, cell, dims, pad),
                         make_grid(values, origin, h), k_moves, dirty.data()};
    const int64_t* fb = fibers.data();
    const int64_t* bs = block_start.data();
    const int64_t* cs = colour_start.data();
    const int64_t* mid = mid_index.data();
    const double* st = steps.data();
    const double* rs = rot_steps.data();
    const double* mg = margins.data();
    const bool* mf = must_fit.data();
    int64_t* mv = moves.data();
    const int64_t n_colours = int64_t(colour_start.shape(0)) - 1;
    Team team(threads);  // its threads start at the first colour with enough work
    std::vector<Scratch> scratch(size_t(team.size()));
    for (int64_t c = 0; c < n_colours; ++c) {
        const int64_t b0 = cs[c], b1 = cs[c + 1];
        if (b1 <= b0) continue;
        int64_t work = 0;
        for (int64_t j = bs[b0]; j < bs[b1]; ++j) work += A.off[fb[j] + 1] - A.off[fb[j]];
        team.run(b1 - b0, threads_for(work, serial_below, threads),
                 [&](int64_t lo_, int64_t hi_, int slot) {
                     Scratch& S = scratch[size_t(slot)];
                     for (int64_t b = b0 + lo_; b < b0 + hi_; ++b) {
                         for (int64_t j = bs[b]; j < bs[b + 1]; ++j) {
                             const int64_t f = fb[j];
                             mv[j] = free_one(A, f, mid[f], st[f], rs[f], mg[f], mf[f],
                                              spin_of(sp, f), S);
                         }
                     }
                 });
    }
}

// --- protrusion and the collective relaxation ---------------------------------------------

template <class T>
void protrusion(CF64 points, CI64 offsets, CI64 which, CF64 margins, Arr<const T> values,
                F64 origin, double h, F64 out, int64_t serial_below, int threads) {
    const Grid<T> sdf = make_grid(values, origin, h);
    const double* __restrict__ p = points.data();
    const int64_t* off = offsets.data();
    const int64_t* wh = which.data();
    const double* mg = margins.data();
    double* o = out.data();
    const int64_t m = int64_t(which.shape(0));
    const int th = threads_for(vertices_of(off, wh, m), serial_below, threads);
    parallel_for(m, 2, th, [&](int64_t lo_, int64_t hi_) {
        for (int64_t t = lo_; t < hi_; ++t) {
            const int64_t f = wh[t];
            double acc = 0.0;
            for (int64_t v = off[f], v1 = off[f + 1]; v < v1; ++v) {
                const double d = trilinear(sdf, p[3 * v], p[3 * v + 1], p[3 * v + 2]);
                if (d > -mg[f]) acc += d + mg[f];
            }
            o[t] = acc;
        }
    });
}

// One contact in the normal equations of a rigid step: _add_row.
inline void add_row(double* A, double* b, double nx, double ny, double nz, double ax, double ay,
                    double az, double inv_len, double want, double w) {
    const double J[6] = {nx, ny, nz, (ay * nz - az * ny) * inv_len, (az * nx - ax * nz) * inv_len,
                         (ax * ny - ay * nx) * inv_len};
    for (int i = 0; i < 6; ++i) {
        const double ji = J[i] * w;
        b[i] += ji * want;
        for (int k = 0; k < 6; ++k) A[6 * i + k] += ji * J[k];
    }
}

// A x = b for a symmetric positive definite 6 x 6 A (Cholesky): _solve6.
inline void solve6(const double* A, const double* b, double* x) {
    double L[36] = {0.0};
    for (int i = 0; i < 6; ++i) {
        for (int k = 0; k <= i; ++k) {
            double acc = A[6 * i + k];
            for (int m = 0; m < k; ++m) acc -= L[6 * i + m] * L[6 * k + m];
            if (i == k) {
                L[6 * i + i] = std::sqrt(std::max(acc, 1e-300));
            } else {
                L[6 * i + k] = acc / L[6 * k + k];
            }
        }
    }
    double y[6];
    for (int i = 0; i < 6; ++i) {
        double acc = b[i];
        for (int m = 0; m < i; ++m) acc -= L[6 * i + m] * y[m];
        y[i] = acc / L[6 * i + i];
    }
    for (int i = 5; i >= 0; --i) {
        double acc = y[i];
        for (int m = i + 1; m < 6; ++m) acc -= L[6 * m + i] * x[m];
        x[i] = acc / L[6 * i + i];
    }
}

template <class T>
void relax_step(CF64 points, F64 out, CI64 offsets, CI64 mid_index, CI64 which, CF64 mids,
                CI64 start, CI64 seg, CI64 fib, CF64 dat, CF64 lo, double cell, CI64 dims,
                CF64 pad, CF64 radii, double scale, double gap, double extra, CF64 margins,
                CBool must_fit, Arr<const T> values, F64 origin, double h, CF64 cap,
                double damping, CF64 spin, F64 depth, Bool touched, Bool hit,
                int64_t serial_below, int threads) {
    const double* sp = spin.shape(0) ? spin.data() : nullptr;  // as in fit_fibers
    const Hash H = make_hash(start, seg, fib, dat, lo, cell, dims, pad);
    const Grid<T> sdf = make_grid(values, origin, h);
    const double eh = 0.5 * h;
    const double* __restrict__ P = points.data();
    double* __restrict__ O = out.data();
    const double* __restrict__ md = mids.data();
    const int64_t* off = offsets.data();
    const int64_t* mid = mid_index.data();
    const int64_t* wh = which.data();
    const double* rad = radii.data();
    const double* mg_ = margins.data();
    const bool* mf = must_fit.data();
    const double* cp = cap.data();
    double* dep = depth.data();
    bool* tch = touched.data();
    bool* ht = hit.data();
    const int64_t m = int64_t(which.shape(0));
    const int th = threads_for(vertices_of(off, wh, m), serial_below, threads);
    parallel_for(m, 2, th, [&](int64_t lo_, int64_t hi_) {
        for (int64_t t = lo_; t < hi_; ++t) {
            const int64_t f = wh[t];
            const int64_t s = off[f], e = off[f + 1];
            const int64_t cm = s + mid[f];
            const double cx = P[3 * cm], cy = P[3 * cm + 1], cz = P[3 * cm + 2];
            double ext = 0.0;
            for (int64_t i = s; i < e; ++i) {
                const double ex = P[3 * i] - cx, ey = P[3 * i + 1] - cy, ez = P[3 * i + 2] - cz;
                ext = std::max(ext, ex * ex + ey * ey + ez * ez);
            }
            ext = std::max(std::sqrt(ext), 1e-12);
            const double inv_len = 1.0 / ext;
            double A[36] = {0.0};
            double b[6] = {0.0};
            double en = 0.0;
            bool real = false;
            for_segment_pairs(H, P, md, f, s, e, gap + extra,
                              [&](int64_t v, int64_t g, const double* pu, double,
                                  const double* p, const double* pq, double d) {
                const double base = rad[f] + rad[g] + gap;
                const double dmin = scale * (rad[f] + rad[g]) + gap + extra;
                if (d >= dmin) return;
                if (d < base) real = true;
                set_flag(ht + f);
                set_flag(ht + g);
                double n[3];
                contact_normal(pq, d, P + 3 * v, pu, f > g, n);
                const double over = dmin - d;
                en += over * over;
                add_row(A, b, n[0], n[1], n[2], p[0] - cx, p[1] - cy, p[2] - cz, inv_len,
                        0.5 * over, 1.0);
            });
            if (mf[f]) {
                const double mgf = mg_[f];
                for (int64_t i = s; i < e; ++i) {
                    const double x = P[3 * i], y = P[3 * i + 1], z = P[3 * i + 2];
                    const double dv = trilinear(sdf, x, y, z);
                    const double over = dv + mgf + extra;
                    if (over <= 0.0) continue;
                    if (dv + mgf > 0.0) real = true;
                    set_flag(ht + f);
                    const double gx = trilinear(sdf, x + eh, y, z) - trilinear(sdf, x - eh, y, z);
                    const double gy = trilinear(sdf, x, y + eh, z) - trilinear(sdf, x, y - eh, z);
                    const double gz = trilinear(sdf, x, y, z + eh) - trilinear(sdf, x, y, z - eh);
                    const double gn = std::sqrt(gx * gx + gy * gy + gz * gz);
                    if (gn < 1e-12) continue;
                    en += over * over;
                    // The wall does not move: the whole depth, and weighed up.
                    add_row(A, b, -gx / gn, -gy / gn, -gz / gn, x - cx, y - cy, z - cz, inv_len,
                            over, 4.0);
                }
            }
            dep[t] = en;
            tch[t] = real;
            if (en == 0.0) {
                for (int64_t i = 3 * s; i < 3 * e; ++i) O[i] = P[i];
                continue;
            }
            // Levenberg-Marquardt damping: a straight fiber cannot turn about its own axis.
            double tr = 0.0;
            for (int i = 0; i < 6; ++i) tr += A[7 * i];
            for (int i = 0; i < 6; ++i) A[7 * i] += 0.1 * A[7 * i] + 1e-3 * tr / 6 + 1e-12;
            double x6[6];
            solve6(A, b, x6);
            double tx = damping * x6[0], ty = damping * x6[1], tz = damping * x6[2];
            double wx = damping * x6[3] * inv_len, wy = damping * x6[4] * inv_len,
                   wz = damping * x6[5] * inv_len;
            if (const double* u = spin_of(sp, f)) {  // it turns only about its own axis
                const double w = wx * u[0] + wy * u[1] + wz * u[2];
                wx = w * u[0];
                wy = w * u[1];
                wz = w * u[2];
            }
            double ang = std::sqrt(wx * wx + wy * wy + wz * wz);
            const double most = std::sqrt(tx * tx + ty * ty + tz * tz) + ang * ext;
            if (most > cp[f]) {
                const double k_ = cp[f] / most;
                tx = k_ * tx;
                ty = k_ * ty;
                tz = k_ * tz;
                wx = k_ * wx;
                wy = k_ * wy;
                wz = k_ * wz;
                ang = k_ * ang;
            }
            // Rodrigues' rotation about the middle vertex, then the translation.
            double kx, ky, kz, ca, sa;
            if (ang > 0.0) {
                kx = wx / ang;
                ky = wy / ang;
                kz = wz / ang;
                ca = std::cos(ang);
                sa = std::sin(ang);
            } else {
                kx = 1.0;
                ky = 0.0;
                kz = 0.0;
                ca = 1.0;
                sa = 0.0;
            }
            for (int64_t i = s; i < e; ++i) {
                const double rx = P[3 * i] - cx, ry = P[3 * i + 1] - cy, rz = P[3 * i + 2] - cz;
                const double kd = kx * rx + ky * ry + kz * rz;
                const double crx = ky * rz - kz * ry, cry = kz * rx - kx * rz,
                             crz = kx * ry - ky * rx;
                O[3 * i] = cx + tx + rx * ca + crx * sa + kx * kd * (1.0 - ca);
                O[3 * i + 1] = cy + ty + ry * ca + cry * sa + ky * kd * (1.0 - ca);
                O[3 * i + 2] = cz + tz + rz * ca + crz * sa + kz * kd * (1.0 - ca);
            }
        }
    });
}

// --- the segment helpers, for the tests ------------------------------------------------------

void seg_dist_many(CF64 p0, CF64 p1, CF64 q0, CF64 q1, F64 out) {
    const double *a = p0.data(), *b = p1.data(), *c = q0.data(), *d = q1.data();
    double* o = out.data();
    const int64_t n = int64_t(out.shape(0));
    for (int64_t i = 0; i < n; ++i) {
        o[i] = seg_dist(a[3 * i], a[3 * i + 1], a[3 * i + 2], b[3 * i], b[3 * i + 1], b[3 * i + 2],
                        c[3 * i], c[3 * i + 1], c[3 * i + 2], d[3 * i], d[3 * i + 1], d[3 * i + 2]);
    }
}

void seg_closest_many(CF64 p0, CF64 p1, CF64 q0, CF64 q1, F64 s, F64 t) {
    const double *a = p0.data(), *b = p1.data(), *c = q0.data(), *d = q1.data();
    double* so = s.data();
    double* to = t.data();
    const int64_t n = int64_t(s.shape(0));
    for (int64_t i = 0; i < n; ++i) {
        seg_closest(a[3 * i], a[3 * i + 1], a[3 * i + 2], b[3 * i], b[3 * i + 1], b[3 * i + 2],
                    c[3 * i], c[3 * i + 1], c[3 * i + 2], d[3 * i], d[3 * i + 1], d[3 * i + 2],
                    so[i], to[i]);
    }
}

}  // namespace

void register_contact_kernels(nb::module_& m) {
    auto release = nb::call_guard<nb::gil_scoped_release>();
    m.def("contact_midpoints", &midpoints, release);
    m.def("contact_bounds", &bounds, release);
    m.def("contact_segment_hash", &segment_hash, release);
    m.def("contact_overlap_state", &overlap_state, release);
    m.def("contact_pose_overlap", &pose_overlap, release);
    m.def("contact_conflict_graph", &conflict_graph);  // releases the GIL itself
    m.def("contact_independent_set", &independent_set, release);
    m.def("contact_sweep", &sweep<float>, release);
    m.def("contact_sweep", &sweep<double>, release);
    m.def("contact_protrusion", &protrusion<float>, release);
    m.def("contact_protrusion", &protrusion<double>, release);
    m.def("contact_relax_step", &relax_step<float>, release);
    m.def("contact_relax_step", &relax_step<double>, release);
    m.def("contact_seg_dist", &seg_dist_many, release);
    m.def("contact_seg_closest", &seg_closest_many, release);
}

}  // namespace ff
