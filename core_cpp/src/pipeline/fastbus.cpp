// Fast Bus transfers with counted time slices [Cube-3 §3.3]; see fastbus.hpp.
#include "pipeline/fastbus.hpp"

#include <stdexcept>
#include <string>

#include "view/view_unit.hpp"

namespace cube3::sim {

FastBus::FastBus(int n, int m) : n_(n), m_(m) {
  if (m < 1 || n < 1 || n % m)
    throw std::invalid_argument("FastBus: n = " + std::to_string(n) +
                                " must be a positive multiple of m = " + std::to_string(m));
}

void FastBus::transfer(const uint16_t* beam, int len, int k0, SkewedBuffer& dst, int row, int shift) {
  if (dst.modules() != n_) throw std::invalid_argument("FastBus::transfer: 2DSB has a different module count");
  carry(beam, len, k0, shift + row);
  // The bus moves the words slice by slice; the receivers place them by the map. The
  // net effect on the 2DSB is the sheared row write.
  dst.write_row(row, shift, beam, len);
}

void FastBus::carry(const uint16_t*, int len, int k0, int dest_offset) {
  bus_channel_map_into(map_, n_, m_, len, k0, dest_offset);
  const BusMap& map = map_;
  if (!bus_map_conflict_free(map)) throw std::logic_error("Fast Bus: two voxels for one 2DSB group in one time slice");
  uint64_t busy = 0;
  for (int s = 0; s < m_; ++s) {
    bool any = false;
    for (int g = 0; g < map.channels; ++g) any |= map.src[size_t(s) * map.channels + g] >= 0;
    busy += any;
  }
  ++beams_;
  transfers_ += uint64_t(len);
  time_slices_ += busy;
}

}  // namespace cube3::sim
