#pragma once
/// @file coarsen.h
/// Topology-preserving, error-bounded coarsening of a fine marching-cubes mesh (beyond the paper: the
/// base mesh of a pyramid cut to one level). Takes and returns a closed, manifold, consistently oriented
/// mesh (see mesh.h).

#include "vdb_isofit/mesh.h"

#include <openvdb/openvdb.h>

#include <cstddef>

namespace vdb_isofit {

/// Options of coarsen_base_mesh(). Lengths in voxels of the level of `phi` (its voxel size).
struct CoarsenOptions
{
    double targetEdgeVoxels = 3.0;        ///< edges shorter than this are collapse candidates; > 0
    double maxEdgeVoxels = 4.5;           ///< no collapse creates an edge longer than this; >= target
    double maxErrorVoxels = 0.3;          ///< every face sample of a new triangle within this first-order
                                          ///< distance |phi|/|grad phi| of {phi = 0}; > 0
    double maxNormalChangeDegrees = 60.0; ///< a new triangle turns its normal by at most this (0..180)
    double maxGradientAngleDegrees = 60.0; ///< and its normal is within this of grad phi at its centroid (0..180)
    double minAngleDegrees = 15.0;        ///< new triangles keep a smallest angle of at least
                                          ///< min(this, the worst one they replace) (0..60)
    int maxValence = 10;                  ///< the merged vertex has at most this many neighbours (>= 4)
    int passes = 3;                       ///< sweeps over all edges (each re-queues what changed); >= 1
    int newtonSteps = 4;                  ///< pull-back steps onto {phi = 0} for the merged vertex; >= 0
    /// true: half-edge collapses (the merged vertex takes one endpoint's position, so every vertex stays an
    /// input vertex); false: the midpoint pulled onto {phi = 0}
    bool keepInputVertices = false;
    double minAreaVoxels2 = 1e-4;         ///< triangles below this area (voxels^2) are degenerate; > 0
};

struct CoarsenStats
{
    size_t trianglesBefore = 0, trianglesAfter = 0;
    size_t collapses = 0;
    size_t rejectedLink = 0;     ///< collapses refused by the link condition or a valence limit
    size_t rejectedShape = 0;    ///< ... by a normal turn, a fold, a small angle or a long edge:
    size_t rejectedTurn = 0;     ///<     of which by a normal turn or a fold
    size_t rejectedAngle = 0;    ///<     by a small angle
    size_t rejectedLong = 0;     ///<     by a long edge
    size_t rejectedError = 0;    ///< ... because a face sample would leave the error bound
    double seconds = 0.0;
};

/// Topology-preserving, error-bounded coarsening of a fine (marching-cubes) mesh of {phi = 0} (beyond the
/// paper: for a pyramid the topology guard cut to one level, where the base mesh is as fine as marching
/// cubes and the hierarchy has nothing to refine). Edges shorter than targetEdgeVoxels collapse, shortest
/// first, to their midpoint pulled onto {phi = 0}, unless the collapse breaks the link condition (so the
/// components and genus are kept exactly), or a new triangle would turn its normal beyond the bound, fold
/// against a neighbour, get a small angle or a long edge, or have a face sample (edge midpoints, centroid,
/// the (4,1,1)/6 points) farther than maxErrorVoxels from the surface. The error bound makes the result
/// adaptive: where the surface bends (sulci, thin walls) edges stay short. Every check is done before the
/// edit (nothing is rolled back). Serial, fixed order (length, then vertex indices): deterministic.
/// Cost O(triangles log triangles) plus ~20 trilinear samples per tried collapse.
CoarsenStats coarsen_base_mesh(Mesh& mesh, const openvdb::FloatGrid& phi, const CoarsenOptions& options = {});

} // namespace vdb_isofit
