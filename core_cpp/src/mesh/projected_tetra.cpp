// Projected tetrahedra in software, the orchestration of a frame (see
// cube3/mesh_render.hpp): the screen points, the drawing sequence of the tetrahedra, their
// once-per-frame setup (tet_setup.cpp), the tile lists, and the scan conversion of the
// tiles (tile_raster.cpp, raster_simd.cpp).
#include <algorithm>
#include <array>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <string>

#include "cube3/mesh_render.hpp"
#include "mesh/clock.hpp"
#include "mesh/huge_pages.hpp"
#include "mesh/kept_buffers.hpp"
#include "mesh/raster.hpp"
#include "mesh/tables.hpp"
#include "mesh/tet_setup.hpp"
#include "mesh/tile_raster.hpp"

namespace cube3::mesh {
namespace {

using detail::Clock;
using detail::ms_since;
using raster::kRow;
using raster::kTile;
using raster::Tables;
using raster::TetRec;
using raster::TileCtx;

// Which kernel draws kFloat tetrahedra: CUBE3_MESH_KERNEL = auto (the widest SIMD kernel
// the CPU runs), avx512, avx2, neon (that one, or the next narrower the CPU runs), scalar
// (the portable float kernel) or exact (every tetrahedron by the double path, as before
// the float kernels; the tests compare them).
struct MeshKernel {
  enum Kind { Exact, Scalar, Simd } kind = Scalar;
  const raster::SimdKernel* simd = nullptr;
};
MeshKernel mesh_kernel() {
  const char* e = std::getenv("CUBE3_MESH_KERNEL");
  const std::string want = e && *e ? e : "auto";
  if (want == "exact") return {MeshKernel::Exact};
  if (want == "scalar") return {MeshKernel::Scalar};
  bool past = want == "auto";  // at or past the kernel asked for, in the table (widest first)
  for (const auto& k : raster::simd_kernels_built()) {
    past = past || want == k.name;
    if (past && raster::cpu_runs(k)) return {MeshKernel::Simd, &k};
  }
  if (want == "auto" || want == "avx512" || want == "avx2" || want == "neon") return {MeshKernel::Scalar};
  throw std::invalid_argument("CUBE3_MESH_KERNEL = '" + want +
                              "' (expected auto, avx512, avx2, neon, scalar or exact)");
}

}  // namespace

void cell_tet_order(const Mesh& m, size_t c, const std::vector<Vec3>& sp, int32_t* out) {
  const int32_t t0 = m.tet_begin(c), nt = m.tet_begin(c + 1) - t0;
  if (nt == 1) {
    out[0] = t0;
    return;
  }
  // Tetrahedra of one convex cell, across their shared faces: A before B when the
  // shared face's normal from A to B points towards the eye (screen Z).
  const auto& T = m.tets();
  int indeg[12] = {0};
  uint16_t succ[12] = {0};
  for (int a = 0; a < nt; ++a)
    for (int b = a + 1; b < nt; ++b) {
      const auto& A = T[size_t(t0 + a)];
      const auto& Bt = T[size_t(t0 + b)];
      int shared[3], ns = 0, lone = -1;
      for (int i = 0; i < 4; ++i) {
        bool in = false;
        for (int k = 0; k < 4; ++k) in = in || A[i] == Bt[k];
        if (in && ns < 3) shared[ns++] = A[i];
        else if (!in) lone = A[i];
      }
      if (ns != 3 || lone < 0) continue;
      const Vec3 &p0 = sp[size_t(shared[0])], &p1 = sp[size_t(shared[1])], &p2 = sp[size_t(shared[2])];
      Vec3 n = cross(p1 - p0, p2 - p0);
      if (dot(n, sp[size_t(lone)] - p0) > 0) n = -1.0 * n;  // from A towards B
      if (n.z > 0) succ[a] |= uint16_t(1u << b), ++indeg[b];
      else if (n.z < 0) succ[b] |= uint16_t(1u << a), ++indeg[a];
    }
  bool done[12] = {false};
  for (int k = 0; k < nt; ++k) {
    int pick = -1;
    for (int a = 0; a < nt && pick < 0; ++a)
      if (!done[a] && indeg[a] == 0) pick = a;
    if (pick < 0)
      for (int a = 0; a < nt && pick < 0; ++a)
        if (!done[a]) pick = a;  // a cycle (not possible for these splits): any order
    done[pick] = true;
    out[k] = t0 + pick;
    for (int b = 0; b < nt; ++b)
      if (succ[pick] & (1u << b)) --indeg[b];
  }
}

namespace detail {

// A frame's points in screen space: positions, in front of the camera, and the
// normalised scalar u (times Z for perspective-correct interpolation).
struct FramePoints {
  std::vector<Vec3> sp;
  std::vector<uint8_t> ok;
  std::vector<double> su;
  void tet(const std::array<int32_t, 4>& q, Vec3 p[4], double s[4]) const {
    for (int k = 0; k < 4; ++k) p[k] = sp[size_t(q[size_t(k)])], s[k] = su[size_t(q[size_t(k)])];
  }
};

// Per tile, the records it draws in drawing order: tlist[tstart[t] .. tstart[t + 1]).
struct TileLists {
  int ntx = 0, nty = 0;
  std::vector<int64_t> tstart;
  std::vector<int32_t> tlist;
  int64_t behind_camera = 0;
  std::vector<std::vector<int64_t>> ccount;  // per chunk of the sequence: its tiles' counts
};

// What a frame builds, kept by the mesh between frames (Mesh::borrow_render_scratch), so
// that a steady frame allocates, and the kernel zeroes, none of it (~140 MB at 1.58M
// tetrahedra; perf: page clearing was 3.8 % of a 12-render process's samples with the
// frame's vectors new each time): the caller's order in the internal numbering, the
// drawing sequence, the screen points, every tetrahedron of the sequence set up once
// (TetRec, in drawing order) with its packed tile range (tx0 | tx1 << 16, ty0 | ty1 << 16;
// -1 when it draws nothing, and -2 second when it is not wholly in front of the camera),
// and the tile lists.
struct RenderScratch {
  std::vector<int64_t> internal;
  std::vector<int32_t> seq;
  std::vector<int64_t> at;  // first position of each cell's tetrahedra in seq
  FramePoints points;
  std::unique_ptr<HugeArray<TetRec>> store;  // not zeroed: every record in use is set up
  size_t capacity = 0;
  TetRec* rec = nullptr;
  std::vector<int32_t> tile_of;
  int64_t cls[2] = {0, 0};
  TileLists tiles;
  void reset(size_t n) {
    if (n > capacity || !store) store = std::make_unique<HugeArray<TetRec>>(n), capacity = n;
    rec = &(*store)[0];
    tile_of.resize(2 * n);
    cls[0] = cls[1] = 0;
  }
};
}  // namespace detail

// CUBE3_RENDER_SCRATCH=fresh: new buffers for every frame (the A/B of the reuse).
std::shared_ptr<detail::RenderScratch> Mesh::borrow_render_scratch() const {
  return detail::take_kept(scratch_slot_->mu, scratch_slot_->render, "CUBE3_RENDER_SCRATCH");
}

void Mesh::give_back_render_scratch(std::shared_ptr<detail::RenderScratch> s) const {
  detail::give_back_kept(scratch_slot_->mu, scratch_slot_->render, std::move(s), "CUBE3_RENDER_SCRATCH");
}

namespace {
using detail::FramePoints;
using detail::TileLists;

// The tetrahedra of the cells in `order`, each cell's in their own exact order, into
// seq (at: scratch). checked: the order is known to hold every cell id at most once
// (Mesh::to_internal checked the caller's), else it is checked here.
void drawing_sequence(const Mesh& m, const std::vector<int64_t>& order, const std::vector<Vec3>& sp, ThreadPool& pool,
                      bool checked, std::vector<int32_t>& seq, std::vector<int64_t>& at) {
  at.resize(order.size() + 1);
  at[0] = 0;
  if (!checked) {
    std::vector<uint8_t> seen(m.n_cells(), 0);
    for (const int64_t c : order) {
      if (c < 0 || size_t(c) >= m.n_cells() || seen[size_t(c)])
        throw std::invalid_argument("order has a bad or repeated cell id " + std::to_string(c));
      seen[size_t(c)] = 1;
    }
  }
  for (size_t i = 0; i < order.size(); ++i)
    at[i + 1] = at[i] + (m.tet_begin(size_t(order[i]) + 1) - m.tet_begin(size_t(order[i])));
  seq.resize(size_t(at.back()));
  pool.parallel_for(order.size(), 16384, [&](size_t b, size_t e, int) {
    for (size_t i = b; i < e; ++i) {
      const size_t c = size_t(order[i]);
      if (at[i + 1] - at[i] == 1) seq[size_t(at[i])] = m.tet_begin(c);
      else cell_tet_order(m, c, sp, seq.data() + at[i]);
    }
  });
}

void frame_points(const Mesh& m, const ScreenSpace& ss, const TransferFunction& tf, ThreadPool& pool, FramePoints& F) {
  transform_points(m, ss, pool, F.sp, F.ok);
  const auto& sc = m.all_scalars();
  F.su.resize(sc.size());
  pool.parallel_for(sc.size(), 16384, [&](size_t b, size_t e, int) {
    for (size_t i = b; i < e; ++i) {
      const double u = std::clamp(tf.normalize(sc[i]), 0.0, 1.0);
      F.su[i] = ss.perspective ? u * F.sp[i].z : u;
    }
  });
}

}  // namespace

namespace {
using Records = detail::RenderScratch;

// Record i's tile range (or why it draws nothing) and its class count, after its setup;
// v: every vertex in front of the camera.
void finish_record(size_t i, bool v, MeshKernel kernel, Records& R, int64_t* cls) {
  TetRec& r = R.rec[i];
  if (v && r.cls) ++cls[r.cls - 1];
  if (v && r.kind == raster::kFloat && kernel.kind == MeshKernel::Exact) r.kind = raster::kExact;
  if (!v || r.px0 > r.px1 || r.py0 > r.py1 || r.kind == raster::kSkip) {
    R.tile_of[2 * i] = -1;
    R.tile_of[2 * i + 1] = v ? 0 : -2;  // the records are reused: every entry is written
    return;
  }
  R.tile_of[2 * i] = (r.px0 / kTile) | ((r.px1 / kTile) << 16);
  R.tile_of[2 * i + 1] = (r.py0 / kTile) | ((r.py1 / kTile) << 16);
}

// Every tetrahedron of the sequence set up (TetRec): by the SIMD kernel's setup across
// vector lanes (raster::SetupBatch), or by setup_tet one at a time for the portable and
// exact kernels.
void setup_records(const Mesh& m, const std::vector<int32_t>& seq, const FramePoints& F, int width, int height,
                   MeshKernel kernel, ThreadPool& pool, Records& R) {
  const auto& tets = m.tets();
  std::vector<int64_t> cls_count(2 * size_t(pool.size()), 0);
  const raster::SetupFn batch_setup = kernel.kind == MeshKernel::Simd ? kernel.simd->setup : nullptr;
  pool.parallel_for(seq.size(), 16384, [&](size_t b, size_t e, int w) {
    int64_t* cls = &cls_count[2 * size_t(w)];
    auto visible = [&](const std::array<int32_t, 4>& q) {
      return F.ok[size_t(q[0])] && F.ok[size_t(q[1])] && F.ok[size_t(q[2])] && F.ok[size_t(q[3])];
    };
    if (!batch_setup) {
      for (size_t i = b; i < e; ++i) {
        const auto& q = tets[size_t(seq[i])];
        const bool v = visible(q);
        if (v) {
          Vec3 p[4];
          double s[4];
          F.tet(q, p, s);
          raster::setup_tet(p, s, width, height, R.rec[i]);
        }
        finish_record(i, v, kernel, R, cls);
      }
      return;
    }
    raster::SetupBatch B;
    size_t idx[raster::SetupBatch::kMax];
    TetRec* out[raster::SetupBatch::kMax];
    auto flush = [&] {
      if (!B.n) return;
      for (int l = B.n; l < raster::SetupBatch::kMax; ++l)  // pad with the first
        for (int k = 0; k < 4; ++k)
          B.x[k][l] = B.x[k][0], B.y[k][l] = B.y[k][0], B.z[k][l] = B.z[k][0], B.s[k][l] = B.s[k][0];
      batch_setup(B, width, height, out);
      for (int l = 0; l < B.n; ++l) finish_record(idx[l], true, kernel, R, cls);
      B.n = 0;
    };
    for (size_t i = b; i < e; ++i) {
      const auto& q = tets[size_t(seq[i])];
      if (!visible(q)) {
        finish_record(i, false, kernel, R, cls);
        continue;
      }
      const int l = B.n++;
      for (int k = 0; k < 4; ++k) {
        const size_t v = size_t(q[size_t(k)]);
        const Vec3& P = F.sp[v];
        B.x[k][l] = P.x, B.y[k][l] = P.y, B.z[k][l] = P.z, B.s[k][l] = F.su[v];
      }
      idx[l] = i, out[l] = &R.rec[i];
      if (B.n == raster::SetupBatch::kMax) flush();
    }
    flush();
  });
  for (size_t w = 0; w < size_t(pool.size()); ++w) R.cls[0] += cls_count[2 * w], R.cls[1] += cls_count[2 * w + 1];
}

// fn(tile) for every tile of record i's packed range.
template <typename Fn>
void for_tiles(const std::vector<int32_t>& tile_of, size_t i, int ntx, Fn&& fn) {
  const int xa = tile_of[2 * i] & 0xffff, xb = tile_of[2 * i] >> 16;
  const int ya = tile_of[2 * i + 1] & 0xffff, yb = tile_of[2 * i + 1] >> 16;
  for (int y = ya; y <= yb; ++y)
    for (int x = xa; x <= xb; ++x) fn(size_t(y) * size_t(ntx) + size_t(x));
}

// The sequence is cut in one chunk per thread; each counts its tiles, and fills its
// part of every tile's list after the chunks before.
void bin_tiles(const Records& R, size_t n, int width, int height, ThreadPool& pool, TileLists& TL) {
  TL.behind_camera = 0;
  TL.ntx = (width + kTile - 1) / kTile, TL.nty = (height + kTile - 1) / kTile;
  const size_t ntiles = size_t(TL.ntx) * size_t(TL.nty);
  const size_t nchunk = size_t(pool.size());
  const size_t clen = (n + nchunk - 1) / nchunk;
  const auto& tile_of = R.tile_of;
  auto& ccount = TL.ccount;
  ccount.resize(nchunk);
  for (auto& c : ccount) c.assign(ntiles, 0);
  std::vector<int64_t> cbehind(nchunk, 0);
  pool.parallel_for(nchunk, 1, [&](size_t b, size_t e, int) {
    for (size_t ch = b; ch < e; ++ch) {
      auto& cnt = ccount[ch];
      for (size_t i = ch * clen; i < std::min(n, (ch + 1) * clen); ++i) {
        if (tile_of[2 * i] < 0) {
          if (tile_of[2 * i + 1] == -2) ++cbehind[ch];
          continue;
        }
        for_tiles(tile_of, i, TL.ntx, [&](size_t t) { ++cnt[t]; });
      }
    }
  });
  TL.tstart.assign(ntiles + 1, 0);
  for (size_t k = 0; k < ntiles; ++k) {
    int64_t sum = 0;
    for (size_t ch = 0; ch < nchunk; ++ch) sum += ccount[ch][k];
    TL.tstart[k + 1] = TL.tstart[k] + sum;
  }
  for (size_t ch = 0; ch < nchunk; ++ch) TL.behind_camera += cbehind[ch];
  TL.tlist.resize(size_t(TL.tstart[ntiles]));
  for (size_t k = 0; k < ntiles; ++k) {  // ccount becomes each chunk's fill position
    int64_t pos = TL.tstart[k];
    for (size_t ch = 0; ch < nchunk; ++ch) {
      const int64_t c = ccount[ch][k];
      ccount[ch][k] = pos;
      pos += c;
    }
  }
  pool.parallel_for(nchunk, 1, [&](size_t b, size_t e, int) {
    for (size_t ch = b; ch < e; ++ch) {
      auto& fill = ccount[ch];
      for (size_t i = ch * clen; i < std::min(n, (ch + 1) * clen); ++i)
        if (tile_of[2 * i] >= 0)
          for_tiles(tile_of, i, TL.ntx, [&](size_t t) { TL.tlist[size_t(fill[t]++)] = int32_t(i); });
    }
  });
}

// Scan conversion, tile by tile; each tile draws its tetrahedra in global order.
// Returns the fragments.
int64_t raster_tiles(const Mesh& m, const ScreenSpace& ss, const Tables& T, const std::vector<int32_t>& seq,
                     const FramePoints& F, const Records& R, const TileLists& TL, MeshKernel kernel, ThreadPool& pool,
                     float* rgba) {
  const int width = int(ss.width), height = int(ss.height);
  const raster::Tabs tabs = T.tabs();
  const auto& tets = m.tets();
  const raster::DrawFn simd = kernel.kind == MeshKernel::Simd ? kernel.simd->draw : nullptr;
  std::vector<int64_t> frag(size_t(pool.size()), 0);
  pool.parallel_for(TL.tstart.size() - 1, 1, [&](size_t b, size_t e, int w) {
    std::vector<float> buf(size_t(kTile) * kRow * 4),
        rk(size_t(kTile) * kTile + raster::kRun, 1.0f);  // + kRun: a run from any column
    for (size_t tile = b; tile < e; ++tile) {
      std::fill(buf.begin(), buf.end(), 0.0f);
      const int tx = int(tile % size_t(TL.ntx)), ty = int(tile / size_t(TL.ntx));
      TileCtx C{ss,
                T,
                tx * kTile,
                ty * kTile,
                std::min(width, (tx + 1) * kTile),
                std::min(height, (ty + 1) * kTile),
                buf.data(),
                rk.data()};
      if (ss.perspective)
        for (int y = C.y0; y < C.y1; ++y)
          for (int x = C.x0; x < C.x1; ++x)
            rk[size_t(y - C.y0) * kTile + size_t(x - C.x0)] = float(ss.ray_factor(x + 0.5, y + 0.5));
      const raster::Tile RT{C.x0, C.y0, C.x1, C.y1, C.buf, C.ray_k, float(ss.k)};
      for (int64_t k = TL.tstart[tile]; k < TL.tstart[tile + 1]; ++k) {
        const size_t i = size_t(TL.tlist[size_t(k)]);
        const TetRec& r = R.rec[i];
        if (r.kind == raster::kFloat) {
          C.fragments += simd ? simd(RT, tabs, r, ss.perspective, T.constant_tau) : raster::draw_float(C, r);
          continue;
        }
        Vec3 p[4];
        double s[4];
        F.tet(tets[size_t(seq[i])], p, s);
        raster::draw_exact(C, p, s);
      }
      frag[size_t(w)] += C.fragments;
      for (int y = C.y0; y < C.y1; ++y)
        std::copy(buf.begin() + size_t(y - C.y0) * kRow * 4,
                  buf.begin() + (size_t(y - C.y0) * kRow + (C.x1 - C.x0)) * 4, rgba + (size_t(y) * width + C.x0) * 4);
    }
  });
  int64_t total = 0;
  for (int64_t f : frag) total += f;
  return total;
}

}  // namespace

namespace {

// One frame into rgba, with the frame's buffers R (kept by the mesh); order: internal ids
// (order_checked: by Mesh::to_internal).
void render_frame(const Mesh& m, const Camera& camera, int width, int height, const TransferFunction& tf,
                  const std::vector<int64_t>& order, bool order_checked, ThreadPool& pool, float* rgba,
                  MeshRenderStats& st, Records& R) {
  const auto t_start = Clock::now();
  if (width <= 0 || height <= 0) throw std::invalid_argument("width and height must be positive");
  if (width > 32767 || height > 32767)  // TetRec keeps pixel bounds in int16
    throw std::invalid_argument("width and height must be at most 32767");
  tf.validate();
  const ScreenSpace ss(camera, width, height);
  auto t = Clock::now();
  FramePoints& F = R.points;
  frame_points(m, ss, tf, pool, F);
  st.ms_transform = ms_since(t);

  t = Clock::now();
  st.tets = int64_t(m.tets().size());
  drawing_sequence(m, order, F.sp, pool, order_checked, R.seq, R.at);
  const std::vector<int32_t>& seq = R.seq;
  const MeshKernel kernel = mesh_kernel();
  R.reset(seq.size());
  setup_records(m, seq, F, width, height, kernel, pool, R);
  st.class1 = R.cls[0], st.class2 = R.cls[1];
  st.ms_setup = ms_since(t);

  t = Clock::now();
  TileLists& TL = R.tiles;
  bin_tiles(R, seq.size(), width, height, pool, TL);
  st.tets_behind_camera = TL.behind_camera;
  st.ms_bin = ms_since(t);

  t = Clock::now();
  const Tables T(tf, m.max_tet_edge());
  st.constant_tau = T.constant_tau;
  st.fragments = raster_tiles(m, ss, T, seq, F, R, TL, kernel, pool, rgba);
  st.tets_drawn = int64_t(TL.tlist.size());
  st.ms_raster = ms_since(t);
  st.ms_total = ms_since(t_start);
}

}  // namespace

void render_mesh(const Mesh& m, const Camera& camera, int width, int height, const TransferFunction& tf,
                 const std::vector<int64_t>& order, ThreadPool& pool, float* rgba, MeshRenderStats& st) {
  st = MeshRenderStats{};
  const std::shared_ptr<Records> kept = m.borrow_render_scratch();
  const auto t = Clock::now();
  m.to_internal(order, kept->internal);
  const double ms_map = ms_since(t);
  render_frame(m, camera, width, height, tf, kept->internal, true, pool, rgba, st, *kept);
  st.ms_setup += ms_map, st.ms_total += ms_map;
  m.give_back_render_scratch(kept);
}

void render_mesh_internal(const Mesh& m, const Camera& camera, int width, int height, const TransferFunction& tf,
                          const std::vector<int64_t>& order, ThreadPool& pool, float* rgba, MeshRenderStats& st) {
  st = MeshRenderStats{};
  const std::shared_ptr<Records> kept = m.borrow_render_scratch();
  render_frame(m, camera, width, height, tf, order, false, pool, rgba, st, *kept);
  m.give_back_render_scratch(kept);
}

}  // namespace cube3::mesh
