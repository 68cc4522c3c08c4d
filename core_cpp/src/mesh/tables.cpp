// The opacity and colour tables; see tables.hpp.
#include "mesh/tables.hpp"

#include <cmath>

namespace cube3::mesh::raster {

Tables::Tables(const TransferFunction& tf, double l_max_in) {
  lut.resize(kLut + 1);
  for (int i = 0; i <= kLut; ++i) {
    const double u = double(i) / kLut;
    const auto c = tf.eval_color(u);
    const double a = std::min(tf.eval_opacity(u), 1.0 - 1e-6);
    const double tau = -std::log1p(-a);
    lut[i] = {float(c[0]), float(c[1]), float(c[2]), float(tau)};
    tau_max = std::max(tau_max, tau);
  }
  constant_tau = true;
  for (const auto& p : tf.opacity) constant_tau = constant_tau && p[1] == tf.opacity.front()[1];
  tau0 = lut[0].tau;
  ab.resize(2 * (kExp + 2));
  for (int i = 0; i <= kExp + 1; ++i) {
    const double x = kExpMax * double(i) / kExp;
    const double e = std::exp(-x);
    ab[2 * size_t(i)] = float(-std::expm1(-x));
    ab[2 * size_t(i) + 1] = x < 1e-3 ? float(x / 2 - x * x / 3 + x * x * x / 8) : float(-std::expm1(-x) / x - e);
  }
  l_max = std::max(l_max_in, 1e-30);
  inv_l_max = float(1.0 / l_max);
  inv_tau_max = float(1.0 / std::max(tau_max, 1e-30));
  if (!constant_tau) {
    tab2.resize(size_t(kTab2) * kTab2);
    for (int i = 0; i < kTab2; ++i)
      for (int j = 0; j < kTab2; ++j)
        tab2[size_t(i) * kTab2 + j] = float(-std::expm1(-(tau_max * i / (kTab2 - 1)) * (l_max * j / (kTab2 - 1))));
  }
  tabs_ = {&lut[0].r, ab.data(), tab2.empty() ? nullptr : tab2.data(), tau0, inv_tau_max, inv_l_max};
}

}  // namespace cube3::mesh::raster
