// Bindings of the mesh units: Mesh, and the device's mesh verbs (sort, render, statistics).
#include <cstring>
#include <optional>
#include <string>

#include "bindings.hpp"
#include "cube3/device.hpp"
#include "cube3/mesh.hpp"
#include "cube3/mesh_resample.hpp"

namespace cube3::py {
namespace {

using namespace cube3::mesh;

template <typename T>
View<T> span_of(const pyb::array_t<T, pyb::array::c_style | pyb::array::forcecast>& a) {
  return {a.data(), size_t(a.size())};  // the array outlives the call
}

pyb::dict sort_stats_dict(const SortStats& s) {
  pyb::dict d;
  d["cells"] = s.cells;
  d["behind_camera"] = s.behind_camera;
  d["candidate_pairs"] = s.candidate_pairs;
  d["decided_x"] = s.decided[0];
  d["decided_y"] = s.decided[1];
  d["decided_back_plane"] = s.decided[2];
  d["decided_front_plane"] = s.decided[3];
  d["decided_edges"] = s.decided[4];
  d["failed"] = s.failed;
  d["reverse_tests"] = s.reverse_tests;
  d["moved"] = s.moved;
  d["cycles"] = s.cycles;
  d["bins"] = s.bins;
  d["method"] = s.adjacency ? "adjacency" : "nns";
  d["interior_faces"] = s.interior_faces;
  d["undecided_faces"] = s.undecided_faces;
  d["tested_cells"] = s.tested_cells;
  d["z_edges"] = s.z_edges;
  d["test_edges"] = s.test_edges;
  d["ms_adjacency"] = s.ms_adjacency;
  d["ms_faces"] = s.ms_faces;
  d["ms_transform"] = s.ms_transform;
  d["ms_presort"] = s.ms_presort;
  d["ms_bins"] = s.ms_bins;
  d["ms_tests"] = s.ms_tests;
  d["ms_walk"] = s.ms_walk;
  d["ms_total"] = s.ms_total;
  return d;
}

pyb::dict render_stats_dict(const MeshRenderStats& s) {
  pyb::dict d;
  d["tets"] = s.tets;
  d["tet_tile_draws"] = s.tets_drawn;
  d["tets_behind_camera"] = s.tets_behind_camera;
  d["class1"] = s.class1;
  d["class2"] = s.class2;
  d["fragments"] = s.fragments;
  d["constant_tau"] = s.constant_tau;
  d["ms_transform"] = s.ms_transform;
  d["ms_setup"] = s.ms_setup;
  d["ms_bin"] = s.ms_bin;
  d["ms_raster"] = s.ms_raster;
  d["ms_total"] = s.ms_total;
  return d;
}

pyb::dict mesh_stats_dict(const Device& d) {
  const MeshStats st = d.mesh_stats();
  pyb::dict out;
  if (st.sorted) out["sort"] = sort_stats_dict(st.sort);
  if (st.rendered) out["render"] = render_stats_dict(st.render);
  return out;
}

// Device::sort_cells without the GIL, the method by name.
std::vector<int64_t> sort_cells(Device& d, const Mesh& me, const Camera& cam, const std::string& method) {
  const SortMethod sm = sort_method_from_name(method);
  pyb::gil_scoped_release release;
  return d.sort_cells(me, cam, sm);
}

pyb::array_t<int64_t> as_array(const std::vector<int64_t>& ids) {
  return pyb::array_t<int64_t>(ssize_t(ids.size()), ids.data());
}

}  // namespace

void bind_mesh(pyb::module_& m) {
  auto sm = m.def_submodule("mesh", "Unstructured meshes, visibility sort, projected tetrahedra");
  using F64 = pyb::array_t<double, pyb::array::c_style | pyb::array::forcecast>;
  using U8 = pyb::array_t<uint8_t, pyb::array::c_style | pyb::array::forcecast>;
  using I64 = pyb::array_t<int64_t, pyb::array::c_style | pyb::array::forcecast>;
  pyb::class_<Mesh, std::shared_ptr<Mesh>>(sm, "Mesh")
      .def(pyb::init([](const F64& points, const F64& scalars, const U8& types, const I64& offsets, const I64& conn) {
             if (points.ndim() != 2 || points.shape(1) != 3) throw std::invalid_argument("points must be (n, 3)");
             auto sp = span_of(points);
             auto ss = span_of(scalars);
             auto st = span_of(types);
             auto so = span_of(offsets);
             auto sc = span_of(conn);
             pyb::gil_scoped_release release;
             return std::make_shared<Mesh>(sp, ss, st, so, sc);
           }),
           pyb::arg("points"), pyb::arg("scalars"), pyb::arg("types"), pyb::arg("offsets"), pyb::arg("connectivity"))
      .def_property_readonly("n_points", &Mesh::n_points)
      .def_property_readonly("n_cells", &Mesh::n_cells)
      .def_property_readonly("n_tets", [](const Mesh& me) { return me.tets().size(); })
      .def_property_readonly("scalar_range", &Mesh::scalar_range)
      .def_property_readonly("bounds", &Mesh::bounds)
      .def_property_readonly("n_degenerate", &Mesh::n_degenerate)
      .def_property_readonly("n_inverted", &Mesh::n_inverted)
      .def_property_readonly("renumbered", &Mesh::renumbered,
                             "Whether the cells and points are renumbered inside (along a space-filling curve)")
      .def_property_readonly("ms_renumber", &Mesh::ms_renumber, "Milliseconds the load spent choosing the numbering")
      // The split in the caller's numbering (Mesh renumbers its cells and points inside).
      .def(
          "tets",
          [](const Mesh& me) {
            const auto t = me.user_tets();
            pyb::array_t<int32_t> a({ssize_t(t.size()), ssize_t(4)});
            std::memcpy(a.mutable_data(), t.data(), t.size() * sizeof(t[0]));
            return a;
          },
          "The split: (n_tets, 4) point ids into all_points()")
      .def("tet_offsets",
           [](const Mesh& me) {
             const auto o = me.user_tet_offsets();
             return pyb::array_t<int64_t>(ssize_t(o.size()), o.data());
           })
      .def("all_points",
           [](const Mesh& me) {
             const auto p = me.user_all_points();
             pyb::array_t<double> a({ssize_t(p.size()), ssize_t(3)});
             std::memcpy(a.mutable_data(), p.data(), p.size() * sizeof(Vec3));
             return a;
           })
      .def("all_scalars", [](const Mesh& me) {
        const auto s = me.user_all_scalars();
        return pyb::array_t<double>(ssize_t(s.size()), s.data());
      });

  // The device's mesh verbs (cube3/device.hpp), added to the Device class here, after Mesh.
  auto dev = pyb::reinterpret_borrow<pyb::class_<Device>>(m.attr("Device"));
  dev.def(
         "sort_cells",
         [](Device& d, const Mesh& me, const Camera& cam, const std::string& method) {
           return as_array(sort_cells(d, me, cam, method));
         },
         pyb::arg("mesh"), pyb::arg("camera"), pyb::arg("method") = "auto",
         "Cell ids back to front (method: auto, nns or adjacency)")
      .def(
          "render_mesh",
          [](Device& d, const Mesh& me, const Camera& cam, int width, int height, const TransferFunction& tf,
             std::optional<I64> order) {
            if (width <= 0 || height <= 0) throw std::invalid_argument("width and height must be positive");
            std::vector<int64_t> ids;
            if (order) ids.assign(order->data(), order->data() + order->size());
            pyb::array_t<float> out({ssize_t(height), ssize_t(width), ssize_t(4)});
            float* p = out.mutable_data();
            {
              pyb::gil_scoped_release release;
              d.render_mesh(me, cam, width, height, tf, order ? &ids : nullptr, p);
            }
            return out;
          },
          pyb::arg("mesh"), pyb::arg("camera"), pyb::arg("width"), pyb::arg("height"), pyb::arg("tf"),
          pyb::arg("order") = pyb::none(),
          "Image (h, w, 4) premultiplied RGBA of the cells in order (back to front), sorted first without one")
      .def("mesh_stats", &mesh_stats_dict, "Statistics of the last mesh sort and render: {'sort': ..., 'render': ...}");

  sm.def(
      "visibility_sort",
      [](Device& d, const Mesh& me, const Camera& cam, const std::string& method) {
        const auto ids = sort_cells(d, me, cam, method);
        return pyb::make_tuple(as_array(ids), sort_stats_dict(d.mesh_stats().sort));
      },
      pyb::arg("device"), pyb::arg("mesh"), pyb::arg("camera"), pyb::arg("method") = "auto",
      "Device.sort_cells with the sort's statistics: (ids, stats)");
  sm.def(
      "resample_to_grid",
      [](const Mesh& me, std::array<int, 3> dims, Vec3 origin, Vec3 spacing, float outside, int threads) {
        if (dims[0] < 1 || dims[1] < 1 || dims[2] < 1) throw std::invalid_argument("dims must be >= 1 on every axis");
        pyb::array_t<float> out({ssize_t(dims[2]), ssize_t(dims[1]), ssize_t(dims[0])});
        float* p = out.mutable_data();
        {
          pyb::gil_scoped_release release;
          ThreadPool pool(threads);
          resample_to_grid(me, dims, origin, spacing, outside, p, pool);
        }
        return out;
      },
      pyb::arg("mesh"), pyb::arg("dims"), pyb::arg("origin"), pyb::arg("spacing"), pyb::arg("outside"),
      pyb::arg("threads") = 0,
      "The field at origin + spacing * (i, j, k) for i < dims[0], j < dims[1], k < dims[2] as a (nz, ny, nx) "
      "float32 array, `outside` where no cell holds the point");
}

}  // namespace cube3::py
