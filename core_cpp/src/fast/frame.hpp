// What the fast engine's kernels need for one frame: the volume in grid (voxel
// index) space, the camera, classification look-up tables and the per-frame view of
// the min-max bricks. Built once per frame by fast_engine.cpp (frame.cpp), read by the
// kernels of every thread.
//
// Classification by LUT (Cube-3 §3.5 maps each sample to intensity/opacity through
// tables): u in [0, 1] is looked up in kLut + 1 entries, linearly interpolated. The
// composite table already holds the step-corrected opacity 1 - (1 - a)^dt, since dt
// is fixed for the frame.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "cube3/camera.hpp"
#include "cube3/engine.hpp"
#include "fast/brick_grid.hpp"

namespace cube3::fast {

constexpr int kLut = 4096;      // classification table cells over u in [0, 1]
constexpr int kSpecLut = 2048;  // cells of the |N.L|^p table
// Composite stops once the accumulated opacity reaches this; the skipped remainder
// changes any channel by at most 1 - kOpaque (the PSNR budget of early termination).
constexpr float kOpaque = 0.995f;
constexpr int kCoarseShift = 2;  // coarse brick = 4^3 bricks = 32^3 cells
constexpr int kPremarch = 32;    // Frame::premarch when on (dense 512^3 MIP: 188 -> 143 ms; 8: 166, 64: 138)
// Adaptive step (Frame::smooth): a lane takes two steps as one sample at their midpoint, with
// the opacity of two steps, where a brick's estimated error of that (from how fast its data and
// the transfer function vary, fast/frame.cpp) is at most kDoubleStep times the two steps'
// opacity, so that a pixel moves by about kDoubleStep per channel at most (docs/fast_engine.md,
// "Fewer samples: the double step").
constexpr double kDoubleStep = 0.0025;

struct Frame {
  // Volume, grid space: voxel (i, j, k) at grid point (i, j, k).
  const void* data = nullptr;
  DType dtype = DType::U8;
  int n[3] = {0, 0, 0};
  float gmax[3] = {0, 0, 0};      // n - 1: samples are clamped to [0, gmax]
  int cmax[3] = {0, 0, 0};        // last cell index max(n - 2, 0)
  int64_t stride[3] = {0, 0, 0};  // element offset to the +1 neighbour (0 on an axis with one voxel)
  int64_t pitch[3] = {0, 0, 0};   // element offset per index step (1, nx, nx ny)
  float lo = 0, inv = 1;          // u = (v - lo) * inv
  Vec3 origin, spacing, inv_spacing;

  // Camera and samples.
  const CameraRays* rays = nullptr;
  // The same camera for the SIMD ray set-up, with CameraRays' own formulas and values.
  Vec3 cam_pos, cam_d, cam_r, cam_u;
  double aspect = 1, tan_half = 0, parallel_scale = 1;
  bool parallel = false;
  int width = 0, height = 0;
  Vec3 box_lo, box_hi, tol;
  // A sheared volume (RenderParams::unshear U not the identity): each ray is made in the world
  // frame as above, then mapped into the grid frame as (U o, U d), t still the world distance
  // (U d is not unit), before the box test; `clip` holds the planes mapped there; shading takes
  // the world gradient U^T g of the grid-frame gradient g. The identity runs none of this.
  bool sheared = false;
  Mat3 unshear;             // U (double: the rays)
  float unshear_t[9] = {};  // U^T, row-major, in float (shading)
  double dt = 1;
  Mode mode = Mode::Composite;
  bool shade = false;
  std::vector<ClipPlane> clip;  // in grid space (origin and normal transformed; sheared: of the grid-frame planes)
  const TransferFunction* tf = nullptr;
  float opaque_threshold = 0.5f;
  float depth_log2 = 0;  // log2(W) * dt: weight of sample k is exp2(k * depth_log2)

