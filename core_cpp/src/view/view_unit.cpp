// View unit [Cube-3 §3.2-3.3]; see view_unit.hpp.
#include "view/view_unit.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <stdexcept>
#include <string>

namespace cube3::sim {

Axes choose_axes(const Vec3& D) {
  int c = 2;
  for (int i = 1; i >= 0; --i)
    if (std::abs(D[i]) > std::abs(D[c])) c = i;
  const int o1 = c == 0 ? 1 : 0, o2 = c == 2 ? 1 : 2;
  Axes ax;
  ax.c = c;
  if (std::abs(D[o1]) <= std::abs(D[o2])) ax.a = o1, ax.b = o2;
  else ax.a = o2, ax.b = o1;
  return ax;
}

std::vector<Voxel> discrete_ray(const Vec3& p0, const Vec3& p1) {
  if (!finite(p0) || !finite(p1)) throw std::invalid_argument("discrete_ray: end points must be finite");
  const Vec3 D = p1 - p0;
  int c = 2;
  for (int i = 1; i >= 0; --i)
    if (std::abs(D[i]) > std::abs(D[c])) c = i;
  std::vector<Voxel> out;
  if (D[c] == 0) {
    out.push_back({int(std::floor(p0.x)), int(std::floor(p0.y)), int(std::floor(p0.z))});
    return out;
  }
  const int step = D[c] > 0 ? 1 : -1;
  // Integer slices of the major axis between the end points, in the ray's direction.
  const long first = step > 0 ? long(std::ceil(p0[c])) : long(std::floor(p0[c]));
  const long last = step > 0 ? long(std::floor(p1[c])) : long(std::ceil(p1[c]));
  if ((last - first) * step < 0) return out;
  // Bresenham for non-integer end points: integer part and error term per minor axis,
  // the error advancing by the slope each slice (|slope| <= 1, so at most one carry).
  int cur[3];
  double err[3], slope[3];
  for (int i = 0; i < 3; ++i) {
    if (i == c) continue;
    slope[i] = D[i] / std::abs(D[c]);
    const double x = p0[i] + slope[i] * (double(first) - p0[c]) * step;
    cur[i] = int(std::floor(x));
    err[i] = x - cur[i];
  }
  cur[c] = int(first);
  for (long s = first;; s += step) {
    cur[c] = int(s);
    out.push_back({cur[0], cur[1], cur[2]});
    if (s == last) break;
    for (int i = 0; i < 3; ++i) {
      if (i == c) continue;
      err[i] += slope[i];
      if (err[i] >= 1.0) err[i] -= 1.0, ++cur[i];
      else if (err[i] < 0.0) err[i] += 1.0, --cur[i];
    }
  }
  return out;
}

SlopeTemplate slope_template(double sa, double sb, int count) {
  if (!(std::abs(sa) <= 1.0 && std::abs(sb) <= 1.0))
    throw std::invalid_argument("slope_template: slopes must be within [-1, 1] along the major axis");
  SlopeTemplate t;
  if (count <= 0) return t;
  // One discrete ray from the lattice point (0, 0, 0) with roles (x, y, z) = (a, b, c).
  const auto r = discrete_ray({0, 0, 0}, {sa * (count - 1), sb * (count - 1), double(count - 1)});
  for (const auto& v : r) t.da.push_back(v[0]), t.db.push_back(v[1]);
  t.da.resize(count, t.da.empty() ? 0 : t.da.back());
  t.db.resize(count, t.db.empty() ? 0 : t.db.back());
  return t;
}

std::vector<Beam> prp_beams(int beta, const SlopeTemplate& t, int nb, int nc) {
  std::vector<Beam> out;
  for (int c = 0; c < nc && c < int(t.db.size()); ++c) {
    const int b = beta + t.db[c];
    if (b >= 0 && b < nb) out.push_back({b, c});
  }
  return out;
}

BusMap bus_channel_map(int n, int m, int beam_length, int k0, int dest_offset) {
  BusMap map;
  bus_channel_map_into(map, n, m, beam_length, k0, dest_offset);
  return map;
}

void bus_channel_map_into(BusMap& map, int n, int m, int beam_length, int k0, int dest_offset) {
  if (m < 1 || n < 1 || n % m)
    throw std::invalid_argument("bus_channel_map: n = " + std::to_string(n) +
                                " must be a positive multiple of m = " + std::to_string(m));
  if (beam_length < 0 || beam_length > n) throw std::invalid_argument("bus_channel_map: beam_length out of range");
  map.n = n, map.m = m, map.channels = n / m;
  map.src.assign(size_t(n), -1);
  map.dst.assign(size_t(n), -1);
  const int k00 = ((k0 % n) + n) % n, d00 = ((dest_offset % n) + n) % n;
  for (int t = 0; t < beam_length; ++t) {
    int k = k00 + t, d = d00 + t;  // CFB module holding voxel t, and its 2DSB module
    if (k >= n) k -= n;
    if (d >= n) d -= n;
    const int slot = (k % m) * map.channels + k / m;  // Table 1: channel k / m, time slice k % m
    map.src[slot] = k;
    map.dst[slot] = d;
  }
}

bool bus_map_conflict_free(const BusMap& map) {
  thread_local std::vector<int> seen;
  seen.assign(size_t(map.channels), -1);
  for (int s = 0; s < map.m; ++s)
    for (int g = 0; g < map.channels; ++g) {
      const int d = map.dst[size_t(s) * map.channels + g];
      if (d < 0) continue;
      const int group = d / map.m;
      if (seen[group] == s) return false;
      seen[group] = s;
    }
  return true;
}

FrameTransfers count_parallel_frame(int nx, int ny, int nz, const Vec3& D, int m) {
  if (nx < 1 || ny < 1 || nz < 1) throw std::invalid_argument("count_parallel_frame: dimensions must be >= 1");
  const Axes ax = choose_axes(D);
  const int dims[3] = {nx, ny, nz};
  const int n = (std::max({nx, ny, nz}) + m - 1) / m * m;
  const int na = dims[ax.a], nb = dims[ax.b], nc = dims[ax.c];
  const double sa = D[ax.a] / std::abs(D[ax.c]), sb = D[ax.b] / std::abs(D[ax.c]);
  const SlopeTemplate t = slope_template(sa, sb, nc);
  const int lo = *std::min_element(t.db.begin(), t.db.end()), hi = *std::max_element(t.db.begin(), t.db.end());
  const int smax = *std::max_element(t.da.begin(), t.da.end());
  FrameTransfers f;
  BusMap map;
  for (int beta = -hi; beta <= nb - 1 - lo; ++beta) {
    const auto beams = prp_beams(beta, t, nb, nc);
    if (beams.empty()) continue;
    ++f.prps;
    for (const auto& bm : beams) {
      // Slice index k along the rays; the slice the beam lies in depends on the direction sign.
      const int c = D[ax.c] >= 0 ? bm.c : nc - 1 - bm.c;
      const int shift = smax - t.da[bm.c];  // slope template shear into the 2DSB row
      bus_channel_map_into(map, n, m, na, bm.b + c, shift + bm.c);
      if (!bus_map_conflict_free(map)) throw std::logic_error("count_parallel_frame: bus map conflict");
      ++f.beams;
      for (int s = 0; s < m; ++s) {
        bool busy = false;
        for (int g = 0; g < map.channels; ++g) {
          const int src = map.src[size_t(s) * map.channels + g];
          if (src >= 0) ++f.voxels, busy = true;
        }
        f.time_slices += busy;
      }
    }
  }
  return f;
}

GridRays::GridRays(const Camera& camera, int width, int height, const Mat3& unshear)
    : cam_(camera, width, height), u_(unshear), mapped_(!unshear.is_identity()) {
  if (!mapped_) {
    dir_ = cam_.direction(), pos_ = camera.position, normal_ = cam_.direction();
    return;
  }
  u_inv_ = u_.inverse();
  dir_ = u_ * cam_.direction();
  pos_ = u_ * camera.position;
  normal_ = u_inv_.transposed_times(cam_.direction());
}

Ray GridRays::ray(double row, double col) const {
  const Ray r = cam_.ray(row, col);
  if (!mapped_) return r;
  return {u_ * r.origin, u_ * r.dir};
}

Vec3 RaySet::base_index(double alpha, double beta) const {
  Vec3 q;
  q[ax.a] = a0 + alpha * h;
  q[ax.b] = b0 + beta * h;
  q[ax.c] = c_ref;
  return q;
}

Ray RaySet::world_ray(int alpha, int beta, double& t_base) const {
  const Vec3 q = base_index(alpha, beta);
  const Vec3 w{origin.x + spacing.x * q.x, origin.y + spacing.y * q.y, origin.z + spacing.z * q.z};
  if (sheared) {  // grid frame: t is the world distance (from the camera plane, or the eye)
    if (parallel) {
      t_base = dot(w - cam_pos, plane_normal);
      return {w - t_base * cam_dir, cam_dir};
    }
    const Vec3 v = w - cam_pos;
    t_base = norm(grid_to_world * v);
    return {cam_pos, (1.0 / t_base) * v};
  }
  if (parallel) {
    t_base = dot(w - cam_pos, cam_dir);
    return {w - t_base * cam_dir, cam_dir};
  }
  const Vec3 v = w - cam_pos;
  t_base = norm(v);
  return {cam_pos, (1.0 / t_base) * v};
}

double RaySet::ray_spacing(double c) const {
  if (parallel) return h;
  const double ec = eye_index[ax.c];
  return h * std::max(0.0, (c - ec) / (c_ref - ec));
}

int RaySet::averaging_level(double c) const {
  if (parallel) return 0;
  const double s = ray_spacing(c);
  int L = 0;
  while (L < kMaxAveragingLevel && s >= double(2 << L)) ++L;
  return L;
}

void RaySet::lattice_coords(const Ray& r, double& alpha, double& beta) const {
  Vec3 oi, di;
  for (int i = 0; i < 3; ++i) oi[i] = (r.origin[i] - origin[i]) / spacing[i], di[i] = r.dir[i] / spacing[i];
  const double t = (c_ref - oi[ax.c]) / di[ax.c];
  alpha = (oi[ax.a] + t * di[ax.a] - a0) / h;
  beta = (oi[ax.b] + t * di[ax.b] - b0) / h;
}

std::vector<RaySet> make_ray_sets(const VolumeDesc& vol, const Camera& cam, int width, int height, double dt,
                                  double margin, const Mat3& unshear) {
  const GridRays rays(cam, width, height, unshear);
  const Vec3 lo = vol.origin;
  const Vec3 hi{vol.origin.x + vol.spacing.x * (vol.nx - 1), vol.origin.y + vol.spacing.y * (vol.ny - 1),
                vol.origin.z + vol.spacing.z * (vol.nz - 1)};
  const Vec3 tol = 1e-6 * vol.spacing;
  const int dims[3] = {vol.nx, vol.ny, vol.nz};
  // Classify the pixels that see the box by (major axis, sign) of their index-space direction.
  std::map<int, RaySet> sets;
  std::map<int, Vec3> mean_dir;
  for (int i = 0; i < height; ++i)
    for (int j = 0; j < width; ++j) {
      const Ray r = rays.ray(i, j);
      double t0, t1;
      if (!intersect_box(r, lo, hi, t0, t1, tol) || t1 < std::max(t0, 0.0)) continue;
      Vec3 di{r.dir.x / vol.spacing.x, r.dir.y / vol.spacing.y, r.dir.z / vol.spacing.z};
      int c = 2;
      for (int k = 1; k >= 0; --k)
        if (std::abs(di[k]) > std::abs(di[c])) c = k;
      const int key = c * 2 + (di[c] > 0);
      sets[key].pixels.push_back(i * width + j);
      mean_dir[key] = mean_dir[key] + normalize(di);
    }
  std::vector<RaySet> out;
  for (auto& [key, rs] : sets) {
    rs.parallel = cam.parallel_projection;
    rs.cam_pos = rays.position();
    rs.cam_dir = rays.direction();
    if (rays.mapped())
      rs.sheared = true, rs.grid_to_world = rays.grid_to_world(), rs.plane_normal = rays.plane_normal();
    rs.origin = vol.origin;
    rs.spacing = vol.spacing;
    rs.dt = dt;
    Vec3 md = mean_dir[key];
    const int c = key / 2;
    rs.sign = (key % 2) ? 1 : -1;
    rs.ax = choose_axes(md);
    if (rs.ax.c != c) {  // the mean may tie; keep the class axis as the major axis
      rs.ax.c = c;
      rs.ax.a = c == 0 ? 1 : 0;
      rs.ax.b = 3 - c - rs.ax.a;
    }
    for (int k = 0; k < 3; ++k) rs.eye_index[k] = (rs.cam_pos[k] - vol.origin[k]) / vol.spacing[k];
    if (rs.parallel) {
      rs.c_ref = rs.sign > 0 ? dims[c] - 1 : 0;
    } else {  // the fan is named at the front (near face), at least one voxel beyond the eye
      rs.c_ref = rs.sign > 0 ? 0 : dims[c] - 1;
      const double ec = rs.eye_index[c];
      if (rs.sign * (rs.c_ref - ec) < 1) rs.c_ref = ec + rs.sign;
    }
    rs.h = 1, rs.a0 = 0, rs.b0 = 0;
    // Footprint of a pixel on the base plane (index units) and the crossings' extent.
    double fp = std::numeric_limits<double>::infinity();
    double amin = 1e300, amax = -1e300, bmin = 1e300, bmax = -1e300;
    for (int p : rs.pixels) {
      const int i = p / width, j = p % width;
      double a, b;
      rs.lattice_coords(rays.ray(i, j), a, b);
      amin = std::min(amin, a), amax = std::max(amax, a), bmin = std::min(bmin, b), bmax = std::max(bmax, b);
      for (int k = 0; k < 2; ++k) {
        const int i2 = k ? i + 1 : i, j2 = k ? j : j + 1;
        if (i2 >= height || j2 >= width) continue;
        double a2, b2;
        rs.lattice_coords(rays.ray(i2, j2), a2, b2);
        fp = std::min(fp, std::hypot(a2 - a, b2 - b));
      }
    }
    if (!std::isfinite(fp)) fp = 1.0;
    // A fan's rays diverge by rho_far from the base plane (its front) to the far face.
    // The spacing they reach there, h_back, is the power of two <= 1/4 of the pixel
    // footprint there (so the 2D transformation has four lattice rays per pixel), and
    // the front spacing h = h_back / rho_far, but never above one unit [§3.2: "the front
    // of each PRP is uniformly sampled with n rays one unit apart"]. Where the fan then
    // diverges beyond two voxels its beams are averaged (averaging_level).
    rs.c_far = rs.sign > 0 ? dims[c] - 1 : 0;
    double rho_far = 1;
    if (!rs.parallel) {
      const double ec = rs.eye_index[c];
      rho_far = std::max(1.0, (rs.c_far - ec) / (rs.c_ref - ec));
    }
    const double fp_back = fp * rho_far;
    double h_back = 1;
    while (h_back > fp_back / 4 && h_back > 1.0 / 64) h_back /= 2;
    while (2 * h_back <= fp_back / 4 && h_back < 1024) h_back *= 2;
    rs.h = std::min(1.0, h_back / rho_far);
    // The margin holds at the far face, where the fan is widest. A parallel lattice is
    // aligned with the voxels (integer origin); a fan's, at its front, need not be.
    const double mg = margin / rho_far;
    rs.a0 = rs.parallel ? std::floor(amin - mg) : amin - mg;
    rs.b0 = rs.parallel ? std::floor(bmin - mg) : bmin - mg;
    const size_t limit = 16 * rs.pixels.size() + 65536;
    for (;;) {
      rs.na = int(std::ceil((amax + mg - rs.a0) / rs.h)) + 1;
      rs.nb = int(std::ceil((bmax + mg - rs.b0) / rs.h)) + 1;
      if (size_t(rs.na) * size_t(rs.nb) <= limit || rs.h >= 1) break;
      rs.h *= 2;
    }
    out.push_back(std::move(rs));
  }
  return out;
}

}  // namespace cube3::sim
