// Port of fiberfill/_sdf_kernels.py's numba kernels: the signed distance grid build (see
// common.hpp for the rules). Grid convention: node (i, j, k) sits at origin + h * (i, j, k);
// grids are C-ordered (nx, ny, nz).
//
// Every plane loop hands whole x-planes of the output to one thread, so no two threads
// write the same node; the coarse-cell kernels (cell_nodes, classify_cells, fine_needs),
// whose cells share their face nodes, run over node planes and visit the cells that cover
// a plane in the serial order, so a node shared by two cells ends with the value the serial
// loop leaves there, on any thread count.
#include "common.hpp"

#include <limits>

namespace ff {

namespace {

template <class T>
using In = nb::ndarray<const T, nb::c_contig, nb::device::cpu>;

// Below this many items a point kernel runs on one thread.
constexpr int64_t SERIAL_POINTS = int64_t(1) << 14;
// Below this many nodes a grid kernel runs on one thread.
constexpr int64_t SERIAL_NODES = int64_t(1) << 15;

// serial_below for a loop over `count` planes of a grid of `nodes` nodes.
inline int64_t plane_serial(int64_t count, int64_t nodes) {
    return nodes < SERIAL_NODES ? count + 1 : 0;
}

// numba's int(x) of a float64 (fptosi; cvttsd2si on x86): truncation, and the "integer
// indefinite" INT64_MIN where the value has no int64 (NaN, +-inf, out of range), without
// C++'s undefined behaviour there.
inline int64_t trunc_i64(double x) {
    if (x >= -9223372036854775808.0 && x < 9223372036854775808.0) return int64_t(x);
    return std::numeric_limits<int64_t>::min();
}

// Python's a // b for b > 0.
inline int64_t floordiv(int64_t a, int64_t b) {
    int64_t q = a / b;
    if ((a % b != 0) && (a < 0)) --q;
    return q;
}

// _cell_end, _cells.
inline int64_t cell_end(int64_t c, int64_t s, int64_t n) { return std::min(s * (c + 1), n - 1); }
inline int64_t cells_of(int64_t n, int64_t s) {
    return std::max<int64_t>(1, floordiv(n - 2, s) + 1);
}

// _seg_dist2: squared distance from a point to the segment ab (ab may be a point).
inline double seg_dist2(double px, double py, double pz, double ax, double ay, double az,
                        double bx, double by, double bz) {
    const double ux = bx - ax, uy = by - ay, uz = bz - az;
    const double wx = px - ax, wy = py - ay, wz = pz - az;
    const double uu = ux * ux + uy * uy + uz * uz;
    double t = 0.0;
    if (uu > 0.0) {
        t = (wx * ux + wy * uy + wz * uz) / uu;
        t = std::min(std::max(t, 0.0), 1.0);
    }
    const double dx = wx - t * ux, dy = wy - t * uy, dz = wz - t * uz;
    return dx * dx + dy * dy + dz * dz;
}

// A triangle with the point-free terms of its distance computed once: far_distance's
// neighbouring nodes mostly share their triangle.
struct Tri {
    double ax, ay, az, bx, by, bz, cx, cy, cz;
    double abx, aby, abz, acx, acy, acz, nx, ny, nz, nn;
    bool flat;  // nn <= 1e-24 ll^2: the edges decide
};

inline void prepare(Tri& T, const double* a, const double* b, const double* c) {
    T.ax = a[0], T.ay = a[1], T.az = a[2];
    T.bx = b[0], T.by = b[1], T.bz = b[2];
    T.cx = c[0], T.cy = c[1], T.cz = c[2];
    T.abx = T.bx - T.ax, T.aby = T.by - T.ay, T.abz = T.bz - T.az;
    T.acx = T.cx - T.ax, T.acy = T.cy - T.ay, T.acz = T.cz - T.az;
    T.nx = T.aby * T.acz - T.abz * T.acy;
    T.ny = T.abz * T.acx - T.abx * T.acz;
    T.nz = T.abx * T.acy - T.aby * T.acx;
    T.nn = T.nx * T.nx + T.ny * T.ny + T.nz * T.nz;
    const double ll = T.abx * T.abx + T.aby * T.aby + T.abz * T.abz + T.acx * T.acx +
                      T.acy * T.acy + T.acz * T.acz;
    T.flat = T.nn <= 1e-24 * ll * ll;
}

// _tri_dist2: squared distance from a point to a prepared triangle (Ericson §5.1.5); a
// degenerate triangle (flat) falls back to its edges.
inline double tri_dist2(const Tri& T, double px, double py, double pz) {
    const double ax = T.ax, ay = T.ay, az = T.az, bx = T.bx, by = T.by, bz = T.bz;
    const double cx = T.cx, cy = T.cy, cz = T.cz;
    const double abx = T.abx, aby = T.aby, abz = T.abz, acx = T.acx, acy = T.acy, acz = T.acz;
    if (T.flat) {
        double d = seg_dist2(px, py, pz, ax, ay, az, bx, by, bz);
        d = std::min(d, seg_dist2(px, py, pz, bx, by, bz, cx, cy, cz));
        return std::min(d, seg_dist2(px, py, pz, cx, cy, cz, ax, ay, az));
    }
    const double apx = px - ax, apy = py - ay, apz = pz - az;
    const double d1 = abx * apx + aby * apy + abz * apz;
    const double d2 = acx * apx + acy * apy + acz * apz;
    if (d1 <= 0.0 && d2 <= 0.0) return apx * apx + apy * apy + apz * apz;
    const double bpx = px - bx, bpy = py - by, bpz = pz - bz;
    const double d3 = abx * bpx + aby * bpy + abz * bpz;
    const double d4 = acx * bpx + acy * bpy + acz * bpz;
    if (d3 >= 0.0 && d4 <= d3) return bpx * bpx + bpy * bpy + bpz * bpz;
    const double vc = d1 * d4 - d3 * d2;
    if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) {
        const double v = d1 / (d1 - d3);
        const double qx = apx - v * abx, qy = apy - v * aby, qz = apz - v * abz;
        return qx * qx + qy * qy + qz * qz;
    }
    const double cpx = px - cx, cpy = py - cy, cpz = pz - cz;
    const double d5 = abx * cpx + aby * cpy + abz * cpz;
    const double d6 = acx * cpx + acy * cpy + acz * cpz;
    if (d6 >= 0.0 && d5 <= d6) return cpx * cpx + cpy * cpy + cpz * cpz;
    const double vb = d5 * d2 - d1 * d6;
    if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) {
        const double w = d2 / (d2 - d6);
        const double qx = apx - w * acx, qy = apy - w * acy, qz = apz - w * acz;
        return qx * qx + qy * qy + qz * qz;
    }
    const double va = d3 * d6 - d5 * d4;
    if (va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0) {
        const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        const double qx = bpx - w * (cx - bx);
        const double qy = bpy - w * (cy - by);
        const double qz = bpz - w * (cz - bz);
        return qx * qx + qy * qy + qz * qz;
    }
    const double s = T.nx * apx + T.ny * apy + T.nz * apz;
    return s * s / T.nn;
}

