// 2DSB: the 2D Skewed Buffer of Cube-3 [§3.2]. One PRP is stored here beam by beam
// (horizontal rows, one per slice of the major axis) after the Fast Bus has sheared
// each beam, so that the PRP's discrete rays become vertical columns.
//
// n modules, each of `width` (= 2n, the paper's size: up to 2n - 1 rays enter a PRP)
// words. Cell (i, j) (column i, row j) lives in module (i + j) mod n; inside the module
// it is at location i (the paper writes "location i + j"; i is enough to make the
// address unique, since j = (k - i) mod n for n rows). Every module appears once in any
// run of n cells of a row and once in any column of n rows: a beam write (a row) and a
// ray read (a column) each access every module at most once.
#pragma once

#include <cstdint>
#include <vector>

namespace cube3::sim {

class SkewedBuffer {
 public:
  SkewedBuffer(int n, int width);
  int modules() const { return n_; }
  int width() const { return w_; }
  static int module_of(int i, int j, int n) { return (i + j) % n; }

  // Writes `len` words into row j starting at column i0, in one parallel access
  // (throws std::logic_error on a module conflict, std::out_of_range outside).
  void write_row(int j, int i0, const uint16_t* words, int len);
  // Reads column i over rows j0 .. j0 + len - 1 in one parallel access.
  void read_column(int i, int j0, int len, uint16_t* out);
  // Single-cell read (TRILIN's neighbour fetch); no conflict bookkeeping.
  uint16_t at(int i, int j) const { return mem_[module_of(i, j, n_)][i]; }
  bool written(int i, int j) const { return valid_[module_of(i, j, n_)][i]; }
  void clear();

  uint64_t row_writes() const { return row_writes_; }
  uint64_t column_reads() const { return column_reads_; }

 private:
  void begin_access();
  void use_module(int k);
  int n_, w_;
  std::vector<std::vector<uint16_t>> mem_;  // [module][location]
  std::vector<std::vector<uint8_t>> valid_;
  std::vector<uint32_t> stamp_;
  uint32_t access_ = 0;
  uint64_t row_writes_ = 0, column_reads_ = 0;
};

}  // namespace cube3::sim
