// The fast engine's SIMD ray march, written once over Highway and compiled for every
// instruction set by raycast_simd.cpp (AVX2, AVX-512, NEON). The rays of an image tile
// march together, one lane each, every lane with its own sample index k, so a lane's samples
// are exactly those of the scalar kernel (t0 + k dt): queue and refill, brick and
// coarse-brick skipping, the MIP / MinIP pre-march, clip planes, early termination and the
// pixel write are here; the per-mode pieces are fast/modes-inl.h, the per-ISA reads
// fast/simd_reads-inl.h. Sort-last brick frames (Frame::bounded, Packet<..., BR = true>) march
// the same way, with the scalar kernel's brick rules: positions in the grid of Frame::ref,
// ownership, k cut to the brick's box, double sums (docs/scaling.md, "Rendering a brick").
#if defined(CUBE3_FAST_MARCH_INL_H_) == defined(HWY_TARGET_TOGGLE)
#ifdef CUBE3_FAST_MARCH_INL_H_
#undef CUBE3_FAST_MARCH_INL_H_
#else
#define CUBE3_FAST_MARCH_INL_H_
#endif

#include "fast/frame.hpp"
#include "fast/modes-inl.h"
#include "fast/simd_reads-inl.h"
#include "hwy/cache_control.h"
#include "hwy/highway.h"

HWY_BEFORE_NAMESPACE();
namespace cube3::fast::HWY_NAMESPACE {
#if CUBE3_SIMD_TARGET

constexpr int kPrefetch = 8;  // samples ahead

// BR: a sort-last brick frame (Frame::bounded). Positions g = g0 + k dg in the grid of f.ref
// (the lattice origin: the same floats in every brick), this volume's voxels at g - goff (exact
// for the samples it owns); a sample counts when rlo <= g < rhi; a ray's k runs over the
// lattice's samples inside this volume's box (one step of margin); colour and opacity sum in
// double (ModeOps::accumulate_brick); MIP / MinIP may write the extremum u* (ModeOps::write).
template <class T, Mode MODE, bool SHADE, bool BR>
struct Packet {
  const Frame& f;
  Loader<T> ld;
  explicit Packet(const Frame& fr) : f(fr), ld(fr) {}

  static constexpr int kMaxRays = 16 * 16;

  // A tile's rays that meet the box: first position, step, first and last sample index, pixel.
  struct Queue {
    HWY_ALIGN float g0[3][kMaxRays], dg[3][kMaxRays];
    HWY_ALIGN int k[kMaxRays], pix[kMaxRays], k0[BR ? kMaxRays : 1];  // k0: brick frames (else 0)
    int n = 0;
  };

  // Queues the ray of pixel (r, c) from its origin o, direction d and box entry / exit t0, t1
  // (t0 >= 0, t1 >= t0): CameraRays' and the conventions' formulas in double. Brick frames:
  // s0, s1 are its entry into and exit from this volume's own box, which cut its k range as
  // the scalar kernel's brick rays.
  void enqueue(int r, int c, const double* o, const double* d, double t0, double t1, double s0, double s1,
               Queue& q) const {
    const double kf = __builtin_floor((t1 - t0) / f.dt + 1e-9);
    int k0 = 0, k1 = int(kf < 1e9 ? kf : 1e9);
    if constexpr (BR) {
      const double a = __builtin_floor((s0 - t0) / f.dt) - 1, b = __builtin_ceil((s1 - t0) / f.dt) + 1;
      k0 = a > 0 ? int(a < 1e9 ? a : 1e9) : 0;
      k1 = b < double(k1) ? int(b) : k1;
      if (k0 > k1) return;
    }
    const int n = q.n++;
    q.k[n] = k1;
    if constexpr (BR) q.k0[n] = k0;  // else 0
    q.pix[n] = r * f.width + c;
    for (int a = 0; a < 3; ++a) {
      q.g0[a][n] = float((o[a] + t0 * d[a] - f.ref[a]) * f.inv_spacing[a]);  // f.ref = f.origin unless BR
      q.dg[a][n] = float(d[a] * f.dt * f.inv_spacing[a]);
    }
  }

