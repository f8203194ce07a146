#pragma once
/// @file coverage.h
/// Two-sided coverage of S^0 (beyond the paper): which parts of S^0 the mesh does not follow, and a guard
/// that keeps the base improvement and the relaxation from losing them.
///
/// The fit measures and refines one way only, from the mesh to S^0 (face samples, refine.h): a narrow gap
/// of S^0 (a sulcus, a slot) that the base-mesh improvement or the relaxation bridged leaves a mesh lying
/// on or near S^0 everywhere, with no face sample off the surface, while the gap's bottom is voxels away.
/// Measured on the MRI brain (one level): 0.56% of the primal marching-cubes reference's area farther than
/// a voxel from the output, up to 4.4 voxels, while the output's own face samples were within 1.07 voxels
/// of S^0. OpenVDB's mesher and marching cubes miss none of it: their vertices are (near) the sign changes.
///
/// Those sign changes are the samples here: surface_crossings() lists every point where trilinear phi^0
/// changes sign on a voxel edge (they lie on S^0 exactly: trilinear phi is linear along an edge). Stages
/// that move vertices along S^0 (the base-mesh improvement's edits, the fit's relaxation and fold repair at
/// level 0) refuse or undo an edit that leaves a crossing its star covered uncovered (CoverageGuard,
/// undo_uncovering()); measure_coverage() counts what is left, the other side of the error. A guard rather
/// than a repair afterwards: snapping vertices of a bridged gap back onto the crossings (tried: split the
/// nearest triangles, move the nearest vertex onto the farthest miss) folded the stars or was refused (MRI
/// brain: 3044 misses -> 359, 230 folded edges, 103 failed projections).

#include "vdb_isofit/field.h"
#include "vdb_isofit/mesh.h"

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

