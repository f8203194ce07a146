#include "vdb_isofit/bvh.h"

#include <tbb/parallel_invoke.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

namespace vdb_isofit {

namespace {

/// Nodes of the median-split subtree over n triangles (leaves of up to 4): fixed by n alone, so every
/// subtree's node ids are known before it is built and the halves can be built in parallel.
size_t subtree_nodes(size_t n)
{
    if (n <= 4) return 1;
    return 1 + subtree_nodes(n / 2) + subtree_nodes(n - n / 2);
}

} // namespace

TriangleBvh::Box::Box() : lo(std::numeric_limits<double>::max()), hi(-std::numeric_limits<double>::max()) {}

void TriangleBvh::Box::add(const Vec3& p)
{
    for (int d = 0; d < 3; ++d) {
        lo[d] = std::min(lo[d], p[d]);
        hi[d] = std::max(hi[d], p[d]);
    }
}

void TriangleBvh::Box::add(const Box& b)
{
    add(b.lo);
    add(b.hi);
}

double TriangleBvh::Box::dist2(const Vec3& p) const
{
    double s = 0;
    for (int d = 0; d < 3; ++d) {
        const double e = p[d] < lo[d] ? lo[d] - p[d] : (p[d] > hi[d] ? p[d] - hi[d] : 0.0);
        s += e * e;
    }
    return s;
}

TriangleBvh::TriangleBvh(const std::vector<Vec3>& points, const std::vector<Tri>& triangles)
    : mPoints(points), mTriangles(triangles)
{
    const size_t n = triangles.size();
    mOrder.resize(n);
    std::iota(mOrder.begin(), mOrder.end(), 0);
    mBoxes.resize(n);
    mCentroids.resize(n);
    for (size_t t = 0; t < n; ++t) {
        const Tri& tri = triangles[t];
        for (int k = 0; k < 3; ++k) mBoxes[t].add(points[tri[k]]);
        mCentroids[t] = (points[tri[0]] + points[tri[1]] + points[tri[2]]) / 3.0;
    }
    if (n > 0) {
        mNodes.resize(subtree_nodes(n));
        build(0, n, 0);
    }
}

void TriangleBvh::build(size_t begin, size_t end, size_t id)
{
    Box box, cbox;
    for (size_t i = begin; i < end; ++i) {
        box.add(mBoxes[mOrder[i]]);
        cbox.add(mCentroids[mOrder[i]]);
    }
    mNodes[id].box = box;
    if (end - begin <= 4) {
        mNodes[id].first = int(begin);
        mNodes[id].count = int(end - begin);
        return;
    }
    const Vec3 ext = cbox.hi - cbox.lo;
    const int axis = ext[0] >= ext[1] && ext[0] >= ext[2] ? 0 : (ext[1] >= ext[2] ? 1 : 2);
    const size_t mid = begin + (end - begin) / 2;
    // Ties by index, so the tree (and which of two equidistant triangles a query returns) does not depend
    // on the standard library's nth_element.
    std::nth_element(mOrder.begin() + begin, mOrder.begin() + mid, mOrder.begin() + end, [&](int a, int b) {
        return mCentroids[a][axis] < mCentroids[b][axis] || (mCentroids[a][axis] == mCentroids[b][axis] && a < b);
    });
    const size_t l = id + 1, r = id + 1 + subtree_nodes(mid - begin);
    mNodes[id].left = int(l);
    mNodes[id].right = int(r);
    // The halves touch disjoint ranges of mOrder and of mNodes: the same tree for any thread count.
    if (end - begin > 8192)
        tbb::parallel_invoke([&] { build(begin, mid, l); }, [&] { build(mid, end, r); });
    else {
        build(begin, mid, l);
        build(mid, end, r);
    }
}

template <class Visit>
void TriangleBvh::descend(const Vec3& p, double& r2, Visit&& visit) const
{
    if (mNodes.empty()) return;
    // Depth is at most ~log2(n/4) + 1 for a median split, and the stack holds at most one pending sibling
    // per level: 128 covers any mesh that fits in memory.
    int stack[128];
    int top = 0;
    stack[top++] = 0;
    while (top > 0) {
        const Node& node = mNodes[stack[--top]];
        if (node.box.dist2(p) > r2) continue;
        if (node.count > 0) {
            for (int i = node.first; i < node.first + node.count; ++i)
                if (visit(mOrder[i], r2)) return;
            continue;
        }
        // Push the farther child first so the nearer one is searched first.
        const double dl = mNodes[node.left].box.dist2(p), dr = mNodes[node.right].box.dist2(p);
        if (dl < dr) {
            if (dr <= r2) stack[top++] = node.right;
            stack[top++] = node.left;
        } else {
            if (dl <= r2) stack[top++] = node.left;
            stack[top++] = node.right;
        }
    }
}

bool TriangleBvh::anyWithin(const Vec3& p, double r) const
{
    double r2 = r * r;
    bool found = false;
    descend(p, r2, [&](int t, double& bound2) {
        if (mBoxes[t].dist2(p) > bound2) return false;
        const Tri& tri = mTriangles[t];
        found = (closest_on_triangle(p, mPoints[tri[0]], mPoints[tri[1]], mPoints[tri[2]]) - p).lengthSqr() <= bound2;
        return found;
    });
    return found;
}

int TriangleBvh::nearest(const Vec3& p, double maxDistance, double& distance) const
{
    double best2 = std::isfinite(maxDistance) ? maxDistance * maxDistance : std::numeric_limits<double>::infinity();
    int bestTri = -1;
    descend(p, best2, [&](int t, double& bound2) {
        const Tri& tri = mTriangles[t];
        const double d2 = (closest_on_triangle(p, mPoints[tri[0]], mPoints[tri[1]], mPoints[tri[2]]) - p).lengthSqr();
        // ties by index: the same triangle whatever the traversal order
        if (d2 < bound2 || (d2 == bound2 && (bestTri < 0 || t < bestTri))) {
            bound2 = d2;
            bestTri = t;
        }
        return false;
    });
    if (bestTri >= 0) distance = std::sqrt(best2);
    return bestTri;
}

double TriangleBvh::distance(const Vec3& p) const
{
    double d = std::numeric_limits<double>::infinity();
    nearest(p, std::numeric_limits<double>::infinity(), d);
    return d;
}

} // namespace vdb_isofit
