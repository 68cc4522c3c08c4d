// SortMethod::NNS: the Newell-Newell-Sancha sort of every cell [Stein, Becker, Max: "The
// Sorting Algorithm"]; the stages are described in cube3/mesh_sort.hpp.
#include <algorithm>
#include <limits>
#include <stdexcept>

#include "mesh/clock.hpp"
#include "mesh/presort.hpp"
#include "mesh/sort_stages.hpp"

namespace cube3::mesh::detail {
namespace {

// 1. View transform: the screen box of every cell and whether it is wholly in front of
// the camera (the rear-most Z of the others is -inf: they go first).
void cell_boxes(const Mesh& m, const std::vector<Vec3>& sp, const std::vector<uint8_t>& ok, ThreadPool& pool,
                std::vector<Box>& boxes, std::vector<uint8_t>& valid) {
  const size_t n = m.n_cells();
  boxes.resize(n);
  valid.resize(n);
  pool.parallel_for(n, 8192, [&](size_t b, size_t e, int) {
    for (size_t c = b; c < e; ++c) {
      const int32_t* g = m.cell_points(c);
      bool v = true;
      for (int i = 0; i < m.cell_size(c); ++i) v = v && ok[size_t(g[i])];
      valid[c] = v;
      boxes[c] = cell_box(m, c, sp);
      if (!v) boxes[c].rear = -std::numeric_limits<double>::infinity();
    }
  });
}

// 2. The preliminary sort by rear-most Z: the list H, its first `first_valid` ranks the
// cells not wholly in front of the camera; the extent of the others.
ListH presort(const std::vector<Box>& boxes, const std::vector<uint8_t>& valid, size_t& first_valid, Extent& X) {
  const size_t n = boxes.size();
  std::vector<uint64_t> keys(n);
  for (size_t c = 0; c < n; ++c) keys[c] = sort_key(boxes[c].rear);
  const std::vector<int32_t> order = radix_order(keys);
  ListH H;
  H.id.resize(n);
  H.b.resize(n);
  first_valid = 0;
  for (size_t r = 0; r < n; ++r) {
    const int32_t c = order[r];
    H.id[r] = c;
    H.b[r] = boxes[size_t(c)];
    if (!valid[size_t(c)]) {
      first_valid = r + 1;
      continue;
    }
    X.add(H.b[r]);
  }
  return H;
}

// The results of the parallel pair tests, per rank P from first_valid on: fail(P), the
// Qs after P in H for which Test_Polyhedra(P, Q) fails (they must go before P), sorted;
// succ(P), the Qs that must wait for P (P found behind Q); and pred(Q), the transpose of
// succ (the Ps before Q found behind it), in H order.
struct PairLists {
  static constexpr size_t kGrain = 1024;
  struct Chunk {
    std::vector<int32_t> succ, fail;
    std::vector<int32_t> soff, foff;  // per P of the chunk, kGrain + 1 entries
  };
  size_t first_valid = 0;
  std::vector<Chunk> chunks;
  std::vector<int64_t> pbeg;  // per rank + 1
  std::vector<int32_t> pred;
  std::pair<const int32_t*, const int32_t*> list_of(int32_t r, bool fail) const {
    const size_t i = size_t(r) - first_valid;
    const Chunk& L = chunks[i / kGrain];
    const size_t k = i % kGrain;
    const auto& off = fail ? L.foff : L.soff;
    const int32_t* base = fail ? L.fail.data() : L.succ.data();
    return {base + off[k], base + off[k + 1]};
  }
};

// 3a. Every P against the Qs after it in H with rear(Q) < front(P), found in its bins,
// in parallel (Test_Polyhedra is a pure function of the pair).
void test_pairs(const ListH& H, const Bins& B, const PairTester& tester, ThreadPool& pool, PairLists& PL,
                SortStats& st) {
  const size_t n = H.id.size(), nv = n - PL.first_valid;
  const size_t grain = PairLists::kGrain;
  PL.chunks.resize((nv + grain - 1) / grain);
  std::vector<SortStats> tstats(size_t(pool.size()));
  const Tol& tol = tester.tol;
  pool.parallel_for(nv, grain, [&](size_t b, size_t e, int w) {
    PairLists::Chunk& L = PL.chunks[b / grain];
    L.soff.assign(1, 0);
    L.foff.assign(1, 0);
    SortStats& s = tstats[size_t(w)];
    Poly P, Q;
    for (size_t i = b; i < e; ++i) {
      const int32_t p = int32_t(PL.first_valid + i);
      tester.load(p, P);
      const int xa = B.bx(H.b[p].x0), ya = B.by(H.b[p].y0);
      const size_t f0 = L.fail.size();
      B.for_bins(H.b[p], [&](size_t bin, int x, int y) {
        const int32_t* lo = B.rank.data() + B.start[bin];
        const int32_t* hi = B.rank.data() + B.start[bin + 1];
        for (const int32_t* it = std::upper_bound(lo, hi, p); it < hi; ++it) {
          const int32_t q = *it;
          if (!(H.b[q].rear < H.b[p].front - tol.z)) break;
          if (!Bins::first_shared(xa, ya, H.b[q], x, y)) continue;  // count the pair once
          const Verdict v = tester.counted(p, P, q, Q, s);
          if (v != kFail) {
            if (v == kBehind) L.succ.push_back(q);
            continue;
          }
          L.fail.push_back(q);
          bool pl = true;
          int which;
          ++s.reverse_tests;
          if (tester.run(q, Q, p, P, pl, which) == kFail)  // neither may go first: a cycle
            L.succ.push_back(q);
        }
      });
      std::sort(L.fail.begin() + long(f0), L.fail.end());
      L.soff.push_back(int32_t(L.succ.size()));
      L.foff.push_back(int32_t(L.fail.size()));
    }
  });
  add_pair_counts(tstats, st);
}

// The predecessors (transpose of succ). Sequential on purpose: counting with atomics
// from both threads made the cache lines of nearby Qs bounce between the cores.
void transpose_successors(size_t n, PairLists& PL) {
  PL.pbeg.assign(n + 1, 0);
  for (const auto& L : PL.chunks)
    for (int32_t q : L.succ) ++PL.pbeg[size_t(q) + 1];
  for (size_t r = 0; r < n; ++r) PL.pbeg[r + 1] += PL.pbeg[r];
  PL.pred.resize(static_cast<size_t>(PL.pbeg[n]));
  std::vector<int64_t> fillp(PL.pbeg.begin(), PL.pbeg.end() - 1);
  for (size_t r = PL.first_valid; r < n; ++r) {
    auto [x, y] = PL.list_of(int32_t(r), false);
    for (; x < y; ++x) PL.pred[size_t(fillp[size_t(*x)]++)] = int32_t(r);
  }
}

// 3b. The list walk with tagging (sequential). The head P is emitted when no Q still in
// H blocks it: for P at the front of H those are its failing Qs; a moved P is also
// blocked by cells before it in H that must go first (its predecessors, tested again as
// Test_Polyhedra(P, pred)) and, as in the paper, by cells wholly behind it in Z (found
// in the bins) that Test_Polyhedra rejects.
class ListWalk {
 public:
  ListWalk(const ListH& H, const Bins& B, const PairTester& tester, const PairLists& PL, SortStats& st,
           std::vector<int64_t>& out)
      : H_(H),
        B_(B),
        tester_(tester),
        PL_(PL),
        st_(st),
        out_(out),
        emitted_(H.id.size(), 0),
        tagged_(H.id.size(), 0),
        resume_(H.id.size(), 0),
        cursor_(B.start.begin(), B.start.end() - 1),
        presume_(PL.pbeg.begin(), PL.pbeg.end() - 1) {
    for (size_t r = 0; r < PL.first_valid; ++r) emitted_[r] = 1;
  }

