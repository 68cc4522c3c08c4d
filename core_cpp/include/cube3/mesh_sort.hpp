// Visibility sort of a mesh of convex polyhedra: the Newell-Newell-Sancha (NNS)
// painter's algorithm extended to polyhedra by Stein, Becker and Max ("The
// Sorting Algorithm"). Three stages:
//   1. view transform of the points to screen space with a perspective-corrected Z
//      (ScreenSpace below): rays become lines parallel to the Z axis, planes stay
//      planes, and Z grows towards the eye;
//   2. preliminary sort by rear-most Z (the list H);
//   3. fine tuning: P at the head of H is emitted when Test_Polyhedra(P, Q) holds for
//      every Q still in H whose rear-most Z is less than P's front-most Z; the five
//      tests run in order of cost (X extents, Y extents, P behind a back-facing
//      plane of Q, Q in front of a front-facing plane of P, projected-edge
//      intersection). A failing Q is tagged and moved to the head; meeting a tagged
//      Q again is a cycle, broken by the paper's rule: the one of P and Q whose
//      front-most Z is farther from the eye is rendered first.
// Face planes come from Newell's method, each with its own tolerance delta (the
// largest distance of its vertices from the average plane).
//
// Scaling: the candidate Qs of each P are found through a screen-space grid of
// bins whose lists are in H order, so the scan of a bin stops at the first cell
// whose rear-most Z reaches P's front-most Z. Test_Polyhedra is a pure function of
// the pair, so the tests of every P against the Qs after it in H within its Z window
// run in parallel before the (sequential) list walk. They give, per P, the Qs that
// must go before it (its test failed) and the Qs that must wait for it (P was found
// behind Q by a separating plane or a depth, so Test_Polyhedra(Q, P) fails: the paper
// would move P to the head when Q is there). The walk only looks these up, counting
// for each cell the predecessors not yet rendered; the few cells wholly behind a moved
// P in Z are tested during the walk, as in the paper. Face planes are computed once
// per cell.
//
// SortMethod::Adjacency (docs/mesh.md): the shared faces of a conforming mesh order
// their two cells exactly (the one on the eye's side of the plane is in front); the
// paper's tests are run only on pairs of cells with boundary faces (P facing the eye
// through one, Q facing away through one, projections overlapping), which are the only
// other consecutive cells along a ray; then a topological sort, cycles found by
// tagging and broken by the paper's rule.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "cube3/mesh.hpp"
#include "cube3/thread_pool.hpp"
#include "cube3/types.hpp"

namespace cube3::mesh {

// Screen space of a camera for a width x height image: X to the right and Y down in
// pixels (pixel (i, j) has its centre at (j + 0.5, i + 0.5)), Z towards the eye.
// Parallel: Z = -depth * k. Perspective: X, Y divided by depth and Z = k / depth,
// a projective map (lines and planes are kept, rays become parallel to Z). k makes
// the map locally isotropic at the focal distance, so that tolerances in X, Y and Z
// are in comparable units.
struct ScreenSpace {
  ScreenSpace(const Camera& camera, int width, int height);
  bool perspective;
  double width, height;
  Vec3 eye, d, r, u;  // camera position and frame
  double focal;       // pixels per unit of X/depth (perspective) or per world unit (parallel)
  double k;           // Z scale
  double near;        // smallest usable depth (perspective)
  // Returns false when the point is not in front of the camera (perspective).
  bool project(const Vec3& p, Vec3& s) const;
  // World length of the ray through pixel centre (x, y) between screen depths
  // z_front >= z_back.
  double ray_length(double x, double y, double z_front, double z_back) const;
  // World length per unit of depth along the ray through (x, y) (1 for parallel).
  double ray_factor(double x, double y) const;
};

struct SortStats {
  int64_t cells = 0;
  int64_t behind_camera = 0;             // cells not wholly in front of the camera: put first, not tested
  int64_t candidate_pairs = 0;           // (P, Q) pairs with Q in P's bins and rear(Q) < front(P)
  int64_t decided[5] = {0, 0, 0, 0, 0};  // pairs decided by test 1..5 (true returned)
  int64_t failed = 0;                    // pairs for which all five tests failed (Q must go first)
  int64_t reverse_tests = 0;             // Test_Polyhedra(Q, P) run after Test_Polyhedra(P, Q) failed
  int64_t moved = 0;                     // Qs tagged and moved to the head of H
  int64_t cycles = 0;                    // cycles found (tagged Q met again)
  int64_t bins = 0;
  // The adjacency method (SortMethod::Adjacency):
  bool adjacency = false;       // true when it was used
  int64_t interior_faces = 0;   // shared faces, each ordering its two cells by its plane
  int64_t undecided_faces = 0;  // shared faces the plane could not decide (edge-on, flat cells)
  int64_t tested_cells = 0;     // cells with a boundary or undecided face (pairs tested among them)
  int64_t z_edges = 0;          // tested-cell pairs ordered by disjoint Z ranges
  int64_t test_edges = 0;       // tested-cell pairs ordered by Test_Polyhedra
  double ms_adjacency = 0;      // building the face adjacency (first sort of a mesh only)
  double ms_faces = 0;          // the tested cells' boxes, vertices and face planes
  // ms_bins (adjacency method): the bins' own time, spent alongside ms_faces (overlapped).
  double ms_transform = 0, ms_presort = 0, ms_bins = 0, ms_tests = 0, ms_walk = 0, ms_total = 0;
};

// Auto: Adjacency when at most half of the cells have a face without a conforming
// neighbour, else NNS.
enum class SortMethod { Auto, NNS, Adjacency };
// The method of a name: "auto", "nns" or "adjacency" (std::invalid_argument otherwise).
SortMethod sort_method_from_name(const std::string& name);

// Cell ids back to front (the caller's ids: Mesh's "Ids"). Every id appears once.
std::vector<int64_t> visibility_sort(const Mesh& mesh, const Camera& camera, ThreadPool& pool, SortStats& stats,
                                     int width = 512, int height = 512, SortMethod method = SortMethod::Auto);
// The same order in the mesh's internal numbering (for render_mesh_internal).
std::vector<int64_t> visibility_sort_internal(const Mesh& mesh, const Camera& camera, ThreadPool& pool,
                                              SortStats& stats, int width = 512, int height = 512,
                                              SortMethod method = SortMethod::Auto);

// The screen-space points of the mesh (all_points(), including split centroids)
// and a flag per point: in front of the camera.
void transform_points(const Mesh& mesh, const ScreenSpace& ss, ThreadPool& pool, std::vector<Vec3>& out,
                      std::vector<uint8_t>& ok);

}  // namespace cube3::mesh
