// Frame orchestration of the sim engine; see frame.hpp.
#include "pipeline/frame.hpp"

#include <algorithm>
#include <cmath>
#include <deque>
#include <memory>
#include <stdexcept>

#include "cube3/camera.hpp"
#include "cube3/thread_pool.hpp"
#include "pipeline/abc_shader.hpp"
#include "pipeline/beam_averager.hpp"
#include "pipeline/cone.hpp"
#include "pipeline/fastbus.hpp"
#include "pipeline/skewed_buffer.hpp"
#include "pipeline/trilin.hpp"
#include "view/view_unit.hpp"

namespace cube3::sim {
namespace {

struct RayGeo {
  Vec3 o, d;
  double tb = 0;
  int klo = 0, khi = -1;
  double len = 0;  // path length through the box (world units)
  bool hit() const { return klo <= khi; }
};

// Fixed-point position of one sample: slice c0 and its 7-bit fraction, and in each of
// the two buffer planes (c0, c0 + 1) the corner cell and fractions along a and b.
struct SamplePos {
  int ic = 0;
  uint8_t fc = 0;
  int ia[2] = {0, 0}, ib[2] = {0, 0};
  uint8_t fa[2] = {0, 0}, fb[2] = {0, 0};
};

// Samples of one PRP: words of every lattice ray over k = klo .. klo + K - 1.
struct PrpSamples {
  int beta = 0, klo = 0, K = 0;
  std::vector<uint16_t> w;
};

// What one worker's hardware counted: the CFB port, the Fast Bus, the averager and the
// PRP / TRILIN tallies. Differences of two readings give what a span of work counted.
struct Tally {
  uint64_t cfb_beams = 0, cfb_voxels = 0, bus_beams = 0, bus_words = 0, bus_slices = 0, averaged = 0, inputs = 0,
           prps = 0, trilin = 0;
  Tally& operator+=(const Tally& o) {
    cfb_beams += o.cfb_beams, cfb_voxels += o.cfb_voxels, bus_beams += o.bus_beams, bus_words += o.bus_words;
    bus_slices += o.bus_slices, averaged += o.averaged, inputs += o.inputs, prps += o.prps, trilin += o.trilin;
    return *this;
  }
  Tally operator-(const Tally& o) const {
    Tally t;
    t.cfb_beams = cfb_beams - o.cfb_beams, t.cfb_voxels = cfb_voxels - o.cfb_voxels;
    t.bus_beams = bus_beams - o.bus_beams, t.bus_words = bus_words - o.bus_words;
    t.bus_slices = bus_slices - o.bus_slices, t.averaged = averaged - o.averaged, t.inputs = inputs - o.inputs;
    t.prps = prps - o.prps, t.trilin = trilin - o.trilin;
    return t;
  }
};

struct Pipeline {
  const CFB& cfb;
  CFB::Port& port;
  const VolumeDesc& desc;
  const RenderParams& P;
  const RaySet& rs;
  const Trilin& trilin;
  const ClassifyLUT& lut;
  const LightLUT* light;
  Vec3 L;
  FastBus& bus;
  BeamAverager& averager;
  RayProjectionCone& cone;
  int dims[3];
  int n;
  const std::vector<RayGeo>& geo;  // [beta * na + alpha], shared by the workers
  // The clip planes in the frame of the samples: P.clip_planes, or for a sheared volume
  // (rs.sheared) each world plane (o, n) as the grid-frame plane (U o, U^-T n).
  const std::vector<ClipPlane>& clip_planes;
  std::vector<std::unique_ptr<SkewedBuffer>> planes{};
  std::deque<PrpSamples> window{};
  int sa = 1, sk = 1;
  bool need_grad = false;
  uint64_t trilin_samples = 0, leaf_samples = 0, rays = 0, prps = 0;
  int max_k = 1;  // largest averaging factor used
  Tally halo{};   // what the fetches of other workers' PRPs counted (not this worker's share)

