/// @file topology_fit.cpp
/// The topology-exact fit over a base map (topology_fit.h).

#include "vdb_isofit/topology_fit.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/project.h"
#include "vdb_isofit/refine.h"
#include "vdb_isofit/unfold.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cmath>

namespace vdb_isofit {

namespace {

/// Base triangles each vertex descends from (the base triangles of its incident leaf triangles), CSR.
struct VertexPatches
{
    std::vector<int> offset, list;
    void build(const Hierarchy& h)
    {
        const Mesh& m = h.mesh();
        std::vector<std::pair<int, int>> pairs;
        pairs.reserve(m.triangles.size() * 3);
        for (size_t t = 0; t < m.triangles.size(); ++t) {
            const int b = h.baseTriangle(int(t));
            for (int v : m.triangles[t]) pairs.emplace_back(v, b);
        }
        std::sort(pairs.begin(), pairs.end());
        pairs.erase(std::unique(pairs.begin(), pairs.end()), pairs.end());
        offset.assign(m.vertexCount() + 1, 0);
        for (const auto& p : pairs) ++offset[p.first + 1];
        for (size_t v = 0; v < m.vertexCount(); ++v) offset[v + 1] += offset[v];
        list.resize(pairs.size());
        for (size_t k = 0; k < pairs.size(); ++k) list[k] = pairs[k].second;
    }
};

class Fitter
{
public:
    Fitter(Hierarchy& h, const BaseMap& map, const LevelField& f0, const TopologyFitOptions& o, TopologyFitStats& st)
        : h(h), map(map), f0(f0), o(o), st(st)
    {
        fineN.resize(map.fine.triangles.size());
        for (size_t t = 0; t < fineN.size(); ++t) {
            const Tri& c = map.fine.triangles[t];
            const Vec3& a = map.fine.points[c[0]];
            Vec3 n = (map.fine.points[c[1]] - a).cross(map.fine.points[c[2]] - a);
            const double l = n.length();
            fineN[t] = l > 0 ? n / l : n;
        }
    }

    /// Place the listed vertices from the map (closest point on their patches), then snap onto S^0.
    /// Positions are read from the current points and written after all are computed. `walk`: a vertex
    /// whose Newton snap is refused takes the second route, the nearest point of S^0 by the sampler's walk
    /// (LevelField::Sampler::surfaceFoot) from its map point, within walkMaxVoxels and on a sheet facing
    /// the patch's way (land() uses it; the walk is not the default because it costs a few stencil fetches
    /// per refused vertex and most refusals are transient, mid-relaxation).
    void place(const std::vector<int>& vertices, bool walk = false)
    {
        std::vector<Vec3>& P = h.points();
        std::vector<Vec3> out(vertices.size());
        std::vector<unsigned char> onS0(vertices.size(), 0);
        const double h0 = f0.voxelSize, maxMove = o.snapMaxVoxels * h0;
        tbb::parallel_for(tbb::blocked_range<size_t>(0, vertices.size(), 256), [&](const tbb::blocked_range<size_t>& r) {
            const LevelField::Sampler smp(f0);
            for (size_t i = r.begin(); i != r.end(); ++i) {
                const int v = vertices[i];
                int ft = -1;
                const Vec3 q = closest_on_patches(map, vp.list.data() + vp.offset[v], vp.offset[v + 1] - vp.offset[v],
                                                  P[v], &ft);
                out[i] = q;
                if (ft < 0) continue;
                Vec3 x = q, g;
                bool ok = false;
                for (int k = 0; k < o.snapNewtonSteps; ++k) {
                    const double f = smp.phiAndGradient(x, g);
                    const double g2 = g.lengthSqr();
                    if (!(g2 > 0)) break;
                    x -= (f / g2) * g;
                    if ((x - q).length() > maxMove) break;
                    if (std::abs(f) / std::sqrt(g2) < 1e-4 * h0) { ok = true; break; }
                }
                if (!ok) {
                    const double f = smp.phiAndGradient(x, g);
                    const double gl = g.length();
                    ok = gl > 0 && std::abs(f) / gl < 1e-3 * h0 && (x - q).length() <= maxMove;
                }
                // the snap must end on a surface facing the patch's way (not the other sheet of a gap)
                if (ok) {
                    smp.phiAndGradient(x, g);
                    ok = g.dot(fineN[ft]) > 0.3 * g.length();
                }
                if (!ok && walk) {
                    // Second route: the walk follows grad phi from the map point, so within the bound it
                    // stays on the patch's side of a gap; the facing check rejects the other sheet.
                    Vec3 foot;
                    const bool reached = smp.surfaceFoot(q, o.walkMaxVoxels * h0, foot);
                    if (reached) {
                        smp.phiAndGradient(foot, g);
                        if (g.dot(fineN[ft]) > 0.3 * g.length()) {
                            x = foot;
                            ok = true;
                        }
                    }
                }
                if (ok) {
                    out[i] = x;
                    onS0[i] = 1;
                }
            }
        });
        size_t snapped = 0;
        for (size_t i = 0; i < vertices.size(); ++i) {
            P[vertices[i]] = out[i];
            snapped += onS0[i];
        }
        st.placed += vertices.size();
        st.snapped += snapped;
        st.snapRefused += vertices.size() - snapped;
        lastRefused = vertices.size() - snapped;
    }