// Squared distance from (px, py, pz) to triangle t of V, F.
inline double face_dist2(const double* __restrict__ V, const int64_t* __restrict__ F, int64_t t,
                         double px, double py, double pz) {
    const double* a = V + 3 * F[3 * t];
    const double* b = V + 3 * F[3 * t + 1];
    const double* c = V + 3 * F[3 * t + 2];
    Tri T;
    prepare(T, a, b, c);
    return tri_dist2(T, px, py, pz);
}

// _item_ranges: node index range [lo_i, hi_i] per axis of each box lo..hi (T, 3) grown by
// radius, clipped to the grid; empty ranges come out with lo_i > hi_i.
void item_ranges(const double* lo, const double* hi, int64_t T, const double* origin, double h,
                 const int64_t* dims, double radius, std::vector<int64_t>& lo_i,
                 std::vector<int64_t>& hi_i) {
    lo_i.resize(size_t(3 * T));
    hi_i.resize(size_t(3 * T));
    for (int64_t t = 0; t < T; ++t) {
        for (int a = 0; a < 3; ++a) {
            lo_i[3 * t + a] = std::max<int64_t>(
                0, trunc_i64(std::ceil((lo[3 * t + a] - radius - origin[a]) / h)));
            hi_i[3 * t + a] = std::min<int64_t>(
                dims[a] - 1, trunc_i64(std::floor((hi[3 * t + a] + radius - origin[a]) / h)));
        }
    }
}

// _plane_lists: CSR lists of the items whose x range [lo_i, hi_i] covers each plane, each
// list in item order.
void plane_lists(const std::vector<int64_t>& lo_i, const std::vector<int64_t>& hi_i, int64_t T,
                 int64_t nplanes, std::vector<int64_t>& counts, std::vector<int64_t>& items) {
    counts.assign(size_t(nplanes + 1), 0);
    for (int64_t t = 0; t < T; ++t)
        for (int64_t i = lo_i[3 * t]; i <= hi_i[3 * t]; ++i) counts[size_t(i + 1)] += 1;
    for (int64_t i = 0; i < nplanes; ++i) counts[size_t(i + 1)] += counts[size_t(i)];
    items.resize(size_t(counts[size_t(nplanes)]));
    std::vector<int64_t> fill(counts.begin(), counts.end() - 1);
    for (int64_t t = 0; t < T; ++t)
        for (int64_t i = lo_i[3 * t]; i <= hi_i[3 * t]; ++i) items[size_t(fill[size_t(i)]++)] = t;
}

// The plane that band_distance's q-th item works on: the planes interleaved so every
// thread gets some of the busy middle ones (7919 is prime, so this is a permutation unless
// it divides nx).
inline int64_t interleaved(int64_t q, int64_t nx) {
    return (nx % 7919 != 0) ? (q * 7919) % nx : q;
}

// --- the kernels ---------------------------------------------------------------------------

void point_triangle_dist2(In<double> points, In<double> V, In<int64_t> F, In<int64_t> tri,
                          F64 out, int threads) {
    const double* p = points.data();
    const double* v = V.data();
    const int64_t* f = F.data();
    const int64_t* tr = tri.data();
    double* o = out.data();
    const int64_t n = int64_t(points.shape(0));
    parallel_for(n, SERIAL_POINTS, threads, [&](int64_t lo, int64_t hi) {
        for (int64_t q = lo; q < hi; ++q)
            o[q] = face_dist2(v, f, tr[q], p[3 * q], p[3 * q + 1], p[3 * q + 2]);
    });
}

