// RPC: the Ray Projection Cone of Cube-3 [§3.6]. A folded (circular) binary tree with
// n leaves, fed by the 2DSB modules through the TRILIN and ABC units at its leaves. It
// can be mapped onto a tree whose leftmost leaf is any leaf, so a ray whose first
// sample arrives at leaf s is processed without a barrel shifter. The n - 1 inner
// nodes are VCUs (Voxel Combination Units); each combines its left and right inputs:
//   first opaque:  V' = V_L if alpha_L is opaque, else V_R
//   maximum:       V' = V_R if C_L < C_R, else V_L      (minimum: the mirror)
//   weighted sum:  C' = C_L + W_k C_R, W_k = W^(2^k) at cone level k (x-ray: W = 1,
//                  depth cueing: W < 1), pre-loaded into the VCUs
//   compositing:   C' = C_L + (1 - a_L) C_R,  a' = a_L + (1 - a_L) a_R
// with the leaves supplying C a (the paper's first-level C_i = C_i a_i). Samples
// removed by clip planes enter the leaves as empty (the operation's identity). A ray
// with more than n samples passes the cone in segments of n, combined by one more VCU.
#pragma once

#include <cstdint>
#include <vector>

namespace cube3::sim {

enum class VcuOp : uint8_t { FirstOpaque, Max, Min, WeightedSum, Composite };

struct ConeSample {
  float c[3] = {0, 0, 0};  // colour (premultiplied for compositing and weighted sums)
  float a = 0;             // opacity
  int32_t value = 0;       // sample word (max / min)
  bool valid = false;      // false: empty leaf (clipped or beyond the ray)
  bool opaque = false;     // first opaque: a(u) >= threshold
};

ConeSample vcu(VcuOp op, const ConeSample& L, const ConeSample& R, double w_level);

class RayProjectionCone {
 public:
  explicit RayProjectionCone(int leaves);
  int leaves() const { return n_; }
  // Projects samples[0 .. count) (front to back) whose first sample sits at leaf
  // `start_leaf`; w is the per-sample weight W of weighted sums.
  ConeSample project(VcuOp op, const ConeSample* samples, int count, int start_leaf, double w);
  uint64_t vcu_operations() const { return ops_; }

 private:
  ConeSample segment(VcuOp op, const ConeSample* samples, int count, int start_leaf, double w);
  int n_, N_;
  std::vector<ConeSample> leaf_, level_;
  std::vector<double> wk_;
  double w_loaded_ = -1;
  uint64_t ops_ = 0;
};

}  // namespace cube3::sim
