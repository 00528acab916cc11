// The flexible relaxation (beyond/flex.py, --flex and --settle): fibers as discrete elastic
// rods that bend where they touch, are held in by the wall and may fall under gravity.
//
// A fiber's elastic energy is measured against its own rest shape (its crimp): at each
// inner vertex j the bend theta_j (the angle between the segments into and out of it) and
// at each pair of bends the twist psi_j (the signed dihedral angle between their planes):
//   E = k_bend sum_j (theta_j - rest_j)^2 + k_twist sum_j w_j wrap(psi_j - rest_j)^2,
// w_j = (sin(rest theta_j) sin(rest theta_{j+1}))^2 (tests/reference.py: flex_energy; the
// square keeps the twist no stiffer than a bend where a joint is nearly straight), plus the
// bend allowance's barrier k_limit,f sum_j max(0, |theta_j - rest_j| - allow)^2 (k_limit,f
// per fiber: beyond/flex.py raises it where a bend stays beyond). A step adds the contacts
// (each pair of segments of two fibers closer than r_f + r_g + gap costs c_f (depth / r)^2,
// c_f >= 1 raised where a contact lasts) and gravity (fall_f weight height / r a vertex:
// fall_f undoes what c_f and k_limit,f take off the step, so the fall keeps its speed),
// moves by heavy-ball gradient descent, then keeps every segment at its rest length and
// every vertex inside the wall by projection, by turns, the wall last; with `project`,
// every joint's bend is first turned back within rest_j +- allow too (the wall wins, then
// the lengths, then the allowance). Each fiber reads the snapshot and writes only its own
// vertices (Jacobi), so the result does not depend on the thread count.
#include "contact_common.hpp"

