// The lay-down (beyond/lay_down.py, --settle): fibers dropped one at a time, in a given
// order, onto the wall and the pile of those dropped before them, as GeoDict's paper module
// lays fibers down. A fiber is first laid flat (its ends level) where it fits so, then
// rises straight up out of the pile where it is in it (to the first place clear of it;
// where the wall stops it first there is no room for it), then falls straight down, rigid,
// until it would touch the wall or the pile, then bends over what it met: heavy-ball steps
// of its elastic energy against its rest shape (flex_common.hpp) and gravity (weight
// height / r a vertex), each followed by rounds of projections: its bends back within
// rest +- allow, its segments at their length, its segments out of the pile's (the pile
// does not move: the fiber alone gives way), its vertices inside the wall (the wall last),
// and Coulomb friction where the wall or the pile pushed a vertex back. It rests when no
// vertex has moved more than `still` for CALM steps in a row, or at `most` steps, is
// polished (the projections alone), lifted clear where it was left overlapping, and joins
// the pile as it lies.
//
// Without `fall` (the insertion of --flex --no-overlap, beyond/lay_down.py) a fiber is not
// laid flat, raised or dropped: it bends out of the still pack where it is, and is not lifted.
//
// One fiber at a time in a fixed order: the result is the same on any thread count.
#include "flex_common.hpp"

#include <vector>

namespace ff {
namespace {

// A fiber rests after this many steps in a row in which no vertex moved more than `still`.
constexpr int64_t CALM = 10;
// Rounds of the projections a step.
constexpr int ROUNDS = 5;
// A step's rounds look at the pairs of segments (the fiber's and the pile's) closer than
// touching plus ROUND_MARGIN r (what the rounds themselves move a vertex, at most), from a
// list of those within PAIR_MARGIN r gathered again when the fiber has moved the difference.
constexpr double ROUND_MARGIN = 0.1;
constexpr double PAIR_MARGIN = 0.3;
// Sweeps of the lengths' corrections a round (the rest polish restores the lengths in full).
constexpr int SWEEPS = 2;
// At rest, at most this many rounds of the projections alone, until no segment's length is
// off by more than STRAIN_GOAL (beyond/flex.py's STRETCH_LIMIT is twice it) and no bend is
// beyond the allowance by more than BEND_GOAL (radians; half flex.py's BEND_SLACK).
constexpr int POLISH = 1000;
constexpr double STRAIN_GOAL = 5e-4;
constexpr double BEND_GOAL = 0.5 * 0.1 * PI / 180.0;
// A fiber left overlapping the pile is lifted by up to this many tenths of its radius.
constexpr int64_t LIFTS = 80;
// A vertex counts as inside the wall within this share of its radius (flex.py's misfit test).
constexpr double WALL_SLACK = 1e-6;

// The fibers laid down so far: their segments (by the row of their first vertex) in a grid
// of cells, each a list (head, next) of the segments whose midpoint lies in it.
struct Pile {
    const double* P = nullptr;        // the rows of the laid-down fibers
    const int64_t* fiber = nullptr;   // the fiber of each row
    const double* reach = nullptr;    // each fiber's r + s / 2
    double lo[3] = {0.0, 0.0, 0.0}, inv = 1.0;
    int64_t n[3] = {1, 1, 1};
    double reach_max = 0.0;
    std::vector<int64_t> head, next;

    int64_t cell(const double* m) const {
        const int64_t a = cell_index((m[0] - lo[0]) * inv, n[0]);
        const int64_t b = cell_index((m[1] - lo[1]) * inv, n[1]);
        const int64_t c = cell_index((m[2] - lo[2]) * inv, n[2]);
        return (a * n[1] + b) * n[2] + c;
    }

    void add(int64_t s, int64_t e, int64_t f) {
        for (int64_t v = s; v + 1 < e; ++v) {
            double m[3];
            for (int k = 0; k < 3; ++k) m[k] = 0.5 * (P[3 * v + k] + P[3 * v + 3 + k]);
            const int64_t c = cell(m);
            next[size_t(v)] = head[size_t(c)];
            head[size_t(c)] = v;
        }
        reach_max = std::max(reach_max, reach[f]);
    }

