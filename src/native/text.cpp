// Port of fiberfill/io/_text.py's numba kernel: the fixed-point text of rows of numbers
// between literals for the OBJ and pbrt writers (see common.hpp for the rules). The
// wrapper has checked that every value is finite with |v| * 10**decimals < 9e18, that the
// decimals are 0 to 15 and that lit_start slices lit.
#include "common.hpp"

#include <Python.h>

#include <cstring>

namespace ff {
namespace {

// Bytes of one number at most: sign, 19 integer digits, point, 15 decimals (the Python
// _MAX_NUMBER is 40).
constexpr int64_t MAX_NUMBER = 40;

// "00" "01" ... "99": two digits at a time.
struct Pairs {
    char d[200];
    constexpr Pairs() : d() {
        for (int i = 0; i < 100; ++i) {
            d[2 * i] = char('0' + i / 10);
            d[2 * i + 1] = char('0' + i % 10);
        }
    }
};
constexpr Pairs PAIRS{};

// The decimal digits of v at p (no leading zeros; "0" for 0); returns the end.
inline char* put_uint(char* p, uint64_t v) {
    char tmp[20];
    char* e = tmp + sizeof tmp;
    char* b = e;
    while (v >= 100) {
        const uint64_t r = v % 100;
        v /= 100;
        b -= 2;
        std::memcpy(b, PAIRS.d + 2 * r, 2);
    }
    if (v >= 10) {
        b -= 2;
        std::memcpy(b, PAIRS.d + 2 * v, 2);
    } else {
        *--b = char('0' + v);
    }
    const size_t n = size_t(e - b);
    std::memcpy(p, b, n);
    return p + n;
}

// v < 10**w as exactly w digits (leading zeros kept) at p; returns the end.
inline char* put_fixed(char* p, uint64_t v, int w) {
    char* e = p + w;
    char* b = e;
    while (b - p >= 2) {
        const uint64_t r = v % 100;
        v /= 100;
        b -= 2;
        std::memcpy(b, PAIRS.d + 2 * r, 2);
    }
    if (b > p) *--b = char('0' + v);
    return e;
}

// Write the rows of values (R, C) into out, each lit[0] v0 lit[1] ... v(C-1) lit[C]: a number
// in fixed point with decimals[c] digits after the point, rounded half up on |v| (int64 of
// |v| * 10**d + 0.5), trailing zeros and a bare point dropped, "-" only where the
// rounded magnitude is not 0 (numba's _format_rows, digit for digit). Returns the bytes
// written.
size_t format_into(const double* values, int64_t rows, int64_t cols, const int64_t* decimals,
                   const uint8_t* lit, const int64_t* lit_start, char* out) {
    std::vector<double> scales(static_cast<size_t>(cols));
    std::vector<uint64_t> tens(static_cast<size_t>(cols));
    for (int64_t c = 0; c < cols; ++c) {
        // 10**d for d = 0 .. 15: exact in a double (numba's 10.0 ** d by squaring is too).
        uint64_t t = 1;
        for (int64_t k = 0; k < decimals[c]; ++k) t *= 10;
        tens[size_t(c)] = t;
        scales[size_t(c)] = double(t);
    }
    const char* L = reinterpret_cast<const char*>(lit);
    char* p = out;
    for (int64_t r = 0; r < rows; ++r) {
        const double* row = values + r * cols;
        for (int64_t c = 0;; ++c) {
            const int64_t l0 = lit_start[c], l1 = lit_start[c + 1];
            for (int64_t k = l0; k < l1; ++k) *p++ = L[k];
            if (c == cols) break;
            const double x = row[c];
            const double v = std::fabs(x) * scales[size_t(c)] + 0.5;
            // Always in range after the wrapper's checks; NaN would write 0.
            const uint64_t scaled = v < 9.2e18 ? uint64_t(int64_t(v)) : 0;
            if (x < 0 && scaled != 0) *p++ = '-';
            const uint64_t ten = tens[size_t(c)];
            const uint64_t ip = scaled / ten;
            uint64_t fp = scaled - ip * ten;
            p = put_uint(p, ip);
            if (fp != 0) {
                *p++ = '.';
                int dec = int(decimals[c]);
                while (fp % 10 == 0) {  // the trailing zeros dropped
                    fp /= 10;
                    --dec;
                }
                p = put_fixed(p, fp, dec);
            }
        }
    }
    return size_t(p - out);
}

// The text as a new bytes object: written into a bytes object of the largest size the rows
// can take, with the GIL released, then cut to its length.
nb::bytes format_rows(Arr<const double> values, Arr<const int64_t> decimals,
                      Arr<const uint8_t> lit, Arr<const int64_t> lit_start) {
    const int64_t rows = int64_t(values.shape(0)), cols = int64_t(values.shape(1));
    const int64_t per_row = int64_t(lit.shape(0)) + cols * MAX_NUMBER;
    PyObject* obj = PyBytes_FromStringAndSize(nullptr, Py_ssize_t(rows * per_row));
    if (!obj) throw nb::python_error();
    size_t n;
    {
        nb::gil_scoped_release release;
        n = format_into(values.data(), rows, cols, decimals.data(), lit.data(), lit_start.data(),
                        PyBytes_AS_STRING(obj));
    }
    if (_PyBytes_Resize(&obj, Py_ssize_t(n)) != 0) throw nb::python_error();
    return nb::steal<nb::bytes>(obj);
}

}  // namespace

void register_text(nb::module_& m) { m.def("format_rows", &format_rows); }

}  // namespace ff