  Tally tally() const {
    Tally t;
    t.cfb_beams = port.beams, t.cfb_voxels = port.voxels, t.bus_beams = bus.beams(), t.bus_words = bus.transfers();
    t.bus_slices = bus.time_slices(), t.averaged = averager.averaged_beams(), t.inputs = averager.input_beams();
    t.prps = prps, t.trilin = trilin_samples;
    return t;
  }
  // What this worker counted for its own PRPs.
  Tally own() const { return tally() - halo; }

  const RayGeo& ray(int alpha, int beta) const {
    alpha = std::clamp(alpha, 0, rs.na - 1), beta = std::clamp(beta, 0, rs.nb - 1);
    return geo[size_t(beta) * rs.na + alpha];
  }
  Vec3 position(const RayGeo& g, double k) const { return g.o + (g.tb + k * rs.dt) * g.d; }
  Vec3 index_of(const Vec3& p) const {
    Vec3 g;
    for (int i = 0; i < 3; ++i) g[i] = std::clamp((p[i] - desc.origin[i]) / desc.spacing[i], 0.0, double(dims[i] - 1));
    return g;
  }

  const PrpSamples& prp(int beta) const {
    beta = std::clamp(beta, 0, rs.nb - 1);
    for (const auto& s : window)
      if (s.beta == beta) return s;
    throw std::logic_error("sim: PRP sample buffer not in the ABC window");
  }
  double u_at(int alpha, int beta, int k) const {
    const auto& s = prp(beta);
    alpha = std::clamp(alpha, 0, rs.na - 1);
    k = std::clamp(k, s.klo, s.klo + s.K - 1);
    return lut.u_unclamped(s.w[size_t(alpha) * s.K + (k - s.klo)]);
  }
  Vec3 pos_at(int alpha, int beta, double k) const { return position(ray(alpha, beta), k); }

  // The PRP's k range: valid ranges of its rays and, when gradients are needed, of the
  // rays of the PRPs within the stencil, widened by the stencil.
  void k_range(int beta, int& klo, int& khi) const {
    klo = 1 << 30, khi = -(1 << 30);
    const int r = need_grad ? sa : 0, m = need_grad ? sk + 1 : 0;
    for (int b = std::max(0, beta - r); b <= std::min(rs.nb - 1, beta + r); ++b)
      for (int a = 0; a < rs.na; ++a) {
        const auto& g = geo[size_t(b) * rs.na + a];
        if (!g.hit()) continue;
        klo = std::min(klo, g.klo - m), khi = std::max(khi, g.khi + m);
      }
  }

