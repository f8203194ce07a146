/// @file fit.cpp
/// The level schedule of paper section 4 and the output measurement.

#include "vdb_isofit/fit.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/timer.h"
#include "vdb_isofit/volume.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iomanip>
#include <optional>
#include <sstream>
#include <string>

namespace vdb_isofit {

namespace {

using detail::Clock;
using detail::seconds_since;

void say(const FitOptions& o, const std::string& line)
{
    if (o.progress) o.progress(line);
}


/// undo_flips() at level 0 (FitOptions::undoFlips), exempting the triangles that faced against S^0 before.
/// `orientation` (single-level runs, FitOptions::keepOrientation): a move that leaves a triangle facing
/// against grad phi^0 at its centroid (triangles_against_surface()) that did not before goes back too,
/// repeated with the flip undo until neither finds one (at most 20 passes): the fold checks compare
/// neighbours, and a patch can turn inside out over several edges (measured: FitOptions::keepOrientation).
void undo_flips_at_level0(const Mesh& mesh, std::vector<Vec3>& points, const std::vector<Vec3>& before,
                          const LevelField& f, bool orientation)
{
    const std::vector<unsigned char> against = triangles_against_surface(mesh, before, f);
    undo_flips(mesh, points, before, &against);
    if (!orientation) return;
    for (int it = 0; it < 20; ++it) {
        const std::vector<unsigned char> now = triangles_against_surface(mesh, points, f);
        size_t restored = 0;
        for (size_t t = 0; t < now.size(); ++t) { // serial, in triangle order: deterministic
            if (!now[t] || against[t]) continue;
            for (int v : mesh.triangles[t])
                if (points[v] != before[v]) {
                    points[v] = before[v];
                    ++restored;
                }
        }
        if (restored == 0) break;
        undo_flips(mesh, points, before, &against);
    }
}

/// The projection of vertices that already lie on (or next to) S^l: the search along the normal is held to
/// FitOptions::onSurfaceSearchVoxels (see there why).
ProjectOptions on_surface_projection(const FitOptions& o)
{
    ProjectOptions p = o.projection;
    p.maxDistanceVoxels = std::min(p.maxDistanceVoxels, o.onSurfaceSearchVoxels);
    return p;
}

/// One projection, then `rounds` of (relax, project). The last step is always a projection, so the
/// vertices end on S^l (except the failures, which are counted).
/// `onLevel`: the mesh's vertices were projected onto S^l before (refine() projects its new vertices; for a
/// single-level run the base mesh lies on S^0), so every projection here searches the short distance;
/// otherwise (the first fit at a level, from the coarser level's surface) the first projection searches the
/// full bound. Projections after a relaxation step always search the short distance (the vertex was on S^l).
/// `undoFolds`: moves that fold an edge go back too (undo_folds(); single-level runs, see fit_hierarchy).
ProjectStats fit_rounds(Hierarchy& h, const LevelField& f, int rounds, const FitOptions& o, LevelStats& ls,
                        bool onLevel, const CoverageGuard* guard, bool undoFolds)
{
    const Mesh& mesh = h.mesh();
    const Adjacency adj = Adjacency::build(mesh);
    const ProjectOptions near = on_surface_projection(o);
    std::vector<Vec3> before;
    if (o.undoFlips && f.level == 0) before = h.points();
    ProjectStats first = project(mesh, adj, f, h.points(), onLevel ? near : o.projection);
    if (o.undoFlips && f.level == 0) {
        undo_flips_at_level0(mesh, h.points(), before, f, undoFolds && o.keepOrientation);
        if (undoFolds) undo_folds(mesh, adj, h.points(), before, o.unfold.foldAngleDegrees);
    }
    ls.meanMove = first.meanMove;
    ls.maxMove = first.maxMove;
    ProjectStats last = first;
    std::vector<int> failed;
    for (int r = 0; r < rounds; ++r) {
        before = h.points();
        relax(mesh, adj, h.points(), o.relaxation);
        last = project(mesh, adj, f, h.points(), near, nullptr, &failed);
        // A vertex that relaxation moved to where projection finds no sheet (a tight fold, a sub-voxel
        // feature) goes back to where it was, on S^l: relaxation must not cost accuracy.
        for (int v : failed) h.points()[v] = before[v];
        if (!failed.empty()) { // count what is really left off S^l after the restore
            const std::vector<int> again = failed;
            const ProjectStats re = project(mesh, adj, f, h.points(), near, &again);
            last.failed = re.failed;
        }
        // Coverage first: its restores to `before` can leave a star half moved, which the flip undo then
        // resolves (measured in the other order, with an undo after the fold repair as well: the outputs
        // kept folded edges, MRI brain 52, wm_tracts 150; in this order and without it, 0 and 2).
        if (guard && f.level == 0) ls.uncoverUndone += undo_uncovering(mesh, adj, h.points(), before, *guard);
        if (o.undoFlips && f.level == 0) {
            undo_flips_at_level0(mesh, h.points(), before, f, undoFolds && o.keepOrientation);
            if (undoFolds) undo_folds(mesh, adj, h.points(), before, o.unfold.foldAngleDegrees);
        }
        ++ls.rounds;
    }
    ls.projectionFailures = last.failed;
    return last;
}

/// (relax, project) rounds restricted to the vertices created by the last split and their one-rings: after
/// an adaptive pass only that neighbourhood changed, so the rest of the mesh is left as it is (and the cost
/// follows the refined area, not the mesh size).
void local_rounds(Hierarchy& h, const LevelField& f, int rounds, const FitOptions& o, LevelStats& ls,
                  const CoverageGuard* guard, bool undoFolds)
{
    const Mesh& mesh = h.mesh();
    // Only the rings of that neighbourhood are needed: first those of the new vertices (to find their
    // neighbours), then those of the whole neighbourhood (relaxation and projection).
    std::vector<int> fresh = h.newVertices();
    std::sort(fresh.begin(), fresh.end());
    const Adjacency freshAdj = Adjacency::build(mesh, fresh);
    std::vector<unsigned char> fixed(mesh.vertexCount(), 1);
    for (int v : fresh) {
        fixed[v] = 0;
        for (int k = freshAdj.offset[v]; k < freshAdj.offset[v + 1]; ++k) fixed[freshAdj.ring[k]] = 0;
    }
    std::vector<int> subset;
    for (size_t v = 0; v < fixed.size(); ++v)
        if (!fixed[v]) subset.push_back(int(v));
    if (subset.empty()) return;
    const Adjacency adj = Adjacency::build(mesh, subset);
    std::optional<Adjacency> fullAdj;
    std::vector<Vec3> before;
    std::vector<int> failed;
    for (int r = 0; r < rounds; ++r) {
        before = h.points();
        relax(mesh, adj, h.points(), o.relaxation, &fixed);
        const ProjectStats p = project(mesh, adj, f, h.points(), on_surface_projection(o), &subset, &failed);
        for (int v : failed) h.points()[v] = before[v]; // as in fit_rounds
        if (guard && f.level == 0) ls.uncoverUndone += undo_uncovering(mesh, adj, h.points(), before, *guard);
        if (o.undoFlips && f.level == 0) {
            undo_flips_at_level0(mesh, h.points(), before, f, undoFolds && o.keepOrientation);
            if (undoFolds) {
                if (!fullAdj) fullAdj = Adjacency::build(mesh); // (adj holds the neighbourhood's rings only)
                undo_folds(mesh, *fullAdj, h.points(), before, o.unfold.foldAngleDegrees);
            }
        }
        ls.projectionFailures = p.failed;
        ++ls.rounds;
    }
}

/// The pipeline's own invariant check: topology only (closed, manifold, oriented). Geometric folds are
/// reported by the tests and the stats, not turned into a failure of a long run.
double mean_edge_length(const Mesh& m)
{
    double sum = 0.0;
    for (const Tri& t : m.triangles)
        for (int e = 0; e < 3; ++e) sum += (m.points[t[e]] - m.points[t[(e + 1) % 3]]).length();
    return m.triangles.empty() ? 0.0 : sum / (3.0 * double(m.triangles.size()));
}

void check_mesh(const Hierarchy& h, const char* where)
{
    ValidateOptions vo;
    vo.checkGeometry = false;
    require_valid(h.mesh(), where, vo);
}

std::string level_line(const LevelStats& ls, int L, const Hierarchy& h, const char* what)
{
    std::ostringstream s;
    s.precision(3);
    s << "level " << ls.level << " of " << L << ": " << what << ", " << h.mesh().vertexCount() << " vertices, "
      << h.mesh().triangleCount() << " triangles, " << ls.projectionFailures << " failed projections, "
      << std::fixed << ls.seconds << " s";
    return s.str();
}


} // namespace

void check_options(const FitOptions& o)
{
    if (!(o.epsilon >= 0.0)) throw OptionError("epsilon must be >= 0 world units (0 = use epsilon in voxels)");
    if (o.epsilon == 0.0 && !(o.epsilonVoxels > 0.0))
        throw OptionError("epsilon in voxels must be > 0, got " + std::to_string(o.epsilonVoxels));
    if (!(o.coarseEpsilonScale > 0.0)) throw OptionError("coarse epsilon scale must be > 0");
    if (!(o.abortLevel0FailureShare >= 0.0 && o.abortLevel0FailureShare <= 1.0))
        throw OptionError("the level-0 failure share that stops a fit must be in [0, 1], got " +
                          std::to_string(o.abortLevel0FailureShare));
    if (o.minUniformSteps < 0) throw OptionError("minimum uniform steps must be >= 0");
    if (o.roundsPerLevel < 0 || o.adaptiveRounds < 0 || o.roundsAfterRefine < 0)
        throw OptionError("fit round counts must be >= 0");
    if (!(o.minEdgeVoxels >= 0.0)) throw OptionError("minimum edge must be >= 0 voxels");
    if (!(o.uniformMinEdgeVoxels > 0.0)) throw OptionError("uniform-step minimum edge must be > 0 voxels");
    if (o.maxTriangles < 1) throw OptionError("maximum triangle count must be >= 1");
    if (!(o.onSurfaceSearchVoxels > 0.0)) throw OptionError("on-surface search bound must be > 0 voxels");
    if (!(o.coverageBoundVoxels >= 0.0))
        throw OptionError("coverage bound must be >= 0 voxels (0 = off), got " + std::to_string(o.coverageBoundVoxels));
    check_options(o.projection);
    if (!(o.relaxation.damping > 0.0 && o.relaxation.damping <= 1.0))
        throw OptionError("relaxation damping must be in (0, 1], got " + std::to_string(o.relaxation.damping));
    if (o.relaxation.iterations < 1) throw OptionError("relaxation iterations must be >= 1");
    if (o.relaxation.shapeSteps < 0) throw OptionError("relaxation shapeSteps must be >= 0");
}

double epsilon_world(const FitOptions& o, double h0)
{
    return o.epsilon > 0.0 ? o.epsilon : o.epsilonVoxels * h0;
}

void fit_hierarchy(Hierarchy& h, const std::vector<LevelField>& levels, const FitOptions& o, FitStats& stats,
                   const CrossingIndex* given)
{
    check_options(o);
    if (levels.empty()) throw InternalError("fit_hierarchy: no levels (a bug)");
    const int L = int(levels.size()) - 1;
    const double h0 = levels[0].voxelSize;
    const double eps = epsilon_world(o, h0);
    stats.epsilonWorld = eps;
    stats.epsilonVoxels = eps / h0;
    const double minEdge = o.minEdgeVoxels * h0;
    // The coverage guard of the level-0 relaxation (FitOptions::coverageBoundVoxels): phi^0's crossings.
    // Single-level runs only: there the base mesh is level 0's marching cubes, improved under the same
    // guard, so it covers S^0 with voxel-sized stars. Coming down from level 1 the stars are coarse and
    // the mesh does not cover S^0 yet (the 256^3 vessel, 5 levels: 269k moves undone, 15 failed
    // projections, max error 1.50 voxels instead of 0.20).
    std::vector<Vec3> crossings;
    std::vector<Vec3> outward;
    std::optional<CrossingIndex> crossingIndex;
    std::optional<CoverageGuard> coverageGuard;
    if (o.coverageBoundVoxels > 0 && L == 0) {
        if (!given) {
            crossings = surface_crossings(levels[0], &outward);
            crossingIndex.emplace(crossings, outward, crossing_cell(h0));
        }
        coverageGuard.emplace(given ? *given : *crossingIndex, o.coverageBoundVoxels * h0);
    }
    const CoverageGuard* guard = coverageGuard ? &*coverageGuard : nullptr;
    // Moves that fold an edge are undone on single-level runs only (FitOptions::undoFlips): coming down
    // the 256^3 vessel's 5 levels the undo left 2 vertices off S^0 and a face 1.10 voxels off.
    const bool undoFolds = o.undoFlips && L == 0;

    auto refine_options = [&](int l, bool uniform) {
        RefineOptions ro;
        ro.uniform = uniform;
        ro.epsilon = l == 0 ? eps : o.coarseEpsilonScale * std::ldexp(eps, l);
        ro.minEdge = minEdge;
        ro.projection = o.projection;
        return ro;
    };

    // Coarse-to-fine: fit at level l, then refine against it. With a single level, start at 0.
    int uniformDone = 0;
    // Successive markings at level 0 re-evaluate only the triangles that changed (refine.h, MarkCache).
    MarkCache markCache;
    for (int l = std::max(0, L - 1); l >= 0; --l) {
        const auto t0 = Clock::now();
        const LevelField& f = levels[l];
        LevelStats ls;
        ls.level = l;
        ls.voxelSize = f.voxelSize;
        ls.trianglesIn = h.mesh().triangleCount();
        // The first fit at a level starts from the coarser level's surface, except in a single-level run,
        // whose base mesh was made on S^0 (pulled onto it by the base improvement).
        fit_rounds(h, f, o.roundsPerLevel, o, ls, L == 0, guard, undoFolds);

        if (l == 0) {
            // Uniform steps the coarse levels did not supply (e.g. a two-level pyramid of a thin object):
            // they make the interior regular (new vertices have valence 6) before the adaptive pass.
            while (uniformDone < o.minUniformSteps &&
                   mean_edge_length(h.mesh()) >= std::max(2.0 * minEdge, o.uniformMinEdgeVoxels * h0) &&
                   4 * h.mesh().triangleCount() <= o.maxTriangles) {
                const RefineStats rs = refine(h, f, refine_options(0, true));
                check_mesh(h, "fit: after a uniform step at level 0");
                ++uniformDone;
                ls.uniform = true;
                ls.refineMarked = rs.marked;
                ls.trianglesOut = h.mesh().triangleCount();
                ls.verticesOut = h.mesh().vertexCount();
                ls.seconds = seconds_since(t0);
                say(o, level_line(ls, L, h, "fitted, uniform step"));
                stats.perLevel.push_back(ls);
                ls = LevelStats();
                ls.level = 0;
                ls.voxelSize = f.voxelSize;
                ls.trianglesIn = h.mesh().triangleCount();
                fit_rounds(h, f, o.roundsAfterRefine, o, ls, true, guard, undoFolds);
            }
        }
        const bool uniform = l >= 1 && o.uniformCoarseLevels;
        const size_t T = h.mesh().triangleCount();
        if (uniform && 4 * T > o.maxTriangles) {
            stats.warnings.push_back("level " + std::to_string(l) + ": uniform step skipped (triangle limit)");
        } else {
            // Adaptive passes are held to the triangle limit too (a marked triangle becomes at most 4, plus
            // balance and closure): on noisy scans nearly every triangle exceeds a sub-voxel epsilon.
            const RefineOptions ro = refine_options(l, uniform);
            RefineStats ms;
            std::vector<int> marked;
            if (!uniform) marked = mark_for_refinement(h.mesh(), f, ro, &ms, &markCache);
            if (!uniform && o.refineWorstWithinBudget && T + 6 * marked.size() > o.maxTriangles &&
                T + 6 * 64 <= o.maxTriangles) {
                marked = worst_marked(h.mesh(), f, marked, (o.maxTriangles - T) / 6);
                stats.warnings.push_back("level " + std::to_string(l) + ": adaptive pass limited to the " +
                                         std::to_string(marked.size()) + " worst triangles (triangle limit)");
            }
            if (!uniform && T + 6 * marked.size() > o.maxTriangles) {
                stats.warnings.push_back("level " + std::to_string(l) + ": adaptive pass skipped (triangle limit)");
                ls.refineBlocked = ms.blockedByMinEdge;
            } else {
                const RefineStats rs = refine(h, f, ro, uniform ? nullptr : &marked);
                uniformDone += uniform ? 1 : 0;
                ls.uniform = uniform;
                ls.refineMarked = uniform ? rs.marked : marked.size();
                ls.refineBlocked = uniform ? rs.blockedByMinEdge : ms.blockedByMinEdge;
                check_mesh(h, "fit: after refinement");
            }
        }
        ls.trianglesOut = h.mesh().triangleCount();
        ls.verticesOut = h.mesh().vertexCount();
        ls.seconds = seconds_since(t0);
        say(o, level_line(ls, L, h, uniform ? "fitted, uniform step" : "fitted, adaptive step"));
        stats.perLevel.push_back(ls);
        // (Auto's stop, ExtractOptions::paperAbortFailureShare: such fits never ended on S^0)
        if (l == 0 && L > 0 && o.abortLevel0FailureShare > 0.0 && ls.projectionFailures > o.abortLevel0MinFailures &&
            double(ls.projectionFailures) > o.abortLevel0FailureShare * double(ls.verticesOut)) {
            stats.aborted = true;
            stats.projectionFailures = ls.projectionFailures;
            stats.stopReason = "stopped at level 0 before the adaptive passes: " + std::to_string(ls.projectionFailures) +
                               " failed projection(s)";
            say(o, "level 0: " + stats.stopReason + " (abortLevel0FailureShare)");
            return;
        }
    }

    // Adaptive rounds at level 0 until nothing exceeds epsilon (or a limit).
    const LevelField& f0 = levels[0];
    stats.stopReason = "adaptive round limit reached";
    stats.adaptiveRoundsDone = 0;
    for (int k = 0; k < o.adaptiveRounds; ++k) {
        const LevelStats& prev = stats.perLevel.back();
        if (prev.refineMarked == 0 && !prev.uniform) {
            stats.stopReason = prev.refineBlocked ? "only triangles at the minimum edge length exceed epsilon"
                                                  : "no triangle exceeds epsilon";
            break;
        }
        const auto t0 = Clock::now();
        LevelStats ls;
        ls.level = 0;
        ls.voxelSize = f0.voxelSize;
        ls.trianglesIn = h.mesh().triangleCount();
        local_rounds(h, f0, o.roundsAfterRefine, o, ls, guard, undoFolds);
        RefineOptions ro = refine_options(0, false);
        // Stop before the triangle limit: a marked triangle becomes at most 4 (plus balance and closure).
        RefineStats ms;
        std::vector<int> marked = mark_for_refinement(h.mesh(), f0, ro, &ms, &markCache);
        const size_t T0 = h.mesh().triangleCount();
        bool limited = false;
        if (o.refineWorstWithinBudget && T0 + 6 * marked.size() > o.maxTriangles && T0 + 6 * 64 <= o.maxTriangles) {
            marked = worst_marked(h.mesh(), f0, marked, (o.maxTriangles - T0) / 6);
            limited = true;
        }
        // Ending the adaptive rounds early: the round's figures are recorded as they are.
        auto record_stop = [&](const char* reason) {
            stats.stopReason = reason;
            ls.trianglesOut = h.mesh().triangleCount();
            ls.verticesOut = h.mesh().vertexCount();
            ls.seconds = seconds_since(t0);
            stats.perLevel.push_back(ls);
        };
        if (T0 + 6 * marked.size() > o.maxTriangles) {
            record_stop("triangle limit reached");
            break;
        }
        // Refining around vertices whose projection failed only multiplies them (their triangles exceed
        // epsilon because the vertex is off the surface, and their new midpoints fail too): stop when the
        // failures grew in this round.
        if (k > 0 && ls.projectionFailures > prev.projectionFailures) {
            record_stop("projection failures grew");
            break;
        }
        const RefineStats rs = refine(h, f0, ro, &marked);
        check_mesh(h, "fit: after adaptive refinement");
        ls.refineMarked = rs.marked;
        ls.refineBlocked = ms.blockedByMinEdge;
        ls.trianglesOut = h.mesh().triangleCount();
        ls.verticesOut = h.mesh().vertexCount();
        ls.seconds = seconds_since(t0);
        stats.adaptiveRoundsDone = k + 1;
        say(o, level_line(ls, L, h, limited ? "adaptive round (worst triangles, triangle limit)" : "adaptive round"));
        stats.perLevel.push_back(ls);
        if (limited) { // the budget is spent
            stats.stopReason = "triangle limit reached";
            break;
        }
    }
    if (o.adaptiveRounds == 0) stats.stopReason = "no adaptive rounds requested";
    for (const std::string& w : stats.warnings)
        if (w.find("adaptive pass skipped (triangle limit)") != std::string::npos) stats.stopReason = "triangle limit reached";
    if (stats.perLevel.back().refineMarked == 0 && !stats.perLevel.back().uniform &&
        stats.stopReason == "adaptive round limit reached")
        stats.stopReason = "no triangle exceeds epsilon";

    // Final fit at level 0: relaxation rounds ending with a projection of every vertex onto S^0.
    const auto t0 = Clock::now();
    LevelStats fin;
    fin.level = 0;
    fin.voxelSize = f0.voxelSize;
    fin.trianglesIn = h.mesh().triangleCount();
    const ProjectStats last = fit_rounds(h, f0, o.roundsAfterRefine, o, fin, true, guard, undoFolds);
    if (o.unfold.maxPasses > 0) {
        UnfoldStats us = unfold(h.mesh(), h.points(), f0, o.unfold, guard);
        stats.foldedEdgesBeforeRepair = us.foldedBefore;
        // Folds the moves leave are flipped where the leaf mesh is the base mesh itself (one level, no
        // split: the flip keeps the subdivision connectivity, over a base that changes with it), and the
        // moves run again on the new connectivity. Elsewhere a flip would cut across the hierarchy's
        // triangles. Measured: the MRI brain, aniso_head and wm_tracts kept 1, 4 and 11 folded edges after
        // the moves, 0, 2 and 10 after the flips (what is left: creases of thin tracts no flip of the
        // edge lowers; none of the soak's seeds 1..1000 keeps a fold for the flips).
        const bool flips = o.unfold.flipPasses > 0 && L == 0 && h.maxLevel() == 0;
        for (int round = 0; flips && round < 3 && us.foldedAfter > 0; ++round) {
            Mesh m = h.mesh();
            const FoldFlipStats fs = flip_folds(m, f0, o.unfold);
            if (fs.flips == 0) break;
            stats.foldFlips += fs.flips;
            h = Hierarchy(m);
            us = unfold(h.mesh(), h.points(), f0, o.unfold, guard);
        }
        stats.foldedEdgesAfterRepair = us.foldedAfter;
    }
    fin.trianglesOut = fin.trianglesIn;
    fin.verticesOut = h.mesh().vertexCount();
    fin.seconds = seconds_since(t0);
    stats.projectionFailures = last.failed;
    stats.secondsFinal = fin.seconds;
    stats.uncoverUndone = 0;
    for (const LevelStats& x : stats.perLevel) stats.uncoverUndone += x.uncoverUndone;
    stats.uncoverUndone += fin.uncoverUndone;
    std::string what = "final projection onto S^0";
    if (o.unfold.maxPasses > 0 && stats.foldedEdgesBeforeRepair > 0)
        what += " (fold repair: " + std::to_string(stats.foldedEdgesBeforeRepair) + " -> " +
                std::to_string(stats.foldedEdgesAfterRepair) + " folded edges, " + std::to_string(stats.foldFlips) +
                " flipped)";
    say(o, level_line(fin, L, h, what.c_str()));
    stats.perLevel.push_back(fin);
}

void measure_output(const Hierarchy& h, const LevelField& f0, double epsilonWorld, FitStats& stats, double boundVoxels,
                    const std::vector<Vec3>* crossings)
{
    const Mesh& m = h.mesh();
    const double h0 = f0.voxelSize;
    // First order below 0.05 voxel (refine.h): there it agrees with d^0 to ~1e-3 voxel, and it is one
    // stencil fetch instead of a Newton walk per sample (the measurement cost ~10% of the whole run).
    const SurfaceError e = surface_error(m, f0, epsilonWorld, 0.05 * h0, boundVoxels * h0);
    stats.error.areaShareAboveBound = e.area > 0 ? e.areaAbove2 / e.area : 0.0;
    stats.error.samples = e.samples;
    stats.error.meanWorld = e.mean;
    stats.error.maxWorld = e.max;
    stats.error.meanVoxels = e.mean / h0;
    stats.error.maxVoxels = e.max / h0;
    stats.error.trianglesAboveEpsilon = e.trianglesAbove;
    {
        // First order is exact near S^0; where phi is flat (a vertex left far off) it is unbounded, and the
        // band-clamped d^0 is the meaningful value. Per-vertex values in parallel, max taken serially.
        std::vector<double> dv(m.points.size(), 0.0);
        tbb::parallel_for(tbb::blocked_range<size_t>(0, m.points.size(), 1024), [&](const tbb::blocked_range<size_t>& r) {
            const LevelField::Sampler smp(f0);
            for (size_t v = r.begin(); v != r.end(); ++v) {
                const Vec3& p = m.points[v];
                dv[v] = std::min(std::abs(first_order_distance(smp, p)), std::abs(smp.distance(p)));
            }
        });
        double mx = 0.0;
        for (double d : dv) mx = std::max(mx, d);
        stats.error.vertexMaxVoxels = mx / h0;
    }
    // The other side: phi^0's crossings the output does not come within the bound of (coverage.h).
    stats.error.coverage = crossings ? measure_coverage(m, *crossings, boundVoxels * h0, h0)
                                     : measure_coverage(m, surface_crossings(f0), boundVoxels * h0, h0);
    stats.vertices = m.vertexCount();
    stats.triangles = m.triangleCount();
    stats.maxRefinementLevel = h.maxLevel();
    size_t green = 0;
    for (size_t t = 0; t < m.triangleCount(); ++t) green += h.isGreen(int(t)) ? 1 : 0;
    stats.greenTriangles = green;
    const MeshTopology topo = mesh_topology(m);
    stats.components = topo.components;
    stats.genus = topo.genus;
    // Shape quality: valences and angles.
    std::vector<int> valence(m.vertexCount(), 0);
    // Minimum angle per triangle in parallel; sums and counts serially in triangle order (deterministic).
    std::vector<double> triMin(m.triangles.size(), 180.0);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, m.triangles.size(), 2048), [&](const tbb::blocked_range<size_t>& r) {
        for (size_t k = r.begin(); k != r.end(); ++k) {
            const Tri& t = m.triangles[k];
            double mn = 180.0;
            for (int i = 0; i < 3; ++i) {
                const Vec3 a = m.points[t[(i + 1) % 3]] - m.points[t[i]];
                const Vec3 b = m.points[t[(i + 2) % 3]] - m.points[t[i]];
                const double la = a.length(), lb = b.length();
                const double c = (la > 0 && lb > 0) ? std::max(-1.0, std::min(1.0, a.dot(b) / (la * lb))) : 1.0;
                mn = std::min(mn, std::acos(c) * 180.0 / 3.14159265358979323846);
            }
            triMin[k] = mn;
        }
    });
    double minAngle = 180.0, sumMin = 0.0;
    for (size_t k = 0; k < m.triangles.size(); ++k) {
        const Tri& t = m.triangles[k];
        for (int i = 0; i < 3; ++i) ++valence[t[i]];
        minAngle = std::min(minAngle, triMin[k]);
        sumMin += triMin[k];
    }
    size_t six = 0;
    for (int v : valence) six += v == 6 ? 1 : 0; // closed mesh: triangles at a vertex == its valence
    stats.valence6 = m.vertexCount() ? double(six) / double(m.vertexCount()) : 0.0;
    stats.minAngleMin = m.triangleCount() ? minAngle : 0.0;
    stats.minAngleMean = m.triangleCount() ? sumMin / double(m.triangleCount()) : 0.0;
}

