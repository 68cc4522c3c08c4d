// Beam averager: the perspective hardware between the Fast Bus receivers and the 2DSB
// modules [Cube-3 §3.2-3.3]. "For perspective projections several beams are averaged
// into a single beam that is stored in the 2DSB. The number of beams averaged depends
// on the divergence of the perspective rays. Voxels in a given beam are not only
// averaged but also scaled and sheared between the Fast Bus and 2DSB."
//
// Here a fan slice of averaging factor k = 2^L (view_unit.hpp, RaySet::averaging_level)
// combines the k beams b = B k .. B k + k - 1 of one slice (fewer at the volume's edge)
// into averaged beam B, and scales it by 1 / k: averaged word A is the mean of the
// words A k .. A k + k - 1 of every input beam (fewer at the edge), so the averaging
// weights of each output word sum to one. The averaged slice is a grid of cells of
// k x k voxels whose centres sit at index (A k + (k - 1) / 2, B k + (k - 1) / 2); TRILIN
// reads it at the sample's position in those units (level_coordinate). The shear is
// the write's start column in the 2DSB row, as for unaveraged beams.
#pragma once

#include <cstdint>
#include <vector>

namespace cube3::sim {

// Index coordinate g (voxel units, already clamped to [0, n - 1]) in the cells of
// factor k along an axis of n voxels, clamped to the ceil(n / k) cells.
double level_coordinate(double g, int k, int n);
// Number of cells of factor k along an axis of n voxels.
inline int level_length(int n, int k) { return (n + k - 1) / k; }

class BeamAverager {
 public:
  // Starts one averaged beam of factor k (>= 1) from input beams of `len` words.
  void begin(int k, int len);
  // One beam received from the Fast Bus (at most k per averaged beam).
  void add(const uint16_t* beam);
  int length() const { return out_len_; }  // ceil(len / k) words
  int beams_added() const { return beams_; }
  // Weight of word t of each added beam in averaged word A (0 outside its cell).
  double weight(int A, int t) const;
  // The averaged, scaled beam: each word the rounded mean of its inputs.
  const uint16_t* finish();

  uint64_t averaged_beams() const { return averaged_; }  // beams written to the 2DSB
  uint64_t input_beams() const { return inputs_; }       // beams that went into them

 private:
  int k_ = 1, len_ = 0, out_len_ = 0, beams_ = 0;
  std::vector<uint64_t> acc_;
  std::vector<uint16_t> out_;
  uint64_t averaged_ = 0, inputs_ = 0;
};

}  // namespace cube3::sim
