// CFB skewed storage and conflict-free beam fetch [Cube-3 §3.1]; see cfb.hpp.
#include "volume/cfb.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace cube3::sim {

CFB::CFB(const VolumeData& v, int m) {
  if (m < 1) throw std::invalid_argument("CFB: multiplexing rate m = " + std::to_string(m) + " must be >= 1");
  const auto& d = v.desc;
  dims_[0] = d.nx, dims_[1] = d.ny, dims_[2] = d.nz;
  const int big = std::max({d.nx, d.ny, d.nz});
  n_ = (big + m - 1) / m * m;
  const int longest = d.nz == big ? 2 : (d.ny == big ? 1 : 0);
  lo_ = longest == 0 ? 1 : 0;
  hi_ = longest == 2 ? 1 : 2;
  const size_t voxels = d.voxels();
  // Map raw values to 16-bit words (see header).
  double lo = 0, hi = 65535;
  if (d.dtype == DType::U8) {
    scale_ = 1.0 / 257.0;
  } else if (d.dtype == DType::F32) {
    const float* f = v.as<float>();
    auto [mn, mx] = std::minmax_element(f, f + voxels);
    lo = *mn, hi = *mx;
    offset_ = lo;
    scale_ = hi > lo ? (hi - lo) / 65535.0 : 1.0;
  }
  mem_.assign(n_, std::vector<uint16_t>(size_t(dims_[lo_]) * dims_[hi_], 0));
  for (int z = 0; z < d.nz; ++z)
    for (int y = 0; y < d.ny; ++y)
      for (int x = 0; x < d.nx; ++x) {
        const size_t i = (size_t(z) * d.ny + y) * d.nx + x;
        uint16_t w;
        if (d.dtype == DType::U8) w = uint16_t(v.as<uint8_t>()[i] * 257u);
        else if (d.dtype == DType::U16) w = v.as<uint16_t>()[i];
        else w = uint16_t(std::lround(std::clamp((double(v.as<float>()[i]) - offset_) / scale_, 0.0, 65535.0)));
        uint16_t& cell = mem_[module_of(x, y, z, n_)][address(x, y, z)];
        cell = w;
      }
}

void CFB::fetch_beam(int axis, int p, int q, uint16_t* out, int* modules_out) {
  fetch_beam(own_, axis, p, q, out, modules_out);
}

void CFB::fetch_beam(Port& port, int axis, int p, int q, uint16_t* out, int* modules_out) const {
  if (axis < 0 || axis > 2) throw std::invalid_argument("CFB::fetch_beam: axis = " + std::to_string(axis));
  const int o1 = axis == 0 ? 1 : 0, o2 = axis == 2 ? 1 : 2;
  if (p < 0 || p >= dims_[o1] || q < 0 || q >= dims_[o2])
    throw std::invalid_argument("CFB::fetch_beam: beam (" + std::to_string(p) + ", " + std::to_string(q) +
                                ") outside the volume");
  if (port.stamp.size() != size_t(n_)) port.stamp.assign(size_t(n_), 0), port.access = 0;
  ++port.beams;
  if (++port.access == 0) std::fill(port.stamp.begin(), port.stamp.end(), 0), port.access = 1;
  const uint32_t tag = port.access;
  int c[3];
  c[o1] = p, c[o2] = q;
  for (int t = 0; t < dims_[axis]; ++t) {
    c[axis] = t;
    const int k = module_of(c[0], c[1], c[2], n_);
    if (port.stamp[k] == tag) throw std::logic_error("CFB: module conflict in one beam access");
    port.stamp[k] = tag;
    out[t] = mem_[k][address(c[0], c[1], c[2])];
    if (modules_out) modules_out[t] = k;
  }
  port.voxels += uint64_t(dims_[axis]);
}

}  // namespace cube3::sim