#include <cmath>
#include <vector>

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
double elastic(const double* x, int64_t n, const double* rt, const double* rp, const double* tw,
               double kb, double kt, double kl, double allow, double* g) {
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

void flex_rest(CF64 points, CI64 offsets, F64 rest_theta, F64 rest_psi, F64 twist_w, int threads) {
    const double* p = points.data();
    const int64_t* off = offsets.data();
    double* rt = rest_theta.data();
    double* rp = rest_psi.data();
    double* tw = twist_w.data();
    const int64_t nf = int64_t(offsets.shape(0)) - 1;
    parallel_for(nf, 64, threads, [&](int64_t lo, int64_t hi) {
        double a[3], b[3], c[3];
        for (int64_t f = lo; f < hi; ++f) {
            const int64_t s = off[f], n = off[f + 1] - s;
            for (int64_t j = 0; j < n; ++j) rt[s + j] = rp[s + j] = tw[s + j] = 0.0;
            const double* x = p + 3 * s;
            for (int64_t j = 1; j + 1 < n; ++j) {
                sub3(x + 3 * j, x + 3 * (j - 1), a);
                sub3(x + 3 * (j + 1), x + 3 * j, b);
                rt[s + j] = bend(a, b, nullptr, nullptr);
            }
            for (int64_t j = 1; j + 2 < n; ++j) {
                sub3(x + 3 * j, x + 3 * (j - 1), a);
                sub3(x + 3 * (j + 1), x + 3 * j, b);
                sub3(x + 3 * (j + 2), x + 3 * (j + 1), c);
                rp[s + j] = twist(a, b, c, nullptr);
                const double w = std::sin(rt[s + j]) * std::sin(rt[s + j + 1]);
                tw[s + j] = w * w;
            }
        }
    });
}

void flex_energy(CF64 points, CI64 offsets, CF64 rest_theta, CF64 rest_psi, CF64 twist_w,
                 double kb, double kt, double kl, double allow, F64 energy, F64 grad,
                 int threads) {
    const double* p = points.data();
    const int64_t* off = offsets.data();
    double* e = energy.data();
    double* g = grad.data();
    const int64_t nf = int64_t(offsets.shape(0)) - 1;
    parallel_for(nf, 64, threads, [&](int64_t lo, int64_t hi) {
        for (int64_t f = lo; f < hi; ++f) {
            const int64_t s = off[f], n = off[f + 1] - s;
            for (int64_t i = 3 * s; i < 3 * (s + n); ++i) g[i] = 0.0;
            e[f] = elastic(p + 3 * s, n, rest_theta.data() + s, rest_psi.data() + s,
                           twist_w.data() + s, kb, kt, kl, allow, g + 3 * s);
        }
    });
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

// Move the vertices of y that stick out (sdf + margin > 0) in along the gradient; returns
// the largest sdf + margin met.
template <class T>
inline double keep_inside(double* y, int64_t n, const Grid<T>& sdf, double margin, double eh) {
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
    }
    return worst;
}

// Add the contact energy's gradient of fiber f (vertices s .. e of the snapshot P) to g;
// returns the largest depth.
inline double contact_gradient(const double* P, const double* md, const Hash& H, int64_t f,
                               int64_t s, int64_t e, const double* rad, double gap, double extra,
                               double weight, double* g) {
    double worst = 0.0;
    for_segment_pairs(H, P, md, f, s, e, gap + extra,
                      [&](int64_t v, int64_t gf, const double* pu, double sp, const double*,
                          const double* pq, double d) {
        const double dmin = rad[f] + rad[gf] + gap + extra;
        if (d >= dmin) return;
        double nrm[3];
        contact_normal(pq, d, P + 3 * v, pu, f > gf, nrm);
        const double over = dmin - d;
        worst = std::max(worst, over - extra);
        const double rb = 0.5 * (rad[f] + rad[gf]);
        const double k2 = -2.0 * weight * over / (rb * rb);  // dE/dd times d(d)/dp = n
        const int64_t i = v - s;
        axpy(k2 * (1.0 - sp), nrm, g + 3 * i);
        axpy(k2 * sp, nrm, g + 3 * (i + 1));
    });
    return worst;
}

template <class T>
void flex_step(CF64 points, CF64 prev, F64 out, CI64 offsets, CI64 which, CF64 mids, CI64 start,
               CI64 seg,
               CI64 fib, CF64 dat, CF64 lo, double cell, CI64 dims, CF64 pad, CF64 radii,
               double gap, double extra, bool contacts, CF64 margins, Arr<const T> values, F64 origin,
               double h, CF64 rest_theta, CF64 rest_psi, CF64 twist_w, CF64 seg_len, double kb,
               double kt, CF64 k_limit, double allow, CF64 gravity, CF64 eta, CF64 contact_w,
               CF64 fall_w,
               double beta, int64_t sweeps, bool project, F64 energy, F64 over_out, F64 prot_out,
               F64 moved_out, F64 strain_out, F64 excess_out, int threads) {
    const Hash H = make_hash(start, seg, fib, dat, lo, cell, dims, pad);
    const Grid<T> sdf = make_grid(values, origin, h);
    const double eh = 0.5 * h;
    const double* P = points.data();
    const double* Q = prev.data();
    double* O = out.data();
    const double* md = mids.data();
    const int64_t* off = offsets.data();
    const double* rad = radii.data();
    const double* mg = margins.data();
    const double* gv = gravity.data();
    // Gravity scales with fall_w (beyond/flex.py: the step's shortening by the contact weight
    // and the allowance's barrier, undone): a fiber's shorter step where its contacts or its
    // barrier grew stiffer does not slow its fall (it would hang in the air beside a falling
    // neighbour).
    const double* cw = fall_w.data();
    const int64_t* wh = which.data();
    parallel_for(int64_t(which.shape(0)), 16, threads, [&](int64_t lo_, int64_t hi_) {
        std::vector<double> g;
        for (int64_t t = lo_; t < hi_; ++t) {
            const int64_t f = wh[t];
            const int64_t s = off[f], e = off[f + 1], n = e - s;
            g.assign(size_t(3 * n), 0.0);
            const double* x = P + 3 * s;
            energy.data()[t] = elastic(x, n, rest_theta.data() + s, rest_psi.data() + s,
                                       twist_w.data() + s, kb, kt, k_limit.data()[f], allow,
                                       g.data());
            over_out.data()[t] =
                contacts ? contact_gradient(P, md, H, f, s, e, rad, gap, extra,
                                            contact_w.data()[f], g.data())
                         : 0.0;
            double* y = O + 3 * s;
            const double cap = 0.5 * rad[f] + 1e-12;  // at most half a radius a step
            for (int64_t i = 0; i < n; ++i) {
                double d[3];
                for (int k = 0; k < 3; ++k)
                    d[k] = beta * (x[3 * i + k] - Q[3 * (s + i) + k]) -
                           eta.data()[f] * (g[size_t(3 * i + k)] + cw[f] * gv[k] / rad[f]);
                const double dn = std::sqrt(dot3(d, d));
                const double sc = dn > cap ? cap / dn : 1.0;
                for (int k = 0; k < 3; ++k) y[3 * i + k] = x[3 * i + k] + sc * d[k];
            }
            // The bends' allowance (with project), the segments' lengths and the wall, by
            // turns, the wall last (it is hard): five rounds keep the stretch under 0.1 % at
            // the bunny's 8 % (three left 0.15 %). An allowance of pi or more holds nothing.
            double prot = 0.0;
            for (int rep = 0; rep < 5; ++rep) {
                if (project && allow < PI) keep_bends(y, n, rest_theta.data() + s, allow);
                keep_lengths(y, n, seg_len.data()[f], int(sweeps));
                prot = keep_inside(y, n, sdf, mg[f], eh);
            }
            double moved = 0.0;  // where the step, the lengths and the wall took it
            for (int64_t i = 0; i < n; ++i) {
                double d[3];
                sub3(y + 3 * i, x + 3 * i, d);
                moved = std::max(moved, dot3(d, d));
            }
            prot_out.data()[t] = prot;
            moved_out.data()[t] = std::sqrt(moved);
            // What the projections left: the largest change of a segment's length (relative)
            // and the largest bend beyond the allowance (the wall went last; this may be > 0).
            double strain = 0.0, excess = 0.0, a[3], b[3];
            const double L = seg_len.data()[f];
            for (int64_t i = 0; i + 1 < n; ++i) {
                sub3(y + 3 * (i + 1), y + 3 * i, a);
                strain = std::max(strain, std::abs(std::sqrt(dot3(a, a)) / L - 1.0));
            }
            for (int64_t j = 1; allow < PI && j + 1 < n; ++j) {
                sub3(y + 3 * j, y + 3 * (j - 1), a);
                sub3(y + 3 * (j + 1), y + 3 * j, b);
                const double d = bend(a, b, nullptr, nullptr) - rest_theta.data()[s + j];
                excess = std::max(excess, std::abs(d) - allow);
            }
            strain_out.data()[t] = strain;
            excess_out.data()[t] = excess;
        }
    });
}

}  // namespace

void register_flex_kernels(nb::module_& m) {
    auto release = nb::call_guard<nb::gil_scoped_release>();
    m.def("flex_rest", &flex_rest, release);
    m.def("flex_energy", &flex_energy, release);
    m.def("flex_step", &flex_step<float>, release);
    m.def("flex_step", &flex_step<double>, release);
}

}  // namespace ff
