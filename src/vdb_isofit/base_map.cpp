/// @file base_map.cpp
/// Edge-collapse simplification with a closest-point map of the fine vertices over the base triangles
/// (base_map.h). Flat arrays and per-vertex triangle lists: the edit is local, the checks are done before it
/// (nothing is rolled back), so a collapse costs its fan plus the fine vertices assigned to it.

#include "vdb_isofit/base_map.h"

#include "vdb_isofit/bvh.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/mesh_edit.h"

#include <openvdb/math/Proximity.h>
#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <queue>
#include <tuple>

namespace vdb_isofit {

namespace {

/// Squared distance from p to the box (low, high corner); 0 inside.
double box_distance2(const std::array<Vec3, 2>& box, const Vec3& p)
{
    double s = 0.0;
    for (int d = 0; d < 3; ++d) {
        const double e = p[d] < box[0][d] ? box[0][d] - p[d] : (p[d] > box[1][d] ? p[d] - box[1][d] : 0.0);
        s += e * e;
    }
    return s;
}

void extend(std::array<Vec3, 2>& box, const std::array<Vec3, 2>& by)
{
    for (int d = 0; d < 3; ++d) {
        box[0][d] = std::min(box[0][d], by[0][d]);
        box[1][d] = std::max(box[1][d], by[1][d]);
    }
}

/// Spatial order within each patch (Morton order of the triangle centroids over the patch's box, then
/// triangle index) and the boxes closest_on_patches() prunes with: one per triangle, one per chunk of
/// kPatchChunk consecutive triangles. Parallel over patches; the order is a function of the map alone.
void patch_boxes(BaseMap& map)
{
    const size_t nT = map.patchOffset.size() - 1;
    auto triBox = [&](int f) {
        const Tri& t = map.fine.triangles[size_t(f)];
        std::array<Vec3, 2> b{map.fine.points[size_t(t[0])], map.fine.points[size_t(t[0])]};
        for (int c = 1; c < 3; ++c) extend(b, {map.fine.points[size_t(t[c])], map.fine.points[size_t(t[c])]});
        return b;
    };
    map.patchChunkOffset.assign(nT + 1, 0);
    for (size_t T = 0; T < nT; ++T)
        map.patchChunkOffset[T + 1] =
            map.patchChunkOffset[T] + (map.patchOffset[T + 1] - map.patchOffset[T] + kPatchChunk - 1) / kPatchChunk;
    map.patchBoxes.resize(map.patchTris.size());
    map.patchChunkBoxes.resize(size_t(map.patchChunkOffset[nT]));
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nT, 64), [&](const tbb::blocked_range<size_t>& r) {
        // each triangle's box once: it feeds the patch box, the Morton key and the stored boxes
        std::vector<std::array<Vec3, 2>> boxes;
        std::vector<std::pair<uint64_t, int>> keyed; // (Morton code, index into boxes)
        std::vector<int> tris;                       // the patch's triangles in their old order
        for (size_t T = r.begin(); T != r.end(); ++T) {
            const int k0 = map.patchOffset[T], k1 = map.patchOffset[T + 1];
            if (k0 == k1) continue;
            boxes.clear();
            for (int k = k0; k < k1; ++k) boxes.push_back(triBox(map.patchTris[size_t(k)]));
            std::array<Vec3, 2> all = boxes[0];
            for (size_t i = 1; i < boxes.size(); ++i) extend(all, boxes[i]);
            keyed.clear();
            for (int i = 0; i < k1 - k0; ++i) {
                const std::array<Vec3, 2>& b = boxes[size_t(i)];
                uint64_t code = 0;
                for (int d = 0; d < 3; ++d) {
                    const double ext = all[1][d] - all[0][d];
                    const double u = ext > 0 ? (0.5 * (b[0][d] + b[1][d]) - all[0][d]) / ext : 0.0;
                    const uint64_t q = uint64_t(std::min(1023.0, std::max(0.0, u * 1023.0)));
                    for (int bit = 0; bit < 10; ++bit) code |= ((q >> bit) & 1u) << (3 * bit + d);
                }
                keyed.emplace_back(code, i);
            }
            // the order among equal codes does not matter: closest_on_patches() answers the nearest triangle with
            // the lowest index in any order
            std::sort(keyed.begin(), keyed.end());
            tris.assign(map.patchTris.begin() + k0, map.patchTris.begin() + k1);
            for (int k = k0; k < k1; ++k) {
                const int i = keyed[size_t(k - k0)].second;
                map.patchTris[size_t(k)] = tris[size_t(i)];
                map.patchBoxes[size_t(k)] = boxes[size_t(i)];
            }
            for (int c = map.patchChunkOffset[T]; c < map.patchChunkOffset[T + 1]; ++c) {
                const int s = k0 + kPatchChunk * (c - map.patchChunkOffset[T]), e = std::min(s + kPatchChunk, k1);
                std::array<Vec3, 2> b = map.patchBoxes[size_t(s)];
                for (int k = s + 1; k < e; ++k) extend(b, map.patchBoxes[size_t(k)]);
                map.patchChunkBoxes[size_t(c)] = b;
            }
        }
    });
}

} // namespace

