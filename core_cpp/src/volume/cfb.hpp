// CFB: the Cubic Frame Buffer of Cube-3 [§3.1], the skewed volume memory.
//
// The CFB is n memory modules. Voxel (x, y, z) lives in module
//   k = (x + y + z) mod n      at internal address (i, j) = (x, y).
// Along any beam (a row of voxels parallel to a main axis) two coordinates are
// fixed and the third runs over distinct values, so a beam of up to n voxels touches
// every module at most once: all its voxels are read in one parallel access.
//
// Generalisation to non-cubic volumes (nx, ny, nz not equal, as the paper assumes
// n^3): take n = max(nx, ny, nz) rounded up to a multiple of the bus multiplexing
// rate m (Fast Bus groups, §3.3) and keep k = (x + y + z) mod n. A beam along axis a
// has n_a <= n voxels with consecutive values of one coordinate, so their modules are
// n_a distinct residues mod n (conflict-free). The internal address is the pair of
// coordinates other than the longest axis L (the paper's (x, y) when L = z, which we
// prefer on ties): the omitted coordinate is then fixed by k because n_L <= n, so the
// address is unique inside a module, and each module holds the product of the two
// shorter dimensions -- n such modules hold about the volume itself, where (x, y)
// addressing would waste a factor n / nz on a flat volume.
//
// Words are 16 bits (the paper's data path): uint8 voxels are scaled by 257 (exact),
// uint16 are stored as is, float32 are quantised linearly over the volume's [min, max].
#pragma once

#include <cstdint>
#include <vector>

#include "cube3/volume.hpp"

namespace cube3::sim {

class CFB {
 public:
  // m: the Fast Bus multiplexing rate the module count is rounded up to.
  explicit CFB(const VolumeData& volume, int m = 16);

  int modules() const { return n_; }
  int dim(int axis) const { return dims_[axis]; }
  static int module_of(int x, int y, int z, int n) { return (x + y + z) % n; }

  // The 16-bit word of voxel (x, y, z), read from its module (no counting).
  uint16_t word(int x, int y, int z) const { return mem_[module_of(x, y, z, n_)][address(x, y, z)]; }
  // Internal address inside the module: the two coordinates other than the longest axis.
  size_t address(int x, int y, int z) const {
    const int c[3] = {x, y, z};
    return size_t(c[hi_]) * dims_[lo_] + c[lo_];
  }
  // Raw voxel value of a 16-bit word (undoes the quantisation of the load).
  double raw(double word) const { return offset_ + scale_ * word; }

  // Fetches the beam along `axis` at the two other coordinates (p, q) (in x, y, z
  // order with `axis` left out) into out[0 .. dim(axis)). Returns the module of each
  // voxel in modules_out (if not null). Counts one beam access; throws if two voxels
  // of the beam would come from one module (cannot happen for the skewing above).
  void fetch_beam(int axis, int p, int q, uint16_t* out, int* modules_out = nullptr);

  // A read port: the per-access conflict bookkeeping and the counters of one reader,
  // so that several PRP pipelines (the simulation's threads) read the modules at once.
  struct Port {
    std::vector<uint32_t> stamp;  // per module: last access that used it
    uint32_t access = 0;          // access tag, never reset with the counters
    uint64_t beams = 0, voxels = 0;
  };
  // fetch_beam through `port` (its counters, not the CFB's own).
  void fetch_beam(Port& port, int axis, int p, int q, uint16_t* out, int* modules_out = nullptr) const;

  uint64_t beams_fetched() const { return own_.beams; }
  uint64_t voxels_fetched() const { return own_.voxels; }
  void reset_counters() { own_.beams = own_.voxels = 0; }

 private:
  int n_;
  int dims_[3];
  int lo_ = 0, hi_ = 1;  // the address axes (the longest axis is left out)
  double offset_ = 0, scale_ = 1;
  std::vector<std::vector<uint16_t>> mem_;  // mem_[module][address]
  Port own_;                                // the port of fetch_beam without one
};

}  // namespace cube3::sim
