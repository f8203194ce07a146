#include "vdb_isofit/improve.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/iso_pull.h"
#include "vdb_isofit/mesh_edit.h"
#include "vdb_isofit/timer.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <tuple>
#include <vector>

namespace vdb_isofit {

using namespace detail;

ImproveStats improve_base_mesh(Mesh& mesh, const openvdb::FloatGrid& phi, const ImproveOptions& opt)
{
    const auto start = std::chrono::steady_clock::now();
    if (opt.rounds < 0 || opt.smoothingIterations < 0 || opt.newtonSteps < 0 || !(opt.targetEdgeVoxels > 0) ||
        !(opt.maxErrorVoxels >= 0) ||
        !(opt.smoothingDamping > 0 && opt.smoothingDamping <= 1))
        throw OptionError("improve_base_mesh: rounds, smoothingIterations, newtonSteps must be >= 0, "
                          "targetEdgeVoxels > 0 and smoothingDamping in (0, 1]");
    if (!phi.transform().isLinear() || !phi.hasUniformVoxels())
        throw InputError("improve_base_mesh: phi needs a linear transform with uniform voxels; "
                         "resample the grid to cubic voxels");
    ImproveStats st;
    {
        const MeshStats q = mesh_stats(mesh);
        st.minAngleMeanBefore = q.minAngleMeanDegrees;
        st.below30Before = q.shareMinAngleBelow30;
        st.valence6Before = q.shareValence6;
    }
    MeshEditor ed(mesh);
    require_closed_manifold(ed, "improve_base_mesh");
    const IsoPuller puller(phi);
    const double vs = puller.voxel();
    const double target = opt.targetEdgeVoxels * vs;
    const double minArea = opt.minAreaVoxels2 * vs * vs;
    const double cosTurn = std::cos(opt.maxNormalChangeDegrees * kPi / 180.0);
    const double cosFlip = std::cos(opt.maxFlipDihedralDegrees * kPi / 180.0);
    const double maxErr = opt.maxErrorVoxels * vs;
    // error guard: every triangle of v's fan stays near {phi = 0} (always true without the guard)
    auto fanNear = [&](int v) {
        if (maxErr <= 0) return true;
        for (int t : ed.vertTris[v])
            if (!triangle_near_surface(puller, ed, t, maxErr)) {
                ++st.rejectedError;
                return false;
            }
        return true;
    };

    auto sortedEdges = [&](bool longestFirst) {
        std::vector<std::tuple<double, int, int>> edges;
        for (size_t t = 0; t < ed.tris.size(); ++t) {
            if (!ed.triAlive[t]) continue;
            const Tri& tri = ed.tris[t];
            for (int k = 0; k < 3; ++k) {
                const int u = tri[k], v = tri[(k + 1) % 3];
                if (u < v) edges.emplace_back(longestFirst ? -edge_length(ed, u, v) : edge_length(ed, u, v), u, v);
            }
        }
        std::sort(edges.begin(), edges.end());
        return edges;
    };

    for (int round = 0; round < opt.rounds; ++round) {
        size_t changed = 0;
        if (opt.remesh && round < opt.rounds - opt.finalRoundsWithoutRemesh) {
            // split long edges (longest first) at the midpoint pulled onto the surface
            for (auto& [negl, u, v] : sortedEdges(true)) {
                if (-negl <= 4.0 / 3.0 * target) break;
                int t0, t1;
                if (!ed.edgeTriangles(u, v, t0, t1)) continue;
                if (edge_length(ed, u, v) <= 4.0 / 3.0 * target) continue;
                ed.begin();
                const Vec3 m = puller.pull(0.5 * (ed.points[u] + ed.points[v]), opt.newtonSteps);
                const int mv = ed.split(u, v, m);
                if (mv >= 0 && ed.checkTouched(minArea, cosTurn) && fanNear(mv)) {
                    ed.commit();
                    ++st.splits;
                    ++changed;
                } else {
                    ed.rollback();
                }
            }
            // collapse short edges (shortest first) when no edge of the result becomes long
            for (auto& [l, u, v] : sortedEdges(false)) {
                if (l >= 0.8 * target) break;
                if (!ed.vertAlive[u] || !ed.vertAlive[v]) continue;
                int t0, t1;
                if (!ed.edgeTriangles(u, v, t0, t1)) continue;
                if (edge_length(ed, u, v) >= 0.8 * target) continue;
                const Vec3 m = puller.pull(0.5 * (ed.points[u] + ed.points[v]), opt.newtonSteps);
                bool longEdge = false;
                for (int w : {u, v})
                    for (int n : ed.neighbours(w))
                        if (n != u && n != v && (ed.points[n] - m).length() > 4.0 / 3.0 * target) longEdge = true;
                if (longEdge) continue;
                ed.begin();
                if (ed.collapse(u, v, m) && ed.checkTouched(minArea, cosTurn) && fanNear(u)) {
                    ed.commit();
                    ++st.collapses;
                    ++changed;
                } else {
                    ed.rollback();
                }
            }
        }
        if (opt.flips) {
            for (auto& [l, u, v] : sortedEdges(false)) {
                (void)l;
                int t0, t1;
                if (!ed.edgeTriangles(u, v, t0, t1)) continue;
                const int c = ed.opposite(t0, u, v), d = ed.opposite(t1, u, v);
                const Vec3 n0 = ed.normal(t0), n1 = ed.normal(t1);
                if (n0.dot(n1) < cosFlip * n0.length() * n1.length()) continue;  // not flat enough
                auto dev = [](int val) { return (val - 6) * (val - 6); };
                const int vu = ed.valence(u), vv = ed.valence(v), vc = ed.valence(c), vd = ed.valence(d);
                const int before = dev(vu) + dev(vv) + dev(vc) + dev(vd);
                const int after = dev(vu - 1) + dev(vv - 1) + dev(vc + 1) + dev(vd + 1);
                const Vec3 &pu = ed.points[u], &pv = ed.points[v], &pc = ed.points[c], &pd = ed.points[d];
                const double angBefore = std::min(tri_min_angle(pu, pv, pc), tri_min_angle(pv, pu, pd));
                const double angAfter = std::min(tri_min_angle(pu, pd, pc), tri_min_angle(pd, pv, pc));
                // valence first (without a bad angle loss), else a clear min-angle gain at equal valence
                const bool want = (after < before && angAfter >= std::min(angBefore, 25.0) - 1e-9) ||
                                  (after == before && angAfter > angBefore + 5.0);
                if (!want) continue;
                ed.begin();
                if (ed.flip(u, v) && ed.checkTouched(minArea, cosTurn) &&
                    (maxErr <= 0 || (triangle_near_surface(puller, ed, t0, maxErr) &&
                                     triangle_near_surface(puller, ed, t1, maxErr)))) {
                    ed.commit();
                    ++st.flips;
                    ++changed;
                } else {
                    ed.rollback();
                }
            }
        }
        // tangential smoothing (area-weighted centroid of the incident triangles' centroids, tangential
        // part only), Jacobi-style into a buffer, then pull back onto the iso-surface; moves that fold or
        // degenerate a triangle are undone vertex by vertex in index order (deterministic).
        std::vector<Vec3> scratchNormals;
        for (int it = 0; it < opt.smoothingIterations; ++it) {
            const size_t nv = ed.points.size();
            std::vector<Vec3> next(ed.points);
            for (size_t v = 0; v < nv; ++v) {
                if (!ed.vertAlive[v] || ed.vertTris[v].empty()) continue;
                Vec3 c(0.0);
                double w = 0.0;
                for (int t : ed.vertTris[v]) {
                    const Tri& tri = ed.tris[t];
                    const double a = 0.5 * ed.normal(t).length();
                    c += a * (ed.points[tri[0]] + ed.points[tri[1]] + ed.points[tri[2]]) / 3.0;
                    w += a;
                }
                if (w <= 0) continue;
                Vec3 d = c / w - ed.points[v];
                const Vec3 n = vertex_normal(ed, int(v));
                d -= n * d.dot(n);
                next[v] = puller.pull(ed.points[v] + opt.smoothingDamping * d, opt.newtonSteps);
            }
            for (size_t v = 0; v < nv; ++v) {
                if (!ed.vertAlive[v] || ed.vertTris[v].empty()) continue;
                // a move changes no connectivity: check only v's triangles (area, normal turn, no fold
                // against their neighbours across v's edges)
                const Vec3 old = ed.points[v];
                std::vector<Vec3>& oldN = scratchNormals;
                oldN.clear();
                for (int t : ed.vertTris[v]) oldN.push_back(ed.normal(t));
                ed.points[v] = next[v];
                bool ok = true;
                for (size_t i = 0; i < ed.vertTris[v].size() && ok; ++i) {
                    const int t = ed.vertTris[v][i];
                    const Vec3 n = ed.normal(t);
                    const double nl = n.length(), ol = oldN[i].length();
                    if (0.5 * nl < minArea || n.dot(oldN[i]) < cosTurn * nl * ol) ok = false;
                    const Tri& tri = ed.tris[t];
                    for (int k = 0; k < 3 && ok; ++k) {
                        int t0, t1;
                        if (!ed.edgeTriangles(tri[k], tri[(k + 1) % 3], t0, t1)) { ok = false; break; }
                        const Vec3 m = ed.normal(t1);
                        if (n.dot(m) < -0.9 * nl * m.length()) ok = false;
                    }
                }
                if (ok && !fanNear(int(v))) ok = false;
                if (!ok) {
                    ed.points[v] = old;
                    ++st.rejectedMoves;
                }
            }
        }
        if (changed == 0 && opt.smoothingIterations == 0) break;
    }
    mesh = ed.toMesh();
    {
        const MeshStats q = mesh_stats(mesh);
        st.minAngleMeanAfter = q.minAngleMeanDegrees;
        st.below30After = q.shareMinAngleBelow30;
        st.valence6After = q.shareValence6;
    }
    st.seconds = seconds_since(start);
    return st;
}

} // namespace vdb_isofit
