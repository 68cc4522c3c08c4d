// Frame encoders: the PNG of lossless frames (cube3/png_encoder.hpp), GIL released while
// it converts, filters and compresses.
#include "bindings.hpp"
#include "cube3/png_encoder.hpp"

namespace cube3::py {
namespace {

// An (h, w, 4) array, or a ValueError naming what came instead.
void check_rgba(const pyb::array& a, const char* what) {
  if (a.ndim() == 3 && a.shape(2) == 4) return;
  std::string shape;
  for (pyb::ssize_t i = 0; i < a.ndim(); ++i) shape += (i ? ", " : "") + std::to_string(a.shape(i));
  if (a.ndim() == 1) shape += ",";
  throw pyb::value_error(std::string("encode_png needs an (h, w, 4) array of ") + what + ", not shape (" + shape + ")");
}

template <class A, class F> pyb::bytes encode(const A& a, int level, F f) {
  std::string out;
  {
    pyb::gil_scoped_release release;
    out = f(a.data(), int(a.shape(1)), int(a.shape(0)), level);
  }
  return pyb::bytes(out);
}

}  // namespace

void bind_encode(pyb::module_& m) {
  m.def(
      "encode_png_premultiplied",
      [](const pyb::array_t<float, pyb::array::c_style | pyb::array::forcecast>& frame, int level) {
        check_rgba(frame, "premultiplied float RGBA");
        return encode(frame, level, encode_png_premultiplied);
      },
      pyb::arg("frame"), pyb::arg("level") = kPngDefaultLevel,
      "PNG (8-bit straight alpha, Up filter, libdeflate) of an (h, w, 4) premultiplied float RGBA frame");
  m.def(
      "encode_png_rgba8",
      [](const pyb::array_t<uint8_t, pyb::array::c_style>& rgba, int level) {
        check_rgba(rgba, "uint8 straight-alpha RGBA");
        return encode(rgba, level, encode_png_rgba8);
      },
      pyb::arg("rgba"), pyb::arg("level") = kPngDefaultLevel,
      "PNG (Up filter, libdeflate) of an (h, w, 4) uint8 straight-alpha RGBA image, stored as it is");
}

}  // namespace cube3::py
