// SortMethod::Adjacency (docs/mesh.md). Two convex cells sharing a face lie on opposite
// sides of its plane, so the one on the eye's side is in front along every ray crossing
// both: each shared face gives an exact edge of the visibility graph (as in Williams'
// MPVO). Along a ray, consecutive cells either share the face the ray crosses, or the
// ray leaves the mesh between them: it exits P through a boundary face of P facing the
// eye and enters Q through a boundary face of Q facing away from it. So the shared faces
// plus the pairs (P with a front-facing boundary face, Q with a back-facing one) whose
// projections overlap order every ray's cells, and only those pairs need the paper's
// tests. A shared face whose plane cannot decide (the eye in its plane within round-
// off, a flat or warped cell) counts as a boundary face facing both ways for both
// cells. The graph is then sorted topologically; a cycle is found by tagging (walking
// to predecessors not yet emitted until a tagged cell comes back) and broken by the
// paper's rule.
#include <algorithm>
#include <array>
#include <cstdlib>
#include <limits>
#include <stdexcept>

#include "mesh/clock.hpp"
#include "mesh/kept_buffers.hpp"
#include "mesh/presort.hpp"
#include "mesh/sort_scratch.hpp"
#include "mesh/sort_stages.hpp"

namespace cube3::mesh::detail {
namespace {

constexpr int8_t kFront = 1;  // the neighbour is in front of the cell: cell -> neighbour
constexpr int8_t kBack = -1;  // the neighbour is behind: neighbour -> cell
constexpr int8_t kBound = 2;  // no valid neighbour: a face shared with a cell behind the camera
constexpr int8_t kAmbig = 3;  // undecided: a boundary face facing both ways
constexpr int8_t kEye = 4;    // a boundary face facing the eye (its cell is a P)
constexpr int8_t kAway = 5;   // a boundary face facing away from the eye (a Q)

// Roles of a cell (bits): a boundary face facing the eye (a P), one facing away (a Q).
constexpr uint8_t kRoleP = 1, kRoleQ = 2;

Vec3 cell_centre(const Mesh& m, size_t c) {
  const auto& wp = m.all_points();
  const int32_t* g = m.cell_points(c);
  Vec3 s{0, 0, 0};
  for (int i = 0; i < m.cell_size(c); ++i) s = s + wp[size_t(g[i])];
  return (1.0 / m.cell_size(c)) * s;
}

// The world points of the face in slot `slot`; returns their count (3 or 4).
int face_points(const Mesh& m, const FaceAdjacency& A, int32_t slot, Vec3 v[4]) {
  const auto& wp = m.all_points();
  const size_t c = size_t(A.cell_of_slot[size_t(slot)]);
  const CellShape& sh = cell_shape(m.type(c));
  const auto& fv = sh.faces[size_t(slot - A.slot_begin[c])];
  const int32_t* g = m.cell_points(c);
  const int k = fv[3] < 0 ? 3 : 4;
  for (int i = 0; i < k; ++i) v[i] = wp[size_t(g[fv[size_t(i)]])];
  return k;
}

// Cells wholly in front of the camera (valid); the others are appended to out. Returns
// whether every point is in front.
bool valid_cells(const Mesh& m, const std::vector<uint8_t>& ok, ThreadPool& pool, std::vector<uint8_t>& valid,
                 std::vector<int64_t>& out) {
  const size_t n = m.n_cells();
  valid.assign(n, 1);
  const bool all_valid = std::all_of(ok.begin(), ok.end(), [](uint8_t o) { return o != 0; });
  if (all_valid) return true;
  pool.parallel_for(n, 8192, [&](size_t b, size_t e, int) {
    for (size_t c = b; c < e; ++c) {
      const int32_t* g = m.cell_points(c);
      bool v = true;
      for (int i = 0; i < m.cell_size(c); ++i) v = v && ok[size_t(g[i])];
      valid[c] = v;
    }
  });
  for (size_t c = 0; c < n; ++c)
    if (!valid[c]) out.push_back(int64_t(c));
  return false;
}

// The eye's side of a face's plane (unit normal n, n . p = d) as a facing: `ahead` on the
// side n points to, `behind` on the other, kAmbig within round-off. In arithmetic, not
// branches: the side is unpredictable from face to face.
int8_t facing_of(const FaceAdjacency::Plane& F, const ScreenSpace& ss, double eye_norm, int8_t ahead, int8_t behind) {
  double o, lim;
  if (ss.perspective) {
    o = F.nx * ss.eye.x + F.ny * ss.eye.y + F.nz * ss.eye.z - F.d;
    lim = 1e-10 * (eye_norm + std::abs(F.d));
  } else {
    o = -(F.nx * ss.d.x + F.ny * ss.d.y + F.nz * ss.d.z);
    lim = 1e-10;
  }
  const int pos = o > lim, neg = o < -lim;
  return int8_t(pos * ahead + neg * behind + (1 - pos - neg) * kAmbig);
}

// The facing of a face from its world points (a quadrilateral, or a triangle of a cell
// next to one behind the camera) for slot s of cell c: `out` when the eye is on the side
// away from c's centre, `in` for the other, kAmbig when it cannot tell.
int8_t facing_of_points(const Mesh& m, const FaceAdjacency& A, const ScreenSpace& ss, int32_t s, size_t c, int8_t out,
                        int8_t in) {
  Vec3 v[4], nrm, fc;
  const int k = face_points(m, A, s, v);
  face_frame(v, k, nrm, fc);
  const int ec = centre_side(nrm, fc, cell_centre(m, c));
  const int es = ec != 0 ? eye_side(v, k, nrm, ss) : 0;
  if (es == 0) return kAmbig;
  return (es > 0) == (ec < 0) ? out : in;
}

// The facing of every slot of a shared face (kFront, kBack or kAmbig) and of every
// boundary face (kEye, kAway or kAmbig); kBound stays for faces shared with an invalid
// cell. Returns the undecided shared faces.
int64_t orient_faces(const Mesh& m, const FaceAdjacency& A, const ScreenSpace& ss, const std::vector<uint8_t>& valid,
                     bool all_valid, ThreadPool& pool, std::vector<int8_t>& facing, std::vector<int64_t>& undecided) {
  facing.resize(A.cell_of_slot.size());
  const double eye_norm = norm(ss.eye);
  undecided.assign(size_t(pool.size()), 0);
  pool.parallel_for(A.interior.size(), 16384, [&](size_t b, size_t e, int w) {
    // The arrays in locals: the stores to facing (int8, which may alias anything) would
    // make the compiler reload the vectors' data pointers after each one.
    const int32_t* __restrict interior = A.interior.data();
    const int32_t* __restrict partner = A.partner.data();
    const uint8_t* __restrict kinds = A.kind.data();
    const FaceAdjacency::Plane* __restrict planes = A.plane.data();
    int8_t* __restrict fa = facing.data();
    int64_t und = 0;
    // Slot a's facing f, its partner's the opposite (undecided for both).
    const auto set_pair = [&](int32_t sa, int32_t sb, int8_t f) {
      fa[sa] = f, fa[sb] = f == kAmbig ? kAmbig : int8_t(-f);
      und += f == kAmbig;
    };
    for (size_t i = b; i < e; ++i) {
      const int32_t sa = interior[i], sb = partner[size_t(sa)];
      const uint8_t kind = kinds[i];
      if (!all_valid && (!valid[size_t(A.cell_of_slot[size_t(sa)])] || !valid[size_t(A.cell_of_slot[size_t(sb)])])) {
        fa[sa] = fa[sb] = kBound;  // a boundary face for the valid one
        continue;
      }
      if (kind == FaceAdjacency::kTriangle) set_pair(sa, sb, facing_of(planes[i], ss, eye_norm, kFront, kBack));
      else if (kind == FaceAdjacency::kFlat) set_pair(sa, sb, kAmbig);
      else  // the eye on b's side (away from a's centre): b in front of a
        set_pair(sa, sb, facing_of_points(m, A, ss, sa, size_t(A.cell_of_slot[size_t(sa)]), kFront, kBack));
    }
    undecided[size_t(w)] += und;
  });
  pool.parallel_for(A.boundary.size(), 16384, [&](size_t b, size_t e, int) {
    const int32_t* __restrict slots = A.boundary.data();
    const uint8_t* __restrict kinds = A.boundary_kind.data();
    const FaceAdjacency::Plane* __restrict planes = A.boundary_plane.data();
    int8_t* __restrict fa = facing.data();
    for (size_t i = b; i < e; ++i) {
      const int32_t s = slots[i];
      const uint8_t kind = kinds[i];
      if (kind == FaceAdjacency::kTriangle) fa[s] = facing_of(planes[i], ss, eye_norm, kEye, kAway);
      else if (kind == FaceAdjacency::kFlat) fa[s] = kAmbig;
      else fa[s] = facing_of_points(m, A, ss, s, size_t(A.cell_of_slot[size_t(s)]), kEye, kAway);
    }
  });
  int64_t total = 0;
  for (int64_t u : undecided) total += u;
  return total;
}

// Per valid cell: its role (kRoleP / kRoleQ bits from its boundary faces; both for an
// undecided face), its count of predecessors through shared faces, and its successors
// through them (the cells in front), in the first nfront[c] of its own slots of fsucc:
// the walk's lists of the shared faces' edges without a count pass or a prefix sum.
void cell_roles(const Mesh& m, const FaceAdjacency& A, const ScreenSpace& ss, const std::vector<uint8_t>& valid,
                const std::vector<int8_t>& facing, ThreadPool& pool, std::vector<uint8_t>& role,
                std::vector<int32_t>& indeg, std::vector<int32_t>& fsucc, std::vector<uint8_t>& nfront) {
  const size_t n = m.n_cells();
  role.assign(n, 0);
  indeg.assign(n, 0);
  nfront.resize(n);
  fsucc.resize(A.cell_of_slot.size());
  pool.parallel_for(n, 8192, [&](size_t b, size_t e, int) {
    // The arrays in locals (the stores to nfront and role, uint8, may alias anything).
    const int32_t* __restrict sbeg = A.slot_begin.data();
    const int32_t* __restrict nbr = A.nbr.data();
    const int8_t* __restrict fa = facing.data();
    const uint8_t* __restrict va = valid.data();
    int32_t* __restrict fs = fsucc.data();
    uint8_t* __restrict nf = nfront.data();
    uint8_t* __restrict ro = role.data();
    int32_t* __restrict dg = indeg.data();
    for (size_t c = b; c < e; ++c) {
      nf[c] = 0;
      if (!va[c]) continue;
      int deg = 0;
      uint8_t r = 0;
      int32_t k = sbeg[c];
      for (int32_t s = sbeg[c]; s < sbeg[c + 1]; ++s) {
        // Front and back without branches (a face's facing is unpredictable): the
        // neighbour is written at k in any case (k <= s: within the cell's own slots)
        // and kept if it is in front.
        const int8_t f = fa[s];
        fs[k] = nbr[s];
        k += f == kFront;
        deg += f == kBack;
        if (f < kBound) continue;
        if (f == kEye) r |= kRoleP;
        else if (f == kAway) r |= kRoleQ;
        else if (f == kAmbig) r = kRoleP | kRoleQ;
        else {
          const int8_t g = facing_of_points(m, A, ss, s, c, kEye, kAway);
          r |= g == kEye ? kRoleP : (g == kAway ? kRoleQ : kRoleP | kRoleQ);
        }
      }
      dg[c] = deg;
      ro[c] = r;
      nf[c] = uint8_t(k - sbeg[c]);
    }
  });
}

// The tested cells (valid, with a role) as a list, with their boxes and extent.
void tested_cells(const Mesh& m, const std::vector<uint8_t>& valid, const std::vector<uint8_t>& role,
                  const std::vector<Vec3>& sp, Extent& X, ListH& H) {
  H.id.clear();
  for (size_t c = 0; c < m.n_cells(); ++c)
    if (valid[c] && role[c]) H.id.push_back(int64_t(c));
  H.b.resize(H.id.size());
  for (size_t r = 0; r < H.id.size(); ++r) {
    H.b[r] = cell_box(m, size_t(H.id[r]), sp);
    X.add(H.b[r]);
  }
}

// Every P (a tested cell facing the eye through a boundary face) against the Qs in its
// bins (the ones facing away; each bin's nearest first, so the scan stops at the first Q
// wholly behind P), in parallel: the edges of the visibility graph between tested cells.
void test_boundary_pairs(const ListH& H, const Bins& B, const PairTester& tester, const std::vector<uint8_t>& role,
                         ThreadPool& pool, SortStats& st, std::vector<std::vector<Edge>>& wedges,
                         std::vector<std::array<size_t, 4>>& chunks, std::vector<Edge>& edges) {
  const int nw = pool.size();
  const Tol& tol = tester.tol;
  wedges.resize(static_cast<size_t>(nw));
  for (auto& E : wedges) E.clear();
  std::vector<std::vector<std::array<size_t, 4>>> wchunks(static_cast<size_t>(nw));
  std::vector<SortStats> tstats(static_cast<size_t>(nw));
  pool.parallel_for(H.id.size(), 256, [&](size_t b, size_t e, int w) {
    auto& E = wedges[size_t(w)];
    const size_t e0 = E.size();
    SortStats& s = tstats[size_t(w)];
    Poly P, Q;
    for (size_t i = b; i < e; ++i) {
      const int32_t p = int32_t(i);
      const int32_t cp = int32_t(H.id[i]);
      if (!(role[size_t(cp)] & kRoleP)) continue;
      tester.load(p, P);
      const Box& bp = H.b[i];
      const int xa = B.bx(bp.x0), ya = B.by(bp.y0);
      B.for_bins(bp, [&](size_t bin, int x, int y) {
        for (int64_t j = B.start[bin]; j < B.start[bin + 1]; ++j) {
          // Q wholly behind P: Q is not entered in front of P's exit face; the bin lists its
          // cells nearest first, so every Q after this one is wholly behind P too.
          if (!(bp.rear < B.front[size_t(j)] - tol.z)) break;
          const int32_t q = B.rank[size_t(j)];
          if (q == p) continue;
          // Count the pair once (its first bin from the bins' list: most pairs are seen
          // again in a later bin, and the box of q would be a cache miss).
          if (!Bins::first_shared(xa, ya, B.first[size_t(j)][0], B.first[size_t(j)][1], x, y)) continue;
          const Box& bq = H.b[size_t(q)];
          const int32_t cq = int32_t(H.id[size_t(q)]);
          // P wholly behind Q: P goes first if their extents overlap.
          if (!(bq.rear < bp.front - tol.z)) {
            if (x_extents_apart(bp, bq, tol) || y_extents_apart(bp, bq, tol)) continue;
            tester.load(q, Q);
            if (!projections_overlap(P, Q, tol)) continue;
            E.emplace_back(cp, cq);
            ++s.z_edges;
            continue;
          }
          const Verdict v = tester.counted(p, P, q, Q, s);
          // An edge only where the projections share area (so that some ray crosses
          // both): a separating plane (tests 3, 4) or a touching edge orders any two
          // cells, also two no ray crosses, and such an order can close a false cycle
          // with the others (two cells sharing an edge are apart from both sides of
          // the planes through it).
          if (v != kFail) {
            if (v == kBehind && projections_overlap(P, Q, tol)) E.emplace_back(cp, cq), ++s.test_edges;
            continue;
          }
          if (!projections_overlap(P, Q, tol)) continue;
          ++s.reverse_tests;
          bool pl = true;
          int which;
          const Verdict rv2 = tester.run(q, Q, p, P, pl, which);
          if (rv2 == kSeparate) continue;
          E.emplace_back(cq, cp), ++s.test_edges;  // Q behind P (or neither: a cycle)
          if (rv2 == kFail) E.emplace_back(cp, cq), ++s.test_edges;
        }
      });
    }
    if (E.size() > e0) wchunks[size_t(w)].push_back({b, size_t(w), e0, E.size()});
  });
  add_pair_counts(tstats, st);
  // The workers' edges in the order of their chunks (whichever worker took a chunk), so
  // that the order, hence the walk's, does not depend on the scheduling.
  chunks.clear();
  for (auto& C : wchunks) chunks.insert(chunks.end(), C.begin(), C.end());
  std::sort(chunks.begin(), chunks.end());
  edges.clear();
  for (const auto& c : chunks)
    edges.insert(edges.end(), wedges[c[1]].begin() + ptrdiff_t(c[2]), wedges[c[1]].begin() + ptrdiff_t(c[3]));
}

// The topological sort (Kahn) of the shared faces' edges and the tested pairs' edges;
// when it stalls, a cycle found by tagging and broken by the paper's rule. The cells
// released wait on a stack, so that a cell is mostly followed by a neighbour: the order
// the renderer reads the cells' points in (a queue would spread them along the front
// and slow the render's setup down by a fifth).
class TopologicalWalk {
 public:
  TopologicalWalk(const Mesh& m, const FaceAdjacency& A, const std::vector<Vec3>& sp, const std::vector<int8_t>& facing,
                  const std::vector<uint8_t>& valid, std::vector<int32_t>& indeg, const std::vector<Edge>& edges,
                  SortStats& st, std::vector<int64_t>& out, SortScratch& S)
      : m_(m),
        A_(A),
        sp_(sp),
        facing_(facing),
        indeg_(indeg),
        st_(st),
        out_(out),
        emitted_(S.emitted),
        tagged_(S.tagged),
        obeg_(S.obeg),
        ibeg_(S.ibeg),
        osucc_(S.osucc),
        ipred_(S.ipred),
        fo_(S.fo),
        fi_(S.fi),
        fsucc_(S.fsucc),
        nfront_(S.nfront),
        stack_(S.stack),
        path_(S.path) {
    const size_t n = m.n_cells();
    index_edges(edges, n);
    // n cells at most on the stack, and a slot for drain's stores.
    if (stack_.size() < n + 1) stack_.resize(n + 1);
    const uint8_t* va = valid.data();
    const int32_t* dg = indeg_.data();
    int32_t* stk = stack_.data();
    for (size_t c = n; c-- > 0;)  // the sources, the lowest id on top
      if (va[c] && dg[c] == 0) stk[top_++] = int32_t(c);
  }