    // fn(u) for each laid-down segment u whose midpoint is within q + its fiber's reach of m.
    template <class Fn>
    void near(const double* m, double q, Fn&& fn) const {
        int64_t a[3], b[3];
        for (int k = 0; k < 3; ++k) {
            a[k] = cell_index((m[k] - q - reach_max - lo[k]) * inv, n[k]);
            b[k] = cell_index((m[k] + q + reach_max - lo[k]) * inv, n[k]) + 1;
        }
        for (int64_t i = a[0]; i < b[0]; ++i)
            for (int64_t j = a[1]; j < b[1]; ++j)
                for (int64_t l = a[2]; l < b[2]; ++l)
                    for (int64_t u = head[size_t((i * n[1] + j) * n[2] + l)]; u >= 0;
                         u = next[size_t(u)]) {
                        const double* p = P + 3 * u;
                        const double dx = m[0] - 0.5 * (p[0] + p[3]);
                        const double dy = m[1] - 0.5 * (p[1] + p[4]);
                        const double dz = m[2] - 0.5 * (p[2] + p[5]);
                        const double lim = q + reach[fiber[u]];
                        if (dx * dx + dy * dy + dz * dz < lim * lim) fn(u);
                    }
    }
};

// The falling fiber's candidate contacts: for each of its segments, the pile's segments
// that it could touch while its midpoints stay within `skin` of where they were when the
// lists were made (a Verlet list).
struct Near {
    std::vector<int64_t> start, cand;
    std::vector<double> mid;  // the midpoints the lists were made at
    double skin = 0.0;

    void make(const Pile& pile, const double* y, int64_t n, double q) {
        start.assign(size_t(n), 0);
        cand.clear();
        mid.assign(size_t(3 * n), 0.0);
        for (int64_t i = 0; i + 1 < n; ++i) {
            double* m = mid.data() + 3 * i;
            for (int k = 0; k < 3; ++k) m[k] = 0.5 * (y[3 * i + k] + y[3 * i + 3 + k]);
            start[size_t(i)] = int64_t(cand.size());
            pile.near(m, q + skin, [&](int64_t u) { cand.push_back(u); });
        }
        start[size_t(n - 1)] = int64_t(cand.size());
    }