Vec3 closest_on_patches(const BaseMap& map, const int* baseTriangles, int count, const Vec3& p, int* fineTriangle)
{
    const bool boxes = map.patchBoxes.size() == map.patchTris.size() &&
                       map.patchChunkOffset.size() == map.patchOffset.size();
    double best = std::numeric_limits<double>::infinity();
    Vec3 bestQ = p;
    int bestT = -1;
    // A box is a lower bound of the distance: a chunk or triangle whose box is beyond the best so far cannot
    // win (the margin keeps a tie within rounding measured, and the nearest with the lowest index wins in any
    // order, so the result is the one of measuring every triangle). Measuring every triangle of the patches
    // was 17% of the hand level set's whole run (226 triangles per call).
    auto beyond = [&](const std::array<Vec3, 2>& box) { return box_distance2(box, p) > best * (1.0 + 1e-9); };
    auto measure = [&](int k) {
        const int f = map.patchTris[size_t(k)];
        const Tri& t = map.fine.triangles[size_t(f)];
        const Vec3 q = closest_on_triangle(p, map.fine.points[t[0]], map.fine.points[t[1]], map.fine.points[t[2]]);
        const double d = (q - p).lengthSqr();
        if (d < best || (d == best && f < bestT)) {
            best = d;
            bestQ = q;
            bestT = f;
        }
    };
    if (!boxes) {
        for (int i = 0; i < count; ++i)
            for (int k = map.patchOffset[size_t(baseTriangles[i])]; k < map.patchOffset[size_t(baseTriangles[i]) + 1]; ++k)
                measure(k);
    } else {
        // the nearest chunk first (it sets a small best), then every chunk not beyond the best
        thread_local std::vector<std::tuple<double, int, int>> chunks; // (box distance, chunk, its patch)
        chunks.clear();
        size_t nearest = 0;
        for (int i = 0; i < count; ++i) {
            const int T = baseTriangles[i];
            for (int c = map.patchChunkOffset[size_t(T)]; c < map.patchChunkOffset[size_t(T) + 1]; ++c) {
                chunks.emplace_back(box_distance2(map.patchChunkBoxes[size_t(c)], p), c, T);
                if (std::get<0>(chunks.back()) < std::get<0>(chunks[nearest])) nearest = chunks.size() - 1;
            }
        }
        auto visit = [&](const std::tuple<double, int, int>& ch) {
            const auto& [d2, c, T] = ch;
            if (d2 > best * (1.0 + 1e-9)) return;
            const int s = map.patchOffset[size_t(T)] + kPatchChunk * (c - map.patchChunkOffset[size_t(T)]);
            const int e = std::min(s + kPatchChunk, map.patchOffset[size_t(T) + 1]);
            for (int k = s; k < e; ++k)
                if (!beyond(map.patchBoxes[size_t(k)])) measure(k);
        };
        if (!chunks.empty()) visit(chunks[nearest]);
        for (size_t n = 0; n < chunks.size(); ++n)
            if (n != nearest) visit(chunks[n]);
    }
    if (fineTriangle) *fineTriangle = bestT;
    return bestQ;
}

namespace {

class Simplifier
{
public:
    Simplifier(const Mesh& fine, const BaseMapOptions& o, BaseMapStats& st)
        : P0(fine.points), P(fine.points), T(fine.triangles), fineTris(fine.triangles), opt(o), stats(st)
    {
        const size_t nv = P.size(), nt = T.size();
        triAlive.assign(nt, 1);
        vertAlive.assign(nv, 0);
        vt.assign(nv, {});
        for (size_t t = 0; t < nt; ++t)
            for (int c : T[t]) {
                vt[c].push_back(int(t));
                vertAlive[c] = 1;
            }
        fineVT = vt;
        faceVerts.assign(nt, {});
        fineFace.assign(nv, -1);
        fineN.assign(nv, Vec3(0.0));
        for (size_t t = 0; t < nt; ++t) {
            const Vec3 n = normal(int(t));
            for (int c : T[t]) fineN[c] += n;
        }
        for (Vec3& n : fineN) {
            const double l = n.length();
            if (l > 0) n /= l;
        }
        aliveTris = nt;
        fineC.resize(nt);
        fineR.resize(nt);
        for (size_t t = 0; t < nt; ++t) {
            const Tri& c = T[t];
            fineC[t] = (P[c[0]] + P[c[1]] + P[c[2]]) / 3.0;
            fineR[t] = std::sqrt(std::max({(P[c[0]] - fineC[t]).lengthSqr(), (P[c[1]] - fineC[t]).lengthSqr(),
                                           (P[c[2]] - fineC[t]).lengthSqr()}));
        }
        const double h = o.voxelSize;
        maxEdge2 = (o.maxEdgeVoxels * h) * (o.maxEdgeVoxels * h);
        maxErr2 = (o.maxErrorVoxels * h) * (o.maxErrorVoxels * h);
        cosNormal = std::cos(o.maxNormalDeviationDegrees * M_PI / 180.0);
        cosTurn = std::cos(o.maxTurnDegrees * M_PI / 180.0);
        cosMinAngle = std::cos(o.minAngleDegrees * M_PI / 180.0);
        minArea2 = std::pow(1e-6 * h * h, 2);
    }

    Vec3 normal(int t) const
    {
        const Tri& c = T[t];
        return (P[c[1]] - P[c[0]]).cross(P[c[2]] - P[c[0]]);
    }

    void neighbours(int v, std::vector<int>& out) const
    {
        out.clear();
        for (int t : vt[v])
            for (int c : T[t])
                if (c != v) out.push_back(c);
        std::sort(out.begin(), out.end());
        out.erase(std::unique(out.begin(), out.end()), out.end());
    }

    bool hasEdge(int u, int v) const
    {
        for (int t : vt[u])
            for (int c : T[t])
                if (c == v) return true;
        return false;
    }

    /// The triangles an edit creates or changes, as candidates for the fine vertices over them: base
    /// triangle index, corners, unit normal and bounding sphere.
    struct Fan
    {
        std::vector<int> tri;
        std::vector<std::array<Vec3, 3>> corner;
        std::vector<Vec3> n, c;
        std::vector<double> r;
        void clear()
        {
            tri.clear();
            corner.clear();
            n.clear();
            c.clear();
            r.clear();
        }
        void add(int t, const Vec3& a, const Vec3& b, const Vec3& d, const Vec3& unitNormal)
        {
            tri.push_back(t);
            corner.push_back({a, b, d});
            n.push_back(unitNormal);
            const Vec3 m = (a + b + d) / 3.0;
            c.push_back(m);
            r.push_back(std::sqrt(std::max({(a - m).lengthSqr(), (b - m).lengthSqr(), (d - m).lengthSqr()})));
        }
        size_t size() const { return tri.size(); }
    };

    /// Per-thread scratch of the evaluations (a collapse is evaluated read-only, possibly on another
    /// thread, then applied by the loop in queue order).
    struct Scratch
    {
        std::vector<int> nu, nv, common, near, ring;
        Fan fan;
        std::vector<unsigned> triStamp; ///< per fine triangle: the nearestOnFine() call that tested it last
        unsigned stamp = 0;
    };

