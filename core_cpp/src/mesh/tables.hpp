// The projected tetrahedra's opacity and colour tables (cube3/mesh_render.hpp): the
// transfer function sampled over the normalised scalar (colour and extinction tau), the
// 1D tables of 1 - e^-x and the Williams-Max term over x = tau l, the 2D opacity table
// over (tau, l) for a varying tau; and the compositing of one fragment from them.
#pragma once

#include <algorithm>
#include <vector>

#include "cube3/types.hpp"
#include "mesh/raster.hpp"

namespace cube3::mesh::raster {

struct LutEntry {
  float r, g, b, tau;
};

struct Tables {
  std::vector<LutEntry> lut;
  std::vector<float> ab;    // interleaved: 1 - e^-x, (1 - e^-x)/x - e^-x
  std::vector<float> tab2;  // 1 - exp(-tau l) over (tau, l)
  double tau_max = 0, l_max = 1;
  float inv_tau_max = 0, inv_l_max = 1;
  bool constant_tau = false;
  float tau0 = 0;

  Tables(const TransferFunction& tf, double l_max_in);
  Tables(const Tables&) = delete;  // tabs_ points into the vectors
  Tables& operator=(const Tables&) = delete;

  // The tables as the kernels' plain data, made once by the constructor.
  const Tabs& tabs() const { return tabs_; }
  LutEntry at(float u) const {
    u = std::clamp(u, 0.0f, 1.0f) * float(kLut);
    const int i = std::min(int(u), kLut - 1);
    const float f = u - float(i);
    const LutEntry& a = lut[i];
    const LutEntry& b = lut[i + 1];
    return {a.r + f * (b.r - a.r), a.g + f * (b.g - a.g), a.b + f * (b.b - a.b), a.tau + f * (b.tau - a.tau)};
  }
  void exp_tables(float x, float& al, float& be) const { raster::exp_tables(tabs_, x, al, be); }
  float opacity2d(float tau, float l) const { return raster::opacity2d(tabs_, tau, l); }

 private:
  Tabs tabs_{};
};

// One fragment of ray length len > 0 with normalised scalars uf (front) and ub (back),
// composited under what the pixel o (r, g, b, a in the tile buffer) holds.
template <bool ConstTau>
inline void shade(const Tables& T, float* o, float len, float uf, float ub) {
  const LutEntry F = T.at(uf), Bk = T.at(ub);
  float al, be;
  if constexpr (ConstTau) {
    T.exp_tables(T.tau0 * len, al, be);
  } else {
    const float tau = 0.5f * (F.tau + Bk.tau);
    al = T.opacity2d(tau, len);
    float a_unused;
    T.exp_tables(tau * len, a_unused, be);
  }
  const float keep = 1.0f - al;
  o[0] = F.r * al + (Bk.r - F.r) * be + keep * o[0];
  o[1] = F.g * al + (Bk.g - F.g) * be + keep * o[1];
  o[2] = F.b * al + (Bk.b - F.b) * be + keep * o[2];
  o[3] = al + keep * o[3];
}

}  // namespace cube3::mesh::raster
