// The per-mode pieces of the SIMD march (included once per Highway target): which bricks a
// lane may skip, classification by the (alpha, colour) table, Phong shading, how a sample
// enters the ray's accumulators and when the ray is done, and the pixel a lane writes.
// The same formulas as the scalar kernel (raycast_scalar.cpp), lane by lane.
#if defined(CUBE3_FAST_MODES_INL_H_) == defined(HWY_TARGET_TOGGLE)
#ifdef CUBE3_FAST_MODES_INL_H_
#undef CUBE3_FAST_MODES_INL_H_
#else
#define CUBE3_FAST_MODES_INL_H_
#endif

#include <cstdint>

#include "fast/frame.hpp"
#include "fast/simd_reads-inl.h"
#include "fast/voxels-inl.h"
#include "hwy/highway.h"

HWY_BEFORE_NAMESPACE();
namespace cube3::fast::HWY_NAMESPACE {
#if CUBE3_SIMD_TARGET

// Doubles, half as many lanes as D: lanes 0 .. N/2 - 1 of a float vector are its lower half.
using DH = hn::Half<D>;
using DD = hn::Rebind<double, DH>;
using VD = hn::Vec<DD>;
// Lanes 0 .. N/2 - 1 (h = 0) or N/2 .. N - 1 (h = 1) of v in double.
HWY_INLINE VD promote(V v, int h) {
  return h ? hn::PromoteTo(DD(), hn::UpperHalf(DH(), v)) : hn::PromoteTo(DD(), hn::LowerHalf(DH(), v));
}

// A packet's accumulators: premultiplied colour and opacity (composite, x-ray), or the
// extremum so far and whether the ray had a sample (MIP, MinIP). Brick frames (Frame::bounded)
// accumulate colour and opacity in double instead, CW / AW [half] (ModeOps::accumulate_brick).
struct Acc {
  HWY_INLINE Acc() {}  // compiled for the target (as Cell's)
  V C[3], A, best;
  M any;
  VD CW[2][3], AW[2];
};

HWY_INLINE M le(V a, V b) { return hn::RebindMask(DI(), hn::Le(a, b)); }
HWY_INLINE M ge(V a, V b) { return hn::RebindMask(DI(), hn::Ge(a, b)); }
HWY_INLINE M gt(V a, V b) { return hn::RebindMask(DI(), hn::Gt(a, b)); }

template <Mode MODE>
struct ModeOps {
  static constexpr bool kExtremum = MODE == Mode::Mip || MODE == Mode::Minip;
  const Frame& f;
  const float best0 = MODE == Mode::Mip ? -1.f : 2.f;
  explicit ModeOps(const Frame& fr) : f(fr) {}

  // Lanes whose brick (coarse: coarse brick) bi cannot change their pixel: composite and
  // x-ray, maximum opacity 0 there; MIP, the brick's maximum <= the ray's so far; MinIP the mirror.
  HWY_INLINE M skippable(const int32_t* bi, const Acc& acc, bool coarse) const {
    if constexpr (MODE == Mode::Mip) {
      return le(floats((coarse ? f.umax2 : f.umax).data(), bi), acc.best);
    } else if constexpr (MODE == Mode::Minip) {
      return ge(floats((coarse ? f.umin2 : f.umin).data(), bi), acc.best);
    } else {
      const VI w = hn::And(words32<1>((coarse ? f.skip2 : f.skip).data(), bi), hn::Set(DI(), 0xff));
      return hn::Not(hn::Eq(w, hn::Zero(DI())));
    }
  }

