#include <sstream>

#include "bindings.hpp"
#include "cube3/crc32c.hpp"
#include "cube3/volume.hpp"

namespace cube3::py {
namespace {

DType dtype_of(const pyb::array& a, const char* arg) {
  const auto dt = a.dtype();
  if (dt.is(pyb::dtype::of<uint8_t>())) return DType::U8;
  if (dt.is(pyb::dtype::of<uint16_t>())) return DType::U16;
  if (dt.is(pyb::dtype::of<float>())) return DType::F32;
  throw pyb::type_error(std::string(arg) + ": dtype " + std::string(pyb::str(dt)) +
                        " is not supported (expected uint8, uint16 or float32)");
}

// A C-contiguous 3D array of the volume's dtype.
pyb::array checked(const Volume& v, const pyb::array& a, const char* arg) {
  if (a.ndim() != 3)
    throw pyb::value_error(std::string(arg) +
                           ": expected a 3D array (z, y, x), got ndim = " + std::to_string(a.ndim()));
  if (dtype_of(a, arg) != v.desc().dtype)
    throw pyb::type_error(std::string(arg) + ": dtype " + std::string(pyb::str(a.dtype())) +
                          " differs from the volume's " + dtype_name(v.desc().dtype));
  return pyb::array::ensure(a, pyb::array::c_style);
}

// take_buffer() arrays own their memory through a capsule of this name (their numpy base),
// which holds a shared_ptr to it; commit_buffer() takes the memory back from there.
constexpr const char* kBufferCapsule = "cube3.VolumeBuffer";
using Storage = std::shared_ptr<std::byte[]>;

pyb::dtype numpy_dtype(DType t) {
  return t == DType::U8    ? pyb::dtype::of<uint8_t>()
         : t == DType::U16 ? pyb::dtype::of<uint16_t>()
                           : pyb::dtype::of<float>();
}

pyb::array buffer_array(const Volume& v, Storage buf) {
  const auto& d = v.desc();
  void* p = buf.get();
  pyb::capsule owner(new Storage(std::move(buf)), kBufferCapsule, [](void* q) { delete static_cast<Storage*>(q); });
  return pyb::array(numpy_dtype(d.dtype), std::vector<ssize_t>{d.nz, d.ny, d.nx}, p, owner);
}

Storage buffer_storage(const Volume& v, const pyb::array& a) {
  const pyb::object base = a.base();
  Storage* s = nullptr;
  if (base && PyCapsule_IsValid(base.ptr(), kBufferCapsule))
    s = static_cast<Storage*>(PyCapsule_GetPointer(base.ptr(), kBufferCapsule));
  if (!s || !*s || a.data() != s->get())
    throw pyb::type_error("commit_buffer: expected an array from take_buffer() (not a copy or a view of one)");
  if (!a.dtype().is(numpy_dtype(v.desc().dtype)) || size_t(a.nbytes()) != v.desc().bytes())
    throw pyb::value_error("commit_buffer: the buffer is not one of this volume's shape and dtype");
  return *s;
}

// A C-contiguous buffer's bytes (writable when asked).
pyb::buffer_info contiguous(const pyb::buffer& b, bool writable, const char* arg) {
  pyb::buffer_info info = b.request(writable);
  ssize_t expect = info.itemsize;
  for (ssize_t d = info.ndim - 1; d >= 0; --d) {
    if (info.shape[d] > 1 && info.strides[d] != expect)
      throw pyb::value_error(std::string(arg) + ": the buffer is not C-contiguous");
    expect *= info.shape[d];
  }
  return info;
}

}  // namespace

void bind_volume(pyb::module_& m) {
  m.def(
      "crc32c",
      [](const pyb::buffer& data, uint32_t crc) {
        auto in = contiguous(data, false, "data");
        pyb::gil_scoped_release release;
        return cube3::crc32c(in.ptr, size_t(in.size * in.itemsize), crc);
      },
      pyb::arg("data"), pyb::arg("crc") = 0,
      "CRC-32C of a bytes-like object, continuing from crc (as google_crc32c.extend).");
  m.def(
      "copy_crc32c",
      [](const pyb::buffer& dst, const pyb::buffer& src) {
        auto out = contiguous(dst, true, "dst");
        auto in = contiguous(src, false, "src");
        const size_t n = size_t(in.size * in.itemsize);
        if (size_t(out.size * out.itemsize) != n)
          throw pyb::value_error("copy_crc32c: dst holds " + std::to_string(out.size * out.itemsize) + " bytes, src " +
                                 std::to_string(n));
        pyb::gil_scoped_release release;
        return cube3::copy_crc32c(out.ptr, in.ptr, n);
      },
      pyb::arg("dst"), pyb::arg("src"),
      "Copy src into dst (same byte count) and return the CRC-32C of the bytes, reading src once; "
      "the GIL is released.");

  pyb::class_<Box>(m, "Box")
      .def_readonly("x0", &Box::x0)
      .def_readonly("y0", &Box::y0)
      .def_readonly("z0", &Box::z0)
      .def_readonly("x1", &Box::x1)
      .def_readonly("y1", &Box::y1)
      .def_readonly("z1", &Box::z1);

  pyb::class_<Volume, std::shared_ptr<Volume>>(m, "Volume")
      .def(pyb::init([](pyb::array data, Vec3 spacing, Vec3 origin) {
             if (data.ndim() != 3)
               throw pyb::value_error("volume: expected a 3D array (z, y, x), got ndim = " +
                                      std::to_string(data.ndim()));
             VolumeDesc d;
             d.dtype = dtype_of(data, "volume");
             d.nz = int(data.shape(0));
             d.ny = int(data.shape(1));
             d.nx = int(data.shape(2));
             d.spacing = spacing;
             d.origin = origin;
             auto c = pyb::array::ensure(data, pyb::array::c_style);
             const void* p = c.data();
             const size_t n = size_t(c.nbytes());
             pyb::gil_scoped_release release;
             return std::make_shared<Volume>(d, p, n);
           }),
           pyb::arg("data"), pyb::arg("spacing"), pyb::arg("origin"))
      .def_property_readonly("shape",
                             [](const Volume& v) { return pyb::make_tuple(v.desc().nz, v.desc().ny, v.desc().nx); })
      .def_property_readonly("dtype", [](const Volume& v) { return std::string(dtype_name(v.desc().dtype)); })
      .def_property_readonly("spacing", [](const Volume& v) { return v.desc().spacing; })
      .def_property_readonly("origin", [](const Volume& v) { return v.desc().origin; })
      .def_property_readonly("version", [](const Volume& v) { return v.snapshot()->version; })
      .def_property_readonly("dirty", [](const Volume& v) { return v.snapshot()->dirty; })
      .def("write",
           [](Volume& v, pyb::array a) {
             auto c = checked(v, a, "data");
             const auto& d = v.desc();
             if (c.shape(0) != d.nz || c.shape(1) != d.ny || c.shape(2) != d.nx) {
               std::ostringstream s;
               s << "data: shape (" << c.shape(0) << ", " << c.shape(1) << ", " << c.shape(2)
                 << ") differs from the volume's (" << d.nz << ", " << d.ny << ", " << d.nx << ")";
               throw pyb::value_error(s.str());
             }
             const void* p = c.data();
             const size_t n = size_t(c.nbytes());
             pyb::gil_scoped_release release;
             v.write(p, n);
           })
      .def("write_slab",
           [](Volume& v, int z0, pyb::array a) {
             auto c = checked(v, a, "slab");
             const auto& d = v.desc();
             if (c.shape(1) != d.ny || c.shape(2) != d.nx) {
               std::ostringstream s;
               s << "slab: cross-sections are (" << c.shape(1) << ", " << c.shape(2) << "), the volume's are (" << d.ny
                 << ", " << d.nx << ")";
               throw pyb::value_error(s.str());
             }
             const void* p = c.data();
             const size_t n = size_t(c.nbytes());
             const int nz = int(c.shape(0));
             pyb::gil_scoped_release release;
             v.write_slab(z0, nz, p, n);
           })
      .def("write_brick",
           [](Volume& v, int x0, int y0, int z0, pyb::array a) {
             auto c = checked(v, a, "brick");
             Box b{x0, y0, z0, x0 + int(c.shape(2)), y0 + int(c.shape(1)), z0 + int(c.shape(0))};
             const void* p = c.data();
             const size_t n = size_t(c.nbytes());
             pyb::gil_scoped_release release;
             v.write_brick(b, p, n);
           })
      .def("commit", &Volume::commit, pyb::call_guard<pyb::gil_scoped_release>())
      .def("take_buffer",
           [](Volume& v) {
             Storage buf;
             {
               pyb::gil_scoped_release release;
               buf = v.take_buffer();
             }
             return buffer_array(v, std::move(buf));
           })
      .def("commit_buffer",
           [](Volume& v, const pyb::array& a) {
             Storage buf = buffer_storage(v, a);
             pyb::gil_scoped_release release;
             v.commit_buffer(std::move(buf));
           })
      .def("has_pending_writes", &Volume::has_pending_writes)
      .def("to_numpy", [](const Volume& v) {
        auto snap = v.snapshot();
        const auto& d = snap->desc;
        std::vector<ssize_t> shape{d.nz, d.ny, d.nx};
        pyb::array out(numpy_dtype(d.dtype), shape);
        std::memcpy(out.mutable_data(), snap->data(), d.bytes());
        return out;
      });
}

}  // namespace cube3::py
