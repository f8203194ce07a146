#pragma once
/// @file project.h
/// Projection of mesh vertices onto the iso-surface S^l of one hierarchy level (paper section 4.1).
///
/// Each vertex v moves along its unit normal n_v (the normalized curvature normal, eq. 4, turned to point
/// out of the material; the area-weighted face normal where the curvature normal vanishes or disagrees
/// with the face normal). The ray direction follows the four cases of the paper's Fig. 7, decided from
/// the sign of phi^l(v) and of <n_v, grad d^l(v)>:
///   (a) outside, <n,g> >= 0: march along -n to the first crossing of S^l;
///   (b) inside,  <n,g> >= 0: march along +n to the first crossing;
///   (c) inside,  <n,g> <  0 (beyond the medial axis): +n, first crossing;
///   (d) outside, <n,g> <  0: +n, the *second* crossing (the first one is the wrong sheet).
/// All four are one rule: along the chosen direction take the first crossing whose surface orientation
/// agrees with n_v (phi goes from - to + along +n, from + to - along -n); that is also the paper's
/// "check with the sign of <n|g>" for case (d).
/// The ray is marched in steps of a fraction of a voxel of level l up to a bound; a bracketed crossing is
/// refined by the Illinois variant of regula falsi on the trilinear phi^l until the bracket is below a
/// tolerance (default 1e-4 voxel). When the chosen direction finds nothing within the bound, the other
/// direction is searched for a crossing of the same orientation (the case choice depends on grad d^l, which
/// is noise where phi^l is flat, e.g. in the air of a noisy scan). A vertex with no crossing either way
/// (thin plates, rods and gaps of 1-2 voxels, where the normal line misses the sheet or meets only the
/// wrong one within the bound) takes a second route: the nearest point of S^l by the sampler's Newton
/// walk (LevelField::Sampler::surfaceFoot), accepted only within fallbackRadiusVoxels of the vertex and
/// where the sheet faces the vertex's way (<grad phi^l(foot), n_v> > 0), so it cannot land on the other
/// side of a thin plate or gap. Those vertices are counted (ProjectStats::walked) and listed for the
/// caller, which refines their triangles. Only a vertex neither route places stays where it is and is
/// counted as failed.
///
/// Parallel over vertices (TBB); new positions go to a second buffer, then replace the old ones, so the
/// result does not depend on the thread count. Cost: O(vertices * bound/step) trilinear samples.

#include "vdb_isofit/field.h"
#include "vdb_isofit/mesh.h"

#include <cstddef>
#include <vector>

namespace vdb_isofit {

/// How vertex normals are computed (shared by projection and relaxation).
struct NormalOptions
{
    bool curvatureNormal = true;   ///< use the cotangent curvature normal (eq. 4); false: face normals only
    double minCosToFaceNormal = 0.5; ///< curvature normal used only within acos(this) of the face normal, [0,1]
    double minRelativeCurvature = 1e-4; ///< |kappa| / (sum|w| * mean edge) below this counts as flat, >= 0
};

/// Unit outward normal of every vertex of a closed mesh (positions from `points`, triangles from `mesh`).
/// Returns one normal per vertex (zero for an unreferenced vertex). If `curvatureUsed` is given it
/// receives how many vertices used the curvature normal. `subset` (optional): only these vertices get a
/// normal (the others are zero, and adj needs only their rings: Adjacency::build(mesh, vertices)); the
/// counts are over the subset. Parallel, deterministic. Cost O(triangles), or O(subset).
std::vector<Vec3> vertex_normals(const Mesh& mesh, const Adjacency& adj, const std::vector<Vec3>& points,
                                 const NormalOptions& options = {}, size_t* curvatureUsed = nullptr,
                                 const std::vector<int>* subset = nullptr);

struct ProjectOptions
{
    double stepVoxels = 0.25;        ///< march step along the ray, voxels of level l, (0, 1]
    double maxDistanceVoxels = 4.0;  ///< search bound along the ray, voxels of level l, > 0
    double toleranceVoxels = 1e-4;   ///< final bracket width on the ray, voxels of level l, (0, 0.01]
    int maxRefineIterations = 100;   ///< cap on regula-falsi iterations per vertex, >= 1
    bool tryOppositeDirection = true; ///< no crossing in the chosen direction: search the other way too
    /// No crossing on the normal line either way: walk to the nearest point of S^l if it lies within this
    /// distance, voxels of level l, >= 0 (0 = no second route; the vertex then fails)
    double fallbackRadiusVoxels = 2.0;
    NormalOptions normals;           ///< how n_v is computed
};

struct ProjectStats
{
    size_t considered = 0;  ///< vertices asked to project
    size_t projected = 0;   ///< vertices moved onto S^l (or already on it)
    size_t failed = 0;      ///< vertices that found no crossing within the bound (left in place)
    size_t cases[4] = {0, 0, 0, 0}; ///< how many vertices fell into cases (a), (b), (c), (d) of Fig. 7
    size_t curvatureNormals = 0;    ///< vertices whose normal was the curvature normal (else face normal)
    size_t oppositeDirection = 0;   ///< vertices found only by the search opposite to the case choice
    size_t walked = 0;              ///< vertices placed by the nearest-point walk (no crossing on the normal line)
    double maxMove = 0.0;   ///< largest displacement, world units
    double meanMove = 0.0;  ///< mean displacement over projected vertices, world units

    void accumulate(const ProjectStats& o); ///< add counts, combine max and (weighted) mean
};

/// Project vertices onto S^l of `field`. Positions are read from and written to `points` (which may be
/// `mesh.points` itself, or Hierarchy::points()); `mesh` supplies the triangles, `adj` its one-rings.
/// `subset`: only these vertices move (the others still shape the normals); null = all vertices. With a
/// subset, adj needs only the subset's rings (Adjacency::build(mesh, *subset)).
/// Precondition: mesh closed and manifold (adj built from it); field.phi set. Throws OptionError on bad
/// options.
/// `failedVertices` (optional) receives the indices of the vertices that failed, ascending;
/// `walkedVertices` (optional) those placed by the nearest-point walk, ascending.
ProjectStats project(const Mesh& mesh, const Adjacency& adj, const LevelField& field,
                     std::vector<Vec3>& points, const ProjectOptions& options = {},
                     const std::vector<int>* subset = nullptr, std::vector<int>* failedVertices = nullptr,
                     std::vector<int>* walkedVertices = nullptr);

/// Convenience: project all vertices of `mesh` in place (builds the adjacency).
ProjectStats project(Mesh& mesh, const LevelField& field, const ProjectOptions& options = {});

/// Check a ProjectOptions; throws OptionError naming the field.
void check_options(const ProjectOptions& options);

/// First-order distance of a point to S^l: phi^l / |grad phi^l| (world units, positive outside). Exact for
/// a linear field; used to check that vertices lie on S^l independently of the distance grid.
double first_order_distance(const LevelField::Sampler& sampler, const Vec3& p);

} // namespace vdb_isofit
