#include <map>
#include <string>

#include "bindings.hpp"
// Unit headers live beside their sources (core_cpp/src), not in the public include dir.
#include "../src/pipeline/cone.hpp"
#include "../src/pipeline/trilin.hpp"
#include "../src/view/view_unit.hpp"
#include "../src/volume/cfb.hpp"

namespace cube3::py {

// Pipeline units (CFB addressing, view unit, Fast Bus maps, TRILIN, cone) exposed for
// tests and the Table 2 benchmark. Thin: the C++ headers document them.
void bind_units(pyb::module_& m0) {
  auto m = m0.def_submodule("units", "Cube-3 pipeline units, for tests");
  m.def(
      "cfb_module",
      [](int x, int y, int z, int n) {
        if (n < 1) throw std::invalid_argument("n = " + std::to_string(n) + " must be >= 1");
        return sim::CFB::module_of(x, y, z, n);
      },
      pyb::arg("x"), pyb::arg("y"), pyb::arg("z"), pyb::arg("n"));
  m.def("discrete_ray", &sim::discrete_ray, pyb::arg("p0"), pyb::arg("p1"),
        "26-connected voxels of the ray from p0 to p1 (3D Bresenham, non-integer end points)");
  m.def(
      "bus_channel_map",
      [](int n, int mm, int len, int k0, int dest) {
        const auto map = sim::bus_channel_map(n, mm, len, k0, dest);
        pyb::array_t<int> src({mm, map.channels}), dst({mm, map.channels});
        std::copy(map.src.begin(), map.src.end(), src.mutable_data());
        std::copy(map.dst.begin(), map.dst.end(), dst.mutable_data());
        return pyb::make_tuple(src, dst, sim::bus_map_conflict_free(map));
      },
      pyb::arg("n"), pyb::arg("m"), pyb::arg("beam_length"), pyb::arg("k0"), pyb::arg("dest_offset"),
      "(src, dst, conflict_free): modules per [time slice, channel], -1 idle");
  m.def(
      "count_parallel_frame",
      [](int nx, int ny, int nz, Vec3 dir, int mm) {
        sim::FrameTransfers f;
        {
          pyb::gil_scoped_release release;
          f = sim::count_parallel_frame(nx, ny, nz, dir, mm);
        }
        pyb::dict d;
        d["prps"] = f.prps, d["beams"] = f.beams, d["voxels"] = f.voxels, d["time_slices"] = f.time_slices;
        return d;
      },
      pyb::arg("nx"), pyb::arg("ny"), pyb::arg("nz"), pyb::arg("direction"), pyb::arg("m") = 16,
      "Fast Bus load of one parallel frame, counted from the view's beam lists and bus maps");
  m.def(
      "trilin",
      [](pyb::array_t<uint16_t, pyb::array::c_style | pyb::array::forcecast> cubes,
         pyb::array_t<int, pyb::array::c_style | pyb::array::forcecast> fracs) {
        if (cubes.ndim() != 4 || cubes.shape(1) != 2 || cubes.shape(2) != 2 || cubes.shape(3) != 2)
          throw std::invalid_argument("cubes must be shaped (N, 2, 2, 2) as [c][b][a]");
        if (fracs.ndim() != 2 || fracs.shape(0) != cubes.shape(0) || fracs.shape(1) != 3)
          throw std::invalid_argument("fracs must be shaped (N, 3): 7-bit (fa, fb, fc)");
        static const sim::Trilin unit;
        const ssize_t n = cubes.shape(0);
        pyb::array_t<uint16_t> out(n);
        const uint16_t* c = cubes.data();
        const int* f = fracs.data();
        for (ssize_t i = 0; i < 3 * n; ++i)
          if (f[i] < 0 || f[i] >= sim::kFracOne) throw std::invalid_argument("fracs must be within 0..127");
        uint16_t* o = out.mutable_data();
        for (ssize_t i = 0; i < n; ++i)
          o[i] = unit.interpolate(reinterpret_cast<const uint16_t (*)[2][2]>(c + 8 * i), f[3 * i], f[3 * i + 1],
                                  f[3 * i + 2]);
        return out;
      },
      pyb::arg("cubes"), pyb::arg("fracs"), "TRILIN (16-bit words, 7-bit fractions, LUT of partial products)");
  m.attr("TRILIN_LUT_BYTES") = sim::Trilin::lut_bytes();
  m.def(
      "cone_project",
      [](const std::string& op, pyb::array_t<float, pyb::array::c_style | pyb::array::forcecast> rgba,
         pyb::array_t<int, pyb::array::c_style | pyb::array::forcecast> values,
         pyb::array_t<bool, pyb::array::c_style | pyb::array::forcecast> valid,
         pyb::array_t<bool, pyb::array::c_style | pyb::array::forcecast> opaque, int leaves, int start, double w) {
        static const std::map<std::string, sim::VcuOp> ops{{"first_opaque", sim::VcuOp::FirstOpaque},
                                                           {"max", sim::VcuOp::Max},
                                                           {"min", sim::VcuOp::Min},
                                                           {"weighted_sum", sim::VcuOp::WeightedSum},
                                                           {"composite", sim::VcuOp::Composite}};
        auto it = ops.find(op);
        if (it == ops.end()) throw std::invalid_argument("op = '" + op + "' is not a VCU operation");
        const ssize_t n = values.size();
        if (rgba.ndim() != 2 || rgba.shape(0) != n || rgba.shape(1) != 4 || valid.size() != n || opaque.size() != n)
          throw std::invalid_argument("rgba must be (N, 4) and values, valid, opaque (N,)");
        std::vector<sim::ConeSample> s(n);
        for (ssize_t i = 0; i < n; ++i) {
          for (int k = 0; k < 3; ++k) s[i].c[k] = rgba.data()[4 * i + k];
          s[i].a = rgba.data()[4 * i + 3];
          s[i].value = values.data()[i], s[i].valid = valid.data()[i], s[i].opaque = opaque.data()[i];
        }
        sim::RayProjectionCone cone(leaves);
        const auto r = cone.project(it->second, s.data(), int(n), start, w);
        return pyb::make_tuple(pyb::make_tuple(r.c[0], r.c[1], r.c[2], r.a), r.value, r.valid, r.opaque);
      },
      pyb::arg("op"), pyb::arg("rgba"), pyb::arg("values"), pyb::arg("valid"), pyb::arg("opaque"), pyb::arg("leaves"),
      pyb::arg("start"), pyb::arg("w") = 1.0,
      "One ray through the folded binary cone: ((r, g, b, a), value, valid, opaque)");
}

}  // namespace cube3::py