FitResult extract(const Volume& volume, const ExtractOptions& o)
{
    check_options(o.fit);
    if (!(o.alpha > 0.0)) throw OptionError("alpha must be > 0 (paper: 0.5), got " + std::to_string(o.alpha));
    if (!volume.phi) throw InternalError("extract: volume has no phi grid (a bug)");
    const auto t0 = Clock::now();
    const Pyramid pyr = build_pyramid(volume.phi, o.pyramid);
    const double secondsPyramid = seconds_since(t0);
    {
        std::ostringstream s;
        s << "pyramid: " << pyr.stats.levels << " levels (" << pyr.stats.reason << "), " << std::fixed
          << std::setprecision(3) << secondsPyramid << " s";
        say(o.fit, s.str());
    }
    const auto t1 = Clock::now();
    DistanceStats ds;
    const std::vector<LevelField> fields = build_distance_fields(pyr.levels, o.distance, &ds);
    const double secondsDistance = seconds_since(t1);
    FitResult res = extract(volume, pyr, fields, o);
    res.stats.secondsPyramid = secondsPyramid;
    res.stats.secondsDistance = secondsDistance;
    res.stats.secondsTotal += secondsPyramid + secondsDistance;
    return res;
}

namespace {

/// How far an output misses S^0 (Auto's measure, voxels of level 0): the larger of the face-sample maximum
/// and the vertex maximum (a vertex whose projection failed shows in the second).
double auto_miss_voxels(const FitStats& st)
{
    return std::max(st.error.maxVoxels, st.error.vertexMaxVoxels);
}

/// Auto's order: `a` is closer to S^0 than `b` by the smaller miss; where both saturate at the distance
/// band (3 voxels: scans whose noise no path can follow), by the smaller share of the area beyond the bound.
bool closer(const FitStats& a, const FitStats& b)
{
    const double ma = auto_miss_voxels(a), mb = auto_miss_voxels(b);
    return ma < mb - 1e-9 || (!(ma > mb + 1e-9) && a.error.areaShareAboveBound < b.error.areaShareAboveBound);
}

/// The stats every path shares: input, pyramid.
FitResult start_result(const Volume& volume, const Pyramid& pyr)
{
    FitResult res;
    FitStats& st = res.stats;
    st.input = volume.path;
    st.grid = volume.gridName;
    st.kind = volume.kind == VolumeKind::LevelSet ? "level set" : "fog";
    st.iso = volume.iso;
    st.isoSource = volume.isoSource;
    st.worldFrame = volume.worldFrame;
    st.secondsRead = volume.secondsRead;
    st.secondsPrepare = volume.secondsPrepare;
    st.warnings = volume.warnings;
    st.levels = int(pyr.levels.size());
    st.levelReason = pyr.stats.reason;
    st.activeVoxels = pyr.stats.activeVoxels;
    st.voxelSize = pyr.stats.voxelSize;
    st.secondsPyramid = pyr.stats.seconds;
    return res;
}

/// Anisotropic input fitted in its cubic index space (volume.h): the meshes go to the input's world last,
/// after everything measured in the working space.
void finish_result(const Volume& volume, FitResult& res, Clock::time_point tStart)
{
    if (volume.inputTransform) {
        for (Mesh* m : {&res.mesh, &res.baseMesh}) {
            for (Vec3& p : m->points) p = volume.to_input_world(p);
            if (volume.input_world_mirrors())
                for (Tri& t : m->triangles) std::swap(t[1], t[2]);
        }
    }
    res.stats.secondsTotal = seconds_since(tStart) + res.stats.secondsRead + res.stats.secondsPrepare;
}

/// The paper path's base mesh (paper section 4.1): marching cubes on the pyramid's coarsest level, the
/// short-edge decimation, and (beyond the paper) the coarsening of a guard-limited level-0 base and the
/// improvement. Fills the base figures of `st`; `coarseVoxel`: the coarsest level's voxel size (world
/// units); `index`: S^0's crossings for a one-level run's guard (else null).
struct PaperBase
{
    Mesh mesh;
    bool coarsened = false; ///< the guard-limited coarsening ran
};
PaperBase paper_base_mesh(const Pyramid& pyr, double coarseVoxel, const ExtractOptions& o, const CrossingIndex* index,
                          FitStats& st)
{
    const FitOptions& fo = o.fit;
    const int L = int(pyr.levels.size()) - 1;
    auto t0 = Clock::now();
    BaseMeshStats bs;
    Mesh base = extract_base_mesh(*pyr.levels.back(), o.baseMesh, &bs);
    st.secondsBaseMesh = seconds_since(t0);
    if (base.triangles.empty())
        throw NoSurfaceError("the iso-surface is empty at the coarsest level " + std::to_string(L) +
                             " (try fewer --levels or another --iso)");
    st.baseTrianglesRaw = base.triangleCount();

    t0 = Clock::now();
    DecimateOptions dopt = o.decimate;
    dopt.alpha = o.alpha;
    dopt.voxelSize = coarseVoxel;
    decimate(base, dopt);
    st.secondsDecimate = seconds_since(t0);
    st.baseTrianglesDecimated = base.triangleCount();
    st.decimationReduction =
        st.baseTrianglesRaw ? 1.0 - double(st.baseTrianglesDecimated) / double(st.baseTrianglesRaw) : 0.0;

    // Guard-limited pyramid: the level-L base mesh is about as fine as marching cubes; coarsen it (fit.h).
    const double toLevelL = std::ldexp(1.0, -L); // voxels of level 0 -> voxels of level L
    // Only when the guard left level 0 alone: with L >= 1 the base is already coarse and the schedule has
    // levels to refine through (measured on the CT skull at L >= 1: coarsening only cost accuracy).
    const bool coarsen = o.coarsenGuardedBase && pyr.stats.automatic && pyr.stats.refusedByGuard > 0 && L == 0 &&
                         o.coarsen.targetEdgeVoxels * toLevelL > 1.0;
    if (coarsen) {
        t0 = Clock::now();
        CoarsenOptions co = o.coarsen;
        co.targetEdgeVoxels *= toLevelL;
        co.maxEdgeVoxels *= toLevelL;
        co.maxErrorVoxels *= toLevelL;
        const CoarsenStats cs = coarsen_base_mesh(base, *pyr.levels.back(), co);
        st.secondsDecimate += seconds_since(t0);
        st.baseTrianglesDecimated = base.triangleCount();
        st.decimationReduction = 1.0 - double(st.baseTrianglesDecimated) / double(st.baseTrianglesRaw);
        std::ostringstream s;
        s << "coarsened base mesh (topology guard kept " << st.levels << " level(s)): " << cs.trianglesBefore
          << " -> " << cs.trianglesAfter << " triangles, " << cs.collapses << " collapses, refused " << cs.rejectedLink
          << " link, " << cs.rejectedTurn << " turn, " << cs.rejectedAngle << " angle, " << cs.rejectedLong << " long, " << cs.rejectedError << " error, " << std::fixed
          << std::setprecision(3) << cs.seconds << " s";
        say(o.fit, s.str());
    }
    if (o.improveBaseMesh) {
        t0 = Clock::now();
        ImproveOptions io = o.improve;
        if (coarsen) {
            // no remeshing (it would undo the adaptive sizes), and the same error bound as the coarsening
            io.remesh = false;
            io.maxErrorVoxels = (o.guardedImproveErrorVoxels > 0 ? o.guardedImproveErrorVoxels : o.coarsen.maxErrorVoxels) * toLevelL;
        }
        // The coverage guard keeps S^0's narrow gaps in a base made at level 0; a coarse level's S^L is the
        // dilated approximation the fit refines away from (guarding it changed the 256^3 vessel's 5-level
        // base so that its fit failed 15 projections).
        if (L > 0) io.coverageBoundVoxels = 0.0;
        // So is the orientation check (ImproveOptions::keepOrientation): on the CT skull's 2-level base it
        // refused edits the fit then missed (7 failed projections, mesh to reference 0.30 -> 0.80 voxels);
        // on a level-0 base it keeps patches from turning inside out (MRI brain: 1331 -> 91 output triangles
        // facing against grad phi^0 by more than 120 degrees).
        if (L > 0) io.keepOrientation = false;
        const ImproveStats is = improve_base_mesh(base, *pyr.levels.back(), io, index);
        st.secondsImprove = seconds_since(t0);
        std::ostringstream s;
        s << "base mesh improvement: " << is.flips << " flips, " << is.splits << " splits, " << is.collapses
          << " collapses, " << is.rejectedMoves << " moves undone (" << is.rejectedError << " error, "
          << is.rejectedCoverage << " coverage), min angle mean "
          << std::fixed << std::setprecision(1) << is.minAngleMeanBefore << " -> " << is.minAngleMeanAfter
          << ", valence 6 " << 100.0 * is.valence6Before << "% -> " << 100.0 * is.valence6After << "%, "
          << std::setprecision(3) << is.seconds << " s";
        say(fo, s.str());
    }
    require_valid(base, "extract: base mesh", ValidateOptions{1e-12, 180.0, false});
    st.baseTriangles = base.triangleCount();
    st.baseVertices = base.vertexCount();
    {
        std::ostringstream s;
        s << "base mesh: level " << L << ", " << st.baseTrianglesRaw << " triangles, " << st.baseTrianglesDecimated
          << " after decimation (" << std::fixed << std::setprecision(1) << 100.0 * st.decimationReduction
          << "% fewer), " << st.baseTriangles << " after improvement, " << std::setprecision(3)
          << st.secondsBaseMesh + st.secondsDecimate + st.secondsImprove << " s";
        say(fo, s.str());
    }
    return {std::move(base), coarsen};
}

/// The paper's path: base mesh on the coarsest level, the level schedule (section 4).
FitResult extract_paper(const Volume& volume, const Pyramid& pyr, const std::vector<LevelField>& fields,
                        const ExtractOptions& o, Clock::time_point tStart, const std::vector<Vec3>& crossings0,
                        const std::vector<Vec3>& outward0)
{
    FitResult res = start_result(volume, pyr);
    FitStats& st = res.stats;
    const FitOptions& fo = o.fit;
    const int L = st.levels - 1;
    st.path = "paper";

    // A one-level run's base is level 0's marching cubes: its improvement and fit are held to S^0's
    // crossings (coverage.h), indexed once for both.
    const bool guarded = L == 0 && (o.improve.coverageBoundVoxels > 0 || o.fit.coverageBoundVoxels > 0);
    std::optional<CrossingIndex> index;
    if (guarded) index.emplace(crossings0, outward0, crossing_cell(fields[0].voxelSize));

    const PaperBase pb = paper_base_mesh(pyr, fields.back().voxelSize, o, guarded ? &*index : nullptr, st);
    const Mesh& base = pb.mesh;
    const bool coarsen = pb.coarsened;
    res.baseMesh = base;
    res.baseMesh.vertexLevel.assign(base.vertexCount(), 0);

    const auto t0 = Clock::now();
    Hierarchy h(base);
    FitOptions fob = fo;
    if (coarsen) {
        fob.minUniformSteps = o.guardedUniformSteps;
        fob.refineWorstWithinBudget = true;
        fob.undoFlips = true;
    }
    {
        const double budget = (coarsen ? o.guardedTrianglesOfMC : o.maxTrianglesOfMC) * double(st.baseTrianglesRaw) *
                              std::ldexp(1.0, 2 * L);
        if (budget < double(fob.maxTriangles)) fob.maxTriangles = std::max<size_t>(1, size_t(budget));
    }
    if (coarsen && !o.guardedFit) {
        // The coarsened mesh is the output (its vertices were pulled onto S^L by the coarsening): on noisy
        // scans projecting onto S^0 moves it away from marching cubes (fit.h, guardedFit).
        check_options(fob);
        st.epsilonWorld = epsilon_world(fob, fields[0].voxelSize);
        st.epsilonVoxels = st.epsilonWorld / fields[0].voxelSize;
        st.stopReason = "coarsened base mesh, not fitted (guardedFit off)";
    } else {
        fit_hierarchy(h, fields, fob, st, guarded ? &*index : nullptr);
    }
    st.secondsFit = seconds_since(t0);

    if (st.aborted) {
        // Not an output (Auto weighs it as a miss at the distance band, and finishes it when it must pick
        // it): not measured.
        st.error.maxVoxels = st.error.vertexMaxVoxels = o.distance.bandVoxels;
        st.error.areaShareAboveBound = 1.0;
        res.mesh = h.mesh();
        finish_result(volume, res, tStart);
        return res;
    }
    measure_output(h, fields[0], st.epsilonWorld, st, o.autoMaxErrorVoxels, &crossings0);
    res.mesh = h.mesh();
    // The fold repair's flips (unrefined one-level fits only) changed the base with the output: the base
    // mesh keeps its positions and takes the new triangles (the same vertex indices).
    if (st.foldFlips > 0) res.baseMesh.triangles = h.baseMesh().triangles;
    finish_result(volume, res, tStart);
    return res;
}

/// The topology path's triangle budget for a level-0 marching-cubes count (ExtractOptions): Auto weighs
/// every path's output against it too.
size_t topology_budget(const ExtractOptions& o, size_t mcTriangles)
{
    return std::max(size_t(o.topologyTrianglesOfMC * double(mcTriangles)), std::min(o.topologyMinTriangles, mcTriangles));
}

/// The topology path: a base map of the level-0 marching-cubes surface and the map-guided fit
/// (base_map.h, topology_fit.h). The pyramid's coarse levels are not used. `giveUp` (Auto): when the base
/// map stalls (ExtractOptions::topologyStallFactor), return after it with stats.topologyStalled set and no
/// mesh.
FitResult extract_topology(const Volume& volume, const Pyramid& pyr, const std::vector<LevelField>& fields,
                           const ExtractOptions& o, Clock::time_point tStart, const std::vector<Vec3>& crossings0,
                           bool giveUp)
{
    FitResult res = start_result(volume, pyr);
    FitStats& st = res.stats;
    const FitOptions& fo = o.fit;
    const LevelField& f0 = fields[0];
    st.path = "topology";
    auto t0 = Clock::now();
    Mesh fine = extract_base_mesh(*pyr.levels[0], o.baseMesh);
    st.secondsBaseMesh = seconds_since(t0);
    if (fine.triangles.empty()) throw NoSurfaceError("the iso-surface is empty at level 0 (try another --iso)");
    st.baseTrianglesRaw = fine.triangleCount();
    st.specksDropped = remove_small_components(fine, o.topologySpeckVoxels * f0.voxelSize);
    if (st.specksDropped > 0) {
        std::ostringstream s;
        s << "level 0: " << st.specksDropped << " sub-voxel speck(s) dropped (components under "
          << o.topologySpeckVoxels << " voxels on every axis)";
        say(fo, s.str());
    }

    t0 = Clock::now();
    BaseMapOptions bo = o.baseMap;
    bo.voxelSize = f0.voxelSize;
    if (giveUp) bo.giveUpAboveTarget = o.topologyStallFactor;
    BaseMapStats bms;
    const BaseMap map = build_base_map(fine, bo, &bms);
    st.secondsDecimate = seconds_since(t0);
    st.baseTrianglesDecimated = st.baseTriangles = map.base.triangleCount();
    st.baseVertices = map.base.vertexCount();
    st.decimationReduction = 1.0 - double(st.baseTriangles) / double(st.baseTrianglesRaw);
    {
        std::ostringstream s;
        s << "base map of level 0: " << bms.fineTriangles << " -> " << bms.baseTriangles << " triangles, "
          << bms.collapses << " collapses (" << bms.blockCollapses << " in parallel blocks), " << bms.flips << " flips, " << bms.smoothed << " smoothing moves, refused " << bms.rejectedLink << " link, "
          << bms.rejectedShape << " shape, " << bms.rejectedMap << " map; farthest fine vertex " << std::fixed
          << std::setprecision(2) << bms.maxAssignedDistance / f0.voxelSize << " voxels, " << std::setprecision(3)
          << bms.seconds << " s";
        say(fo, s.str());
    }
    if (bms.stalled) {
        // The surface does not coarsen under the map's bounds (link, shape, distance): on the MRI scans the
        // fit from such a base left 534-1436 vertices off S^0 and was never the closer output, for up to a
        // third of their run. The map stops after its first sweep (its later sweeps took 3% off the brain's
        // count, its flips, smoothing and patches 1.2 s).
        st.topologyStalled = true;
        st.baseTriangles = bms.baseTriangles;
        std::ostringstream s;
        s << "topology path given up: its base map stalled at " << bms.baseTriangles << " triangles after its first sweep, "
          << std::fixed << std::setprecision(1) << double(bms.baseTriangles) / double(bms.targetTriangles)
          << "x its target " << bms.targetTriangles;
        say(fo, s.str());
        finish_result(volume, res, tStart);
        return res;
    }
    res.baseMesh = map.base;

    t0 = Clock::now();
    Hierarchy h(map.base);
    TopologyFitOptions to = o.topologyFit;
    st.epsilonWorld = epsilon_world(fo, f0.voxelSize);
    st.epsilonVoxels = st.epsilonWorld / f0.voxelSize;
    to.epsilon = st.epsilonWorld;
    to.minEdge = fo.minEdgeVoxels * f0.voxelSize;
    const size_t budget = topology_budget(o, st.baseTrianglesRaw);
    st.triangleBudget = budget;
    to.maxTriangles = std::min(fo.maxTriangles, std::max<size_t>(1, budget));
    const TopologyFitStats ts = topology_fit(h, map, f0, to);
    st.secondsFit = seconds_since(t0);
    st.adaptiveRoundsDone = ts.adaptiveRounds;
    st.stopReason = ts.stopReason;
    st.offSurfaceVertices = ts.lastRefused;
    // The path's failed projections: vertices neither the map's snap nor the walk put on S^0.
    st.projectionFailures = ts.lastRefused;
    st.foldedEdgesBeforeRepair = ts.foldedBefore;
    st.foldedEdgesAfterRepair = ts.foldedAfter;
    LevelStats ls;
    ls.level = 0;
    ls.voxelSize = f0.voxelSize;
    ls.trianglesIn = map.base.triangleCount();
    ls.trianglesOut = h.mesh().triangleCount();
    ls.verticesOut = h.mesh().vertexCount();
    ls.rounds = o.topologyFit.relaxRounds;
    ls.refineMarked = ts.marked;
    ls.seconds = ts.seconds;
    st.perLevel.push_back(ls);
    {
        std::ostringstream s;
        s << "topology fit at level 0: " << ts.uniformSteps << " uniform and " << ts.adaptiveRounds
          << " adaptive steps, " << h.mesh().triangleCount() << " triangles, " << ts.landed
          << " vertices landed on S^0 by the walk, " << ts.lastRefused << " left off S^0, " << ts.undone
          << " moves undone ("
          << ts.stopReason << "), " << std::fixed << std::setprecision(3) << ts.seconds << " s";
        say(fo, s.str());
    }
    measure_output(h, f0, st.epsilonWorld, st, o.autoMaxErrorVoxels, &crossings0);
    res.mesh = h.mesh();
    finish_result(volume, res, tStart);
    return res;
}

/// The pyramid without its coarsest level (at least two levels), its stats' reason extended by `why`: the
/// input of Auto's retry.
Pyramid without_coarsest(const Pyramid& pyr, const std::string& why)
{
    const size_t keep = pyr.levels.size() - 1;
    Pyramid fewer;
    fewer.levels.assign(pyr.levels.begin(), pyr.levels.begin() + std::ptrdiff_t(keep));
    fewer.stats = pyr.stats;
    fewer.stats.levels = int(keep);
    fewer.stats.activeVoxels.resize(keep);
    fewer.stats.voxelSize.resize(keep);
    if (fewer.stats.topology.size() > keep) fewer.stats.topology.resize(keep);
    fewer.stats.reason = pyr.stats.reason + "; " + why;
    return fewer;
}

} // namespace

