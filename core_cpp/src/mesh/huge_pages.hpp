// Large per-mesh and per-frame arrays in transparent huge pages (Linux THP "madvise"
// mode; the advice is ignored elsewhere), advised before their first write: the face
// adjacency of a 1M-tetrahedra mesh is ~200 MB and a frame's tetrahedron records ~90 MB,
// which with 4 KB pages fault in (and are zeroed) 4 KB at a time, and are read in
// strides that miss the TLB.
#pragma once

#include <algorithm>
#include <cstddef>
#include <new>
#include <vector>

namespace cube3::mesh {

constexpr size_t kHugePage = size_t(2) << 20;

// Advises the whole 2 MB pages inside [p, p + bytes).
void advise_huge_pages(const void* p, size_t bytes);

// v = n copies of x, its storage advised first.
template <class T>
void huge_assign(std::vector<T>& v, size_t n, const T& x) {
  std::vector<T>().swap(v);
  v.reserve(n);
  advise_huge_pages(v.data(), n * sizeof(T));
  v.assign(n, x);
}

// A scratch array of n T, 2 MB aligned and advised, not initialised.
template <class T>
class HugeArray {
 public:
  explicit HugeArray(size_t n) : bytes_(std::max<size_t>(n * sizeof(T), 1)) {
    p_ = static_cast<T*>(::operator new[](bytes_, std::align_val_t(kHugePage)));
    advise_huge_pages(p_, bytes_);
  }
  ~HugeArray() { ::operator delete[](p_, std::align_val_t(kHugePage)); }
  HugeArray(const HugeArray&) = delete;
  HugeArray& operator=(const HugeArray&) = delete;
  T& operator[](size_t i) { return p_[i]; }
  const T& operator[](size_t i) const { return p_[i]; }

 private:
  size_t bytes_;
  T* p_;
};

}  // namespace cube3::mesh