  void run() {
    const size_t n = H_.id.size();
    for (size_t pos = PL_.first_valid; pos < n; ++pos)
      if (!emitted_[pos]) walk_from(int32_t(pos));
  }

 private:
  void emit(int32_t r) {
    emitted_[size_t(r)] = 1;
    out_.push_back(H_.id[size_t(r)]);
  }

  // P at the head of H (pos) and the cells moved before it: emit them in order.
  void walk_from(int32_t pos) {
    stack_.assign(1, pos);
    while (!stack_.empty()) {
      const int32_t p = stack_.back();
      if (emitted_[size_t(p)]) {
        stack_.pop_back();
        continue;
      }
      int32_t blocker = -1;
      if (p != pos || stack_.size() > 1) blocker = blocker_before(p);
      if (blocker < 0) blocker = failing_after(p);
      if (blocker < 0) {
        emit(p);
        stack_.pop_back();
      } else if (tagged_[size_t(blocker)]) {
        // A cycle: render first the one whose front-most Z is farther from the eye.
        ++st_.cycles;
        emit(H_.b[size_t(blocker)].front < H_.b[size_t(p)].front ? blocker : p);
      } else {
        tagged_[size_t(blocker)] = 1;
        ++st_.moved;
        stack_.push_back(blocker);
      }
    }
  }

  // The first of p's failing Qs (after it in H) not yet emitted, or -1.
  int32_t failing_after(int32_t p) {
    auto [a, e] = PL_.list_of(p, true);
    int32_t& k = resume_[size_t(p)];
    while (a + k < e && emitted_[size_t(a[k])]) ++k;
    return a + k < e ? a[k] : -1;
  }