FitResult extract(const Volume& volume, const Pyramid& pyr, const std::vector<LevelField>& fields,
                  const ExtractOptions& o)
{
    const auto tStart = Clock::now();
    check_options(o.fit);
    if (!(o.alpha > 0.0)) throw OptionError("alpha must be > 0 (paper: 0.5), got " + std::to_string(o.alpha));
    if (o.guardedUniformSteps < 0) throw OptionError("guarded uniform steps must be >= 0");
    if (!(o.guardedTrianglesOfMC > 0.0)) throw OptionError("guarded triangle budget (multiple of MC) must be > 0");
    if (!(o.maxTrianglesOfMC > 0.0)) throw OptionError("triangle budget (multiple of MC) must be > 0");
    if (!(o.topologyTrianglesOfMC > 0.0)) throw OptionError("topology path triangle budget (multiple of MC) must be > 0");
    if (!(o.autoMaxErrorVoxels > 0.0)) throw OptionError("auto path error bound must be > 0 voxels");
    if (!(o.topologyStallFactor > 1.0)) throw OptionError("topology path stall factor must be > 1");
    if (!(o.topologySpeckVoxels >= 0.0)) throw OptionError("topology path speck size must be >= 0 voxels");
    if (!(o.paperAbortFailureShare >= 0.0 && o.paperAbortFailureShare <= 1.0))
        throw OptionError("the failure share that stops Auto's paper fits must be in [0, 1], got " +
                          std::to_string(o.paperAbortFailureShare));
    if (!volume.phi) throw InternalError("extract: volume has no phi grid (a bug)");
    if (fields.empty() || fields.size() != pyr.levels.size())
        throw InternalError("extract: distance fields do not match the pyramid (a bug)");
    // phi^0's crossings, for the two-sided measure of every path's output (measure_output)
    std::vector<Vec3> outward0;
    const std::vector<Vec3> crossings0 = surface_crossings(fields[0], &outward0);
    if (o.path == FitPath::Topology) {
        say(o.fit, "path: topology (asked for)");
        FitResult r = extract_topology(volume, pyr, fields, o, tStart, crossings0, false);
        r.stats.pathReason = "asked for";
        return r;
    }
    const double bound = o.autoMaxErrorVoxels;
    // Auto weighs every output against the topology path's triangle budget (ExtractOptions::autoTriangleBudget).
    const size_t mcTriangles = pyr.stats.topology.empty() ? 0 : pyr.stats.topology[0].triangles;
    // Only where the budget is MC's share (topologyTrianglesOfMC), not its floor (topologyMinTriangles):
    // the issue-8 target counts triangles from 150k MC triangles up, and below it the paper path's finer
    // outputs keep their shape (femur_fog, MC 108k: 94.7k triangles, valence 6 97%, against the topology
    // path's 35.1k, 74.5%).
    const bool budgeted = o.path == FitPath::Auto && o.autoTriangleBudget && mcTriangles > 0 &&
                          o.topologyTrianglesOfMC * double(mcTriangles) >= double(o.topologyMinTriangles);
    const size_t budget = budgeted ? topology_budget(o, mcTriangles) : 0;
    auto within_budget = [&](const FitStats& s) { return !budgeted || s.triangles <= budget; };
    auto reached = [&](const FitStats& s) {
        return auto_miss_voxels(s) <= bound && s.foldedEdgesAfterRepair == 0;
    };
    auto budget_text = [&]() {
        std::ostringstream s;
        s << "the budget " << budget << " (" << std::fixed << std::setprecision(2) << o.topologyTrianglesOfMC
          << " x MC's " << mcTriangles << ")";
        return s.str();
    };
    std::optional<FitResult> topoFit; // the topology path's output, once it ran
    auto stamp = [&](FitResult& r, const std::string& reason, double paperMiss, double topoMiss) {
        r.stats.pathReason = reason;
        r.stats.paperMaxErrorVoxels = paperMiss;
        r.stats.topologyMaxErrorVoxels = topoMiss;
        if (r.stats.path != "topology") r.stats.triangleBudget = budget; // the topology path's own (its MC count)
        r.stats.topologyStalled = topoFit && topoFit->stats.topologyStalled;
        // the whole run's time: every path that ran
        r.stats.secondsTotal = seconds_since(tStart) + r.stats.secondsRead + r.stats.secondsPrepare;
        say(o.fit, "path: " + r.stats.path + " (" + reason + ")");
    };
    // The topology path, run at most once; false when it gave up (its base map stalled).
    auto run_topology = [&](const std::string& why) {
        if (!topoFit) {
            say(o.fit, "path: topology tried (" + why + ")");
            topoFit = extract_topology(volume, pyr, fields, o, tStart, crossings0, true);
        }
        return !topoFit->stats.topologyStalled;
    };
    auto topo_text = [&](std::ostringstream& s) {
        const FitStats& t = topoFit->stats;
        if (t.topologyStalled)
            s << "; the topology path given up (its base map stalled at " << t.baseTriangles << " triangles)";
        else
            s << "; the topology path's " << std::fixed << std::setprecision(2) << auto_miss_voxels(t) << " voxels, "
              << t.projectionFailures << " off S^0, " << t.foldedEdgesAfterRepair << " folded edge(s), " << t.triangles
              << " triangles";
    };
    // On level 0 alone (the topology guard or the size rule kept no coarser level) the paper path remeshes
    // level 0's marching-cubes surface (70-98% of its triangles, and its slowest case: the base improvement
    // of the full-resolution mesh). Where that is beyond the budget, the topology path runs first, and is
    // taken when it reaches S^0 (measured, session 17: a camel's fog, whose legs dilation joins, 173k ->
    // 56k triangles and 8.3 -> 2.6-3.1 s; the MRI scans' base maps stall, which costs them its first sweep).
    std::ostringstream first;
    if (budgeted && pyr.levels.size() == 1) {
        first << "on level 0 alone, where the paper path would remesh MC's " << mcTriangles
              << " triangles, beyond " << budget_text();
        if (run_topology(first.str()) && reached(topoFit->stats)) {
            FitResult r = std::move(*topoFit);
            std::ostringstream s;
            s << first.str() << ": the topology path reaches S^0 (" << std::fixed << std::setprecision(2)
              << auto_miss_voxels(r.stats) << " voxels, " << r.stats.projectionFailures << " off S^0, "
              << r.stats.triangles << " triangles): taken, the paper path not run";
            stamp(r, s.str(), -1.0, auto_miss_voxels(r.stats));
            return r;
        }
    }
    // Auto's paper fits on two or more levels stop where their level-0 fit before the adaptive passes fails
    // many projections (ExtractOptions::paperAbortFailureShare): such a fit is weighed as a miss at the
    // band, and finished (the whole search again without the stop) only if it would be the pick.
    ExtractOptions oPaper = o;
    if (o.path == FitPath::Auto && o.paperAbortFailureShare > 0.0) {
        oPaper.fit.abortLevel0FailureShare = o.paperAbortFailureShare;
        oPaper.fit.abortLevel0MinFailures = o.paperAbortMinFailures;
    }
    FitResult paper = extract_paper(volume, pyr, fields, oPaper, tStart, crossings0, outward0);
    if (o.path == FitPath::Paper) {
        paper.stats.pathReason = "asked for";
        return paper;
    }
    // Auto. The paper path is cheap, so it runs first and is kept when it reaches S^0 (every vertex
    // projected and no face sample or vertex farther than the bound) within the budget. Otherwise a coarse
    // level filled a concavity (the bunny's ears), dilation changed the topology (the guard refused levels), a
    // thin feature defeated the projection, or the output is beyond the budget; the topology path then runs
    // too. Measured on the benchmark (docs/TOPOLOGY_PATH.md): the synthetic cases reach the bound (max
    // 0.13-0.20 voxel) within the budget and keep the paper path; so do the small soak volumes whose paper
    // fit passes, which the topology path would fold (seeds 24, 59, 110 of 150).
    const double paperMiss = auto_miss_voxels(paper.stats);
    auto keep_paper = [&](const std::string& reason) {
        const bool topoRan = topoFit && !topoFit->stats.topologyStalled;
        stamp(paper, reason, topoRan ? paperMiss : -1.0, topoRan ? auto_miss_voxels(topoFit->stats) : -1.0);
        return std::move(paper);
    };
    // the topology path ran first (level 0 alone) and did not reach S^0
    auto first_text = [&](std::ostringstream& s) {
        s << first.str();
        topo_text(s);
        s << ": not reached; ";
    };
    if (paperMiss <= bound && paper.stats.projectionFailures == 0) {
        std::ostringstream s;
        if (topoFit) first_text(s);
        s << "the paper path reaches S^0: max error " << std::fixed << std::setprecision(2) << paperMiss
          << " voxels <= " << bound << ", 0 failed projections";
        if (pyr.stats.refusedByGuard > 0)
            s << " (the topology guard refused " << pyr.stats.refusedByGuard << " level(s))";
        if (within_budget(paper.stats) || topoFit) return keep_paper(s.str());
        // Beyond the budget (a level count that leaves level 0 uniform steps, a thin tube's adaptive
        // refinement): the topology path gives the same surface's map within it.
        s << ", " << paper.stats.triangles << " triangles > " << budget_text();
        const bool ran = run_topology(s.str());
        topo_text(s);
        if (ran && reached(topoFit->stats)) {
            s << ": the topology path reaches S^0 within the budget: taken";
            FitResult r = std::move(*topoFit);
            stamp(r, s.str(), paperMiss, auto_miss_voxels(r.stats));
            return r;
        }
        s << ": the paper path kept";
        return keep_paper(s.str());
    }
    std::ostringstream why;
    if (topoFit) first_text(why);
    if (paper.stats.aborted)
        why << "the paper path misses S^0: " << paper.stats.projectionFailures
            << " failed projection(s) at level 0 before its adaptive passes (stopped there)";
    else
        why << "the paper path misses S^0: max error " << std::fixed << std::setprecision(2) << paperMiss << " voxels"
            << (paperMiss > bound ? " > " : " <= ") << bound << ", " << paper.stats.projectionFailures
            << " failed projection(s)";
    if (pyr.stats.refusedByGuard > 0)
        why << ", the topology guard refused " << pyr.stats.refusedByGuard
            << " level(s) (max dilation changes the surface's topology)";
    else if (paper.stats.levels > 1)
        why << " (a coarse level filled a concavity the fit did not recover)";
    // On level 0 alone within the budget (small surfaces), the paper path's output is level 0's own
    // marching-cubes surface, improved; within the bound only its failed projections miss S^0, and they lie
    // within the bound too. The topology path would coarsen the same surface through the base map, and it was
    // never closer on such runs (measured: the MRI brain 1.65 voxels against 1.00, aniso_head 1.41 against
    // 1.00; of the soak's seeds 1..300 one such run, 0.98 against 0.94). So it is not tried (unless the
    // output keeps a folded edge).
    if (paper.stats.levels == 1 && paperMiss <= bound && paper.stats.foldedEdgesAfterRepair == 0 && !topoFit) {
        why << "; on level 0 alone and within the bound: the topology path, a coarser map of the same surface, "
               "not tried";
        return keep_paper(why.str());
    }
    auto saturated = [&](const FitStats& s) { return auto_miss_voxels(s) >= o.distance.bandVoxels - 1e-6; };
    // Of two outputs, `a` is the better when both reach S^0 and only `a` fits the budget, else when closer.
    auto better = [&](const FitStats& a, const FitStats& b) {
        if (reached(a) && reached(b) && within_budget(a) != within_budget(b)) return within_budget(a);
        return closer(a, b);
    };
    // The paper path again on one level fewer (the coarsest dropped), whose coarse levels fill less. Only
    // for an automatic level count (levels the caller chose are kept), and not for a miss at the distance
    // band (the error is clipped there: scans whose noise no path follows) unless the output folds.
    // Measured on the soak (seeds 1..1000): the six volumes both paths left 1.3-2.1 voxels off S^0 (two
    // levels each, a concavity filled at level 1; two also kept a folded edge) reach S^0 on one level,
    // 0.32-0.48 voxels off. A folded edge left by the repair counts as a miss too (the output is invalid):
    // seeds 1266 and 1321 of 1001..1500, 0.89 and 0.95 voxels off but 2 and 7 folded edges on the topology
    // path. Not retried: failed projections alone within the bound (femur_fog: 1 vertex, 0.45 voxels; the
    // retry on level 0 alone cost 2.5x the time for 2.7x the triangles). One level fewer only: each level
    // dropped quadruples the base mesh, and level 0 alone from a deep pyramid is a decimated marching-cubes
    // mesh (measured with a second try on level 0 alone: bunny_ls, armadillo and hand at 76-78% of MC's
    // triangles instead of 20-25%, liver 2.6x the time).
    // It runs before the topology path, which costs ten to twenty paper fits (vessel512: 50 s against 2.6 s),
    // and ends the search when it reaches S^0 within the topology path's own triangle budget: then the
    // topology path could give no output closer to S^0 by Auto's measure, only fewer triangles.
    const int L = int(pyr.levels.size()) - 1;
    std::optional<FitResult> fewerFit;
    auto run_fewer = [&]() {
        const Pyramid fewer = without_coarsest(pyr, std::to_string(L) + " kept: the fit on " + std::to_string(L + 1) +
                                                        " missed S^0");
        const std::vector<LevelField> fewerFields(fields.begin(), fields.begin() + L);
        say(o.fit, "path: paper on " + std::to_string(L) + " level(s) tried (" + why.str() + ")");
        fewerFit = extract_paper(volume, fewer, fewerFields, oPaper, tStart, crossings0, outward0);
    };
    auto retry_for = [&](const FitStats& s) {
        return pyr.stats.automatic && pyr.levels.size() >= 2 && !reached(s) &&
               (s.aborted || !saturated(s) || s.foldedEdgesAfterRepair > 0);
    };
    // A paper fit stopped at level 0 (many failed projections: coarse levels filled concavities) rarely
    // recovers on one level fewer: on the benchmark its five such cases' retries ended 1.06-3 voxels off S^0
    // with folded edges, or stopped too, and cost a second paper fit (bunny_ls 0.58 of 4.2 s). So the
    // topology path runs first there, and ends the search when it reaches S^0 with every vertex on it, no
    // folded edge, within the budget; otherwise the retry runs as below: taken at once where it reaches S^0
    // with every vertex on it within MC's share (which the topology path here did not), else weighed against
    // the topology path's output. (femur_fog, whose first fit was not stopped, keeps its retry: 0.35 voxels
    // against the topology path's 0.46 with 1 vertex off S^0.)
    if (paper.stats.aborted && retry_for(paper.stats) && !topoFit) {
        const bool usable = run_topology(why.str());
        topo_text(why);
        const FitStats& t = topoFit->stats;
        if (usable && reached(t) && t.projectionFailures == 0 && within_budget(t)) {
            FitResult r = std::move(*topoFit);
            why << ": the topology path reaches S^0 with every vertex on it";
            if (budgeted) why << ", within " << budget_text();
            why << ": taken, the paper path on " << L << " level(s) not run";
            stamp(r, why.str(), paperMiss, auto_miss_voxels(r.stats));
            return r;
        }
    }
    if (retry_for(paper.stats)) {
        run_fewer();
        const FitStats& fs = fewerFit->stats;
        // MC's share without the topology path's floor: below 150k MC triangles the topology path may
        // still give fewer (soak seed 763: the retry's 7586 triangles against its 4834, MC 9588)
        const double retryBudget = o.topologyTrianglesOfMC * double(mcTriangles);
        if (reached(fs) && fs.projectionFailures == 0 && mcTriangles > 0 && double(fs.triangles) <= retryBudget) {
            FitResult r = std::move(*fewerFit);
            std::ostringstream s;
            s << std::fixed << why.str() << "; the paper path on " << L << " level(s) reaches S^0: " << std::setprecision(2)
              << auto_miss_voxels(r.stats) << " voxels, 0 failed projections, " << r.stats.triangles
              << " triangles <= the topology path's budget " << std::setprecision(0) << retryBudget
              << " (" << std::setprecision(2) << o.topologyTrianglesOfMC << " x MC's " << mcTriangles
              << "): taken" << (topoFit ? "" : ", the topology path not run");
            const bool topoRan = topoFit && !topoFit->stats.topologyStalled;
            stamp(r, s.str(), paperMiss, topoRan ? auto_miss_voxels(topoFit->stats) : -1.0);
            return r;
        }
    }
    const bool ranBefore = topoFit.has_value();
    const bool topoUsable = run_topology(why.str());
    if (!ranBefore) topo_text(why);
    const double topoMiss = topoUsable ? auto_miss_voxels(topoFit->stats) : -1.0;
    FitResult pick;
    if (!topoUsable) {
        why << ": the paper path kept";
        pick = std::move(paper);
    } else {
        // Closer to S^0 (closer()): the smaller maximum, then the smaller share of the area beyond the bound;
        // where both reach S^0, the one within the budget.
        const double paperShare = paper.stats.error.areaShareAboveBound;
        const double topoShare = topoFit->stats.error.areaShareAboveBound;
        why << " (" << std::setprecision(3) << 100.0 * topoShare << "% of the area beyond the bound, the paper path's "
            << 100.0 * paperShare << "%)";
        const bool topoBetter = better(topoFit->stats, paper.stats);
        pick = topoBetter ? std::move(*topoFit) : std::move(paper);
        why << (topoBetter ? ": topology path taken" : ": not better, paper path kept");
    }
    // Both missed: the retry's output is weighed against the pick (unless the pick saturates without
    // folding, as above; macaque, 3 voxels on every path, is retried for its 63 folded edges, 4 after on 3
    // levels, for 2.1x the time). A retry that already ran (before the topology path, beyond its triangle
    // budget) is weighed even when the pick reached S^0: it costs nothing more, and on the CT skull it is
    // the closer one (0.35 voxels against the topology path's 0.98, both without folds).
    if (retry_for(pick.stats) || fewerFit) {
        if (!fewerFit) run_fewer();  // the paper path saturated at the band, the topology path did not
        FitResult& r = *fewerFit;
        const double miss = auto_miss_voxels(r.stats);
        if (r.stats.aborted)
            why << "; the paper path on " << L << " level(s): " << r.stats.projectionFailures
                << " failed projection(s) at level 0 before its adaptive passes (stopped there)";
        else
            why << "; the paper path on " << L << " level(s): " << std::setprecision(2) << miss << " voxels, "
                << r.stats.foldedEdgesAfterRepair << " folded edge(s), " << r.stats.triangles << " triangles";
        // Taken when it folds less and stays within the bound (or the pick's miss), or folds no more
        // and is better.
        const size_t folds = r.stats.foldedEdgesAfterRepair, pickFolds = pick.stats.foldedEdgesAfterRepair;
        if ((folds < pickFolds && miss <= std::max(bound, auto_miss_voxels(pick.stats))) ||
            (folds <= pickFolds && better(r.stats, pick.stats))) {
            why << ": taken";
            pick = std::move(r);
        }
    }
    if (pick.stats.aborted) {
        // Every other output was worse than a miss at the band (or none ran): the search again with every
        // paper fit finished, so the pick is the one it would have been without the stop.
        say(o.fit, "path: a paper fit stopped early would be the pick (" + why.str() +
                       "): searching again with every fit finished");
        ExtractOptions full = o;
        full.paperAbortFailureShare = 0.0;
        full.fit.abortLevel0FailureShare = 0.0;
        const double spent = seconds_since(tStart);
        FitResult r = extract(volume, pyr, fields, full);
        r.stats.secondsTotal += spent;
        r.stats.pathReason += "; found again with every paper fit finished (" + std::to_string(spent).substr(0, 5) +
                              " s spent on the fits stopped early)";
        return r;
    }
    stamp(pick, why.str(), paperMiss, topoMiss);
    return pick;
}

} // namespace vdb_isofit
