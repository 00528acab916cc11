// Port of fiberfill/sdf_kernels.py's numba kernels (see common.hpp for the rules).
#include "common.hpp"

namespace ff {

void register_sdf_kernels(nb::module_& m) { (void)m; }

}  // namespace ff
