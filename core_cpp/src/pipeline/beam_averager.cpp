// Beam averager [Cube-3 §3.2-3.3]; see beam_averager.hpp.
#include "pipeline/beam_averager.hpp"

#include <algorithm>
#include <stdexcept>

namespace cube3::sim {

double level_coordinate(double g, int k, int n) {
  if (k <= 1) return g;
  return std::clamp((g - 0.5 * (k - 1)) / k, 0.0, double(level_length(n, k) - 1));
}

void BeamAverager::begin(int k, int len) {
  if (k < 1 || len < 0) throw std::invalid_argument("BeamAverager: factor must be >= 1 and length >= 0");
  k_ = k, len_ = len, out_len_ = level_length(len, k), beams_ = 0;
  acc_.assign(size_t(out_len_), 0);
}

void BeamAverager::add(const uint16_t* beam) {
  if (beams_ >= k_) throw std::logic_error("BeamAverager: more beams than the averaging factor");
  for (int t = 0; t < len_; ++t) acc_[size_t(t / k_)] += beam[t];
  ++beams_;
}

double BeamAverager::weight(int A, int t) const {
  if (beams_ == 0 || A < 0 || A >= out_len_ || t / k_ != A || t < 0 || t >= len_) return 0.0;
  const int cell = std::min(k_, len_ - A * k_);
  return 1.0 / (double(beams_) * cell);
}

const uint16_t* BeamAverager::finish() {
  if (beams_ == 0) throw std::logic_error("BeamAverager: no beam to average");
  out_.resize(size_t(out_len_));
  for (int A = 0; A < out_len_; ++A) {
    const uint64_t count = uint64_t(beams_) * uint64_t(std::min(k_, len_ - A * k_));
    out_[size_t(A)] = uint16_t((acc_[size_t(A)] + count / 2) / count);
  }
  ++averaged_;
  inputs_ += uint64_t(beams_);
  return out_.data();
}

}  // namespace cube3::sim