  // CFB -> Fast Bus -> 2DSB -> TRILIN for all lattice rays of PRP beta.
  // A PRP fetched only as the gradient stencil's neighbour of another worker's PRPs
  // (counted = false) is fetched again, counted, by its owner.
  void fetch_prp(int beta, bool counted = true) {
    const Tally before = tally();
    fetch_prp_counted(beta);
    if (!counted) halo += tally() - before;
  }
  void fetch_prp_counted(int beta) {
    PrpSamples s;
    s.beta = beta;
    int klo, khi;
    k_range(beta, klo, khi);
    if (khi < klo) klo = 0, khi = -1;
    s.klo = klo, s.K = khi - klo + 1;
    s.w.assign(size_t(rs.na) * std::max(s.K, 0), 0);
    if (s.K > 0) {
      ++prps;
      const int A = rs.ax.a, B = rs.ax.b, C = rs.ax.c;
      const int nc = dims[C];
      // The fan's averaging per slice [§3.2]: factor k = 2^L, and the slice's size in
      // cells of k x k voxels (k = 1 for parallel views and where the fan is dense).
      std::vector<int> kf(nc), la(nc), lb(nc);
      for (int c = 0; c < nc; ++c) {
        kf[c] = 1 << rs.averaging_level(c);
        la[c] = level_length(dims[A], kf[c]), lb[c] = level_length(dims[B], kf[c]);
        if (kf[c] > 1) max_k = std::max(max_k, kf[c]);
      }
      // Fixed-point positions of every sample in each of its two buffer planes (slices
      // c0, c0 + 1, each in its own cells) and the beams they need (the PRP's beam list).
      const size_t count = size_t(rs.na) * s.K;
      std::vector<SamplePos> sp(count);
      std::vector<int> bmin(nc, 1 << 30), bmax(nc, -1);
      for (int a = 0; a < rs.na; ++a) {
        const auto& g = ray(a, beta);
        for (int k = 0; k < s.K; ++k) {
          const Vec3 q = index_of(position(g, k + s.klo));
          SamplePos& P0 = sp[size_t(a) * s.K + k];
          int fc;
          fixed_position(q[C], nc, P0.ic, fc);
          P0.fc = uint8_t(fc);
          for (int dc = 0; dc < 2; ++dc) {
            const int c = std::min(P0.ic + dc, nc - 1), kc = kf[c];
            int i, f;
            fixed_position(level_coordinate(q[A], kc, dims[A]), la[c], i, f);
            P0.ia[dc] = i, P0.fa[dc] = uint8_t(f);
            fixed_position(level_coordinate(q[B], kc, dims[B]), lb[c], i, f);
            P0.ib[dc] = i, P0.fb[dc] = uint8_t(f);
            const int b0 = P0.ib[dc], b1 = std::min(b0 + 1, lb[c] - 1);
            bmin[c] = std::min(bmin[c], b0), bmax[c] = std::max(bmax[c], b1);
          }
        }
      }
      // Slope template of this PRP: shear each slice's beam by the floor of the central
      // ray's a-coordinate there (in the slice's cells), so the discrete rays run down
      // the 2DSB columns.
      const RayGeo& mid = ray(rs.na / 2, beta);
      std::vector<int> shift(nc, 0);
      Vec3 oi, di;
      for (int i = 0; i < 3; ++i)
        oi[i] = (mid.o[i] - desc.origin[i]) / desc.spacing[i], di[i] = mid.d[i] / desc.spacing[i];
      int smin = 1 << 30, planes_needed = 0;
      for (int c = 0; c < nc; ++c) {
        const double t = (c - oi[C]) / di[C];
        const double ac = oi[A] + t * di[A];
        shift[c] = -int(std::floor(kf[c] > 1 ? (ac - 0.5 * (kf[c] - 1)) / kf[c] : ac));
        smin = std::min(smin, shift[c]);
        if (bmax[c] >= bmin[c]) planes_needed = std::max(planes_needed, bmax[c] - bmin[c] + 1);
      }
      int width = 2 * n;
      for (int c = 0; c < nc; ++c) shift[c] -= smin, width = std::max(width, shift[c] + la[c]);
      if (int(planes.size()) < planes_needed || (!planes.empty() && planes[0]->width() < width)) {
        planes.clear();
        for (int q = 0; q < std::max(planes_needed, 2); ++q) planes.push_back(std::make_unique<SkewedBuffer>(n, width));
      }
      // Fetch the beams slice by slice and shear them into the buffer planes; where the
      // fan is averaged, the k beams of each cell row pass the bus into the averager,
      // which writes one beam scaled by 1 / k.
      std::vector<uint16_t> beam(dims[A]);
      const int o1 = A == 0 ? 1 : 0, o2 = A == 2 ? 1 : 2;
      for (int c = 0; c < nc; ++c)
        for (int b = bmin[c]; b <= bmax[c]; ++b) {
          int coord[3];
          coord[C] = c;
          const int k = kf[c];
          if (k == 1) {
            coord[B] = b;
            cfb.fetch_beam(port, A, coord[o1], coord[o2], beam.data());
            bus.transfer(beam.data(), dims[A], (b + c) % n, *planes[b - bmin[c]], c, shift[c]);
            continue;
          }
          averager.begin(k, dims[A]);
          for (int bb = b * k; bb < std::min(b * k + k, dims[B]); ++bb) {
            coord[B] = bb;
            cfb.fetch_beam(port, A, coord[o1], coord[o2], beam.data());
            bus.carry(beam.data(), dims[A], (bb + c) % n, c);
            averager.add(beam.data());
          }
          planes[b - bmin[c]]->write_row(c, shift[c], averager.finish(), la[c]);
        }
      // TRILIN: the eight words from four rays (columns a0, a0 + 1) of two consecutive
      // buffer planes (b0, b0 + 1), rows c0 and c0 + 1.
      for (size_t id = 0; id < count; ++id) {
        const SamplePos& I = sp[id];
        uint16_t cube[2][2][2];
        int fa[2], fb[2];
        for (int dc = 0; dc < 2; ++dc) {
          const int c = std::min(I.ic + dc, nc - 1);
          fa[dc] = I.fa[dc], fb[dc] = I.fb[dc];
          for (int db = 0; db < 2; ++db) {
            const int b = std::min(I.ib[dc] + db, lb[c] - 1);
            const SkewedBuffer& buf = *planes[b - bmin[c]];
            for (int da = 0; da < 2; ++da) {
              const int a = std::min(I.ia[dc] + da, la[c] - 1);
              cube[dc][db][da] = buf.at(a + shift[c], c);
            }
          }
        }
        s.w[id] = trilin.interpolate(cube, fa, fb, I.fc);
      }
      trilin_samples += count;
    }
    window.push_back(std::move(s));
    while (int(window.size()) > 2 * sa + 1) window.pop_front();
  }

