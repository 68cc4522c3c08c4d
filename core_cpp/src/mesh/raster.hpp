// The projected-tetrahedra span kernels' data (see projected_tetra.cpp): a tetrahedron
// set up once per frame (TetRec, in float around a local origin), a tile's buffer and
// the opacity / colour tables, plain data shared by the portable float kernel
// (tile_raster.cpp) and the SIMD kernels (raster_simd.cpp, one source compiled by Google
// Highway for every instruction set and chosen at run time).
#pragma once

#include <algorithm>
#include <cstdint>
#include <vector>

namespace cube3::mesh::raster {

constexpr int kTile = 32;           // tile side in pixels
constexpr int kRun = 8;             // pixels of a row the SIMD kernels take at once (at most)
constexpr int kRow = kTile + kRun;  // buffer row stride in pixels: a run from any column fits
constexpr int kLut = 4096;          // transfer-function samples over u in [0, 1]
constexpr int kExp = 8192;          // 1D tables over x = tau l in [0, kExpMax]
constexpr float kExpMax = 40.0f;
constexpr int kTab2 = 512;  // 2D opacity table side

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
  const float* lut;   // (kLut + 1) x (r, g, b, tau)
  const float* ab;    // (kExp + 2) x (1 - e^-x, (1 - e^-x)/x - e^-x)
  const float* tab2;  // kTab2 x kTab2: 1 - exp(-tau l) over (tau, l) (varying tau only)
  float tau0;         // constant tau
  float inv_tau_max, inv_l_max;
};

// The 1D tables at x = tau l: al = 1 - e^-x, be = the Williams-Max colour weight.
inline void exp_tables(const Tabs& T, float x, float& al, float& be) {
  if (!(x < kExpMax)) {
    al = 1.0f, be = 1.0f / x;
    return;
  }
  const float s = x * float(kExp / double(kExpMax));
  const int i = int(s);
  const float f = s - float(i);
  const float* t = T.ab + 2 * size_t(i);
  al = t[0] + f * (t[2] - t[0]);
  be = t[1] + f * (t[3] - t[1]);
}

// The 2D table's 1 - exp(-tau l), bilinear.
inline float opacity2d(const Tabs& T, float tau, float l) {
  const float s = std::clamp(tau * T.inv_tau_max, 0.0f, 1.0f) * float(kTab2 - 1);
  const float t = std::clamp(l * T.inv_l_max, 0.0f, 1.0f) * float(kTab2 - 1);
  const int i = std::min(int(s), kTab2 - 2), j = std::min(int(t), kTab2 - 2);
  const float fs = s - float(i), ft = t - float(j);
  const float* r0 = T.tab2 + size_t(i) * kTab2 + j;
  const float* r1 = r0 + kTab2;
  return (1 - fs) * ((1 - ft) * r0[0] + ft * r0[1]) + fs * ((1 - ft) * r1[0] + ft * r1[1]);
}

// A tile being drawn: buffer of rgba pixels (row stride kRow pixels), rows y0..y1-1 and
// columns x0..x1-1 of the image; rk: per pixel (row stride kTile), world length per
// unit of depth of its ray (perspective).
struct Tile {
  int x0, y0, x1, y1;
  float* buf;
  const float* rk;
  float k;  // screen Z scale (Z = k / depth for perspective; depth * k for parallel)
};

// A SIMD kernel: composites one kFloat tetrahedron into the tile as the portable float
// kernel does (tile_raster.cpp), a run of up to kRun pixels of a row in the lanes of one
// vector; returns its fragments.
using DrawFn = int64_t (*)(const Tile& t, const Tabs& T, const TetRec& r, bool perspective, bool constant_tau);

// A batch of tetrahedra for the SIMD setup (tet_setup-inl.h): vertex k's screen point
// (x, y, z) and scalar s of tetrahedron l at [k][l]; entries n..kMax-1 must hold some
// tetrahedron too (the vectors read them; their records are not written).
struct SetupBatch {
  static constexpr int kMax = 16;
  alignas(64) double x[4][kMax], y[4][kMax], z[4][kMax], s[4][kMax];
  int n = 0;
};
// Sets up *out[l] for l < b.n as setup_tet does (tet_setup.hpp).
using SetupFn = void (*)(const SetupBatch& b, int width, int height, TetRec* const* out);

struct SimdKernel {
  const char* name;  // CUBE3_MESH_KERNEL's name for it: avx512, avx2, neon
  int64_t target;    // its Highway target bit
  DrawFn draw;
  SetupFn setup;
};

// The SIMD kernels this build has, best first, and whether this CPU runs one.
const std::vector<SimdKernel>& simd_kernels_built();
bool cpu_runs(const SimdKernel& k);

}  // namespace cube3::mesh::raster
