// Port of fiberfill/_material_kernels.py's numba kernels: the segment hash, the contact
// pairs, the solid test of points, the capsule voxeliser and the box relabel (see
// common.hpp for the rules). The Python wrappers check shapes, dtypes and every index an
// input array holds before they call in.
#include "common.hpp"

#include <limits>
#include <mutex>

namespace ff {
namespace {

// Read-only inputs (a caller's array may be read-only).
using CF64 = Arr<const double>;
using CI64 = Arr<const int64_t>;

// Python's int(x) of a float as numba compiles it on x86-64 (cvttsd2si): truncation
// toward zero; NaN, the infinities and values outside int64's range give INT64_MIN.
// Written out so that no out-of-range conversion (undefined in C++) is ever made.
inline int64_t py_int(double x) {
    if (x >= -9223372036854775808.0 && x < 9223372036854775808.0) return int64_t(x);
    return std::numeric_limits<int64_t>::min();
}

// Squared distance of point (x, y, z) to segment a b.
inline double point_segment_sq(double x, double y, double z, const double* a, const double* b) {
    const double dx = b[0] - a[0], dy = b[1] - a[1], dz = b[2] - a[2];
    const double wx = x - a[0], wy = y - a[1], wz = z - a[2];
    const double dd = dx * dx + dy * dy + dz * dz;
    const double t = dd <= 0.0 ? 0.0 : clamp01((wx * dx + wy * dy + wz * dz) / dd);
    const double ex = wx - t * dx, ey = wy - t * dy, ez = wz - t * dz;
    return ex * ex + ey * ey + ez * ez;
}

// min(max(int((x - lo) / cell), 0), n - 1)
inline int64_t cell_of(double x, double lo, double cell, int64_t n) {
    return std::min(std::max(py_int((x - lo) / cell), int64_t(0)), n - 1);
}

// The segment hash as the kernels read it.
struct Hash {
    const double* p;       // points (V, 3)
    const int64_t* starts;  // (S,)
    double lo[3];
    double cell;
    int64_t nx, ny, nz;
    const int64_t* order;  // (S,)
    const int64_t* first;  // (nx ny nz + 1,)
};

Hash make_hash(const CF64& points, const CI64& starts, const CF64& lo, double cell, const CI64& dims,
               const CI64& order, const CI64& first) {
    const double* l = lo.data();
    const int64_t* d = dims.data();
    return Hash{points.data(), starts.data(), {l[0], l[1], l[2]}, cell, d[0], d[1], d[2],
                order.data(), first.data()};
}

// Fibers g > f that fiber f touches (some segment pair closer than r_f + r_g + gap), sorted,
// each once, into buf (numba's _touching).
void touching(int64_t f, const Hash& H, const int64_t* seg_off, const int64_t* fiber,
              const double* radius, double gap, std::vector<int64_t>& buf) {
    buf.clear();
    const double* P = H.p;
    const int64_t nx = H.nx, ny = H.ny, nz = H.nz;
    for (int64_t i = seg_off[f]; i < seg_off[f + 1]; ++i) {
        const double* pa = P + 3 * H.starts[i];
        const double* pb = pa + 3;
        const double mx = 0.5 * (pa[0] + pb[0]);
        const double my = 0.5 * (pa[1] + pb[1]);
        const double mz = 0.5 * (pa[2] + pb[2]);
        const double ux = pb[0] - pa[0], uy = pb[1] - pa[1], uz = pb[2] - pa[2];
        const double hi_ = 0.5 * std::sqrt(ux * ux + uy * uy + uz * uz);
        const int64_t cx = cell_of(mx, H.lo[0], H.cell, nx);
        const int64_t cy = cell_of(my, H.lo[1], H.cell, ny);
        const int64_t cz = cell_of(mz, H.lo[2], H.cell, nz);
        for (int64_t ix = std::max<int64_t>(cx - 1, 0); ix < std::min(cx + 2, nx); ++ix) {
            for (int64_t iy = std::max<int64_t>(cy - 1, 0); iy < std::min(cy + 2, ny); ++iy) {
                for (int64_t iz = std::max<int64_t>(cz - 1, 0); iz < std::min(cz + 2, nz); ++iz) {
                    const int64_t c = (ix * ny + iy) * nz + iz;
                    for (int64_t q = H.first[c]; q < H.first[c + 1]; ++q) {
                        const int64_t j = H.order[q];
                        const int64_t fj = fiber[j];
                        if (fj <= f || (!buf.empty() && buf.back() == fj)) continue;
                        const double* qa = P + 3 * H.starts[j];
                        const double* qb = qa + 3;
                        const double reach = radius[i] + radius[j] + gap + hi_;
                        // Midpoints further apart than both half lengths and the reach
                        // cannot touch: a cheap test before the exact distance.
                        const double ex = 0.5 * (qa[0] + qb[0]) - mx;
                        const double ey = 0.5 * (qa[1] + qb[1]) - my;
                        const double ez = 0.5 * (qa[2] + qb[2]) - mz;
                        const double vx = qb[0] - qa[0], vy = qb[1] - qa[1], vz = qb[2] - qa[2];
                        const double hj = 0.5 * std::sqrt(vx * vx + vy * vy + vz * vz);
                        const double rh = reach + hj;
                        if (ex * ex + ey * ey + ez * ez > rh * rh) continue;
                        const double d = seg_dist(pa, pb, qa, qb);
                        if (d <= radius[i] + radius[j] + gap) buf.push_back(fj);
                    }
                }
            }
        }
    }
    std::sort(buf.begin(), buf.end());
    buf.erase(std::unique(buf.begin(), buf.end()), buf.end());
}

// out (N,) = segment_distance of the rows of p0, p1, q0, q1 (N, 3).
void segment_distances(CF64 p0, CF64 p1, CF64 q0, CF64 q1, F64 out) {
    const int64_t n = int64_t(out.shape(0));
    const double *a = p0.data(), *b = p1.data(), *c = q0.data(), *d = q1.data();
    double* o = out.data();
    for (int64_t i = 0; i < n; ++i) o[i] = seg_dist(a + 3 * i, b + 3 * i, c + 3 * i, d + 3 * i);
}

// Sort segments into cells by their midpoints: order (S,) segment ids cell after cell, in
// segment order within a cell (numba's stable argsort of the keys), and first (ncell + 1,)
// the slice of order in each cell (common.hpp's counting_sort).
void segment_hash(CF64 points, CI64 starts, CF64 lo, double cell, CI64 dims, I64 order, I64 first) {
    const int64_t s = int64_t(starts.shape(0));
    const double* P = points.data();
    const int64_t* st = starts.data();
    const double* l = lo.data();
    const int64_t nx = dims.data()[0], ny = dims.data()[1], nz = dims.data()[2];
    const int64_t ncell = nx * ny * nz;
    std::vector<int64_t> keys(static_cast<size_t>(s));
    for (int64_t i = 0; i < s; ++i) {
        const double* a = P + 3 * st[i];
        const int64_t cx = cell_of(0.5 * (a[0] + a[3]), l[0], cell, nx);
        const int64_t cy = cell_of(0.5 * (a[1] + a[4]), l[1], cell, ny);
        const int64_t cz = cell_of(0.5 * (a[2] + a[5]), l[2], cell, nz);
        keys[size_t(i)] = (cx * ny + cy) * nz + cz;
    }
    std::vector<int64_t> rows(static_cast<size_t>(s));
    counting_sort(keys.data(), s, ncell, first.data(), rows.data());
    int64_t* o = order.data();
    for (int64_t i = 0; i < s; ++i) o[rows[size_t(i)]] = i;
}

// Below this many fibers the contact pass runs on one thread.
constexpr int64_t SERIAL_FIBERS_BELOW = 64;

// (P, 2) fiber pairs f < g that touch, in f order and g order within f.
nb::ndarray<nb::numpy, int64_t> contact_pairs(CF64 points, CI64 starts, CI64 seg_off, CI64 fiber,
                                               CF64 radius, double gap, CF64 lo, double cell,
                                               CI64 dims, CI64 order, CI64 first, int threads) {
    std::vector<int64_t> pairs;
    {
        nb::gil_scoped_release release;
        const Hash H = make_hash(points, starts, lo, cell, dims, order, first);
        const int64_t nf = int64_t(seg_off.shape(0)) - 1;
        const int64_t* so = seg_off.data();
        const int64_t* fb = fiber.data();
        const double* rad = radius.data();
        // Each chunk of fibers keeps its pairs; they are joined in fiber order after.
        std::vector<std::pair<int64_t, std::vector<int64_t>>> parts;
        std::mutex lock;
        parallel_for(nf, SERIAL_FIBERS_BELOW, threads, [&](int64_t a, int64_t b) {
            std::vector<int64_t> mine, buf;
            buf.reserve(64);
            for (int64_t f = a; f < b; ++f) {
                touching(f, H, so, fb, rad, gap, buf);
                for (int64_t g : buf) {
                    mine.push_back(f);
                    mine.push_back(g);
                }
            }
            std::lock_guard<std::mutex> hold(lock);
            parts.emplace_back(a, std::move(mine));
        });
        std::sort(parts.begin(), parts.end(),
                  [](const auto& x, const auto& y) { return x.first < y.first; });
        size_t total = 0;
        for (const auto& p : parts) total += p.second.size();
        pairs.reserve(total);
        for (const auto& p : parts) pairs.insert(pairs.end(), p.second.begin(), p.second.end());
    }
    const size_t n = pairs.size() / 2;
    return to_numpy(std::move(pairs), {n, 2});
}

// Below this many query points the solid test runs on one thread.
constexpr int64_t SERIAL_QUERIES_BELOW = 4096;

// out (Q,) = whether each query point lies within a segment's radius.
void points_in_fibers(CF64 query, CF64 points, CI64 starts, CF64 radius, CF64 lo, double cell,
                      CI64 dims, CI64 order, CI64 first, Bool out, int threads) {
    const Hash H = make_hash(points, starts, lo, cell, dims, order, first);
    const double* Q = query.data();
    const double* rad = radius.data();
    bool* o = out.data();
    const int64_t nx = H.nx, ny = H.ny, nz = H.nz;
    parallel_for(int64_t(query.shape(0)), SERIAL_QUERIES_BELOW, threads, [&](int64_t a, int64_t b) {
        for (int64_t p = a; p < b; ++p) {
            const double x = Q[3 * p], y = Q[3 * p + 1], z = Q[3 * p + 2];
            const int64_t cx = cell_of(x, H.lo[0], H.cell, nx);
            const int64_t cy = cell_of(y, H.lo[1], H.cell, ny);
            const int64_t cz = cell_of(z, H.lo[2], H.cell, nz);
            bool hit = false;
            for (int64_t ix = std::max<int64_t>(cx - 1, 0); ix < std::min(cx + 2, nx) && !hit; ++ix) {
                for (int64_t iy = std::max<int64_t>(cy - 1, 0); iy < std::min(cy + 2, ny) && !hit;
                     ++iy) {
                    for (int64_t iz = std::max<int64_t>(cz - 1, 0); iz < std::min(cz + 2, nz) && !hit;
                         ++iz) {
                        const int64_t c = (ix * ny + iy) * nz + iz;
                        for (int64_t q = H.first[c]; q < H.first[c + 1]; ++q) {
                            const int64_t j = H.order[q];
                            const double* pa = H.p + 3 * H.starts[j];
                            if (point_segment_sq(x, y, z, pa, pa + 3) <= rad[j] * rad[j]) {
                                hit = true;
                                break;
                            }
                        }
                    }
                }
            }
            o[p] = hit;
        }
    });
}

// Widen the interval [lo, hi] by [a, b] where a <= b.
inline void merge(double& lo, double& hi, double a, double b) {
    if (a <= b) {
        lo = std::min(lo, a);
        hi = std::max(hi, b);
    }
}

// The z interval where the line (x, y, z) lies in the capsule of segment a b and radius r
// (empty: lo > hi). The capsule is convex, so the union of its cylinder and two end balls
// meets the line in one interval.
inline void column_interval(double x, double y, const double* a, const double* b, double r,
                            double& lo, double& hi) {
    lo = 1e300;
    hi = -1e300;
    for (int e = 0; e < 2; ++e) {
        const double* c = e == 0 ? a : b;
        const double ex = x - c[0], ey = y - c[1];
        const double q = r * r - ex * ex - ey * ey;
        if (q >= 0.0) {
            const double w = std::sqrt(q);
            merge(lo, hi, c[2] - w, c[2] + w);
        }
    }
    const double dx = b[0] - a[0], dy = b[1] - a[1], dz = b[2] - a[2];
    const double length = std::sqrt(dx * dx + dy * dy + dz * dz);
    if (length <= 0.0) return;
    const double ux = dx / length, uy = dy / length, uz = dz / length;
    const double w0x = x - a[0], w0y = y - a[1];
    const double wu = w0x * ux + w0y * uy;  // (p - a) . u at z = a_z
    // Cylinder: |w|^2 - (w.u)^2 <= r^2 with w = (w0x, w0y, t), t = z - a_z.
    const double qa = 1.0 - uz * uz;
    const double qb = -2.0 * wu * uz;
    const double qc = w0x * w0x + w0y * w0y - wu * wu - r * r;
    // Slab: 0 <= wu + t uz <= length.
    double t0, t1;
    if (std::fabs(uz) > 1e-12) {
        const double s0 = -wu / uz, s1 = (length - wu) / uz;
        t0 = std::min(s0, s1);
        t1 = std::max(s0, s1);
    } else if (0.0 <= wu && wu <= length) {
        t0 = -1e300;
        t1 = 1e300;
    } else {
        return;
    }
    double c0, c1;
    if (qa > 1e-12) {
        const double disc = qb * qb - 4.0 * qa * qc;
        if (disc < 0.0) return;
        const double sq = std::sqrt(disc);
        c0 = (-qb - sq) / (2.0 * qa);
        c1 = (-qb + sq) / (2.0 * qa);
    } else if (qc <= 0.0) {
        c0 = -1e300;
        c1 = 1e300;
    } else {
        return;
    }
    merge(lo, hi, a[2] + std::max(t0, c0), a[2] + std::min(t1, c1));
}

// First and last voxel index whose centre lies in [u, v] (in voxels from the image's lower
// corner), clipped to 0 .. n - 1: max(int(ceil(u - 0.5)), 0), min(int(floor(v - 0.5)), n - 1).
inline int64_t first_index(double u) { return std::max(py_int(std::ceil(u - 0.5)), int64_t(0)); }
inline int64_t last_index(double v, int64_t n) {
    return std::min(py_int(std::floor(v - 0.5)), n - 1);
}

// Below this many segments the voxeliser runs on one thread.
constexpr int64_t SERIAL_SEGMENTS_BELOW = 256;

// Set image[i, j, k] = label where voxel centre lo + (i, j, k, + 0.5) h lies in the
// capsule of a segment. numba ran the segments in parallel, two of them sometimes setting
// the same voxel; here each thread owns a slab of x planes and draws every segment's part
// in it, so no voxel is written by two threads and the image never depends on the
// thread count (it is the union of the capsules in any order).
void voxelize_capsules(U8 image, CF64 points, CI64 starts, CF64 radius, CF64 lo, double h,
                       uint8_t label, int threads) {
    const int64_t nx = int64_t(image.shape(0)), ny = int64_t(image.shape(1)),
                  nz = int64_t(image.shape(2));
    const int64_t s = int64_t(starts.shape(0));
    const double* P = points.data();
    const int64_t* st = starts.data();
    const double* rad = radius.data();
    const double lx = lo.data()[0], ly = lo.data()[1], lz = lo.data()[2];
    uint8_t* img = image.data();
    // Each segment's x planes, found once.
    std::vector<int64_t> xs(static_cast<size_t>(2 * s));
    for (int64_t i = 0; i < s; ++i) {
        const double* a = P + 3 * st[i];
        const double* b = a + 3;
        const double r = rad[i];
        xs[size_t(2 * i)] = first_index((std::min(a[0], b[0]) - r - lx) / h);
        xs[size_t(2 * i + 1)] = last_index((std::max(a[0], b[0]) + r - lx) / h, nx);
    }
    const int64_t serial_below = s < SERIAL_SEGMENTS_BELOW ? std::numeric_limits<int64_t>::max() : 0;
    parallel_for(nx, serial_below, threads, [&](int64_t plane0, int64_t plane1) {
        for (int64_t i = 0; i < s; ++i) {
            const int64_t ix0 = std::max(xs[size_t(2 * i)], plane0);
            const int64_t ix1 = std::min(xs[size_t(2 * i + 1)], plane1 - 1);
            if (ix0 > ix1) continue;
            const double* a = P + 3 * st[i];
            const double* b = a + 3;
            const double r = rad[i];
            const int64_t iy0 = first_index((std::min(a[1], b[1]) - r - ly) / h);
            const int64_t iy1 = last_index((std::max(a[1], b[1]) + r - ly) / h, ny);
            for (int64_t ix = ix0; ix <= ix1; ++ix) {
                const double x = lx + (double(ix) + 0.5) * h;
                for (int64_t iy = iy0; iy <= iy1; ++iy) {
                    const double y = ly + (double(iy) + 0.5) * h;
                    double z0, z1;
                    column_interval(x, y, a, b, r, z0, z1);
                    if (z0 > z1) continue;
                    const int64_t k0 = first_index((z0 - lz) / h);
                    const int64_t k1 = last_index((z1 - lz) / h, nz);
                    uint8_t* col = img + (ix * ny + iy) * nz;
                    for (int64_t k = k0; k <= k1; ++k) col[k] = label;
                }
            }
        }
    });
}

// Below this many boxes the relabel runs on one thread.
constexpr int64_t SERIAL_BOXES_BELOW = 64;

// In each cube of size voxels from corner los[b] (clipped to the image), set voxels
// labelled src to dst. Each thread owns a slab of x planes (the boxes sorted by their first
// plane), so no voxel is read or written by two threads even where boxes overlap.
void relabel_boxes(U8 image, CI64 los, int64_t size, uint8_t src, uint8_t dst, int threads) {
    const int64_t nx = int64_t(image.shape(0)), ny = int64_t(image.shape(1)),
                  nz = int64_t(image.shape(2));
    const int64_t nb_ = int64_t(los.shape(0));
    const int64_t* L = los.data();
    uint8_t* img = image.data();
    // The boxes that meet the image, by their first plane (a counting sort).
    std::vector<int64_t> start(static_cast<size_t>(nx + 1), 0);
    auto clip = [&](int64_t b, int64_t axis, int64_t n, int64_t& u, int64_t& v) {
        u = std::max<int64_t>(L[3 * b + axis], 0);
        v = std::min<int64_t>(L[3 * b + axis] + size, n);
    };
    auto meets = [&](int64_t b) {
        int64_t u, v;
        clip(b, 0, nx, u, v);
        if (u >= v) return false;
        clip(b, 1, ny, u, v);
        if (u >= v) return false;
        clip(b, 2, nz, u, v);
        return u < v;
    };
    for (int64_t b = 0; b < nb_; ++b)
        if (meets(b)) start[size_t(std::max<int64_t>(L[3 * b], 0) + 1)] += 1;
    for (int64_t p = 0; p < nx; ++p) start[size_t(p + 1)] += start[size_t(p)];
    std::vector<int64_t> fill(start.begin(), start.end() - 1), boxes(static_cast<size_t>(start[size_t(nx)]));
    for (int64_t b = 0; b < nb_; ++b)
        if (meets(b)) boxes[size_t(fill[size_t(std::max<int64_t>(L[3 * b], 0))]++)] = b;
    const int64_t serial_below = nb_ < SERIAL_BOXES_BELOW ? std::numeric_limits<int64_t>::max() : 0;
    parallel_for(nx, serial_below, threads, [&](int64_t plane0, int64_t plane1) {
        // A box first on plane p reaches planes p .. p + size - 1.
        const int64_t from = std::max<int64_t>(plane0 - size + 1, 0);
        for (int64_t q = start[size_t(from)]; q < start[size_t(plane1)]; ++q) {
            const int64_t b = boxes[size_t(q)];
            int64_t i0, i1, j0, j1, k0, k1;
            clip(b, 0, nx, i0, i1);
            clip(b, 1, ny, j0, j1);
            clip(b, 2, nz, k0, k1);
            i0 = std::max(i0, plane0);
            i1 = std::min(i1, plane1);
            for (int64_t i = i0; i < i1; ++i)
                for (int64_t j = j0; j < j1; ++j) {
                    uint8_t* row = img + (i * ny + j) * nz;
                    for (int64_t k = k0; k < k1; ++k)
                        if (row[k] == src) row[k] = dst;
                }
        }
    });
}

}  // namespace

void register_material_kernels(nb::module_& m) {
    auto release = nb::call_guard<nb::gil_scoped_release>();
    m.def("segment_distances", &segment_distances, release);
    m.def("segment_hash", &segment_hash, release);
    m.def("contact_pairs", &contact_pairs);  // releases the GIL itself
    m.def("points_in_fibers", &points_in_fibers, release);
    m.def("voxelize_capsules", &voxelize_capsules, release);
    m.def("relabel_boxes", &relabel_boxes, release);
}

}  // namespace ff
