#pragma once
/// @file base_map.h
/// A coarse base mesh of a fine surface mesh with a map of the fine surface over the base triangles, in the
/// manner of MAPS (Lee, Sweldens, Schroeder, Cowsar, Dobkin 1998: "MAPS: Multiresolution Adaptive
/// Parameterization of Surfaces"), for a fit that must keep the fine surface's topology (topology_fit.h).
///
/// The fine mesh (the level-0 marching-cubes surface) is simplified by full-edge collapses: (u, v) becomes
/// one vertex at the fine-surface point nearest to the edge's midpoint; when that is refused, by the
/// half-edge collapses u -> v and v -> u (the kept vertex keeps its position). A collapse is refused when it breaks the link
/// condition (the two endpoints share exactly the two opposite vertices, so the components and the genus are
/// kept exactly), would turn or fold a triangle, or would leave a fine vertex of the touched region with no
/// new triangle near it: every fine vertex is assigned to one base triangle, the one of the new fan whose
/// closest point is nearest to it among those whose normal agrees with the fine vertex normal, and a
/// collapse whose best assignment is farther than maxErrorVoxels or whose normals disagree is refused.
/// So the fine points over a base triangle form a patch on one sheet of the surface: a base triangle never
/// spans a sulcus or a thin gap (its patch would need fine vertices of both sheets, whose normals oppose).
/// Only the touched region is reassigned at each collapse (what MAPS does with its local conformal maps;
/// here by closest points in 3D, which the normal bound keeps one-to-one in practice).
///
/// The patch of a base triangle is the set of fine triangles with a vertex assigned to it (or incident to
/// one of its corners); patches overlap along their borders. closest_on_patches() is then "the fine surface
/// point at this parameter location": a point near base triangle T is mapped to the nearest point of T's
/// patch, which cannot be on another sheet.
///
/// Units: world units for positions; option lengths in voxels of the fine mesh's level (voxelSize).
/// Then edge flips towards valence 6 and tangential smoothing of the base vertices on the fine surface
/// (each kept only when the map stays valid), for the shape of the refined output.
/// The same result for any thread count. The first sweep runs in parallel over a fixed grid of spatial
/// blocks (BaseMapOptions::parallelBlocks): each block collapses, shortest edge first, the edges whose whole
/// region (endpoints and the vertices of their triangles) it holds, so blocks never read what another
/// writes. Then the global loop takes every edge in a fixed order (edge length, then vertex indices): it
/// evaluates the next BaseMapOptions::batch queue entries in parallel, read-only, and applies them in queue
/// order, evaluating again an entry whose region an earlier one changed (base_map.cpp), so its edits are
/// those of the one-at-a-time loop; flips and smoothing are serial. Cost O(F log F) for the queue plus
/// about 8 F ln(F / base triangles) point-triangle tests for the assignments (F fine triangles; measured 10.0M
/// on the bunny level set, F = 273k, 3406 base triangles).

#include "vdb_isofit/mesh.h"

#include <array>
#include <cstddef>
#include <vector>

