// What the flexible relaxation (flex_kernels.cpp) and the lay-down (drop_kernels.cpp) share:
// the vector helpers, the bend and twist with their gradients, the elastic energy and the
// projections (the segments' lengths, the bends' allowance, the wall).
#pragma once

#include "contact_common.hpp"

#include <cmath>

namespace ff {
namespace {

inline void sub3(const double* a, const double* b, double* o) {
    o[0] = a[0] - b[0];
    o[1] = a[1] - b[1];
    o[2] = a[2] - b[2];
}
inline double dot3(const double* a, const double* b) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
inline void cross3(const double* a, const double* b, double* o) {
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}
inline void axpy(double k, const double* x, double* y) {
    y[0] += k * x[0];
    y[1] += k * x[1];
    y[2] += k * x[2];
}

constexpr double PI = 3.14159265358979323846;

// The bend between segments a (into the vertex) and b (out of it), and with ga, gb its
// gradients with respect to a and b (zero where the segments are in line).
inline double bend(const double* a, const double* b, double* ga, double* gb) {
    double cr[3];
    cross3(a, b, cr);
    const double s = std::sqrt(dot3(cr, cr)), c = dot3(a, b);
    const double th = std::atan2(s, c);
    if (!ga) return th;
    const double den = s * s + c * c;
    if (den <= 0.0 || s <= 1e-12 * std::sqrt(den)) {
        ga[0] = ga[1] = ga[2] = gb[0] = gb[1] = gb[2] = 0.0;
        return th;
    }
    const double nn[3] = {cr[0] / s, cr[1] / s, cr[2] / s};
    double bn[3], na[3];
    cross3(b, nn, bn);
    cross3(nn, a, na);
    for (int k = 0; k < 3; ++k) {
        ga[k] = (c * bn[k] - s * b[k]) / den;
        gb[k] = (c * na[k] - s * a[k]) / den;
    }
    return th;
}

// The twist of segments b1, b2, b3 (tests/reference.py's joint_angles), and with g its
// gradients with respect to the four vertices (g: 12 values; zero where a bend vanishes).
inline double twist(const double* b1, const double* b2, const double* b3, double* g) {
    double n1[3], n2[3], m[3];
    cross3(b1, b2, n1);
    cross3(b2, b3, n2);
    const double L = std::sqrt(dot3(b2, b2));
    cross3(n1, b2, m);
    const double psi = std::atan2(dot3(m, n2) / (L > 0 ? L : 1.0), dot3(n1, n2));
    if (!g) return psi;
    const double a2 = dot3(n1, n1), c2 = dot3(n2, n2), l2 = L * L;
    for (int k = 0; k < 12; ++k) g[k] = 0.0;
    if (l2 <= 0.0 || a2 <= 1e-24 * dot3(b1, b1) * l2 || c2 <= 1e-24 * dot3(b3, b3) * l2)
        return psi;
    // Blondel and Karplus's gradient with F = -b1, G = -b2, H = b3 (A = n1, B = n2), whose
    // angle is minus this one.
    const double fg = dot3(b1, b2), hg = -dot3(b3, b2);
    for (int k = 0; k < 3; ++k) {
        const double A = n1[k], B = n2[k];
        g[k] = L / a2 * A;
        g[9 + k] = -L / c2 * B;
        g[3 + k] = -(L / a2 * A + fg / (a2 * L) * A - hg / (c2 * L) * B);
        g[6 + k] = -(-L / c2 * B - fg / (a2 * L) * A + hg / (c2 * L) * B);
    }
    return psi;
}

inline double wrap(double d) {
    d = std::fmod(d + PI, 2.0 * PI);
    if (d < 0.0) d += 2.0 * PI;
    return d - PI;
}

// The elastic energy of the n vertices x against the rest angles rt, rp (indexed by vertex)
// and twist weights tw, with the barrier kl max(0, |theta - rest| - allow)^2 of each bend,
// and with g (n, 3) its gradient added in.
inline double elastic(const double* x, int64_t n, const double* rt, const double* rp,
                      const double* tw, double kb, double kt, double kl, double allow, double* g) {
    double e = 0.0;
    double a[3], b[3], c[3], ga[3], gb[3], gt[12];
    for (int64_t j = 1; j + 1 < n; ++j) {
        sub3(x + 3 * j, x + 3 * (j - 1), a);
        sub3(x + 3 * (j + 1), x + 3 * j, b);
        const double d = bend(a, b, g ? ga : nullptr, g ? gb : nullptr) - rt[j];
        e += kb * d * d;
        const double ex = std::abs(d) - allow;
        if (ex > 0.0) e += kl * ex * ex;
        if (g) {
            double k = 2.0 * kb * d;
            if (ex > 0.0) k += (d > 0.0 ? 2.0 : -2.0) * kl * ex;
            axpy(-k, ga, g + 3 * (j - 1));
            axpy(k, ga, g + 3 * j);
            axpy(-k, gb, g + 3 * j);
            axpy(k, gb, g + 3 * (j + 1));
        }
    }
    if (kt == 0.0) return e;
    for (int64_t j = 1; j + 2 < n; ++j) {
        if (tw[j] == 0.0) continue;
        sub3(x + 3 * j, x + 3 * (j - 1), a);
        sub3(x + 3 * (j + 1), x + 3 * j, b);
        sub3(x + 3 * (j + 2), x + 3 * (j + 1), c);
        const double d = wrap(twist(a, b, c, g ? gt : nullptr) - rp[j]);
        e += kt * tw[j] * d * d;
        if (g) {
            const double k = 2.0 * kt * tw[j] * d;
            for (int v = 0; v < 4; ++v) axpy(k, gt + 3 * v, g + 3 * (j - 1 + v));
        }
    }
    return e;
}

// Keep segment i of y at length L[i]: sweeps of pairwise corrections, forward then back.
inline void keep_lengths(double* y, int64_t n, double L, int sweeps) {
    for (int sw = 0; sw < sweeps; ++sw) {
        const bool fwd = sw % 2 == 0;
        for (int64_t t = 0; t + 1 < n; ++t) {
            const int64_t i = fwd ? t : n - 2 - t;
            double d[3];
            sub3(y + 3 * (i + 1), y + 3 * i, d);
            const double l = std::sqrt(dot3(d, d));
            if (l <= 1e-300) continue;
            const double k = 0.5 * (l - L) / l;
            axpy(k, d, y + 3 * i);
            axpy(-k, d, y + 3 * (i + 1));
        }
    }
}

// Keep each joint's bend theta_j within rt[j] +- allow, locally: where it is beyond, turn its
// two segments about the joint, in their plane, by half the excess each (towards or away
// from each other), and shift the three vertices back to where their centroid was. The two
// segments keep their lengths (keep_lengths restores those beside them, whose bends change
// by a share of the excess). Local, it puts little into the heavy ball's momentum and moves
// nothing far into the wall or another fiber (turning a whole side about the joint would
// hold every other bend too, but levers the fiber's far end through the wall, whose
// projection then folds it again).
inline void keep_bends(double* y, int64_t n, const double* rt, double allow) {
    double a[3], b[3], cr[3], na[3], nb[3];
    for (int64_t j = 1; j + 1 < n; ++j) {
        double* p = y + 3 * (j - 1);
        double* q = y + 3 * j;
        double* r = y + 3 * (j + 1);
        sub3(q, p, a);
        sub3(r, q, b);
        cross3(a, b, cr);
        const double s = std::sqrt(dot3(cr, cr)), c = dot3(a, b);
        const double th = std::atan2(s, c);
        const double hi = rt[j] + allow, lo = rt[j] - allow;
        const double d = th > hi ? th - hi : (th < lo ? th - lo : 0.0);
        if (d == 0.0 || s <= 1e-12 * std::sqrt(s * s + c * c)) continue;
        const double nn[3] = {cr[0] / s, cr[1] / s, cr[2] / s};
        cross3(nn, a, na);  // a turned a quarter towards b
        cross3(nn, b, nb);  // b turned a quarter away from a
        const double ch = std::cos(0.5 * d), sh = std::sin(0.5 * d);
        double t[3];
        for (int k = 0; k < 3; ++k) {
            const double pk = q[k] - (a[k] * ch + na[k] * sh);
            const double rk = q[k] + (b[k] * ch - nb[k] * sh);
            t[k] = (pk - p[k] + rk - r[k]) / 3.0;
            p[k] = pk;
            r[k] = rk;
        }
        for (int k = 0; k < 3; ++k) {
            p[k] -= t[k];
            q[k] -= t[k];
            r[k] -= t[k];
        }
    }
}

// Move the vertices of y that stick out (sdf + margin > 0) in along the gradient (and with
// corr, add each vertex's move to its row of corr); returns the largest sdf + margin met.
template <class T>
inline double keep_inside(double* y, int64_t n, const Grid<T>& sdf, double margin, double eh,
                          double* corr = nullptr) {
    double worst = -INF;
    for (int64_t i = 0; i < n; ++i) {
        double* v = y + 3 * i;
        const double over = trilinear(sdf, v[0], v[1], v[2]) + margin;
        worst = std::max(worst, over);
        if (over <= 0.0) continue;
        const double gx =
            trilinear(sdf, v[0] + eh, v[1], v[2]) - trilinear(sdf, v[0] - eh, v[1], v[2]);
        const double gy =
            trilinear(sdf, v[0], v[1] + eh, v[2]) - trilinear(sdf, v[0], v[1] - eh, v[2]);
        const double gz =
            trilinear(sdf, v[0], v[1], v[2] + eh) - trilinear(sdf, v[0], v[1], v[2] - eh);
        const double gn = std::sqrt(gx * gx + gy * gy + gz * gz);
        if (gn < 1e-12) continue;
        v[0] -= over * gx / gn;
        v[1] -= over * gy / gn;
        v[2] -= over * gz / gn;
        if (corr) {
            corr[3 * i] -= over * gx / gn;
            corr[3 * i + 1] -= over * gy / gn;
            corr[3 * i + 2] -= over * gz / gn;
        }
    }
    return worst;
}

// The largest abs(segment length / L - 1) of y and its largest bend beyond rt +- allow.
inline void strained(const double* y, int64_t n, double L, const double* rt, double allow,
                     double& strain, double& excess) {
    double a[3], b[3];
    strain = excess = 0.0;
    for (int64_t i = 0; i + 1 < n; ++i) {
        sub3(y + 3 * (i + 1), y + 3 * i, a);
        strain = std::max(strain, std::abs(std::sqrt(dot3(a, a)) / L - 1.0));
    }
    for (int64_t j = 1; allow < PI && j + 1 < n; ++j) {
        sub3(y + 3 * j, y + 3 * (j - 1), a);
        sub3(y + 3 * (j + 1), y + 3 * j, b);
        excess = std::max(excess, std::abs(bend(a, b, nullptr, nullptr) - rt[j]) - allow);
    }
}

}  // namespace
}  // namespace ff
