// Thin pybind11 bindings of the device API: one bind_* function per unit,
// each in its own bind_<unit>.cpp, called from bindings.cpp.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "cube3/types.hpp"

// Vec3 <-> any sequence of three numbers (tuple, list, numpy array); returned as a tuple.
namespace pybind11::detail {
template <> struct type_caster<cube3::Vec3> {
  PYBIND11_TYPE_CASTER(cube3::Vec3, const_name("tuple[float, float, float]"));
  bool load(handle src, bool) {
    if (!src || !isinstance<sequence>(src) || isinstance<str>(src)) return false;
    auto seq = reinterpret_borrow<sequence>(src);
    if (seq.size() != 3) return false;
    for (size_t i = 0; i < 3; ++i) {
      PyObject* f = PyNumber_Float(seq[i].ptr());
      if (!f) {
        PyErr_Clear();
        return false;
      }
      value[int(i)] = PyFloat_AsDouble(f);
      Py_DECREF(f);
    }
    return true;
  }
  static handle cast(const cube3::Vec3& v, return_value_policy, handle) { return make_tuple(v.x, v.y, v.z).release(); }
};
}  // namespace pybind11::detail

namespace cube3::py {
namespace pyb = pybind11;
void bind_types(pyb::module_& m);   // bind_types.cpp: Camera, TransferFunction, RenderParams
void bind_volume(pyb::module_& m);  // bind_volume.cpp: Volume (double-buffered CFB)
void bind_device(pyb::module_& m);  // bind_device.cpp: Device, render, stats
void bind_units(pyb::module_& m);   // bind_units.cpp: pipeline units exposed for tests (CFB, view, bus, ...)
void bind_mesh(pyb::module_& m);    // bind_mesh.cpp: meshes, visibility sort, projected tetrahedra
void bind_encode(pyb::module_& m);  // bind_encode.cpp: frame encoders (PNG)
}  // namespace cube3::py
