#pragma once
/// @file mc_topology.h
/// The topology of OpenVDB's marching-cubes surface (tools::volumeToMesh, adaptivity 0) counted from its
/// cells, without building the mesh: per connected component the vertices, edges and faces of the polygon
/// mesh volumeToMesh would return, its area and the bounds of its vertices.
///
/// volumeToMesh at adaptivity 0 is a dual mesher: every cell (voxel ijk with corners ijk + {0,1}^3) that it
/// marks gets one vertex per edge group of its sign configuration (sEdgeGroupTable, after its correction
/// of ambiguous faces shared with a neighbour), and every sign-change edge whose four surrounding cells are
/// marked gets one quad joining, in each of them, the vertex of the group holding that edge. So, without
/// any polygon list:
///   F = emitted quads (one per sign-change grid edge with its four cells marked);
///   V = vertices (cell, group) used by some quad (a marked cell's group whose edges all lack a quad, at
///       the rim of the marked region, is not in the mesh);
///   E = per cell face shared by two marked cells, the distinct (group, group) pairs of the quads of its
///       grid edges (each such pair is one polygon edge; two quads share it on a closed surface, one at a
///       hole, more where two cells resolve a face's ambiguity differently);
///   chi = V - E + F, exactly the old V - E + F of the polygon mesh (tests/test_mc_topology.cpp compares
///   both on white noise, level sets and tiled grids).
/// Which cells are marked and their corrected signs come from OpenVDB's own first two steps
/// (volume_to_mesh_internal::identifySurfaceIntersectingVoxels and computeAuxiliaryData, the functions
/// volumeToMesh calls), so the activity and tile rules are OpenVDB's by construction; what is skipped is
/// computing and storing the points and polygons and, in the caller, sorting the polygon edges.
/// Components: union-find over the vertices, joined by the quads; quads whose four cells lie in one leaf
/// are joined in parallel over leaves (each leaf's vertices are a contiguous range), the rest serially in
/// leaf order. Areas: each quad's area split along the 0-2 diagonal of the quad as volumeToMesh returns it
/// (its orientation: cells whose corner 0 is inside, INSIDE before the ambiguity correction, emit their x
/// and y quads reversed and their z quads not, so the diagonal is v1-v3 or v0-v2 of the cell order; the
/// wrong one changes a component's area by up to 0.44% on white noise, whose quads are far from planar),
/// from the vertex positions volumeToMesh computes (the average of its group's edge crossings), summed per
/// owning cell, then per component in vertex order: the same sums for any thread count. Quads are emitted
/// where volumeToMesh's own XEDGE/YEDGE/ZEDGE cell flags say so.

#include <openvdb/openvdb.h>

#include <cstdint>
#include <vector>

namespace vdb_isofit {

/// One connected component of the marching-cubes polygon mesh.
struct McComponent
{
    int64_t vertices = 0;  ///< polygon-mesh vertices (used by some quad)
    int64_t edges = 0;     ///< distinct polygon edges
    int64_t faces = 0;     ///< quads
    double area = 0.0;     ///< index units of the grid (voxels^2), quads split along their returned 0-2 diagonal
    openvdb::BBoxd bounds; ///< index space of the grid: bounds of the component's vertices
    int64_t euler() const { return vertices - edges + faces; }
};

/// The components of volumeToMesh(g, iso, adaptivity 0), in the order of their first vertex in
/// volumeToMesh's point order.
struct McSurface
{
    std::vector<McComponent> components;
    size_t quads = 0;  ///< all quads (volumeToMesh gives no triangles at adaptivity 0)
};

/// Count the marching-cubes surface of {g = iso} as volumeToMesh(g, ..., iso, 0.0) would mesh it (inside is
/// g < iso, the level-set convention; see with_marching_cubes_input() in volume.h for how a density is
/// handed over). Parallel over leaves; the result does not depend on the thread count.
/// Cost: OpenVDB's cell marking (O(active voxels)) plus O(surface cells); memory ~40 bytes per vertex.
McSurface count_mc_surface(const openvdb::FloatGrid& g, double iso);

} // namespace vdb_isofit
