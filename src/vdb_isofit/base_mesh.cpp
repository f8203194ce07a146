#include "vdb_isofit/base_mesh.h"

#include "vdb_isofit/mesh_edit.h"
#include "vdb_isofit/errors.h"
#include "vdb_isofit/volume.h"

#include <openvdb/tools/VolumeToMesh.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <set>
#include <numeric>
#include <string>

namespace vdb_isofit {

namespace {

using detail::kPi;

struct UnionFind
{
    std::vector<int> p;
    explicit UnionFind(size_t n) : p(n) { std::iota(p.begin(), p.end(), 0); }
    int find(int x)
    {
        while (p[x] != x) x = p[x] = p[p[x]];
        return x;
    }
    void unite(int a, int b)
    {
        a = find(a);
        b = find(b);
        if (a != b) p[std::max(a, b)] = std::min(a, b);  // smallest index is the root: deterministic
    }
};

double tri_area(const std::vector<Vec3>& P, const Tri& t)
{
    return 0.5 * (P[t[1]] - P[t[0]]).cross(P[t[2]] - P[t[0]]).length();
}

/// Pair the half-edges of every undirected edge. Returns twin[h] for h = 3*t + k (half-edge
/// tri[k] -> tri[k+1]); counts the edges that needed angular pairing.
std::vector<int> pair_half_edges(const std::vector<Vec3>& P, const std::vector<Tri>& T,
                                 const std::set<std::pair<int, int>>& alternate,
                                 std::vector<std::pair<int, int>>& nonManifold)
{
    struct HE
    {
        int a, b, h;  // undirected key (a < b) and half-edge id
    };
    std::vector<HE> hes;
    hes.reserve(3 * T.size());
    for (size_t t = 0; t < T.size(); ++t)
        for (int k = 0; k < 3; ++k) {
            const int u = T[t][k], v = T[t][(k + 1) % 3];
            hes.push_back({std::min(u, v), std::max(u, v), int(3 * t + k)});
        }
    tbb::parallel_sort(hes.begin(), hes.end(), [](const HE& x, const HE& y) {
        return std::tie(x.a, x.b, x.h) < std::tie(y.a, y.b, y.h);
    });
    std::vector<int> twin(3 * T.size(), -1);
    nonManifold.clear();
    for (size_t i = 0; i < hes.size();) {
        size_t j = i;
        while (j < hes.size() && hes[j].a == hes[i].a && hes[j].b == hes[i].b) ++j;
        const int a = hes[i].a, b = hes[i].b;
        if (j - i == 2) {
            // the common case, without the general path's allocations: one use in each direction
            const int h0 = hes[i].h, h1 = hes[i + 1].h;
            if ((T[size_t(h0 / 3)][h0 % 3] == a) != (T[size_t(h1 / 3)][h1 % 3] == a)) {
                twin[size_t(h0)] = h1;
                twin[size_t(h1)] = h0;
                i = j;
                continue;
            }
        }
        // forward: a -> b, backward: b -> a
        std::vector<int> fwd, bwd;
        for (size_t k = i; k < j; ++k) {
            const int h = hes[k].h;
            (T[h / 3][h % 3] == a ? fwd : bwd).push_back(h);
        }
        if (fwd.size() != bwd.size())
            throw InternalError("extract_base_mesh: marching cubes produced an edge with unbalanced "
                                "orientations (" + std::to_string(fwd.size()) + " vs " +
                                std::to_string(bwd.size()) + " triangles); the mesh cannot be closed");
        if (fwd.size() == 1) {
            twin[fwd[0]] = bwd[0];
            twin[bwd[0]] = fwd[0];
        } else {
            nonManifold.emplace_back(a, b);
            // the alternative pairing (across the empty wedges) is used when the material pairing left
            // both sheets on the same vertex copies (their fans connect around an end vertex)
            const bool alt = alternate.count({a, b}) > 0;
            // Sort the triangles by angle around the edge axis e = b - a. A triangle holding a -> b has
            // its outward normal towards increasing angle (material on the decreasing side); one holding
            // b -> a the opposite. Walking by increasing angle, a b->a triangle is followed by material up
            // to the next a->b triangle: pair those two (separate touching material).
            const Vec3 pa = P[a], e = (P[b] - pa).unitSafe();
            Vec3 r = std::abs(e[0]) < 0.9 ? Vec3(1, 0, 0) : Vec3(0, 1, 0);
            r = (r - e * r.dot(e)).unitSafe();
            const Vec3 s = e.cross(r);
            struct Item
            {
                double angle;
                int h;
                bool forward;
            };
            std::vector<Item> items;
            for (int h : fwd) items.push_back({0, h, true});
            for (int h : bwd) items.push_back({0, h, false});
            for (auto& it : items) {
                const Tri& tri = T[it.h / 3];
                const int o = tri[(it.h % 3 + 2) % 3];
                const Vec3 w = P[o] - pa;
                it.angle = std::atan2(w.dot(s), w.dot(r));
            }
            std::sort(items.begin(), items.end(), [](const Item& x, const Item& y) {
                return x.angle != y.angle ? x.angle < y.angle : x.h < y.h;
            });
            const size_t n = items.size();
            std::vector<char> used(n, 0);
            // start at each unpaired backward item in angular order, take the next unpaired forward one
            for (size_t k = 0; k < n; ++k) {
                if (items[k].forward != alt || used[k]) continue;
                for (size_t step = 1; step < n; ++step) {
                    const size_t m = (k + step) % n;
                    if (items[m].forward == !alt && !used[m]) {
                        used[k] = used[m] = 1;
                        twin[items[k].h] = items[m].h;
                        twin[items[m].h] = items[k].h;
                        break;
                    }
                }
            }
        }
        i = j;
    }
    return twin;
}

} // namespace

Mesh make_manifold(const std::vector<Vec3>& inPoints, const std::vector<Tri>& inTris, double voxelSize,
                   const BaseMeshOptions& opt, BaseMeshStats* statsOut)
{
    BaseMeshStats local;
    BaseMeshStats& st = statsOut ? *statsOut : local;
    if (!(opt.copyOffsetVoxels > 0 && opt.copyOffsetVoxels <= 0.25) || !(opt.minAreaVoxels2 >= 0))
        throw OptionError("extract_base_mesh: copyOffsetVoxels must be in (0, 0.25] and minAreaVoxels2 >= 0");
    const double minArea = opt.minAreaVoxels2 * voxelSize * voxelSize;

    // 2. weld exact duplicates (first occurrence keeps its index order). A sort of the indices by
    //    coordinates (then index) finds each point's first equal. Steps 2-5 work on sorted arrays, not
    //    std::maps: with maps (node allocations for every point, triangle and edge) the stage took 0.50 s on
    //    the hand level set's 294k triangles, marching cubes 0.03 of it; with sorts 0.29 s, the same mesh.
    std::vector<Vec3> P;
    std::vector<int> remap(inPoints.size());
    {
        const size_t n = inPoints.size();
        std::vector<int> order(n);
        std::iota(order.begin(), order.end(), 0);
        auto coordLess = [&](int i, int j) {
            const Vec3 &a = inPoints[size_t(i)], &b = inPoints[size_t(j)];
            for (int d = 0; d < 3; ++d)
                if (a[d] < b[d]) return true;
                else if (b[d] < a[d]) return false;
            return false;
        };
        tbb::parallel_sort(order.begin(), order.end(), [&](int i, int j) {
            return coordLess(i, j) || (!coordLess(j, i) && i < j);
        });
        std::vector<int> first(n);  // the smallest index with the same coordinates
        for (size_t k = 0; k < n;) {
            size_t e = k + 1;
            while (e < n && !coordLess(order[k], order[e])) ++e;
            for (size_t m = k; m < e; ++m) first[size_t(order[m])] = order[k];
            k = e;
        }
        for (size_t i = 0; i < n; ++i) {
            if (first[i] == int(i)) {
                remap[i] = int(P.size());
                P.push_back(inPoints[i]);
            } else {
                remap[i] = remap[size_t(first[i])];
            }
        }
        st.weldedVertices = n - P.size();
    }
    // 4. drop repeated-vertex triangles, cancel coincident opposite pairs
    std::vector<Tri> T;
    T.reserve(inTris.size());
    for (const Tri& t0 : inTris) {
        const Tri t{remap[t0[0]], remap[t0[1]], remap[t0[2]]};
        if (t[0] == t[1] || t[1] == t[2] || t[2] == t[0]) {
            ++st.droppedRepeated;
            continue;
        }
        T.push_back(t);
    }
    {
        // key: the vertex triple rotated to start at its smallest, the other two sorted; parity tells the
        // orientation. Sorted by (key, parity, triangle), the i-th triangle of one orientation cancels the
        // i-th of the other.
        struct Keyed
        {
            std::array<int, 3> k;
            int parity;
            size_t t;
        };
        std::vector<Keyed> keyed(T.size());
        tbb::parallel_for(tbb::blocked_range<size_t>(0, T.size(), 4096), [&](const tbb::blocked_range<size_t>& r) {
            for (size_t t = r.begin(); t != r.end(); ++t) {
                std::array<int, 3> k{T[t][0], T[t][1], T[t][2]};
                const int m = int(std::min_element(k.begin(), k.end()) - k.begin());
                std::rotate(k.begin(), k.begin() + m, k.end());
                const int parity = k[1] < k[2] ? 0 : 1;
                if (parity) std::swap(k[1], k[2]);
                keyed[t] = Keyed{k, parity, t};
            }
        });
        tbb::parallel_sort(keyed.begin(), keyed.end(), [](const Keyed& x, const Keyed& y) {
            return std::tie(x.k, x.parity, x.t) < std::tie(y.k, y.parity, y.t);
        });
        std::vector<char> drop(T.size(), 0);
        for (size_t i = 0; i < keyed.size();) {
            size_t e = i + 1;
            while (e < keyed.size() && keyed[e].k == keyed[i].k) ++e;
            size_t mid = i;
            while (mid < e && keyed[mid].parity == 0) ++mid;
            const size_t n = std::min(mid - i, e - mid);
            for (size_t q = 0; q < n; ++q) drop[keyed[i + q].t] = drop[keyed[mid + q].t] = 1;
            st.cancelledPairs += n;
            i = e;
        }
        std::vector<Tri> kept;
        for (size_t t = 0; t < T.size(); ++t)
            if (!drop[t]) kept.push_back(T[t]);
        T.swap(kept);
    }

    // 5. manifold repair: pair half-edges, then split vertices into one copy per fan. When the material
    //    pairing of a non-manifold edge leaves its two sheets on the same copies of both end vertices (the
    //    fans connect around an end), that edge is re-paired the other way and the split redone.
    std::set<std::pair<int, int>> alternate;
    std::vector<std::pair<int, int>> nonManifoldEdges;
    std::vector<Vec3> outP;
    std::vector<Tri> outT;
    for (int attempt = 0; attempt < 4; ++attempt) {
        const std::vector<int> twin = pair_half_edges(P, T, alternate, nonManifoldEdges);
        if (attempt == 0) st.repairedEdges = nonManifoldEdges.size();
        st.vertexCopies = 0;
        st.repairedVertices = 0;
        // corners c = 3t + k (vertex T[t][k]); the corner after c around its vertex is the corner at the
        // same vertex in the triangle of twin(outgoing half-edge of c).
        UnionFind uf(3 * T.size());
        for (size_t t = 0; t < T.size(); ++t)
            for (int k = 0; k < 3; ++k) {
                const int h = twin[3 * t + k];  // half-edge T[t][k+1] -> T[t][k] in triangle h/3
                const int t2 = h / 3;
                const int k2 = (h % 3 + 1) % 3;  // its head is T[t][k]
                uf.unite(int(3 * t + k), 3 * t2 + k2);
            }
        // classes per vertex, in order of first corner: the first keeps the vertex index
        std::vector<int> classVertex(3 * T.size(), -1);
        std::vector<int> firstClassOf(P.size(), -1);
        std::vector<int> fanCount(P.size(), 0);
        std::vector<Vec3> newPoints = P;
        std::vector<int> origin(P.size());
        std::iota(origin.begin(), origin.end(), 0);
        for (size_t c = 0; c < 3 * T.size(); ++c) {
            const int root = uf.find(int(c));
            if (classVertex[root] >= 0) continue;
            const int v = T[c / 3][c % 3];
            if (firstClassOf[v] < 0) {
                firstClassOf[v] = root;
                classVertex[root] = v;
            } else {
                classVertex[root] = int(newPoints.size());
                newPoints.push_back(P[v]);
                origin.push_back(v);
                ++st.vertexCopies;
            }
            ++fanCount[v];
        }
        std::vector<Tri> T2(T.size());
        for (size_t t = 0; t < T.size(); ++t)
            for (int k = 0; k < 3; ++k) T2[t][k] = classVertex[uf.find(int(3 * t + k))];
        // move the copies of every split vertex towards their fan's ring centroid
        std::vector<Vec3> ringSum(newPoints.size(), Vec3(0.0));
        std::vector<int> ringN(newPoints.size(), 0);
        for (const Tri& t : T2)
            for (int k = 0; k < 3; ++k) {
                ringSum[t[k]] += P[origin[t[(k + 1) % 3]]] + P[origin[t[(k + 2) % 3]]];
                ringN[t[k]] += 2;
            }
        for (size_t v = 0; v < newPoints.size(); ++v) {
            if (fanCount[origin[v]] < 2) continue;
            const Vec3 d = ringSum[v] / double(ringN[v]) - P[origin[v]];
            const double l = d.length();
            if (l > 0) newPoints[v] = P[origin[v]] + d * (opt.copyOffsetVoxels * voxelSize / l);
        }
        for (size_t v = 0; v < P.size(); ++v)
            if (fanCount[v] > 1) ++st.repairedVertices;
        outP.swap(newPoints);
        outT.swap(T2);
        // any edge still with more than two triangles? (count undirected edges of the result, by a sort)
        std::vector<uint64_t> edges;
        edges.reserve(3 * outT.size());
        for (const Tri& t : outT)
            for (int k = 0; k < 3; ++k) {
                const uint64_t a = uint32_t(std::min(t[k], t[(k + 1) % 3])), b = uint32_t(std::max(t[k], t[(k + 1) % 3]));
                edges.push_back(a << 32 | b);
            }
        tbb::parallel_sort(edges.begin(), edges.end());
        bool again = false;
        for (size_t i = 0; i < edges.size();) {
            size_t e = i + 1;
            while (e < edges.size() && edges[e] == edges[i]) ++e;
            if (e - i > 2) {
                const int u = int(edges[i] >> 32), v = int(edges[i] & 0xffffffffu);
                const std::pair<int, int> oe{std::min(origin[size_t(u)], origin[size_t(v)]),
                                             std::max(origin[size_t(u)], origin[size_t(v)])};
                if (alternate.count(oe)) alternate.erase(oe);
                else alternate.insert(oe);
                again = true;
            }
            i = e;
        }
        if (!again) break;
        if (attempt == 3)
            throw InternalError("extract_base_mesh: could not resolve a non-manifold edge of the marching "
                                "cubes mesh (please report the volume)");
    }
    P.swap(outP);
    T.swap(outT);

    // 6. zero-area triangles and folded edges (near-coincident points of the mesher): collapse the
    //    shortest edge, or flip the longest (a cap); every edit checked locally
    Mesh mesh;
    mesh.points = P;
    mesh.triangles = T;
    {
        // drop unreferenced points (welding can leave none, but copies always are referenced)
        detail::MeshEditor ed(mesh);
        const double cosAny = std::cos(120.0 * kPi / 180.0);
        const double cosFold = std::cos(165.0 * kPi / 180.0);  // validate() flags dihedrals above 170
        for (int pass = 0; pass < 10; ++pass) {
            size_t fixedNow = 0, left = 0;
            for (size_t t = 0; t < ed.tris.size(); ++t) {
                if (!ed.triAlive[t]) continue;
                const Tri tri = ed.tris[t];
                bool folded = false;
                const bool degenerate = tri_area(ed.points, tri) < minArea;
                if (!degenerate) {
                    const Vec3 n = ed.normal(int(t));
                    for (int k = 0; k < 3 && !folded; ++k) {
                        int t0, t1;
                        if (!ed.edgeTriangles(tri[k], tri[(k + 1) % 3], t0, t1)) continue;
                        const Vec3 m = ed.normal(t1);
                        folded = n.dot(m) < cosFold * n.length() * m.length();
                    }
                }
                if (!degenerate && !folded) continue;
                int ks = 0, kl = 0;
                double ls = 1e300, ll = -1;
                for (int k = 0; k < 3; ++k) {
                    const double l = (ed.points[tri[k]] - ed.points[tri[(k + 1) % 3]]).length();
                    if (l < ls) ls = l, ks = k;
                    if (l > ll) ll = l, kl = k;
                }
                bool ok = false;
                // a) collapse the shortest edge to its midpoint (a needle / tiny triangle)
                if (ls < 0.25 * ll || folded) {
                    const int u = tri[ks], v = tri[(ks + 1) % 3];
                    ed.begin();
                    ok = ed.collapse(std::min(u, v), std::max(u, v), 0.5 * (ed.points[u] + ed.points[v])) &&
                         ed.checkTouched(minArea, cosAny);
                    if (ok) ed.commit();
                    else ed.rollback();
                }
                // b) flip the longest edge (a cap: the third vertex lies on it)
                if (!ok) {
                    ed.begin();
                    ok = ed.flip(tri[kl], tri[(kl + 1) % 3]) && ed.checkTouched(minArea, cosAny);
                    if (ok) ed.commit();
                    else ed.rollback();
                }
                // c) collapse any edge of it to its midpoint
                for (int k = 0; k < 3 && !ok; ++k) {
                    const int u = tri[k], v = tri[(k + 1) % 3];
                    ed.begin();
                    ok = ed.collapse(std::min(u, v), std::max(u, v), 0.5 * (ed.points[u] + ed.points[v])) &&
                         ed.checkTouched(minArea, cosAny);
                    if (ok) ed.commit();
                    else ed.rollback();
                }
                if (ok) ++fixedNow;
                else ++left;
            }
            st.degenerateFixed += fixedNow;
            if (left == 0 || fixedNow == 0) break;
        }
        mesh = ed.toMesh();
    }
    mesh.vertexLevel.assign(mesh.points.size(), 0);
    st.triangles = mesh.triangleCount();
    st.vertices = mesh.vertexCount();
    return mesh;
}

Mesh extract_base_mesh(const openvdb::FloatGrid& phi, const BaseMeshOptions& opt, BaseMeshStats* statsOut)
{
    const auto start = std::chrono::steady_clock::now();
    BaseMeshStats local;
    BaseMeshStats& st = statsOut ? *statsOut : local;
    st = BaseMeshStats{};
    if (!phi.transform().isLinear() || !phi.hasUniformVoxels())
        throw InputError("extract_base_mesh: the grid needs a linear transform with cubic voxels; "
                         "resample it to uniform voxels");
    const double vs = phi.voxelSize()[0];

    // Marching cubes as OpenVDB's mesher sees the input (ambiguous cells, samples exactly at the iso-value:
    // see marching_cubes() in volume.h); the tiny triangles an iso shift leaves are removed by the decimation.
    IsoPolygons mc = marching_cubes(phi, opt.isoValue);
    st.isoShift = mc.isoShift;
    const std::vector<openvdb::Vec3s>& points = mc.points;
    const std::vector<openvdb::Vec3I>& triangles = mc.triangles;
    const std::vector<openvdb::Vec4I>& quads = mc.quads;
    st.rawQuads = quads.size() + triangles.size();
    st.rawVertices = points.size();

    std::vector<Vec3> P(points.size());
    for (size_t i = 0; i < points.size(); ++i) P[i] = Vec3(points[i][0], points[i][1], points[i][2]);
    auto area2 = [&](int a, int b, int c) { return (P[b] - P[a]).cross(P[c] - P[a]).lengthSqr(); };
    const double tiny = 1e-20 * vs * vs * vs * vs;
    std::vector<Tri> T;
    T.reserve(2 * quads.size() + triangles.size());
    // polygons come wound outward
    for (const auto& t : triangles) T.push_back(Tri{int(t[0]), int(t[1]), int(t[2])});
    for (const auto& q : quads) {
        const int a = int(q[0]), b = int(q[1]), c = int(q[2]), d = int(q[3]);
        bool diag02 = (P[a] - P[c]).lengthSqr() <= (P[b] - P[d]).lengthSqr();
        const bool degen02 = area2(a, b, c) <= tiny || area2(a, c, d) <= tiny;
        const bool degen13 = area2(a, b, d) <= tiny || area2(b, c, d) <= tiny;
        if (diag02 && degen02 && !degen13) diag02 = false;
        else if (!diag02 && degen13 && !degen02) diag02 = true;
        if (diag02) {
            T.push_back(Tri{a, b, c});
            T.push_back(Tri{a, c, d});
        } else {
            T.push_back(Tri{a, b, d});
            T.push_back(Tri{b, c, d});
        }
    }
    st.rawTriangles = T.size();
    if (T.empty())
        throw NoSurfaceError("extract_base_mesh: the iso-surface is empty at the coarsest level (no voxel "
                             "crosses the iso-value); check --iso or use fewer --levels");
    Mesh mesh = make_manifold(P, T, vs, opt, &st);
    if (mesh.triangles.empty())
        throw NoSurfaceError("extract_base_mesh: the iso-surface at the coarsest level vanished during "
                             "repair; use fewer --levels");
    st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return mesh;
}

} // namespace vdb_isofit