  // MIP / MinIP: the sample u enters the extremum; returns the lanes it ended (u at the end of the range).
  HWY_INLINE M extremum(V u, M sample, Acc& acc) const {
    acc.any = hn::Or(acc.any, sample);
    const auto ms = hn::RebindMask(D(), sample);
    if constexpr (MODE == Mode::Mip) {
      acc.best = hn::IfThenElse(ms, hn::Max(acc.best, u), acc.best);
      return hn::And(sample, ge(acc.best, hn::Set(D(), 1.f)));
    } else {
      acc.best = hn::IfThenElse(ms, hn::Min(acc.best, u), acc.best);
      return hn::And(sample, le(acc.best, hn::Zero(D())));
    }
  }

  // Classification of u by Frame::lut_argb: opacity interpolated between the two entries
  // around u, colour the nearest entry. Returns the lanes of `sample` with opacity > 0.
  struct Class {
    HWY_INLINE Class() {}  // compiled for the target (as Cell's)
    V alpha, t;
    VI q0, q1;
  };
  HWY_INLINE M classify(V u, M sample, Class& cl) const {
    const D d;
    const V x = hn::Mul(u, hn::Set(d, float(kLut)));
    const VI li = hn::Min(to_int(x), hn::Set(DI(), kLut - 1));
    HWY_ALIGN int32_t la[kMaxLanes];
    put(la, li);
    V a0, a1;
    argb_pairs(f.lut_argb.data(), la, a0, cl.q0, a1, cl.q1);
    cl.t = hn::Sub(x, hn::ConvertTo(d, li));
    cl.alpha = lerp(a0, a1, cl.t);
    return hn::And(sample, gt(cl.alpha, hn::Zero(d)));
  }
  static HWY_INLINE void colour(const Class& cl, V (&rgb)[3]) {
    const D d;
    const VI q = hn::IfThenElse(ge(cl.t, hn::Set(d, 0.5f)), cl.q1, cl.q0);  // the nearest entry's colour
    const VI m10 = hn::Set(DI(), 1023);
    const V sc = hn::Set(d, 1.f / 1023.f);
    rgb[0] = hn::Mul(hn::ConvertTo(d, hn::And(q, m10)), sc);
    rgb[1] = hn::Mul(hn::ConvertTo(d, hn::And(hn::ShiftRight<10>(q), m10)), sc);
    rgb[2] = hn::Mul(hn::ConvertTo(d, hn::And(hn::ShiftRight<20>(q), m10)), sc);
  }

  // Composite (front to back, early termination at kOpaque) and x-ray (weighted sum, done
  // once RGBA all clamp to 1): the sample of the lanes `am` enters; returns the lanes it ended.
  HWY_INLINE M accumulate(M am, V alpha, const V (&rgb)[3], Acc& acc) const {
    const D d;
    const V one = hn::Set(d, 1.f);
    const auto mf = hn::RebindMask(d, am);
    if constexpr (MODE == Mode::Composite) {
      const V wt = hn::IfThenElseZero(mf, hn::Mul(hn::Sub(one, acc.A), alpha));
      for (int ch = 0; ch < 3; ++ch) acc.C[ch] = hn::MulAdd(wt, rgb[ch], acc.C[ch]);
      acc.A = hn::Add(acc.A, wt);
      return hn::And(am, ge(acc.A, hn::Set(d, kOpaque)));
    } else {
      const V wa = hn::IfThenElseZero(mf, alpha);
      for (int ch = 0; ch < 3; ++ch) acc.C[ch] = hn::MulAdd(wa, rgb[ch], acc.C[ch]);
      acc.A = hn::Add(acc.A, wa);
      return hn::And(hn::And(am, ge(acc.A, one)),
                     hn::And(ge(acc.C[0], one), hn::And(ge(acc.C[1], one), ge(acc.C[2], one))));
    }
  }