  void run() {
    const size_t n = m_.n_cells();
    n_out_ = out_.size();  // the cells behind the camera
    out_.resize(n);        // written through n_out_ (each cell once)
    while (n_out_ < n) {
      drain();
      if (n_out_ >= n) break;
      break_cycle();
    }
    out_.resize(n_out_);
  }

 private:
  // The tested pairs' edges by cell: successors (obeg, osucc), each counted in its target's
  // indeg. Their predecessors (make_preds) only when a cycle is broken.
  void index_edges(const std::vector<Edge>& edges, size_t n) {
    edges_ = &edges;
    obeg_.assign(n + 1, 0);
    for (const auto& e : edges) ++obeg_[size_t(e.first) + 1];
    for (size_t c = 0; c < n; ++c) obeg_[c + 1] += obeg_[c];
    osucc_.resize(edges.size());
    fo_.assign(obeg_.begin(), obeg_.end() - 1);
    for (const auto& e : edges) {
      osucc_[size_t(fo_[size_t(e.first)]++)] = e.second;
      ++indeg_[size_t(e.second)];
    }
  }
  // The tested pairs' edges by target: predecessors (ibeg, ipred), made once per sort.
  void make_preds() {
    if (preds_made_) return;
    preds_made_ = true;
    const size_t n = m_.n_cells();
    ibeg_.assign(n + 1, 0);
    for (const auto& e : *edges_) ++ibeg_[size_t(e.second) + 1];
    for (size_t c = 0; c < n; ++c) ibeg_[c + 1] += ibeg_[c];
    ipred_.resize(edges_->size());
    fi_.assign(ibeg_.begin(), ibeg_.end() - 1);
    for (const auto& e : *edges_) ipred_[size_t(fi_[size_t(e.second)]++)] = e.first;
  }