    // Whether a midpoint of y has moved more than skin since the lists were made.
    bool stale(const double* y, int64_t n) const {
        for (int64_t i = 0; i + 1 < n; ++i) {
            double d2 = 0.0;
            for (int k = 0; k < 3; ++k) {
                const double d = 0.5 * (y[3 * i + k] + y[3 * i + 3 + k]) - mid[size_t(3 * i + k)];
                d2 += d * d;
            }
            if (d2 > skin * skin) return true;
        }
        return false;
    }
};

// keep_bends on the joints beyond their range alone: a joint's bend is tested against the
// cosines of its range's ends (cos_hi[j] = cos(min(rt + allow, pi)), cos_lo[j] = cos(max(rt -
// allow, 0))) first, and only one beyond is measured and turned (keep_bends on joint j).
inline void keep_bends_beyond(double* y, int64_t n, const double* rt, double allow,
                              const double* cos_hi, const double* cos_lo) {
    double a[3], b[3];
    for (int64_t j = 1; j + 1 < n; ++j) {
        sub3(y + 3 * j, y + 3 * (j - 1), a);
        sub3(y + 3 * (j + 1), y + 3 * j, b);
        const double c = dot3(a, b), ab = std::sqrt(dot3(a, a) * dot3(b, b));
        // A margin of 1e-12 of the cosine scale: a bend on its range's end is measured too.
        if (c > cos_hi[j] * ab + 1e-12 * ab && c < cos_lo[j] * ab - 1e-12 * ab) continue;
        keep_bends(y + 3 * (j - 1), 3, rt + (j - 1), allow);
    }
}

// The closest points of segment i of y and pile segment u: its parameter sp on i, the vector
// pq from the pile's point to it and its length.
inline double closest(const double* y, int64_t i, const double* pu, double& sp, double* pq) {
    const double* pv = y + 3 * i;
    double tq;
    seg_closest(pv[0], pv[1], pv[2], pv[3], pv[4], pv[5], pu[0], pu[1], pu[2], pu[3], pu[4],
                pu[5], sp, tq);
    for (int k = 0; k < 3; ++k)
        pq[k] = pv[k] + sp * (pv[3 + k] - pv[k]) - (pu[k] + tq * (pu[3 + k] - pu[k]));
    return std::sqrt(dot3(pq, pq));
}

// The pairs (i, u) of a segment i of y and a pile segment u closer than r + r_u + clear +
// margin, into act (flat: i, u, i, u, ...): the contacts a step's rounds look at.
inline void gather(const double* y, int64_t n, const Near& nb, const Pile& pile,
                   const double* rad, double r, double clear, double margin,
                   std::vector<int64_t>& act) {
    act.clear();
    for (int64_t i = 0; i + 1 < n; ++i) {
        for (int64_t c = nb.start[size_t(i)]; c < nb.start[size_t(i + 1)]; ++c) {
            const int64_t u = nb.cand[size_t(c)];
            double sp, pq[3];
            if (closest(y, i, pile.P + 3 * u, sp, pq) < r + rad[pile.fiber[u]] + clear + margin) {
                act.push_back(i);
                act.push_back(u);
            }
        }
    }
}

// The pairs of act closer than r + r_u + reach, into close.
inline void close_pairs(const double* y, const std::vector<int64_t>& act, const Pile& pile,
                        const double* rad, double r, double reach, std::vector<int64_t>& close) {
    close.clear();
    for (size_t c = 0; c < act.size(); c += 2) {
        double sp, pq[3];
        if (closest(y, act[c], pile.P + 3 * act[c + 1], sp, pq) <
            r + rad[pile.fiber[act[c + 1]]] + reach) {
            close.push_back(act[c]);
            close.push_back(act[c + 1]);
        }
    }
}

// Push the segments of y out of the pile's (the pairs act) to dmin = r + r_u + clear: each
// pair's closest points part along their normal, the fiber's two vertices moved in
// proportion to the parameter (the pile does not move), with corr, each move added to its
// vertex's row of corr. Returns the deepest r + r_u + gap - d met (before the move).
inline double keep_apart(double* y, const std::vector<int64_t>& act, const Pile& pile,
                         const double* rad, double r, double gap, double clear, bool move,
                         double* corr) {
    double worst = 0.0;
    for (size_t c = 0; c < act.size(); c += 2) {
        const int64_t i = act[c], u = act[c + 1];
        const double rg = rad[pile.fiber[u]];
        const double dmin = r + rg + clear;
        double sp, pq[3];
        const double d = closest(y, i, pile.P + 3 * u, sp, pq);
        if (d >= dmin) continue;
        worst = std::max(worst, r + rg + gap - d);
        if (!move) continue;
        double nrm[3];
        contact_normal(pq, d, y + 3 * i, pile.P + 3 * u, false, nrm);
        const double wa = 1.0 - sp, wb = sp, k = (dmin - d) / (wa * wa + wb * wb);
        axpy(k * wa, nrm, y + 3 * i);
        axpy(k * wb, nrm, y + 3 * i + 3);
        if (corr) {
            axpy(k * wa, nrm, corr + 3 * i);
            axpy(k * wb, nrm, corr + 3 * i + 3);
        }
    }
    return worst;
}

// Coulomb friction on a step from x to y: a vertex that the wall or the pile pushed back by
// corr (its row) keeps none of its move along the surface where that move is within mu |corr|
// (it sticks), else loses mu |corr| of it (it slides).
inline void rub(double* y, const double* x, const double* corr, int64_t n, double mu) {
    for (int64_t i = 0; i < n; ++i) {
        const double* c = corr + 3 * i;
        const double cn = std::sqrt(dot3(c, c));
        if (cn <= 0.0) continue;
        double d[3], t[3];
        sub3(y + 3 * i, x + 3 * i, d);
        const double dn = dot3(d, c) / cn;
        for (int k = 0; k < 3; ++k) t[k] = d[k] - dn * c[k] / cn;
        const double tn = std::sqrt(dot3(t, t));
        if (tn <= 0.0) continue;
        axpy(-(tn <= mu * cn ? 1.0 : mu * cn / tn), t, y + 3 * i);
    }
}

// The largest move of a vertex from a to y.
inline double drift(const double* y, const double* a, int64_t n) {
    double most = 0.0;
    for (int64_t i = 0; i < n; ++i) {
        double d[3];
        sub3(y + 3 * i, a + 3 * i, d);
        most = std::max(most, dot3(d, d));
    }
    return std::sqrt(most);
}

// Whether y translated by t along dir stays inside the wall (sdf + margin <= WALL_SLACK r at
// every vertex) and, with pile, clear of the pile (y is left translated by t).
template <class T>
bool fits_at(double* y, int64_t n, double t, const double* dir, const Grid<T>& sdf,
             double margin, const Pile* pile, Near& nb, double q, const double* rad, double r,
             double clear) {
    for (int64_t i = 0; i < n; ++i) axpy(t, dir, y + 3 * i);
    for (int64_t i = 0; i < n; ++i) {
        const double* v = y + 3 * i;
        if (!(trilinear(sdf, v[0], v[1], v[2]) + margin <= WALL_SLACK * r)) return false;
    }
    if (!pile) return true;
    if (nb.stale(y, n)) nb.make(*pile, y, n, q);
    for (int64_t i = 0; i + 1 < n; ++i)
        for (int64_t c = nb.start[size_t(i)]; c < nb.start[size_t(i + 1)]; ++c) {
            const int64_t u = nb.cand[size_t(c)];
            double sp, pq[3];
            if (closest(y, i, pile->P + 3 * u, sp, pq) < r + rad[pile->fiber[u]] + clear)
                return false;
        }
    return true;
}

// Move y along dir by steps of `first` while it fits (fits_at), halving the step where it
// does not, down to `least`; y ends where it last fitted.
template <class T>
void slide(double* y, int64_t n, const double* dir, double first, double least,
           const Grid<T>& sdf, double margin, const Pile* pile, Near& nb, double q,
           const double* rad, double r, double clear) {
    double t = first;
    while (t >= least) {
        if (fits_at(y, n, t, dir, sdf, margin, pile, nb, q, rad, r, clear)) continue;
        for (int64_t i = 0; i < n; ++i) axpy(-t, dir, y + 3 * i);
        t *= 0.5;
    }
}

// Turn y about its centroid so that its ends lie level (their difference square to up),
// by the least turn, about the horizontal axis square to the ends' difference.
inline void level(double* y, int64_t n, const double* U) {
    double a[3], ax[3], c[3] = {0.0, 0.0, 0.0};
    sub3(y + 3 * (n - 1), y, a);
    const double la = std::sqrt(dot3(a, a));
    if (la <= 0.0) return;
    const double sn = dot3(a, U) / la;  // sine of the ends' elevation
    cross3(a, U, ax);
    const double lx = std::sqrt(dot3(ax, ax));
    if (lx <= 1e-12 * la) return;  // upright: no one way to lay it down
    for (int k = 0; k < 3; ++k) ax[k] /= lx;
    for (int64_t i = 0; i < n; ++i) axpy(1.0 / double(n), y + 3 * i, c);
    // Turn by the elevation about ax (Rodrigues), which lowers the far end: a x U turns a
    // towards U for a positive angle, so turn by minus the elevation.
    const double ang = -std::asin(std::max(-1.0, std::min(1.0, sn)));
    const double co = std::cos(ang), si = std::sin(ang);
    for (int64_t i = 0; i < n; ++i) {
        double v[3], w[3];
        sub3(y + 3 * i, c, v);
        cross3(ax, v, w);
        const double kd = dot3(ax, v) * (1.0 - co);
        for (int k = 0; k < 3; ++k) y[3 * i + k] = c[k] + v[k] * co + w[k] * si + ax[k] * kd;
    }
}

// Move y up (along U) by steps of `step` until it fits inside the wall, at most `most` far;
// returns whether it does (y is left there; else moved back).
template <class T>
bool rise_to_fit(double* y, int64_t n, const double* U, double step, double most,
                 const Grid<T>& sdf, double margin, double r) {
    Near none;
    if (fits_at(y, n, 0.0, U, sdf, margin, nullptr, none, 0.0, nullptr, r, 0.0)) return true;
    double t = 0.0;
    while (t + step <= most) {
        t += step;
        if (fits_at(y, n, step, U, sdf, margin, nullptr, none, 0.0, nullptr, r, 0.0)) return true;
    }
    for (int64_t i = 0; i < n; ++i) axpy(-t, U, y + 3 * i);
    return false;
}

// Where the level fiber y fits: raised (rise_to_fit), or moved across (square to U) towards
// mid by steps of r first, up to `most` across; returns whether it found a place (y is left
// there; else where it was).
template <class T>
bool lay_flat(double* y, int64_t n, const double* U, const double* mid, double r, double most,
              const Grid<T>& sdf, double margin) {
    double c[3] = {0.0, 0.0, 0.0}, d[3];
    for (int64_t i = 0; i < n; ++i) axpy(1.0 / double(n), y + 3 * i, c);
    sub3(mid, c, d);
    axpy(-dot3(d, U), U, d);
    const double dn = std::sqrt(dot3(d, d)), far = std::min(dn, most);
    double moved = 0.0;
    while (true) {
        if (rise_to_fit(y, n, U, r, most, sdf, margin, r)) return true;
        if (dn <= 0.0 || moved + r > far) break;
        for (int64_t i = 0; i < n; ++i) axpy(r / dn, d, y + 3 * i);
        moved += r;
    }
    for (int64_t i = 0; i < n; ++i) axpy(-moved / std::max(dn, 1e-300), d, y + 3 * i);
    return false;
}

// Move y up (along U) by steps of `step` while the wall lets it, until it is clear of the
// pile (where it is, or the first place above); returns whether it got clear (else y is
// where the wall stopped it).
template <class T>
bool rise_clear(double* y, int64_t n, const double* U, double step, const Grid<T>& sdf,
                double margin, const Pile& pile, Near& nb, double q, const double* rad,
                double r, double clear) {
    Near none;
    while (!fits_at(y, n, 0.0, U, sdf, margin, &pile, nb, q, rad, r, clear)) {
        if (!fits_at(y, n, step, U, sdf, margin, nullptr, none, 0.0, nullptr, r, 0.0)) {
            for (int64_t i = 0; i < n; ++i) axpy(-step, U, y + 3 * i);
            return false;
        }
    }
    return true;
}

// One lay-down: the inputs, the pile and the working arrays of the fiber being laid down.
template <class T>
struct Drop {
    Grid<T> sdf;
    const double *P0, *rad, *U, *mg, *seg, *rt0, *rp0, *tw0, *eta, *still;
    const int64_t* off;
    double gap, extra, kb, kt, allow, weight, beta, mu, eh;
    bool flat, fall;
    int64_t most;
    double down[3], mid[3], reach_up;
    std::vector<int64_t> fiber;
    std::vector<double> reach;
    Pile pile;
    Near nb;
    // The fiber being laid down: f, its first row s, n vertices, radius, margin, segment
    // length, rest bends, clearance aimed at and query reach.
    int64_t f = 0, s = 0, n = 0;
    double r = 0.0, m = 0.0, L = 0.0, clear = 0.0, q = 0.0;
    const double* rt = nullptr;
    std::vector<double> x, xp, g, yn, corr, chi, clo, at;
    std::vector<int64_t> act, close;