  // Brick frames (Frame::bounded): the same sums in double, as the scalar kernel's brick rays, so
  // that N bricks' partial images composite to one brick's within 1e-6 (in float the rounding
  // of a ray's running opacity grows with its samples, and differs between one brick and N).
  // Composite stops only at opacity 1 - 2^-23 (the rest changes no channel by more than 2^-23;
  // kOpaque would differ between one and N bricks by up to 1 - kOpaque), x-ray once its own sums
  // all reach 1 (they only grow: the brick's pixel is then 1, and so is the bricks' sum).
  HWY_INLINE M accumulate_brick(M am, V alpha, const V (&rgb)[3], Acc& acc) const {
    const DD dd;
    const V a = hn::IfThenElseZero(hn::RebindMask(D(), am), alpha);  // lanes not in am add 0
    uint64_t stop = 0;
    for (int h = 0; h < 2; ++h) {
      const VD ah = promote(a, h);
      const VD wt = MODE == Mode::Composite ? hn::Mul(hn::Sub(hn::Set(dd, 1.0), acc.AW[h]), ah) : ah;
      for (int ch = 0; ch < 3; ++ch) acc.CW[h][ch] = hn::MulAdd(wt, promote(rgb[ch], h), acc.CW[h][ch]);
      acc.AW[h] = hn::Add(acc.AW[h], wt);
      const VD one = hn::Set(dd, 1.0);
      auto full = hn::Ge(acc.AW[h], MODE == Mode::Composite ? hn::Set(dd, 1.0 - 0x1p-23) : one);
      if constexpr (MODE == Mode::Xray)
        for (int ch = 0; ch < 3; ++ch) full = hn::And(full, hn::Ge(acc.CW[h][ch], one));
      stop |= bits(dd, full) << (h * hn::Lanes(dd));
    }
    if (!stop) return hn::FirstN(DI(), 0);
    uint8_t b[8];
    __builtin_memcpy(b, &stop, 8);
    return hn::And(am, hn::LoadMaskBits(DI(), b));
  }

  // The pixel of one ended lane: clamped premultiplied RGBA, or the extremum's colour (brick
  // frames with Frame::extremum_out: the extremum u* itself, (u*, u*, u*, 1)).
  void write(float* o, const float (&c)[3], float a, float best, bool any) const {
    if constexpr (kExtremum) {
      if (!any) return;
      if (f.extremum_out) {
        o[0] = o[1] = o[2] = best, o[3] = 1.f;
        return;
      }
      const auto col = f.tf->eval_color(best);
      const double al = f.tf->eval_opacity(best);
      o[0] = float(col[0] * al), o[1] = float(col[1] * al), o[2] = float(col[2] * al), o[3] = float(al);
    } else {
      for (int ch = 0; ch < 3; ++ch) o[ch] = c[ch] < 1.f ? c[ch] : 1.f;
      o[3] = a < 1.f ? a : 1.f;
    }
  }
};

// Phong headlight shading of the lanes m: central differences of the tri-linear field at
// +-1 voxel, positions clamped to the box (the scalar kernel's gradient).
template <class T>
struct Shader {
  const Frame& f;
  const Loader<T>& ld;
  Shader(const Frame& fr, const Loader<T>& l) : f(fr), ld(l) {}

