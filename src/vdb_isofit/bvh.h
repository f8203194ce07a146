#pragma once
/// @file bvh.h
/// Nearest-triangle queries on a triangle mesh: a median-split bounding-volume hierarchy (leaves of up to
/// 4 triangles) with best-first descent and box-distance pruning, and the exact point-triangle distance
/// (Ericson, Real-Time Collision Detection, 5.1.5). Used by the coverage stage (coverage.h) and by the
/// benchmark's mesh comparison (bench/mesh_compare.cpp). OpenVDB has no triangle BVH (its
/// MeshToVolume rasterizes; a band of the mesh's distance would cost a volume per query round).

#include "vdb_isofit/mesh.h"

#include <vector>

namespace vdb_isofit {

/// Closest point on triangle abc to p: exact, by Voronoi regions of the triangle (Ericson, Real-Time
/// Collision Detection, 5.1.5). Inline: the coverage guard and the base map's assignments call it in their
/// innermost loops.
inline Vec3 closest_on_triangle(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c)
{
    const Vec3 ab = b - a, ac = c - a, ap = p - a;
    const double d1 = ab.dot(ap), d2 = ac.dot(ap);
    if (d1 <= 0 && d2 <= 0) return a;
    const Vec3 bp = p - b;
    const double d3 = ab.dot(bp), d4 = ac.dot(bp);
    if (d3 >= 0 && d4 <= d3) return b;
    const double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) return a + ab * (d1 / (d1 - d3));
    const Vec3 cp = p - c;
    const double d5 = ab.dot(cp), d6 = ac.dot(cp);
    if (d6 >= 0 && d5 <= d6) return c;
    const double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) return a + ac * (d2 / (d2 - d6));
    const double va = d3 * d6 - d5 * d4;
    if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    const double denom = 1.0 / (va + vb + vc);
    return a + ab * (vb * denom) + ac * (vc * denom);
}

/// BVH over the triangles of a mesh (positions and triangles are read at construction and by the
/// queries: both must outlive the BVH and not change). Queries are const and thread-safe.
/// Cost: build O(n log n), the halves of large subtrees in parallel (the same tree for any thread count);
/// a query O(log n) for points near the surface.
class TriangleBvh
{
public:
    TriangleBvh(const std::vector<Vec3>& points, const std::vector<Tri>& triangles);
    explicit TriangleBvh(const Mesh& m) : TriangleBvh(m.points, m.triangles) {}

    /// Distance from p to the mesh, world units (infinity for an empty mesh).
    double distance(const Vec3& p) const;

    /// Nearest triangle to p within maxDistance (world units; infinity: unbounded): its index, or -1 when
    /// no triangle is that close. `distance` receives its distance (unchanged when -1). A finite bound
    /// prunes the search to the boxes within it: the cheap query for "is anything within r".
    int nearest(const Vec3& p, double maxDistance, double& distance) const;

    /// True when some triangle is within r (world units) of p: the search stops at the first one.
    bool anyWithin(const Vec3& p, double r) const;

private:
    struct Box
    {
        Vec3 lo, hi;
        Box();
        void add(const Vec3& p);
        void add(const Box& b);
        double dist2(const Vec3& p) const;
    };
    struct Node
    {
        Box box;
        int left = -1, right = -1, first = 0, count = 0;
    };
    void build(size_t begin, size_t end, size_t id);
    /// Best-first descent over the nodes whose boxes are within sqrt(r2) of p; visit(triangle, r2) may
    /// shrink r2 (a nearer hit) and returns true to stop.
    template <class Visit> void descend(const Vec3& p, double& r2, Visit&& visit) const;

    const std::vector<Vec3>& mPoints;
    const std::vector<Tri>& mTriangles;
    std::vector<int> mOrder;
    std::vector<Box> mBoxes;
    std::vector<Vec3> mCentroids;
    std::vector<Node> mNodes;
};

} // namespace vdb_isofit
