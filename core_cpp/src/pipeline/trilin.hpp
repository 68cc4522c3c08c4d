// TRILIN: the tri-linear interpolation unit of Cube-3 [§3.4].
//
// A sample's position inside its voxel cube is held with 7 fractional bits per axis
// (16-bit data path, n = 512 leaves 7 bits). Tri-linear interpolation is done as two
// bi-linear interpolations (in the a-b plane of the two buffer planes' slices c0 and
// c0 + 1, from the four discrete rays) followed by one linear interpolation in c.
// The bi-linear weights come from the paper's look-up table of partial products:
// for every pair of 7-bit fractions (fa, fb) the four products (1-fa)(1-fb), fa(1-fb),
// (1-fa)fb, fa fb, each rounded to 8 bits in units of 1/128 (their sum is forced to
// exactly 128, so constant data stay exact). 2^14 entries x 4 bytes = 64 KBytes.
//
// Error bound (derived in trilin_test.cpp and tests/test_sim_units.py): against exact
// float64 tri-linear interpolation at the true position, with R the range (max - min)
// of the cube's eight words,
//   |TRILIN - exact| <= R * (3/256 + 3/256 + 1/256) + 2   (16-bit units):
// 3/256 R from rounding the position to 7 bits on three axes (|dP/da| <= R), at most
// 3/256 R per bi-linear stage from the rounded products (sum of |errors| <= 6/256, and
// errors summing to 0 scale the spread R / 2), R / 256 for the linear stage's weight
// (exact 7 bits, no LUT, but its inputs carry the bi-linear error, counted above),
// and 2 units of integer rounding.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace cube3::sim {

constexpr int kFracBits = 7;
constexpr int kFracOne = 1 << kFracBits;  // 128

class Trilin {
 public:
  Trilin();  // fills the partial-product LUT
  // Bi-linear weights (w00, w10, w01, w11), units of 1/128, summing to 128.
  const std::array<uint8_t, 4>& weights(int fa, int fb) const { return lut_[(fa << kFracBits) | fb]; }
  // cube[dc][db][da]: the eight words; fa, fb, fc: 7-bit fractions (0 .. 127).
  uint16_t interpolate(const uint16_t cube[2][2][2], int fa, int fb, int fc) const;
  // The same with each buffer plane's own bi-linear fractions (fa[c], fb[c]): a
  // perspective fan whose two slices c0, c0 + 1 are averaged at different levels
  // (beam_averager.hpp) holds the sample at different cell positions in each.
  uint16_t interpolate(const uint16_t cube[2][2][2], const int fa[2], const int fb[2], int fc) const;
  static constexpr size_t lut_bytes() { return sizeof(std::array<uint8_t, 4>) << (2 * kFracBits); }

 private:
  std::array<std::array<uint8_t, 4>, 1 << (2 * kFracBits)> lut_;
};

// Fixed-point position of a (clamped) index coordinate g in [0, n - 1]: the corner
// voxel i0 and the 7-bit fraction f, with g rounded to 1/128. At g = n - 1 the
// corner is n - 1 with f = 0 (the second voxel is then clamped to n - 1 as well).
inline void fixed_position(double g, int n, int& i0, int& f) {
  const long q = long(g * kFracOne + 0.5);
  i0 = int(q >> kFracBits);
  f = int(q & (kFracOne - 1));
  if (i0 >= n - 1) i0 = n - 1, f = 0;
}

}  // namespace cube3::sim
