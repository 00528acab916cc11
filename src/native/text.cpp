// Port of fiberfill/text.py's numba kernels (see common.hpp for the rules).
#include "common.hpp"

namespace ff {

void register_text(nb::module_& m) { (void)m; }

}  // namespace ff
