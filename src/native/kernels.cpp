// Port of fiberfill/_kernels.py's numba kernels: the grid sample, the fit, placement's
// posing, the crimp, the coverage hash (see common.hpp for the rules).
#include "common.hpp"

namespace ff {

// Below this many points a kernel runs on one thread (the Python SERIAL_BELOW).
constexpr int64_t SERIAL_BELOW = int64_t(1) << 18;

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

void register_kernels(nb::module_& m) {
    auto release = nb::call_guard<nb::gil_scoped_release>();
    m.def("sample_grid", &sample_grid<float>, release);
    m.def("sample_grid", &sample_grid<double>, release);
}

}  // namespace ff
