#include "vdb_isofit/improve.h"

#include "vdb_isofit/coverage.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/iso_pull.h"
#include "vdb_isofit/mesh_edit.h"
#include "vdb_isofit/timer.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

namespace vdb_isofit {

using namespace detail;

namespace {

constexpr signed char kMoveOk = 0, kMoveFolds = 1, kMoveFarFromSurface = 2, kMoveUncovers = 3;

/// Vertices whose positions the check of a move of v reads: those of v's triangles and of the triangles
/// across their edges (sorted, unique). Symmetric: w is in v's set exactly when v is in w's (a triangle
/// of v equals or shares an edge with a triangle of w).
void move_reads(const MeshEditor& ed, int v, std::vector<int>& out)
{
    out.clear();
    for (int t : ed.vertTris[v]) {
        const Tri& tri = ed.tris[t];
        for (int k = 0; k < 3; ++k) {
            out.push_back(tri[k]);
            int t0, t1;
            if (ed.edgeTriangles(tri[k], tri[(k + 1) % 3], t0, t1))
                for (int x : ed.tris[t1]) out.push_back(x);
        }
    }
    std::sort(out.begin(), out.end());
    out.erase(std::unique(out.begin(), out.end()), out.end());
}

/// Verdict on moving v from pos(v) to `to`, the other vertices at pos(w): kMoveFolds when one of v's
/// triangles would degenerate (area below minArea), turn its normal beyond acos(cosTurn) or fold against a
/// neighbour across one of its edges (normals' cosine below cosFold); kMoveFarFromSurface when, with
/// maxErr > 0, a face sample of v's fan would lie farther than maxErr (world units) from {phi = 0}; kMoveUncovers when `guard` is given and the
/// move would leave a crossing it covered uncovered (coverage.h); else kMoveOk. Reads only the positions of
/// move_reads(v). Thread-safe given its own puller.
/// `across[t][k]`: the triangle across edge (tri[k], tri[k+1]) of triangle t, -1 when the edge has no twin
/// (built once per round before smoothing: moves change no connectivity).
template<typename Pos>
signed char move_verdict(const MeshEditor& ed, const std::vector<std::array<int, 3>>& across, int v, const Vec3& to,
                         const Pos& pos, const IsoPuller& puller, double minArea, double cosTurn, double cosFold,
                         double maxErr, const CoverageGuard* guard, bool orient)
{
    const Vec3& from = pos(v);
    auto at = [&](int w, bool moved) -> const Vec3& { return w == v ? (moved ? to : from) : pos(w); };
    auto normal = [&](int t, bool moved) {
        const Tri& tri = ed.tris[t];
        const Vec3 &a = at(tri[0], moved), &b = at(tri[1], moved), &c = at(tri[2], moved);
        return (b - a).cross(c - a);
    };
    for (int t : ed.vertTris[v]) {
        const Vec3 o = normal(t, false), n = normal(t, true);
        const double nl = n.length(), ol = o.length();
        if (0.5 * nl < minArea || n.dot(o) < cosTurn * nl * ol) return kMoveFolds;
        for (int k = 0; k < 3; ++k) {
            const int t1 = across[t][k];
            if (t1 < 0) return kMoveFolds;
            const Vec3 m = normal(t1, true);
            if (n.dot(m) < cosFold * nl * m.length()) return kMoveFolds;
        }
    }
    if (orient)
        for (int t : ed.vertTris[v]) {
            const Tri& tri = ed.tris[t];
            if (!triangle_faces_out(puller, at(tri[0], true), at(tri[1], true), at(tri[2], true))) return kMoveFolds;
        }
    if (maxErr > 0)
        for (int t : ed.vertTris[v]) {
            const Tri& tri = ed.tris[t];
            if (!triangle_near_surface(puller, at(tri[0], true), at(tri[1], true), at(tri[2], true), maxErr))
                return kMoveFarFromSurface;
        }
    if (guard) {
        thread_local std::vector<CoverageGuard::Corners> before, after;
        before.clear();
        after.clear();
        for (int t : ed.vertTris[v]) {
            const Tri& tri = ed.tris[t];
            before.push_back({at(tri[0], false), at(tri[1], false), at(tri[2], false)});
            after.push_back({at(tri[0], true), at(tri[1], true), at(tri[2], true)});
        }
        if (!guard->keeps(before, after, (to - from).length())) return kMoveUncovers;
    }
    return kMoveOk;
}

/// The flip rule of improve_base_mesh (a pure function of the mesh): true when edge (u, v) exists, its two
/// triangles t0 (u->v) and t1 are within acos(cosFlip) of coplanar, and flipping it to (c, d) lowers
/// sum (valence - 6)^2 over the four vertices without dropping the smaller min angle below
/// min(old, 25 deg), or raises the min angle by 5 deg at equal valence cost. c and d are set whenever the
/// edge exists, else -1.
bool flip_wanted(const MeshEditor& ed, int u, int v, double cosFlip, int& t0, int& t1, int& c, int& d)
{
    c = d = -1;
    if (!ed.edgeTriangles(u, v, t0, t1)) return false;
    c = ed.opposite(t0, u, v);
    d = ed.opposite(t1, u, v);
    // the cheap test first: a flip that raises the valence cost is never wanted (both clauses below need
    // after <= before), and most edges of a marching-cubes mesh fail it
    auto dev = [](int val) { return (val - 6) * (val - 6); };
    const int vu = ed.valence(u), vv = ed.valence(v), vc = ed.valence(c), vd = ed.valence(d);
    const int before = dev(vu) + dev(vv) + dev(vc) + dev(vd);
    const int after = dev(vu - 1) + dev(vv - 1) + dev(vc + 1) + dev(vd + 1);
    if (after > before) return false;
    const Vec3 n0 = ed.normal(t0), n1 = ed.normal(t1);
    if (n0.dot(n1) < cosFlip * n0.length() * n1.length()) return false;  // not flat enough
    const Vec3 &pu = ed.points[u], &pv = ed.points[v], &pc = ed.points[c], &pd = ed.points[d];
    const double angBefore = std::min(tri_min_angle(pu, pv, pc), tri_min_angle(pv, pu, pd));
    const double angAfter = std::min(tri_min_angle(pu, pd, pc), tri_min_angle(pd, pv, pc));
    // valence first (without a bad angle loss), else a clear min-angle gain at equal valence
    return (after < before && angAfter >= std::min(angBefore, 25.0) - 1e-9) ||
           (after == before && angAfter > angBefore + 5.0);
}

/// The first n edges' midpoints pulled onto {phi = 0} by `steps` Newton steps, in parallel (each
/// reads only its two end points): the same points as the serial pulls.
std::vector<Vec3> pulled_midpoints(const MeshEditor& ed, const std::vector<std::tuple<double, int, int>>& edges,
                                   size_t n, const openvdb::FloatGrid& phi, int steps)
{
    std::vector<Vec3> out(n);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 1024), [&](const tbb::blocked_range<size_t>& r) {
        const IsoPuller pl(phi);
        for (size_t i = r.begin(); i != r.end(); ++i) {
            const int u = std::get<1>(edges[i]), v = std::get<2>(edges[i]);
            out[i] = pl.pull(0.5 * (ed.points[u] + ed.points[v]), steps);
        }
    });
    return out;
}

} // namespace