  // With quad reads (cl.xe) the x - 1 and x + 2 row values come from the cell's reads;
  // otherwise they are read here.
  HWY_INLINE void gradient(const VI (&ii)[3], const V (&fr)[3], const Cell<true>& cl, bool quad, V (&G)[3]) const {
    const D d;
    const DI di;
    const VI ix = ii[0], iy = ii[1], iz = ii[2];
    const V fx = fr[0], fy = fr[1], fz = fr[2];
    const VI nx1 = hn::Set(di, f.n[0] - 1), ny1 = hn::Set(di, f.n[1] - 1), nz1 = hn::Set(di, f.n[2] - 1);
    const VI py = hn::Set(di, int(f.pitch[1])), pz = hn::Set(di, int(f.pitch[2]));
    const VI zero = hn::Zero(di), one = hn::Set(di, 1), two = hn::Set(di, 2);
    const VI y[4] = {hn::Max(hn::Sub(iy, one), zero), iy, hn::Min(hn::Add(iy, one), ny1),
                     hn::Min(hn::Add(iy, two), ny1)};
    const VI z[4] = {hn::Max(hn::Sub(iz, one), zero), iz, hn::Min(hn::Add(iz, one), nz1),
                     hn::Min(hn::Add(iz, two), nz1)};
    VI yo[4], zo[4];
    for (int j = 0; j < 4; ++j) yo[j] = hn::Mul(y[j], py), zo[j] = hn::Mul(z[j], pz);
    HWY_ALIGN int32_t idx[2][4][kMaxLanes];  // [first / second read][read][lane]
    const V onef = hn::Set(d, 1.f);
    const V wx[2] = {hn::Sub(onef, fx), fx}, wy[2] = {hn::Sub(onef, fy), fy}, wz[2] = {hn::Sub(onef, fz), fz};
    V gx = hn::Zero(d), gy = gx, gz = gx;
    V vm[2][2], vp[2][2];  // x-rows' x - 1 and x + 2 values, [z][y]
    if (quad) {
      for (int cc = 0; cc < 2; ++cc)
        for (int b = 0; b < 2; ++b) vm[cc][b] = cl.xe[cc][b][0], vp[cc][b] = cl.xe[cc][b][1];
    } else {
      const VI xm = hn::Max(hn::Sub(ix, one), zero);
      const VI xp = hn::Min(hn::Add(ix, two), nx1);
      for (int cc = 0; cc < 2; ++cc)
        for (int b = 0; b < 2; ++b) {
          const VI row = hn::Add(yo[1 + b], zo[1 + cc]);
          put(idx[0][2 * cc + b], hn::Add(row, xm)), put(idx[1][2 * cc + b], hn::Add(row, xp));
        }
      for (int cc = 0; cc < 2; ++cc)
        for (int b = 0; b < 2; ++b)
          vm[cc][b] = ld.one(idx[0][2 * cc + b], 0), vp[cc][b] = ld.one(idx[1][2 * cc + b], 0);
    }
    const auto& c = cl.c;
    for (int b = 0; b < 2; ++b)
      for (int cc = 0; cc < 2; ++cc) {
        const V dv = hn::Sub(lerp(c[cc][b][1], vp[cc][b], fx), lerp(vm[cc][b], c[cc][b][0], fx));
        gx = hn::MulAdd(hn::Mul(wy[b], wz[cc]), dv, gx);
      }
    // y-columns at z_cc (reads 0, 1: y - 1, y + 2) and z-columns at y_b (reads 2, 3: z - 1, z + 2),
    // each for x0 and x1 (one pair read).
    for (int j = 0; j < 2; ++j) {
      put(idx[j][0], hn::Add(hn::Add(yo[0], zo[1 + j]), ix));
      put(idx[j][1], hn::Add(hn::Add(yo[3], zo[1 + j]), ix));
      put(idx[j][2], hn::Add(hn::Add(yo[1 + j], zo[0]), ix));
      put(idx[j][3], hn::Add(hn::Add(yo[1 + j], zo[3]), ix));
    }
    for (int cc = 0; cc < 2; ++cc) {
      V m[2], q[2];
      ld.pair(idx[cc][0], 0, m[0], m[1]);
      ld.pair(idx[cc][1], 0, q[0], q[1]);
      for (int a = 0; a < 2; ++a) {
        const V dv = hn::Sub(lerp(c[cc][1][a], q[a], fy), lerp(m[a], c[cc][0][a], fy));
        gy = hn::MulAdd(hn::Mul(wx[a], wz[cc]), dv, gy);
      }
    }
    for (int b = 0; b < 2; ++b) {
      V m[2], q[2];
      ld.pair(idx[b][2], 0, m[0], m[1]);
      ld.pair(idx[b][3], 0, q[0], q[1]);
      for (int a = 0; a < 2; ++a) {
        const V dv = hn::Sub(lerp(c[1][b][a], q[a], fz), lerp(m[a], c[0][b][a], fz));
        gz = hn::MulAdd(hn::Mul(wx[a], wy[b]), dv, gz);
      }
    }
    G[0] = gx, G[1] = gy, G[2] = gz;
  }