// band_distance: dist2 and tri (nx, ny, nz) are written whole (inf / -1 where no triangle
// came within reach).
void band_distance(In<double> V, In<int64_t> F, In<double> origin_, double h, int64_t nx,
                   int64_t ny, int64_t nz, double radius, F64 dist2_, I32 tri_, int threads) {
    const double* __restrict__ Vp = V.data();
    const int64_t* __restrict__ Fp = F.data();
    const double* origin = origin_.data();
    const int64_t T = int64_t(F.shape(0));
    const int64_t dims[3] = {nx, ny, nz};
    std::vector<double> tlo(size_t(3 * T)), thi(size_t(3 * T));
    for (int64_t t = 0; t < T; ++t) {
        for (int a = 0; a < 3; ++a) {
            const double x0 = Vp[3 * Fp[3 * t] + a], x1 = Vp[3 * Fp[3 * t + 1] + a],
                         x2 = Vp[3 * Fp[3 * t + 2] + a];
            tlo[size_t(3 * t + a)] = std::min(x0, std::min(x1, x2));
            thi[size_t(3 * t + a)] = std::max(x0, std::max(x1, x2));
        }
    }
    std::vector<int64_t> lo_i, hi_i, starts, items;
    item_ranges(tlo.data(), thi.data(), T, origin, h, dims, radius, lo_i, hi_i);
    plane_lists(lo_i, hi_i, T, nx, starts, items);
    double* __restrict__ dist2 = dist2_.data();
    int32_t* __restrict__ tri = tri_.data();
    const double r2 = radius * radius;
    const int64_t plane = ny * nz;
    const double inf = std::numeric_limits<double>::infinity();
    // Everything the loop reads by value, so that no store can seem to change it.
    const double h_ = h, ox_ = origin[0], oy_ = origin[1], oz_ = origin[2], r2_ = r2;
    const int64_t* __restrict__ LO = lo_i.data();
    const int64_t* __restrict__ HI = hi_i.data();
    const int64_t* __restrict__ ST = starts.data();
    const int64_t* __restrict__ IT = items.data();
    parallel_for(nx, plane_serial(nx, nx * plane), threads, [=](int64_t qlo, int64_t qhi) {
        // Locals, not the closure's members: a store through a row pointer could be one.
        const double h = h_, ox = ox_, oy = oy_, oz = oz_, r2 = r2_;
        for (int64_t q = qlo; q < qhi; ++q) {
            const int64_t i = interleaved(q, nx);
            double* __restrict__ D = dist2 + i * plane;
            int32_t* __restrict__ TR = tri + i * plane;
            std::fill(D, D + plane, inf);
            std::fill(TR, TR + plane, int32_t(-1));
            const double px = ox + h * double(i);
            for (int64_t s = ST[i]; s < ST[i + 1]; ++s) {
                const int64_t t = IT[s];
                const double* A = Vp + 3 * Fp[3 * t];
                const double* B = Vp + 3 * Fp[3 * t + 1];
                const double* C = Vp + 3 * Fp[3 * t + 2];
                const double ax = A[0], ay = A[1], az = A[2];
                const double bx = B[0], by = B[1], bz = B[2];
                const double cx = C[0], cy = C[1], cz = C[2];
                // Unit normal for the cheap plane-distance rejection.
                const double ux = bx - ax, uy = by - ay, uz = bz - az;
                const double vx = cx - ax, vy = cy - ay, vz = cz - az;
                double mx = uy * vz - uz * vy, my = uz * vx - ux * vz, mz = ux * vy - uy * vx;
                const double mn = std::sqrt(mx * mx + my * my + mz * mz);
                if (mn > 0.0) {
                    mx = mx / mn;
                    my = my / mn;
                    mz = mz / mn;
                }
                // Bounding sphere about the centroid for a cheap lateral rejection.
                const double gx = (ax + bx + cx) / 3.0, gy = (ay + by + cy) / 3.0,
                             gz = (az + bz + cz) / 3.0;
                const double ra = (ax - gx) * (ax - gx) + (ay - gy) * (ay - gy) + (az - gz) * (az - gz);
                const double rb = (bx - gx) * (bx - gx) + (by - gy) * (by - gy) + (bz - gz) * (bz - gz);
                const double rc = (cx - gx) * (cx - gx) + (cy - gy) * (cy - gy) + (cz - gz) * (cz - gz);
                const double rad = std::sqrt(std::max(std::max(ra, rb), rc));
                const double ex = px - gx;
                const int32_t t32 = int32_t(t);
                Tri cur{};
                prepare(cur, A, B, C);
                const int64_t j1 = HI[3 * t + 1], k0 = LO[3 * t + 2], k1 = HI[3 * t + 2];
                for (int64_t j = LO[3 * t + 1]; j <= j1; ++j) {
                    const double py = oy + h * double(j);
                    const double ey = py - gy;
                    double* __restrict__ Dj = D + j * nz;
                    int32_t* __restrict__ Tj = TR + j * nz;
                    for (int64_t k = k0; k <= k1; ++k) {
                        const double pz = oz + h * double(k);
                        const double best = std::min(Dj[k], r2);
                        const double ez = pz - gz;
                        const double g = std::sqrt(ex * ex + ey * ey + ez * ez) - rad;
                        if (g > 0.0 && g * g >= best) continue;
                        if (mn > 0.0) {
                            const double e = mx * (px - ax) + my * (py - ay) + mz * (pz - az);
                            if (e * e >= best) continue;
                        }
                        const double d = tri_dist2(cur, px, py, pz);
                        if (d < Dj[k]) {
                            Dj[k] = d;
                            Tj[k] = t32;
                        }
                    }
                }
            }
        }
    });
}