    /// One queue entry's evaluation against the mesh as it was: what to apply, what it read.
    struct Decision
    {
        int a = -1, b = -1;         ///< the edge, a < b
        int removed = -1, kept = -1; ///< a collapse: removed -> kept, kept moved to pv when moved
        bool moved = false;
        Vec3 pv;
        std::vector<int> mod, cand, assign;
        std::vector<Tri> modTri;
        double farthest = 0.0;
        size_t link = 0, shape = 0, map = 0; ///< refusals counted by this evaluation
        std::vector<int> region;    ///< base vertices it read: a, b and the vertices of their triangles
    };

    /// The point nearest to x of the fine triangles around the fine vertices `verts` (duplicates allowed).
    /// Each fine triangle is tested once; the 1-ring of the vertex nearest to x goes first, so that the
    /// bounding-sphere test skips the closest-point computation of nearly all the others (same answer as a
    /// plain scan but for exact ties).
    Vec3 nearestOnFine(const Vec3& x, const std::vector<int>& verts, Scratch& s) const
    {
        int nearest = verts[0];
        double bestV = std::numeric_limits<double>::infinity();
        for (int f : verts) {
            const double d = (P0[f] - x).lengthSqr();
            if (d < bestV || (d == bestV && f < nearest)) { bestV = d; nearest = f; }
        }
        if (s.triStamp.size() != fineTris.size()) s.triStamp.assign(fineTris.size(), 0);
        const unsigned stamp = ++s.stamp;
        double best = std::numeric_limits<double>::infinity(), bound = best;
        Vec3 q = x;
        auto test = [&](int ft) {
            if (s.triStamp[ft] == stamp) return;
            s.triStamp[ft] = stamp;
            const double lower = (x - fineC[ft]).lengthSqr(), r = fineR[ft];
            if (lower > r * r && lower >= (bound + r) * (bound + r)) return; // the sphere lies beyond best
            const Tri& ct = fineTris[ft];
            const Vec3 y = closest_on_triangle(x, P0[ct[0]], P0[ct[1]], P0[ct[2]]);
            const double dd = (y - x).lengthSqr();
            if (dd < best) {
                best = dd;
                bound = std::sqrt(dd);
                q = y;
            }
        };
        for (int ft : fineVT[nearest]) test(ft);
        for (int f : verts)
            for (int ft : fineVT[f]) test(ft);
        return q;
    }

    /// A point of the fine surface near x (a point on edge (u, v)): the nearest on the fine triangles around
    /// the fine vertex nearest to x among u, v and those over the edge's two triangles (the fine mesh is a
    /// marching-cubes mesh, near x on the scale of a voxel: its 2-ring holds the nearest point).
    Vec3 fineNear(int u, int v, const Vec3& x, Scratch& s) const
    {
        s.near.clear();
        s.near.push_back(u);
        s.near.push_back(v);
        for (int t : vt[u]) {
            const Tri& c = T[t];
            if (c[0] == v || c[1] == v || c[2] == v) s.near.insert(s.near.end(), faceVerts[t].begin(), faceVerts[t].end());
        }
        int nearest = s.near[0];
        double bestV = std::numeric_limits<double>::infinity();
        for (int f : s.near) {
            const double d = (P0[f] - x).lengthSqr();
            if (d < bestV || (d == bestV && f < nearest)) { bestV = d; nearest = f; }
        }
        s.ring.clear();
        for (int ft : fineVT[nearest]) s.ring.insert(s.ring.end(), fineTris[ft].begin(), fineTris[ft].end());
        return nearestOnFine(x, s.ring, s);
    }

    /// The map of an edit (collapse, flip, smoothing move): each fine vertex of `cand` goes to the nearest
    /// triangle of `fan` whose normal is within the normal bound of its own (ties: the lower index in fan).
    /// Its present base triangle is tried first: it is usually the nearest, and the bounding-sphere test then
    /// skips most others. Fills `assign`; false when a vertex finds none within maxErrorVoxels.
    bool assignFine(const Fan& fan, const std::vector<int>& cand, std::vector<int>& assign, double& farthest) const
    {
        assign.resize(cand.size());
        farthest = 0.0;
        const int m = int(fan.size());
        for (size_t i = 0; i < cand.size(); ++i) {
            const int y = cand[i];
            double best = std::numeric_limits<double>::infinity();
            int bestK = -1;
            int first = -1;
            for (int k = 0; k < m && first < 0; ++k)
                if (fan.tri[k] == fineFace[y]) first = k;
            for (int j = first < 0 ? 0 : -1; j < m; ++j) {
                const int k = j < 0 ? first : j;
                if (j >= 0 && k == first) continue;
                if (fineN[y].dot(fan.n[k]) < cosNormal) continue;
                const double lower = (P0[y] - fan.c[k]).length() - fan.r[k];
                if (lower > 0 && lower * lower > std::min(best, maxErr2 * (1 + 1e-9))) continue;
                const auto& q = fan.corner[k];
                const double d = (closest_on_triangle(P0[y], q[0], q[1], q[2]) - P0[y]).lengthSqr();
                if (d < best || (d == best && k < bestK)) {
                    best = d;
                    bestK = k;
                }
            }
            if (bestK < 0 || best > maxErr2) return false;
            assign[i] = fan.tri[bestK];
            farthest = std::max(farthest, best);
        }
        return true;
    }

    /// Apply assignFine()'s result (the lists of the edited triangles must have been cleared).
    void commitAssign(const std::vector<int>& cand, const std::vector<int>& assign, double farthest)
    {
        commitAssign(cand, assign, farthest, maxAssigned2);
    }
    void commitAssign(const std::vector<int>& cand, const std::vector<int>& assign, double farthest, double& maxA)
    {
        maxA = std::max(maxA, farthest);
        for (size_t i = 0; i < cand.size(); ++i) {
            faceVerts[assign[i]].push_back(cand[i]);
            fineFace[cand[i]] = assign[i];
        }
    }

