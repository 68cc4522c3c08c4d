#include "bindings.hpp"
#include "cube3/device.hpp"

#include <memory>
#include <optional>
#include <string>

namespace cube3::py {

void bind_device(pyb::module_& m) {
  pyb::class_<RenderRequest>(m, "RenderRequest")
      .def(pyb::init<>())
      .def_readwrite("camera", &RenderRequest::camera)
      .def_readwrite("width", &RenderRequest::width)
      .def_readwrite("height", &RenderRequest::height)
      .def_readwrite("params", &RenderRequest::params)
      .def("validate", &RenderRequest::validate);

  // Render cancellation (cube3/engine.hpp): cancel() may be called from any thread, with or
  // without the GIL; the device checks the flag between tiles without the GIL.
  pyb::class_<CancelToken, std::shared_ptr<CancelToken>>(m, "CancelToken")
      .def(pyb::init<>())
      .def("cancel", &CancelToken::cancel, "Ask the render using this token to stop (thread-safe).")
      .def_property_readonly("cancelled", &CancelToken::cancelled)
      .def("__repr__", [](const CancelToken& t) {
        return std::string("CancelToken(cancelled=") + (t.cancelled() ? "True" : "False") + ")";
      });
  pyb::register_exception<RenderCancelled>(m, "RenderCancelled", PyExc_Exception);

  pyb::class_<Device>(m, "Device")
      .def(pyb::init<const std::string&, int>(), pyb::arg("engine") = "fast", pyb::arg("threads") = 0)
      .def_property_readonly("engine", &Device::engine_name)
      .def_property_readonly("threads", &Device::threads)
      .def(
          "render",
          // std::optional, so the signature (and cube3/_core/__init__.pyi) says `CancelToken | None`.
          [](Device& dev, const Volume& vol, const RenderRequest& req,
             std::optional<std::shared_ptr<CancelToken>> cancel) {
            RenderRequest r = req;                        // Device::render checks it (once)
            r.cancel = cancel ? cancel->get() : nullptr;  // `cancel` holds the token alive for the render
            pyb::array_t<float> out({ssize_t(r.height), ssize_t(r.width), ssize_t(4)});
            float* p = out.mutable_data();
            {
              pyb::gil_scoped_release release;
              dev.render(vol, r, p);
            }
            return out;
          },
          pyb::arg("volume"), pyb::arg("request"), pyb::arg("cancel") = pyb::none())
      .def("stats", &Device::stats);
}

}  // namespace cube3::py