// far_distance: out (nx, ny, nz) float32. Returns false (the output unfinished) where a
// node's nearest band node (ix, iy, iz) lies off the grid or holds no triangle.
bool far_distance(In<double> V, In<int64_t> F, In<double> origin_, double h, In<double> dist2_,
                  In<int32_t> tri_, double r2, In<int32_t> ix_, In<int32_t> iy_, In<int32_t> iz_,
                  F32 out_, int threads) {
    const double* __restrict__ Vp = V.data();
    const int64_t* __restrict__ Fp = F.data();
    const double* origin = origin_.data();
    const int64_t T = int64_t(F.shape(0));
    const int64_t nx = int64_t(dist2_.shape(0)), ny = int64_t(dist2_.shape(1)),
                  nz = int64_t(dist2_.shape(2));
    const double* __restrict__ dist2 = dist2_.data();
    const int32_t* __restrict__ tri = tri_.data();
    const int32_t* __restrict__ ix = ix_.data();
    const int32_t* __restrict__ iy = iy_.data();
    const int32_t* __restrict__ iz = iz_.data();
    float* __restrict__ out = out_.data();
    std::atomic<bool> bad_{false};
    std::atomic<bool>* bad = &bad_;
    const int64_t plane = ny * nz;
    const double h_ = h, ox_ = origin[0], oy_ = origin[1], oz_ = origin[2], r2_ = r2;
    parallel_for(nx, plane_serial(nx, nx * plane), threads, [=](int64_t lo, int64_t hi) {
        const double h = h_, ox = ox_, oy = oy_, oz = oz_, r2 = r2_;
        Tri cur{};
        int64_t last = std::numeric_limits<int64_t>::min();  // no triangle yet
        for (int64_t i = lo; i < hi; ++i) {
            const double px = ox + h * double(i);
            for (int64_t j = 0; j < ny; ++j) {
                const double py = oy + h * double(j);
                const int64_t row = i * plane + j * nz;
                for (int64_t k = 0; k < nz; ++k) {
                    const int64_t n = row + k;
                    double d = dist2[n];
                    if (d > r2) {
                        const double pz = oz + h * double(k);
                        const int64_t a = ix[n], b = iy[n], c = iz[n];
                        if (a < 0 || a >= nx || b < 0 || b >= ny || c < 0 || c >= nz) {
                            bad->store(true, std::memory_order_relaxed);
                            return;
                        }
                        const int64_t t = tri[a * plane + b * nz + c];
                        if (t != last) {
                            if (t < 0 || t >= T) {
                                bad->store(true, std::memory_order_relaxed);
                                return;
                            }
                            prepare(cur, Vp + 3 * Fp[3 * t], Vp + 3 * Fp[3 * t + 1],
                                    Vp + 3 * Fp[3 * t + 2]);
                            last = t;
                        }
                        const double e = tri_dist2(cur, px, py, pz);
                        d = std::min(d, e);
                    }
                    out[n] = float(std::sqrt(d));
                }
            }
        }
    });
    return !bad_.load();
}

// surface_cells: out (ncx, ncy, ncz) bool, the coarse cells with a node within clear.
template <class T>
void surface_cells(In<T> udf_, int64_t s, double clear, Bool out_, int threads) {
    const int64_t nx = int64_t(udf_.shape(0)), ny = int64_t(udf_.shape(1)),
                  nz = int64_t(udf_.shape(2));
    const int64_t ncx = cells_of(nx, s), ncy = cells_of(ny, s), ncz = cells_of(nz, s);
    const T* __restrict__ udf = udf_.data();
    bool* __restrict__ out = out_.data();
    parallel_for(ncx, plane_serial(ncx, nx * ny * nz), threads, [&](int64_t alo, int64_t ahi) {
        for (int64_t a = alo; a < ahi; ++a) {
            for (int64_t b = 0; b < ncy; ++b) {
                for (int64_t c = 0; c < ncz; ++c) {
                    bool hit = false;
                    const int64_t ie = cell_end(a, s, nx), je = cell_end(b, s, ny),
                                  ke = cell_end(c, s, nz);
                    for (int64_t i = s * a; i <= ie && !hit; ++i)
                        for (int64_t j = s * b; j <= je && !hit; ++j) {
                            const T* row = udf + (i * ny + j) * nz;
                            for (int64_t k = s * c; k <= ke; ++k)
                                if (double(row[k]) <= clear) {
                                    hit = true;
                                    break;
                                }
                        }
                    out[(a * ncy + b) * ncz + c] = hit;
                }
            }
        }
    });
}

// The coarse cells a (of n, stride s) whose node range [s a, min(s (a + 1), n - 1)] holds
// node i, in increasing order: first, last (at most two).
inline void covering(int64_t i, int64_t s, int64_t nc, int64_t& first, int64_t& last) {
    last = std::min(i / s, nc - 1);
    first = (i % s == 0 && i > 0) ? i / s - 1 : i / s;
    first = std::max<int64_t>(first, 0);
}

// Over the node planes i of an (nx, ny, nz) int8/bool grid: zero the plane, then for every
// coarse cell (a, b, c) covering it (in the serial loop's order) whose dec(a, b, c) is not
// zero, write it (as V) at the cell's nodes (i, j, k) where keep(i, j, k) (every node when
// keep is none_skipped).
struct none_skipped {
    bool operator()(int64_t, int64_t, int64_t) const { return true; }
};