    void start(int64_t fib) {
        f = fib;
        s = off[f];
        n = off[f + 1] - s;
        r = rad[f];
        m = mg[f];
        L = seg[f];
        rt = rt0 + s;
        clear = gap + extra;
        q = reach[size_t(f)] + gap + extra;
        nb.skin = std::max(r, 0.5 * L);  // made again once a midpoint has moved this far
        x.assign(P0 + 3 * s, P0 + 3 * (s + n));
    }

    // The deepest r + r_u + gap - d of the fiber against the pile, its segments' pairs
    // gathered within `margin` r first.
    double depth(double margin) {
        if (nb.stale(x.data(), n)) nb.make(pile, x.data(), n, q);
        gather(x.data(), n, nb, pile, rad, r, clear, margin * r, act);
        return keep_apart(x.data(), act, pile, rad, r, gap, clear, false, nullptr);
    }

    // Laid flat (its ends level) where it fits so, out of the pile up and then down onto
    // the wall or the pile; false where the wall stops it before it is clear of the pile
    // (no room for it here).
    bool place() {
        double* y = x.data();
        if (!fall) {  // inserted where it is
            nb.make(pile, y, n, q);
            return true;
        }
        if (flat) {
            xp = x;
            level(y, n, U);
            if (!lay_flat(y, n, U, mid, r, reach_up, sdf, m))
                std::copy(xp.begin(), xp.end(), x.begin());
        }
        nb.make(pile, y, n, q);
        if (!rise_clear(y, n, U, 0.5 * r, sdf, m, pile, nb, q, rad, r, clear)) return false;
        slide(y, n, down, r, 0.05 * r, sdf, m, &pile, nb, q, rad, r, clear);
        return true;
    }

