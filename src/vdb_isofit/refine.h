#pragma once
/// @file refine.h
/// Adaptive refinement of the leaf mesh of a Hierarchy (paper section 4.3).
///
/// Every leaf triangle T = [u, v, w] is sampled at fixed barycentric points (face_sample_weights(): the three
/// edge midpoints, the centroid and the three points (4,1,1)/6 between centroid and corners; the corners are
/// not sampled because projection already put them on S^l). T is marked when |d^l| > epsilon at any sample,
/// unless its mean edge length is below 2 * minEdge (its children would have edges shorter than minEdge;
/// the paper's point that there is no detail below the voxel). Marking is parallel; then Hierarchy::split()
/// (serial, fixed order: balanced red-green) splits the marked triangles, and the new vertices - and only
/// they - are projected onto S^l (project.h). Deterministic for any thread count.

#include "vdb_isofit/field.h"
#include "vdb_isofit/hierarchy.h"
#include "vdb_isofit/mesh.h"
#include "vdb_isofit/project.h"

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace vdb_isofit {

struct RefineOptions
{
    double epsilon = 0.0;   ///< tolerance on |d^l| at face samples, world units, > 0 (unless uniform)
    double minEdge = 0.0;   ///< world units, >= 0: a triangle with mean edge < 2*minEdge is never split
    bool uniform = false;   ///< split every leaf red (one uniform step; ignores epsilon and minEdge)
    ProjectOptions projection; ///< how the new vertices are projected
};

struct RefineStats
{
    size_t leafTriangles = 0;     ///< leaf triangles before the pass
    size_t marked = 0;            ///< triangles whose error exceeded epsilon and that were asked to split
    size_t blockedByMinEdge = 0;  ///< triangles above epsilon left alone because they are already small
    double maxSampleError = 0.0;  ///< max |d^l| at the face samples before the pass, world units (exact
                                  ///< where it exceeds epsilon/2; below that the first-order estimate)
    SplitStats split;             ///< what Hierarchy::split did
    size_t trianglesAfter = 0;    ///< leaf triangles after the pass
    ProjectStats projection;      ///< projection of the new vertices
};

/// Barycentric weights of the face samples used by refinement and by the error measurement.
const std::vector<std::array<double, 3>>& face_sample_weights();

/// The face-sample errors of the last marking, kept so that the next marking against the same field and
/// epsilon evaluates only the triangles that changed. A triangle's error is a function of its three
/// vertices (in order) and their positions, so one whose vertex triple is in the cache and whose positions
/// are bitwise those of the last marking gets the cached value: the result is exactly that of a full
/// marking. Between adaptive rounds only the refined neighbourhood changes, so the cost follows it.
struct MarkCache
{
    const LevelField* field = nullptr; ///< what the entries were computed against
    double screen = 0.0;               ///< RefineOptions::epsilon they were computed with
    std::vector<Vec3> points;          ///< vertex positions at the last marking
    std::vector<uint32_t> keys;        ///< open-addressing table of triangle triples (3 per slot), empty = ~0
    std::vector<double> errors;        ///< error per slot
    size_t mask = 0;                   ///< slots - 1 (a power of two minus one)
    size_t reused = 0;                 ///< triangles taken from the cache by the last marking (diagnostics)
};

/// Mark leaf triangles of `mesh` for refinement (see the file comment); returns their indices ascending.
/// Fills the marking fields of `stats` when given. `cache` (optional): reuse the errors of the previous
/// marking for unchanged triangles, then store this marking's (MarkCache). Parallel, deterministic.
/// Cost O(triangles * 7 samples), or O(triangles) plus the samples of the changed triangles with a cache.
std::vector<int> mark_for_refinement(const Mesh& mesh, const LevelField& field, const RefineOptions& options,
                                     RefineStats* stats = nullptr, MarkCache* cache = nullptr);

/// One refinement pass on the hierarchy against level `field`: mark, split, project new vertices.
/// `premarked`: triangles already marked by mark_for_refinement() on the current leaf mesh with the same
/// options (skips marking again; its stats fields are then left zero). Throws OptionError on bad options.
RefineStats refine(Hierarchy& hierarchy, const LevelField& field, const RefineOptions& options,
                   const std::vector<int>* premarked = nullptr);

/// Error of a mesh against S^l: |d^l| at the face samples of every triangle.
struct SurfaceError
{
    size_t samples = 0;
    double mean = 0.0;          ///< world units
    double max = 0.0;           ///< world units
    size_t trianglesAbove = 0;  ///< triangles with a sample above the threshold passed in
    double area = 0.0;          ///< the mesh's area, world units^2
    double areaAbove2 = 0.0;    ///< area of the triangles with a sample above threshold2, world units^2
};
/// Measure |d^l| at face samples (face_sample_weights()). Parallel, deterministic (per-triangle values
/// reduced serially). `threshold` (world units) counts triangles above it; <= 0 counts none.
/// `firstOrderBelow` (world units, >= 0; 0 = never): a sample whose first-order distance |phi|/|grad phi|
/// is below this takes that value instead of the exact d^l (one stencil fetch instead of a Newton walk;
/// near S^l they agree to second order: ~1% at 0.05 voxel from a surface of 3-voxel curvature radius).
/// `threshold2` (world units; <= 0: none) gives areaAbove2, the area of the triangles above it.
SurfaceError surface_error(const Mesh& mesh, const LevelField& field, double threshold = 0.0,
                           double firstOrderBelow = 0.0, double threshold2 = 0.0);

/// Keep the `keep` marked triangles of largest error (max first-order |phi|/|grad phi| over the face
/// samples; ties by index), ascending: when the triangle budget cannot take every marked triangle, the
/// pass refines where the mesh is farthest from S^l instead of not at all. Parallel, deterministic.
std::vector<int> worst_marked(const Mesh& mesh, const LevelField& field, const std::vector<int>& marked, size_t keep);

} // namespace vdb_isofit
