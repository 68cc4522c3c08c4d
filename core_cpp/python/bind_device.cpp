#include "bindings.hpp"
#include "cube3/device.hpp"

namespace cube3::py {

void bind_device(pyb::module_& m) {
  pyb::class_<RenderRequest>(m, "RenderRequest")
      .def(pyb::init<>())
      .def_readwrite("camera", &RenderRequest::camera)
      .def_readwrite("width", &RenderRequest::width)
      .def_readwrite("height", &RenderRequest::height)
      .def_readwrite("params", &RenderRequest::params)
      .def("validate", &RenderRequest::validate);

  pyb::class_<Device>(m, "Device")
      .def(pyb::init<const std::string&, int>(), pyb::arg("engine") = "fast", pyb::arg("threads") = 0)
      .def_property_readonly("engine", &Device::engine_name)
      .def_property_readonly("threads", &Device::threads)
      .def("render",
           [](Device& dev, const Volume& vol, const RenderRequest& req) {
             req.validate();
             pyb::array_t<float> out({ssize_t(req.height), ssize_t(req.width), ssize_t(4)});
             float* p = out.mutable_data();
             {
               pyb::gil_scoped_release release;
               dev.render(vol, req, p);
             }
             return out;
           },
           pyb::arg("volume"), pyb::arg("request"))
      .def("stats", &Device::stats);
}

}  // namespace cube3::py
