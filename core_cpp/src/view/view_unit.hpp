// View unit [Cube-3 §3.2-3.3]: what the host computes once per view and downloads
// to the device (the "view registers"): the axis roles, the discrete rays and their
// slope templates, the per-PRP beam lists and the Fast Bus channel maps, and the
// ray sets with the 2D transformation that maps them onto the final image.
//
// Terms (from the paper):
//  - major axis c: the axis along which every ray of a ray set advances fastest
//    (|D_c| >= |D_a|, |D_b| for the direction D in voxel-index space);
//  - fetch axis a: the direction of the beams read from the CFB. Every PRP
//    (Projection Ray Plane) contains the a direction and the rays of one scan line
//    of the (rotated) image, so a PRP is a set of whole beams, one per slice c at
//    the b position where the PRP's trace (its projection along a onto the b-c
//    plane) crosses that slice;
//  - discrete ray: the 26-connected voxel path of a ray, one voxel per slice c,
//    made by a 3D Bresenham for non-integer end points. We use the corner voxel
//    (floor), which is the TRILIN cube's corner "closest to the origin" [§3.4];
//  - slope template: in a parallel view all rays share the slope, so the
//    Bresenham steps (da, db) per slice are computed once and hold for every ray
//    that starts on the unit lattice of the base plane [§3.2, cf. Yagel];
//  - ray set: the rays processed with one (a, b, c) role assignment. A parallel
//    view has one; a perspective view has one per (major axis, direction sign)
//    that its pixel rays need (the paper's separate x-, y- and z-major rays);
//  - fan of rays [§3.2, perspective]: the rays of a perspective ray set all leave the
//    eye; they are named at the front of the volume (the base plane is the near face
//    along c), where they are h apart, and diverge towards the back: at slice c they
//    are ray_spacing(c) = h * (c - e_c) / (c_ref - e_c) apart (e the eye, index units,
//    the same along a and b). Where that spacing reaches 2^L >= 2 voxels, the PRP's
//    beams of that slice are averaged 2^L to one and each averaged beam is scaled by
//    1 / 2^L along a (its voxels averaged 2^L to one) between the Fast Bus and the
//    2DSB (pipeline/beam_averager.hpp), so the fan samples larger portions of the
//    volume as it diverges;
//  - 2D transformation: each ray of a set is named by the point (alpha, beta) where
//    it crosses the base plane c = c_ref, on a lattice of spacing h (index units).
//    A pixel ray maps to its crossing point, and its value is the bilinear blend of
//    the four lattice rays around it [§3.2 "up to a 2D transformation", §3.6 warp].
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "cube3/camera.hpp"
#include "cube3/types.hpp"
#include "cube3/volume.hpp"

namespace cube3::sim {

using Voxel = std::array<int, 3>;

// Largest averaging level of a fan (2^10 = 1024 beams into one, beyond any n).
constexpr int kMaxAveragingLevel = 10;

struct Axes {
  int a = 0, b = 1, c = 2;  // fetch (beam) axis, across-PRP axis, major axis
};

// Major axis and roles for a direction in index space: c = argmax |D|, a = the
// remaining axis with the smaller |D| (least shear inside the PRP), b = the other.
Axes choose_axes(const Vec3& dir_index);

// 26-connected discrete ray from p0 to p1 (index space, any real end points): one
// voxel per integer value of the major coordinate between them, each the floor of
// the line's point at that slice; computed incrementally with Bresenham error terms.
std::vector<Voxel> discrete_ray(const Vec3& p0, const Vec3& p1);

// Slope template of a parallel view: for slices k = 0 .. count-1 from the base, the
// floor offsets (da, db) of a ray leaving an integer lattice point with per-slice
// slopes (sa, sb) = (D_a / |D_c|, D_b / |D_c|).
struct SlopeTemplate {
  std::vector<int> da, db;
};
SlopeTemplate slope_template(double sa, double sb, int count);

// Beams of the PRP that leaves base-plane row beta of a parallel view whose rays step
// through slices c = 0 .. n_c - 1 (towards +c; the template from slice 0): one beam per
// slice, (b, c) = (beta + db[c], c), kept if inside the volume. Beams run along axis a.
struct Beam {
  int b, c;
};
std::vector<Beam> prp_beams(int beta, const SlopeTemplate& t, int nb, int nc);

// Fast Bus channel map of one beam transfer [§3.3, Table 1]. n modules (a multiple
// of m) in groups of m share one channel each (channels = n / m) and take turns in m
// time slices. Voxel t of the beam sits in CFB module (t + k0) mod n; it goes to
// 2DSB module (t + dest_offset) mod n. src/dst are indexed [slice * channels + channel],
// -1 where the module holds no voxel of this beam (beams shorter than n).
struct BusMap {
  int n = 0, m = 0, channels = 0;
  std::vector<int> src, dst;
};
BusMap bus_channel_map(int n, int m, int beam_length, int k0, int dest_offset);
// The same into an existing map (no allocation once sized; for per-beam use).
void bus_channel_map_into(BusMap& map, int n, int m, int beam_length, int k0, int dest_offset);
// True if in every time slice no two voxels are bound for one 2DSB group (of m modules).
bool bus_map_conflict_free(const BusMap& map);

// Fast Bus load of one parallel frame counted from the view maps, without rendering:
// the PRPs of the unit base-plane lattice that meet an n_x x n_y x n_z volume, their
// beams, and m time slices per beam transfer (Table 2 / §4).
struct FrameTransfers {
  uint64_t prps = 0, beams = 0, voxels = 0, time_slices = 0;
  double bus_clock_hz(double frame_rate) const { return double(time_slices) * frame_rate; }
};
FrameTransfers count_parallel_frame(int nx, int ny, int nz, const Vec3& dir_index, int m);

// Pixel rays of a camera in a volume's grid frame (RenderParams::unshear, U below). The camera
// is in the world frame; a world ray o + t d (unit d) is the grid-frame ray (U o) + t (U d), so t
// stays the world distance and the direction U d is not unit length (|U^-1 dir| = 1). A parallel
// view's rays stay parallel (direction U d), a perspective fan stays a fan through U position.
// With U the identity (mapped() false) every ray is CameraRays' own, bit for bit.
class GridRays {
 public:
  GridRays(const Camera& camera, int width, int height, const Mat3& unshear = Mat3{});
  Ray ray(double row, double col) const;
  bool mapped() const { return mapped_; }
  const Vec3& direction() const { return dir_; }        // U d, d the camera's unit view direction
  const Vec3& position() const { return pos_; }         // U position
  const Vec3& plane_normal() const { return normal_; }  // U^-T d: the camera plane's normal, dot(U d, it) = 1
  const Vec3& world_direction() const { return cam_.direction(); }  // d
  const Mat3& unshear() const { return u_; }                        // U
  const Mat3& grid_to_world() const { return u_inv_; }              // U^-1

