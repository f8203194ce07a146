/// @file coverage.cpp
/// Two-sided coverage of S^0 (coverage.h).
///
/// Why the sign changes as samples: they are marching cubes' vertices, so "every crossing within a voxel
/// of the mesh" is the reference-to-mesh half of the benchmark's two-sided error at the vertices of a
/// primal MC reference, and they cost one pass over phi^0's leaves (no meshing). Why a guard on each edit
/// and not a bound on the total drift: every edit leaves its vertices on S^0, so only a memory of S^0's
/// own samples sees a gap closing a little per round.

#include "vdb_isofit/coverage.h"

#include "vdb_isofit/bvh.h"
#include "vdb_isofit/errors.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <string>

namespace vdb_isofit {

std::vector<Vec3> surface_crossings(const LevelField& level0, std::vector<Vec3>* outward)
{
    if (!level0.phi) throw InternalError("surface_crossings: level without phi (a bug)");
    return surface_crossings(*level0.phi, outward);
}

std::vector<Vec3> surface_crossings(const openvdb::FloatGrid& grid, std::vector<Vec3>* outward)
{
    using Leaf = openvdb::FloatTree::LeafNodeType;
    std::vector<const Leaf*> leaves;
    leaves.reserve(grid.tree().leafCount());
    for (auto it = grid.tree().cbeginLeaf(); it; ++it) leaves.push_back(&*it);
    std::vector<std::vector<Vec3>> perLeaf(leaves.size());
    std::vector<std::vector<Vec3>> perLeafDir(leaves.size());
    // the world direction of each index axis (linear transforms: the same everywhere)
    Vec3 axisWorld[3];
    for (int axis = 0; axis < 3; ++axis) {
        openvdb::Vec3d e(0.0);
        e[axis] = 1.0;
        axisWorld[axis] = (grid.indexToWorld(e) - grid.indexToWorld(openvdb::Vec3d(0.0))).unitSafe();
    }
    tbb::parallel_for(tbb::blocked_range<size_t>(0, leaves.size(), 16), [&](const tbb::blocked_range<size_t>& r) {
        auto acc = grid.getConstAccessor();
        for (size_t li = r.begin(); li != r.end(); ++li) {
            const Leaf& leaf = *leaves[li];
            const openvdb::Coord origin = leaf.origin();
            std::vector<Vec3>& out = perLeaf[li];
            std::vector<Vec3>& dir = perLeafDir[li];
            auto emit = [&](const openvdb::Coord& a, float va, int axis, float vb) {
                // va at a, vb at a + e_axis, signs differ: the zero of the linear interpolation.
                openvdb::Vec3d p(a.x(), a.y(), a.z());
                p[axis] += double(va) / (double(va) - double(vb));
                out.push_back(grid.indexToWorld(p));
                dir.push_back(va < 0.0f ? axisWorld[axis] : -axisWorld[axis]);
            };
            // A leaf of one sign has crossings only on its faces (most leaves of a dense CT volume):
            // scan its values first and visit only its face voxels then.
            const float* data = leaf.buffer().data();
            bool neg = false, pos = false;
            for (openvdb::Index n = 0; n < Leaf::SIZE; ++n) (data[n] < 0.0f ? neg : pos) = true;
            const bool mixed = neg && pos;
            const int last = int(Leaf::DIM) - 1;
            for (openvdb::Index n = 0; n < Leaf::SIZE; ++n) {
                const openvdb::Coord ijk = leaf.offsetToGlobalCoord(n);
                const openvdb::Coord rel = ijk - origin;
                const bool face = rel.x() == 0 || rel.y() == 0 || rel.z() == 0 || rel.x() == last || rel.y() == last ||
                                  rel.z() == last;
                if (!mixed && !face) continue;
                const float a = data[n];
                for (int axis = 0; axis < 3; ++axis) {
                    openvdb::Coord up = ijk;
                    up[axis] += 1;
                    // Inside the leaf read its buffer; across its upper face, the neighbour (leaf, tile or
                    // background) through the accessor.
                    if (rel[axis] < last) {
                        if (mixed) {
                            const float b = data[Leaf::coordToOffset(up)];
                            if ((a < 0.0f) != (b < 0.0f)) emit(ijk, a, axis, b);
                        }
                    } else {
                        const float b = acc.getValue(up);
                        if ((a < 0.0f) != (b < 0.0f)) emit(ijk, a, axis, b);
                    }
                    // Across the lower face, only when no leaf is there (a leaf there emits that edge itself).
                    if (rel[axis] == 0) {
                        openvdb::Coord down = ijk;
                        down[axis] -= 1;
                        if (!acc.probeConstLeaf(down)) {
                            const float c = acc.getValue(down);
                            if ((c < 0.0f) != (a < 0.0f)) emit(down, c, axis, a);
                        }
                    }
                }
            }
        }
    });
    size_t total = 0;
    for (const auto& v : perLeaf) total += v.size();
    std::vector<Vec3> out;
    out.reserve(total);
    for (const auto& v : perLeaf) out.insert(out.end(), v.begin(), v.end());
    if (outward) {
        outward->clear();
        outward->reserve(total);
        for (const auto& v : perLeafDir) outward->insert(outward->end(), v.begin(), v.end());
    }
    return out;
}

uint64_t CrossingIndex::key(long i, long j, long k)
{
    // 21 bits per axis (cells of +-1M voxels), +1 so that no key is 0 (the empty slot)
    const uint64_t m = (uint64_t(1) << 21) - 1;
    return ((uint64_t(i) & m) | ((uint64_t(j) & m) << 21) | ((uint64_t(k) & m) << 42)) + 1;
}

CrossingIndex::CrossingIndex(const std::vector<Vec3>& crossings, const std::vector<Vec3>& outward, double cell)
    : mCrossings(&crossings), mOutward(&outward), mCell(cell)
{
    if (outward.size() != crossings.size()) throw InternalError("CrossingIndex: one outward axis per crossing (a bug)");
    if (!(cell > 0.0)) throw InternalError("CrossingIndex: cell must be > 0 (a bug)");
    const size_t n = crossings.size();
    std::vector<std::pair<uint64_t, int>> keyed(n);
    for (size_t i = 0; i < n; ++i) {
        const Vec3& c = crossings[i];
        keyed[i] = {key(cellOf(c[0]), cellOf(c[1]), cellOf(c[2])), int(i)};
    }
    std::sort(keyed.begin(), keyed.end());
    size_t slots = 16;
    while (slots < 2 * n) slots *= 2;
    mMask = slots - 1;
    mShift = 64;
    for (size_t m = slots; m > 1; m >>= 1) --mShift;
    mKeys.assign(slots, 0);
    mStart.assign(slots, 0);
    mCount.assign(slots, 0);
    mOrder.resize(n);
    // Copies in bucket order: read through mOrder, every crossing a guard test enumerated (45 a test on the
    // MRI brain's base, 15 of them in the box) was a miss in arrays of the whole surface's crossings; the
    // brain's base improvement took 10.0 s that way, 9.4 s with the copies (same meshes; means of 3
    // interleaved runs).
    mSortedX.resize(n);
    mSortedD.resize(n);
    for (size_t k = 0; k < n; ++k) {
        mSortedX[k] = crossings[size_t(keyed[k].second)];
        mSortedD[k] = outward[size_t(keyed[k].second)];
    }
    for (size_t i = 0; i < n;) {
        size_t e = i;
        while (e < n && keyed[e].first == keyed[i].first) {
            mOrder[e] = keyed[e].second;
            ++e;
        }
        size_t s = slot(keyed[i].first);
        while (mKeys[s] != 0) s = (s + 1) & mMask;
        mKeys[s] = keyed[i].first;
        mStart[s] = int(i);
        mCount[s] = int(e - i);
        i = e;
    }
}

long CrossingIndex::find(long i, long j, long k) const
{
    const uint64_t kk = key(i, j, k);
    size_t s = slot(kk);
    while (mKeys[s] != 0) {
        if (mKeys[s] == kk) return long(s);
        s = (s + 1) & mMask;
    }
    return -1;
}

namespace {

/// A triangle prepared for the guard's distance tests: corners, box and normal.
struct Prepared
{
    const CoverageGuard::Corners* t;
    Vec3 lo, hi, n;
    double box2(const Vec3& c) const
    {
        double s = 0;
        for (int d = 0; d < 3; ++d) {
            const double e = c[d] < lo[d] ? lo[d] - c[d] : (c[d] > hi[d] ? c[d] - hi[d] : 0.0);
            s += e * e;
        }
        return s;
    }
};

void prepare(const std::vector<CoverageGuard::Corners>& tris, std::vector<Prepared>& out)
{
    out.clear();
    for (const auto& t : tris) {
        Prepared p{&t, t[0], t[0], (t[1] - t[0]).cross(t[2] - t[0])};
        for (int k = 1; k < 3; ++k)
            for (int d = 0; d < 3; ++d) {
                p.lo[d] = std::min(p.lo[d], t[k][d]);
                p.hi[d] = std::max(p.hi[d], t[k][d]);
            }
        out.push_back(p);
    }
}

} // namespace

bool CoverageGuard::keeps(const std::vector<Corners>& before, const std::vector<Corners>& after, double moved,
                          std::vector<int>* failing) const
{
    if (before.empty()) return true;
    thread_local std::vector<Prepared> B, A;
    prepare(before, B);
    prepare(after, A);
    // Crossings within the bound of `before` are watched. (Also watching those up to twice the bound, so
    // that a miss an earlier stage left could not drift farther, made the MRI brain's improvement and fit
    // twice as slow and left 16-57 folded edges in the scans' outputs, for max errors of 1.0-1.1 instead
    // of 1.15-1.5 voxels against the primal reference.)
    Vec3 lo(std::numeric_limits<double>::max()), hi(-std::numeric_limits<double>::max());
    for (const Prepared& t : B)
        for (int d = 0; d < 3; ++d) {
            lo[d] = std::min(lo[d], t.lo[d] - mBound);
            hi[d] = std::max(hi[d], t.hi[d] + mBound);
        }
    const double b2 = mBound * mBound;
    // A crossing within bound - moved of `before` is within the bound of `after` (every point of a triangle
    // moves by at most the largest move of its corners): only the rest is measured against `after`.
    const double safe = mBound - moved;
    const double safe2 = safe > 0.0 ? safe * safe : -1.0; // a move of the bound or more: measure every crossing
    bool ok = true;
    // Only triangles facing the crossing's side count: the crossings of the other wall of a narrow gap are
    // within the bound of this wall's triangles but are covered by their own.
    mIndex.forEachNear(lo, hi, [&](int i, const Vec3& c, const Vec3& out) {
        if (!ok && !failing) return;
        if (c[0] < lo[0] || c[1] < lo[1] || c[2] < lo[2] || c[0] > hi[0] || c[1] > hi[1] || c[2] > hi[2]) return;
        double best = b2; // only distances within the bound matter
        bool near = false;
        for (const Prepared& t : B) {
            if (!(t.n.dot(out) > 0.0) || t.box2(c) > best) continue;
            const double d2 = (closest_on_triangle(c, (*t.t)[0], (*t.t)[1], (*t.t)[2]) - c).lengthSqr();
            if (d2 <= best) {
                best = d2;
                near = true;
                if (best <= safe2) return;
            }
        }
        if (!near) return; // not covered by these triangles before: not this edit's to keep
        // within the bound (up to rounding: a crossing beyond the star's link is at the same distance from
        // the link's edges before and after)
        const double allowed = b2 * (1.0 + 1e-9);
        for (const Prepared& t : A)
            if (t.n.dot(out) > 0.0 && t.box2(c) <= allowed &&
                (closest_on_triangle(c, (*t.t)[0], (*t.t)[1], (*t.t)[2]) - c).lengthSqr() <= allowed)
                return;
        ok = false;
        if (failing) failing->push_back(i);
    });
    return ok;
}

const std::vector<CoverageGuard::Corners>& star_corners(const Mesh& mesh, const Adjacency& adj,
                                                        const std::vector<Vec3>& P, int v,
                                                        std::vector<CoverageGuard::Corners>& out)
{
    out.clear();
    for (int i = adj.offset[v]; i < adj.offset[v + 1]; ++i) {
        const Tri& t = mesh.triangles[adj.ringFaces[i]];
        out.push_back({P[t[0]], P[t[1]], P[t[2]]});
    }
    return out;
}

CoverageStats measure_coverage(const Mesh& mesh, const std::vector<Vec3>& crossings, double bound, double voxel)
{
    const auto t0 = std::chrono::steady_clock::now();
    CoverageStats st;
    st.crossings = crossings.size();
    const TriangleBvh bvh(mesh.points, mesh.triangles);
    std::vector<double> dist(crossings.size(), -1.0);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, crossings.size(), 2048), [&](const tbb::blocked_range<size_t>& r) {
        for (size_t i = r.begin(); i != r.end(); ++i) {
            if (bvh.anyWithin(crossings[i], bound)) continue;
            double d = std::numeric_limits<double>::infinity();
            bvh.nearest(crossings[i], std::numeric_limits<double>::infinity(), d);
            dist[i] = d;
        }
    });
    for (double d : dist)
        if (d >= 0.0) {
            ++st.misses;
            st.maxMissVoxels = std::max(st.maxMissVoxels, d / voxel);
        }
    st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return st;
}

