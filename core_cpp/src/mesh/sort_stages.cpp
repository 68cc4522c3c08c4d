// Stages shared by the two sort methods; see sort_stages.hpp.
#include "mesh/sort_stages.hpp"

namespace cube3::mesh::detail {

RankGeometry rank_geometry(const Mesh& m, const ListH& H, const std::vector<Vec3>& sp, const Tol& tol, size_t face_from,
                           ThreadPool& pool, size_t grain) {
  RankGeometry G;
  rank_geometry(m, H, sp, tol, face_from, pool, grain, G);
  return G;
}

void rank_geometry(const Mesh& m, const ListH& H, const std::vector<Vec3>& sp, const Tol& tol, size_t face_from,
                   ThreadPool& pool, size_t grain, RankGeometry& G, bool with_axes, bool lazy_faces,
                   const std::function<void()>& alongside) {
  const size_t n = H.id.size();
  G.fbeg.assign(n + 1, 0);
  G.vbeg.assign(n + 1, 0);
  G.ebeg.assign(with_axes ? n + 1 : 0, 0);
  for (size_t r = 0; r < n; ++r) {
    const CellShape& sh = cell_shape(m.type(size_t(H.id[r])));
    G.fbeg[r + 1] = G.fbeg[r] + sh.n_faces;
    G.vbeg[r + 1] = G.vbeg[r] + sh.n_points;
    if (with_axes) G.ebeg[r + 1] = G.ebeg[r] + sh.n_edges;
  }
  G.faces.resize(static_cast<size_t>(G.fbeg[n]));
  G.rv.resize(static_cast<size_t>(G.vbeg[n]));
  G.axes.resize(with_axes ? static_cast<size_t>(G.ebeg[n]) : 0);
  G.lazy = lazy_faces;
  G.sp = lazy_faces ? &sp : nullptr;
  if (lazy_faces) {
    if (G.made_size < n) G.made = std::make_unique<std::atomic<uint8_t>[]>(n), G.made_size = n;
    for (size_t r = 0; r < n; ++r) G.made[r].store(0, std::memory_order_relaxed);
  }
  const auto ranks = [&](size_t b, size_t e) {
    for (size_t r = b; r < e; ++r) {
      const size_t c = size_t(H.id[r]);
      const int32_t* g = m.cell_points(c);
      for (int i = 0; i < m.cell_size(c); ++i) G.rv[size_t(G.vbeg[r]) + size_t(i)] = sp[size_t(g[i])];
      if (r >= face_from && !lazy_faces) make_faces(m, c, sp, tol, G.faces.data() + G.fbeg[r]);
      if (with_axes) {
        Poly P;
        P.sh = &cell_shape(m.type(c));
        P.nv = P.sh->n_points, P.ne = P.sh->n_edges;
        P.v = G.rv.data() + G.vbeg[r];
        make_axes(P, tol, G.axes.data() + G.ebeg[r]);
      }
    }
  };
  if (!alongside) {
    pool.parallel_for(n, grain, [&](size_t b, size_t e, int) { ranks(b, e); });
    return;
  }
  // Job 0 is the serial one, job k > 0 the ranks' chunk k - 1, taken in turn by the workers.
  grain = std::max<size_t>(grain, 1);
  pool.parallel_for((n + grain - 1) / grain + 1, 1, [&](size_t b, size_t e, int) {
    for (size_t k = b; k < e; ++k) {
      if (k == 0) alongside();
      else ranks((k - 1) * grain, std::min(n, k * grain));
    }
  });
}

Box cell_box(const Mesh& m, size_t c, const std::vector<Vec3>& sp) {
  const int32_t* g = m.cell_points(c);
  Box B;
  B.x0 = B.y0 = B.rear = std::numeric_limits<double>::infinity();
  B.x1 = B.y1 = B.front = -B.x0;
  B.bx0 = B.by0 = 0;
  for (int i = 0; i < m.cell_size(c); ++i) {
    const Vec3& p = sp[size_t(g[i])];
    B.x0 = std::min(B.x0, p.x), B.x1 = std::max(B.x1, p.x);
    B.y0 = std::min(B.y0, p.y), B.y1 = std::max(B.y1, p.y);
    B.rear = std::min(B.rear, p.z), B.front = std::max(B.front, p.z);
  }
  return B;
}

void add_pair_counts(const std::vector<SortStats>& parts, SortStats& st) {
  for (const auto& s : parts) {
    st.candidate_pairs += s.candidate_pairs;
    st.failed += s.failed;
    st.reverse_tests += s.reverse_tests;
    st.z_edges += s.z_edges;
    st.test_edges += s.test_edges;
    for (int k = 0; k < 5; ++k) st.decided[k] += s.decided[k];
  }
}

}  // namespace cube3::mesh::detail
