#include "vdb_isofit/decimate.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/mesh_edit.h"
#include "vdb_isofit/timer.h"

#include <algorithm>
#include <cmath>
#include <queue>
#include <string>
#include <tuple>
#include <vector>

namespace vdb_isofit {

using detail::MeshEditor;
using detail::kPi;
using detail::seconds_since;
using detail::edge_length;
using detail::require_closed_manifold;

DecimateStats decimate(Mesh& mesh, const DecimateOptions& opt)
{
    const auto start = std::chrono::steady_clock::now();
    if (!(opt.alpha > 0) || !(opt.voxelSize > 0))
        throw OptionError("decimate: alpha and voxelSize must be positive; pass e.g. --alpha 0.5");
    if (!(opt.maxNormalChangeDegrees > 0 && opt.maxNormalChangeDegrees <= 180))
        throw OptionError("decimate: maxNormalChangeDegrees must be in (0, 180]");
    if (!(opt.maxFoldDegrees > 90 && opt.maxFoldDegrees <= 180))
        throw OptionError("decimate: maxFoldDegrees must be in (90, 180]");
    DecimateStats st;
    st.trianglesBefore = mesh.triangleCount();
    st.verticesBefore = mesh.vertexCount();
    MeshEditor ed(mesh);
    require_closed_manifold(ed, "decimate");
    const double thr = opt.alpha * opt.voxelSize;
    const double minArea = opt.minAreaVoxels2 * opt.voxelSize * opt.voxelSize;
    const double cosTurn = std::cos(opt.maxNormalChangeDegrees * kPi / 180.0);
    const double cosFold = std::cos(opt.maxFoldDegrees * kPi / 180.0);

    // Pass 1: triangles with three short edges -> one vertex at the barycentre. Smallest perimeter first.
    {
        std::vector<std::pair<double, int>> cand;
        for (size_t t = 0; t < ed.tris.size(); ++t) {
            const Tri& tri = ed.tris[t];
            const double a = edge_length(ed, tri[0], tri[1]), b = edge_length(ed, tri[1], tri[2]),
                         c = edge_length(ed, tri[2], tri[0]);
            if (a < thr && b < thr && c < thr) cand.emplace_back(a + b + c, int(t));
        }
        std::sort(cand.begin(), cand.end());
        for (auto& [perim, t] : cand) {
            (void)perim;
            if (!ed.triAlive[t]) continue;
            const Tri tri = ed.tris[t];
            if (!(edge_length(ed, tri[0], tri[1]) < thr && edge_length(ed, tri[1], tri[2]) < thr &&
                  edge_length(ed, tri[2], tri[0]) < thr))
                continue;  // an earlier collapse moved a corner
            const Vec3 bary = (ed.points[tri[0]] + ed.points[tri[1]] + ed.points[tri[2]]) / 3.0;
            const int keep = std::min({tri[0], tri[1], tri[2]});
            ed.begin();
            bool ok = true;
            for (int k = 0; k < 3 && ok; ++k)
                if (tri[k] != keep) ok = ed.collapse(keep, tri[k], bary);
            if (ok && ed.checkTouched(minArea, cosTurn, cosFold)) {
                ed.commit();
                ++st.pass1Collapses;
            } else {
                ed.rollback();
                ++st.pass1Skipped;
            }
        }
    }

    // Pass 2: remaining short edges -> midpoint, shortest first (ties by vertex indices).
    {
        using Entry = std::tuple<double, int, int>;
        std::priority_queue<Entry, std::vector<Entry>, std::greater<Entry>> pq;
        auto pushEdgesOf = [&](int v) {
            for (int n : ed.neighbours(v)) {
                const double l = edge_length(ed, v, n);
                if (l < thr) pq.emplace(l, std::min(v, n), std::max(v, n));
            }
        };
        for (size_t t = 0; t < ed.tris.size(); ++t) {
            if (!ed.triAlive[t]) continue;
            const Tri& tri = ed.tris[t];
            for (int k = 0; k < 3; ++k) {
                const int u = tri[k], v = tri[(k + 1) % 3];
                if (u < v && edge_length(ed, u, v) < thr) pq.emplace(edge_length(ed, u, v), u, v);
            }
        }
        while (!pq.empty()) {
            auto [l, u, v] = pq.top();
            pq.pop();
            if (!ed.vertAlive[u] || !ed.vertAlive[v]) continue;
            int t0, t1;
            if (!ed.edgeTriangles(u, v, t0, t1)) continue;
            const double now = edge_length(ed, u, v);
            if (now != l) {
                if (now < thr) pq.emplace(now, u, v);
                continue;
            }
            ed.begin();
            bool ok = ed.collapse(u, v, 0.5 * (ed.points[u] + ed.points[v]));
            if (ok && ed.checkTouched(minArea, cosTurn, cosFold)) {
                ed.commit();
                ++st.pass2Collapses;
                pushEdgesOf(u);
            } else {
                ed.rollback();
                ++st.pass2Skipped;
            }
        }
    }
    mesh = ed.toMesh();
    st.trianglesAfter = mesh.triangleCount();
    st.verticesAfter = mesh.vertexCount();
    st.seconds = seconds_since(start);
    return st;
}

} // namespace vdb_isofit