ImproveStats improve_base_mesh(Mesh& mesh, const openvdb::FloatGrid& phi, const ImproveOptions& opt,
                               const CrossingIndex* given)
{
    const auto start = std::chrono::steady_clock::now();
    if (opt.rounds < 0 || opt.smoothingIterations < 0 || opt.newtonSteps < 0 || !(opt.targetEdgeVoxels > 0) ||
        !(opt.maxErrorVoxels >= 0) || !(opt.coverageBoundVoxels >= 0) ||
        !(opt.smoothingDamping > 0 && opt.smoothingDamping <= 1) ||
        !(opt.maxFoldDegrees > 90 && opt.maxFoldDegrees <= 180))
        throw OptionError("improve_base_mesh: rounds, smoothingIterations, newtonSteps must be >= 0, "
                          "targetEdgeVoxels > 0, maxErrorVoxels and coverageBoundVoxels >= 0, "
                          "smoothingDamping in (0, 1] and maxFoldDegrees in (90, 180]");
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
    const double cosFold = std::cos(opt.maxFoldDegrees * kPi / 180.0);
    const double cosFlip = std::cos(opt.maxFlipDihedralDegrees * kPi / 180.0);
    const double maxErr = opt.maxErrorVoxels * vs;
    // coverage guard: the crossings an edit's triangles covered stay covered (coverage.h)
    std::vector<Vec3> crossings;
    std::vector<Vec3> outward;
    std::optional<CrossingIndex> crossingIndex;
    std::optional<CoverageGuard> guard;
    if (opt.coverageBoundVoxels > 0) {
        if (!given) {
            crossings = surface_crossings(phi, &outward);
            crossingIndex.emplace(crossings, outward, crossing_cell(vs));
        }
        guard.emplace(given ? *given : *crossingIndex, opt.coverageBoundVoxels * vs);
    }
    // An edit's check: remember() its triangles before, then kept() compares them with the ones after.
    std::vector<CoverageGuard::Corners> fanBefore, fanAfter;
    auto corners = [&](const std::vector<int>& tris, std::vector<CoverageGuard::Corners>& out) {
        for (int t : tris) {
            const Tri& tri = ed.tris[t];
            out.push_back({ed.points[tri[0]], ed.points[tri[1]], ed.points[tri[2]]});
        }
    };
    auto remember = [&](const std::vector<int>& tris) {
        fanBefore.clear();
        if (guard) corners(tris, fanBefore);
    };
    auto kept = [&](const std::vector<int>& tris) {
        if (!guard) return true;
        fanAfter.clear();
        corners(tris, fanAfter);
        if (guard->keeps(fanBefore, fanAfter)) return true;
        ++st.rejectedCoverage;
        return false;
    };
    // orientation: no triangle of the edit faces against grad phi (ImproveOptions::keepOrientation)
    auto facesOut = [&](const std::vector<int>& tris) {
        if (!opt.keepOrientation) return true;
        for (int t : tris) {
            const Tri& tri = ed.tris[t];
            if (!triangle_faces_out(puller, ed.points[tri[0]], ed.points[tri[1]], ed.points[tri[2]])) {
                ++st.rejectedOrientation;
                return false;
            }
        }
        return true;
    };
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
        // (length, u, v) keys are unique, so the parallel sort gives the serial order
        tbb::parallel_sort(edges.begin(), edges.end());
        return edges;
    };

    // The smoothing moves are guarded in every round: guarding only the remeshing rounds left 391 of the
    // MRI brain's crossings beyond a voxel of its base.
    const CoverageGuard* smoothGuard = guard ? &*guard : nullptr;
    for (int round = 0; round < opt.rounds; ++round) {
        size_t changed = 0;
        if (opt.remesh && round < opt.rounds - opt.finalRoundsWithoutRemesh) {
            // split long edges (longest first) at the midpoint pulled onto the surface; a split moves no
            // existing vertex, so every candidate's pulled midpoint is known before the serial pass
            const auto longEdges = sortedEdges(true);
            const size_t nLong = size_t(std::find_if(longEdges.begin(), longEdges.end(), [&](const auto& e) {
                                            return -std::get<0>(e) <= 4.0 / 3.0 * target;
                                        }) - longEdges.begin());
            const std::vector<Vec3> splitAt = pulled_midpoints(ed, longEdges, nLong, phi, opt.newtonSteps);
            for (size_t i = 0; i < nLong; ++i) {
                const int u = std::get<1>(longEdges[i]), v = std::get<2>(longEdges[i]);
                int t0, t1;
                if (!ed.edgeTriangles(u, v, t0, t1)) continue;
                if (edge_length(ed, u, v) <= 4.0 / 3.0 * target) continue;
                remember({t0, t1});
                ed.begin();
                const Vec3& m = splitAt[i];
                const int mv = ed.split(u, v, m);
                // (the pulled midpoint can leave the plane of a gap's bottom)
                if (mv >= 0 && kept(ed.vertTris[mv]) && ed.checkTouched(minArea, cosTurn, cosFold) &&
                    facesOut(ed.vertTris[mv]) && fanNear(mv)) {
                    ed.commit();
                    ++st.splits;
                    ++changed;
                } else {
                    ed.rollback();
                }
            }
            // collapse short edges (shortest first) when no edge of the result becomes long; a collapse
            // moves only the vertex it keeps, so the midpoints pulled before the pass stay exact for the
            // edges whose ends no earlier collapse moved
            const auto shortEdges = sortedEdges(false);
            const size_t nShort = size_t(std::find_if(shortEdges.begin(), shortEdges.end(), [&](const auto& e) {
                                             return std::get<0>(e) >= 0.8 * target;
                                         }) - shortEdges.begin());
            const std::vector<Vec3> collapseAt = pulled_midpoints(ed, shortEdges, nShort, phi, opt.newtonSteps);
            std::vector<char> moved(ed.points.size(), 0);
            for (size_t i = 0; i < nShort; ++i) {
                const int u = std::get<1>(shortEdges[i]), v = std::get<2>(shortEdges[i]);
                if (!ed.vertAlive[u] || !ed.vertAlive[v]) continue;
                int t0, t1;
                if (!ed.edgeTriangles(u, v, t0, t1)) continue;
                if (edge_length(ed, u, v) >= 0.8 * target) continue;
                const Vec3 m = moved[u] || moved[v] ? puller.pull(0.5 * (ed.points[u] + ed.points[v]), opt.newtonSteps)
                                                    : collapseAt[i];
                // no edge of the merged fan longer than 4/3 target (the fans' other vertices)
                bool longEdge = false;
                for (int w : {u, v})
                    for (int t : ed.vertTris[w])
                        for (int n : ed.tris[t])
                            if (n != u && n != v && (ed.points[n] - m).length() > 4.0 / 3.0 * target) longEdge = true;
                if (longEdge) continue;
                if (guard) {
                    std::vector<int> fans = ed.vertTris[u];
                    for (int t : ed.vertTris[v]) // the two triangles of edge (u, v) are in both fans
                        if (std::find(ed.vertTris[u].begin(), ed.vertTris[u].end(), t) == ed.vertTris[u].end())
                            fans.push_back(t);
                    remember(fans);
                }
                ed.begin();
                if (ed.collapse(u, v, m) && kept(ed.vertTris[u]) && ed.checkTouched(minArea, cosTurn, cosFold) &&
                    facesOut(ed.vertTris[u]) && fanNear(u)) {
                    moved[u] = 1;
                    ed.commit();
                    ++st.collapses;
                    ++changed;
                } else {
                    ed.rollback();
                }
            }
        }
        if (opt.flips) {
            const auto edges = sortedEdges(false);
            // Each edge's rule is first evaluated in parallel on the mesh as the pass finds it. A flip
            // changes only the valences and triangles of its four vertices (and no position), so an
            // edge none of whose four vertices an earlier flip of this pass touched gets the same answer
            // serially: only wanted edges and edges next to a flip are evaluated again, in the serial
            // order, which keeps the result of the plain serial pass for any thread count (measured on the
            // MRI brain's base, 8 rounds: 3.50M edge visits, 77k guessed wanted, 296k evaluated again).
            struct Guess { int c = -1, d = -1; char want = 0; };
            std::vector<Guess> guess(edges.size());
            if (opt.parallelChecks) {
                tbb::parallel_for(tbb::blocked_range<size_t>(0, edges.size(), 2048), [&](const tbb::blocked_range<size_t>& r) {
                    for (size_t i = r.begin(); i != r.end(); ++i) {
                        int t0, t1;
                        Guess& g = guess[i];
                        g.want = flip_wanted(ed, std::get<1>(edges[i]), std::get<2>(edges[i]), cosFlip, t0, t1, g.c, g.d);
                    }
                });
            }
            std::vector<char> touched(ed.points.size(), 0);
            for (size_t i = 0; i < edges.size(); ++i) {
                const int u = std::get<1>(edges[i]), v = std::get<2>(edges[i]);
                const Guess& g = guess[i];
                if (opt.parallelChecks && !g.want && !touched[u] && !touched[v] && (g.c < 0 || (!touched[g.c] && !touched[g.d])))
                    continue;
                int t0, t1, c, d;
                if (!flip_wanted(ed, u, v, cosFlip, t0, t1, c, d)) continue;
                remember({t0, t1});
                ed.begin();
                // (a flip's diagonal can span a narrow gap's walls)
                if (ed.flip(u, v) && kept({t0, t1}) && ed.checkTouched(minArea, cosTurn, cosFold) && facesOut({t0, t1}) &&
                    (maxErr <= 0 || (triangle_near_surface(puller, ed, t0, maxErr) &&
                                     triangle_near_surface(puller, ed, t1, maxErr)))) {
                    ed.commit();
                    ++st.flips;
                    ++changed;
                    touched[u] = touched[v] = touched[c] = touched[d] = 1;
                } else {
                    ed.rollback();
                }
            }
        }
        // tangential smoothing (area-weighted centroid of the incident triangles' centroids, tangential
        // part only), Jacobi-style into a buffer, then pull back onto the iso-surface; moves that fold or
        // degenerate a triangle are undone vertex by vertex in index order (deterministic). The verdicts read
        // the triangle across each edge from a table (edge lookups were most of their cost), built once per
        // round: smoothing moves change no connectivity.
        std::vector<std::array<int, 3>> across;
        if (opt.smoothingIterations > 0) {
            across.assign(ed.tris.size(), std::array<int, 3>{-1, -1, -1});
            tbb::parallel_for(tbb::blocked_range<size_t>(0, ed.tris.size(), 2048), [&](const tbb::blocked_range<size_t>& r) {
                for (size_t t = r.begin(); t != r.end(); ++t) {
                    if (!ed.triAlive[t]) continue;
                    const Tri& tri = ed.tris[t];
                    for (int k = 0; k < 3; ++k) {
                        int t0, t1;
                        if (ed.edgeTriangles(tri[k], tri[(k + 1) % 3], t0, t1)) across[t][k] = t1;
                    }
                }
            });
        }
        for (int it = 0; it < opt.smoothingIterations; ++it) {
            const size_t nv = ed.points.size();
            const std::vector<Vec3> old(ed.points);
            std::vector<Vec3> next(old);
            auto movable = [&](size_t v) { return ed.vertAlive[v] && !ed.vertTris[v].empty(); };
            // targets: each vertex reads only the old positions, so the ranges are independent
            tbb::parallel_for(tbb::blocked_range<size_t>(0, nv, 1024), [&](const tbb::blocked_range<size_t>& r) {
                const IsoPuller pl(phi);
                for (size_t v = r.begin(); v != r.end(); ++v) {
                    if (!movable(v)) continue;
                    Vec3 c(0.0);
                    double w = 0.0;
                    for (int t : ed.vertTris[v]) {
                        const Tri& tri = ed.tris[t];
                        const double a = 0.5 * ed.normal(t).length();
                        c += a * (old[tri[0]] + old[tri[1]] + old[tri[2]]) / 3.0;
                        w += a;
                    }
                    if (w <= 0) continue;
                    Vec3 d = c / w - old[v];
                    const Vec3 n = vertex_normal(ed, int(v));
                    d -= n * d.dot(n);
                    next[v] = pl.pull(old[v] + opt.smoothingDamping * d, opt.newtonSteps);
                }
            });
            // The undo pass is serial by definition: vertex v's check sees the earlier vertices' moves where
            // they were accepted (w < v: next[w] accepted, else old[w]; w > v: old[w]). That makes the
            // accepted flags the solution of a lower-triangular system, which a fixed-point iteration solves
            // in parallel: every verdict first on the guess that all moves are accepted, then, round after
            // round, again only for the vertices after a vertex whose flag changed in the previous round and
            // whose check reads its position (the relation is symmetric: see move_verdict), each reading the
            // flags as the previous round left them. A vertex's flag is final once those of the earlier
            // vertices it reads are, so the rounds end, with the serial pass's flags and verdicts for any
            // thread count. Rounds measured: 3-5 per smoothing step (MRI brain: 7.8k first refusals of 214k
            // vertices, 33k verdicts again; aniso_head: 3.0k of 19k, 9.5k again). Before, those were
            // checked again serially: aniso_head's improvement 1.28-1.39 -> 1.21-1.29 s (same meshes).
            std::vector<signed char> verdict(nv, kMoveOk);
            if (opt.parallelChecks) {
                std::vector<char> accepted(nv, 1);
                auto check = [&](const std::vector<int>* list) {
                    const size_t n = list ? list->size() : nv;
                    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, list ? 64 : 1024), [&](const tbb::blocked_range<size_t>& r) {
                        const IsoPuller pl(phi);
                        for (size_t j = r.begin(); j != r.end(); ++j) {
                            const size_t v = list ? size_t((*list)[j]) : j;
                            if (!movable(v)) continue;
                            const int vi = int(v);
                            verdict[v] = move_verdict(ed, across, vi, next[v],
                                                      [&](int w) -> const Vec3& { return w < vi && accepted[w] ? next[w] : old[w]; },
                                                      pl, minArea, cosTurn, cosFold, maxErr, smoothGuard, opt.keepOrientation);
                        }
                    });
                };
                check(nullptr);
                std::vector<int> changedFlags, work, reads;
                for (size_t v = 0; v < nv; ++v)
                    if (movable(v) && verdict[v] != kMoveOk) changedFlags.push_back(int(v));
                std::vector<char> queued(nv, 0);
                while (!changedFlags.empty()) {
                    // flags first, then the vertices to check again (Jacobi: all read the same flags)
                    for (int w : changedFlags) accepted[size_t(w)] = verdict[size_t(w)] == kMoveOk;
                    work.clear();
                    for (int w : changedFlags) {
                        move_reads(ed, w, reads);
                        for (int x : reads)
                            if (x > w && !queued[size_t(x)] && movable(size_t(x))) {
                                queued[size_t(x)] = 1;
                                work.push_back(x);
                            }
                    }
                    for (int x : work) queued[size_t(x)] = 0;
                    check(&work);
                    changedFlags.clear();
                    for (int x : work)
                        if ((verdict[size_t(x)] == kMoveOk) != bool(accepted[size_t(x)])) changedFlags.push_back(x);
                }
            } else {
                for (size_t v = 0; v < nv; ++v) {  // the plain serial pass (the tests compare both)
                    if (!movable(v)) continue;
                    const int vi = int(v);
                    verdict[v] = move_verdict(ed, across, vi, next[v], [&](int w) -> const Vec3& { return ed.points[w]; },
                                              puller, minArea, cosTurn, cosFold, maxErr, smoothGuard, opt.keepOrientation);
                    if (verdict[v] == kMoveOk) ed.points[v] = next[v];
                }
            }
            for (size_t v = 0; v < nv; ++v) {
                if (!movable(v)) continue;
                const signed char r = verdict[v];
                if (r == kMoveOk) {
                    ed.points[v] = next[v];
                    continue;
                }
                ++st.rejectedMoves;
                if (r == kMoveFarFromSurface) ++st.rejectedError;
                if (r == kMoveUncovers) ++st.rejectedCoverage;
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
