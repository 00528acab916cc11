// Port of fiberfill/material_kernels.py's numba kernels (see common.hpp for the rules).
#include "common.hpp"

namespace ff {

void register_material_kernels(nb::module_& m) { (void)m; }

}  // namespace ff