  Vec3 gradient(int alpha, int beta, int k) const {
    const Gradient kind = P.gradient;
    if (kind == Gradient::N26) {
      Vec3 dp[26];
      double du[26];
      int m = 0;
      const Vec3 p0 = pos_at(alpha, beta, k);
      const double u0 = u_at(alpha, beta, k);
      for (int db = -1; db <= 1; ++db)
        for (int da = -1; da <= 1; ++da)
          for (int dk = -1; dk <= 1; ++dk) {
            if (!da && !db && !dk) continue;
            const int a2 = alpha + da * sa, b2 = beta + db * sa, k2 = k + dk * sk;
            dp[m] = index_clamped_world(pos_at(a2, b2, k2)) - index_clamped_world(p0);
            du[m] = u_at(a2, b2, k2) - u0;
            ++m;
          }
      return gradient_least_squares(dp, du, m);
    }
    Vec3 dp[3];
    double du[3];
    // Along the ray: the current ray's previous and next samples.
    dp[2] = index_clamped_world(pos_at(alpha, beta, k + sk)) - index_clamped_world(pos_at(alpha, beta, k - sk));
    du[2] = u_at(alpha, beta, k + sk) - u_at(alpha, beta, k - sk);
    const Vec3 pc = pos_at(alpha, beta, k);
    for (int axis = 0; axis < 2; ++axis) {
      const int da = axis == 0 ? sa : 0, db = axis == 0 ? 0 : sa;
      Vec3 p[2];
      double u[2];
      for (int s = 0; s < 2; ++s) {
        const int sign = s ? 1 : -1, a2 = alpha + sign * da, b2 = beta + sign * db;
        if (kind == Gradient::N6) {
          p[s] = pos_at(a2, b2, k);
          u[s] = u_at(a2, b2, k);
        } else {  // N10: re-sample the neighbour ray at the current sample's slice
          const RayGeo& g = ray(a2, b2);
          const int C = rs.ax.c;
          const double c0 = position(g, 0)[C], dc = position(g, 1)[C] - c0;
          const double kf = std::abs(dc) > 1e-300 ? (pc[C] - c0) / dc : k;
          const int kk = int(std::floor(kf));
          const double f = kf - kk;
          p[s] = position(g, kf);
          u[s] = (1 - f) * u_at(a2, b2, kk) + f * u_at(a2, b2, kk + 1);
        }
      }
      dp[axis] = index_clamped_world(p[1]) - index_clamped_world(p[0]);
      du[axis] = u[1] - u[0];
    }
    return gradient_from_pairs(dp, du);
  }
  // The gradient in the world frame: the grid frame's U^T g for a sheared volume, where the
  // stencil's displacements (hence g) are grid-frame vectors.
  Vec3 world_gradient(int alpha, int beta, int k) const {
    const Vec3 g = gradient(alpha, beta, k);
    return rs.sheared ? P.unshear.transposed_times(g) : g;
  }
  // Positions are clamped to the box as the samples were (a ray on a face sees the face).
  Vec3 index_clamped_world(const Vec3& p) const {
    const Vec3 g = index_of(p);
    return {desc.origin.x + desc.spacing.x * g.x, desc.origin.y + desc.spacing.y * g.y,
            desc.origin.z + desc.spacing.z * g.z};
  }