// S: the stride where it is known when compiling (2, 4), else 0. A run of S + 1 nodes is
// then written with constant-size stores: a loop of unknown length over bytes becomes a
// memset call, one for every three nodes at stride 2.
template <int S, class V, class Keep>
void over_cells_s(const int64_t nx, const int64_t ny, const int64_t nz, const int64_t ncx,
                  const int64_t ncy, const int64_t ncz, const int64_t s,
                  const int8_t* __restrict__ dec, V* __restrict__ out, int threads, Keep keep) {
    const int64_t plane = ny * nz;
    parallel_for(nx, plane_serial(nx, nx * plane), threads, [=](int64_t lo, int64_t hi) {
        for (int64_t i = lo; i < hi; ++i) {
            V* __restrict__ P = out + i * plane;
            std::fill(P, P + plane, V(0));
            int64_t a0, a1;
            covering(i, s, ncx, a0, a1);
            for (int64_t a = a0; a <= a1; ++a) {
                if (i < s * a || i > cell_end(a, s, nx)) continue;
                const int8_t* __restrict__ D = dec + a * ncy * ncz;
                for (int64_t b = 0; b < ncy; ++b) {
                    const int64_t j0 = s * b, je = cell_end(b, s, ny);
                    for (int64_t c = 0; c < ncz; ++c) {
                        const int8_t v = D[b * ncz + c];
                        if (v == 0) continue;
                        const V w = V(v);
                        const int64_t k0 = s * c, ke = cell_end(c, s, nz);
                        for (int64_t j = j0; j <= je; ++j) {
                            V* __restrict__ row = P + j * nz;
                            if (S > 0 && ke - k0 == S) {
                                for (int64_t q = 0; q <= S; ++q)
                                    if (keep(i, j, k0 + q)) row[k0 + q] = w;
                            } else {
                                for (int64_t k = k0; k <= ke; ++k)
                                    if (keep(i, j, k)) row[k] = w;
                            }
                        }
                    }
                }
            }
        }
    });
}

template <class V, class Keep>
void over_cells(int64_t nx, int64_t ny, int64_t nz, int64_t ncx, int64_t ncy, int64_t ncz,
                int64_t s, const int8_t* dec, V* out, int threads, Keep keep) {
    if (s == 2)
        over_cells_s<2>(nx, ny, nz, ncx, ncy, ncz, s, dec, out, threads, keep);
    else if (s == 4)
        over_cells_s<4>(nx, ny, nz, ncx, ncy, ncz, s, dec, out, threads, keep);
    else
        over_cells_s<0>(nx, ny, nz, ncx, ncy, ncz, s, dec, out, threads, keep);
}

// cell_nodes: out (nx, ny, nz) bool, the fine nodes of the marked coarse cells.
void cell_nodes(In<bool> cells_, int64_t s, Bool out_, int threads) {
    const int64_t ncx = int64_t(cells_.shape(0)), ncy = int64_t(cells_.shape(1)),
                  ncz = int64_t(cells_.shape(2));
    const int64_t nx = int64_t(out_.shape(0)), ny = int64_t(out_.shape(1)),
                  nz = int64_t(out_.shape(2));
    const int8_t* dec = reinterpret_cast<const int8_t*>(cells_.data());
    over_cells(nx, ny, nz, ncx, ncy, ncz, s, dec, out_.data(), threads, none_skipped{});
}

// classify_cells: sign (nx, ny, nz) int8 of the nodes of the coarse cells that their
// corners' winding numbers wc (>= (ncx + 1, ncy + 1, ncz + 1)) decide.
template <class W>
void classify_cells(In<W> wc_, In<bool> surface_, int64_t s, double lo_w, double hi_w, I8 sign_,
                    int threads) {
    const int64_t ncx = int64_t(surface_.shape(0)), ncy = int64_t(surface_.shape(1)),
                  ncz = int64_t(surface_.shape(2));
    const int64_t wy = int64_t(wc_.shape(1)), wz = int64_t(wc_.shape(2));
    const int64_t nx = int64_t(sign_.shape(0)), ny = int64_t(sign_.shape(1)),
                  nz = int64_t(sign_.shape(2));
    const W* __restrict__ wc = wc_.data();
    const bool* __restrict__ surface = surface_.data();
    // Each cell's decision first (-1 inside, +1 outside, 0 undecided or surface).
    std::vector<int8_t> dec_(static_cast<size_t>(ncx * ncy * ncz));
    int8_t* __restrict__ dec = dec_.data();
    parallel_for(ncx, plane_serial(ncx, nx * ny * nz), threads, [=](int64_t lo, int64_t hi) {
        for (int64_t a = lo; a < hi; ++a)
            for (int64_t b = 0; b < ncy; ++b)
                for (int64_t c = 0; c < ncz; ++c) {
                    const int64_t q = (a * ncy + b) * ncz + c;
                    int8_t v = 0;
                    if (!surface[q]) {
                        double wmin = 1e300, wmax = -1e300;
                        for (int da = 0; da < 2; ++da)
                            for (int db = 0; db < 2; ++db)
                                for (int dc = 0; dc < 2; ++dc) {
                                    const double w = double(wc[((a + da) * wy + (b + db)) * wz + (c + dc)]);
                                    wmin = std::min(wmin, w);
                                    wmax = std::max(wmax, w);
                                }
                        if (wmin > hi_w)
                            v = -1;
                        else if (wmax < lo_w)
                            v = 1;
                    }
                    dec[q] = v;
                }
    });
    over_cells(nx, ny, nz, ncx, ncy, ncz, s, dec, sign_.data(), threads, none_skipped{});
}

// _odd_axes: axes on which node (i, j, k) is off the stride-2 lattice (odd and not last).
inline int odd_axes(int64_t i, int64_t j, int64_t k, int64_t nx, int64_t ny, int64_t nz) {
    int m = 0;
    if (i % 2 == 1 && i != nx - 1) ++m;
    if (j % 2 == 1 && j != ny - 1) ++m;
    if (k % 2 == 1 && k != nz - 1) ++m;
    return m;
}

