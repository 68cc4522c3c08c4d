// The scan conversion of one tetrahedron in a tile, by the double path (every
// tetrahedron, with the half-plane rule of faces seen edge-on) or the portable float
// kernel (a TetRec set up by setup_tet); the SIMD kernels are raster_simd.cpp.
#pragma once

#include <cstdint>

#include "cube3/mesh_sort.hpp"
#include "mesh/raster.hpp"
#include "mesh/tables.hpp"

namespace cube3::mesh::raster {

struct TileCtx {
  const ScreenSpace& ss;
  const Tables& T;
  int x0, y0, x1, y1;  // tile pixel range [x0, x1) x [y0, y1)
  float* buf;          // rgba per pixel, row stride kRow pixels
  const float* ray_k;  // perspective: world length per unit depth of each pixel's ray
  int64_t fragments = 0;
};

// The double path: p screen points, s scalar * Z (perspective) or scalar (parallel);
// adds its fragments to C.fragments and returns its Shirley-Tuchman class (0: flat).
int draw_exact(TileCtx& C, const Vec3 p[4], const double s[4]);

// The portable float kernel for a kFloat tetrahedron; returns its fragments.
int64_t draw_float(const TileCtx& C, const TetRec& r);

}  // namespace cube3::mesh::raster
