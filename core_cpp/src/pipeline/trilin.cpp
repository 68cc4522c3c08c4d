// TRILIN with the LUT of partial products [Cube-3 §3.4]; see trilin.hpp.
#include "pipeline/trilin.hpp"

#include <algorithm>
#include <cmath>

namespace cube3::sim {

Trilin::Trilin() {
  for (int fa = 0; fa < kFracOne; ++fa)
    for (int fb = 0; fb < kFracOne; ++fb) {
      const double a = fa / double(kFracOne), b = fb / double(kFracOne);
      const double w[4] = {(1 - a) * (1 - b), a * (1 - b), (1 - a) * b, a * b};
      std::array<int, 4> q;
      int sum = 0, big = 0;
      for (int k = 0; k < 4; ++k) {
        q[k] = int(std::lround(w[k] * kFracOne));
        sum += q[k];
        if (w[k] > w[big]) big = k;
      }
      q[big] += kFracOne - sum;  // partition of unity: the largest product absorbs the rounding
      auto& e = lut_[(fa << kFracBits) | fb];
      for (int k = 0; k < 4; ++k) e[k] = uint8_t(std::clamp(q[k], 0, kFracOne));
    }
}

uint16_t Trilin::interpolate(const uint16_t cube[2][2][2], int fa, int fb, int fc) const {
  const int a[2] = {fa, fa}, b[2] = {fb, fb};
  return interpolate(cube, a, b, fc);
}

uint16_t Trilin::interpolate(const uint16_t cube[2][2][2], const int fa[2], const int fb[2], int fc) const {
  uint32_t plane[2];
  for (int c = 0; c < 2; ++c) {  // two bi-linear interpolations, one per buffer plane slice
    const auto& w = weights(fa[c], fb[c]);
    const uint32_t acc = w[0] * uint32_t(cube[c][0][0]) + w[1] * uint32_t(cube[c][0][1]) +
                         w[2] * uint32_t(cube[c][1][0]) + w[3] * uint32_t(cube[c][1][1]);
    plane[c] = (acc + kFracOne / 2) >> kFracBits;
  }
  // Linear interpolation in c with the 7-bit weight.
  const int32_t d = int32_t(plane[1]) - int32_t(plane[0]);
  const int32_t v = int32_t(plane[0]) + ((d * fc + (d >= 0 ? kFracOne / 2 : -kFracOne / 2)) / kFracOne);
  return uint16_t(std::clamp(v, 0, 65535));
}

}  // namespace cube3::sim
