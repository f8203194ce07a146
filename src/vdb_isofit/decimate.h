#pragma once
/// @file decimate.h
/// Base mesh clean-up after marching cubes (paper section 3, Fig. 5). Beyond the paper, improve.h makes
/// the shapes better and coarsen.h coarsens a fine base mesh; the edit kernel they share is mesh_edit.h.
///
/// decimate(): the paper's two-pass short-edge removal with threshold alpha * 2^L h:
///   pass 1: every triangle whose three edges are all short is replaced by one vertex at its barycentre;
///   pass 2: the remaining short edges collapse to their midpoints, shortest first.
/// A collapse that would break the closed oriented 2-manifold (link condition, valence < 3, duplicate
/// triangles), create a degenerate triangle, turn a triangle's normal by more than maxNormalChangeDegrees
/// or fold an edge (maxFoldDegrees) is skipped (rolled back) and counted. The order is fixed (sorted by
/// length, ties by vertex index), so the result does not depend on the thread count (the stage is serial:
/// base meshes are small, O(triangles log triangles)).
///
/// Measured (level sets at h = 1, 16^3..32^3 voxels, alpha 0.5): sphere 1.6-6.1%, torus 1.5-6.0%, thin
/// shell 2.1-4.3% fewer triangles -- well below the paper's ~20%, because OpenVDB's mesher places one
/// vertex per voxel (dual, not edge-crossing vertices), so tiny corner-cut triangles are rare.
///
/// Takes and returns a closed, manifold, consistently oriented mesh (see mesh.h).

#include "vdb_isofit/mesh.h"

#include <cstddef>

namespace vdb_isofit {

/// Options of decimate(). Lengths are in voxels of the level the base mesh came from (voxelSize).
struct DecimateOptions
{
    double alpha = 0.5;                  ///< short-edge threshold in voxels of that level (paper: 0.5); > 0
    double voxelSize = 1.0;              ///< 2^L h, world units, of the level the base mesh came from; > 0
    double maxNormalChangeDegrees = 60.0; ///< a collapse may turn a triangle's normal by at most this (0..180)
    /// no collapse leaves an edge of a changed triangle folded (normals more than this apart), degrees
    /// (90..180]; as ImproveOptions::maxFoldDegrees
    double maxFoldDegrees = 120.0;
    double minAreaVoxels2 = 1e-8;        ///< triangles below this area (voxels^2 of that level) are degenerate
};

struct DecimateStats
{
    size_t trianglesBefore = 0;
    size_t trianglesAfter = 0;
    size_t verticesBefore = 0;
    size_t verticesAfter = 0;
    size_t pass1Collapses = 0;   ///< triangles replaced by their barycentre
    size_t pass2Collapses = 0;   ///< edges collapsed to their midpoint
    size_t pass1Skipped = 0;     ///< short triangles kept because removing them would break the mesh
    size_t pass2Skipped = 0;     ///< short edges kept for the same reason
    double seconds = 0.0;
};

/// Two-pass short-edge decimation (paper section 3). Precondition: `mesh` is closed, manifold, oriented
/// (throws InternalError otherwise); OptionError for options out of range. Keeps vertexLevel (all 0).
DecimateStats decimate(Mesh& mesh, const DecimateOptions& options = {});

} // namespace vdb_isofit
