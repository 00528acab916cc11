// Shared pieces of fiberfill's compiled core: array views, the thread loop, the grid's
// trilinear sample. Kernels are plain loops over C-contiguous arrays; every check is done by
// the Python wrapper before it calls in (the kernels trust shapes, dtypes and bounds).
//
// Results must be bit-identical to the numba kernels they replace: the core is built
// without fast-math and with -ffp-contract=off (no fused multiply-add), and each kernel
// keeps the numba code's order of operations.
#pragma once

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <exception>
#include <limits>
#include <system_error>
#include <thread>
#include <utility>
#include <vector>

namespace nb = nanobind;

namespace ff {

// A C-contiguous CPU array of any shape; the wrapper has checked its shape and dtype.
template <class T>
using Arr = nb::ndarray<T, nb::c_contig, nb::device::cpu>;
using F64 = Arr<double>;
using F32 = Arr<float>;
using I64 = Arr<int64_t>;
using I32 = Arr<int32_t>;
using I8 = Arr<int8_t>;
using U8 = Arr<uint8_t>;
using Bool = Arr<bool>;

// How many chunks a thread takes in parallel_for, so that a thread that drew easy items
// takes more of them (the Python in_threads did the same).
constexpr int64_t CHUNKS_PER_THREAD = 8;
// At least this many chunks in a long loop, so that the calling thread looks for a stop
// (Interrupt) often enough: a 10 s kernel stops within about 0.25 s.
constexpr int64_t MIN_CHUNKS = 64;

// Stopping a kernel early: Ctrl-C, SIGTERM, or a fill its caller no longer wants (a
// superseded studio fill). The thread that called the kernel from Python looks between its
// chunks of work, at most every POLL_SECONDS, whether Python has a signal to deliver
// (PyErr_CheckSignals runs the handlers, which raise KeyboardInterrupt or the CLI's
// Terminated) or whether fiberfill._threads.poll() raises (the check of _threads.stop_when).
// The exception is kept, the other threads take no new chunk, and once they have joined it
// is thrown to the kernel's caller, where nanobind raises it again in Python. Short loops
// never look: they end first. A kernel's partial output is never returned.
class Interrupt {
  public:
    static constexpr double POLL_SECONDS = 0.05;

    Interrupt() : last_(std::chrono::steady_clock::now()) {}

    // Only the calling thread looks (a worker thread is unknown to Python).
    static bool on_worker() { return worker_flag(); }
    static void mark_worker() { worker_flag() = true; }

    bool stopped() const { return stop_.load(std::memory_order_relaxed); }

    // On the calling thread, between chunks: look at most every POLL_SECONDS.
    void poll() {
        if (on_worker() || stopped()) return;
        auto now = std::chrono::steady_clock::now();
        if (std::chrono::duration<double>(now - last_).count() < POLL_SECONDS) return;
        last_ = now;
        nb::gil_scoped_acquire gil;
        try {
            if (PyErr_CheckSignals() != 0) throw nb::python_error();
            nb::module_::import_("fiberfill._threads").attr("poll")();
        } catch (...) {
            error_ = std::current_exception();
            stop_.store(true);
        }
    }

    // After every thread has joined: the kept exception, thrown.
    void rethrow() {
        if (error_) std::rethrow_exception(error_);
    }

