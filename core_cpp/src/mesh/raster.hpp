// The projected-tetrahedra span kernels' data (see projected_tetra.cpp): a tetrahedron
// set up once per frame (TetRec, in float around a local origin), a tile's buffer and
// the opacity / colour tables, all plain data so that the scalar kernel and the AVX2
// one (raster_avx2.cpp, compiled for AVX2 only and reached after a CPU check) share
// them without sharing inline code.
#pragma once

#include <cstdint>

namespace cube3::mesh::raster {

constexpr int kTile = 32;        // tile side in pixels
constexpr int kRow = kTile + 8;  // buffer row stride in pixels: an 8-pixel run from any column fits
constexpr int kLut = 4096;       // transfer-function samples over u in [0, 1]
constexpr int kExp = 8192;       // 1D tables over x = tau l in [0, kExpMax]
constexpr float kExpMax = 40.0f;

// One tetrahedron, set up once: its 4 face planes z = c0 + cx i + cy j (screen Z minus
// zref) over pixel offsets (i, j) from the centre of its bounding box's first pixel
// (px0, py0), front faces first (nf of them); the scalar's affine form
// S = s0 + sx i + sy j + sz z (S = u Z for perspective, u for parallel). A pixel is in
// the tetrahedron where the nearest front plane is in front of the farthest back one
// (convexity: outside its outline that difference is <= 0).
struct TetRec {
  float c0[4], cx[4], cy[4];
  float s0, sx, sy, sz;
  float zref;
  int16_t px0, py0, px1, py1;  // pixel bounding box, inclusive
  uint8_t nf;                  // front faces (1..3)
  uint8_t kind;                // kSkip, kFloat or kExact
  uint8_t cls;                 // Shirley-Tuchman class (1 or 2), 0 when flat
  uint8_t pad;
};
enum : uint8_t { kSkip = 0, kFloat = 1, kExact = 2 };  // kExact: drawn by the double path

// A TetRec's planes in three front and three back slots, the unused ones repeating a
// face of their side (so that every pixel takes the min of 3 and the max of 3).
// Out of line (projected_tetra.cpp), shared by both kernels.
struct Slots {
  float fc0[3], fcx[3], fcy[3], bc0[3], bcx[3], bcy[3];
};
Slots plane_slots(const TetRec& r);

// Opacity / colour tables (owned by the renderer's Tables).
struct Tabs {
  const float* lut;  // (kLut + 1) x (r, g, b, tau)
  const float* ab;   // (kExp + 2) x (1 - e^-x, (1 - e^-x)/x - e^-x)
  float tau0;        // constant tau
};

// A tile being drawn: buffer of rgba pixels (row stride kRow pixels), rows y0..y1-1 and
// columns x0..x1-1 of the image; rk: per pixel (row stride kTile), world length per
// unit of depth of its ray (perspective).
struct Tile {
  int x0, y0, x1, y1;
  float* buf;
  const float* rk;
  float k;  // screen Z scale (Z = k / depth for perspective; depth * k for parallel)
};

// The AVX2 kernel: composites one kFloat tetrahedron (constant tau) into the tile, as
// the scalar kernel (projected_tetra.cpp) does, 8 pixels of a row at a time; returns
// its fragments.
int64_t draw_avx2(const Tile& t, const Tabs& T, const TetRec& r, bool perspective);

}  // namespace cube3::mesh::raster