// _lower: the stride-2 lattice index at or just below node index i of n.
inline int64_t lower(int64_t i, int64_t n) { return (i % 2 == 1 && i != n - 1) ? i - 1 : i; }

// fine_needs: out (nx, ny, nz) bool.
template <class T>
void fine_needs(In<T> udf_, In<bool> surf2_, double h, Bool out_, int threads) {
    const int64_t nx = int64_t(udf_.shape(0)), ny = int64_t(udf_.shape(1)),
                  nz = int64_t(udf_.shape(2));
    const int64_t ncx = int64_t(surf2_.shape(0)), ncy = int64_t(surf2_.shape(1)),
                  ncz = int64_t(surf2_.shape(2));
    const T* __restrict__ udf = udf_.data();
    const int8_t* dec = reinterpret_cast<const int8_t*>(surf2_.data());
    const double t1 = 1.000001 * h * std::sqrt(1.0), t2 = 1.000001 * h * std::sqrt(2.0),
                 t3 = 1.000001 * h * std::sqrt(3.0);
    const int64_t plane = ny * nz;
    auto keep = [=](int64_t i, int64_t j, int64_t k) {
        const int m = odd_axes(i, j, k, nx, ny, nz);
        if (m == 0) return true;
        const double thr = m == 1 ? t1 : (m == 2 ? t2 : t3);
        return double(udf[i * plane + j * nz + k]) <= thr;
    };
    over_cells(nx, ny, nz, ncx, ncy, ncz, 2, dec, out_.data(), threads, keep);
}

// sign_from_corner: in place on sign (nx, ny, nz).
template <class T>
void sign_from_corner(In<T> udf_, I8 sign_, double h, int threads) {
    const int64_t nx = int64_t(udf_.shape(0)), ny = int64_t(udf_.shape(1)),
                  nz = int64_t(udf_.shape(2));
    const T* __restrict__ udf = udf_.data();
    int8_t* sign = sign_.data();
    const double thr[4] = {0.0, 1.000001 * h * std::sqrt(1.0), 1.000001 * h * std::sqrt(2.0),
                           1.000001 * h * std::sqrt(3.0)};
    const int64_t plane = ny * nz;
    parallel_for(nx, plane_serial(nx, nx * plane), threads, [&](int64_t lo, int64_t hi) {
        for (int64_t i = lo; i < hi; ++i)
            for (int64_t j = 0; j < ny; ++j)
                for (int64_t k = 0; k < nz; ++k) {
                    const int64_t n = i * plane + j * nz + k;
                    if (sign[n] != 0) continue;
                    const int m = odd_axes(i, j, k, nx, ny, nz);
                    if (m == 0 || double(udf[n]) <= thr[m]) continue;
                    // The corner is a lattice node (m == 0): never written here.
                    sign[n] = sign[lower(i, nx) * plane + lower(j, ny) * nz + lower(k, nz)];
                }
    });
}

// sign_from_corner_open: in place on sign; A, B (E, 3) the boundary edges in the grid's
// frame, wgrid (nx, ny, nz) the winding number (NaN where not evaluated).
template <class T, class W>
void sign_from_corner_open(In<T> udf_, I8 sign_, In<W> wgrid_, double h, In<double> A_,
                           In<double> B_, double margin, int threads) {
    const int64_t nx = int64_t(udf_.shape(0)), ny = int64_t(udf_.shape(1)),
                  nz = int64_t(udf_.shape(2));
    const T* __restrict__ udf = udf_.data();
    const W* __restrict__ wgrid = wgrid_.data();
    int8_t* sign = sign_.data();
    const int64_t E = int64_t(A_.shape(0));
    const double* Ap = A_.data();
    const double* Bp = B_.data();
    // Per edge: a, u = b - a, u.u (as _seg_dist2 computes them) and the length.
    struct Edge {
        double ax, ay, az, ux, uy, uz, uu, ln;
    };
    std::vector<Edge> edges(static_cast<size_t>(E));
    for (int64_t e = 0; e < E; ++e) {
        const double ax = Ap[3 * e], ay = Ap[3 * e + 1], az = Ap[3 * e + 2];
        const double bx = Bp[3 * e], by = Bp[3 * e + 1], bz = Bp[3 * e + 2];
        const double ux = bx - ax, uy = by - ay, uz = bz - az;
        const double ln = std::sqrt((bx - ax) * (bx - ax) + (by - ay) * (by - ay) +
                                    (bz - az) * (bz - az));
        edges[size_t(e)] = Edge{ax, ay, az, ux, uy, uz, ux * ux + uy * uy + uz * uz, ln};
    }
    const Edge* __restrict__ ed = edges.data();
    const double inv4pi = 1.0 / (4.0 * 3.141592653589793);
    const double delta_m[4] = {h * std::sqrt(0.0), h * std::sqrt(1.0), h * std::sqrt(2.0),
                               h * std::sqrt(3.0)};
    const int64_t plane = ny * nz;
    parallel_for(nx, plane_serial(nx, nx * plane), threads, [&](int64_t lo, int64_t hi) {
        for (int64_t i = lo; i < hi; ++i)
            for (int64_t j = 0; j < ny; ++j)
                for (int64_t k = 0; k < nz; ++k) {
                    const int64_t n = i * plane + j * nz + k;
                    if (sign[n] != 0) continue;
                    const int m = odd_axes(i, j, k, nx, ny, nz);
                    const double delta = delta_m[m];
                    if (m == 0 || double(udf[n]) <= 1.000001 * delta) continue;
                    const W wc = wgrid[lower(i, nx) * plane + lower(j, ny) * nz + lower(k, nz)];
                    if (!(wc == wc)) continue;  // NaN: the corner was not evaluated
                    const double px = double(i) * h, py = double(j) * h, pz = double(k) * h;
                    double total = 0.0;
                    bool ok = true;
                    for (int64_t e = 0; e < E; ++e) {
                        const Edge& g = ed[e];
                        const double wx = px - g.ax, wy = py - g.ay, wz = pz - g.az;
                        double t = 0.0;
                        if (g.uu > 0.0) {
                            t = (wx * g.ux + wy * g.uy + wz * g.uz) / g.uu;
                            t = std::min(std::max(t, 0.0), 1.0);
                        }
                        const double dx = wx - t * g.ux, dy = wy - t * g.uy, dz = wz - t * g.uz;
                        const double d = std::sqrt(dx * dx + dy * dy + dz * dz);
                        if (d <= delta) {
                            ok = false;
                            break;
                        }
                        total += g.ln / ((d - delta) * (d - delta));
                    }
                    const double w = double(wc);
                    if (ok && std::abs(w - 0.5) > delta * inv4pi * total + margin)
                        sign[n] = w > 0.5 ? int8_t(-1) : int8_t(1);
                }
    });
}