  // ABC shading, classification and the cone for every hit ray of PRP beta.
  void project_prp(int beta, float* lattice) {
    const Mode mode = P.mode;
    const bool shade = light != nullptr && (mode == Mode::Composite || mode == Mode::FirstOpaque);
    const bool use2d = lut.has2d();
    VcuOp op = VcuOp::Composite;
    double W = 1.0;
    switch (mode) {
      case Mode::Composite: op = VcuOp::Composite; break;
      case Mode::Mip: op = VcuOp::Max; break;
      case Mode::Minip: op = VcuOp::Min; break;
      case Mode::Xray: op = VcuOp::WeightedSum; break;
      case Mode::DepthCue: op = VcuOp::WeightedSum, W = std::pow(P.depth_cue_weight, rs.dt); break;
      case Mode::FirstOpaque: op = VcuOp::FirstOpaque; break;
    }
    const auto& s = prp(beta);
    std::vector<ConeSample> leaves;
    for (int a = 0; a < rs.na; ++a) {
      const RayGeo& g = ray(a, beta);
      float* out = lattice + (size_t(beta) * rs.na + a) * 6;
      out[0] = out[1] = out[2] = out[3] = 0.f;
      out[4] = g.hit() ? 1.f : 0.f;
      out[5] = float(g.len);
      if (!g.hit()) continue;
      ++rays;
      leaves.assign(size_t(g.khi - g.klo + 1), ConeSample{});
      for (int k = g.klo; k <= g.khi; ++k) {
        ConeSample& leaf = leaves[k - g.klo];
        const Vec3 p = position(g, k);
        bool clipped = false;
        for (const auto& cp : clip_planes)
          if (dot(cp.normal, p - cp.origin) < 0) {
            clipped = true;
            break;
          }
        if (clipped) continue;  // discarded at the leaf
        ++leaf_samples;
        const int word = s.w[size_t(a) * s.K + (k - s.klo)];
        leaf.valid = true;
        leaf.value = word;
        if (op == VcuOp::Max || op == VcuOp::Min) continue;
        double rgb[3], op_a;
        Vec3 grad;
        bool have_grad = false;
        if (use2d) {
          grad = world_gradient(a, beta, k), have_grad = true;
          lut.lookup2d(word, norm(grad) / lut_gradient_max, rgb, op_a);
        } else {
          const float* c = lut.rgb(word);
          rgb[0] = c[0], rgb[1] = c[1], rgb[2] = c[2];
          op_a = lut.opacity(word);
        }
        if (op == VcuOp::FirstOpaque) {
          leaf.opaque = op_a >= P.opaque_threshold;
          if (!leaf.opaque) continue;
          if (shade) light->shade(rgb, have_grad ? grad : world_gradient(a, beta, k), L);
          leaf.c[0] = float(rgb[0]), leaf.c[1] = float(rgb[1]), leaf.c[2] = float(rgb[2]);
          leaf.a = 1.f;
          continue;
        }
        const double alpha = use2d ? 1.0 - std::pow(1.0 - op_a, rs.dt) : double(lut.alpha(word));
        if (shade) light->shade(rgb, have_grad ? grad : world_gradient(a, beta, k), L);
        for (int c = 0; c < 3; ++c) leaf.c[c] = float(alpha * rgb[c]);
        leaf.a = float(alpha);
      }
      const ConeSample r = cone.project(op, leaves.data(), int(leaves.size()), ((g.klo % n) + n) % n, W);
      if (op == VcuOp::Max || op == VcuOp::Min) {
        if (!r.valid) continue;
        const float* c = lut.rgb(r.value);
        const float av = lut.opacity(r.value);
        out[0] = c[0] * av, out[1] = c[1] * av, out[2] = c[2] * av, out[3] = av;
      } else if (op == VcuOp::FirstOpaque) {
        if (!r.opaque) continue;
        out[0] = r.c[0], out[1] = r.c[1], out[2] = r.c[2], out[3] = 1.f;
      } else {
        for (int c = 0; c < 3; ++c) out[c] = std::min(r.c[c], 1.f);
        out[3] = std::min(r.a, 1.f);
      }
    }
  }
  double lut_gradient_max = 1.0;
};

}  // namespace

void render_frame(CFB& cfb, const VolumeDesc& desc, const RenderRequest& req, float* rgba, Counters& counters,
                  ThreadPool* pool) {
  const auto& P = req.params;
  const int W = req.width, H = req.height;
  std::fill(rgba, rgba + size_t(W) * H * 4, 0.f);
  const double dt = P.sample_distance > 0 ? P.sample_distance
                                          : std::min({desc.spacing.x, desc.spacing.y, desc.spacing.z});
  // A sheared volume (RenderParams::unshear) is rendered in its grid frame: the pixel rays are
  // mapped there (GridRays) before the view unit sees them, t stays the world distance, and
  // gradients and clip planes are mapped between the frames. The identity runs none of it.
  const bool sheared = !P.unshear.is_identity();
  const auto sets = make_ray_sets(desc, req.camera, W, H, dt, 2.5, P.unshear);
  static const Trilin trilin;  // the LUT is a constant of the unit
  const double off = cfb.raw(0), scale = cfb.raw(1) - cfb.raw(0);
  const ClassifyLUT lut(P.tf, off, scale, dt);
  std::unique_ptr<LightLUT> light;
  if (P.shading.enabled) light = std::make_unique<LightLUT>(P.shading);
  const GridRays pixel_rays(req.camera, W, H, P.unshear);
  const Mat3& grid_to_world = pixel_rays.grid_to_world();  // U^-1
  std::vector<ClipPlane> grid_planes;
  if (sheared)
    for (const auto& cp : P.clip_planes)
      grid_planes.push_back({P.unshear * cp.origin, grid_to_world.transposed_times(cp.normal)});
  const std::vector<ClipPlane>& clip_planes = sheared ? grid_planes : P.clip_planes;
  cfb.reset_counters();
  uint64_t leaf_samples = 0, rays = 0, lattice_rays = 0, vcu_ops = 0;
  Tally total;
  int max_k = 1, channels = FastBus(cfb.modules(), 16).channels();
  double hsum = 0;
  const bool need_grad = lut.has2d() || (light && (P.mode == Mode::Composite || P.mode == Mode::FirstOpaque));
  // Gradient stencil along the rays: about one voxel of the smallest spacing, in world
  // distance (samples are dt apart in world distance in either frame). A sheared volume's
  // voxel edge along grid axis a is |U^-1 e_a| s_a long in the world, so a scaled or rotated
  // volume gets the stencil of its unsheared twin (the stencil's displacements themselves are
  // grid-frame positions, which world_gradient maps by U^T).
  double edge = std::min({desc.spacing.x, desc.spacing.y, desc.spacing.z});
  if (sheared) {
    edge = HUGE_VAL;
    for (int a = 0; a < 3; ++a) {
      const Vec3 col{grid_to_world.m[a], grid_to_world.m[3 + a], grid_to_world.m[6 + a]};
      edge = std::min(edge, desc.spacing[a] * norm(col));
    }
  }
  const int sk = std::max(1, int(std::lround(edge / dt)));
  for (const auto& rs : sets) {
    // Gradient stencil: neighbouring lattice rays about one voxel apart where the rays
    // are widest (a fan's far face; with averaging there, the next ray).
    const int sa = need_grad ? std::max(1, int(std::lround(1.0 / rs.ray_spacing(rs.c_far)))) : 0;
    // View registers of every lattice ray: world ray, base-plane t and sample range.
    const Vec3 lo = desc.origin;
    const Vec3 hi{desc.origin.x + desc.spacing.x * (desc.nx - 1), desc.origin.y + desc.spacing.y * (desc.ny - 1),
                  desc.origin.z + desc.spacing.z * (desc.nz - 1)};
    std::vector<RayGeo> geo(size_t(rs.na) * rs.nb);
    for (int b = 0; b < rs.nb; ++b)
      for (int a = 0; a < rs.na; ++a) {
        RayGeo& g = geo[size_t(b) * rs.na + a];
        double tb;
        const Ray r = rs.world_ray(a, b, tb);
        g.o = r.origin, g.d = r.dir, g.tb = tb;
        double t0, t1;
        if (!intersect_box(r, lo, hi, t0, t1, 1e-6 * desc.spacing)) continue;
        t0 = std::max(t0, 0.0);
        if (t1 < t0) continue;
        // Samples from the ray's entry, as docs/conventions.md: t_k = t0 + k dt.
        g.tb = t0;
        g.len = t1 - t0;
        g.klo = 0;
        g.khi = int(std::floor((t1 - t0) / dt + 1e-9));
      }
    std::vector<float> lattice(size_t(rs.na) * rs.nb * 6, 0.f);  // rgba, hit flag, path length
    // The PRPs are split into contiguous spans, one per worker, each with its own CFB
    // port, Fast Bus, averager, 2DSB planes and cone (several Cube-3 pipelines side by
    // side). A span also fetches the sa PRPs either side of it that its gradients need,
    // without counting them (their owners count them), so the image and every counter
    // are the same for any number of threads.
    struct Worker {
      CFB::Port port;
      FastBus bus;
      BeamAverager averager;
      RayProjectionCone cone;
      Tally own;
      uint64_t leaf_samples = 0, rays = 0;
      int max_k = 1;
    };
    const int spans = std::max(1, std::min(pool ? pool->size() : 1, rs.nb));
    std::vector<std::unique_ptr<Worker>> workers(static_cast<size_t>(spans));
    auto run_span = [&](size_t j) {
      auto w = std::make_unique<Worker>(Worker{CFB::Port{}, FastBus(cfb.modules(), 16), BeamAverager{},
                                               RayProjectionCone(cfb.modules()), Tally{}, 0, 0, 1});
      Pipeline pl{cfb,
                  w->port,
                  desc,
                  P,
                  rs,
                  trilin,
                  lut,
                  light.get(),
                  -1.0 * pixel_rays.world_direction(),  // the headlight, world
                  w->bus,
                  w->averager,
                  w->cone,
                  {desc.nx, desc.ny, desc.nz},
                  cfb.modules(),
                  geo,
                  clip_planes};
      pl.lut_gradient_max = P.tf.gradient_max;
      pl.need_grad = need_grad;
      pl.sa = sa, pl.sk = sk;
      const int b0 = int(size_t(rs.nb) * j / spans), b1 = int(size_t(rs.nb) * (j + 1) / spans);
      const int lead = pl.sa;
      for (int b = std::max(0, b0 - lead); b < std::min(rs.nb, b0 + lead); ++b) pl.fetch_prp(b, b >= b0 && b < b1);
      for (int b = b0; b < b1; ++b) {
        if (b + lead < rs.nb) pl.fetch_prp(b + lead, b + lead < b1);
        pl.project_prp(b, lattice.data());
      }
      w->own = pl.own();
      w->leaf_samples = pl.leaf_samples, w->rays = pl.rays, w->max_k = pl.max_k;
      workers[j] = std::move(w);
    };
    if (spans > 1)
      pool->parallel_for(size_t(spans), 1, [&](size_t b, size_t e, int) {
        for (size_t j = b; j < e; ++j) run_span(j);
      });
    else run_span(0);
    for (const auto& w : workers) {
      total += w->own;
      leaf_samples += w->leaf_samples, rays += w->rays, vcu_ops += w->cone.vcu_operations();
      max_k = std::max(max_k, w->max_k);
    }
    lattice_rays += uint64_t(rs.na) * rs.nb;
    hsum += rs.h;
    // 2D transformation: each pixel's ray crossing on the base plane, bilinear over the
    // four lattice rays around it that meet the volume. Where the box is seen nearly
    // edge-on, the path length through it changes by many samples from one lattice ray
    // to the next; the weights then favour the lattice rays whose path length matches
    // the pixel ray's own (known to the host from the view geometry), so a grazing pixel
    // is not filled from deep neighbours. Elsewhere the lengths agree within a fraction
    // of dt and the weights stay bilinear.
    for (int p : rs.pixels) {
      const int i = p / W, j = p % W;
      const Ray pr = pixel_rays.ray(i, j);
      double al, be;
      rs.lattice_coords(pr, al, be);
      double t0 = 0, t1 = 0;
      intersect_box(pr, lo, hi, t0, t1, 1e-6 * desc.spacing);
      const double plen = t1 - std::max(t0, 0.0);
      const int a0 = std::clamp(int(std::floor(al)), 0, rs.na - 2), b0 = std::clamp(int(std::floor(be)), 0, rs.nb - 2);
      const double fa = std::clamp(al - a0, 0.0, 1.0), fb = std::clamp(be - b0, 0.0, 1.0);
      double acc[4] = {0, 0, 0, 0}, wsum = 0;
      for (int db = 0; db < 2; ++db)
        for (int da = 0; da < 2; ++da) {
          const float* v = &lattice[(size_t(b0 + db) * rs.na + a0 + da) * 6];
          const double dl = (v[5] - plen) / dt;
          const double w = (da ? fa : 1 - fa) * (db ? fb : 1 - fb) * std::exp(-dl * dl);
          if (v[4] == 0.f || w <= 0) continue;
          for (int c = 0; c < 4; ++c) acc[c] += w * v[c];
          wsum += w;
        }
      float* out = rgba + size_t(p) * 4;
      if (wsum > 0)
        for (int c = 0; c < 4; ++c) out[c] = float(acc[c] / wsum);
    }
  }
  counters["ray_sets"] = double(sets.size());
  counters["lattice_rays"] = double(lattice_rays);
  counters["lattice_spacing"] = sets.empty() ? 0.0 : hsum / sets.size();
  counters["prps"] = double(total.prps);
  counters["beams_fetched"] = double(total.cfb_beams);
  counters["voxels_fetched"] = double(total.cfb_voxels);
  counters["bus_transfers"] = double(total.bus_words);
  counters["bus_time_slices"] = double(total.bus_slices);
  counters["bus_channels"] = double(channels);
  // Perspective fans [§3.2]: beams written by the averager, the CFB beams that went into
  // them (each also counted in beams_fetched and the bus figures), the largest factor.
  counters["averaged_beams"] = double(total.averaged);
  counters["beams_averaged"] = double(total.inputs);
  counters["max_averaging_factor"] = double(max_k);
  counters["trilin_samples"] = double(total.trilin);
  counters["samples"] = double(leaf_samples);
  counters["rays"] = double(rays);
  counters["vcu_operations"] = double(vcu_ops);
  // The paper's frame-rate model (§4): the pipeline is bus bound, one bus clock per time slice.
  counters["bus_clock_hz_for_30fps"] = double(total.bus_slices) * 30.0;
}

}  // namespace cube3::sim