  // Entry and exit of the rays o + t d (double lanes) into the box [lo, hi] (intersect_box's
  // arithmetic); `odd` gets the lanes it cannot decide: a direction parallel to a face, or a
  // gap within about the face tolerance (near misses), which the scalar set-up decides.
  template <class VD>
  static void slab(const VD (&o)[3], const VD (&d)[3], const Vec3& lo, const Vec3& hi, VD& t0, VD& t1, uint64_t& odd) {
    const hn::DFromV<VD> dd;
    t0 = hn::Set(dd, -__builtin_inf()), t1 = hn::Set(dd, __builtin_inf());
    for (int a = 0; a < 3; ++a) {
      odd |= bits(dd, hn::Eq(d[a], hn::Zero(dd)));
      const VD ta = hn::Div(hn::Sub(hn::Set(dd, lo[a]), o[a]), d[a]);
      const VD tb = hn::Div(hn::Sub(hn::Set(dd, hi[a]), o[a]), d[a]);
      t0 = hn::Max(t0, hn::Min(ta, tb));
      t1 = hn::Min(t1, hn::Max(ta, tb));
    }
    const VD gap = hn::Sub(t0, t1);
    const VD lim = hn::Mul(hn::Set(dd, 1e-5), hn::Add(hn::Set(dd, 1.0), hn::Abs(t0)));
    odd |= bits(dd, hn::And(hn::Gt(gap, hn::Zero(dd)), hn::Le(gap, lim)));
  }

  // Set-up of the rays of row r from column c (up to c1), as many as the target has double
  // lanes, in double precision: CameraRays' and intersect_box's arithmetic lane by lane (a
  // sheared volume's rays mapped into its grid frame in between, Frame::sheared). Rays
  // parallel to a face or within the face tolerance of missing the box take the scalar set-up,
  // which applies the tolerance. Frog 512^2 composite: the scalar set-up alone was 16% of the time.
  template <class Scalar>
  int enqueue_lanes(int r, int c, int c1, Queue& q, Scalar& scalar) const {
    const hn::ScalableTag<double> dd;
    using VD = hn::Vec<decltype(dd)>;
    const int nl = int(hn::Lanes(dd));
    auto set = [&](double x) { return hn::Set(dd, x); };
    const uint64_t valid = (uint64_t(2) << ((c1 - c < nl ? c1 - c : nl) - 1)) - 1;
    const VD col = hn::Add(set(double(c)), hn::Iota(dd, 0.0));
    const double sy = 1.0 - 2.0 * (double(r) + 0.5) / double(f.height);
    const VD sx = hn::Mul(hn::Sub(hn::Div(hn::Mul(set(2.0), hn::Add(col, set(0.5))), set(double(f.width))), set(1.0)),
                          set(f.aspect));
    VD o[3], d[3];
    if (f.parallel) {
      const VD ssx = hn::Mul(set(f.parallel_scale), sx);
      const double ssy = f.parallel_scale * sy;
      for (int a = 0; a < 3; ++a) {
        o[a] = hn::Add(hn::Add(set(f.cam_pos[a]), hn::Mul(ssx, set(f.cam_r[a]))), set(ssy * f.cam_u[a]));
        d[a] = set(f.cam_d[a]);
      }
    } else {
      const VD tsx = hn::Mul(set(f.tan_half), sx);
      const double tsy = f.tan_half * sy;
      for (int a = 0; a < 3; ++a) {
        o[a] = set(f.cam_pos[a]);
        d[a] = hn::Add(hn::Add(set(f.cam_d[a]), hn::Mul(tsx, set(f.cam_r[a]))), set(tsy * f.cam_u[a]));
      }
      const VD nn = hn::Sqrt(hn::Add(hn::Add(hn::Mul(d[0], d[0]), hn::Mul(d[1], d[1])), hn::Mul(d[2], d[2])));
      const VD inv = hn::Div(set(1.0), nn);
      for (int a = 0; a < 3; ++a) d[a] = hn::Mul(inv, d[a]);
    }
    if (f.sheared) {  // into the grid frame: (U o, U d), t still the world distance
      const auto& U = f.unshear.m;
      auto map = [&](VD(&v)[3]) {
        VD m[3];
        for (int a = 0; a < 3; ++a)
          m[a] = hn::Add(hn::Add(hn::Mul(set(U[3 * a]), v[0]), hn::Mul(set(U[3 * a + 1]), v[1])),
                         hn::Mul(set(U[3 * a + 2]), v[2]));
        for (int a = 0; a < 3; ++a) v[a] = m[a];
      };
      map(o), map(d);
    }
    VD t0, t1, s0 = set(0.0), s1 = set(0.0);
    uint64_t odd = 0;
    slab(o, d, f.box_lo, f.box_hi, t0, t1, odd);
    t0 = hn::Max(t0, hn::Zero(dd));
    uint64_t hit = bits(dd, hn::Ge(t1, t0));
    if constexpr (BR) {  // and this volume's own box
      slab(o, d, f.vol_lo, f.vol_hi, s0, s1, odd);
      hit &= bits(dd, hn::Ge(s1, s0));
    }
    odd &= valid;
    hit &= valid & ~odd;
    if (hit) {
      HWY_ALIGN double so[3][kMaxLanes / 2], sd[3][kMaxLanes / 2], st0[kMaxLanes / 2], st1[kMaxLanes / 2],
          ss0[kMaxLanes / 2], ss1[kMaxLanes / 2];
      for (int a = 0; a < 3; ++a) hn::Store(o[a], dd, so[a]), hn::Store(d[a], dd, sd[a]);
      hn::Store(t0, dd, st0), hn::Store(t1, dd, st1), hn::Store(s0, dd, ss0), hn::Store(s1, dd, ss1);
      for (uint64_t m = hit; m; m &= m - 1) {
        const int l = __builtin_ctzll(m);
        const double ol[3] = {so[0][l], so[1][l], so[2][l]}, dl[3] = {sd[0][l], sd[1][l], sd[2][l]};
        enqueue(r, c + l, ol, dl, st0[l], st1[l], ss0[l], ss1[l], q);
      }
    }
    for (uint64_t m = odd; m; m &= m - 1) scalar(r, c + __builtin_ctzll(m));
    return nl;
  }