 private:
  CameraRays cam_;
  Mat3 u_, u_inv_;
  bool mapped_ = false;
  Vec3 dir_, pos_, normal_;
};

// One ray set of a view (see the header comment). Index space: voxel (i, j, k) at
// integer coordinates, world = origin + spacing * index. For a sheared volume
// (make_ray_sets with an unshear U that is not the identity) the set's "world" is the
// volume's grid frame (world point p is U p there): cam_pos, cam_dir, eye_index and the rays
// of world_ray are in that frame, while every t (t_base, sample steps dt) stays the world
// distance along the ray, so ray directions there are not unit length.
struct RaySet {
  Axes ax;
  int sign = 1;  // rays travel towards +c (1) or -c (-1)
  bool parallel = true;
  double c_ref = 0;         // base plane (index units along c)
  double c_far = 0;         // the volume's far face along c (where a fan is widest)
  double h = 1;             // lattice spacing on the base plane (index units)
  double a0 = 0, b0 = 0;    // lattice origin: ray (alpha, beta) crosses (a0 + alpha h, b0 + beta h)
  int na = 0, nb = 0;       // lattice size
  double dt = 1;            // sample step along rays (world units)
  Vec3 cam_pos, cam_dir;    // world
  Vec3 origin, spacing;     // volume geometry
  Vec3 eye_index;           // perspective: the eye (cam_pos) in index space
  std::vector<int> pixels;  // pixel indices (row * width + col) this set renders
  // Sheared volume only (the grid frame above): U^-1, and the camera plane's normal U^-T d
  // (grid frame, dot(cam_dir, it) = 1) that a parallel ray's t_base is measured along.
  bool sheared = false;
  Mat3 grid_to_world;
  Vec3 plane_normal;

  // Distance between neighbouring lattice rays (index units, along a and along b) where
  // they cross slice c: h for a parallel set, h * (c - e_c) / (c_ref - e_c) for a fan
  // (0 behind the eye).
  double ray_spacing(double c) const;
  // Averaging level of slice c [§3.2]: 2^L beams, and 2^L voxels along each, are
  // averaged into one, L = floor(log2(ray_spacing(c))) where the spacing is >= 2 voxels,
  // else 0 (TRILIN alone then samples every voxel the fan passes). Never more than
  // kMaxAveragingLevel, and 0 for a parallel set.
  int averaging_level(double c) const;

  // Base-plane crossing of lattice ray (alpha, beta), index space.
  Vec3 base_index(double alpha, double beta) const;
  // World ray of a lattice ray: origin on the camera plane (parallel) or at the eye,
  // unit direction, and the t of its base-plane crossing (samples sit at t_base + k dt).
  // Sheared: the grid-frame image of the world ray, whose direction has |U^-1 dir| = 1
  // (t is the world distance from the camera plane or the eye).
  Ray world_ray(int alpha, int beta, double& t_base) const;
  // Lattice coordinates of a world ray's base-plane crossing.
  void lattice_coords(const Ray& r, double& alpha, double& beta) const;
};

// Splits a camera's pixel rays into ray sets, by the (major axis, sign) of each pixel
// ray's index-space direction, so every pixel that sees the box is in exactly one set
// (a wide perspective fan gets separate z-, x- and y-major sets), and sizes their
// lattices. The base plane is the far face of a parallel set and the near face of a
// fan (at least one voxel beyond the eye). Lattice spacing: at the far face the rays
// are h_back apart, the largest power of two that puts at least four lattice rays per
// pixel footprint there (never below 1/64); a parallel set has h = min(1, h_back), a
// fan h = min(1, h_back / rho_far) at its front (rho_far its divergence from the front
// to the far face), so a fan whose pixels are large diverges beyond one voxel towards
// the back and is averaged there. Each lattice covers its pixels' crossings plus
// `margin` index units at the far face (margin / rho_far at a fan's front). Pixels whose rays miss the volume box belong to no set.
// A sheared volume (unshear not the identity): the pixel rays are mapped into its grid frame
// first (GridRays), so the classification by major axis, the base planes, the lattices and
// their spacing are those of the mapped rays in index space.
std::vector<RaySet> make_ray_sets(const VolumeDesc& vol, const Camera& cam, int width, int height, double dt,
                                  double margin, const Mat3& unshear = Mat3{});

}  // namespace cube3::sim
