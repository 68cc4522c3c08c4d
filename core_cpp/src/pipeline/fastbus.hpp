// Fast Bus [Cube-3 §3.3]: the time-multiplexed interconnect between the n CFB modules
// and the n 2DSB modules. Modules come in n / m groups of m; each group drives one
// 16-bit channel, its modules taking turns in m time slices (Table 1). A transfer moves
// one beam and shears it into a 2DSB row (the de-skewing of §3.2), following the bus
// channel map of view_unit.hpp; the map is checked so that no two voxels bound for one
// 2DSB group travel in the same time slice.
#pragma once

#include <cstdint>

#include "pipeline/skewed_buffer.hpp"
#include "view/view_unit.hpp"

namespace cube3::sim {

class FastBus {
 public:
  FastBus(int n, int m);
  int channels() const { return n_ / m_; }
  int time_slices_per_beam() const { return m_; }

  // Moves a beam of `len` words whose voxel t sits in CFB module (t + k0) mod n into
  // row `row` of `dst`, starting at column `shift` (so voxel t lands in column
  // shift + t, 2DSB module (shift + t + row) mod n).
  void transfer(const uint16_t* beam, int len, int k0, SkewedBuffer& dst, int row, int shift);
  // Moves a beam to the receivers without writing a 2DSB row: the perspective path,
  // where the beam averager (beam_averager.hpp) combines received beams and writes the
  // averaged beam. Voxel t arrives at receiver (t + dest_offset) mod n; counted and
  // conflict-checked like transfer().
  void carry(const uint16_t* beam, int len, int k0, int dest_offset);

  uint64_t beams() const { return beams_; }
  uint64_t transfers() const { return transfers_; }      // voxels carried
  uint64_t time_slices() const { return time_slices_; }  // bus clocks used
  void reset_counters() { beams_ = transfers_ = time_slices_ = 0; }

 private:
  int n_, m_;
  BusMap map_;  // the channel map of the current transfer (host-computed per beam)
  uint64_t beams_ = 0, transfers_ = 0, time_slices_ = 0;
};

}  // namespace cube3::sim