  // Emits the cells on the stack and those they release, until it is empty: a cell goes
  // on the stack once, when its count of predecessors left reaches 0 (a cell forced out
  // to break a cycle gets a count that never does). The walk's inner loop, with the
  // arrays in locals (the vectors behind the members' references would be reloaded after
  // every store).
  void drain() {
    // Every shape has at least 4 faces, so 4 slots per cell means tetrahedra only.
    if (A_.slot_begin.back() == int32_t(4 * (A_.slot_begin.size() - 1))) drain_cells<true>();
    else drain_cells<false>();
  }
  // Tets: a cell's slots start at 4 c, known without a load, so a released cell's
  // successors are prefetched when it is pushed; otherwise they are found through
  // slot_begin.
  template <bool Tets>
  void drain_cells() {
    int32_t* __restrict stk = stack_.data();
    const int32_t* __restrict sb = A_.slot_begin.data();
    const uint8_t* __restrict nf = nfront_.data();
    const int32_t* __restrict fs = fsucc_.data();
    const int32_t* __restrict ob = obeg_.data();
    const int32_t* __restrict os = osucc_.data();
    int32_t* __restrict deg = indeg_.data();
    int64_t* __restrict o = out_.data();
    size_t top = top_, no = n_out_;
    // Without a branch on the count (whether it reaches 0 is unpredictable, and a
    // mispredicted branch would drop the loads in flight): d is written on top in any
    // case and kept if released. The stack holds at most n cells, so the store goes at
    // worst to its spare slot.
    const auto release = [&](int32_t d) {
      const int32_t left = --deg[d];
      stk[top] = d;
      top += left == 0;
      if constexpr (Tets) __builtin_prefetch(fs + 4 * size_t(d));
    };
    // Two cells off the stack at a time when there are two (both released, so either order
    // is topological): their successors' loads go out together, two chains of dependent
    // loads instead of one (walk 33-46 -> 28-33 ms at 1.58M tets; the order's locality,
    // hence the render's setup, the same).
    const auto visit = [&](int32_t c) {
      const int32_t k0 = Tets ? 4 * c : sb[c];
      for (int32_t k = k0, e = k + nf[c]; k < e; ++k) release(fs[k]);
      for (int32_t k = ob[c], e = ob[c + 1]; k < e; ++k) release(os[k]);
    };
    while (top > 0) {
      if (top >= 2) {
        const int32_t c = stk[top - 1], d = stk[top - 2];
        top -= 2;
        o[no++] = c, o[no++] = d;
        visit(c), visit(d);
        continue;
      }
      const int32_t c = stk[--top];
      o[no++] = c;
      visit(c);
    }
    top_ = top, n_out_ = no;
  }
  // Emits c out of turn (the stack is empty), its successors next.
  void force(int32_t c) {
    indeg_[size_t(c)] = std::numeric_limits<int32_t>::min() / 2;
    stack_[top_++] = c;
  }
  double front_z(int32_t c) const {
    double z = -std::numeric_limits<double>::infinity();
    const int32_t* g = m_.cell_points(size_t(c));
    for (int i = 0; i < m_.cell_size(size_t(c)); ++i) z = std::max(z, sp_[size_t(g[i])].z);
    return z;
  }
  // The emitted cells (out[0, n_out_), the cells behind the camera first) marked in
  // emitted_, from where the last call stopped; emitted_ and tagged_ are made the first
  // time the walk stalls (most sorts never do).
  void mark_emitted() {
    if (!marks_made_) {
      marks_made_ = true;
      emitted_.assign(m_.n_cells(), 0);
      tagged_.assign(m_.n_cells(), 0);
    }
    for (; marked_ < n_out_; ++marked_) emitted_[size_t(out_[marked_])] = 1;
  }
  int32_t unemitted_pred(int32_t c) {
    make_preds();
    for (int32_t s = A_.slot_begin[size_t(c)]; s < A_.slot_begin[size_t(c) + 1]; ++s)
      if (facing_[size_t(s)] == kBack) {
        const int32_t d = A_.nbr[size_t(s)];
        if (!emitted_[size_t(d)]) return d;
      }
    for (int32_t k = ibeg_[size_t(c)]; k < ibeg_[size_t(c) + 1]; ++k)
      if (!emitted_[size_t(ipred_[size_t(k)])]) return ipred_[size_t(k)];
    return -1;
  }