  double tile(int r0, int r1, int c0, int c1, float* rgba) const {
    const D d;
    const DI di;
    const size_t N = hn::Lanes(d);
    // The tile's rays that meet the box, as a queue.
    Queue q;
    // The scalar set-up of one ray (conventions' box test with its face tolerance).
    auto enqueue_scalar = [&](int r, int c) {
      Ray ray = f.rays->ray(double(r), double(c));
      if (f.sheared) ray = {f.unshear * ray.origin, f.unshear * ray.dir};  // into the grid frame
      double t0, t1, s0 = 0, s1 = 0;
      if (!intersect_box(ray, f.box_lo, f.box_hi, t0, t1, f.tol)) return;
      t0 = t0 > 0.0 ? t0 : 0.0;
      if (t1 < t0) return;
      if (BR && !intersect_box(ray, f.vol_lo, f.vol_hi, s0, s1, f.tol)) return;
      const double o[3] = {ray.origin.x, ray.origin.y, ray.origin.z}, dr[3] = {ray.dir.x, ray.dir.y, ray.dir.z};
      enqueue(r, c, o, dr, t0, t1, s0, s1, q);
    };
    for (int r = r0; r < r1; ++r) {
      __builtin_memset(rgba + (size_t(r) * f.width + c0) * 4, 0, sizeof(float) * 4 * size_t(c1 - c0));
      for (int c = c0; c < c1;) c += enqueue_lanes(r, c, c1, q, enqueue_scalar);
    }
    const int n = q.n;

    const V zero = hn::Zero(d), inf = hn::Set(d, __builtin_inff());
    const VI izero = hn::Zero(di), ione = hn::Set(di, 1);
    V GMAX[3];
    VI CMAX[3];
    for (int a = 0; a < 3; ++a) GMAX[a] = hn::Set(d, f.gmax[a]), CMAX[a] = hn::Set(di, f.cmax[a]);
    const VI nbx = hn::Set(di, f.nb[0]), nby = hn::Set(di, f.nb[1]), ncbx = hn::Set(di, f.ncb[0]),
             ncby = hn::Set(di, f.ncb[1]);
    const VI py = hn::Set(di, int(f.pitch[1])), pz = hn::Set(di, int(f.pitch[2]));
    V GOFF[3], RLO[3], RHI[3];  // brick frames
    for (int a = 0; a < 3; ++a)
      GOFF[a] = hn::Set(d, f.goff[a]), RLO[a] = hn::Set(d, f.rlo[a]), RHI[a] = hn::Set(d, f.rhi[a]);
    const bool has_clip = !f.clip.empty();
    constexpr bool extrema = ModeOps<MODE>::kExtremum;
    const bool check_bricks = f.any_skip || extrema;
    // MIP / MinIP with Frame::premarch: each ray is marched twice, first every premarch-th
    // sample (a subset of the ray's samples), then every sample starting from the extremum of
    // the first march, so that the second skips from the start the bricks that cannot beat it.
    // The extremum over all the samples is the same (max and min do not depend on the order).
    const int stride = extrema ? f.premarch : 1;
    const int fine0 = stride > 1 ? 0 : -1;  // lanes start in the fine march (all ones) or not
    // Adaptive step (Frame::smooth; composite whole frames): a lane that was in a smooth (dilated)
    // brick a pass earlier (shaded: a flat one), with k + 1 on the ray and not clipped, takes one
    // sample at k + 1/2 with the opacity of two steps, 1 - (1 - a)^2 = a (2 - a), and goes on at
    // k + 2. Frame::double_all (every brick smooth, none skipped, no clip plane): every lane does
    // so wherever k + 1 is on its ray, with no table read.
    constexpr bool kAdapt = MODE == Mode::Composite && !BR;
    const bool double_all = kAdapt && f.double_all;
    const bool adapt = kAdapt && f.adaptive;
    const VI smooth_bit = hn::Set(di, SHADE ? 2 : 1);
    // Shading reads whole x-rows (Loader::quad) where the loader has them and nx >= 4.
    const bool use_quad = SHADE && Loader<T>::kQuad && f.n[0] >= 4;
    const ModeOps<MODE> ops(f);
    // Ended rays are written and their lanes refilled once half the lanes are free: fewer,
    // more predictable branches for a few idle lanes (AVX-512, dense 512^3: about 5% less
    // time than refilling at 1).
    const int refill = int(N + 1) / 2;
    const uint64_t all = N >= 64 ? ~uint64_t(0) : (uint64_t(1) << N) - 1;

    // Lane state, in memory for the refill (scalar, per lane) and in registers for the march.
    HWY_ALIGN float s_g0[3][kMaxLanes], s_dg[3][kMaxLanes], s_idg[3][kMaxLanes], s_c[3][kMaxLanes], s_a[kMaxLanes],
        s_best[kMaxLanes];
    HWY_ALIGN int32_t s_k[kMaxLanes], s_kk[kMaxLanes], s_pix[kMaxLanes], s_any[kMaxLanes], s_fine[kMaxLanes],
        s_k0[BR ? kMaxLanes : 1], s_nxt[kMaxLanes];
    constexpr bool wide = BR && !extrema;
    HWY_ALIGN double s_cw[3][wide ? kMaxLanes : 1], s_aw[wide ? kMaxLanes : 1];  // brick frames' sums (Acc::CW, AW)
    const size_t NW = hn::Lanes(DD());
    for (size_t l = 0; l < N; ++l) {
      for (int a = 0; a < 3; ++a) s_g0[a][l] = 0.f, s_dg[a][l] = 1.f, s_idg[a][l] = 1.f, s_c[a][l] = 0.f;
      s_a[l] = 0.f, s_best[l] = ops.best0, s_k[l] = -1, s_kk[l] = 0, s_pix[l] = 0, s_any[l] = 0, s_fine[l] = fine0;
      s_nxt[l] = 0;
      if constexpr (BR) s_k0[l] = 0;
      if constexpr (wide) {
        for (int a = 0; a < 3; ++a) s_cw[a][l] = 0.0;
        s_aw[l] = 0.0;
      }
    }
    V G0[3], DG[3], IDG[3];
    VI K, k, fine, NXT;  // NXT: the lane may take a double step next (adaptive step, per lane)
    Acc acc;
    auto load = [&] {
      for (int a = 0; a < 3; ++a) {
        G0[a] = hn::Load(d, s_g0[a]), DG[a] = hn::Load(d, s_dg[a]), IDG[a] = hn::Load(d, s_idg[a]);
        acc.C[a] = hn::Load(d, s_c[a]);
      }
      acc.A = hn::Load(d, s_a), acc.best = hn::Load(d, s_best);
      acc.any = hn::MaskFromVec(hn::Load(di, s_any));
      if constexpr (wide) {
        for (int h = 0; h < 2; ++h) {
          for (int a = 0; a < 3; ++a) acc.CW[h][a] = hn::Load(DD(), s_cw[a] + h * NW);
          acc.AW[h] = hn::Load(DD(), s_aw + h * NW);
        }
      }
      K = hn::Load(di, s_k), k = hn::Load(di, s_kk), fine = hn::Load(di, s_fine), NXT = hn::Load(di, s_nxt);
    };
    auto store = [&] {
      for (int a = 0; a < 3; ++a) {
        hn::Store(G0[a], d, s_g0[a]), hn::Store(DG[a], d, s_dg[a]), hn::Store(IDG[a], d, s_idg[a]);
        hn::Store(acc.C[a], d, s_c[a]);
      }
      hn::Store(acc.A, d, s_a), hn::Store(acc.best, d, s_best);
      hn::Store(hn::VecFromMask(di, acc.any), di, s_any);
      if constexpr (wide) {
        for (int h = 0; h < 2; ++h) {
          for (int a = 0; a < 3; ++a) hn::Store(acc.CW[h][a], DD(), s_cw[a] + h * NW);
          hn::Store(acc.AW[h], DD(), s_aw + h * NW);
        }
      }
      hn::Store(K, di, s_k), hn::Store(k, di, s_kk), hn::Store(fine, di, s_fine), hn::Store(NXT, di, s_nxt);
    };
    // Writes the pixels of the lanes in `done` (state in memory).
    auto write = [&](uint64_t done) {
      for (uint64_t m = done; m; m &= m - 1) {
        const int l = __builtin_ctzll(m);
        if constexpr (wide) {  // min(x, 1) in double, then to float, is min(float(x), 1)
          const float c[3] = {float(s_cw[0][l]), float(s_cw[1][l]), float(s_cw[2][l])};
          ops.write(rgba + size_t(s_pix[l]) * 4, c, float(s_aw[l]), s_best[l], s_any[l] != 0);
        } else {
          const float c[3] = {s_c[0][l], s_c[1][l], s_c[2][l]};
          ops.write(rgba + size_t(s_pix[l]) * 4, c, s_a[l], s_best[l], s_any[l] != 0);
        }
      }
    };
    load();
    M live = hn::FirstN(di, 0);
    uint64_t pending = 0;  // lanes whose ray ended and whose pixel is not written yet
    int next = 0;
    int64_t ns = 0;
    for (unsigned pass = 0;; ++pass) {
      const uint64_t free = ~bits(live) & all;
      if (next < n && __builtin_popcountll(free) >= refill) {
        store();
        write(pending);
        pending = 0;
        for (uint64_t m = free; m; m &= m - 1) {
          const int l = __builtin_ctzll(m);
          if (next >= n) {  // nothing left to queue: the lane stays dead
            s_k[l] = -1, s_kk[l] = 0;
            continue;
          }
          for (int a = 0; a < 3; ++a) {
            s_g0[a][l] = q.g0[a][next], s_dg[a][l] = q.dg[a][next], s_c[a][l] = 0.f;
            const float ad = s_dg[a][l] < 0 ? -s_dg[a][l] : s_dg[a][l];
            s_idg[a][l] = 1.f / ad;
          }
          s_k[l] = q.k[next], s_kk[l] = 0, s_pix[l] = q.pix[next];
          if constexpr (BR) s_kk[l] = s_k0[l] = q.k0[next];
          s_a[l] = 0.f, s_best[l] = ops.best0, s_any[l] = 0, s_fine[l] = fine0, s_nxt[l] = 0;
          if constexpr (wide) {
            for (int a = 0; a < 3; ++a) s_cw[a][l] = 0.0;
            s_aw[l] = 0.0;
          }
          ++next;
        }
        load();
        live = hn::Gt(hn::Add(K, ione), k);  // k <= K
      }
      if (hn::AllFalse(di, live)) {
        store();
        write(pending);
        break;
      }
      // Sample k of each lane: unclamped grid point gu (brick frames: in f.ref's grid), clamped g
      // (in this volume's grid), cell ii, fractions fr.
      auto position = [&](V kf, V (&gu)[3], V (&g)[3], VI(&ii)[3], V (&fr)[3]) CUBE3_INLINE {
        for (int a = 0; a < 3; ++a) {
          gu[a] = hn::MulAdd(kf, DG[a], G0[a]);
          g[a] = hn::Min(hn::Max(BR ? hn::Sub(gu[a], GOFF[a]) : gu[a], zero), GMAX[a]);
          ii[a] = hn::Min(to_int(g[a]), CMAX[a]);
          fr[a] = hn::Sub(g[a], hn::ConvertTo(d, ii[a]));
        }
      };
      auto cell = [&](const VI(&ii)[3]) CUBE3_INLINE {  // element offset of the cell's first voxel
        return hn::Add(hn::Add(ii[0], hn::Mul(ii[1], py)), hn::Mul(ii[2], pz));
      };
      const V kf = hn::ConvertTo(d, k);
      V gu[3], g[3], fr[3];
      VI ii[3];
      M sk = hn::FirstN(di, 0);
      // Where no brick test comes before the sample and no plane clips (dense volumes; always with
      // Frame::double_all), whether a lane takes a double step is known before its position: the
      // pair's midpoint is then the only position it computes.
      const bool early = kAdapt && (double_all || adapt) && !check_bricks && !has_clip;
      M twice = hn::FirstN(di, 0);
      if (early) {
        twice = hn::And(live, hn::Gt(K, k));  // k + 1 <= K
        if (!double_all) twice = hn::And(twice, hn::MaskFromVec(NXT));
        position(hn::Add(kf, hn::IfThenElseZero(hn::RebindMask(d, twice), hn::Set(d, 0.5f))), gu, g, ii, fr);
      } else {
        position(kf, gu, g, ii, fr);
      }
      // Lanes in a skippable brick leave it (or its coarse brick) this pass. Testing again
      // where they land within the same pass, so that more lanes sample together, measured
      // no faster (dense 512^3 MIP; only 12% of the lane-passes are skips there).
      // The index of each lane's (coarse) brick, cells shifted by SH, in a grid of nx x ny x ... of them.
      auto brick_of = [&]<int SH>(VI nx, VI ny) CUBE3_INLINE {
        return hn::Add(hn::Mul(hn::Add(hn::Mul(hn::ShiftRight<SH>(ii[2]), ny), hn::ShiftRight<SH>(ii[1])), nx),
                       hn::ShiftRight<SH>(ii[0]));
      };
      if (check_bricks) {
        HWY_ALIGN int32_t bi[kMaxLanes];
        put(bi, brick_of.template operator()<kBrickShift>(nbx, nby));
        sk = hn::And(live, ops.skippable(bi, acc, false));
        if (!hn::AllFalse(di, sk)) {
          // Lanes whose coarse brick is skipped too leave the coarse brick.
          constexpr int cs = kBrickShift + kCoarseShift;
          put(bi, brick_of.template operator()<cs>(ncbx, ncby));
          const M sk2 = hn::And(sk, ops.skippable(bi, acc, true));
          const VI cmask = hn::IfThenElse(sk2, hn::Set(di, -(1 << cs)), hn::Set(di, -kBrick));
          const V size = hn::IfThenElse(hn::RebindMask(d, sk2), hn::Set(d, float(1 << cs)), hn::Set(d, float(kBrick)));
          // Steps to the first sample outside the (coarse) brick (as the scalar kernel's exit_steps).
          V s = inf;
          for (int a = 0; a < 3; ++a) {
            const V b0 = hn::ConvertTo(d, hn::And(ii[a], cmask));
            const V up = hn::Mul(hn::Sub(hn::Add(b0, size), g[a]), IDG[a]);
            const V dn = hn::Mul(hn::Sub(g[a], b0), IDG[a]);
            s = hn::IfThenElse(hn::Gt(DG[a], zero), hn::Min(s, up), s);
            s = hn::IfThenElse(hn::Lt(DG[a], zero), hn::Min(s, dn), s);
          }
          s = hn::Sub(hn::Min(s, hn::Set(d, 1e9f)), hn::Set(d, 1e-3f));
          const VI st = hn::Add(to_int(hn::Floor(s)), ione);
          k = hn::Add(k, hn::IfThenElseZero(sk, hn::Max(st, ione)));
          // With a pre-march (dense volumes), prefetch the cells the skipping lanes land in (dense
          // 512^3 MIP: 3-5% less time; sparse volumes, whose skips land in empty space: 6-10% more).
          if (stride > 1) {
            V gl[3], gc[3], fl[3];
            VI il[3];
            position(hn::ConvertTo(d, k), gl, gc, il, fl);
            HWY_ALIGN int32_t idx[kMaxLanes];
            put(idx, cell(il));
            const T* vd = static_cast<const T*>(f.data);
            for (uint64_t m = bits(sk); m; m &= m - 1) {
              const T* q = vd + idx[__builtin_ctzll(m)];
              hwy::Prefetch(q), hwy::Prefetch(q + f.stride[1]), hwy::Prefetch(q + f.stride[2]);
              hwy::Prefetch(q + f.stride[1] + f.stride[2]);
            }
          }
        }
      }
      // One sample per lane per pass: on Zen 3 the march is bound by the uop count, not by
      // latency (two samples per pass measured 7% slower with AVX2).
      const M s0 = hn::AndNot(sk, live);
      k = hn::Add(k, hn::IfThenElseZero(s0, hn::IfThenElse(hn::MaskFromVec(fine), ione, hn::Set(di, stride))));
      if (!hn::AllFalse(di, s0)) {
        // Prefetch the cell kPrefetch samples ahead, every lane (a dead lane's cell is valid
        // too): two of its four x-rows, the diagonal pair (y, z) and (y + 1, z + 1) on even
        // passes, (y + 1, z) and (y, z + 1) on odd ones. A ray moves about one cell per sample,
        // so the other two rows are those of the neighbouring cells, prefetched a pass before
        // or after (half the prefetches of all four rows, the same time per sample).
        const V ahead = hn::IfThenElse(hn::RebindMask(d, hn::MaskFromVec(fine)),
                                       hn::Set(d, float(double_all || adapt ? 2 * kPrefetch : kPrefetch)),
                                       hn::Set(d, float(kPrefetch * stride)));
        const V kp = hn::Min(hn::Add(kf, ahead), hn::ConvertTo(d, K));
        V gup[3], gp[3], frp[3];
        VI ip[3];
        position(kp, gup, gp, ip, frp);
        HWY_ALIGN int32_t idx[kMaxLanes];
        put(idx, cell(ip));
        const intptr_t oy = f.stride[1], oz = f.stride[2];
        const bool odd = pass & 1;
        // Element offsets of the rows, from the cell's first: the cell's two, then (shading)
        // half the gradient's: y - 1 and y + 2 (at z0 or z1), z - 1 and z + 2 (at y0 or y1).
        const intptr_t rows[6] = {odd ? oy : 0,        odd ? oz : oy + oz,
                                  odd ? oz - oy : -oy, odd ? 2 * oy : 2 * oy + oz,
                                  odd ? oy - oz : -oz, odd ? 2 * oz : oy + 2 * oz};
        constexpr int nr = SHADE ? 6 : 2;
        uintptr_t p[nr];  // as integers: a gradient row may lie outside the volume, which a prefetch ignores
        for (int r = 0; r < nr; ++r)
          p[r] = reinterpret_cast<uintptr_t>(f.data) + uintptr_t(rows[r] * intptr_t(sizeof(T)));
        for (size_t l = 0; l < N; ++l) {
          const uintptr_t o = uintptr_t(intptr_t(idx[l]) * intptr_t(sizeof(T)));
          for (int r = 0; r < nr; ++r) hwy::Prefetch(reinterpret_cast<const char*>(p[r] + o));
        }
      }
      auto clipped = [&](const V (&q)[3], M m) CUBE3_INLINE {
        for (const auto& cp : f.clip) {
          const V dv =
              hn::MulAdd(q[0], hn::Set(d, float(cp.normal.x)),
                         hn::MulAdd(q[1], hn::Set(d, float(cp.normal.y)),
                                    hn::MulAdd(q[2], hn::Set(d, float(cp.normal.z)), hn::Set(d, float(cp.origin.x)))));
          m = hn::And(m, hn::RebindMask(di, hn::Ge(dv, zero)));
        }
        return m;
      };
      // One sample at (cell ii, fractions fr) for the lanes in `sample` (those in `twice` with the
      // opacity of two steps); returns the lanes it ended.
      auto process = [&](M sample, M twice) CUBE3_INLINE -> M {
        ns += int64_t(hn::CountTrue(di, sample));
        const VI base = cell(ii);
        Cell<SHADE> cl;
        if (use_quad) {
          const M first = hn::Eq(ii[0], izero), last = hn::Eq(ii[0], CMAX[0]);
          VI q = hn::Sub(base, ione);
          q = hn::IfThenElse(first, base, q);
          q = hn::IfThenElse(last, hn::Sub(base, hn::Set(di, 2)), q);
          HWY_ALIGN int32_t bi[kMaxLanes];
          put(bi, q);
          ld.quads(f, bi, first, last, !hn::AllFalse(di, hn::Or(first, last)), cl);
        } else {
          HWY_ALIGN int32_t bi[kMaxLanes];
          put(bi, base);
          ld.pairs(f, bi, cl);
        }
        const V v = cl.trilinear(fr);
        const V u = hn::Min(hn::Max(hn::Mul(hn::Sub(v, hn::Set(d, f.lo)), hn::Set(d, f.inv)), zero), hn::Set(d, 1.f));
        if constexpr (extrema) {
          return ops.extremum(u, sample, acc);
        } else {
          typename ModeOps<MODE>::Class cls;
          const M am = ops.classify(u, sample, cls);
          if (hn::AllFalse(di, am)) return hn::FirstN(di, 0);
          if (kAdapt && (adapt || double_all))
            cls.alpha = hn::IfThenElse(hn::RebindMask(d, twice),
                                       hn::Mul(cls.alpha, hn::Sub(hn::Set(d, 2.f), cls.alpha)), cls.alpha);
          V rgb[3];
          ops.colour(cls, rgb);
          if constexpr (SHADE) Shader<T>(f, ld).shade(am, ii, fr, cl, use_quad, rgb);
          if constexpr (BR) return ops.accumulate_brick(am, cls.alpha, rgb, acc);
          return ops.accumulate(am, cls.alpha, rgb, acc);
        }
      };
      // Brick frames: only the samples this brick owns, rlo <= gu < rhi in f.ref's grid.
      auto owned = [&](const V (&q)[3], M m) CUBE3_INLINE {
        for (int a = 0; a < 3; ++a) m = hn::And(m, hn::And(ge(q[a], RLO[a]), hn::RebindMask(di, hn::Lt(q[a], RHI[a]))));
        return m;
      };
      const M mine = BR ? owned(gu, s0) : s0;
      const M sample0 = has_clip ? clipped(gu, mine) : mine;
      // Lane by lane: whether the lane's brick (dilated) lets it take a double step next pass. The
      // table is read a pass ahead, so that its read is not on the chain from one pass's k to the
      // next (the pair then lies within 3 steps of this sample).
      auto look_ahead = [&] CUBE3_INLINE {
        HWY_ALIGN int32_t bi[kMaxLanes];
        put(bi, brick_of.template operator()<kBrickShift>(nbx, nby));
        NXT = hn::VecFromMask(
            di, hn::AndNot(sk, hn::Not(hn::Eq(hn::And(words32<1>(f.smooth.data(), bi), smooth_bit), izero))));
      };
      if (kAdapt && early) {
        k = hn::Add(k, hn::IfThenElseZero(twice, ione));
        if (adapt) look_ahead();
      } else if (kAdapt && adapt) {
        // The pair k, k + 1 (k holds k + 1 now) where the last pass found the lane in a smooth
        // brick, k + 1 on the ray and not clipped.
        twice = hn::And(sample0, hn::And(hn::MaskFromVec(NXT), hn::Gt(hn::Add(K, ione), k)));
        if (has_clip && !hn::AllFalse(di, twice)) {
          const V kf1 = hn::Add(kf, hn::Set(d, 1.f));
          V gu1[3];
          for (int a = 0; a < 3; ++a) gu1[a] = hn::MulAdd(kf1, DG[a], G0[a]);
          twice = clipped(gu1, twice);
        }
        k = hn::Add(k, hn::IfThenElseZero(twice, ione));
        look_ahead();
      }
      if (kAdapt && !early && adapt && !hn::AllFalse(di, twice))  // the pair's midpoint
        position(hn::Add(kf, hn::IfThenElseZero(hn::RebindMask(d, twice), hn::Set(d, 0.5f))), gu, g, ii, fr);
      const M done = hn::AllFalse(di, sample0) ? hn::FirstN(di, 0) : process(sample0, twice);
      const M on = hn::Gt(hn::Add(K, ione), k);  // k <= K
      M restart = hn::FirstN(di, 0);
      if (extrema) {  // lanes at the end of their coarse march start the fine one
        restart = hn::AndNot(done, hn::AndNot(hn::MaskFromVec(fine), hn::AndNot(on, live)));
        if (!hn::AllFalse(di, restart)) {
          if constexpr (BR) k = hn::IfThenElse(restart, hn::Load(di, s_k0), k);  // the lane's first k
          else k = hn::IfThenZeroElse(restart, k);
          fine = hn::Or(fine, hn::VecFromMask(di, restart));
        }
      }
      const M still = hn::AndNot(done, hn::And(live, hn::Or(on, restart)));
      pending |= bits(hn::AndNot(still, live));
      live = still;
    }
    return double(ns);
  }
};

#endif  // CUBE3_SIMD_TARGET
}  // namespace cube3::fast::HWY_NAMESPACE
HWY_AFTER_NAMESPACE();

#endif  // CUBE3_FAST_MARCH_INL_H_
