// Port of fiberfill/_kernels.py's numba kernels: the grid sample, the fit, placement's
// posing, the crimp, the coverage hash (see common.hpp for the rules).
//
// Every kernel keeps the numba code's operations in its order. Where numba's Python
// semantics differ from C++'s (floor division and modulo of a negative move index, int() of
// a float too large or NaN), the helpers below give numba's result on x86-64 without
// undefined behaviour. The Python wrappers in _kernels.py check shapes, dtypes and index
// bounds before they call in.
#include "common.hpp"

#include <limits>
#include <stdexcept>

namespace ff {

// Below this many points a kernel runs on one thread (the Python SERIAL_BELOW).
constexpr int64_t SERIAL_BELOW = int64_t(1) << 18;

using CF64 = Arr<const double>;
using CI64 = Arr<const int64_t>;

namespace {

// Python's int(x) of a float as numba compiles it on x86-64 (cvttsd2si): truncation, and
// INT64_MIN where the value is NaN or beyond int64 (C++'s conversion would be undefined).
inline int64_t trunc_i64(double x) {
    if (x >= -9223372036854775808.0 && x < 9223372036854775808.0) return int64_t(x);
    return std::numeric_limits<int64_t>::min();
}

// a + b wrapping around as numba's int64 arithmetic does (no signed overflow).
inline int64_t wadd(int64_t a, int64_t b) { return int64_t(uint64_t(a) + uint64_t(b)); }

// Python's m // 2 and m % 2 (floor; the fit's move index is -1 when no move scored).
inline int64_t py_div2(int64_t m) { return m >= 0 ? m / 2 : -((1 - m) / 2); }
inline int64_t py_mod2(int64_t m) { return m & 1; }

// _kernels._translated with Python's // and % (for m = -1: the centre unchanged).
inline void translated_py(double cx, double cy, double cz, int64_t m, double step, double& tx,
                          double& ty, double& tz) {
    const double d = py_mod2(m) == 0 ? step : -step;
    const int64_t axis = py_div2(m);
    tx = axis == 0 ? cx + d : cx;
    ty = axis == 1 ? cy + d : cy;
    tz = axis == 2 ? cz + d : cz;
}

// range(int(x) - 1)'s count for the fit's back-out: a count numba would have taken from
// a NaN or infinite ratio (a zero step) runs no step here instead of near-forever.
inline int64_t back_out_steps(double x) {
    if (!(x >= -9.0e18 && x < 9.0e18)) return 0;
    return int64_t(x) - 1;
}

}  // namespace

// out (N,) = trilinear samples of values (nx, ny, nz) at points (N, 3).
template <class T>
void sample_grid(Arr<const T> values, F64 origin, double h, F64 points, F64 out, int threads) {
    const Grid<T> g = make_grid(values, origin, h);
    const double* p = points.data();
    double* o = out.data();
    parallel_for(int64_t(points.shape(0)), SERIAL_BELOW, threads, [&](int64_t lo, int64_t hi) {
        for (int64_t i = lo; i < hi; ++i) o[i] = trilinear(g, p[3 * i], p[3 * i + 1], p[3 * i + 2]);
    });
}

// ---- fiber_worst (_worst_range) --------------------------------------------------------

// np.searchsorted(a, key) (side left) as numba compiles it for one key: the same probes,
// so an unsorted `pick` gives numba's index too.
inline int64_t searchsorted_left(const int64_t* a, int64_t n, int64_t key) {
    int64_t lo = 0, hi = n;
    while (lo < hi) {
        const int64_t mid = lo + ((hi - lo) >> 1);
        if (a[mid] < key)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo;
}

template <class T>
void fiber_worst(Arr<const T> values, F64 origin, double h, CF64 points, CI64 offsets,
                 CF64 margins, double near, CI64 pick, bool pick_all, F64 worst, I64 inside,
                 Bool mask, F64 picked, int64_t serial_below, int threads) {
    const Grid<T> g = make_grid(values, origin, h);
    const double* p = points.data();
    const int64_t* off = offsets.data();
    const double* mg = margins.data();
    const int64_t* pk = pick.data();
    const int64_t npick = int64_t(pick.shape(0));
    double* w_out = worst.data();
    int64_t* in_out = inside.data();
    bool* mk = mask.data();
    const bool keep = mask.shape(0) > 0;
    double* pd = picked.data();
    const int64_t nf = int64_t(offsets.shape(0)) - 1;
    parallel_for(nf, serial_below, threads, [&](int64_t lo, int64_t hi) {
        int64_t j = searchsorted_left(pk, npick, off[lo]);  // the first picked vertex here
        for (int64_t f = lo; f < hi; ++f) {
            double w = -std::numeric_limits<double>::infinity();
            int64_t c = 0;
            const double m = mg[f];
            for (int64_t v = off[f]; v < off[f + 1]; ++v) {
                const double d = trilinear(g, p[3 * v], p[3 * v + 1], p[3 * v + 2]);
                if (d <= 0.0) ++c;
                if (d + m > w) w = d + m;
                if (keep) mk[v] = std::fabs(d) <= near;
                if (pick_all) {
                    pd[v] = d;
                } else if (j < npick && pk[j] == v) {
                    pd[j] = d;
                    ++j;
                }
            }
            w_out[f] = w;
            in_out[f] = c;
        }
    });
}

// ---- fit_fibers (_fit_range, _fit_one, _score) ---------------------------------------------

// A coarse level turns by at most this many radians a move (the Python COARSE_ROT_STEP_MAX).
constexpr double COARSE_ROT_STEP_MAX = 0.5;

namespace {

// One pose the search has had at this level: centre and rotation (row-major).
struct Pose {
    double c[3];
    double R[9];
};

// Scratch of one chunk of fibers, reused fiber after fiber (no allocation a fiber once it
// has grown to the chunk's longest fiber and longest search).
struct FitScratch {
    std::vector<double> rows;  // r, cand, best_r: 3 x (n, 3)
    std::vector<Pose> seen;
};

struct Score {
    double total, worst;
    int64_t inside;
};

// _score: C = -sum sdf, the largest sdf and the vertices inside by `margin` of the pose
// centre c + rows r (n, 3).
template <class T>
inline Score score(const Grid<T>& g, double cx, double cy, double cz, const double* __restrict__ r,
                   int64_t n, double margin) {
    double total = 0.0, worst = -1e300;
    int64_t inside = 0;
    for (int64_t i = 0; i < n; ++i) {
        const double d = trilinear(g, cx + r[3 * i], cy + r[3 * i + 1], cz + r[3 * i + 2]);
        total -= d;
        if (d > worst) worst = d;
        if (d <= -margin) ++inside;
    }
    return Score{total, worst, inside};
}

inline void push_pose(std::vector<Pose>& seen, double cx, double cy, double cz, const double* R) {
    Pose p;
    p.c[0] = cx;
    p.c[1] = cy;
    p.c[2] = cz;
    for (int a = 0; a < 9; ++a) p.R[a] = R[a];
    seen.push_back(p);
}

// _fit_one: the greedy 12-move search for the fiber of vertices s .. e (paper §3.2.2), once
// per entry of levels, coarse to fine, with the hand-over and back-out of the numba code;
// updates its vertices, writes its row of hist (H entries), returns moves and status.
template <class T>
void fit_one(double* __restrict__ points, int64_t s, int64_t e, int64_t mid, double step,
             double rot_step, double margin, const Grid<T>& g, int64_t max_moves,
             const double* levels, int64_t n_levels, int32_t* hist, int64_t H, FitScratch& sc,
             const double* spin, int64_t& moves_out, int8_t& status_out) {
    const int64_t n = e - s;
    // A fiber that keeps its orientation (spin: its own unit axis) turns only about it.
    const int n_turns = spin ? 2 : 6;
    double cx = points[3 * (s + mid)], cy = points[3 * (s + mid) + 1],
           cz = points[3 * (s + mid) + 2];
    if (sc.rows.size() < size_t(9 * n)) sc.rows.resize(size_t(9 * n));
    double* r = sc.rows.data();
    double* cand = r + 3 * n;
    double* best_r = cand + 3 * n;
    for (int64_t i = 0; i < n; ++i) {
        r[3 * i] = points[3 * (s + i)] - cx;
        r[3 * i + 1] = points[3 * (s + i) + 1] - cy;
        r[3 * i + 2] = points[3 * (s + i) + 2] - cz;
    }
    Score sc0 = score(g, cx, cy, cz, r, n, margin);
    double worst = sc0.worst;
    int64_t inside = sc0.inside;
    if (H > 0) hist[0] = int32_t(inside);
    if (worst <= -margin) {
        for (int64_t k = 1; k < H; ++k) hist[k] = int32_t(inside);
        moves_out = 0;
        status_out = 0;
        return;
    }
    double R[9] = {1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0};
    double nR[9], tmp[9];
    std::vector<Pose>& seen = sc.seen;
    int64_t moves = 0;
    int status = 2;
    const int64_t last = n_levels - 1;
    const double fstep = step * levels[last];
    const double frot = rot_step * levels[last];
    for (int64_t level = 0; level < n_levels; ++level) {
        const double lstep = step * levels[level];
        double lrot = rot_step * levels[level];
        if (levels[level] > 1.0) lrot = std::max(rot_step, std::min(lrot, COARSE_ROT_STEP_MAX));
        const double cs = std::cos(lrot), sn = std::sin(lrot);
        const double tol_c = 1e-3 * lstep;
        const double tol_R = 1e-3 * lrot;
        // Poses are remembered per level: each level has its own lattice of moves.
        seen.clear();
        push_pose(seen, cx, cy, cz, R);
        status = 2;
        while (moves < max_moves) {
            // Within a finest step of fitting, a coarse level hands over to the fine search.
            if (level < last && worst + margin < fstep) break;
            double best = -1e300;
            int64_t best_move = -1;
            double best_worst = 0.0;
            int64_t best_inside = 0;
            // Six translations: +-step along x, y, z.
            for (int m = 0; m < 6; ++m) {
                double tx, ty, tz;
                translated(cx, cy, cz, m, lstep, tx, ty, tz);
                const Score t = score(g, tx, ty, tz, r, n, margin);
                if (t.total > best) {
                    best = t.total;
                    best_move = m;
                    best_worst = t.worst;
                    best_inside = t.inside;
                }
            }
            // Six rotations: +-rot_step about x, y, z through the middle vertex (two about
            // the fiber's own axis where it keeps its orientation).
            for (int m = 6; m < 6 + n_turns; ++m) {
                const int axis = spin ? 3 : (m - 6) / 2;
                const double sign = m % 2 == 0 ? 1.0 : -1.0;
                turn(r, cand, n, axis, spin, cs, sign * sn);
                const Score t = score(g, cx, cy, cz, cand, n, margin);
                if (t.total > best) {
                    best = t.total;
                    best_move = m;
                    best_worst = t.worst;
                    best_inside = t.inside;
                    std::swap(cand, best_r);  // numba copied cand into best_r
                }
            }
            // The pose the best move leads to.
            double ncx = cx, ncy = cy, ncz = cz;
            const double* nRp = R;
            if (best_move < 6) {
                translated_py(cx, cy, cz, best_move, lstep, ncx, ncy, ncz);
            } else {
                const int axis = spin ? 3 : int((best_move - 6) / 2);
                const double sign = best_move % 2 == 0 ? 1.0 : -1.0;
                turn_matrix(R, nR, axis, spin, cs, sign * sn);
                nRp = nR;
            }
            // The paper's rule: a move back to a pose already had means it can never fit.
            bool repeated = false;
            for (const Pose& p : seen) {
                if (std::fabs(p.c[0] - ncx) < tol_c && std::fabs(p.c[1] - ncy) < tol_c &&
                    std::fabs(p.c[2] - ncz) < tol_c) {
                    bool same = true;
                    for (int a = 0; a < 9; ++a) {
                        if (std::fabs(p.R[a] - nRp[a]) > tol_R) {
                            same = false;
                            break;
                        }
                    }
                    if (same) {
                        repeated = true;
                        break;
                    }
                }
            }
            if (repeated) {
                status = 1;
                break;
            }
            cx = ncx;
            cy = ncy;
            cz = ncz;
            if (best_move >= 6) {
                for (int a = 0; a < 9; ++a) R[a] = nR[a];
                std::swap(r, best_r);  // numba copied best_r into r
            }
            ++moves;
            push_pose(seen, cx, cy, cz, R);
            inside = best_inside;
            worst = best_worst;
            if (best_worst <= -margin) {
                status = 0;
                if (level < last) {
                    // A coarse move brought it inside: back it out the way it came, a fine
                    // step at a time, while it stays inside.
                    if (best_move < 6) {
                        const int64_t axis = py_div2(best_move);
                        const double back = py_mod2(best_move) == 0 ? -fstep : fstep;
                        const int64_t count = back_out_steps(lstep / fstep + 0.5);
                        for (int64_t k = 0; k < count; ++k) {
                            const double tx = axis == 0 ? cx + back : cx;
                            const double ty = axis == 1 ? cy + back : cy;
                            const double tz = axis == 2 ? cz + back : cz;
                            const Score t = score(g, tx, ty, tz, r, n, margin);
                            if (t.worst > -margin) break;
                            cx = tx;
                            cy = ty;
                            cz = tz;
                            inside = t.inside;
                        }
                    } else {
                        const int axis = spin ? 3 : int((best_move - 6) / 2);
                        const double sign = best_move % 2 == 0 ? 1.0 : -1.0;
                        const double fc = std::cos(frot), fs = -sign * std::sin(frot);
                        const int64_t count = back_out_steps(lrot / frot + 0.5);
                        for (int64_t k = 0; k < count; ++k) {
                            turn(r, cand, n, axis, spin, fc, fs);
                            const Score t = score(g, cx, cy, cz, cand, n, margin);
                            if (t.worst > -margin) break;
                            std::swap(r, cand);  // numba copied cand into r
                            turn_matrix(R, tmp, axis, spin, fc, fs);
                            for (int a = 0; a < 9; ++a) R[a] = tmp[a];
                            inside = t.inside;
                        }
                    }
                }
            }
            if (moves < H) hist[moves] = int32_t(inside);
            if (status == 0) break;
        }
        if (status == 0 || moves >= max_moves) break;
    }
    for (int64_t k = moves + 1; k < H; ++k) hist[k] = int32_t(inside);
    for (int64_t i = 0; i < n; ++i) {
        points[3 * (s + i)] = cx + r[3 * i];
        points[3 * (s + i) + 1] = cy + r[3 * i + 1];
        points[3 * (s + i) + 2] = cz + r[3 * i + 2];
    }
    moves_out = moves;
    status_out = int8_t(status);
}

}  // namespace

// Fewer fibers than this are fitted on one thread (the Python SERIAL_FIBERS_BELOW).
constexpr int64_t SERIAL_FIBERS_BELOW = 256;

template <class T>
void fit_fibers(F64 points, CI64 offsets, CI64 which, CI64 mids, CF64 steps, CF64 rot_steps,
                CF64 margins, Arr<const T> values, F64 origin, double h, int64_t max_moves,
                CF64 levels, I32 hist, CF64 spin, I64 moves, I8 status, int threads) {
    const Grid<T> g = make_grid(values, origin, h);
    // spin (F, 3): each fiber's own axis where it keeps its orientation (a zero row: free);
    // (0, 3): every fiber free.
    const double* sp = spin.shape(0) ? spin.data() : nullptr;
    double* p = points.data();
    const int64_t* off = offsets.data();
    const int64_t* wh = which.data();
    const int64_t* md = mids.data();
    const double* st = steps.data();
    const double* rs = rot_steps.data();
    const double* mg = margins.data();
    const double* lv = levels.data();
    const int64_t n_levels = int64_t(levels.shape(0));
    int32_t* hs = hist.data();
    const int64_t H = int64_t(hist.shape(1));
    int64_t* mv = moves.data();
    int8_t* ss = status.data();
    parallel_for(int64_t(which.shape(0)), SERIAL_FIBERS_BELOW, threads,
                 [&](int64_t lo, int64_t hi) {
                     FitScratch sc;
                     sc.seen.reserve(64);
                     for (int64_t t = lo; t < hi; ++t) {
                         const int64_t f = wh[t];
                         fit_one(p, off[f], off[f + 1], md[f], st[f], rs[f], mg[f], g,
                                 max_moves, lv, n_levels, hs + t * H, H, sc, spin_of(sp, f),
                                 mv[t], ss[t]);
                     }
                 });
}

// ---- pose_fibers (_pose_range, _pose_one) --------------------------------------------------

// out may be local itself: each fiber reads its middle vertex before it writes, and each
// vertex is read before it is written (no __restrict__ here).
void pose_fibers(CF64 local, CI64 offsets, CI64 mids, CF64 centers, CF64 rotations, F64 out,
                 int64_t serial_below, int threads) {
    const double* L = local.data();
    const int64_t* off = offsets.data();
    const int64_t* md = mids.data();
    const double* C = centers.data();
    const double* Rs = rotations.data();
    double* o = out.data();
    parallel_for(int64_t(offsets.shape(0)) - 1, serial_below, threads, [&](int64_t lo, int64_t hi) {
        for (int64_t f = lo; f < hi; ++f) {
            const int64_t s = off[f], e = off[f + 1];
            if (s == e) continue;  // no vertex to write (and no middle vertex to read)
            const int64_t m = s + md[f];
            const double mx = L[3 * m], my = L[3 * m + 1], mz = L[3 * m + 2];
            const double* R = Rs + 9 * f;
            const double c0 = C[3 * f], c1 = C[3 * f + 1], c2 = C[3 * f + 2];
            for (int64_t v = s; v < e; ++v) {
                const double x = L[3 * v] - mx, y = L[3 * v + 1] - my, z = L[3 * v + 2] - mz;
                o[3 * v] = c0 + R[0] * x + R[1] * y + R[2] * z;
                o[3 * v + 1] = c1 + R[3] * x + R[4] * y + R[5] * z;
                o[3 * v + 2] = c2 + R[6] * x + R[7] * y + R[8] * z;
            }
        }
    });
}

// ---- crimp_polylines (_crimp_range) ---------------------------------------------------------

// out (F * n, 3), every entry written: theta, phi (F, J) with J >= n - 2, seg (F,), n >= 2.
void crimp_polylines(CF64 theta, CF64 phi, CF64 seg, int64_t n, F64 out, int64_t serial_below,
                     int threads) {
    const double* th = theta.data();
    const double* ph = phi.data();
    const int64_t J = int64_t(theta.shape(1));
    const double* sg = seg.data();
    double* o = out.data();
    parallel_for(int64_t(theta.shape(0)), serial_below, threads, [&](int64_t lo, int64_t hi) {
        for (int64_t f = lo; f < hi; ++f) {
            // The frame's columns: x, y (the segment direction), z.
            double a0 = 1.0, a1 = 0.0, a2 = 0.0;
            double b0 = 0.0, b1 = 1.0, b2 = 0.0;
            double c0 = 0.0, c1 = 0.0, c2 = 1.0;
            const int64_t base = f * n;
            const double s = sg[f];
            o[3 * base] = o[3 * base + 1] = o[3 * base + 2] = 0.0;
            o[3 * (base + 1)] = 0.0;
            o[3 * (base + 1) + 1] = s;
            o[3 * (base + 1) + 2] = 0.0;
            for (int64_t j = 0; j < n - 2; ++j) {
                const double ct = std::cos(th[f * J + j]), st = std::sin(th[f * J + j]);
                const double cp = std::cos(ph[f * J + j]), sp = std::sin(ph[f * J + j]);
                // M = R_y(phi) R_z(theta); new columns = F @ M[:, k].
                const double m00 = cp * ct, m01 = -cp * st, m02 = sp;
                const double m10 = st, m11 = ct, m12 = 0.0;
                const double m20 = -sp * ct, m21 = sp * st, m22 = cp;
                const double na0 = a0 * m00 + b0 * m10 + c0 * m20;
                const double na1 = a1 * m00 + b1 * m10 + c1 * m20;
                const double na2 = a2 * m00 + b2 * m10 + c2 * m20;
                const double nb0 = a0 * m01 + b0 * m11 + c0 * m21;
                const double nb1 = a1 * m01 + b1 * m11 + c1 * m21;
                const double nb2 = a2 * m01 + b2 * m11 + c2 * m21;
                const double nc0 = a0 * m02 + b0 * m12 + c0 * m22;
                const double nc1 = a1 * m02 + b1 * m12 + c1 * m22;
                const double nc2 = a2 * m02 + b2 * m12 + c2 * m22;
                a0 = na0, a1 = na1, a2 = na2, b0 = nb0, b1 = nb1, b2 = nb2;
                c0 = nc0, c1 = nc1, c2 = nc2;
                const int64_t v = base + j + 2;
                o[3 * v] = o[3 * (v - 1)] + s * b0;
                o[3 * v + 1] = o[3 * (v - 1) + 1] + s * b1;
                o[3 * v + 2] = o[3 * (v - 1) + 2] + s * b2;
            }
        }
    });
}

// ---- covered (_hash_points, _cell_sort, _covered_range) -------------------------------------

namespace {

// Beyond this many cells the hash would not fit in memory (numba would have tried).
constexpr int64_t MAX_CELLS = int64_t(1) << 34;

// _cell_sort: counting sort of points (N, 3) into the cells: start (C + 1,), order (N,).
void cell_sort(const double* P, int64_t n, const double* lo, double inv_cell, const int64_t* dims,
               std::vector<int64_t>& start, std::vector<int64_t>& order) {
    const int64_t ncell = dims[0] * dims[1] * dims[2];
    std::vector<int64_t> key(static_cast<size_t>(n));
    start.assign(size_t(ncell + 1), 0);  // counting_sort fills it
    for (int64_t p = 0; p < n; ++p) {
        const int64_t i = std::min(std::max(trunc_i64((P[3 * p] - lo[0]) * inv_cell), int64_t(0)),
                                   dims[0] - 1);
        const int64_t j = std::min(
            std::max(trunc_i64((P[3 * p + 1] - lo[1]) * inv_cell), int64_t(0)), dims[1] - 1);
        const int64_t k = std::min(
            std::max(trunc_i64((P[3 * p + 2] - lo[2]) * inv_cell), int64_t(0)), dims[2] - 1);
        key[size_t(p)] = (i * dims[1] + j) * dims[2] + k;
    }
    counting_sort(key.data(), n, ncell, start.data(), key.data());  // key becomes each row
    order.resize(size_t(n));
    for (int64_t p = 0; p < n; ++p) order[size_t(key[size_t(p)])] = p;
}

}  // namespace

// out (Q,) = whether some row of points (N, 3) (N >= 1) lies within distance (> 0) of each
// query (Q, 3), through a uniform hash of the points in cells of that side.
void covered(CF64 points, CF64 queries, double distance, Bool out, int threads) {
    const double* P = points.data();
    const double* Q = queries.data();
    const int64_t n = int64_t(points.shape(0)), nq = int64_t(queries.shape(0));
    bool* o = out.data();
    // _hash_points: the box of both point sets, widened by distance, in cells of that side.
    double lo[3], hi[3];
    for (int a = 0; a < 3; ++a) lo[a] = hi[a] = P[a];
    for (const auto& rows : {std::make_pair(P, n), std::make_pair(Q, nq)}) {
        for (int64_t p = 0; p < rows.second; ++p) {
            for (int a = 0; a < 3; ++a) {
                lo[a] = std::min(lo[a], rows.first[3 * p + a]);
                hi[a] = std::max(hi[a], rows.first[3 * p + a]);
            }
        }
    }
    for (int a = 0; a < 3; ++a) {
        lo[a] -= distance;
        hi[a] += distance;
    }
    const double inv = 1.0 / distance;
    int64_t dims[3];
    for (int a = 0; a < 3; ++a) dims[a] = std::max(int64_t(1), wadd(trunc_i64((hi[a] - lo[a]) * inv), 1));
    int64_t cells = 1;
    for (int a = 0; a < 3; ++a) {
        if (dims[a] > MAX_CELLS || __builtin_mul_overflow(cells, dims[a], &cells) ||
            cells > MAX_CELLS)
            throw std::invalid_argument(
                "covered: the points' box holds too many cells of side `distance` for the hash "
                "(a larger distance, or points nearer together, is needed)");
    }
    std::vector<int64_t> start, order;
    cell_sort(P, n, lo, inv, dims, start, order);
    const int64_t* st = start.data();
    const int64_t* od = order.data();
    const double d2 = distance * distance;
    parallel_for(nq, int64_t(1) << 14, threads, [&](int64_t a, int64_t b) {
        for (int64_t t = a; t < b; ++t) {
            const double qx = Q[3 * t], qy = Q[3 * t + 1], qz = Q[3 * t + 2];
            const int64_t ci = trunc_i64((qx - lo[0]) * inv);
            const int64_t cj = trunc_i64((qy - lo[1]) * inv);
            const int64_t ck = trunc_i64((qz - lo[2]) * inv);
            bool hit = false;
            const int64_t i1 = std::min(wadd(ci, 2), dims[0]);
            const int64_t j1 = std::min(wadd(cj, 2), dims[1]);
            const int64_t k1 = std::min(wadd(ck, 2), dims[2]);
            for (int64_t i = std::max(wadd(ci, -1), int64_t(0)); i < i1 && !hit; ++i) {
                for (int64_t j = std::max(wadd(cj, -1), int64_t(0)); j < j1 && !hit; ++j) {
                    for (int64_t k = std::max(wadd(ck, -1), int64_t(0)); k < k1 && !hit; ++k) {
                        const int64_t c = (i * dims[1] + j) * dims[2] + k;
                        for (int64_t u = st[c]; u < st[c + 1]; ++u) {
                            const int64_t p = od[u];
                            const double dx = P[3 * p] - qx;
                            const double dy = P[3 * p + 1] - qy;
                            const double dz = P[3 * p + 2] - qz;
                            if (dx * dx + dy * dy + dz * dz <= d2) {
                                hit = true;
                                break;
                            }
                        }
                    }
                }
            }
            o[t] = hit;
        }
    });
}

void register_kernels(nb::module_& m) {
    auto release = nb::call_guard<nb::gil_scoped_release>();
    m.def("sample_grid", &sample_grid<float>, release);
    m.def("sample_grid", &sample_grid<double>, release);
    m.def("fiber_worst", &fiber_worst<float>, release);
    m.def("fiber_worst", &fiber_worst<double>, release);
    m.def("fit_fibers", &fit_fibers<float>, release);
    m.def("fit_fibers", &fit_fibers<double>, release);
    m.def("pose_fibers", &pose_fibers, release);
    m.def("crimp_polylines", &crimp_polylines, release);
    m.def("covered", &covered, release);
}

}  // namespace ff