    /// The link condition of edge (u, v) (it has two triangles; the endpoints share exactly the two opposite
    /// vertices, each of valence > 3) and the valence bound of the merged vertex: the same for the full-edge
    /// and both half-edge collapses, so checked once per edge.
    bool linkOk(int u, int v, Scratch& s) const
    {
        int shared = 0;
        for (int t : vt[u])
            for (int c : T[t])
                if (c == v) ++shared;
        if (shared != 2) return false;
        neighbours(u, s.nu);
        neighbours(v, s.nv);
        s.common.clear();
        std::set_intersection(s.nu.begin(), s.nu.end(), s.nv.begin(), s.nv.end(), std::back_inserter(s.common));
        if (s.common.size() != 2 || vt[s.common[0]].size() <= 3 || vt[s.common[1]].size() <= 3) return false;
        const int newValence = int(s.nu.size() + s.nv.size()) - 4;
        return newValence <= opt.maxValence && newValence >= 3;
    }

    /// Check the collapse of edge (u, v) into v (u removed), v moved to *x when x is given (a full-edge
    /// collapse), else kept where it is (a half-edge collapse), against everything but linkOk(); on success
    /// d holds the edit (mod, modTri) and its map (cand, assign). Read-only.
    bool tryCollapse(int u, int v, const Vec3* x, Scratch& s, Decision& d) const
    {
        const Vec3 pv = x ? *x : P[v];
        // the triangles that keep living, u replaced by v, with v at pv
        d.mod.clear();
        d.modTri.clear();
        s.fan.clear();
        for (int w : {u, v}) {
            if (w == v && !x) break; // v's own triangles do not change in a half-edge collapse
            for (int t : vt[w]) {
                const Tri& c = T[t];
                const bool hasU = c[0] == u || c[1] == u || c[2] == u, hasV = c[0] == v || c[1] == v || c[2] == v;
                if (hasU && hasV) continue;
                if (w == v && hasU) continue;
                Tri n = c;
                for (int& y : n)
                    if (y == u) y = v;
                auto pos = [&](int y) -> const Vec3& { return y == v ? pv : P[y]; };
                const Vec3 nn = (pos(n[1]) - pos(n[0])).cross(pos(n[2]) - pos(n[0]));
                const Vec3 no = normal(t);
                const double ln = nn.length(), lo = no.length();
                bool ok = ln * ln > minArea2 && nn.dot(no) > cosTurn * ln * lo;
                if (ok) {
                    const double cNew = detail::tri_min_angle_cos(pos(n[0]), pos(n[1]), pos(n[2]));
                    const double cOld = detail::tri_min_angle_cos(P[c[0]], P[c[1]], P[c[2]]);
                    ok = cNew <= std::max(cosMinAngle, cOld) + 1e-12;
                }
                if (ok)
                    for (int i = 0; i < 3; ++i)
                        if (n[i] == v)
                            ok = ok && (pos(n[(i + 1) % 3]) - pv).lengthSqr() <= maxEdge2 &&
                                 (pos(n[(i + 2) % 3]) - pv).lengthSqr() <= maxEdge2;
                if (!ok) {
                    ++d.shape;
                    return false;
                }
                d.mod.push_back(t);
                d.modTri.push_back(n);
                s.fan.add(t, pos(n[0]), pos(n[1]), pos(n[2]), nn / ln);
            }
        }
        // the map: u (and v when it moves) and every fine vertex over the changed fans go to the nearest new
        // triangle that faces their way
        // (a base vertex's own fine vertex is in no list until its base vertex moves or goes: fineFace < 0)
        d.cand.clear();
        if (fineFace[u] < 0) d.cand.push_back(u);
        if (x && fineFace[v] < 0) d.cand.push_back(v);
        // (the edge's two triangles are in both fans: their fine vertices are listed once, else each full-edge
        // collapse would double them in the lists)
        for (int t : vt[u]) d.cand.insert(d.cand.end(), faceVerts[t].begin(), faceVerts[t].end());
        if (x)
            for (int t : vt[v]) {
                const Tri& c = T[t];
                if (c[0] != u && c[1] != u && c[2] != u) d.cand.insert(d.cand.end(), faceVerts[t].begin(), faceVerts[t].end());
            }
        if (!assignFine(s.fan, d.cand, d.assign, d.farthest)) {
            ++d.map;
            return false;
        }
        d.removed = u;
        d.kept = v;
        d.moved = x != nullptr;
        d.pv = pv;
        return true;
    }

    /// Evaluate queue entry (a, b), a < b, against the present mesh, read-only: skipped when an endpoint is
    /// gone or the edge no longer exists; else the full-edge collapse, then the half-edge ones b -> a and
    /// a -> b, the first that passes. d.kept < 0 when none does.
    void evaluate(int a, int b, Scratch& s, Decision& d, int block = -1) const
    {
        d.a = a;
        d.b = b;
        d.kept = d.removed = -1;
        d.link = d.shape = d.map = 0;
        d.region.clear();
        if (!vertAlive[a] || !vertAlive[b]) return; // a gone vertex stays gone
        d.region.push_back(a);
        d.region.push_back(b);
        if (!hasEdge(a, b)) return;
        for (int w : {a, b})
            for (int t : vt[w]) d.region.insert(d.region.end(), T[t].begin(), T[t].end());
        // in a block of the parallel sweep only edits whose region the block owns (left to the global loop)
        if (block >= 0 &&
            std::any_of(d.region.begin(), d.region.end(), [&](int x) { return blockOf[size_t(x)] != block; }))
            return;
        if (!linkOk(b, a, s)) {
            ++d.link;
            return;
        }
        if (opt.fullEdgeCollapses) {
            // the midpoint keeps both fans' shapes better than either end; on the fine surface so the base
            // vertex stays on it
            const Vec3 x = fineNear(a, b, (P[a] + P[b]) * 0.5, s);
            if (tryCollapse(b, a, &x, s, d)) return;
        }
        if (tryCollapse(b, a, nullptr, s, d)) return;
        tryCollapse(a, b, nullptr, s, d);
    }

