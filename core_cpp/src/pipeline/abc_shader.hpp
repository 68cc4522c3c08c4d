// ABC shader: the shading unit at each cone leaf [Cube-3 §3.5]. It keeps the sample
// buffers of the rays Above, Below (the neighbouring PRPs) and Current, and the left
// and right rays of the same PRP, and from them estimates the gradient, shades the
// sample (Phong through a light LUT) and classifies it (colour and opacity from
// transfer-function LUTs over the 16-bit sample value, or a 2D LUT over value and
// gradient magnitude), with the opacity corrected for the actual step length.
//
// Gradient estimators (selectable, RenderParams::gradient):
//  - 6-neighbourhood: differences of the left/right and above/below rays' samples with
//    the same index and of the current ray's previous/next samples. The last pair is
//    not orthogonal to the others; we solve the 3x3 system of the three differences
//    with their true displacement vectors, so a linear field is recovered exactly.
//  - 10-neighbourhood: the four neighbour rays are first linearly re-sampled (two
//    samples each) at the current sample's slice c, so their differences are
//    orthogonal to the major axis and do not jump when the major axis switches; plus
//    the current ray's two samples.
//  - 26-neighbourhood: the full 3 x 3 x 3 block of samples on the eight neighbouring
//    rays and the current one; the gradient is the least-squares fit of the 26
//    differences (weighted sums inside planes, differences between them).
#pragma once

#include <array>
#include <vector>

#include "cube3/types.hpp"

namespace cube3::sim {

// Gradient from three (displacement, value difference) pairs: solves dp[i] . g = du[i].
// Returns {0,0,0} if the displacements are degenerate.
Vec3 gradient_from_pairs(const Vec3 dp[3], const double du[3]);
// Least-squares gradient from `count` differences (26-neighbourhood).
Vec3 gradient_least_squares(const Vec3* dp, const double* du, int count);

// Transfer-function LUTs over 16-bit sample words [§3.5]: colour, opacity a(u) (for
// first-opaque thresholding and MIP), and the step-corrected alpha 1 - (1 - a)^dt.
class ClassifyLUT {
 public:
  // word -> raw value is offset + scale * word (the CFB's quantisation).
  ClassifyLUT(const TransferFunction& tf, double offset, double scale, double dt);
  const float* rgb(int word) const { return &rgb_[size_t(word) * 3]; }
  float opacity(int word) const { return a_[word]; }
  float alpha(int word) const { return alpha_[word]; }
  double u(int word) const { return u_[word]; }
  // (raw - lo) / (hi - lo) without clamping: the field the gradient is taken of.
  double u_unclamped(int word) const { return u0_ + du_ * word; }
  // 2D table (value, |grad u| / gradient_max): rgb and a, bilinear like the reference.
  void lookup2d(int word, double gnorm, double rgb[3], double& a) const;
  bool has2d() const { return !tf_.table2d.empty(); }
  double dt() const { return dt_; }

 private:
  TransferFunction tf_;
  double dt_, u0_ = 0, du_ = 0;
  std::vector<float> rgb_, a_, alpha_;
  std::vector<double> u_;
};

// Phong with a headlight through a light LUT over |N . L| (two-sided), 1024 entries
// with linear interpolation: c' = clamp(c (ka + kd |N.L|) + ks |N.L|^p, 0, 1).
class LightLUT {
 public:
  explicit LightLUT(const Shading& s);
  void shade(double rgb[3], const Vec3& gradient, const Vec3& light) const;

 private:
  static constexpr int kSize = 1024;
  double ambient_;
  std::array<double, kSize + 1> diffuse_, specular_;
};

}  // namespace cube3::sim
