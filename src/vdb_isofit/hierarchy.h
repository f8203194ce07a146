#pragma once
/// @file hierarchy.h
/// The red-green refinement hierarchy over a base mesh: the semi-regular structure of the output
/// (paper section 4.3; red-green triangulations after Bank et al. and Verfuerth, refs [1,25,26]).
///
/// Every base triangle is the root of a quadtree of red triangles. A red split (1 to 4) inserts the three
/// edge midpoints, shared with the neighbours. The forest is kept balanced: two leaf triangles that share an
/// edge differ by at most one level (splitting a triangle first splits coarser neighbours). Where a leaf
/// meets a finer neighbour, the hanging vertex is removed by green closure (the leaf is bisected into 2, 3
/// or 4 temporary triangles); green triangles are never split themselves: they are undone and their parent is
/// split red. The leaf mesh is therefore always closed, manifold, oriented and crack-free.
///
/// Vertices are append-only: a vertex index never changes, so per-vertex data (positions moved by the
/// fitting stages) survives refinement. Triangle indices of the leaf mesh change at every refine().
/// Topology edits are serial and in a fixed order, hence deterministic.

#include "vdb_isofit/mesh.h"

#include <memory>
#include <vector>

namespace vdb_isofit {

struct SplitStats
{
    size_t requested = 0;      ///< leaf triangles asked to split
    size_t redSplits = 0;      ///< red 1-to-4 splits done, including those forced by balancing
    size_t forcedByBalance = 0;///< red splits done only to keep the forest balanced
    size_t newVertices = 0;    ///< edge midpoints inserted
    size_t greenTriangles = 0; ///< green closure triangles in the new leaf mesh
    size_t closureSplits = 0;  ///< red splits of leaves that had all three edge midpoints (instead of
                               ///< green 1-to-4 closure); included in redSplits
};

class Hierarchy
{
public:
    /// Take a closed, manifold, oriented base mesh (throws InputError otherwise).
    explicit Hierarchy(const Mesh& base);
    ~Hierarchy();
    Hierarchy(Hierarchy&&) noexcept;
    Hierarchy& operator=(Hierarchy&&) noexcept;

    /// The current leaf mesh (red leaves plus green closure). points are the live vertex positions;
    /// vertexLevel holds each vertex's creation level.
    const Mesh& mesh() const;
    /// Mutable vertex positions (same array as mesh().points); the fitting stages move vertices here.
    std::vector<Vec3>& points();

    /// Red level of leaf triangle t of mesh(); for a green triangle, its parent's level.
    int level(int t) const;
    /// True if leaf triangle t is a green closure triangle.
    bool isGreen(int t) const;
    /// Index of the base-mesh triangle that leaf triangle t descends from.
    int baseTriangle(int t) const;
    /// Deepest red level present.
    int maxLevel() const;
    /// The base mesh as given.
    const Mesh& baseMesh() const;

    /// Split the given leaf triangles of mesh() red (a green triangle asks its parent to be split),
    /// balance, and close with green triangles. New vertices are placed at edge midpoints.
    /// Returns the stats; newVertices() lists the vertices it created. Cost O(affected triangles).
    SplitStats split(const std::vector<int>& leafTriangles);
    /// Split every leaf red (one uniform step: the red triangle count is multiplied by exactly 4).
    SplitStats splitAll();
    /// Vertices created by the last split()/splitAll().
    const std::vector<int>& newVertices() const;

    /// The midpoint vertex inserted on the edge (a, b) (either order), or -1 if that edge was never
    /// split. In a crack-free leaf mesh no leaf edge has a midpoint (that would be a hanging vertex).
    int midpoint(int a, int b) const;
    /// Number of red triangles in the forest (leaves and inner nodes).
    size_t redTriangleCount() const;

private:
    struct Impl;
    std::unique_ptr<Impl> mImpl;
};

} // namespace vdb_isofit