    /// Apply an evaluated collapse (d.kept >= 0) to the mesh and the map.
    void apply(const Decision& d)
    {
        apply(d, aliveTris, maxAssigned2);
        ++stats.collapses;
    }
    /// The same, counting the removed triangles off `alive` and the farthest assignment into `maxA` (a
    /// block of the parallel sweep keeps its own).
    void apply(const Decision& d, size_t& alive, double& maxA)
    {
        const int u = d.removed, v = d.kept;
        for (int w : {u, v}) {
            if (w == v && !d.moved) break;
            for (int t : vt[w]) faceVerts[t].clear();
        }
        for (int t : vt[u]) {
            const Tri& c = T[t];
            if (c[0] == v || c[1] == v || c[2] == v) {
                triAlive[t] = 0;
                --alive;
                for (int y : c)
                    if (y != u) vt[y].erase(std::find(vt[y].begin(), vt[y].end(), t));
            }
        }
        for (size_t k = 0; k < d.mod.size(); ++k) {
            if (T[d.mod[k]] == d.modTri[k]) continue; // one of v's own triangles: already in vt[v]
            T[d.mod[k]] = d.modTri[k];
            vt[v].push_back(d.mod[k]);
        }
        vt[u].clear();
        vertAlive[u] = 0;
        P[v] = d.pv;
        commitAssign(d.cand, d.assign, d.farthest, maxA);
    }

    /// Flip edge (u, v) when it lowers the valence deviation, keeps shapes and the map (base_map.h).
    bool flip(int u, int v)
    {
        int t0 = -1, t1 = -1;
        if (!detail::edge_triangles(vt, T, u, v, t0, t1)) return false;
        const int a = T[t0][0] + T[t0][1] + T[t0][2] - u - v, b = T[t1][0] + T[t1][1] + T[t1][2] - u - v;
        if (a == b || vt[u].size() <= 3 || vt[v].size() <= 3 || hasEdge(a, b)) return false;
        auto dev = [](int x) { return (x - 6) * (x - 6); };
        const int vu = int(vt[u].size()), vv = int(vt[v].size()), va = int(vt[a].size()), vb = int(vt[b].size());
        const int before = dev(vu) + dev(vv) + dev(va) + dev(vb);
        const int after = dev(vu - 1) + dev(vv - 1) + dev(va + 1) + dev(vb + 1);
        if (after >= before) return false;
        const Tri n0{u, b, a}, n1{v, a, b};
        const Vec3 o0 = normal(t0), o1 = normal(t1);
        const Vec3 m0 = (P[n0[1]] - P[n0[0]]).cross(P[n0[2]] - P[n0[0]]);
        const Vec3 m1 = (P[n1[1]] - P[n1[0]]).cross(P[n1[2]] - P[n1[0]]);
        const double lm0 = m0.length(), lm1 = m1.length();
        if (!(lm0 * lm0 > minArea2 && lm1 * lm1 > minArea2)) return false;
        // nearly flat edges only, and the new pair must agree with the old pair
        const double cosFlat = std::cos(30.0 * M_PI / 180.0);
        if (o0.dot(o1) < cosFlat * o0.length() * o1.length() || m0.dot(m1) < cosFlat * lm0 * lm1) return false;
        const double cOld = std::max(detail::tri_min_angle_cos(P[u], P[v], P[a]), detail::tri_min_angle_cos(P[v], P[u], P[b]));
        const double cNew = std::max(detail::tri_min_angle_cos(P[u], P[b], P[a]), detail::tri_min_angle_cos(P[v], P[a], P[b]));
        if (cNew > std::max(cOld, std::cos(20.0 * M_PI / 180.0))) return false;
        Fan& fan = ser.fan;
        std::vector<int>& cand = serD.cand;
        fan.clear();
        fan.add(t0, P[n0[0]], P[n0[1]], P[n0[2]], m0 / lm0);
        fan.add(t1, P[n1[0]], P[n1[1]], P[n1[2]], m1 / lm1);
        cand.clear();
        cand.insert(cand.end(), faceVerts[t0].begin(), faceVerts[t0].end());
        cand.insert(cand.end(), faceVerts[t1].begin(), faceVerts[t1].end());
        double farthest = 0.0;
        if (!assignFine(fan, cand, serD.assign, farthest)) return false;
        faceVerts[t0].clear();
        faceVerts[t1].clear();
        T[t0] = n0;
        T[t1] = n1;
        vt[u].erase(std::find(vt[u].begin(), vt[u].end(), t1));
        vt[v].erase(std::find(vt[v].begin(), vt[v].end(), t0));
        vt[a].push_back(t1);
        vt[b].push_back(t0);
        commitAssign(cand, serD.assign, farthest);
        ++stats.flips;
        return true;
    }

    /// Move base vertex v towards the centroid of its neighbours, tangentially, onto the nearest point of
    /// the fine surface under its fan; kept only when the fan's worst angle improves, no triangle turns
    /// beyond the bound and every fine vertex over the fan still finds a base triangle facing its way.
    bool smooth(int v, double damping)
    {
        std::vector<int>& nv = ser.nv;
        std::vector<int>& cand = serD.cand;
        Fan& fan = ser.fan;
        neighbours(v, nv);
        Vec3 c(0.0), n(0.0);
        for (int w : nv) c += P[w];
        c /= double(nv.size());
        for (int t : vt[v]) n += normal(t);
        const double ln = n.length();
        if (!(ln > 0)) return false;
        n /= ln;
        Vec3 d = c - P[v];
        d -= n * n.dot(d);
        const Vec3 x = P[v] + d * damping;
        // the fine surface under the fan: fine triangles of v and of the fine vertices over its triangles
        cand.clear();
        if (fineFace[v] < 0) cand.push_back(v); // else it is in a list already (moved before)
        for (int t : vt[v]) cand.insert(cand.end(), faceVerts[t].begin(), faceVerts[t].end());
        const Vec3 q = nearestOnFine(x, cand, ser);
        double oldWorst = -1.0, newWorst = -1.0; // largest cosine = smallest angle
        fan.clear();
        for (int t : vt[v]) {
            const Tri& ct = T[t];
            Vec3 a[3];
            for (int i = 0; i < 3; ++i) a[i] = ct[i] == v ? q : P[ct[i]];
            const Vec3 nn = (a[1] - a[0]).cross(a[2] - a[0]);
            const Vec3 no = normal(t);
            const double l1 = nn.length(), l0 = no.length();
            if (!(l1 * l1 > minArea2) || nn.dot(no) < cosTurn * l1 * l0) return false;
            oldWorst = std::max(oldWorst, detail::tri_min_angle_cos(P[ct[0]], P[ct[1]], P[ct[2]]));
            newWorst = std::max(newWorst, detail::tri_min_angle_cos(a[0], a[1], a[2]));
            fan.add(t, a[0], a[1], a[2], nn / l1);
        }
        if (newWorst >= oldWorst) return false;
        double farthest = 0.0;
        if (!assignFine(fan, cand, serD.assign, farthest)) return false;
        for (int t : vt[v]) faceVerts[t].clear();
        P[v] = q;
        commitAssign(cand, serD.assign, farthest);
        ++stats.smoothed;
        return true;
    }