    // Heavy-ball steps until it rests (CALM steps in a row within still[f]) or `most`
    // steps; returns the steps taken and the largest sdf + margin of the last.
    int64_t settle(double& prot) {
        chi.resize(size_t(n));
        clo.resize(size_t(n));
        for (int64_t j = 0; j < n; ++j) {
            chi[size_t(j)] = std::cos(std::min(rt[j] + allow, PI));
            clo[size_t(j)] = std::cos(std::max(rt[j] - allow, 0.0));
        }
        xp = x;
        yn.resize(size_t(3 * n));
        corr.resize(size_t(3 * n));
        int64_t calm = 0, step = 0;
        while (step < most && calm < CALM) {
            ++step;
            descend();
            // The pairs near: gathered within PAIR_MARGIN r, again once a vertex has moved
            // (PAIR_MARGIN - ROUND_MARGIN) r since, so that none that the rounds could bring
            // within ROUND_MARGIN r of touching is missed.
            const bool stale = nb.stale(yn.data(), n);
            if (stale || step == 1 ||
                drift(yn.data(), at.data(), n) > (PAIR_MARGIN - ROUND_MARGIN) * r) {
                if (stale) nb.make(pile, yn.data(), n, q);
                gather(yn.data(), n, nb, pile, rad, r, clear, PAIR_MARGIN * r, act);
                at = yn;
            }
            close_pairs(yn.data(), act, pile, rad, r, clear + ROUND_MARGIN * r, close);
            std::fill(corr.begin(), corr.end(), 0.0);
            for (int rep = 0; rep < ROUNDS; ++rep) {
                if (allow < PI) keep_bends_beyond(yn.data(), n, rt, allow, chi.data(), clo.data());
                keep_lengths(yn.data(), n, L, SWEEPS);
                keep_apart(yn.data(), close, pile, rad, r, gap, clear, true, corr.data());
                prot = keep_inside(yn.data(), n, sdf, m, eh, corr.data());
            }
            if (mu > 0.0) rub(yn.data(), x.data(), corr.data(), n, mu);
            double moved = 0.0;
            for (int64_t i = 0; i < 3 * n; ++i)
                moved = std::max(moved, std::abs(yn[size_t(i)] - x[size_t(i)]));
            calm = moved < still[f] ? calm + 1 : 0;
            xp.swap(x);
            x.swap(yn);
        }
        return step;
    }