    void placeAll()
    {
        std::vector<int> all(h.mesh().vertexCount());
        for (size_t v = 0; v < all.size(); ++v) all[v] = int(v);
        place(all);
        st.lastRefused = lastRefused;
    }

    /// Vertices not on S^0 (first-order distance above 1e-3 voxel): those whose snap was refused, and those
    /// undo_flips() sent back to a position off S^0 (a split's edge midpoint). Ascending.
    std::vector<int> offSurface() const
    {
        const std::vector<Vec3>& P = h.points();
        std::vector<unsigned char> off(P.size(), 0);
        const double tol = 1e-3 * f0.voxelSize;
        tbb::parallel_for(tbb::blocked_range<size_t>(0, P.size(), 1024), [&](const tbb::blocked_range<size_t>& r) {
            const LevelField::Sampler smp(f0);
            for (size_t v = r.begin(); v != r.end(); ++v) off[v] = std::abs(first_order_distance(smp, P[v])) > tol;
        });
        std::vector<int> list;
        for (size_t v = 0; v < off.size(); ++v)
            if (off[v]) list.push_back(int(v));
        return list;
    }

    /// Every vertex of `off` (offSurface()) is placed again with the walk as its second route
    /// (place(..., true)), and kept there even when that turns a triangle over. Returns how many vertices
    /// are still off S^0.
    size_t land(const std::vector<int>& off)
    {
        if (off.empty()) return 0;
        // No undo_flips() here: a vertex stuck off S^0 sits in a pleat, where undo_flips() kept sending it
        // back to a split's edge midpoint (bunny_ls: 47 vertices up to 1.43 voxels inside S^0, by the ears);
        // putting it on S^0 may turn a triangle, which the fold repair at the end takes out (unfold.h).
        place(off, true);
        ++st.landings;
        const size_t left = offSurface().size();
        st.landed += off.size() - std::min(off.size(), left);
        return left;
    }

    /// The end of the fit: the fold repair (unfold.h, as after the paper path's final projection) without
    /// and with a landing of the vertices left off S^0 first; the landing is kept unless it leaves more
    /// folded edges (at validate()'s angle). Measured: on bunny_ls 47 vertices by the ears stayed up to 1.43 voxels inside S^0
    /// (undo_flips() kept sending them back to a split's midpoint); landed and repaired, 0 off S^0, 0 folds,
    /// max error 1.42 -> 0.20 voxels. On the perforated test shell the landing left 2-3x the folds the
    /// repair could take out, so there it is not kept. Tried on the soak's 1000 volumes: a third candidate
    /// landing each vertex unless that adds a folded edge around it gave the same 994 valid and the same
    /// failing seeds (soak seed 505: 25 of 26 vertices stay off, every landing folds its star), so it is not
    /// here.
    /// Returns how many output vertices are off S^0 (offSurface() of the points kept), each off-surface
    /// set computed once: before the landing, after it, and after the landing's repair when it is kept.
    size_t finish()
    {
        if (o.unfold.maxPasses == 0) return land(offSurface());
        const std::vector<Vec3> start = h.points();
        const UnfoldStats plain = unfold(h.mesh(), h.points(), f0, o.unfold);
        st.foldedBefore = plain.foldedBefore;
        st.foldedAfter = plain.foldedAfter;
        const std::vector<int> offRepaired = offSurface();
        if (offRepaired.empty()) return 0;
        // Folds are compared at validate()'s angle (the output's invariant check): at the repair's own 120
        // degrees the landing's few extra near-folds would veto it where it takes the error below 1 voxel
        // (armadillo_ls: max 2.17 -> 0.83 voxels against the primal reference, 8 -> 11 folded edges).
        const Adjacency adj = Adjacency::build(h.mesh());
        const double foldAngle = ValidateOptions{}.foldAngleDegrees;
        const size_t plainFolds = count_folded_edges(h.mesh(), adj, h.points(), foldAngle);
        const std::vector<Vec3> repaired = h.points();
        h.points() = start;
        // The landing starts from the unrepaired points: the vertices off S^0 there (the repair moves some).
        land(offSurface());
        const UnfoldStats landed = unfold(h.mesh(), h.points(), f0, o.unfold);
        if (count_folded_edges(h.mesh(), adj, h.points(), foldAngle) <= plainFolds) {
            st.foldedBefore = landed.foldedBefore;
            st.foldedAfter = landed.foldedAfter;
            st.landingKept = true;
            return offSurface().size();
        }
        h.points() = repaired;
        return offRepaired.size();
    }