    using Entry = std::tuple<double, int, int>;

    /// The first sweep of the collapses in parallel over a fixed grid of blocks (BaseMapOptions::
    /// parallelBlocks and minBlockVoxels over the fine vertices' box): a vertex belongs to the block of its fine
    /// position, and a block collapses, shortest edge first and one at a time, only edges whose region
    /// (their endpoints and the vertices of their triangles, everything an edit reads or writes) lies in the
    /// block, down to its share of the target. Two such edits in different blocks touch disjoint vertices,
    /// triangles and fine vertices (a vertex next to another block's is never in a block's region, so no
    /// block changes what another reads), so each block's edits, and the result, do not depend on the
    /// thread count nor on the order the blocks run in. The edges along the block borders are left to the
    /// global loop (run()), which then sees the block interiors already coarse.
    void blockSweep(size_t target)
    {
        const int across = opt.parallelBlocks;
        Vec3 lo(std::numeric_limits<double>::infinity()), hi(-std::numeric_limits<double>::infinity());
        for (size_t v = 0; v < P0.size(); ++v)
            if (vertAlive[v])
                for (int i = 0; i < 3; ++i) {
                    lo[i] = std::min(lo[i], P0[v][i]);
                    hi[i] = std::max(hi[i], P0[v][i]);
                }
        const Vec3 ext = hi - lo;
        const double longest = std::max({ext[0], ext[1], ext[2]});
        if (!(longest > 0)) return;
        // the longest axis in `across` cells of at least minBlockVoxels, the others in as many cells of about
        // that size as fit (a thin slab of a block would be border only)
        const double blockEdge = opt.minBlockVoxels * opt.voxelSize;
        const double cell = longest / std::clamp(std::floor(longest / blockEdge), 1.0, double(across));
        int n[3];
        double size[3];
        for (int i = 0; i < 3; ++i) {
            n[i] = std::clamp(int(std::lround(ext[i] / cell)), 1, across);
            size[i] = ext[i] / double(n[i]);
        }
        const int blocks = n[0] * n[1] * n[2];
        if (blocks < 2) return;
        blockOf.assign(P0.size(), -1);
        for (size_t v = 0; v < P0.size(); ++v) {
            int c[3];
            for (int i = 0; i < 3; ++i)
                c[i] = size[i] > 0 ? std::clamp(int((P0[v][i] - lo[i]) / size[i]), 0, n[i] - 1) : 0;
            blockOf[v] = (c[2] * n[1] + c[1]) * n[0] + c[0];
        }
        // a block's triangles (all corners its own) and their edges: an edge of a triangle that reaches into
        // another block keeps that block's vertex in its region for the whole sweep
        std::vector<size_t> blockTris(size_t(blocks), 0);
        std::vector<std::vector<Entry>> blockEdges(static_cast<size_t>(blocks));
        for (size_t t = 0; t < T.size(); ++t) {
            if (!triAlive[t]) continue;
            const int b = blockOf[size_t(T[t][0])];
            if (blockOf[size_t(T[t][1])] != b || blockOf[size_t(T[t][2])] != b) continue;
            ++blockTris[size_t(b)];
            for (int i = 0; i < 3; ++i) {
                const int a = T[t][i], c = T[t][(i + 1) % 3];
                if (a < c) blockEdges[size_t(b)].emplace_back((P[a] - P[c]).lengthSqr(), a, c);
            }
        }
        struct Tally
        {
            size_t alive = 0, collapses = 0, link = 0, shape = 0, map = 0;
            double maxA = 0.0;
        };
        std::vector<Tally> tally(static_cast<size_t>(blocks));
        const double share = double(target) / double(aliveTris);
        tbb::enumerable_thread_specific<Scratch> scratch;
        tbb::parallel_for(tbb::blocked_range<int>(0, blocks, 1), [&](const tbb::blocked_range<int>& r) {
            Scratch& s = scratch.local();
            Decision d;
            for (int b = r.begin(); b != r.end(); ++b) {
                Tally& y = tally[size_t(b)];
                y.alive = blockTris[size_t(b)];
                const size_t goal = size_t(std::ceil(share * double(y.alive)));
                std::priority_queue<Entry, std::vector<Entry>, std::greater<Entry>> q(std::greater<Entry>(),
                                                                                      std::move(blockEdges[size_t(b)]));
                while (!q.empty() && y.alive > goal) {
                    const auto [len2, a, c] = q.top();
                    q.pop();
                    (void)len2;
                    if (!vertAlive[size_t(a)] || !vertAlive[size_t(c)]) continue;
                    evaluate(a, c, s, d, b);
                    y.link += d.link;
                    y.shape += d.shape;
                    y.map += d.map;
                    if (d.kept < 0) continue;
                    apply(d, y.alive, y.maxA);
                    ++y.collapses;
                    neighbours(d.kept, s.nv);
                    for (int w : s.nv)
                        if (blockOf[size_t(w)] == b)
                            q.emplace((P[d.kept] - P[w]).lengthSqr(), std::min(d.kept, w), std::max(d.kept, w));
                }
            }
        });
        for (size_t b = 0; b < tally.size(); ++b) {
            const Tally& y = tally[b];
            aliveTris -= blockTris[b] - y.alive;
            stats.collapses += y.collapses;
            stats.blockCollapses += y.collapses;
            stats.rejectedLink += y.link;
            stats.rejectedShape += y.shape;
            stats.rejectedMap += y.map;
            maxAssigned2 = std::max(maxAssigned2, y.maxA);
        }
    }