namespace vdb_isofit {

/// How well a mesh covers S^0: the crossings farther than a bound from it (measure_coverage()).
struct CoverageStats
{
    size_t crossings = 0;      ///< sign changes of phi^0 on voxel edges (the samples)
    size_t misses = 0;         ///< crossings farther than the bound from the mesh
    double maxMissVoxels = 0.0;///< the largest distance of a crossing to the mesh, voxels of level 0 (when
                               ///< misses > 0; else 0: below the bound)
    double seconds = 0.0;
};

/// Bucket size of the CrossingIndex the pipeline's guards use, world units: 2 voxels (a star and its bound
/// span 2-4).
inline double crossing_cell(double voxelSize) { return 2.0 * voxelSize; }

/// The crossings bucketed by voxel, for the local test of an edit (CoverageGuard). Immutable after build.
class CrossingIndex
{
public:
    /// `crossings` (world units) and `outward` (surface_crossings()) must outlive the index; `cell` is the
    /// bucket size, world units, > 0.
    CrossingIndex(const std::vector<Vec3>& crossings, const std::vector<Vec3>& outward, double cell);
    /// Calls f(i, position, outward) for every crossing i in a bucket overlapping the box [lo, hi] (world
    /// units): a superset of the crossings in the box, in ascending bucket, then index, order. The index
    /// keeps the positions and directions in that order, so a bucket is read from contiguous memory.
    template <class F> void forEachNear(const Vec3& lo, const Vec3& hi, F&& f) const
    {
        const long i0 = cellOf(lo[0]), i1 = cellOf(hi[0]), j0 = cellOf(lo[1]), j1 = cellOf(hi[1]);
        const long k0 = cellOf(lo[2]), k1 = cellOf(hi[2]);
        for (long i = i0; i <= i1; ++i)
            for (long j = j0; j <= j1; ++j)
                for (long k = k0; k <= k1; ++k) {
                    const long slot = find(i, j, k);
                    if (slot < 0) continue;
                    for (int n = mStart[size_t(slot)]; n < mStart[size_t(slot)] + mCount[size_t(slot)]; ++n)
                        f(mOrder[size_t(n)], mSortedX[size_t(n)], mSortedD[size_t(n)]);
                }
    }
    const std::vector<Vec3>& crossings() const { return *mCrossings; }
    const std::vector<Vec3>& outward() const { return *mOutward; }

private:
    long cellOf(double x) const { return long(std::floor(x / mCell)); }
    long find(long i, long j, long k) const;
    static uint64_t key(long i, long j, long k);
    // Fibonacci hashing: the product's high bits depend on every bit of the key (its low bits only on the
    // key's low bits, which are one axis)
    size_t slot(uint64_t k) const { return size_t((k * 0x9E3779B97F4A7C15ull) >> mShift); }
    const std::vector<Vec3>* mCrossings;
    const std::vector<Vec3>* mOutward;
    double mCell;
    std::vector<int> mOrder;            // crossing indices sorted by bucket
    std::vector<Vec3> mSortedX, mSortedD; // their positions and outward directions in that order
    std::vector<uint64_t> mKeys;        // open addressing, 0 = empty
    std::vector<int> mStart, mCount;    // per slot: range in mOrder
    size_t mMask = 0;
    int mShift = 60;
};

/// The local coverage test of a mesh edit: an edit that replaces triangles `before` by `after` (corner
/// positions) may not leave a crossing farther than `bound` from the mesh that was within `bound` of
/// the triangles it replaced (the region a fan covers is bounded by its link, which the edit keeps, so the
/// crossings it covered must be covered by the new fan). Used by the base-mesh improvement's edits
/// (improve.h, ImproveOptions::coverageBoundVoxels), the fit's level-0 relaxation (undo_uncovering(),
/// FitOptions::coverageBoundVoxels) and the fold repair (unfold.h). Thread-safe (const).
/// Cost per test: the crossings within the bound of `before`, each against a few triangles.
class CoverageGuard
{
public:
    using Corners = std::array<Vec3, 3>;
    /// `index` must outlive the guard; `bound` world units, > 0.
    CoverageGuard(const CrossingIndex& index, double bound) : mIndex(index), mBound(bound) {}
    /// True when every crossing within the bound of `before` is within the bound of `after`, counting for
    /// each crossing only the triangles that face its outward side (CrossingIndex::outward()).
    /// `moved` (world units, >= 0; infinity when unknown): the largest distance any corner moved between
    /// `before` and `after`, triangle for triangle in the same order; crossings closer than bound - moved
    /// to `before` are then accepted without measuring `after`.
    /// `failing` (optional): receives every crossing that fails (the test then does not stop at the first).
    bool keeps(const std::vector<Corners>& before, const std::vector<Corners>& after,
               double moved = std::numeric_limits<double>::infinity(), std::vector<int>* failing = nullptr) const;

private:
    const CrossingIndex& mIndex;
    double mBound;
};

/// Every sign change of phi^0 (normalized field, phi < 0 inside) on a voxel edge, as the point where
/// the edge's linear interpolation is 0, world units; in the order of phi's leaf nodes, then voxels.
/// Includes edges from a leaf to a tile or the background. Parallel over leaves, deterministic.
/// Cost O(voxels in leaves).
/// `outward` (optional) receives, per crossing, the unit world direction of its edge from the inside end to
/// the outside end (the surface's outward normal has a positive component along it). Linear transforms.
std::vector<Vec3> surface_crossings(const LevelField& level0, std::vector<Vec3>* outward = nullptr);
/// The same on a grid (normalized, phi < 0 inside), world units of its transform.
std::vector<Vec3> surface_crossings(const openvdb::FloatGrid& phi, std::vector<Vec3>* outward = nullptr);

/// Measure the coverage of S^0 by `mesh`: crossings (surface_crossings()) farther than `bound` (world
/// units, > 0) from it; `voxel` (world units) converts the maximum. Nearest triangles by a BVH (bvh.h), the
/// queries bounded by `bound` (cheap for the covered majority). Parallel, deterministic.
/// Cost O(triangles log triangles + crossings log triangles).
CoverageStats measure_coverage(const Mesh& mesh, const std::vector<Vec3>& crossings, double bound, double voxel);

/// The corners of v's star triangles (positions P; `adj` holds v's ring) into `out`, which is returned: the
/// `before`/`after` of CoverageGuard::keeps() for a move of v.
const std::vector<CoverageGuard::Corners>& star_corners(const Mesh& mesh, const Adjacency& adj,
                                                        const std::vector<Vec3>& P, int v,
                                                        std::vector<CoverageGuard::Corners>& out);

/// Undo the moves (positions `before` -> `points`) that uncovered a crossing: every vertex whose star
/// (its triangles, `adj` holds its ring) no longer covers a crossing within the guard's bound that it
/// covered with the positions `before` gets its star's vertices back to `before`, repeated until none is
/// left (at most 20 passes). Returns the vertices restored. The test is parallel, the restoring serial in
/// vertex order: deterministic. Cost O(moved vertices x crossings near a star x valence).
size_t undo_uncovering(const Mesh& mesh, const Adjacency& adj, std::vector<Vec3>& points,
                       const std::vector<Vec3>& before, const CoverageGuard& guard);

} // namespace vdb_isofit
