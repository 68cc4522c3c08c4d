// 2DSB skewed storage [Cube-3 §3.2]; see skewed_buffer.hpp.
#include "pipeline/skewed_buffer.hpp"

#include <stdexcept>
#include <string>

namespace cube3::sim {

SkewedBuffer::SkewedBuffer(int n, int width) : n_(n), w_(width) {
  if (n < 1 || width < n)
    throw std::invalid_argument("SkewedBuffer: need n >= 1 and width >= n, got n = " + std::to_string(n) +
                                ", width = " + std::to_string(width));
  mem_.assign(n, std::vector<uint16_t>(size_t(width), 0));
  valid_.assign(n, std::vector<uint8_t>(size_t(width), 0));
  stamp_.assign(n, 0);
}

void SkewedBuffer::clear() {
  for (auto& v : valid_) std::fill(v.begin(), v.end(), 0);
}

void SkewedBuffer::begin_access() {
  if (++access_ == 0) {
    std::fill(stamp_.begin(), stamp_.end(), 0);
    access_ = 1;
  }
}

void SkewedBuffer::use_module(int k) {
  if (stamp_[k] == access_) throw std::logic_error("2DSB: module conflict within one access");
  stamp_[k] = access_;
}

void SkewedBuffer::write_row(int j, int i0, const uint16_t* words, int len) {
  if (j < 0 || j >= n_ || i0 < 0 || len < 0 || len > n_ || i0 + len > w_)
    throw std::out_of_range("2DSB::write_row: row " + std::to_string(j) + ", columns " + std::to_string(i0) + " + " +
                            std::to_string(len) + " outside " + std::to_string(w_) + " x " + std::to_string(n_));
  begin_access();
  for (int t = 0; t < len; ++t) {
    const int i = i0 + t, k = module_of(i, j, n_);
    use_module(k);
    mem_[k][i] = words[t];
    valid_[k][i] = 1;
  }
  ++row_writes_;
}

void SkewedBuffer::read_column(int i, int j0, int len, uint16_t* out) {
  if (i < 0 || i >= w_ || j0 < 0 || len < 0 || len > n_ || j0 + len > n_)
    throw std::out_of_range("2DSB::read_column: column " + std::to_string(i) + " rows " + std::to_string(j0) + " + " +
                            std::to_string(len));
  begin_access();
  for (int t = 0; t < len; ++t) {
    const int j = j0 + t, k = module_of(i, j, n_);
    use_module(k);
    out[t] = mem_[k][i];
  }
  ++column_reads_;
}

}  // namespace cube3::sim
