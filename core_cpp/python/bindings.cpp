#include "bindings.hpp"

PYBIND11_MODULE(_core, m) {
  m.doc() = "Cube-3 device: the C++ volume pipeline and mesh renderer (private; use the cube3 package)";
  cube3::py::bind_types(m);
  cube3::py::bind_volume(m);
  cube3::py::bind_device(m);
  cube3::py::bind_units(m);
  cube3::py::bind_mesh(m);
  cube3::py::bind_encode(m);
}
