#include "bindings.hpp"
#include "cube3/types.hpp"

namespace cube3::py {

void bind_types(pyb::module_& m) {
  pyb::class_<Camera>(m, "Camera")
      .def(pyb::init<>())
      .def_readwrite("position", &Camera::position)
      .def_readwrite("focal_point", &Camera::focal_point)
      .def_readwrite("view_up", &Camera::view_up)
      .def_readwrite("view_angle", &Camera::view_angle)
      .def_readwrite("parallel_projection", &Camera::parallel_projection)
      .def_readwrite("parallel_scale", &Camera::parallel_scale)
      .def("validate", &Camera::validate);

  pyb::enum_<Mode>(m, "Mode")
      .value("composite", Mode::Composite)
      .value("mip", Mode::Mip)
      .value("minip", Mode::Minip)
      .value("xray", Mode::Xray)
      .value("depth_cue", Mode::DepthCue)
      .value("first_opaque", Mode::FirstOpaque);
  m.def("mode_from_name", &mode_from_name);

  pyb::enum_<Gradient>(m, "Gradient").value("n6", Gradient::N6).value("n10", Gradient::N10).value("n26", Gradient::N26);

  pyb::class_<Shading>(m, "Shading")
      .def(pyb::init<>())
      .def_readwrite("enabled", &Shading::enabled)
      .def_readwrite("ambient", &Shading::ambient)
      .def_readwrite("diffuse", &Shading::diffuse)
      .def_readwrite("specular", &Shading::specular)
      .def_readwrite("specular_power", &Shading::specular_power);

  pyb::class_<ClipPlane>(m, "ClipPlane")
      .def(pyb::init([](Vec3 o, Vec3 n) { return ClipPlane{o, n}; }))
      .def_readwrite("origin", &ClipPlane::origin)
      .def_readwrite("normal", &ClipPlane::normal);

  pyb::class_<TransferFunction>(m, "TransferFunction")
      .def(pyb::init<>())
      .def_readwrite("color", &TransferFunction::color)
      .def_readwrite("opacity", &TransferFunction::opacity)
      .def_readwrite("range_lo", &TransferFunction::range_lo)
      .def_readwrite("range_hi", &TransferFunction::range_hi)
      .def_readwrite("table2d", &TransferFunction::table2d)
      .def_readwrite("table2d_nv", &TransferFunction::table2d_nv)
      .def_readwrite("table2d_ng", &TransferFunction::table2d_ng)
      .def_readwrite("gradient_max", &TransferFunction::gradient_max)
      .def("validate", &TransferFunction::validate)
      .def("eval_color", &TransferFunction::eval_color)
      .def("eval_opacity", &TransferFunction::eval_opacity);

  pyb::class_<RenderParams>(m, "RenderParams")
      .def(pyb::init<>())
      .def_readwrite("mode", &RenderParams::mode)
      .def_readwrite("tf", &RenderParams::tf)
      .def_readwrite("shading", &RenderParams::shading)
      .def_readwrite("gradient", &RenderParams::gradient)
      .def_readwrite("clip_planes", &RenderParams::clip_planes)
      .def_readwrite("sample_distance", &RenderParams::sample_distance)
      .def_readwrite("depth_cue_weight", &RenderParams::depth_cue_weight)
      .def_readwrite("opaque_threshold", &RenderParams::opaque_threshold)
      .def_readwrite("lattice", &RenderParams::lattice)
      .def_readwrite("lattice_lo", &RenderParams::lattice_lo)
      .def_readwrite("lattice_hi", &RenderParams::lattice_hi)
      .def_readwrite("region_lo", &RenderParams::region_lo)
      .def_readwrite("region_hi", &RenderParams::region_hi)
      .def_readwrite("output_extremum", &RenderParams::output_extremum)
      .def_property(
          "unshear", [](const RenderParams& p) { return p.unshear.m; },
          [](RenderParams& p, const std::array<double, 9>& m) { p.unshear.m = m; },
          "9 numbers, row-major: world -> the volume's grid frame (identity unless its axes are sheared)")
      .def("validate", &RenderParams::validate);
}

}  // namespace cube3::py