  private:
    static bool& worker_flag() {
        thread_local bool worker = false;
        return worker;
    }
    std::atomic<bool> stop_{false};
    std::exception_ptr error_;
    std::chrono::steady_clock::time_point last_;
};

// Run fn(lo, hi) over the items 0 .. count in contiguous chunks on `threads` threads, the
// calling one among them; on the calling thread alone when count < serial_below or
// threads <= 1. Items must be independent, so the result never depends on the thread
// count (nor on the chunks). Threads are started for the call and joined before it
// returns: no pool lives on (nothing to forget in a forked child), and starting two threads
// costs about 0.1 ms. The caller has released the GIL (or holds it: Interrupt takes it
// again either way). A stop (Interrupt) is thrown once every thread has joined.
template <class F>
void parallel_for(int64_t count, int64_t serial_below, int threads, F&& fn) {
    int64_t n = std::min<int64_t>(threads, count);
    if (count <= 0) return;
    if (count < serial_below) {
        fn(int64_t(0), count);
        return;
    }
    if (n < 1) n = 1;
    const int64_t chunks = std::min(count, std::max(n * CHUNKS_PER_THREAD, MIN_CHUNKS));
    Interrupt stop;
    if (n == 1) {
        for (int64_t c = 0; c < chunks && !stop.stopped(); ++c) {
            fn(count * c / chunks, count * (c + 1) / chunks);
            stop.poll();
        }
        stop.rethrow();
        return;
    }
    std::atomic<int64_t> next{0};
    auto work = [&]() {
        while (!stop.stopped()) {
            int64_t c = next.fetch_add(1);
            if (c >= chunks) return;
            int64_t lo = count * c / chunks, hi = count * (c + 1) / chunks;
            if (lo < hi) fn(lo, hi);
            stop.poll();
        }
    };
    std::vector<std::thread> pool;
    pool.reserve(size_t(n - 1));
    for (int64_t t = 0; t < n - 1; ++t) {
        // A thread the system will not start is work for the others (chunks are taken as
        // threads come free), never a std::terminate from a half-built pool.
        try {
            pool.emplace_back([&work] {
                Interrupt::mark_worker();
                work();
            });
        } catch (const std::system_error&) {
            break;
        }
    }
    work();
    for (auto& t : pool) t.join();
    stop.rethrow();
}

// A node grid as the trilinear sample reads it: values (nx, ny, nz) C-ordered, its origin,
// 1 / h and h (numba's _kernels._grid).
template <class T>
struct Grid {
    const T* v;
    int64_t nx, ny, nz;
    double ox, oy, oz, inv_h, h;
};

template <class T>
inline Grid<T> make_grid(const Arr<const T>& values, const F64& origin, double h) {
    const double* o = origin.data();
    return Grid<T>{values.data(), int64_t(values.shape(0)), int64_t(values.shape(1)),
                   int64_t(values.shape(2)), o[0], o[1], o[2], 1.0 / h, h};
}

// Trilinear sample of the grid; outside it, the boundary value plus the distance to the
// grid box, so the value keeps growing away from the shape (SPEC §3). The same operations
// in the same order as numba's _kernels._trilinear. A NaN point samples as NaN (numba read
// outside the grid there: its int() of NaN is INT64_MIN); the box test is written so that
// a NaN coordinate fails it and takes the outside branch, which alone tests for NaN (a test
// on every sample cost the fit 17% of its instructions). The wrappers have checked that
// the origin and 1 / h are finite, so only a NaN coordinate makes a NaN grid coordinate.
template <class T>
inline double trilinear(const Grid<T>& g, double x, double y, double z) {
    double gx = (x - g.ox) * g.inv_h;
    double gy = (y - g.oy) * g.inv_h;
    double gz = (z - g.oz) * g.inv_h;
    double ext = 0.0;
    const double hx = double(g.nx) - 1.0, hy = double(g.ny) - 1.0, hz = double(g.nz) - 1.0;
    if (!(gx >= 0.0 && gx <= hx && gy >= 0.0 && gy <= hy && gz >= 0.0 && gz <= hz)) {
        if (gx != gx || gy != gy || gz != gz) return std::numeric_limits<double>::quiet_NaN();
        double cx = std::min(std::max(gx, 0.0), hx);
        double cy = std::min(std::max(gy, 0.0), hy);
        double cz = std::min(std::max(gz, 0.0), hz);
        double dx = gx - cx, dy = gy - cy, dz = gz - cz;
        ext = g.h * std::sqrt(dx * dx + dy * dy + dz * dz);
        gx = cx;
        gy = cy;
        gz = cz;
    }
    int64_t i = std::min<int64_t>(int64_t(gx), g.nx - 2);
    int64_t j = std::min<int64_t>(int64_t(gy), g.ny - 2);
    int64_t k = std::min<int64_t>(int64_t(gz), g.nz - 2);
    double fx = gx - double(i), fy = gy - double(j), fz = gz - double(k);
    const int64_t sx = g.ny * g.nz, nz = g.nz;
    const int64_t b = (i * g.ny + j) * nz + k;
    const T* v = g.v;
    double c00 = double(v[b]) * (1.0 - fx) + double(v[b + sx]) * fx;
    double c10 = double(v[b + nz]) * (1.0 - fx) + double(v[b + sx + nz]) * fx;
    double c01 = double(v[b + 1]) * (1.0 - fx) + double(v[b + sx + 1]) * fx;
    double c11 = double(v[b + nz + 1]) * (1.0 - fx) + double(v[b + sx + nz + 1]) * fx;
    double c0 = c00 * (1.0 - fy) + c10 * fy;
    double c1 = c01 * (1.0 - fy) + c11 * fy;
    return c0 * (1.0 - fz) + c1 * fz + ext;
}

// The centre after translation move m (0 to 5: +x, -x, +y, -y, +z, -z) by step.
inline void translated(double cx, double cy, double cz, int m, double step, double& tx,
                       double& ty, double& tz) {
    const double d = (m % 2 == 0) ? step : -step;
    const int axis = m / 2;
    tx = axis == 0 ? cx + d : cx;
    ty = axis == 1 ? cy + d : cy;
    tz = axis == 2 ? cz + d : cz;
}

// out = Rot_axis(angle) @ r for the n rows of r (n, 3), with c, s the angle's cos and sin.
inline void rotate_into(const double* r, double* out, int64_t n, int axis, double c, double s) {
    for (int64_t i = 0; i < n; ++i) {
        const double x = r[3 * i], y = r[3 * i + 1], z = r[3 * i + 2];
        if (axis == 0) {
            out[3 * i] = x;
            out[3 * i + 1] = c * y - s * z;
            out[3 * i + 2] = s * y + c * z;
        } else if (axis == 1) {
            out[3 * i] = c * x + s * z;
            out[3 * i + 1] = y;
            out[3 * i + 2] = -s * x + c * z;
        } else {
            out[3 * i] = c * x - s * y;
            out[3 * i + 1] = s * x + c * y;
            out[3 * i + 2] = z;
        }
    }
}

// out (3, 3, row-major) = Rot_axis(angle) @ R; out must not alias R.
inline void rotate_matrix(const double* R, double* out, int axis, double c, double s) {
    for (int col = 0; col < 3; ++col) {
        const double x = R[col], y = R[3 + col], z = R[6 + col];
        if (axis == 0) {
            out[col] = x;
            out[3 + col] = c * y - s * z;
            out[6 + col] = s * y + c * z;
        } else if (axis == 1) {
            out[col] = c * x + s * z;
            out[3 + col] = y;
            out[6 + col] = -s * x + c * z;
        } else {
            out[col] = c * x - s * y;
            out[3 + col] = s * x + c * y;
            out[6 + col] = z;
        }
    }
}

// out = Rot_u(angle) @ r for the n rows of r (n, 3) about the unit vector u (Rodrigues).
inline void rotate_about(const double* r, double* out, int64_t n, const double* u, double c,
                         double s) {
    const double ux = u[0], uy = u[1], uz = u[2], k = 1.0 - c;
    for (int64_t i = 0; i < n; ++i) {
        const double x = r[3 * i], y = r[3 * i + 1], z = r[3 * i + 2];
        const double d = (ux * x + uy * y + uz * z) * k;
        out[3 * i] = x * c + (uy * z - uz * y) * s + ux * d;
        out[3 * i + 1] = y * c + (uz * x - ux * z) * s + uy * d;
        out[3 * i + 2] = z * c + (ux * y - uy * x) * s + uz * d;
    }
}

// A turn of the search: about x, y or z (axis 0 to 2, rotate_into), or about the fiber's
// own axis u (axis 3, rotate_about): the rows of r (n, 3); a matrix R is 3 rows.
inline void turn(const double* r, double* out, int64_t n, int axis, const double* u, double c,
                 double s) {
    if (axis == 3) {
        rotate_about(r, out, n, u, c, s);
    } else {
        rotate_into(r, out, n, axis, c, s);
    }
}

// out (3, 3, row-major) = Rot(angle) @ R about axis 0 to 2 or u (axis 3); out must not alias R.
inline void turn_matrix(const double* R, double* out, int axis, const double* u, double c,
                        double s) {
    if (axis != 3) {
        rotate_matrix(R, out, axis, c, s);
        return;
    }
    double cols[9];  // R's columns as rows
    for (int col = 0; col < 3; ++col)
        for (int row = 0; row < 3; ++row) cols[3 * col + row] = R[3 * row + col];
    double turned[9];
    rotate_about(cols, turned, 3, u, c, s);
    for (int col = 0; col < 3; ++col)
        for (int row = 0; row < 3; ++row) out[3 * row + col] = turned[3 * col + row];
}

// Fiber f's own axis in spin (F, 3, or nullptr: every fiber free), or nullptr where its row
// is zero (that fiber turns freely).
inline const double* spin_of(const double* spin, int64_t f) {
    if (!spin) return nullptr;
    const double* u = spin + 3 * f;
    return (u[0] == 0.0 && u[1] == 0.0 && u[2] == 0.0) ? nullptr : u;
}

// A numpy array that owns a std::vector's storage (call with the GIL held).
template <class T>
nb::ndarray<nb::numpy, T> to_numpy(std::vector<T>&& data, std::initializer_list<size_t> shape) {
    auto* heap = new std::vector<T>(std::move(data));
    nb::capsule owner(heap, [](void* p) noexcept { delete static_cast<std::vector<T>*>(p); });
    return nb::ndarray<nb::numpy, T>(heap->data(), shape, owner);
}

template <class T>
nb::ndarray<nb::numpy, T> to_numpy(std::vector<T>&& data) {
    size_t n = data.size();
    return to_numpy(std::move(data), {n});
}

// ---- shared geometry: segment distance and the counting sort of cell hashes ----------------

// min(max(x, 0.0), 1.0) as Python (and numba) evaluate it: std::max / std::min keep the
// first argument on ties and NaN, as Python's max / min do.
inline double clamp01(double x) { return std::min(std::max(x, 0.0), 1.0); }

// Parameters (s, t) of the closest points p0 + s d1 and q0 + t d2 of segments p0 p1 and
// q0 q1 (Ericson, Real-Time Collision Detection, 5.1.9, with the degenerate cases), from
// d1 = p1 - p0, d2 = q1 - q0 and r = p0 - q0. The one segment-distance rule of the core
// (the contact pass, its closest points and the stats' contacts all call it): segments
// closer to parallel than denom <= 1e-14 a e take s = 0, since s from the formula would
// be rounding noise there; any s then gives the distance between the two lines.
inline void seg_params(double d1x, double d1y, double d1z, double d2x, double d2y, double d2z,
                       double rx, double ry, double rz, double& s, double& t) {
    const double a = d1x * d1x + d1y * d1y + d1z * d1z;
    const double e = d2x * d2x + d2y * d2y + d2z * d2z;
    const double f = d2x * rx + d2y * ry + d2z * rz;
    const double eps = 1e-300;
    if (a <= eps && e <= eps) {
        s = 0.0;
        t = 0.0;
        return;
    }
    if (a <= eps) {
        s = 0.0;
        t = clamp01(f / e);
        return;
    }
    const double c = d1x * rx + d1y * ry + d1z * rz;
    if (e <= eps) {
        t = 0.0;
        s = clamp01(-c / a);
        return;
    }
    const double b = d1x * d2x + d1y * d2y + d1z * d2z;
    const double denom = a * e - b * b;
    s = denom > 1e-14 * a * e ? clamp01((b * f - c * e) / denom) : 0.0;
    t = (b * s + f) / e;
    if (t < 0.0) {
        t = 0.0;
        s = clamp01(-c / a);
    } else if (t > 1.0) {
        t = 1.0;
        s = clamp01((b - c) / a);
    }
}

// Distance between segments p0 p1 and q0 q1 (seg_params' closest points).
inline double seg_dist(double p0x, double p0y, double p0z, double p1x, double p1y, double p1z,
                       double q0x, double q0y, double q0z, double q1x, double q1y, double q1z) {
    const double d1x = p1x - p0x, d1y = p1y - p0y, d1z = p1z - p0z;
    const double d2x = q1x - q0x, d2y = q1y - q0y, d2z = q1z - q0z;
    const double rx = p0x - q0x, ry = p0y - q0y, rz = p0z - q0z;
    double s, t;
    seg_params(d1x, d1y, d1z, d2x, d2y, d2z, rx, ry, rz, s, t);
    const double dx = rx + d1x * s - d2x * t;
    const double dy = ry + d1y * s - d2y * t;
    const double dz = rz + d1z * s - d2z * t;
    return std::sqrt(dx * dx + dy * dy + dz * dz);
}

// The same for segments given as 3 doubles each.
inline double seg_dist(const double* p0, const double* p1, const double* q0, const double* q1) {
    return seg_dist(p0[0], p0[1], p0[2], p1[0], p1[1], p1[2], q0[0], q0[1], q0[2], q1[0], q1[1],
                    q1[2]);
}

// Counting sort of n items by key (0 <= key < ncell): start (ncell + 1) becomes the first
// row of each cell (start[ncell] = n), row[i] the row of item i; within a cell the items
// keep their order (a stable sort, as numba's argsort of the keys). row may alias key.
inline void counting_sort(const int64_t* key, int64_t n, int64_t ncell, int64_t* start,
                          int64_t* row) {
    std::fill(start, start + ncell + 1, int64_t(0));
    for (int64_t i = 0; i < n; ++i) start[key[i] + 1] += 1;
    for (int64_t c = 0; c < ncell; ++c) start[c + 1] += start[c];
    std::vector<int64_t> next(start, start + ncell);
    for (int64_t i = 0; i < n; ++i) row[i] = next[size_t(key[i])]++;
}

}  // namespace ff