  HWY_INLINE void shade(M m, const VI (&ii)[3], const V (&fr)[3], const Cell<true>& cl, bool quad, V (&rgb)[3]) const {
    const D d;
    V G[3];
    gradient(ii, fr, cl, quad, G);
    V wx = hn::Mul(G[0], hn::Set(d, float(f.inv_spacing.x)));
    V wy = hn::Mul(G[1], hn::Set(d, float(f.inv_spacing.y)));
    V wz = hn::Mul(G[2], hn::Set(d, float(f.inv_spacing.z)));
    if (f.sheared) {  // the grid-frame gradient to the world's: U^T g
      const float* u = f.unshear_t;
      V w[3];
      for (int r = 0; r < 3; ++r)
        w[r] = hn::MulAdd(hn::Set(d, u[3 * r]), wx,
                          hn::MulAdd(hn::Set(d, u[3 * r + 1]), wy, hn::Mul(hn::Set(d, u[3 * r + 2]), wz)));
      wx = w[0], wy = w[1], wz = w[2];
    }
    const V m2 = hn::MulAdd(wx, wx, hn::MulAdd(wy, wy, hn::Mul(wz, wz)));
    // |G|^2 at or below the smallest normal float counts as 0 (rsqrt flushes denormals).
    const auto nz = hn::RebindMask(d, hn::And(m, gt(m2, hn::Set(d, 1.17549435e-38f))));
    const V dotv = hn::MulAdd(wx, hn::Set(d, f.view_dir[0]),
                              hn::MulAdd(wy, hn::Set(d, f.view_dir[1]), hn::Mul(wz, hn::Set(d, f.view_dir[2]))));
    // |N.L| = |G.d| / |G| by a reciprocal square root and Newton steps (relative error about
    // 1e-6 after one step from x86's 12-bit estimate, two from Arm's 8-bit one; lanes with
    // |G| = 0 keep only the ambient term).
    V r = hn::IfThenElseZero(nz, hn::ApproximateReciprocalSqrt(m2));
    const V half = hn::Set(d, 0.5f), three = hn::Set(d, 3.f);
#if HWY_ARCH_X86
    constexpr int kNewton = 1;
#else
    constexpr int kNewton = 2;
#endif
    for (int i = 0; i < kNewton; ++i) r = hn::Mul(hn::Mul(half, r), hn::NegMulAdd(hn::Mul(m2, r), r, three));
    const V nl = hn::Min(hn::Mul(hn::Abs(dotv), r), hn::Set(d, 1.f));
    const V x = hn::Mul(nl, hn::Set(d, float(kSpecLut)));
    const VI s = hn::Min(to_int(x), hn::Set(DI(), kSpecLut - 1));
    HWY_ALIGN int32_t si[kMaxLanes];
    put(si, s);
    V s0, s1;
    float_pairs(f.spec.data(), si, s0, s1);
    const V spec = hn::IfThenElseZero(nz, lerp(s0, s1, hn::Sub(x, hn::ConvertTo(d, s))));
    const V k = hn::MulAdd(hn::Set(d, f.kd), nl, hn::Set(d, f.ka)), sp = hn::Mul(hn::Set(d, f.ks), spec);
    for (int ch = 0; ch < 3; ++ch) rgb[ch] = hn::Min(hn::Max(hn::MulAdd(rgb[ch], k, sp), hn::Zero(d)), hn::Set(d, 1.f));
  }
};

#endif  // CUBE3_SIMD_TARGET
}  // namespace cube3::fast::HWY_NAMESPACE
HWY_AFTER_NAMESPACE();

#endif  // CUBE3_FAST_MODES_INL_H_
