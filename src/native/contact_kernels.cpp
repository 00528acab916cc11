// Port of fiberfill/contact_kernels.py's numba kernels (see common.hpp for the rules).
#include "common.hpp"

namespace ff {

void register_contact_kernels(nb::module_& m) { (void)m; }

}  // namespace ff
