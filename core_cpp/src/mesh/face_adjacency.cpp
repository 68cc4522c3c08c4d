// The face adjacency of a mesh (FaceAdjacency in cube3/mesh.hpp), built over the thread
// pool in passes over flat arrays that read the cells in their order only:
//  1. per chunk of cells: a histogram of the faces by their smallest point id (the face's
//     bucket);
//  2. the faces scattered to their buckets (a counting sort, per chunk into its own part
//     of each bucket), each with its other point ids, sorted, and its slot: pass 3 reads
//     one contiguous run per bucket and never the cells;
//  3. per bucket: its faces sorted by their other ids; two equal ones of different cells
//     are partners;
//  4. per cell: the neighbours, the boundary cells and the shared faces (a compaction in
//     slot order); per shared triangle: its plane.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>

#include "cube3/mesh.hpp"
#include "mesh/huge_pages.hpp"

namespace cube3::mesh {
namespace {

constexpr int32_t kNoId = std::numeric_limits<int32_t>::max();  // a triangle's fourth id

// The point ids of face f of cell c, sorted (a triangle's pad kNoId sorts last).
void sorted_face(const Mesh& m, size_t c, int f, int32_t v[4]) {
  const auto& fv = cell_shape(m.type(c)).faces[size_t(f)];
  const int32_t* g = m.cell_points(c);
  v[0] = g[fv[0]], v[1] = g[fv[1]], v[2] = g[fv[2]];
  v[3] = fv[3] < 0 ? kNoId : g[fv[3]];
  auto cs = [&](int i, int j) {
    if (v[j] < v[i]) std::swap(v[i], v[j]);
  };
  cs(0, 1), cs(2, 3), cs(0, 2), cs(1, 3), cs(1, 2);  // a sorting network of 4
}

// A face in its bucket: the ids after the smallest, and its slot.
struct BucketFace {
  int32_t b, c, d, slot;
  bool operator<(const BucketFace& o) const { return b != o.b ? b < o.b : (c != o.c ? c < o.c : d < o.d); }
  bool same_face(const BucketFace& o) const { return b == o.b && c == o.c && d == o.d; }
};

// Sorts a bucket's faces (a few dozen: insertion sort below 32).
void sort_bucket(BucketFace* lo, BucketFace* hi) {
  if (hi - lo > 32) return std::sort(lo, hi);
  for (BucketFace* i = lo + 1; i < hi; ++i) {
    const BucketFace x = *i;
    BucketFace* j = i;
    for (; j > lo && x < j[-1]; --j) *j = j[-1];
    *j = x;
  }
}

// The cell of a slot: slot / faces when every cell has that many faces (no memory read:
// the slots of a matched pair are far apart), else cell_of_slot.
struct SlotCell {
  int32_t faces;  // 0 for a mesh of several face counts
  const int32_t* cell_of_slot;
  int32_t operator()(int32_t s) const { return faces ? s / faces : cell_of_slot[size_t(s)]; }
};
SlotCell slot_cell(const FaceAdjacency& A) {
  const size_t n = A.slot_begin.size() - 1;
  int32_t f = n ? A.slot_begin[1] : 0;
  for (size_t c = 1; c < n && f; ++c)
    if (A.slot_begin[c + 1] - A.slot_begin[c] != f) f = 0;
  return {f, A.cell_of_slot.data()};
}

// [0, n) cut into `chunks` ranges, so that passes over cells can meet again by chunk.
struct Chunks {
  size_t n, chunks;
  size_t begin(size_t k) const { return n * k / chunks; }
  size_t end(size_t k) const { return n * (k + 1) / chunks; }
};

// Matches the faces of every bucket: partner[s] for the slots of faces met exactly twice.
void match_faces(const Mesh& m, ThreadPool& pool, FaceAdjacency& A) {
  const size_t n = m.n_cells(), np = m.n_points(), ns = A.partner.size();
  const std::vector<int32_t>& slot_begin = A.slot_begin;
  std::vector<int32_t>& partner = A.partner;
  const SlotCell cell = slot_cell(A);
  const Chunks cells{n, size_t(pool.size())};
  // Histograms, then each chunk's first position in each bucket (bucket-major).
  std::vector<int32_t> at(cells.chunks * np, 0);
  pool.parallel_for(cells.chunks, 1, [&](size_t kb, size_t ke, int) {
    for (size_t k = kb; k < ke; ++k) {
      int32_t* h = at.data() + k * np;
      for (size_t c = cells.begin(k); c < cells.end(k); ++c)
        for (int f = 0; f < slot_begin[c + 1] - slot_begin[c]; ++f) {
          int32_t v[4];
          sorted_face(m, c, f, v);
          ++h[size_t(v[0])];
        }
    }
  });
  std::vector<int32_t> start(np + 1, 0);
  int32_t pos = 0;
  for (size_t p = 0; p < np; ++p) {
    start[p] = pos;
    for (size_t k = 0; k < cells.chunks; ++k) {
      const int32_t h = at[k * np + p];
      at[k * np + p] = pos;
      pos += h;
    }
  }
  start[np] = pos;
  HugeArray<BucketFace> faces(ns);
  pool.parallel_for(cells.chunks, 1, [&](size_t kb, size_t ke, int) {
    for (size_t k = kb; k < ke; ++k) {
      int32_t* fill = at.data() + k * np;
      for (size_t c = cells.begin(k); c < cells.end(k); ++c)
        for (int32_t s = slot_begin[c]; s < slot_begin[c + 1]; ++s) {
          int32_t v[4];
          sorted_face(m, c, int(s - slot_begin[c]), v);
          faces[size_t(fill[size_t(v[0])]++)] = BucketFace{v[1], v[2], v[3], s};
        }
    }
  });
  std::vector<int32_t>().swap(at);
  pool.parallel_for(np, 4096, [&](size_t pb, size_t pe, int) {
    for (size_t p = pb; p < pe; ++p) {
      BucketFace* lo = &faces[0] + start[p];
      BucketFace* hi = lo + (start[p + 1] - start[p]);
      sort_bucket(lo, hi);
      for (BucketFace* it = lo; it < hi;) {
        BucketFace* q = it + 1;
        while (q < hi && q->same_face(*it)) ++q;
        if (q - it == 2 && cell(it[0].slot) != cell(it[1].slot)) {
          partner[size_t(it[0].slot)] = it[1].slot;
          partner[size_t(it[1].slot)] = it[0].slot;
        }
        it = q;
      }
    }
  });
}

// nbr, boundary_cells, interior (the lower slot of every shared face) and boundary (the
// slot of every face without a partner), both in slot order.
void collect_shared_faces(const Mesh& m, ThreadPool& pool, FaceAdjacency& A) {
  const size_t n = m.n_cells();
  const Chunks cells{n, size_t(pool.size())};
  std::vector<int64_t> shared(cells.chunks + 1, 0), open_faces(cells.chunks + 1, 0), boundary(cells.chunks, 0);
  const SlotCell cell = slot_cell(A);
  huge_assign(A.nbr, A.partner.size(), -1);
  pool.parallel_for(cells.chunks, 1, [&](size_t kb, size_t ke, int) {
    for (size_t k = kb; k < ke; ++k)
      for (size_t c = cells.begin(k); c < cells.end(k); ++c) {
        bool open = false;
        for (int32_t s = A.slot_begin[c]; s < A.slot_begin[c + 1]; ++s) {
          const int32_t q = A.partner[size_t(s)];
          if (q < 0) {
            open = true;
            ++open_faces[k + 1];
            continue;
          }
          A.nbr[size_t(s)] = cell(q);
          shared[k + 1] += q > s;
        }
        boundary[k] += open;
      }
  });
  for (size_t k = 0; k < cells.chunks; ++k) {
    shared[k + 1] += shared[k], open_faces[k + 1] += open_faces[k];
    A.boundary_cells += boundary[k];
  }
  huge_assign(A.interior, size_t(shared[cells.chunks]), 0);
  A.boundary.assign(size_t(open_faces[cells.chunks]), 0);
  pool.parallel_for(cells.chunks, 1, [&](size_t kb, size_t ke, int) {
    for (size_t k = kb; k < ke; ++k) {
      int64_t i = shared[k], j = open_faces[k];
      for (int32_t s = A.slot_begin[cells.begin(k)]; s < A.slot_begin[cells.end(k)]; ++s) {
        const int32_t q = A.partner[size_t(s)];
        if (q > s) A.interior[size_t(i++)] = s;
        else if (q < 0) A.boundary[size_t(j++)] = s;
      }
    }
  });
}

// The kind of the face in slot s, whose cell's centre is cen[cell], and for a triangle its
// unit plane pointing away from that centre. other: the cell across the face (a shared face)
// or -1; a shared triangle is kFlat unless the other cell's centre is on the other side, a
// triangle of either kind kFlat when its own cell's centre is in its plane (within round-off).
uint8_t oriented_plane(const Mesh& m, const FaceAdjacency& A, int32_t s, const std::vector<Vec3>& cen, int32_t other,
                       FaceAdjacency::Plane& P) {
  const size_t cell = size_t(A.cell_of_slot[size_t(s)]);
  const auto& fv = cell_shape(m.type(cell)).faces[size_t(s - A.slot_begin[cell])];
  if (fv[3] >= 0) return FaceAdjacency::kQuad;  // oriented per view
  const int32_t* g = m.cell_points(cell);
  const auto& pts = m.points();
  const Vec3 a = pts[size_t(g[fv[0]])], b = pts[size_t(g[fv[1]])], c = pts[size_t(g[fv[2]])];
  Vec3 nrm = cross(b - a, c - a);
  const double nn = norm(nrm), lim = 1e-9 * nn * std::sqrt(nn);
  const auto side = [&](const Vec3& centre) {
    const double d = dot(nrm, centre - a);
    return d > lim ? 1 : (d < -lim ? -1 : 0);
  };
  const int own = side(cen[cell]);
  if (!(nn > 0) || own == 0 || (other >= 0 && side(cen[size_t(other)]) != -own)) return FaceAdjacency::kFlat;
  if (own > 0) nrm = -1.0 * nrm;
  nrm = (1.0 / nn) * nrm;
  P = {nrm.x, nrm.y, nrm.z, dot(nrm, a)};
  return FaceAdjacency::kTriangle;
}

// Kinds and planes of the shared faces, oriented from the lower slot's cell to the other,
// and of the boundary faces, oriented out of their cell.
void face_planes(const Mesh& m, ThreadPool& pool, FaceAdjacency& A) {
  const size_t n = m.n_cells(), ni = A.interior.size(), nb = A.boundary.size();
  const auto& pts = m.points();
  huge_assign(A.kind, ni, uint8_t(FaceAdjacency::kQuad));
  huge_assign(A.plane, ni, FaceAdjacency::Plane{0, 0, 0, 0});
  A.boundary_kind.assign(nb, uint8_t(FaceAdjacency::kQuad));
  A.boundary_plane.assign(nb, FaceAdjacency::Plane{0, 0, 0, 0});
  std::vector<Vec3> cen;
  huge_assign(cen, n, Vec3{0, 0, 0});
  pool.parallel_for(n, 8192, [&](size_t b, size_t e, int) {
    for (size_t c = b; c < e; ++c) {
      Vec3 s{0, 0, 0};
      for (int i = 0; i < m.cell_size(c); ++i) s = s + pts[size_t(m.cell_points(c)[i])];
      cen[c] = (1.0 / m.cell_size(c)) * s;
    }
  });
  pool.parallel_for(ni, 16384, [&](size_t b, size_t e, int) {
    for (size_t i = b; i < e; ++i)
      A.kind[i] = oriented_plane(m, A, A.interior[i], cen, A.nbr[size_t(A.interior[i])], A.plane[i]);
  });
  pool.parallel_for(nb, 16384, [&](size_t b, size_t e, int) {
    for (size_t i = b; i < e; ++i)
      A.boundary_kind[i] = oriented_plane(m, A, A.boundary[i], cen, -1, A.boundary_plane[i]);
  });
}

}  // namespace

std::unique_ptr<FaceAdjacency> build_face_adjacency(const Mesh& m, ThreadPool& pool) {
  const auto t0 = std::chrono::steady_clock::now();
  auto A = std::make_unique<FaceAdjacency>();
  const size_t n = m.n_cells();
  A->slot_begin.assign(n + 1, 0);
  int64_t ns = 0;
  for (size_t c = 0; c < n; ++c) {
    A->slot_begin[c] = int32_t(ns);
    ns += cell_shape(m.type(c)).n_faces;
    if (ns >= int64_t(std::numeric_limits<int32_t>::max()))
      throw std::invalid_argument("too many cell faces for the adjacency (" + std::to_string(ns) + ")");
  }
  A->slot_begin[n] = int32_t(ns);
  huge_assign(A->cell_of_slot, size_t(ns), 0);
  pool.parallel_for(n, 16384, [&](size_t b, size_t e, int) {
    for (size_t c = b; c < e; ++c)
      std::fill(A->cell_of_slot.begin() + A->slot_begin[c], A->cell_of_slot.begin() + A->slot_begin[c + 1], int32_t(c));
  });
  huge_assign(A->partner, size_t(ns), -1);
  match_faces(m, pool, *A);
  collect_shared_faces(m, pool, *A);
  face_planes(m, pool, *A);
  A->ms_build = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return A;
}

const FaceAdjacency& Mesh::adjacency(ThreadPool& pool) const {
  std::call_once(adj_cache_->once, [&] { adj_cache_->adj = build_face_adjacency(*this, pool); });
  return *adj_cache_->adj;
}

}  // namespace cube3::mesh
