#include "bindings.hpp"

namespace cube3::py {

// Unstructured meshes: filled in by core_cpp/src/mesh.
void bind_mesh(pyb::module_& m) { (void)m.def_submodule("mesh", "Unstructured meshes, visibility sort, projected tetrahedra"); }

}  // namespace cube3::py
