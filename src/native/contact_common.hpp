// What the contact kernels (contact_kernels.cpp) and the flexible relaxation
// (flex_kernels.cpp) share: the segment hash as the queries read it and the segment helpers.
#pragma once

#include "common.hpp"

#include <limits>

namespace ff {
namespace {

// Read-only inputs (a read-only numpy array binds to these without a copy).
using CF64 = Arr<const double>;
using CI64 = Arr<const int64_t>;
using CBool = Arr<const bool>;

constexpr double INF = std::numeric_limits<double>::infinity();

// Each kernel runs on one thread where its work (points, or vertices of the fibers it looks
// at) is below serial_below, which the Python wrapper passes (_contact_kernels.SERIAL_*).

inline int threads_for(int64_t work, int64_t serial_below, int threads) {
    return work < serial_below ? 1 : threads;
}

inline void set_flag(bool* p) {
#if defined(__GNUC__) || defined(__clang__)
    __atomic_store_n(p, true, __ATOMIC_RELAXED);
#else
    *reinterpret_cast<volatile bool*>(p) = true;
#endif
}

// min(max(int(v), 0), n - 1) with int() the truncation; NaN and values beyond the int64
// range clamp too (numba's conversion of those was undefined).
inline int64_t cell_index(double v, int64_t n) {
    if (!(v > -1.0)) return 0;
    if (v >= double(n)) return n - 1;
    return std::min<int64_t>(int64_t(v), n - 1);
}

// numba's array.min() / array.max() over a strided column: the first NaN met, else the
// smallest / largest (the first of equals).
template <bool Largest>
inline double column_extreme(const double* a, int64_t n, int64_t stride) {
    double m = a[0];
    if (std::isnan(m)) return m;
    for (int64_t i = 1; i < n; ++i) {
        const double v = a[i * stride];
        if (std::isnan(v)) return v;
        if (Largest ? v > m : v < m) m = v;
    }
    return m;
}

inline double column_min(const double* a, int64_t n, int64_t stride) {
    return column_extreme<false>(a, n, stride);
}
inline double column_max(const double* a, int64_t n, int64_t stride) {
    return column_extreme<true>(a, n, stride);
}
inline double array_max(const double* a, int64_t n) { return column_extreme<true>(a, n, 1); }

// The segment distance of rows p (vertex v) and q (vertex u) of one (., 3) array each.
inline double seg_dist_rows(const double* p, const double* q) {
    return seg_dist(p[0], p[1], p[2], p[3], p[4], p[5], q[0], q[1], q[2], q[3], q[4], q[5]);
}

// Parameters (s, t) of the closest points p0 + s (p1 - p0) and q0 + t (q1 - q0) of two
// segments (common.hpp's seg_params): _seg_closest.
inline void seg_closest(double p0x, double p0y, double p0z, double p1x, double p1y, double p1z,
                        double q0x, double q0y, double q0z, double q1x, double q1y, double q1z,
                        double& s_out, double& t_out) {
    seg_params(p1x - p0x, p1y - p0y, p1z - p0z, q1x - q0x, q1y - q0y, q1z - q0z, p0x - q0x,
               p0y - q0y, p0z - q0z, s_out, t_out);
}

// A segment hash (segment_hash's output) as the queries read it.
struct Hash {
    const int64_t* start;
    const int64_t* seg;
    const int64_t* fib;
    const double* dat;
    double lo0, lo1, lo2, inv;
    int64_t nx, ny, nz;
    const double* pad;
    double pad_max;
};

inline Hash make_hash(const CI64& start, const CI64& seg, const CI64& fib, const CF64& dat,
               const CF64& lo, double cell, const CI64& dims, const CF64& pad) {
    const double* l = lo.data();
    const int64_t* d = dims.data();
    return Hash{start.data(), seg.data(), fib.data(), dat.data(), l[0], l[1], l[2], 1.0 / cell,
                d[0], d[1], d[2], pad.data(), array_max(pad.data(), int64_t(pad.shape(0)))};
}

// Cells [a, b) along one axis that hold every midpoint within q of x: _span.
inline void span(double x, double q, double lo, double inv, int64_t n, int64_t& a, int64_t& b) {
    a = cell_index((x - q - lo) * inv, n);
    b = cell_index((x + q - lo) * inv, n) + 1;
}

// fn(k) for every hash row k in the cells that span q around (mx, my, mz), in the numba
// order (x, then y, then the run of cells along z).
template <class Fn>
inline void for_near(const Hash& H, double mx, double my, double mz, double q, Fn&& fn) {
    int64_t x0, x1, y0, y1, z0, z1;
    span(mx, q, H.lo0, H.inv, H.nx, x0, x1);
    span(my, q, H.lo1, H.inv, H.ny, y0, y1);
    span(mz, q, H.lo2, H.inv, H.nz, z0, z1);
    for (int64_t ax = x0; ax < x1; ++ax) {
        for (int64_t ay = y0; ay < y1; ++ay) {
            const int64_t row = (ax * H.ny + ay) * H.nz;
            const int64_t k1 = H.start[row + z1];
            for (int64_t k = H.start[row + z0]; k < k1; ++k) fn(k);
        }
    }
}

// fn(v, g, pu, sp, p, pq, d) for each segment v of fiber f (vertices s .. e of P) and each
// segment pu (its first vertex's row of P) of another fiber g whose hashed midpoint lies
// within reach of v's (md: the midpoints; reach: H.pad[f] + slack + the other's pad): sp is
// the parameter of the closest point p on v, pq the vector to p from the other segment's
// closest point and d its length.
template <class Fn>
inline void for_segment_pairs(const Hash& H, const double* P, const double* md, int64_t f,
                              int64_t s, int64_t e, double slack, Fn&& fn) {
    const double pf = H.pad[f] + slack;
    const double q = pf + H.pad_max;
    for (int64_t v = s; v < e - 1; ++v) {
        const double mx = md[3 * v], my = md[3 * v + 1], mz = md[3 * v + 2];
        for_near(H, mx, my, mz, q, [&](int64_t k) {
            const int64_t g = H.fib[k];
            if (g == f) return;
            const double* dk = H.dat + 4 * k;  // the other segment's midpoint and reach
            const double lim = pf + dk[3];
            const double dx = mx - dk[0], dy = my - dk[1], dz = mz - dk[2];
            if (dx * dx + dy * dy + dz * dz >= lim * lim) return;
            const double* pv = P + 3 * v;
            const double* pu = P + 3 * H.seg[k];
            double sp, tq;
            seg_closest(pv[0], pv[1], pv[2], pv[3], pv[4], pv[5], pu[0], pu[1], pu[2], pu[3],
                        pu[4], pu[5], sp, tq);
            const double p[3] = {pv[0] + sp * (pv[3] - pv[0]), pv[1] + sp * (pv[4] - pv[1]),
                                 pv[2] + sp * (pv[5] - pv[2])};
            const double pq[3] = {p[0] - (pu[0] + tq * (pu[3] - pu[0])),
                                  p[1] - (pu[1] + tq * (pu[4] - pu[1])),
                                  p[2] - (pu[2] + tq * (pu[5] - pu[2]))};
            const double d = std::sqrt(pq[0] * pq[0] + pq[1] * pq[1] + pq[2] * pq[2]);
            fn(v, g, pu, sp, p, pq, d);
        });
    }
}

// The unit normal n of a contact between segment v of fiber f and segment u of fiber g
// (rows of P), pq and d from for_segment_pairs: pq / d; where the axes meet, across both
// segments (the lower fiber index one way), or across v alone where they are parallel.
inline void contact_normal(const double* pq, double d, const double* pv, const double* pu,
                           bool f_above_g, double* n) {
    if (d > 1e-12) {
        n[0] = pq[0] / d;
        n[1] = pq[1] / d;
        n[2] = pq[2] / d;
        return;
    }
    const double ux = pv[3] - pv[0], uy = pv[4] - pv[1], uz = pv[5] - pv[2];
    const double wx = pu[3] - pu[0], wy = pu[4] - pu[1], wz = pu[5] - pu[2];
    n[0] = uy * wz - uz * wy;
    n[1] = uz * wx - ux * wz;
    n[2] = ux * wy - uy * wx;
    double nn = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    if (nn < 1e-12) {
        n[0] = -uy;
        n[1] = ux;
        n[2] = 0.0;
        nn = std::sqrt(ux * ux + uy * uy);
    }
    if (nn < 1e-12) {
        n[0] = 1.0;
        n[1] = 0.0;
        n[2] = 0.0;
        nn = 1.0;
    }
    if (f_above_g) nn = -nn;
    n[0] = n[0] / nn;
    n[1] = n[1] / nn;
    n[2] = n[2] / nn;
}

// Vertices of the fibers which[0 .. m) (how much work a search kernel has).
inline int64_t vertices_of(const int64_t* off, const int64_t* which, int64_t m) {
    int64_t n = 0;
    for (int64_t t = 0; t < m; ++t) n += off[which[t] + 1] - off[which[t]];
    return n;
}

}  // namespace
}  // namespace ff