  // Test_Polyhedra(p, q) for a q before p in H; q when it fails.
  bool blocks(int32_t p, int32_t q) { return tester_.counted(p, P_, q, Q_, st_) == kFail; }

  // A cell before moved p in H that must go first, or -1.
  int32_t blocker_before(int32_t p) {
    tester_.load(p, P_);
    // Cells before p in H, within their window, found behind p: Test_Polyhedra(p, q) is
    // run on those still in H (a q whose projection misses p's passes it). A result is
    // final, so the list is walked once.
    int64_t& k = presume_[size_t(p)];
    for (; k < PL_.pbeg[size_t(p) + 1]; ++k) {
      const int32_t q = PL_.pred[size_t(k)];
      if (!emitted_[size_t(q)] && blocks(p, q)) return q;
    }
    // Cells before p in H and wholly behind it in Z, as in the paper.
    const Tol& tol = tester_.tol;
    const int xa = B_.bx(H_.b[p].x0), ya = B_.by(H_.b[p].y0);
    int32_t found = -1;
    B_.for_bins(H_.b[p], [&](size_t bin, int x, int y) {
      if (found >= 0) return;
      int64_t& c = cursor_[bin];
      while (c < B_.start[bin + 1] && emitted_[size_t(B_.rank[size_t(c)])]) ++c;
      for (int64_t j = c; j < B_.start[bin + 1]; ++j) {
        const int32_t q = B_.rank[size_t(j)];
        if (q >= p) break;
        if (emitted_[size_t(q)] || H_.b[p].rear < H_.b[q].front - tol.z) continue;
        if (!Bins::first_shared(xa, ya, H_.b[q], x, y)) continue;
        if (blocks(p, q)) {
          found = q;
          return;
        }
      }
    });
    return found;
  }

  const ListH& H_;
  const Bins& B_;
  const PairTester& tester_;
  const PairLists& PL_;
  SortStats& st_;
  std::vector<int64_t>& out_;
  std::vector<uint8_t> emitted_, tagged_;
  std::vector<int32_t> resume_;
  std::vector<int64_t> cursor_, presume_;
  std::vector<int32_t> stack_;
  Poly P_, Q_;
};

}  // namespace

std::vector<int64_t> nns_sort(const Mesh& m, const Camera& camera, ThreadPool& pool, SortStats& st, int width,
                              int height) {
  const auto t_start = Clock::now();
  const size_t n = m.n_cells();
  st.cells = int64_t(n);
  std::vector<int64_t> out;
  out.reserve(n);
  if (n == 0) return out;
  const ScreenSpace ss(camera, width, height);

  auto t = Clock::now();
  std::vector<Vec3> sp;
  std::vector<uint8_t> ok, valid;
  transform_points(m, ss, pool, sp, ok);
  std::vector<Box> boxes;
  cell_boxes(m, sp, ok, pool, boxes, valid);
  st.ms_transform = ms_since(t);

  t = Clock::now();
  PairLists PL;
  Extent X;
  ListH H = presort(boxes, valid, PL.first_valid, X);
  st.behind_camera = int64_t(PL.first_valid);
  st.ms_presort = ms_since(t);
  for (size_t r = 0; r < PL.first_valid; ++r) out.push_back(H.id[r]);
  const size_t nv = n - PL.first_valid;
  if (nv == 0) {
    st.ms_total = ms_since(t_start);
    return out;
  }
  const double scale = X.scale(width, height);
  const Tol tol = tolerances(scale);

  t = Clock::now();
  const RankGeometry G = rank_geometry(m, H, sp, tol, PL.first_valid, pool, 8192);
  const PairTester tester = G.tester(m, H, tol);
  st.ms_faces = ms_since(t);

  // Screen-space bins, about half a mean cell extent wide, at most ~8 per cell.
  t = Clock::now();
  Bins B;
  X.fit(B, nv, scale);
  st.bins = int64_t(B.count());
  B.mark_first_bins(H, PL.first_valid, n);
  B.fill(H, PL.first_valid, n, [](size_t) { return true; });
  st.ms_bins = ms_since(t);

  t = Clock::now();
  test_pairs(H, B, tester, pool, PL, st);
  transpose_successors(n, PL);
  st.ms_tests = ms_since(t);

  t = Clock::now();
  ListWalk(H, B, tester, PL, st, out).run();
  st.ms_walk = ms_since(t);
  st.ms_total = ms_since(t_start);
  if (out.size() != n) throw std::logic_error("visibility_sort lost cells");
  return out;
}

}  // namespace cube3::mesh::detail
