#pragma once
/// @file base_mesh.h
/// The base mesh (paper section 3): marching cubes on the coarsest level f^L at the iso-value, made a
/// closed, consistently oriented 2-manifold.
///
/// Steps:
///  1. openvdb::tools::volumeToMesh(phi, iso 0, adaptivity 0): quads (and no triangles at adaptivity 0);
///     when samples equal the iso-value exactly, the iso is shifted by a tiny delta (1e-4 of the field's
///     range) so that they count as inside and volumeToMesh emits no coincident points;
///  2. vertices welded (exact duplicate positions share one index);
///  3. each quad split along its shorter diagonal (the other one when that would give a zero-area
///     triangle); winding reversed, because volumeToMesh winds its polygons inward for our convention
///     (phi < 0 inside), so that normals point out of the material (positive enclosed volume);
///  4. triangles with a repeated vertex are dropped (each is balanced on its own: dropping it opens no
///     hole) and coincident opposite triangle pairs cancel;
///  5. manifold repair. Every edge with more than two triangles is resolved by sorting its triangles by
///     angle around the edge and pairing each triangle with its neighbour across the *material* wedge, so
///     material that touches along an edge is separated (the choice marching-cubes tables make for
///     diagonally touching voxels). Then around every vertex the triangles are grouped into fans by
///     walking the edge pairings; a vertex with more than one fan (an edge split above, or a pinch where
///     two sheets touch at a point) gets one copy per fan, and every copy moves by copyOffsetVoxels
///     towards the centroid of its own fan's ring, so that no triangle degenerates and the copies are
///     geometrically distinct. The result's every edge has two triangles and every vertex link is one
///     cycle;
///  6. zero-area triangles (areas below minAreaVoxels2) are removed without opening holes: the shortest
///     edge is collapsed (when short) or the longest edge is flipped (a cap), each edit checked locally.
///
/// Units: phi in the normalized convention of field.h (phi < 0 inside, iso 0); points in world units.
/// Cost: O(voxels of the narrow band) for step 1, O(triangles log triangles) for the rest; serial after
/// volumeToMesh (itself TBB-parallel and deterministic), so the result does not depend on the threads.

#include "vdb_isofit/mesh.h"

#include <openvdb/openvdb.h>

#include <cstddef>

namespace vdb_isofit {

struct BaseMeshOptions
{
    double isoValue = 0.0;           ///< iso-value of phi, phi units; 0 for the normalized field
    double copyOffsetVoxels = 0.02;  ///< how far copies of a split vertex move apart, voxels of phi; (0, 0.25]
    double minAreaVoxels2 = 1e-8;    ///< triangles below this area (voxels^2 of phi) count as degenerate; >= 0
};

struct BaseMeshStats
{
    size_t rawQuads = 0;             ///< polygons from volumeToMesh
    size_t rawTriangles = 0;         ///< after the quad split, before any repair
    size_t rawVertices = 0;
    double isoShift = 0.0;           ///< phi units: iso + isoShift was meshed (non-zero when samples hit iso)
    size_t weldedVertices = 0;       ///< exact duplicates merged
    size_t droppedRepeated = 0;      ///< triangles with a repeated vertex dropped
    size_t cancelledPairs = 0;       ///< coincident opposite triangle pairs removed
    size_t repairedEdges = 0;        ///< edges that had more than two triangles
    size_t repairedVertices = 0;     ///< vertices that had more than one fan (split into copies)
    size_t vertexCopies = 0;         ///< copies created by the repair
    size_t degenerateFixed = 0;      ///< zero-area triangles removed by a collapse or flip
    size_t triangles = 0;            ///< final
    size_t vertices = 0;             ///< final
    double seconds = 0.0;
};

/// Marching-cubes base mesh of {phi = isoValue} (phi normalized, phi < 0 inside), closed, 2-manifold,
/// outward-oriented; vertexLevel all 0. Throws NoSurfaceError when the surface is empty, InputError for a
/// non-uniform or non-linear transform, OptionError for options out of range, InternalError if the
/// repair cannot close the mesh (a bug). Paper section 3.
Mesh extract_base_mesh(const openvdb::FloatGrid& phi, const BaseMeshOptions& options = {},
                       BaseMeshStats* stats = nullptr);

/// Steps 2-6 above on a polygon soup already wound outward (exposed for tests and for other meshers):
/// weld, drop repeated, cancel, repair, remove degenerate triangles. `voxelSize` (world units) scales
/// the offsets and area thresholds.
Mesh make_manifold(const std::vector<Vec3>& points, const std::vector<Tri>& triangles, double voxelSize,
                   const BaseMeshOptions& options = {}, BaseMeshStats* stats = nullptr);

} // namespace vdb_isofit
