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
#include "flex_common.hpp"

#include <vector>

namespace ff {
namespace {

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
            double strain = 0.0, excess = 0.0;
            strained(y, n, seg_len.data()[f], rest_theta.data() + s, allow, strain, excess);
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