    void run(size_t target)
    {
        if (opt.parallelBlocks > 1 && aliveTris > target) blockSweep(target);
        // The collapse loop pops edges shortest first. It evaluates the next `batch` entries at once, read-only
        // and in parallel, against the mesh as it is, then applies them one by one in queue order: an entry
        // whose region (its endpoints and their triangles' vertices) an earlier entry of the batch changed is
        // evaluated again at that point, and once an edge the batch's collapses pushed is not above the next
        // entry, the rest of the batch goes back to the queue. So every edit is the one the one-at-a-time loop
        // makes: the result does not depend on the thread count (nor on the batch size). (Until session 14
        // only the entry right after the collapse was compared: an edge pushed between two later entries of
        // the batch was taken after them, and the base map changed with the batch size.)
        const size_t batchSize = size_t(opt.batch);
        tbb::enumerable_thread_specific<Scratch> scratch;
        std::vector<Decision> batch(batchSize);
        std::vector<Entry> entries;
        std::vector<unsigned> touched(P.size(), 0);
        unsigned epoch = 0;
        for (int pass = 0; pass < opt.passes && aliveTris > target; ++pass) {
            const size_t before = stats.collapses;
            std::vector<Entry> edges;
            edges.reserve(3 * aliveTris / 2);
            for (size_t t = 0; t < T.size(); ++t) {
                if (!triAlive[t]) continue;
                for (int i = 0; i < 3; ++i) {
                    const int a = T[t][i], b = T[t][(i + 1) % 3];
                    if (a < b) edges.emplace_back((P[a] - P[b]).lengthSqr(), a, b);
                }
            }
            // keys are unique (the vertex pair), so the pop order does not depend on the heap's layout;
            // heapify in O(E) rather than E pushes
            std::priority_queue<Entry, std::vector<Entry>, std::greater<Entry>> q(std::greater<Entry>(), std::move(edges));
            while (!q.empty() && aliveTris > target) {
                entries.clear();
                while (!q.empty() && entries.size() < batchSize) {
                    const Entry e = q.top();
                    q.pop();
                    // a removed vertex stays removed: such an entry is dropped here as the one-at-a-time loop
                    // would drop it at its turn (most entries are such)
                    if (vertAlive[std::get<1>(e)] && vertAlive[std::get<2>(e)]) entries.push_back(e);
                }
                tbb::parallel_for(tbb::blocked_range<size_t>(0, entries.size(), 1), [&](const tbb::blocked_range<size_t>& r) {
                    Scratch& s = scratch.local();
                    for (size_t i = r.begin(); i != r.end(); ++i)
                        evaluate(std::get<1>(entries[i]), std::get<2>(entries[i]), s, batch[i]);
                });
                ++epoch;
                size_t i = 0;
                bool pushed = false;
                // The smallest entry this batch pushed comes before any larger entry, and right after an
                // equal one (a kept vertex that did not move pushes its unchanged edges again).
                Entry minPushed;
                while (i < entries.size() && aliveTris > target) {
                    if (pushed && !(entries[i] < minPushed)) break;
                    Decision& d = batch[i++];
                    if (std::any_of(d.region.begin(), d.region.end(), [&](int x) { return touched[x] == epoch; }))
                        evaluate(d.a, d.b, ser, d); // the mesh changed around it: as it is now
                    stats.rejectedLink += d.link;
                    stats.rejectedShape += d.shape;
                    stats.rejectedMap += d.map;
                    if (d.kept < 0) continue;
                    for (int x : d.region) touched[x] = epoch;
                    apply(d);
                    neighbours(d.kept, ser.nv);
                    for (int w : ser.nv) {
                        const Entry e((P[d.kept] - P[w]).lengthSqr(), std::min(d.kept, w), std::max(d.kept, w));
                        if (!pushed || e < minPushed) minPushed = e;
                        pushed = true;
                        q.push(e);
                    }
                }
                for (; i < entries.size(); ++i) q.push(entries[i]); // not reached: popped again in order
            }
            if (stats.collapses == before) break;
            if (pass == 0 && opt.giveUpAboveTarget > 0 && double(aliveTris) > opt.giveUpAboveTarget * double(target)) {
                stats.stalled = true;
                return;
            }
        }
        for (int r = 0; r < std::max(opt.flipRounds, opt.smoothRounds); ++r) {
            size_t flips = 0;
            for (size_t t = 0; t < T.size() && r < opt.flipRounds; ++t) {
                if (!triAlive[t]) continue;
                for (int i = 0; i < 3; ++i) {
                    const int a = T[t][i], b = T[t][(i + 1) % 3];
                    if (a < b && flip(a, b)) {
                        ++flips;
                        break; // triangle t changed
                    }
                }
            }
            size_t moved = 0;
            if (r < opt.smoothRounds)
                for (size_t v = 0; v < P.size(); ++v)
                    if (vertAlive[v] && smooth(int(v), 0.5)) ++moved;
            if (flips == 0 && moved == 0) break;
        }
    }

    const std::vector<Vec3>& P0; ///< fine vertex positions
    std::vector<Vec3> P;         ///< positions of the current mesh (base vertices move when smoothed)
    std::vector<Tri> T;
    std::vector<std::vector<int>> fineVT; ///< fine triangles of each fine vertex
    const std::vector<Tri>& fineTris;     ///< the fine triangles
    std::vector<char> triAlive, vertAlive;
    std::vector<std::vector<int>> vt, faceVerts;
    std::vector<int> fineFace;
    std::vector<int> blockOf;    ///< block of each vertex in the parallel sweep (blockSweep())
    std::vector<Vec3> fineN;
    std::vector<Vec3> fineC;     ///< bounding sphere of each fine triangle: centre ...
    std::vector<double> fineR;   ///< ... and radius
    size_t aliveTris = 0;
    double maxAssigned2 = 0.0;

private:
    const BaseMapOptions& opt;
    BaseMapStats& stats;
    double maxEdge2 = 0, maxErr2 = 0, cosNormal = 0, cosTurn = 0, cosMinAngle = 0, minArea2 = 0;
    Scratch ser;     ///< scratch of the serial steps (applying, re-evaluating, flips, smoothing)
    Decision serD;   ///< their fine vertices and assignments
};

} // namespace