  // Stalled: every cell left waits for another. Walk to predecessors, tagging, until a
  // tagged cell comes back: a cycle; render first the one of the two whose front-most Z
  // is farther from the eye.
  void break_cycle() {
    mark_emitted();
    while (emitted_[scan_]) ++scan_;
    int32_t cur = int32_t(scan_);
    path_.assign(1, cur);
    tagged_[size_t(cur)] = 1;
    for (;;) {
      const int32_t q = unemitted_pred(cur);
      if (q < 0) {  // cannot happen (indeg counts the predecessors left); be safe
        force(cur);
        break;
      }
      if (tagged_[size_t(q)]) {
        ++st_.cycles;
        force(front_z(q) < front_z(cur) ? q : cur);
        break;
      }
      tagged_[size_t(q)] = 1;
      ++st_.moved;
      path_.push_back(q);
      cur = q;
    }
    for (int32_t c : path_) tagged_[size_t(c)] = 0;
  }

  const Mesh& m_;
  const FaceAdjacency& A_;
  const std::vector<Vec3>& sp_;
  const std::vector<int8_t>& facing_;
  std::vector<int32_t>& indeg_;
  SortStats& st_;
  std::vector<int64_t>& out_;
  std::vector<uint8_t>&emitted_, &tagged_;
  std::vector<int32_t>&obeg_, &ibeg_, &osucc_, &ipred_, &fo_, &fi_;
  const std::vector<Edge>* edges_ = nullptr;
  bool preds_made_ = false, marks_made_ = false;
  const std::vector<int32_t>& fsucc_;  // successors through shared faces (cell_roles)
  const std::vector<uint8_t>& nfront_;
  std::vector<int32_t>&stack_, &path_;
  size_t scan_ = 0, top_ = 0, n_out_ = 0, marked_ = 0;
};

}  // namespace

std::vector<int64_t> adjacency_sort(const Mesh& m, const Camera& camera, ThreadPool& pool, SortStats& st, int width,
                                    int height) {
  const auto t_start = Clock::now();
  st.adjacency = true;
  const size_t n = m.n_cells();
  st.cells = int64_t(n);
  std::vector<int64_t> out;
  out.reserve(n);
  const FaceAdjacency& A = m.adjacency(pool);
  const ScreenSpace ss(camera, width, height);
  const ScratchLease lease(m);
  SortScratch& S = *lease;

  // 1. View transform; validity (wholly in front of the camera).
  auto t = Clock::now();
  std::vector<Vec3>& sp = S.sp;
  std::vector<uint8_t>&ok = S.ok, &valid = S.valid;
  transform_points(m, ss, pool, sp, ok);
  const bool all_valid = valid_cells(m, ok, pool, valid, out);
  st.behind_camera = int64_t(out.size());
  st.ms_transform = ms_since(t);

  // 2. Orientation of every shared face; roles of the cells with boundary faces.
  t = Clock::now();
  std::vector<int8_t>& facing = S.facing;
  st.undecided_faces = orient_faces(m, A, ss, valid, all_valid, pool, facing, S.undecided);
  st.interior_faces = int64_t(A.interior.size());
  std::vector<uint8_t>& role = S.role;
  std::vector<int32_t>& indeg = S.indeg;
  cell_roles(m, A, ss, valid, facing, pool, role, indeg, S.fsucc, S.nfront);
  st.ms_presort = ms_since(t);

  // 3. The tested cells (with a boundary face), their geometry and, alongside, their bins;
  // 4. their pairs.
  t = Clock::now();
  Extent X;
  ListH& H = S.H;
  tested_cells(m, valid, role, sp, X, H);
  const size_t ns = H.id.size();
  st.tested_cells = int64_t(ns);
  std::vector<Edge>& edges = S.edges;
  edges.clear();
  if (ns > 0) {
    const double scale = X.scale(width, height);
    const Tol tol = tolerances(scale);
    // The bins of the cells with a back-facing boundary face (the Qs), the Qs nearest first
    // (ties by rank: the radix sort is stable): a serial job, run alongside the tested
    // cells' geometry (it reads their boxes, the geometry their points), so ms_bins
    // overlaps ms_faces.
    Bins& B = S.B;
    const auto make_bins = [&] {
      const auto tb = Clock::now();
      X.fit(B, ns, scale);
      st.bins = int64_t(B.count());
      B.mark_first_bins(H, 0, ns);
      std::vector<int32_t>& qrank = S.qrank;
      std::vector<uint64_t>& qkeys = S.qkeys;
      qrank.clear(), qkeys.clear();
      for (size_t r = 0; r < ns; ++r)
        if (role[size_t(H.id[r])] & kRoleQ) qrank.push_back(int32_t(r)), qkeys.push_back(sort_key(-H.b[r].front));
      const std::vector<int32_t> by_front = radix_order(qkeys);
      std::vector<int32_t>& qorder = S.qorder;
      qorder.resize(by_front.size());
      for (size_t k = 0; k < by_front.size(); ++k) qorder[k] = qrank[size_t(by_front[k])];
      B.fill_nearest_first(H, qorder);
      st.ms_bins = ms_since(tb);
    };
    RankGeometry& G = S.G;
    rank_geometry(m, H, sp, tol, 0, pool, 4096, G, /*with_axes=*/true, /*lazy_faces=*/true, make_bins);
    const PairTester tester = G.tester(m, H, tol);
    st.ms_faces = ms_since(t);
    t = Clock::now();
    test_boundary_pairs(H, B, tester, role, pool, st, S.wedges, S.chunks, edges);
    st.ms_tests = ms_since(t);
  }

  // 5. Topological sort.
  t = Clock::now();
  TopologicalWalk(m, A, sp, facing, valid, indeg, edges, st, out, S).run();
  st.ms_walk = ms_since(t);
  st.ms_total = ms_since(t_start);
  if (out.size() != n) throw std::logic_error("visibility_sort lost cells");
  return out;
}

}  // namespace cube3::mesh::detail

namespace cube3::mesh {

// CUBE3_SORT_SCRATCH=fresh: a new set for every sort (the A/B of the reuse).
std::shared_ptr<detail::SortScratch> Mesh::borrow_sort_scratch() const {
  return detail::take_kept(scratch_slot_->mu, scratch_slot_->scratch, "CUBE3_SORT_SCRATCH");
}

void Mesh::give_back_sort_scratch(std::shared_ptr<detail::SortScratch> s) const {
  detail::give_back_kept(scratch_slot_->mu, scratch_slot_->scratch, std::move(s), "CUBE3_SORT_SCRATCH");
}

}  // namespace cube3::mesh
