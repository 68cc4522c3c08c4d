// The Ray Projection Cone and its VCU operations [Cube-3 §3.6]; see cone.hpp.
#include "pipeline/cone.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace cube3::sim {

ConeSample vcu(VcuOp op, const ConeSample& L, const ConeSample& R, double w) {
  switch (op) {
    case VcuOp::FirstOpaque: return L.opaque ? L : R;
    case VcuOp::Max:
      if (!L.valid) return R;
      if (!R.valid) return L;
      return L.value < R.value ? R : L;
    case VcuOp::Min:
      if (!L.valid) return R;
      if (!R.valid) return L;
      return L.value > R.value ? R : L;
    case VcuOp::WeightedSum: {  // an empty input contributes nothing (but keeps its place)
      ConeSample o;
      const float l = L.valid ? 1.f : 0.f, r = R.valid ? 1.f : 0.f;
      for (int k = 0; k < 3; ++k) o.c[k] = float(l * L.c[k] + w * r * R.c[k]);
      o.a = float(l * L.a + w * r * R.a);
      o.valid = L.valid || R.valid;
      return o;
    }
    case VcuOp::Composite: {
      if (!L.valid) return R;
      if (!R.valid) return L;
      ConeSample o;
      const float t = 1.0f - L.a;
      for (int k = 0; k < 3; ++k) o.c[k] = L.c[k] + t * R.c[k];
      o.a = L.a + t * R.a;
      o.valid = L.valid || R.valid;
      return o;
    }
  }
  return L;
}

RayProjectionCone::RayProjectionCone(int leaves) : n_(leaves) {
  if (leaves < 1)
    throw std::invalid_argument("RayProjectionCone: leaves = " + std::to_string(leaves) + " must be >= 1");
  N_ = 1;
  while (N_ < n_) N_ *= 2;
  leaf_.resize(n_);
  level_.resize(N_);
}

ConeSample RayProjectionCone::segment(VcuOp op, const ConeSample* s, int count, int start, double w) {
  // The folded tree: sample k sits at physical leaf (start + k) mod n; the tree rooted
  // for this ray sees leaf `start` as its leftmost leaf.
  for (int i = 0; i < n_; ++i) leaf_[i] = ConeSample{};
  for (int k = 0; k < count; ++k) leaf_[(start + k) % n_] = s[k];
  for (int i = 0; i < N_; ++i) level_[i] = i < n_ ? leaf_[(start + i) % n_] : ConeSample{};
  if (w != w_loaded_) {  // pre-load W_k = W^(2^k) into the VCUs of level k
    wk_.clear();
    double p = w;
    for (int len = 1; len < N_; len *= 2, p *= p) wk_.push_back(p);
    w_loaded_ = w;
  }
  int k = 0;
  for (int len = N_; len > 1; len /= 2, ++k) {
    for (int i = 0; i < len / 2; ++i) level_[i] = vcu(op, level_[2 * i], level_[2 * i + 1], wk_[k]);
    ops_ += uint64_t(len / 2);
  }
  return level_[0];
}

ConeSample RayProjectionCone::project(VcuOp op, const ConeSample* s, int count, int start, double w) {
  if (start < 0 || start >= n_) throw std::invalid_argument("RayProjectionCone: start leaf out of range");
  ConeSample acc;
  for (int off = 0; off < count || off == 0; off += n_) {
    const int len = std::min(n_, count - off);
    const ConeSample seg = segment(op, s + off, std::max(len, 0), (start + off) % n_, w);
    acc = off == 0 ? seg : vcu(op, acc, seg, std::pow(w, double(off)));
    ++ops_;
    if (count <= 0) break;
  }
  return acc;
}

}  // namespace cube3::sim
