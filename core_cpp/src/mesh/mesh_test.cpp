// Unit tests of the mesh units: the split into tetrahedra, validation, the screen
// space and the sort on cases worked by hand.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "cube3/mesh.hpp"
#include "cube3/mesh_render.hpp"
#include "cube3/mesh_sort.hpp"
#include "mesh/built_mesh.hpp"
#include "mesh/raster.hpp"

namespace cube3::mesh {
namespace {

double split_volume(const Mesh& m, size_t c) {
  double v = 0;
  const auto& P = m.all_points();
  for (int32_t t = m.tet_begin(c); t < m.tet_begin(c + 1); ++t) {
    const auto& q = m.tets()[size_t(t)];
    v += std::abs(dot(cross(P[q[1]] - P[q[0]], P[q[2]] - P[q[0]]), P[q[3]] - P[q[0]])) / 6.0;
  }
  return v;
}

Built unit_cube(uint8_t type) {
  Built b;
  for (auto [x, y, z] : std::vector<std::array<double, 3>>{
           {0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}, {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}})
    b.point(x, y, z);
  if (type == 12) b.cell(12, {0, 1, 2, 3, 4, 5, 6, 7});
  if (type == 13) b.cell(13, {0, 1, 2, 4, 5, 6});  // half the cube: volume 1/2
  if (type == 14) {
    b.point(0.5, 0.5, 1.0);
    b.cell(14, {0, 1, 2, 3, 8});  // volume 1/3
  }
  return b;
}

TEST(MeshSplit, VolumesOfEachCellType) {
  EXPECT_NEAR(split_volume(unit_cube(12).make(), 0), 1.0, 1e-12);
  EXPECT_NEAR(split_volume(unit_cube(13).make(), 0), 0.5, 1e-12);
  EXPECT_NEAR(split_volume(unit_cube(14).make(), 0), 1.0 / 3.0, 1e-12);
  EXPECT_EQ(unit_cube(12).make().tets().size(), 12u);
  EXPECT_EQ(unit_cube(13).make().tets().size(), 3u);
  EXPECT_EQ(unit_cube(14).make().tets().size(), 2u);
}

TEST(MeshSplit, HexahedronCentroidGetsTheMeanScalar) {
  const Mesh m = unit_cube(12).make();
  ASSERT_EQ(m.all_scalars().size(), 9u);
  EXPECT_NEAR(m.all_scalars()[8], 0.5 + 1.0 + 1.5, 1e-12);  // linear field at the centre
}

TEST(MeshValidation, ClearErrors) {
  Built b = unit_cube(12);
  b.types[0] = 5;  // a triangle
  EXPECT_THROW(b.make(), std::invalid_argument);
  Built c = unit_cube(12);
  c.pts[4] = std::nan("");
  EXPECT_THROW(c.make(), std::invalid_argument);
  Built d = unit_cube(12);
  d.conn[3] = 99;
  EXPECT_THROW(d.make(), std::invalid_argument);
}

TEST(ScreenSpace, FocalPointAtTheImageCentreAndZTowardsTheEye) {
  Camera cam;
  cam.position = {0, 0, 5};
  cam.focal_point = {0, 0, 0};
  const ScreenSpace ss(cam, 64, 32);
  Vec3 a, b;
  ASSERT_TRUE(ss.project({0, 0, 0}, a));
  ASSERT_TRUE(ss.project({0, 0, 1}, b));
  EXPECT_NEAR(a.x, 32, 1e-12);
  EXPECT_NEAR(a.y, 16, 1e-12);
  EXPECT_GT(b.z, a.z);                     // nearer the eye
  EXPECT_FALSE(ss.project({0, 0, 6}, a));  // behind the camera
}

TEST(VisibilitySort, TwoBoxesOneBehindTheOther) {
  Built b;
  for (double z0 : {0.0, 2.0})
    for (auto [x, y, z] : std::vector<std::array<double, 3>>{
             {0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}, {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}})
      b.point(x, y, z + z0);
  b.cell(12, {8, 9, 10, 11, 12, 13, 14, 15});  // the near box first in the input
  b.cell(12, {0, 1, 2, 3, 4, 5, 6, 7});
  const Mesh m = b.make();
  Camera cam;
  cam.position = {0.5, 0.5, 10};
  cam.focal_point = {0.5, 0.5, 0};
  ThreadPool pool(1);
  SortStats st;
  const auto ids = visibility_sort(m, cam, pool, st);
  ASSERT_EQ(ids.size(), 2u);
  EXPECT_EQ(ids[0], 1);  // the far box first
  EXPECT_EQ(ids[1], 0);
  EXPECT_EQ(st.cycles, 0);
}

TEST(VisibilitySort, StackedBoxesThroughTheirSharedFaces) {
  // Three unit cubes stacked along z, as hexahedra (two shared quadrilaterals); then
  // two tetrahedra sharing a triangle. Both methods put them back to front.
  Built b;
  for (int k = 0; k < 4; ++k)
    for (auto [x, y] : std::vector<std::array<double, 2>>{{0, 0}, {1, 0}, {1, 1}, {0, 1}}) b.point(x, y, k);
  b.cell(12, {4, 5, 6, 7, 8, 9, 10, 11});      // middle
  b.cell(12, {8, 9, 10, 11, 12, 13, 14, 15});  // top (nearest the eye at +z)
  b.cell(12, {0, 1, 2, 3, 4, 5, 6, 7});        // bottom
  const Mesh m = b.make();
  ThreadPool pool(2);
  const FaceAdjacency& A = m.adjacency(pool);
  EXPECT_EQ(A.interior.size(), 2u);
  EXPECT_EQ(A.boundary_cells, 3);
  Camera cam;
  cam.position = {0.3, 0.4, 10};
  cam.focal_point = {0.5, 0.5, 0};
  for (SortMethod meth : {SortMethod::NNS, SortMethod::Adjacency}) {
    SortStats st;
    const auto ids = visibility_sort(m, cam, pool, st, 512, 512, meth);
    ASSERT_EQ(ids.size(), 3u);
    EXPECT_EQ(ids[0], 2);
    EXPECT_EQ(ids[1], 0);
    EXPECT_EQ(ids[2], 1);
    EXPECT_EQ(st.cycles, 0);
    EXPECT_EQ(st.adjacency, meth == SortMethod::Adjacency);
  }
  // Two tetrahedra sharing the triangle (0, 1, 2) at z = 0, apexes above and below.
  Built t;
  t.point(0, 0, 0), t.point(1, 0, 0), t.point(0, 1, 0), t.point(0.2, 0.2, 1), t.point(0.2, 0.2, -1);
  t.cell(10, {0, 1, 2, 3});
  t.cell(10, {0, 2, 1, 4});
  const Mesh mt = t.make();
  EXPECT_EQ(mt.adjacency(pool).interior.size(), 1u);
  EXPECT_EQ(mt.adjacency(pool).kind[0], FaceAdjacency::kTriangle);
  for (double z : {10.0, -10.0}) {
    cam.position = {0.2, 0.2, z};
    cam.focal_point = {0.2, 0.2, 0};
    SortStats st;
    const auto ids = visibility_sort(mt, cam, pool, st, 512, 512, SortMethod::Adjacency);
    ASSERT_EQ(ids.size(), 2u);
    EXPECT_EQ(ids[0], z > 0 ? 1 : 0);  // the one away from the eye first
    EXPECT_EQ(st.interior_faces, 1);
  }
}

TEST(ProjectedTetrahedra, ConstantSlabOpacity) {
  // A unit cube of opacity a per unit distance seen face on: alpha = a, colour = white * a.
  const Mesh m = unit_cube(12).make();
  Camera cam;
  cam.position = {0.5, 0.5, 5};
  cam.focal_point = {0.5, 0.5, 0};
  cam.parallel_projection = true;
  cam.parallel_scale = 1.0;
  TransferFunction tf;
  tf.color = {{0, 1, 1, 1}, {1, 1, 1, 1}};
  tf.opacity = {{0, 0.6}, {1, 0.6}};
  tf.range_lo = 0, tf.range_hi = 6;
  ThreadPool pool(2);
  std::vector<float> img(16 * 16 * 4);
  MeshRenderStats st;
  render_mesh(m, cam, 16, 16, tf, {0}, pool, img.data(), st);
  const float* px = &img[(8 * 16 + 8) * 4];
  EXPECT_NEAR(px[3], 0.6, 1e-4);
  EXPECT_NEAR(px[0], 0.6, 1e-4);
  EXPECT_TRUE(st.constant_tau);
}

// The float kernels (the portable one and every SIMD kernel this CPU runs,
// CUBE3_MESH_KERNEL) against the double path ("exact") on fresh random tetrahedra of all
// sizes, overlapping (the order is any: the same for all), perspective and parallel,
// constant (views 0, 1) and varying opacity (views 2, 3).
TEST(ProjectedTetrahedra, FloatKernelsMatchTheDoublePath) {
  std::random_device rd;
  const unsigned seed = rd();
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> U(0, 1);
  Built b;
  for (int c = 0; c < 3000; ++c) {
    const double size = std::pow(10.0, -2.5 + 2.3 * U(rng));
    const double cx = U(rng), cy = U(rng), cz = U(rng);
    for (int k = 0; k < 4; ++k) {
      b.pts.insert(b.pts.end(), {cx + size * (U(rng) - 0.5), cy + size * (U(rng) - 0.5), cz + size * (U(rng) - 0.5)});
      b.sc.push_back(U(rng));
    }
    b.cell(10, {4 * c, 4 * c + 1, 4 * c + 2, 4 * c + 3});
  }
  const Mesh m = b.make();
  std::vector<int64_t> order(m.n_cells());
  for (size_t i = 0; i < order.size(); ++i) order[i] = int64_t(i);
  ThreadPool pool(2);
  const int W = 160, H = 120;
  for (int view = 0; view < 4; ++view) {
    Camera cam;
    const double az = 2 * M_PI * U(rng), el = U(rng) - 0.5;
    cam.focal_point = {0.5, 0.5, 0.5};
    cam.position = {0.5 + 3 * std::cos(az) * std::cos(el), 0.5 + 3 * std::sin(el),
                    0.5 + 3 * std::sin(az) * std::cos(el)};
    cam.parallel_projection = view % 2 == 1;
    cam.parallel_scale = 0.9;
    TransferFunction tf;
    tf.color = {{0, 0.1, 0.9, 0.2}, {0.4, 1, 0.2, 0.1}, {1, 0.3, 0.3, 1}};
    tf.opacity = view < 2 ? std::vector<std::array<double, 2>>{{0, 0.9}, {1, 0.9}}
                          : std::vector<std::array<double, 2>>{{0, 0.1}, {0.5, 0.95}, {1, 0.4}};
    std::vector<const char*> kernels = {"exact", "scalar"};
    for (const auto& k : raster::simd_kernels_built())
      if (raster::cpu_runs(k)) kernels.push_back(k.name);
    std::vector<std::vector<float>> img;
    for (const char* k : kernels) {
      setenv("CUBE3_MESH_KERNEL", k, 1);
      img.emplace_back(size_t(W) * H * 4);
      MeshRenderStats st;
      render_mesh(m, cam, W, H, tf, order, pool, img.back().data(), st);
      EXPECT_GT(st.fragments, 1000);
    }
    unsetenv("CUBE3_MESH_KERNEL");
    for (size_t k = 1; k < kernels.size(); ++k) {
      double worst = 0;
      for (size_t i = 0; i < img[0].size(); ++i) worst = std::max(worst, double(std::abs(img[k][i] - img[0][i])));
      EXPECT_LT(worst, 2e-4) << "kernel " << kernels[k] << " view " << view;
    }
  }
}

// A camera on +z above the unit tetrahedron's corner, and a two-stop transfer function (for
// the kernel-name and bad-order tests).
Camera camera_above() {
  Camera cam;
  cam.position = {0.3, 0.3, 4};
  cam.focal_point = {0.3, 0.3, 0.3};
  return cam;
}
TransferFunction two_stop_tf() {
  TransferFunction tf;
  tf.color = {{0, 0.1, 0.9, 0.2}, {1, 0.3, 0.3, 1}};
  tf.opacity = {{0, 0.5}, {1, 0.9}};
  return tf;
}

// CUBE3_MESH_KERNEL: every name renders (a SIMD kernel the CPU lacks falls back to the
// next narrower, then the portable kernel), and a name that is none is refused, naming it.
TEST(ProjectedTetrahedra, KernelNames) {
  Built b;
  b.pts = {0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1};
  b.sc = {0, 0.3, 0.6, 1};
  b.cell(10, {0, 1, 2, 3});
  const Mesh m = b.make();
  ThreadPool pool(1);
  const Camera cam = camera_above();
  const TransferFunction tf = two_stop_tf();
  std::vector<float> ref(32 * 32 * 4), img(32 * 32 * 4);
  MeshRenderStats st;
  setenv("CUBE3_MESH_KERNEL", "exact", 1);
  render_mesh(m, cam, 32, 32, tf, {0}, pool, ref.data(), st);
  for (const char* k : {"auto", "avx512", "avx2", "neon", "scalar"}) {
    setenv("CUBE3_MESH_KERNEL", k, 1);
    render_mesh(m, cam, 32, 32, tf, {0}, pool, img.data(), st);
    EXPECT_GT(st.fragments, 50) << k;
    for (size_t i = 0; i < img.size(); ++i) ASSERT_NEAR(img[i], ref[i], 2e-4) << k;
  }
  setenv("CUBE3_MESH_KERNEL", "sse9", 1);
  try {
    render_mesh(m, cam, 32, 32, tf, {0}, pool, img.data(), st);
    ADD_FAILURE() << "no error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("CUBE3_MESH_KERNEL = 'sse9'"), std::string::npos) << e.what();
  }
  unsetenv("CUBE3_MESH_KERNEL");
}

// An order with a repeated or unknown cell id is refused, naming it, through the caller's
// numbering (Mesh::to_internal checks it) and the internal one (the drawing sequence does).
TEST(ProjectedTetrahedra, BadOrdersAreRefused) {
  Built b;
  b.pts = {0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 1, 1};
  b.sc = {0, 0.3, 0.6, 1, 0.5};
  b.cell(10, {0, 1, 2, 3});
  b.cell(10, {1, 2, 3, 4});
  const Mesh m = b.make();
  ThreadPool pool(1);
  const Camera cam = camera_above();
  const TransferFunction tf = two_stop_tf();
  std::vector<float> img(16 * 16 * 4);
  MeshRenderStats st;
  for (const std::vector<int64_t>& bad : {std::vector<int64_t>{1, 1}, std::vector<int64_t>{0, 2}}) {
    for (int internal = 0; internal < 2; ++internal) {
      try {
        if (internal) render_mesh_internal(m, cam, 16, 16, tf, bad, pool, img.data(), st);
        else render_mesh(m, cam, 16, 16, tf, bad, pool, img.data(), st);
        ADD_FAILURE() << "no error, internal " << internal;
      } catch (const std::invalid_argument& e) {
        EXPECT_NE(std::string(e.what()).find("bad or repeated cell id " + std::to_string(bad[1])), std::string::npos)
            << e.what();
      }
    }
  }
  render_mesh(m, cam, 16, 16, tf, {1, 0}, pool, img.data(), st);  // and a good one after them
  EXPECT_GT(st.fragments, 10);
}

}  // namespace
}  // namespace cube3::mesh
