#pragma once
/// @file improve.h
/// Base mesh improvement before refinement (beyond the paper): isotropic remeshing towards a target edge
/// length, valence-lowering edge flips and tangential smoothing, each vertex pulled back onto the coarse
/// iso-surface. Takes and returns a closed, manifold, consistently oriented mesh (see mesh.h).

#include "vdb_isofit/coverage.h"
#include "vdb_isofit/mesh.h"

#include <openvdb/openvdb.h>

#include <cstddef>

namespace vdb_isofit {

/// Options of improve_base_mesh(). Lengths in voxels of the level of `phi` (its voxel size).
struct ImproveOptions
{
    int rounds = 8;                       ///< outer rounds of (split/collapse) + flips + smoothing; >= 0
    bool remesh = true;                   ///< split edges longer than 4/3 target, collapse shorter than 4/5
    int finalRoundsWithoutRemesh = 3;     ///< the last rounds only flip and smooth (valence settles); >= 0
    double targetEdgeVoxels = 1.0;        ///< target edge length in voxels of phi's level; > 0
    bool flips = true;                    ///< flip edges that lower the valence deviation from 6
    double maxFlipDihedralDegrees = 40.0; ///< only flip edges whose two normals differ by less (0..180)
    int smoothingIterations = 2;          ///< tangential smoothing steps per round; >= 0
    double smoothingDamping = 0.5;        ///< fraction of the tangential move applied per step (0..1]
    int newtonSteps = 4;                  ///< pull-back steps p -= phi g/|g|^2 after smoothing; >= 0
    double maxNormalChangeDegrees = 60.0; ///< a flip/collapse/move may turn a normal by at most this (0..180)
    /// no flip, split, collapse or move leaves an edge of a changed triangle folded: its two normals more
    /// than this apart, degrees (90..180]; the fit's fold repair counts at the same 120 (UnfoldOptions).
    /// Measured on the MRI brain's one-level base (was ~154, a check against opposite normals only): 2215
    /// -> 46 folded edges at 120 degrees, and the fit's fold repair had 32 to move vertices for instead of
    /// 2166 (its moves had cost shape and coverage: see fit.h, undoFlips, and docs/BENCHMARKS.md)
    double maxFoldDegrees = 120.0;
    double minAreaVoxels2 = 1e-6;         ///< triangles below this area (voxels^2) are degenerate
    /// true: no flip, split, collapse or move leaves a changed triangle facing against grad phi at its
    /// centroid (the mesh is oriented outward; such a triangle is part of a patch turned inside out, which
    /// maxFoldDegrees misses when the turn is spread over several edges). One field sample per changed
    /// triangle.
    bool keepOrientation = true;
    /// > 0: a flip, split, collapse or smoothing move is also refused when a face sample of a changed
    /// triangle would be farther than this from {phi = 0} (first-order |phi|/|grad phi|, voxels), so a
    /// coarse mesh cannot be smoothed across a narrow gap (a sulcus). 0 = no error guard. >= 0
    double maxErrorVoxels = 0.0;
    /// > 0: a collapse, split, flip or smoothing move is also refused when it leaves a sign change of phi on a
    /// voxel edge (a marching-cubes vertex, coverage.h) farther than this from the mesh that its triangles
    /// covered within it before, voxels; 0 = off, >= 0. Without it, collapses and smoothing at the bottom of
    /// a narrow gap, round after round, bridge the gap: measured on the MRI brain's full-resolution base (8
    /// rounds), 0.25% of the primal marching-cubes reference's area beyond a voxel of the improved mesh, up
    /// to 3.9 voxels deep; guarded none (max 0.94), for 3.7 -> 7-8 s. extract() turns it off for a coarse
    /// level's base (fit.cpp).
    double coverageBoundVoxels = 0.5;
    /// true: the flip rule and the smoothing moves' checks are first evaluated in parallel on a guess of
    /// the serial state (no earlier flip nearby; every earlier move in index order accepted); the edges next
    /// to an earlier flip are evaluated again serially, the vertices next to an earlier rejected move again
    /// in parallel rounds until no verdict changes (improve.cpp); false: all serially. The result is the
    /// same (tests compare both); false exists for that test.
    bool parallelChecks = true;
};

struct ImproveStats
{
    size_t flips = 0;
    size_t splits = 0;
    size_t collapses = 0;
    size_t rejectedMoves = 0;   ///< smoothing moves undone because a triangle would fold or degenerate
    size_t rejectedError = 0;   ///< edits refused by the error guard (maxErrorVoxels)
    size_t rejectedCoverage = 0;///< edits refused by the coverage guard (coverageBoundVoxels)
    size_t rejectedOrientation = 0; ///< flips, splits and collapses refused by keepOrientation (moves: in rejectedMoves)
    double minAngleMeanBefore = 0.0, minAngleMeanAfter = 0.0;   ///< degrees
    double below30Before = 0.0, below30After = 0.0;             ///< share of triangles, 0..1
    double valence6Before = 0.0, valence6After = 0.0;           ///< share of vertices, 0..1
    double seconds = 0.0;
};

/// Improve the base mesh's triangle shapes and valences before refinement (goes beyond the paper:
/// red 1-to-4 splits keep angles, so the final mesh's shape quality is mostly the base mesh's).
/// Each round (an isotropic remesher in the manner of Botsch & Kobbelt 2004): (c) split edges longer
/// than 4/3 target at the pulled-back midpoint, collapse edges shorter than 4/5 target when no edge
/// becomes long (skipped in the last finalRoundsWithoutRemesh rounds); (a) flip edges whose flip lowers
/// sum (valence - 6)^2 over the four vertices without dropping the smaller min angle below
/// min(old, 25 deg), or raises the min angle by 5 deg at equal valence cost, on nearly flat edges only;
/// (b) tangential smoothing towards the area-weighted centroid of the incident triangles' centroids,
/// Jacobi into a buffer, each vertex then pulled back by newtonSteps Newton steps (in parallel), moves that
/// would fold or degenerate a triangle undone in index order (checked in parallel, see parallelChecks).
/// Measured at 16^3..32^3 (sphere, torus, thin shell, vessel; after decimate()): min-angle mean
/// 41-44 -> 52-54 deg, share below 30 deg 2-5% -> 0 (0.9% on the 16^3 vessel), valence-6 share
/// 0.41-0.72 -> 0.70-0.82, about 23% fewer triangles; 0.03-0.6 s for 0.6k-9k triangles.
/// `phi` is the normalized field (phi < 0 inside) of the level the base mesh came from; vertices moved by
/// smoothing or created by splits are pulled back onto {phi = 0} of trilinear phi with a few Newton steps.
/// Topology (components, genus) is kept: every edit is checked locally and undone when it would break the
/// closed oriented 2-manifold. Splits, collapses and flips are serial; the same result for any thread count.
/// With coverageBoundVoxels > 0 every edit is also held to the crossings of {phi = 0} it covered (coverage.h):
/// a base made at full resolution keeps its narrow gaps. Cost O(rounds * triangles), about twice that with
/// the coverage guard (MRI brain, 283k triangles: 3.7 -> 7-8 s on 2 cores).
/// `crossings` (optional): phi's crossings already indexed (surface_crossings(phi) with their outward axes);
/// computed here when the guard is on and none are given.
ImproveStats improve_base_mesh(Mesh& mesh, const openvdb::FloatGrid& phi,
                               const ImproveOptions& options = {}, const CrossingIndex* crossings = nullptr);

} // namespace vdb_isofit
