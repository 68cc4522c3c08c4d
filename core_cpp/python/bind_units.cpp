#include "bindings.hpp"

namespace cube3::py {

// Pipeline units (CFB addressing, view unit, Fast Bus, TRILIN, cone) exposed for
// tests and the Table 2 benchmark. Filled in by the sim engine's units.
void bind_units(pyb::module_& m) { (void)m.def_submodule("units", "Cube-3 pipeline units, for tests"); }

}  // namespace cube3::py
