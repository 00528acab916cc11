// fiberfill._core: the compiled kernels, one source file per kernel family.
#include "common.hpp"

namespace ff {
void register_kernels(nb::module_& m);           // kernels.cpp: fit, placement, crimp
void register_sdf_kernels(nb::module_& m);       // sdf_kernels.cpp: the grid build
void register_contact_kernels(nb::module_& m);   // contact_kernels.cpp: no-overlap pass
void register_material_kernels(nb::module_& m);  // material_kernels.cpp: stats, voxels
void register_flex_kernels(nb::module_& m);      // flex_kernels.cpp: --flex, --settle
void register_drop_kernels(nb::module_& m);      // drop_kernels.cpp: --settle's lay-down
void register_text(nb::module_& m);              // text.cpp: OBJ/pbrt number formatting
}  // namespace ff

NB_MODULE(_core, m) {
    m.doc() = "fiberfill's compiled kernels (private: call them through the Python wrappers)";
    ff::register_kernels(m);
    ff::register_sdf_kernels(m);
    ff::register_contact_kernels(m);
    ff::register_material_kernels(m);
    ff::register_flex_kernels(m);
    ff::register_drop_kernels(m);
    ff::register_text(m);
}