    // yn: x's heavy-ball step on its elastic energy and gravity, at most half a radius a
    // vertex.
    void descend() {
        g.assign(size_t(3 * n), 0.0);
        elastic(x.data(), n, rt, rp0 + s, tw0 + s, kb, kt, 0.0, allow, g.data());
        const double cap = 0.5 * r + 1e-12, e = eta[f];
        for (int64_t i = 0; i < n; ++i) {
            double d[3];
            for (int k = 0; k < 3; ++k)
                d[k] = beta * (x[size_t(3 * i + k)] - xp[size_t(3 * i + k)]) -
                       e * (g[size_t(3 * i + k)] + weight * U[k] / r);
            const double dn = std::sqrt(dot3(d, d));
            const double sc = dn > cap ? cap / dn : 1.0;
            for (int k = 0; k < 3; ++k) yn[size_t(3 * i + k)] = x[size_t(3 * i + k)] + sc * d[k];
        }
    }

    // At rest: the projections alone until the lengths and the bends are kept, the wall
    // last; where they do not agree, the lengths and the wall alone (the wall wins, then the
    // lengths, then the allowance, as beyond/flex.py's finish has it; what is left beyond
    // the allowance is reported; the pile is checked after, depth and lift). Then strictly
    // inside. Returns the largest sdf + margin left.
    double polish(double& strain, double& excess) {
        double* y = x.data();
        if (nb.stale(y, n)) nb.make(pile, y, n, q);
        gather(y, n, nb, pile, rad, r, clear, 0.5 * r, act);
        strained(y, n, L, rt, allow, strain, excess);
        for (int rep = 0; rep < POLISH && (rep == 0 || strain > STRAIN_GOAL || excess > BEND_GOAL);
             ++rep) {
            if (allow < PI) keep_bends_beyond(y, n, rt, allow, chi.data(), clo.data());
            keep_lengths(y, n, L, 4);
            keep_apart(y, act, pile, rad, r, gap, clear, true, nullptr);
            keep_inside(y, n, sdf, m, eh);
            strained(y, n, L, rt, allow, strain, excess);
        }
        for (int rep = 0; rep < POLISH && strain > STRAIN_GOAL; ++rep) {
            keep_lengths(y, n, L, 4);
            keep_inside(y, n, sdf, m, eh);
            strained(y, n, L, rt, allow, strain, excess);
        }
        return inside();
    }