  // Sort-last bricks (RenderParams::lattice, region_lo/hi, output_extremum). Rays enter
  // box_lo/hi = the lattice box (the whole volume's), samples sit at t0 + k dt from there.
  // Sample positions are computed in the grid of `ref` (the lattice origin when the brick's
  // origin is an integer number of voxels from it, else the brick's own origin), so every
  // brick of a volume computes bit-identical positions; `goff` (integers) is then subtracted
  // exactly to index this brick's voxels. A sample is kept when rlo <= g_ref < rhi (the region
  // in ref's grid, float, +-inf when open). Brick frames accumulate in double (the scalar
  // kernel's rays and the SIMD march's lanes alike) and stop early only where the stop is exact
  // (first opaque, mip/minip at the range's end, x-ray once its sums all reach 1) or composite
  // opacity reaches 1 - 2^-23, so N bricks composite to one brick's image (within 1e-6).
  bool bounded = false;
  bool extremum_out = false;  // mip/minip: write (u*, u*, u*, 1) where the ray has samples
  Vec3 ref;                   // world origin of the sample-position grid
  float goff[3] = {0, 0, 0};  // this volume's origin in ref's grid (integers)
  float rlo[3] = {0, 0, 0}, rhi[3] = {0, 0, 0};
  Vec3 vol_lo, vol_hi;  // this volume's own box: the rays' k range is cut to it

  // Classification: (r, g, b, alpha) per entry; alpha is step-corrected.
  std::vector<float> lut;
  // The same for the SIMD kernels: entry i = the bits of alpha_i | colour_i << 32 (alpha
  // interpolated: opacity errors accumulate along the ray, colour errors do not, the weights
  // sum to at most 1; colour the nearest entry, r | g << 10 | b << 20 at 10 bits per channel),
  // kLut + 1 entries, so one 128-bit read at entry i gives entries i and i + 1.
  std::vector<uint64_t> lut_argb;

  // Shading (Phong headlight), view direction in grid space scaled for the gradient.
  float ka = 0, kd = 0, ks = 0;
  std::vector<float> spec;        // |N.L|^p at kSpecLut + 1 points
  float view_dir[3] = {0, 0, 0};  // ray direction d (world)

  // Bricks: skip[b] = 1 when no sample in the brick can change the pixel
  // (composite, weighted sums, first opaque); umax / umin for MIP / MinIP.
  int nb[3] = {0, 0, 0};
  bool any_skip = false;      // some brick is skipped (else the kernels need not look)
  std::vector<uint8_t> skip;  // padded by 4 bytes so a 32-bit read may start at any entry
  std::vector<float> umax, umin;
  // Coarse bricks of kCoarse^3 bricks, the same tables over their bricks (skip2 = all
  // skipped, umax2 / umin2 = max / min): a lane in a skipped brick whose coarse brick is
  // skipped too jumps past the coarse brick in one step (SIMD kernels).
  // MIP / MinIP pre-march (SIMD kernels): > 1 = each ray first takes every premarch-th sample,
  // then all of them from that extremum on (same image, fewer samples where bricks are skipped
  // only for their extrema, as in dense volumes); 1 = a single march. CUBE3_FAST_PREMARCH =
  // auto (default: on when fewer than half the bricks are skippable from the first sample) | on | off.
  int premarch = 1, premarch_auto = 1;  // premarch_auto: the default, with the brick tables
  int ncb[3] = {0, 0, 0};
  std::vector<uint8_t> skip2;  // padded by 4 bytes as skip
  std::vector<float> umax2, umin2;
  // Adaptive step (composite, whole frames, SIMD kernels; CUBE3_FAST_ADAPTIVE = auto | on | off,
  // default auto; docs/fast_engine.md, "Fewer samples: the double step"). smooth[b] bit 0 = brick b
  // is smooth at the step's scale (kDoubleStep, fast/frame.cpp), so a pair of samples k, k + 1 in it
  // may be taken as one sample at k + 1/2 with the opacity of two steps, 1 - (1 - a)^2; bit 1 =
  // the brick and its 26 neighbours hold one value (the gradient is 0 there: shaded samples too);
  // both dilated (a bit stays where the 26 neighbours have it too). all_smooth: every brick had
  // the mode's bit before the dilation (so none is skipped); double_all: moreover no plane clips,
  // so every lane takes double steps with no table read; adaptive: lane by lane
  // from the table (on: where any brick has the bit; auto: at least half of them). smooth_share:
  // of the bricks not skipped, those with the mode's dilated bit. Empty when off or not composite.
  bool adaptive = false, any_smooth = false, all_smooth = false, double_all = false;
  double smooth_share = 0;      // of the bricks not skipped, those with the mode's (dilated) bit
  std::vector<uint8_t> smooth;  // padded by 4 bytes as skip