// apply_sign: udf = -udf where sign < 0, in place.
template <class T>
void apply_sign(Arr<T> udf_, In<int8_t> sign_, int threads) {
    const int64_t nx = int64_t(udf_.shape(0)), plane = int64_t(udf_.shape(1) * udf_.shape(2));
    T* __restrict__ udf = udf_.data();
    const int8_t* __restrict__ sign = sign_.data();
    parallel_for(nx, plane_serial(nx, nx * plane), threads, [&](int64_t lo, int64_t hi) {
        // Every value stored, negated or not: a select the compiler vectorizes.
        for (int64_t n = lo * plane; n < hi * plane; ++n) {
            const T v = udf[n];
            udf[n] = sign[n] < 0 ? -v : v;
        }
    });
}

// band_nearest_point: dist2 and idx (nx, ny, nz) written whole (inf / -1 where no point came
// within reach).
void band_nearest_point(In<double> P_, In<double> origin_, double h, int64_t nx, int64_t ny,
                        int64_t nz, double radius, F64 dist2_, I32 idx_, int threads) {
    const double* __restrict__ P = P_.data();
    const double* origin = origin_.data();
    const int64_t M = int64_t(P_.shape(0));
    const int64_t dims[3] = {nx, ny, nz};
    std::vector<int64_t> lo_i, hi_i, starts, items;
    item_ranges(P, P, M, origin, h, dims, radius, lo_i, hi_i);
    plane_lists(lo_i, hi_i, M, nx, starts, items);
    double* __restrict__ dist2 = dist2_.data();
    int32_t* __restrict__ idx = idx_.data();
    const int64_t plane = ny * nz;
    const double inf = std::numeric_limits<double>::infinity();
    const double h_ = h, ox_ = origin[0], oy_ = origin[1], oz_ = origin[2];
    const int64_t* __restrict__ LO = lo_i.data();
    const int64_t* __restrict__ HI = hi_i.data();
    const int64_t* __restrict__ ST = starts.data();
    const int64_t* __restrict__ IT = items.data();
    parallel_for(nx, plane_serial(nx, nx * plane), threads, [=](int64_t qlo, int64_t qhi) {
        // Locals, not the closure's members: a store through a row pointer could be one.
        const double h = h_, ox = ox_, oy = oy_, oz = oz_;
        for (int64_t q = qlo; q < qhi; ++q) {
            const int64_t i = interleaved(q, nx);
            double* __restrict__ D = dist2 + i * plane;
            int32_t* __restrict__ I = idx + i * plane;
            std::fill(D, D + plane, inf);
            std::fill(I, I + plane, int32_t(-1));
            const double px = ox + h * double(i);
            for (int64_t s = ST[i]; s < ST[i + 1]; ++s) {
                const int64_t t = IT[s];
                const double dx = px - P[3 * t];
                const double Py = P[3 * t + 1], Pz = P[3 * t + 2];
                const int32_t t32 = int32_t(t);
                const int64_t j1 = HI[3 * t + 1], k0 = LO[3 * t + 2], k1 = HI[3 * t + 2];
                for (int64_t j = LO[3 * t + 1]; j <= j1; ++j) {
                    const double dy = oy + h * double(j) - Py;
                    double* __restrict__ Dj = D + j * nz;
                    int32_t* __restrict__ Ij = I + j * nz;
                    for (int64_t k = k0; k <= k1; ++k) {
                        const double dz = oz + h * double(k) - Pz;
                        const double d = dx * dx + dy * dy + dz * dz;
                        if (d < Dj[k]) {
                            Dj[k] = d;
                            Ij[k] = t32;
                        }
                    }
                }
            }
        }
    });
}

