#include "vdb_isofit/coarsen.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/iso_pull.h"
#include "vdb_isofit/mesh_edit.h"
#include "vdb_isofit/timer.h"

#include <algorithm>
#include <cmath>
#include <queue>
#include <string>
#include <tuple>
#include <vector>

namespace vdb_isofit {

using namespace detail;

CoarsenStats coarsen_base_mesh(Mesh& mesh, const openvdb::FloatGrid& phi, const CoarsenOptions& opt)
{
    const auto start = std::chrono::steady_clock::now();
    if (!(opt.targetEdgeVoxels > 0) || !(opt.maxEdgeVoxels >= opt.targetEdgeVoxels) || !(opt.maxErrorVoxels > 0) ||
        !(opt.maxNormalChangeDegrees > 0 && opt.maxNormalChangeDegrees <= 180) ||
        !(opt.maxGradientAngleDegrees > 0 && opt.maxGradientAngleDegrees <= 180) ||
        !(opt.minAngleDegrees >= 0 && opt.minAngleDegrees <= 60) || opt.maxValence < 4 || opt.passes < 1 ||
        opt.newtonSteps < 0 || !(opt.minAreaVoxels2 > 0))
        throw OptionError("coarsen_base_mesh: need targetEdgeVoxels > 0, maxEdgeVoxels >= targetEdgeVoxels, "
                          "maxErrorVoxels > 0, maxNormalChangeDegrees and maxGradientAngleDegrees in (0, 180], "
                          "minAngleDegrees in [0, 60], "
                          "maxValence >= 4, passes >= 1, newtonSteps >= 0, minAreaVoxels2 > 0");
    if (!phi.transform().isLinear() || !phi.hasUniformVoxels())
        throw InputError("coarsen_base_mesh: phi needs a linear transform with uniform voxels; "
                         "resample the grid to cubic voxels");
    CoarsenStats st;
    st.trianglesBefore = mesh.triangleCount();
    MeshEditor ed(mesh);
    require_closed_manifold(ed, "coarsen_base_mesh");
    const IsoPuller puller(phi);
    const double vs = puller.voxel();
    const double target = opt.targetEdgeVoxels * vs;
    const double maxEdge2 = opt.maxEdgeVoxels * vs * opt.maxEdgeVoxels * vs;
    const double maxErr = opt.maxErrorVoxels * vs;
    const double minArea2 = 4.0 * opt.minAreaVoxels2 * vs * vs * opt.minAreaVoxels2 * vs * vs; // |n|^2 bound
    const double cosTurn = std::cos(opt.maxNormalChangeDegrees * kPi / 180.0);
    const double cosMinAngle = std::cos(opt.minAngleDegrees * kPi / 180.0);
    const double cosGrad = std::cos(opt.maxGradientAngleDegrees * kPi / 180.0);

    // version[v] changes whenever v's fan changes: queue entries of an older version are stale.
    std::vector<unsigned> version(ed.points.size(), 0);
    using Entry = std::tuple<double, int, int, unsigned, unsigned>;
    std::priority_queue<Entry, std::vector<Entry>, std::greater<Entry>> pq;
    auto push = [&](int u, int v) {
        if (u > v) std::swap(u, v);
        const double l = edge_length(ed, u, v);
        if (l < target) pq.emplace(l, u, v, version[u], version[v]);
    };

    std::vector<int> nu, nv;
    struct NewTri { int t; Vec3 n; };
    std::vector<NewTri> newTris;
    // Check the collapse of edge (u, v) to p; all checks before any edit.
    auto feasible = [&](int u, int v, int t0, int t1, const Vec3& p) -> int {
        // 0 ok, 1 link/valence, 2 turn/fold, 3 error, 4 angle, 5 long edge
        const int c = ed.opposite(t0, u, v), d = ed.opposite(t1, u, v);
        if (c == d || ed.valence(c) <= 3 || ed.valence(d) <= 3) return 1;
        const int merged = ed.valence(u) + ed.valence(v) - 4;
        if (merged < 3 || merged > opt.maxValence) return 1;
        nu = ed.neighbours(u);
        nv = ed.neighbours(v);
        int common = 0;
        for (size_t i = 0, j = 0; i < nu.size() && j < nv.size();) {
            if (nu[i] < nv[j]) ++i;
            else if (nv[j] < nu[i]) ++j;
            else { ++common; ++i; ++j; }
        }
        if (common != 2) return 1; // link condition: only c and d are common neighbours
        // the triangles that change: those of u and v except t0, t1
        newTris.clear();
        double worstOldCos = -1.0; // cosine of the worst (smallest) angle among the replaced triangles
        for (int w : {u, v})
            for (int t : ed.vertTris[w]) {
                const Tri& tri = ed.tris[t];
                worstOldCos = std::max(worstOldCos, tri_min_angle_cos(ed.points[tri[0]], ed.points[tri[1]], ed.points[tri[2]]));
                if (t != t0 && t != t1) newTris.push_back({t, ed.normal(t)});
            }
        const double minAngleCos = std::max(cosMinAngle, worstOldCos);
        for (const NewTri& nt : newTris) {
            const Tri& tri = ed.tris[nt.t];
            Vec3 q[3];
            int k0 = -1;
            for (int k = 0; k < 3; ++k) {
                const bool moved = tri[k] == u || tri[k] == v;
                q[k] = moved ? p : ed.points[tri[k]];
                if (moved) k0 = k;
            }
            const Vec3 n = (q[1] - q[0]).cross(q[2] - q[0]);
            const double n2 = n.lengthSqr(), o2 = nt.n.lengthSqr();
            if (n2 < minArea2) return 2;
            const double dot = n.dot(nt.n);
            if (dot <= 0 || dot * dot < cosTurn * cosTurn * n2 * o2) return 2;
            if ((q[(k0 + 1) % 3] - p).lengthSqr() > maxEdge2 || (q[(k0 + 2) % 3] - p).lengthSqr() > maxEdge2) return 5;
            if (tri_min_angle_cos(q[0], q[1], q[2]) > minAngleCos) return 4;
            // no fold against the unchanged neighbour across the outer edge (k0+1, k0+2)
            const int a = tri[(k0 + 1) % 3], b = tri[(k0 + 2) % 3];
            int s0, s1;
            if (!ed.edgeTriangles(a, b, s0, s1)) return 1;
            const int other = s0 == nt.t ? s1 : s0;
            const Tri& ot = ed.tris[other];
            const bool otherChanges = ot[0] == u || ot[1] == u || ot[2] == u || ot[0] == v || ot[1] == v || ot[2] == v;
            if (!otherChanges) {
                const Vec3 m = ed.normal(other);
                const double oldDot = nt.n.dot(m) / std::sqrt(o2 * m.lengthSqr());
                if (n.dot(m) / std::sqrt(n2 * m.lengthSqr()) < std::min(oldDot, 0.0)) return 2;
            }
        }
        // Error: the centroid and the (4,1,1)/6 point at the new vertex of every new triangle, and the
        // midpoint of every spoke (each spoke is shared by two of them); the ring's own edges did not change.
        auto near = [&](const Vec3& q) {
            Vec3 g;
            const double f = std::abs(puller.phiAndGradient(q, g));
            return std::isfinite(f) && f <= maxErr * g.length();
        };
        // the centroid's sample also checks the orientation: the triangle's normal within
        // maxGradientAngleDegrees of grad phi there (the surface's own normal), so nothing folds over
        auto nearAndFacing = [&](const Vec3& q, const Vec3& n) {
            Vec3 g;
            const double f = std::abs(puller.phiAndGradient(q, g));
            const double gl = g.length();
            return std::isfinite(f) && f <= maxErr * gl && n.dot(g) >= cosGrad * gl * n.length();
        };
        for (const NewTri& nt : newTris) {
            const Tri& tri = ed.tris[nt.t];
            int k0 = 0;
            for (int k = 0; k < 3; ++k)
                if (tri[k] == u || tri[k] == v) k0 = k;
            const Vec3& a = ed.points[tri[(k0 + 1) % 3]];
            const Vec3& b = ed.points[tri[(k0 + 2) % 3]];
            const Vec3 n = (a - p).cross(b - p);
            if (!nearAndFacing((p + a + b) / 3.0, n) || !near(0.5 * (p + a)) || !near((4.0 * p + a + b) / 6.0))
                return 3;
        }
        return 0;
    };

    // dirty[v]: v's fan changed since its edges were last queued. A later pass re-queues only edges with
    // a dirty end (the others were tried on the same fans and would be refused again).
    std::vector<char> dirty(ed.points.size(), 1), queued;
    for (int pass = 0; pass < opt.passes; ++pass) {
        const size_t before = st.collapses;
        queued.swap(dirty);
        dirty.assign(ed.points.size(), 0);
        for (size_t t = 0; t < ed.tris.size(); ++t) {
            if (!ed.triAlive[t]) continue;
            const Tri& tri = ed.tris[t];
            for (int k = 0; k < 3; ++k)
                if (tri[k] < tri[(k + 1) % 3] && (queued[tri[k]] || queued[tri[(k + 1) % 3]]))
                    push(tri[k], tri[(k + 1) % 3]);
        }
        while (!pq.empty()) {
            const auto [l, u, v, vu, vv] = pq.top();
            pq.pop();
            (void)l;
            if (!ed.vertAlive[u] || !ed.vertAlive[v] || version[u] != vu || version[v] != vv) continue;
            int t0, t1;
            if (!ed.edgeTriangles(u, v, t0, t1)) continue;
            // Candidate positions: the endpoints (half-edge collapses keep the input's vertices, which lie
            // on its surface) or the midpoint pulled onto {phi = 0}; the first that passes every check.
            Vec3 p;
            int why = 1;
            const int ncand = opt.keepInputVertices ? 2 : 1;
            for (int ci = 0; ci < ncand; ++ci) {
                const Vec3 cand = !opt.keepInputVertices
                                      ? puller.pull(0.5 * (ed.points[u] + ed.points[v]), opt.newtonSteps)
                                      : ed.points[ci == 0 ? u : v];
                why = feasible(u, v, t0, t1, cand);
                if (why == 0) { p = cand; break; }
                if (why == 1) break; // combinatorial: the same for every position
            }
            if (why != 0) {
                if (why == 1) ++st.rejectedLink;
                else if (why == 3) ++st.rejectedError;
                else ++st.rejectedShape;
                if (why == 2) ++st.rejectedTurn;
                if (why == 4) ++st.rejectedAngle;
                if (why == 5) ++st.rejectedLong;
                continue;
            }
            for (int t : ed.vertTris[u])
                for (int k = 0; k < 3; ++k) dirty[ed.tris[t][k]] = 1;
            for (int t : ed.vertTris[v])
                for (int k = 0; k < 3; ++k) dirty[ed.tris[t][k]] = 1;
            ed.collapse(u, v, p);
            ++st.collapses;
            ++version[u]; // u moved: its queued edges are stale (other lengths did not change)
            for (int w : ed.neighbours(u)) push(u, w);
        }
        if (st.collapses == before) break;
    }
    mesh = ed.toMesh();
    st.trianglesAfter = mesh.triangleCount();
    st.seconds = seconds_since(start);
    return st;
}

} // namespace vdb_isofit