    // Strictly inside (the wall's projection lands on sdf + margin = 0 only to first
    // order); returns the largest sdf + margin left.
    double inside() {
        double worst = 0.0;
        for (int rep = 1; rep <= 20; ++rep) {  // pushed a little further each time (edges)
            keep_inside(x.data(), n, sdf, m + WALL_SLACK * r * double(rep), eh);
            worst = -INF;
            for (int64_t i = 0; i < n; ++i) {
                const double* v = x.data() + 3 * i;
                worst = std::max(worst, trilinear(sdf, v[0], v[1], v[2]) + m);
            }
            if (worst <= 0.0) break;
        }
        return worst;
    }

    // Squeezed between the wall and the pile, or caught under a fiber: lifted straight up,
    // rigid, to the first place clear of both within LIFTS tenths of its radius; returns
    // whether it found one (else x is as it was).
    bool lift() {
        xp = x;
        for (int64_t k = 1; k <= LIFTS; ++k) {
            std::copy(xp.begin(), xp.end(), x.begin());
            if (fits_at(x.data(), n, 0.1 * r * double(k), U, sdf, m, &pile, nb, q, rad, r, clear))
                return true;
        }
        std::copy(xp.begin(), xp.end(), x.begin());
        if (nb.stale(x.data(), n)) nb.make(pile, x.data(), n, q);
        return false;
    }
};

template <class T>
void flex_drop(CF64 points, F64 out, CI64 offsets, CI64 order, CF64 radii, double gap,
               double extra, CF64 margins, Arr<const T> values, F64 origin, double h,
               CF64 rest_theta, CF64 rest_psi, CF64 twist_w, CF64 seg_len, double kb, double kt,
               double allow, CF64 up, double weight, CF64 eta, CF64 still, double beta, double mu,
               bool flat, bool fall, int64_t most, CF64 lo, double cell, CI64 dims, int64_t first,
               int64_t last, I64 steps_out,
               F64 over_out, F64 prot_out, F64 strain_out, F64 excess_out) {
    Drop<T> d;
    d.sdf = make_grid(values, origin, h);
    d.P0 = points.data();
    d.rad = radii.data();
    d.U = up.data();
    d.mg = margins.data();
    d.seg = seg_len.data();
    d.rt0 = rest_theta.data();
    d.rp0 = rest_psi.data();
    d.tw0 = twist_w.data();
    d.eta = eta.data();
    d.still = still.data();
    d.off = offsets.data();
    d.gap = gap;
    d.extra = extra;
    d.kb = kb;
    d.kt = kt;
    d.allow = allow;
    d.weight = weight;
    d.beta = beta;
    d.mu = mu;
    d.eh = 0.5 * h;
    d.flat = flat;
    d.fall = fall;
    d.most = most;
    const Grid<T>& g = d.sdf;
    for (int k = 0; k < 3; ++k) d.down[k] = -d.U[k];
    // The middle of the grid's box, towards which a fiber laid flat moves to fit, and as far
    // as a fiber may have to rise to fit: the grid's diagonal.
    d.mid[0] = g.ox + 0.5 * h * double(g.nx - 1);
    d.mid[1] = g.oy + 0.5 * h * double(g.ny - 1);
    d.mid[2] = g.oz + 0.5 * h * double(g.nz - 1);
    d.reach_up = h * std::sqrt(double(g.nx * g.nx + g.ny * g.ny + g.nz * g.nz));
    const int64_t nf = int64_t(offsets.shape(0)) - 1, nv = int64_t(points.shape(0));
    double* O = out.data();
    d.fiber.resize(size_t(nv));
    d.reach.resize(size_t(nf));
    for (int64_t f = 0; f < nf; ++f) {
        for (int64_t v = d.off[f]; v < d.off[f + 1]; ++v) d.fiber[size_t(v)] = f;
        d.reach[size_t(f)] = d.rad[f] + 0.5 * d.seg[f] * (1.0 + 1e-2);
    }
    Pile& pile = d.pile;
    pile.P = O;
    pile.fiber = d.fiber.data();
    pile.reach = d.reach.data();
    pile.inv = 1.0 / cell;
    for (int k = 0; k < 3; ++k) {
        pile.lo[k] = lo.data()[k];
        pile.n[k] = dims.data()[k];
    }
    pile.head.assign(size_t(pile.n[0] * pile.n[1] * pile.n[2]), -1);
    pile.next.assign(size_t(nv), -1);
    // order[:first] were laid down by an earlier call: where they lie in out, in the pile
    // unless they found no room.
    for (int64_t t = 0; t < first; ++t) {
        const int64_t f = order.data()[t];
        if (over_out.data()[f] <= 0.0) pile.add(d.off[f], d.off[f + 1], f);
    }
    Interrupt stop;
    for (int64_t t = first; t < last && !stop.stopped(); ++t) {
        const int64_t f = order.data()[t];
        d.start(f);
        if (!d.place()) {  // no room: reported (the caller drops it), not in the pile
            over_out.data()[f] = std::max(d.depth(0.0), 1e-300);
        } else {
            double prot = 0.0, strain = 0.0, excess = 0.0;
            steps_out.data()[f] = d.settle(prot);
            prot_out.data()[f] = d.polish(strain, excess);
            double over = d.depth(0.0);
            if (over > 0.0 && fall && d.lift()) {
                prot_out.data()[f] = d.inside();
                over = d.depth(0.0);
            }
            over_out.data()[f] = over;
            strain_out.data()[f] = strain;
            excess_out.data()[f] = excess;
        }
        std::copy(d.x.begin(), d.x.end(), O + 3 * d.s);
        if (over_out.data()[f] <= 0.0) pile.add(d.s, d.s + d.n, f);
        stop.poll();
    }
    stop.rethrow();
}

}  // namespace

void register_drop_kernels(nb::module_& m) {
    auto release = nb::call_guard<nb::gil_scoped_release>();
    m.def("flex_drop", &flex_drop<float>, release);
    m.def("flex_drop", &flex_drop<double>, release);
}

}  // namespace ff