BaseMap build_base_map(const Mesh& fine, const BaseMapOptions& o, BaseMapStats* statsOut)
{
    const auto start = std::chrono::steady_clock::now();
    if (!(o.voxelSize > 0) || !(o.trianglesPerBase >= 1) || !(o.maxEdgeVoxels > 0) || !(o.maxErrorVoxels > 0) ||
        !(o.maxNormalDeviationDegrees > 0 && o.maxNormalDeviationDegrees <= 180) ||
        !(o.maxTurnDegrees > 0 && o.maxTurnDegrees <= 180) || !(o.minAngleDegrees >= 0 && o.minAngleDegrees <= 60) ||
        o.maxValence < 4 || o.passes < 1 || o.flipRounds < 0 || o.smoothRounds < 0 || o.batch < 1 || o.parallelBlocks < 0 || !(o.minBlockVoxels > 0) ||
        !(o.giveUpAboveTarget == 0.0 || o.giveUpAboveTarget > 1.0))
        throw OptionError("build_base_map: need voxelSize > 0, trianglesPerBase >= 1, maxEdgeVoxels > 0, "
                          "maxErrorVoxels > 0, angles in range, maxValence >= 4, passes >= 1, flipRounds and smoothRounds >= 0, "
                          "batch >= 1, parallelBlocks >= 0, minBlockVoxels > 0, giveUpAboveTarget 0 or > 1");
    const ValidationReport rep = validate(fine, ValidateOptions{0.0, 180.0, false});
    if (!rep.ok()) throw InputError("build_base_map: the fine mesh must be closed, manifold and oriented: " + rep.message);
    BaseMapStats st;
    st.fineTriangles = fine.triangleCount();
    const size_t target = o.targetTriangles > 0 ? o.targetTriangles
                                                : size_t(double(fine.triangleCount()) / o.trianglesPerBase);
    st.targetTriangles = std::max<size_t>(target, 4);
    Simplifier s(fine, o, st);
    s.run(st.targetTriangles);
    if (st.stalled) {
        st.baseTriangles = s.aliveTris;
        st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        if (statsOut) *statsOut = st;
        return BaseMap{};
    }

    BaseMap map;
    map.fine = fine;
    // compact the base: alive vertices and triangles in index order
    std::vector<int> vIndex(fine.vertexCount(), -1), tIndex(s.T.size(), -1);
    for (size_t v = 0; v < fine.vertexCount(); ++v)
        if (s.vertAlive[v]) {
            vIndex[v] = int(map.baseVertexFine.size());
            map.baseVertexFine.push_back(int(v));
            map.base.points.push_back(s.P[v]);
        }
    for (size_t t = 0; t < s.T.size(); ++t)
        if (s.triAlive[t]) {
            tIndex[t] = int(map.base.triangles.size());
            const Tri& c = s.T[t];
            map.base.triangles.push_back({vIndex[c[0]], vIndex[c[1]], vIndex[c[2]]});
        }
    map.base.vertexLevel.assign(map.base.points.size(), 0);
    const size_t nv = fine.vertexCount();
    map.fineFace.assign(nv, -1);
    map.fineBary.assign(nv, {0, 0, 0});
    for (size_t v = 0; v < nv; ++v) {
        if (s.vertAlive[v] && s.fineFace[v] < 0) {
            const int t = s.vt[v].front();
            map.fineFace[v] = tIndex[t];
            for (int i = 0; i < 3; ++i) map.fineBary[v][i] = s.T[t][i] == int(v) ? 1.0 : 0.0;
        } else if (s.fineFace[v] >= 0) {
            const int t = s.fineFace[v];
            map.fineFace[v] = tIndex[t];
            const Tri& c = s.T[t];
            Vec3 uvw;
            openvdb::math::closestPointOnTriangleToPoint(s.P[c[0]], s.P[c[1]], s.P[c[2]], fine.points[v], uvw);
            map.fineBary[v] = {uvw[0], uvw[1], uvw[2]};
        }
    }
    // patches: a fine triangle belongs to the base triangles of its corners (all of a base vertex's fan)
    std::vector<std::pair<int, int>> pairs; // (base triangle, fine triangle)
    pairs.reserve(fine.triangleCount() * 3);
    std::vector<int> sets;
    for (size_t f = 0; f < fine.triangleCount(); ++f) {
        sets.clear();
        for (int c : fine.triangles[f]) {
            if (s.vertAlive[c]) {
                for (int t : s.vt[c]) sets.push_back(tIndex[t]);
            }
            if (s.fineFace[c] >= 0) sets.push_back(tIndex[s.fineFace[c]]);
        }
        std::sort(sets.begin(), sets.end());
        sets.erase(std::unique(sets.begin(), sets.end()), sets.end());
        for (int T : sets) pairs.emplace_back(T, int(f));
    }
    std::sort(pairs.begin(), pairs.end());
    map.patchOffset.assign(map.base.triangles.size() + 1, 0);
    for (const auto& pr : pairs) ++map.patchOffset[pr.first + 1];
    for (size_t T = 0; T < map.base.triangles.size(); ++T) map.patchOffset[T + 1] += map.patchOffset[T];
    map.patchTris.resize(pairs.size());
    for (size_t k = 0; k < pairs.size(); ++k) map.patchTris[k] = pairs[k].second;
    patch_boxes(map);

    st.baseTriangles = map.base.triangleCount();
    st.baseVertices = map.base.vertexCount();
    st.maxAssignedDistance = std::sqrt(s.maxAssigned2);
    st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    require_valid(map.base, "build_base_map: base mesh", ValidateOptions{0.0, 180.0, false});
    if (statsOut) *statsOut = st;
    return map;
}

} // namespace vdb_isofit