size_t undo_uncovering(const Mesh& mesh, const Adjacency& adj, std::vector<Vec3>& P, const std::vector<Vec3>& before,
                       const CoverageGuard& guard)
{
    const size_t nv = P.size();
    auto uncovers = [&](size_t v, std::vector<CoverageGuard::Corners>& b, std::vector<CoverageGuard::Corners>& a) {
        const int s = adj.offset[v], e = adj.offset[v + 1];
        if (s == e) return false; // not in the adjacency (a subset build)
        double moved = (P[v] - before[v]).length();
        for (int k = s; k < e; ++k) moved = std::max(moved, (P[size_t(adj.ring[k])] - before[size_t(adj.ring[k])]).length());
        if (moved == 0.0) return false;
        return !guard.keeps(star_corners(mesh, adj, before, int(v), b), star_corners(mesh, adj, P, int(v), a), moved);
    };
    std::vector<unsigned char> flagged(nv, 0);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nv, 1024), [&](const tbb::blocked_range<size_t>& r) {
        std::vector<CoverageGuard::Corners> b, a;
        for (size_t v = r.begin(); v != r.end(); ++v) flagged[v] = uncovers(v, b, a);
    });
    if (std::find(flagged.begin(), flagged.end(), 1) == flagged.end()) return 0;
    // Restore the flagged stars in vertex order; restoring changes the neighbours' stars, so the vertices
    // of the restored stars' rings are tested again (serially, in order) until nothing changes.
    size_t restored = 0;
    std::vector<CoverageGuard::Corners> b, a;
    std::vector<int> candidates;
    for (size_t v = 0; v < nv; ++v)
        if (flagged[v]) candidates.push_back(int(v));
    std::vector<unsigned char> again(nv, 0);
    for (int it = 0; it < 20 && !candidates.empty(); ++it) {
        std::vector<int> touched;
        for (int v : candidates) {
            if (it > 0 && !uncovers(size_t(v), b, a)) continue;
            auto restore = [&](int w) {
                if (P[size_t(w)] != before[size_t(w)]) {
                    P[size_t(w)] = before[size_t(w)];
                    ++restored;
                    touched.push_back(w);
                }
            };
            restore(v);
            for (int k = adj.offset[size_t(v)]; k < adj.offset[size_t(v) + 1]; ++k) restore(adj.ring[size_t(k)]);
        }
        candidates.clear();
        for (int w : touched) {
            auto add = [&](int x) {
                if (!again[size_t(x)]) {
                    again[size_t(x)] = 1;
                    candidates.push_back(x);
                }
            };
            add(w);
            for (int k = adj.offset[size_t(w)]; k < adj.offset[size_t(w) + 1]; ++k) add(adj.ring[size_t(k)]);
        }
        std::sort(candidates.begin(), candidates.end());
        for (int x : candidates) again[size_t(x)] = 0;
    }
    return restored;
}

} // namespace vdb_isofit