namespace vdb_isofit {

struct BaseMapOptions
{
    double voxelSize = 1.0;               ///< world units of one voxel of the fine mesh's level; > 0
    /// stop when the base has at most this many triangles; 0 = fine triangles / trianglesPerBase
    size_t targetTriangles = 0;
    /// fine triangles per base triangle when targetTriangles is 0; >= 1. 66: the topology path's two uniform
    /// steps (x16) then spend 24% of MC's count, nearly all of its 25% budget, and its adaptive passes the
    /// rest: each edge where a refined region meets a coarser one leaves a valence-5 and a valence-7 vertex
    /// (the green closure), so a large adaptive share costs regularity (docs/TOPOLOGY_PATH.md, session 15:
    /// at 80, six mesh-derived cases 77-95% valence 6, at 66 94-96%)
    double trianglesPerBase = 66.0;
    double maxEdgeVoxels = 12.0;          ///< no collapse makes an edge longer than this, voxels; > 0
    double maxErrorVoxels = 1.5;          ///< every fine vertex within this of its base triangle, voxels; > 0
    double maxNormalDeviationDegrees = 75.0; ///< fine vertex normal within this of its base triangle's (0..180)
    double maxTurnDegrees = 50.0;         ///< a collapse turns no triangle's normal by more (0..180)
    double minAngleDegrees = 20.0;        ///< new triangles keep a smallest angle >= min(this, the worst they
                                          ///< replace) (0..60)
    /// try the full-edge collapse to the fine point nearest the edge midpoint before the two half-edge
    /// collapses (better-shaped base, fewer folds in the output: docs/TOPOLOGY_PATH.md); false = half-edge only
    bool fullEdgeCollapses = true;
    int maxValence = 10;                  ///< the kept vertex has at most this many neighbours (>= 4)
    int passes = 3;                       ///< sweeps over all edges (a refused edge is retried next sweep), >= 1
    int flipRounds = 3;                   ///< valence-improving edge flips of the base after collapsing, >= 0
    /// tangential smoothing rounds of the base after collapsing: a base vertex moves towards its neighbours'
    /// centroid onto the fine surface when that widens its fan's smallest angle and keeps the map, >= 0
    int smoothRounds = 4;
    /// queue entries the collapse loop evaluates at once (in parallel, read-only), >= 1; the result is that
    /// of the one-at-a-time loop (1) for any value, only the time depends on it (hand level set, MC + base
    /// map + topology fit, 2 threads: 1 4.2-5.1 s, 8 3.6 s, 16 3.5-3.6 s, 32 3.5-3.6 s, 64 3.7-3.8 s)
    int batch = 16;
    /// the first sweep of the collapses runs in parallel over a grid of up to this many blocks along the
    /// fine mesh's longest box axis, at least minBlockVoxels each, and as many of about that size along the
    /// other axes as fit (base_map.cpp blockSweep()), each block collapsing the edges whose region it holds,
    /// then the global loop the rest; 0 or 1 = the global loop alone. The result depends on these values,
    /// never on the thread count. (>= 0)
    int parallelBlocks = 3;
    /// smallest block edge, voxels (> 0): on small surfaces the block borders, which the global loop takes
    /// last, are a large share and the base gets worse (soak seeds 1..300 at 10-15 voxel blocks: 17% more
    /// vertices left off S^0 and 26% more folded edges by the topology path); 64 leaves every surface under
    /// 128 voxels across to the global loop
    double minBlockVoxels = 64.0;
    /// > 1: stop after the first sweep when the base is still above this multiple of the target (the surface
    /// does not coarsen under the bounds: noisy scans), and return an empty map with BaseMapStats::stalled
    /// set, without the flips, smoothing and patches; 0 = always finish (>= 0, not in (0, 1])
    double giveUpAboveTarget = 0.0;
};

struct BaseMapStats
{
    size_t fineTriangles = 0, baseTriangles = 0, baseVertices = 0;
    size_t targetTriangles = 0; ///< the count the collapses aimed at (at least 4)
    size_t collapses = 0, flips = 0, smoothed = 0;
    size_t blockCollapses = 0;  ///< of the collapses, those of the parallel block sweep (BaseMapOptions::parallelBlocks)
    size_t rejectedLink = 0;    ///< link condition or valence
    size_t rejectedShape = 0;   ///< turn, fold, small angle, long edge
    size_t rejectedMap = 0;     ///< a fine vertex would be too far from (or facing away from) the base
    double maxAssignedDistance = 0.0; ///< world units: farthest fine vertex from its base triangle
    double seconds = 0.0;
    bool stalled = false; ///< given up (BaseMapOptions::giveUpAboveTarget): the map is empty
};

/// The base mesh and the map. Base triangle indices are those of `base.triangles`.
struct BaseMap
{
    Mesh fine;                             ///< the fine surface (as given)
    Mesh base;                             ///< closed, manifold, oriented; vertices on the fine mesh
    std::vector<int> baseVertexFine;       ///< the fine vertex each base vertex stems from (a base vertex moved
                                           ///< by a full-edge collapse or smoothing is elsewhere on the fine mesh)
    std::vector<int> fineFace;             ///< base triangle of each fine vertex (for a base vertex not moved by
                                           ///< smoothing, the first of its fan)
    std::vector<std::array<double, 3>> fineBary; ///< barycentric coordinates of the fine vertex's closest
                                           ///< point in its base triangle
    std::vector<int> patchOffset;          ///< CSR over base triangles: patch of T = patchTris[offset[T]..offset[T+1])
    std::vector<int> patchTris;            ///< fine triangle indices
    /// The search structure of closest_on_patches(), filled by build_base_map() (which orders each patch's
    /// triangles spatially); empty (a map built by hand) = every triangle is measured. Boxes are (low, high
    /// corner), world units: one per patchTris entry's fine triangle, and one per chunk of kPatchChunk
    /// consecutive entries of a patch (CSR over base triangles: chunks of T =
    /// patchChunkBoxes[patchChunkOffset[T]..patchChunkOffset[T+1]), the last one of a patch may be shorter).
    std::vector<std::array<Vec3, 2>> patchBoxes;
    std::vector<int> patchChunkOffset;
    std::vector<std::array<Vec3, 2>> patchChunkBoxes;
};

/// Patch triangles per chunk box of BaseMap::patchChunkBoxes.
constexpr int kPatchChunk = 8;

/// Build the base mesh and map from a closed, manifold, oriented fine mesh (throws InputError otherwise,
/// OptionError for options out of range). The base has the fine mesh's components and genus; its vertices
/// lie on the fine mesh.
BaseMap build_base_map(const Mesh& fine, const BaseMapOptions& options = {}, BaseMapStats* stats = nullptr);

/// Closest point to p on the union of the patches of the listed base triangles (world units). Writes the
/// fine triangle it lies in to *fineTriangle when given (the nearest, the lowest index among equally near
/// ones). Thread-safe (read-only). Cost: one box test per chunk of the patches, point-triangle tests only in
/// the chunks and triangles whose box is nearer than the best so far (BaseMap::patchBoxes; measured on the
/// hand level set: 29 chunk boxes, 33 triangle boxes and 7.7 point-triangle tests a call, where measuring
/// every triangle was 226).
Vec3 closest_on_patches(const BaseMap& map, const int* baseTriangles, int count, const Vec3& p,
                        int* fineTriangle = nullptr);

} // namespace vdb_isofit
