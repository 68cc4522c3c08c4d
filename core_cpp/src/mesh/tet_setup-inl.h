// The once-per-frame setup of tetrahedra for the float kernels (setup_tet in tet_setup.cpp)
// across the lanes of double vectors: a batch of tetrahedra (SetupBatch, vertex-major SoA)
// takes one pass of vector arithmetic for the bounding boxes and pixel ranges, the edge
// basis and its determinant, the four outward face normals and their planes, and the
// scalar's gradient; each lane's record is then assembled as setup_tet assembles it (the
// same tests in the same order; the faces' front-first slots are per lane). Included once
// per Highway target by raster_simd.cpp.
#if defined(CUBE3_MESH_TET_SETUP_INL_H_) == defined(HWY_TARGET_TOGGLE)
#ifdef CUBE3_MESH_TET_SETUP_INL_H_
#undef CUBE3_MESH_TET_SETUP_INL_H_
#else
#define CUBE3_MESH_TET_SETUP_INL_H_
#endif

#include "hwy/highway.h"
#include "mesh/raster.hpp"

HWY_BEFORE_NAMESPACE();
namespace cube3::mesh::raster::HWY_NAMESPACE {
#if CUBE3_MESH_SIMD_TARGET
namespace hn = hwy::HWY_NAMESPACE;

namespace setup {
using DD = hn::ScalableTag<double>;
using VD = hn::Vec<DD>;

struct V3 {
  VD x, y, z;
  // Constructors written out, so that they are compiled for the target (NEON's implicit
  // ones would not be, and could not inline the vectors' constructors).
  HWY_INLINE V3() {}
  HWY_INLINE V3(VD x_, VD y_, VD z_) : x(x_), y(y_), z(z_) {}
};
HWY_INLINE V3 sub(const V3& a, const V3& b) { return {hn::Sub(a.x, b.x), hn::Sub(a.y, b.y), hn::Sub(a.z, b.z)}; }
HWY_INLINE V3 add(const V3& a, const V3& b) { return {hn::Add(a.x, b.x), hn::Add(a.y, b.y), hn::Add(a.z, b.z)}; }
HWY_INLINE V3 scale(VD k, const V3& a) { return {hn::Mul(k, a.x), hn::Mul(k, a.y), hn::Mul(k, a.z)}; }
HWY_INLINE VD dot(const V3& a, const V3& b) { return hn::MulAdd(a.x, b.x, hn::MulAdd(a.y, b.y, hn::Mul(a.z, b.z))); }
HWY_INLINE V3 cross(const V3& a, const V3& b) {
  return {hn::Sub(hn::Mul(a.y, b.z), hn::Mul(a.z, b.y)), hn::Sub(hn::Mul(a.z, b.x), hn::Mul(a.x, b.z)),
          hn::Sub(hn::Mul(a.x, b.y), hn::Mul(a.y, b.x))};
}

// Per lane, what the record needs from the vector pass.
struct Lanes {
  double px0[SetupBatch::kMax], px1[SetupBatch::kMax], py0[SetupBatch::kMax], py1[SetupBatch::kMax];
  double flat[SetupBatch::kMax], steep[SetupBatch::kMax], nf[SetupBatch::kMax], nb[SetupBatch::kMax];
  double front[4][SetupBatch::kMax], c0[4][SetupBatch::kMax], cx[4][SetupBatch::kMax], cy[4][SetupBatch::kMax];
  double s0[SetupBatch::kMax], sx[SetupBatch::kMax], sy[SetupBatch::kMax], sz[SetupBatch::kMax];
  double zref[SetupBatch::kMax];
};

// Lanes [l, l + Lanes(DD)) of the batch.
HWY_INLINE void vector_pass(const SetupBatch& b, size_t l, int width, int height, Lanes& L) {
  const DD d;
  V3 p[4];
  VD s[4];
  for (int k = 0; k < 4; ++k)
    p[k] = {hn::Load(d, b.x[k] + l), hn::Load(d, b.y[k] + l), hn::Load(d, b.z[k] + l)}, s[k] = hn::Load(d, b.s[k] + l);
  const VD xa = hn::Min(hn::Min(p[0].x, p[1].x), hn::Min(p[2].x, p[3].x));
  const VD xb = hn::Max(hn::Max(p[0].x, p[1].x), hn::Max(p[2].x, p[3].x));
  const VD ya = hn::Min(hn::Min(p[0].y, p[1].y), hn::Min(p[2].y, p[3].y));
  const VD yb = hn::Max(hn::Max(p[0].y, p[1].y), hn::Max(p[2].y, p[3].y));
  const VD za = hn::Min(hn::Min(p[0].z, p[1].z), hn::Min(p[2].z, p[3].z));
  const VD zb = hn::Max(hn::Max(p[0].z, p[1].z), hn::Max(p[2].z, p[3].z));
  // pixel_lo / pixel_hi (tet_setup.hpp): clamped in double, then the first / last centre.
  const VD half = hn::Set(d, 0.5), lo = hn::Set(d, -1.0);
  const VD wmax = hn::Set(d, double(width) + 1), hmax = hn::Set(d, double(height) + 1);
  auto clamp = [&](VD v, VD hi) HWY_ATTR { return hn::Min(hn::Max(v, lo), hi); };
  const VD px0 = hn::Max(hn::Zero(d), hn::Ceil(clamp(hn::Sub(xa, half), wmax)));
  const VD px1 = hn::Min(hn::Set(d, double(width - 1)), hn::Floor(clamp(hn::Sub(xb, half), wmax)));
  const VD py0 = hn::Max(hn::Zero(d), hn::Ceil(clamp(hn::Sub(ya, half), hmax)));
  const VD py1 = hn::Min(hn::Set(d, double(height - 1)), hn::Floor(clamp(hn::Sub(yb, half), hmax)));
  hn::StoreU(px0, d, L.px0 + l), hn::StoreU(px1, d, L.px1 + l), hn::StoreU(py0, d, L.py0 + l);
  hn::StoreU(py1, d, L.py1 + l);
  // tet_basis: the edges from vertex 0, their cross products, the determinant.
  const V3 e1 = sub(p[1], p[0]), e2 = sub(p[2], p[0]), e3 = sub(p[3], p[0]);
  const V3 c23 = cross(e2, e3), c31 = cross(e3, e1), c12 = cross(e1, e2);
  const VD det = dot(e1, c23);
  const VD size = hn::Mul(hn::Mul(dot(e1, e1), dot(e2, e2)), dot(e3, e3));
  const auto flat = hn::Not(hn::Gt(hn::Mul(det, det), hn::Mul(hn::Set(d, 1e-18), size)));
  const VD one = hn::Set(d, 1.0), zero = hn::Zero(d);
  hn::StoreU(hn::IfThenElseZero(flat, one), d, L.flat + l);
  const VD ox = hn::Add(px0, half), oy = hn::Add(py0, half), zref = hn::Mul(half, hn::Add(za, zb));
  // Outward normals: the face opposite vertex k (1, 2, 3) is normal to c23, c31, c12, the
  // one opposite vertex 0 to minus their sum (sg flips them all where det > 0).
  const VD sg = hn::IfThenElse(hn::Gt(det, zero), hn::Set(d, -1.0), one);
  const V3 nrm[4] = {scale(hn::Neg(sg), add(add(c23, c31), c12)), scale(sg, c23), scale(sg, c31), scale(sg, c12)};
  auto steep = hn::FirstN(d, 0);
  VD nf = zero, nb = zero;
  for (int k = 0; k < 4; ++k) {
    const V3& n = nrm[k];
    const VD nn = dot(n, n), nz2 = hn::Mul(n.z, n.z);
    steep = hn::Or(steep, hn::Not(hn::Gt(nz2, hn::Mul(hn::Set(d, 1e-8), nn))));
    const auto on = hn::Gt(nz2, hn::Mul(hn::Set(d, 1e-18), nn));
    const auto fr = hn::Gt(n.z, zero);
    nf = hn::Add(nf, hn::IfThenElseZero(hn::And(on, fr), one));
    nb = hn::Add(nb, hn::IfThenElseZero(hn::And(on, hn::Lt(n.z, zero)), one));
    const V3& a = p[k == 0 ? 1 : 0];  // a vertex of the face
    const VD inv = hn::Div(hn::Set(d, -1.0), n.z);
    const VD cx = hn::Mul(n.x, inv), cy = hn::Mul(n.y, inv);
    const VD c0 = hn::MulAdd(cy, hn::Sub(oy, a.y), hn::MulAdd(cx, hn::Sub(ox, a.x), hn::Sub(a.z, zref)));
    hn::StoreU(c0, d, L.c0[k] + l), hn::StoreU(cx, d, L.cx[k] + l), hn::StoreU(cy, d, L.cy[k] + l);
    hn::StoreU(hn::IfThenElseZero(fr, one), d, L.front[k] + l);
  }
  hn::StoreU(hn::IfThenElseZero(steep, one), d, L.steep + l);
  hn::StoreU(nf, d, L.nf + l), hn::StoreU(nb, d, L.nb + l);
  // scalar_gradient, and the scalar's affine form around (ox, oy, zref).
  const VD inv_det = hn::Div(one, det);
  const V3 g = scale(inv_det, add(add(scale(hn::Sub(s[1], s[0]), c23), scale(hn::Sub(s[2], s[0]), c31)),
                                  scale(hn::Sub(s[3], s[0]), c12)));
  const VD s0 = hn::MulAdd(g.z, hn::Sub(zref, p[0].z),
                           hn::MulAdd(g.y, hn::Sub(oy, p[0].y), hn::MulAdd(g.x, hn::Sub(ox, p[0].x), s[0])));
  hn::StoreU(s0, d, L.s0 + l), hn::StoreU(g.x, d, L.sx + l), hn::StoreU(g.y, d, L.sy + l);
  hn::StoreU(g.z, d, L.sz + l), hn::StoreU(zref, d, L.zref + l);
}

// Lane l's record, as setup_tet decides it.
HWY_INLINE void assemble(const Lanes& L, size_t l, TetRec& r) {
  r.kind = kSkip, r.cls = 0;
  const int px0 = int(L.px0[l]), px1 = int(L.px1[l]), py0 = int(L.py0[l]), py1 = int(L.py1[l]);
  r.px0 = int16_t(px0), r.px1 = int16_t(px1), r.py0 = int16_t(py0), r.py1 = int16_t(py1);
  if (px0 > px1 || py0 > py1 || L.flat[l] != 0) return;
  const int nf = int(L.nf[l]), nb = int(L.nb[l]);
  if (nf == 0 || nb == 0) return;
  r.cls = nf == 2 && nb == 2 ? 2 : 1;
  r.kind = kExact;
  if (L.steep[l] != 0) return;
  for (int pass = 0, q = 0; pass < 2; ++pass)
    for (int k = 0; k < 4; ++k)
      if ((L.front[k][l] != 0) == (pass == 0))
        r.c0[q] = float(L.c0[k][l]), r.cx[q] = float(L.cx[k][l]), r.cy[q] = float(L.cy[k][l]), ++q;
  r.nf = uint8_t(nf);
  r.s0 = float(L.s0[l]), r.sx = float(L.sx[l]), r.sy = float(L.sy[l]), r.sz = float(L.sz[l]);
  r.zref = float(L.zref[l]);
  r.kind = kFloat;
}
}  // namespace setup

void setup_batch(const SetupBatch& b, int width, int height, TetRec* const* out) {
  setup::Lanes L;
  const size_t N = hn::Lanes(setup::DD());
  for (size_t l = 0; l < size_t(b.n); l += N) setup::vector_pass(b, l, width, height, L);
  for (size_t l = 0; l < size_t(b.n); ++l) setup::assemble(L, l, *out[l]);
}

#endif  // CUBE3_MESH_SIMD_TARGET
}  // namespace cube3::mesh::raster::HWY_NAMESPACE
HWY_AFTER_NAMESPACE();

#endif  // CUBE3_MESH_TET_SETUP_INL_H_