  // What the brick tables above were classified for: they are kept while the volume state,
  // mode and opacity function stay the same (orbiting a volume re-renders with the same
  // ones; sparse 512^3: the classification was 7% of a frame).
  struct BrickKey {
    uint64_t volume_id = 0, version = 0;
    Mode mode = Mode::Composite;
    double opaque_threshold = 0, range_lo = 0, range_hi = 0;
    std::vector<std::array<double, 2>> opacity;
    bool no_skip = false;  // CUBE3_FAST_SKIP=off (tests): no brick is ever skipped
    // Frame::smooth also depends on the colours, the sample distance (step-corrected opacity) and
    // the step in voxels, and on shading (all_smooth takes bit 0 or 1).
    bool adaptive = false, shade = false;
    double dt = 0, step_voxels = 0;
    std::vector<std::array<double, 4>> color;
    bool operator==(const BrickKey& o) const {
      return volume_id == o.volume_id && version == o.version && mode == o.mode &&
             opaque_threshold == o.opaque_threshold && range_lo == o.range_lo && range_hi == o.range_hi &&
             opacity == o.opacity && no_skip == o.no_skip && adaptive == o.adaptive &&
             (!adaptive || (dt == o.dt && color == o.color && shade == o.shade && step_voxels == o.step_voxels));
    }
  };
  BrickKey brick_key;
  bool brick_key_valid = false;

  // What the classification and specular tables were built from: a frame with the same
  // transfer function, sample distance and specular power reuses them (the camera alone
  // changes while steering, and rebuilding 4097 entries with a pow each cost ~0.5 ms).
  struct LutKey {
    std::vector<std::array<double, 4>> color;
    std::vector<std::array<double, 2>> opacity;
    double dt = 0, specular_power = 0;
    bool operator==(const LutKey& o) const {
      return dt == o.dt && specular_power == o.specular_power && color == o.color && opacity == o.opacity;
    }
  };
  LutKey lut_key;
  bool lut_key_valid = false;

  size_t bytes() const {  // memory held by the tables
    // clang-format off
    return (lut.capacity() + spec.capacity() + umax.capacity() + umin.capacity() + umax2.capacity() +
            umin2.capacity()) * 4 +
           lut_argb.capacity() * 8 + skip.capacity() + skip2.capacity() + smooth.capacity();
    // clang-format on
  }
};

// Fills `f` for this volume, request and brick grid (the per-brick tables over the pool's
// threads when one is given).
void setup_frame(Frame& f, const VolumeData& v, const RenderRequest& req, const CameraRays& rays,
                 const BrickGrid& bricks, ThreadPool* pool = nullptr);

// Renders rows/columns [r0, r1) x [c0, c1) into rgba; returns the number of samples taken.
// The portable kernel covers every mode and dtype.
double render_tile_scalar(const Frame& f, int r0, int r1, int c0, int c1, float* rgba);

// Whether the SIMD kernels (fast/simd_kernels.hpp) handle this frame (mode, size); the CPU
// is the caller's check. They cover composite, MIP, MinIP and x-ray, whole and brick frames.
bool simd_covers(const Frame& f);

}  // namespace cube3::fast