    /// undo_flips() against `before`, then the vertices it sent back try half and a quarter of their move
    /// (each again undone where it turns a triangle over). Returns undo_flips()' first count. Why: a vertex
    /// sent back stays where it was, for a split's new vertex the edge midpoint, which at a thin feature is
    /// voxels off S^0 (armadillo_fog: 40 vertices left off S^0 by up to 8.8 voxels, at a claw whose edges
    /// are 0.1-2 voxels). Part of the move keeps the star unturned and brings the vertex near its patch, so
    /// the next placement reaches it (armadillo_fog: 4 left off S^0, max against the primal reference 1.83
    /// -> 0.89 voxels, under 30 degrees 0.72 -> 0.35%; armadillo_ls 44 -> 0 off, 1.39 -> 1.22 voxels).
    size_t undo_turned(const std::vector<Vec3>& before)
    {
        std::vector<Vec3>& P = h.points();
        std::vector<std::pair<int, Vec3>> sent; // (vertex, its move's target), in the order sent back
        const size_t undone = undo_flips(h.mesh(), P, before, nullptr, &sent);
        if (undone == 0) return 0;
        for (const double part : {0.5, 0.25}) {
            // the vertices still sent back (the others' shorter moves were kept)
            auto back = [&](const std::pair<int, Vec3>& s) { return P[size_t(s.first)] == before[size_t(s.first)]; };
            if (std::none_of(sent.begin(), sent.end(), back)) break;
            const std::vector<Vec3> now = P;
            for (const auto& s : sent)
                if (back(s)) P[size_t(s.first)] = before[size_t(s.first)] + (s.second - before[size_t(s.first)]) * part;
            undo_flips(h.mesh(), P, now);
        }
        return undone;
    }

    void relaxRounds()
    {
        for (int r = 0; r < o.relaxRounds; ++r) {
            const Mesh& m = h.mesh();
            const std::vector<Vec3> before = h.points();
            const Adjacency adj = Adjacency::build(m);
            relax(m, adj, h.points(), o.relaxation);
            placeAll();
            st.undone += undo_turned(before);
        }
    }

    void afterSplit()
    {
        vp.build(h);
        const std::vector<Vec3> before = h.points();
        place(h.newVertices());
        st.undone += undo_turned(before);
        require_valid(h.mesh(), "topology_fit: after refinement", ValidateOptions{0.0, 180.0, false});
    }

    void run()
    {
        vp.build(h);
        placeAll();
        for (int s = 0; s < o.uniformSteps; ++s) {
            if (h.mesh().triangleCount() * 4 > o.maxTriangles) break;
            h.splitAll();
            afterSplit();
            ++st.uniformSteps;
        }
        relaxRounds();
        st.stopReason = "adaptive round limit reached";
        RefineOptions ro;
        ro.epsilon = o.epsilon;
        ro.minEdge = o.minEdge;
        for (int k = 0; k < o.adaptiveRounds; ++k) {
            std::vector<int> marked = mark_for_refinement(h.mesh(), f0, ro);
            st.marked = marked.size();
            if (marked.empty()) {
                st.stopReason = "no triangle exceeds epsilon";
                break;
            }
            const size_t T = h.mesh().triangleCount();
            bool limited = false;
            if (T + 6 * marked.size() > o.maxTriangles) {
                if (T + 6 * 16 > o.maxTriangles) {
                    st.stopReason = "triangle limit reached";
                    break;
                }
                marked = worst_marked(h.mesh(), f0, marked, (o.maxTriangles - T) / 6);
                limited = true;
            }
            h.split(marked);
            afterSplit();
            relaxRounds();
            ++st.adaptiveRounds;
            if (limited) {
                st.stopReason = "triangle limit reached";
                break;
            }
        }
        if (o.relaxRounds == 0) placeAll();
        st.lastRefused = finish();
        st.marked = mark_for_refinement(h.mesh(), f0, ro).size();
    }

private:
    Hierarchy& h;
    const BaseMap& map;
    const LevelField& f0;
    const TopologyFitOptions& o;
    TopologyFitStats& st;
    VertexPatches vp;
    std::vector<Vec3> fineN;
    size_t lastRefused = 0;
};

} // namespace

TopologyFitStats topology_fit(Hierarchy& h, const BaseMap& map, const LevelField& f0, const TopologyFitOptions& o)
{
    const auto start = std::chrono::steady_clock::now();
    if (!(o.epsilon > 0) || !(o.minEdge >= 0) || o.uniformSteps < 0 || o.adaptiveRounds < 0 || o.relaxRounds < 0 ||
        o.maxTriangles < 1 || !(o.snapMaxVoxels > 0) || o.snapNewtonSteps < 1 || !(o.walkMaxVoxels > 0))
        throw OptionError("topology_fit: need epsilon > 0, minEdge >= 0, uniformSteps, adaptiveRounds and relaxRounds "
                          ">= 0, maxTriangles >= 1, snapMaxVoxels > 0, snapNewtonSteps >= 1, walkMaxVoxels > 0");
    if (h.baseMesh().triangleCount() != map.base.triangleCount())
        throw InternalError("topology_fit: the hierarchy is not built on the map's base mesh (a bug)");
    TopologyFitStats st;
    Fitter f(h, map, f0, o, st);
    f.run();
    st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return st;
}

} // namespace vdb_isofit