// nearest_vertex_grid: out (nx, ny, nz) float32. Returns false (the output unfinished)
// where a node's nearest point, or its nearest band node, is off the point set or grid.
bool nearest_vertex_grid(In<double> P_, In<double> N_, In<double> origin_, double h,
                         In<double> dist2_, In<int32_t> idx_, double r2, In<int32_t> ix_,
                         In<int32_t> iy_, In<int32_t> iz_, F32 out_, int threads) {
    const double* __restrict__ P = P_.data();
    const double* __restrict__ N = N_.data();
    const double* origin = origin_.data();
    const int64_t M = int64_t(P_.shape(0));
    const int64_t nx = int64_t(dist2_.shape(0)), ny = int64_t(dist2_.shape(1)),
                  nz = int64_t(dist2_.shape(2));
    const double* __restrict__ dist2 = dist2_.data();
    const int32_t* __restrict__ idx = idx_.data();
    const int32_t* __restrict__ ix = ix_.data();
    const int32_t* __restrict__ iy = iy_.data();
    const int32_t* __restrict__ iz = iz_.data();
    float* __restrict__ out = out_.data();
    std::atomic<bool> bad_{false};
    std::atomic<bool>* bad = &bad_;
    const int64_t plane = ny * nz;
    const double h_ = h, ox_ = origin[0], oy_ = origin[1], oz_ = origin[2], r2_ = r2;
    parallel_for(nx, plane_serial(nx, nx * plane), threads, [=](int64_t lo, int64_t hi) {
        const double h = h_, ox = ox_, oy = oy_, oz = oz_, r2 = r2_;
        for (int64_t i = lo; i < hi; ++i) {
            const double px = ox + h * double(i);
            for (int64_t j = 0; j < ny; ++j) {
                const double py = oy + h * double(j);
                const int64_t row = i * plane + j * nz;
                for (int64_t k = 0; k < nz; ++k) {
                    const int64_t n = row + k;
                    const double pz = oz + h * double(k);
                    int64_t v = idx[n];
                    double d = dist2[n];
                    if (d > r2) {
                        const int64_t a = ix[n], b = iy[n], c = iz[n];
                        if (a < 0 || a >= nx || b < 0 || b >= ny || c < 0 || c >= nz) {
                            bad->store(true, std::memory_order_relaxed);
                            return;
                        }
                        const int64_t u = idx[a * plane + b * nz + c];
                        if (u < 0 || u >= M) {
                            bad->store(true, std::memory_order_relaxed);
                            return;
                        }
                        const double ex = px - P[3 * u], ey = py - P[3 * u + 1],
                                     ez = pz - P[3 * u + 2];
                        const double e = ex * ex + ey * ey + ez * ez;
                        if (e < d) {
                            d = e;
                            v = u;
                        }
                    }
                    if (v < 0 || v >= M) {
                        bad->store(true, std::memory_order_relaxed);
                        return;
                    }
                    const double dot = (px - P[3 * v]) * N[3 * v] +
                                       (py - P[3 * v + 1]) * N[3 * v + 1] +
                                       (pz - P[3 * v + 2]) * N[3 * v + 2];
                    out[n] = float(dot < 0.0 ? -std::sqrt(d) : std::sqrt(d));
                }
            }
        }
    });
    return !bad_.load();
}

// nearest_vertex_sdf: out (N,) the signed distance at points given the nearest vertex idx.
void nearest_vertex_sdf(In<double> points_, In<double> verts_, In<double> normals_,
                        In<int64_t> idx_, F64 out_, int threads) {
    const double* __restrict__ p = points_.data();
    const double* __restrict__ V = verts_.data();
    const double* __restrict__ N = normals_.data();
    const int64_t* __restrict__ idx = idx_.data();
    double* __restrict__ out = out_.data();
    const int64_t n = int64_t(points_.shape(0));
    parallel_for(n, SERIAL_POINTS, threads, [&](int64_t lo, int64_t hi) {
        for (int64_t q = lo; q < hi; ++q) {
            const int64_t v = idx[q];
            const double dx = p[3 * q] - V[3 * v];
            const double dy = p[3 * q + 1] - V[3 * v + 1];
            const double dz = p[3 * q + 2] - V[3 * v + 2];
            double d = std::sqrt(dx * dx + dy * dy + dz * dz);
            if (dx * N[3 * v] + dy * N[3 * v + 1] + dz * N[3 * v + 2] < 0.0) d = -d;
            out[q] = d;
        }
    });
}

}  // namespace

void register_sdf_kernels(nb::module_& m) {
    auto release = nb::call_guard<nb::gil_scoped_release>();
    m.def("sdf_point_triangle_dist2", &point_triangle_dist2, release);
    m.def("sdf_band_distance", &band_distance, release);
    m.def("sdf_far_distance", &far_distance, release);
    m.def("sdf_surface_cells", &surface_cells<float>, release);
    m.def("sdf_surface_cells", &surface_cells<double>, release);
    m.def("sdf_cell_nodes", &cell_nodes, release);
    m.def("sdf_classify_cells", &classify_cells<float>, release);
    m.def("sdf_classify_cells", &classify_cells<double>, release);
    m.def("sdf_fine_needs", &fine_needs<float>, release);
    m.def("sdf_fine_needs", &fine_needs<double>, release);
    m.def("sdf_sign_from_corner", &sign_from_corner<float>, release);
    m.def("sdf_sign_from_corner", &sign_from_corner<double>, release);
    m.def("sdf_sign_from_corner_open", &sign_from_corner_open<float, float>, release);
    m.def("sdf_sign_from_corner_open", &sign_from_corner_open<float, double>, release);
    m.def("sdf_sign_from_corner_open", &sign_from_corner_open<double, float>, release);
    m.def("sdf_sign_from_corner_open", &sign_from_corner_open<double, double>, release);
    m.def("sdf_apply_sign", &apply_sign<float>, release);
    m.def("sdf_apply_sign", &apply_sign<double>, release);
    m.def("sdf_band_nearest_point", &band_nearest_point, release);
    m.def("sdf_nearest_vertex_grid", &nearest_vertex_grid, release);
    m.def("sdf_nearest_vertex_sdf", &nearest_vertex_sdf, release);
}

}  // namespace ff
