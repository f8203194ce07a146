#pragma once
/// @file fit.h
/// The hierarchical fitting schedule (paper section 4) and extract(), the whole pipeline:
///
///   Volume -> pyramid phi^0..phi^L -> distances d^0..d^L -> base mesh (MC on phi^L) -> decimate
///          -> base-mesh improvement -> for l = L-1 .. 0 { project; rounds of (relax, project); refine }
///          -> adaptive rounds at level 0 until no triangle exceeds epsilon (or a limit)
///          -> final projection, so that every vertex lies on S^0.
///
/// Refinement at the coarse levels (l >= 1) is one uniform red step per level by default (the paper's
/// Fig. 1: "in both steps a uniform subdivision step was performed"); at level 0 it is adaptive (|d^0| >
/// epsilon at a face sample), balanced red-green. With L = 3 that is the paper's "three refinement steps".
/// Units: epsilon in world units or voxels of level 0 (FitOptions says which); every other length in voxels
/// of the level named in its comment.
/// Deterministic: every stage is (see project.h, relax.h, refine.h, hierarchy.h), so the output is the same
/// for any thread count.

#include "vdb_isofit/base_map.h"
#include "vdb_isofit/base_mesh.h"
#include "vdb_isofit/coarsen.h"
#include "vdb_isofit/coverage.h"
#include "vdb_isofit/decimate.h"
#include "vdb_isofit/improve.h"
#include "vdb_isofit/distance.h"
#include "vdb_isofit/field.h"
#include "vdb_isofit/hierarchy.h"
#include "vdb_isofit/mesh.h"
#include "vdb_isofit/project.h"
#include "vdb_isofit/pyramid.h"
#include "vdb_isofit/refine.h"
#include "vdb_isofit/relax.h"
#include "vdb_isofit/topology_fit.h"
#include "vdb_isofit/unfold.h"

#include <functional>
#include <string>
#include <vector>

namespace vdb_isofit {

struct Volume;

/// Counts and tolerances of the level schedule.
struct FitOptions
{
    double epsilon = 0.0;         ///< refinement tolerance on |d^0|, world units; 0 = use epsilonVoxels; >= 0
    /// Refinement tolerance, voxels of level 0, used when epsilon == 0; > 0. The default 0.2 gives an error
    /// comparable to full-resolution marching cubes (measured with the face samples of refine.h against
    /// S^0, 64^3 test shapes: ours mean 0.004-0.008, max 0.015-0.13 voxel; marching cubes mean 0.007-0.013,
    /// max 0.02-0.27 voxel; CT-like 256^3 vessel: mean 0.023, max 0.20 voxel with 5x fewer triangles).
    double epsilonVoxels = 0.2;
    double coarseEpsilonScale = 1.0; ///< adaptive coarse levels: epsilon_l = scale * 2^l * epsilon, > 0
    bool uniformCoarseLevels = true; ///< levels l >= 1 refine uniformly (paper Fig. 1); false: adaptively
    int minUniformSteps = 2;      ///< uniform red steps in all, at least (>= 0): those the coarse levels do not
                                  ///< supply are done at level 0 before its adaptive pass, while the mean
                                  ///< edge is >= uniformMinEdgeVoxels (a regular, valence-6 interior;
                                  ///< 2 measured: >= 98% valence 6, edges ~1 voxel of level 0)
    double uniformMinEdgeVoxels = 1.5; ///< those extra level-0 steps need a mean edge of at least this,
                                  ///< voxels of level 0 (> 0): a single-level run, whose base mesh is
                                  ///< already at the voxel scale, is not subdivided below it
    int roundsPerLevel = 3;       ///< (relax, project) rounds after the first projection at each level, >= 0
    int adaptiveRounds = 3;       ///< extra adaptive refinement rounds at level 0 after its first pass, >= 0
    int roundsAfterRefine = 2;    ///< (relax, project) rounds after each level-0 adaptive pass, >= 0
    double minEdgeVoxels = 0.5;   ///< never refine to edges shorter than this, voxels of level 0, >= 0
    size_t maxTriangles = 20000000; ///< stop refining before the leaf mesh would exceed this, >= 1
    /// When the triangle limit cannot take every triangle an adaptive pass marked: true refines the worst
    /// ones that fit (largest first-order error), false skips the pass (the guarded path sets true)
    bool refineWorstWithinBudget = false;
    /// true: at level 0, after every projection (and relaxation round), moves that turned a triangle's
    /// normal over are undone. Noisy scans' trilinear S^0 has sub-voxel bumps that projection folds
    /// triangles over: MRI brain (one level) 263 -> 46 folded edges in the output, mean error 0.0444 ->
    /// 0.0433% of the diagonal; the synthetic cases are unchanged (none flips at level 0). Not at the
    /// coarse levels: there the mesh must be free to turn over while it follows a new surface (measured on
    /// the 256^3 vessel with undo at every level: max error 19 voxels, 247 folded edges).
    /// On a single-level run, so are the moves that fold an edge that was not folded (its normals more than
    /// unfold.foldAngleDegrees apart; undo_folds(), mesh.h): the fold repair at
    /// the end then has fewer folds to move vertices for, and its moves cost shape and coverage (measured on
    /// the MRI brain with the improvement's maxFoldDegrees, see docs/BENCHMARKS.md, session 12).
    bool undoFlips = true;
    /// true (with undoFlips, single-level runs): level-0 moves that leave a triangle facing against grad
    /// phi^0 at its centroid that did not before go back too (a patch turned inside out over several edges,
    /// which the fold checks between neighbours miss). Measured on the MRI brain: output triangles facing
    /// against it by more than 120 degrees 91 -> 16, under 30 degrees 1.60 -> 1.57%, mean error 0.0303 ->
    /// 0.0302% of the diagonal. Not on multi-level runs: the CT skull's 2-level fit then missed and fell
    /// back to one level (valence 6 91.7 -> 76.6%).
    bool keepOrientation = true;
    ProjectOptions projection;    ///< see project.h (lengths in voxels of the current level)
    /// Vertices that already lie on S^l (after a relaxation step, or again after a refinement at the same
    /// level, or a single-level run's base mesh) search only this far along the normal, voxels of level l,
    /// > 0 (capped by projection.maxDistanceVoxels); a vertex it leaves unplaced after a relaxation step goes
    /// back to where it was. The full bound is for the first fit at a level, which starts from the coarser
    /// level's surface. A long search from a vertex next to S^l can cross a narrow gap to the other wall:
    /// measured on the MRI brain (one level), triangles across sulci 1.5-2 voxels inside the tissue over
    /// 0.17% of the area with the full 4 voxels, 0.005% with 1.5 (max 2.04 -> 1.07 voxels).
    double onSurfaceSearchVoxels = 1.5;
    /// relax.h; 3 shape steps after each eq. 6 step, not at creases (a star triangle turned more than 45
    /// degrees from the vertex normal). The shape steps even out the closure triangles of the adaptive
    /// passes; at the rims of cut vessels they moved vertices where the projection found no sheet: a soak
    /// volume (seed 28, 2.2-voxel walls, sanitizer build) 0.15 -> 1.12 voxels, 0.20 with the crease limit;
    /// the 256^3 vessel's 5-level fit left a vertex 1.40 voxels off S^0 (with the limit: 1.87% of its
    /// triangles under 30 degrees, 4.5% with eq. 6 alone, 0.0% on the 4 levels it needed without the limit).
    RelaxOptions relaxation = {0.5, 1, NormalOptions{}, 3, 45.0};
    /// Fold repair after the final projection (unfold.h; maxPasses 0 = off). Measured on the soak's 1000
    /// random volumes: the 25 outputs with a folded edge had them at sharp concave creases (blob unions)
    UnfoldOptions unfold;
    /// > 0: at level 0, relaxation moves (and the fold repair's) that leave a sign change of phi^0 on a voxel
    /// edge (a marching-cubes vertex) farther than this from the mesh, where the star covered it before,
    /// are undone (coverage.h, undo_uncovering()), voxels of level 0; 0 = off; >= 0. Relaxation otherwise
    /// bridges narrow gaps a little per round (each vertex stays on S^0, so no one-sided measure sees it):
    /// measured on the MRI brain with a covering base mesh, 0.94 -> 1.93 voxels from the primal reference to
    /// the output unguarded, 1.00 guarded (1.15-2.2 with the fold repair's fallback, unfold.h). 1 (the
    /// issue-8 bound) rather than the base improvement's 0.5: with 0.5, 416k relaxation moves of the brain
    /// were undone and the output still missed by 1.86. Single-level runs only (see fit.cpp).
    double coverageBoundVoxels = 1.0;
    /// > 0: on a pyramid of two or more levels the fit stops at level 0, before its adaptive passes, when
    /// more than this share of its vertices, and more than abortLevel0MinFailures, failed to project there
    /// (FitStats::aborted; the result is not an output); a share in [0, 1], 0 = always finish. Auto's
    /// paper fits set both (ExtractOptions::paperAbortFailureShare).
    double abortLevel0FailureShare = 0.0;
    size_t abortLevel0MinFailures = 16; ///< see abortLevel0FailureShare, vertices, >= 0
    /// Progress lines ("level 2 of 3: ...") for the CLI; null = silent. Called from the calling thread.
    std::function<void(const std::string&)> progress;
};

/// What happened at one level of the schedule.
struct LevelStats
{
    int level = 0;
    double voxelSize = 0.0;       ///< world units
    size_t trianglesIn = 0;       ///< leaf triangles when the level started
    size_t trianglesOut = 0;      ///< leaf triangles after its refinement pass
    size_t verticesOut = 0;
    int rounds = 0;               ///< (relax, project) rounds done
    size_t projectionFailures = 0;///< vertices whose projection failed in the level's last projection
    size_t uncoverUndone = 0;     ///< vertex moves undone because they uncovered a crossing (level 0)
    double meanMove = 0.0;        ///< mean vertex move of the level's first projection, world units
    double maxMove = 0.0;
    bool uniform = false;         ///< refinement pass was a uniform step
    size_t refineMarked = 0;      ///< triangles asked to split (adaptive) or all (uniform)
    size_t refineBlocked = 0;     ///< above epsilon but at the minimum edge length
    double seconds = 0.0;
};

/// Error of the output against S^0 (face samples, refine.h::face_sample_weights()).
struct ErrorStats
{
    size_t samples = 0;
    double meanWorld = 0.0, maxWorld = 0.0;    ///< |d^0|, world units
    double meanVoxels = 0.0, maxVoxels = 0.0;  ///< |d^0| in voxels of level 0
    size_t trianglesAboveEpsilon = 0;
    /// share of the output's area in triangles with a face sample farther from S^0 than the bound passed to
    /// measure_output() (ExtractOptions::autoMaxErrorVoxels), in [0, 1]: what Auto compares when both paths'
    /// maxima saturate at the distance band (3 voxels)
    double areaShareAboveBound = 0.0;
    double vertexMaxVoxels = 0.0;  ///< max first-order distance phi/|grad phi| of a vertex to S^0, voxels
    /// the other side: sign changes of phi^0 on voxel edges (marching cubes' vertices) farther from the
    /// output than the bound passed to measure_output() (coverage.h, measure_coverage())
    CoverageStats coverage;
};

/// Everything measured by extract() (and written by stats.h as JSON).
struct FitStats
{
    // input and pyramid
    std::string input;                 ///< file path (empty for in-memory volumes)
    std::string grid;
    std::string kind;                  ///< "fog" or "level set"
    double iso = 0.0;                  ///< input units
    std::string isoSource;             ///< Volume::isoSource: option, metadata, otsu, midpoint, level set zero
    std::string worldFrame;            ///< Volume::worldFrame ("RAS" for scans; empty: the grid's own world)
    int levels = 0;                    ///< L + 1
    std::string levelReason;           ///< why that many (pyramid.h)
    std::string path;                  ///< "paper" (pyramid coarse-to-fine) or "topology" (base map of level 0)
    std::string pathReason;            ///< why that path (ExtractOptions::path)
    /// auto path, each path's miss where Auto weighed it against another output (the topology path's also
    /// where it ran first and was taken): the larger of the max face-sample and the max vertex error
    /// (voxels of level 0); else -1
    double paperMaxErrorVoxels = -1.0;
    double topologyMaxErrorVoxels = -1.0;
    size_t offSurfaceVertices = 0;     ///< topology path: output vertices left on the fine mesh, not on S^0
    /// Auto gave the topology path up: its base map stalled above ExtractOptions::topologyStallFactor x
    /// its target (the output is another path's)
    bool topologyStalled = false;
    size_t triangleBudget = 0;         ///< Auto's (and the topology path's) triangle budget; 0 = none
    size_t specksDropped = 0;          ///< topology path: sub-voxel MC components dropped (topologySpeckVoxels)
    std::vector<double> voxelSize;     ///< per level, world units
    std::vector<size_t> activeVoxels;  ///< per level
    // base mesh
    size_t baseTrianglesRaw = 0;       ///< MC triangles on the coarsest level (after manifold repair)
    size_t baseTrianglesDecimated = 0; ///< after the two-pass decimation
    size_t baseTriangles = 0;          ///< after base-mesh improvement (= the hierarchy's base)
    size_t baseVertices = 0;
    double decimationReduction = 0.0;  ///< 1 - decimated/raw
    // schedule
    double epsilonWorld = 0.0;
    double epsilonVoxels = 0.0;        ///< voxels of level 0
    std::vector<LevelStats> perLevel;  ///< in processing order (L-1 .. 0, then adaptive rounds at 0)
    int adaptiveRoundsDone = 0;
    std::string stopReason;            ///< why the adaptive rounds stopped
    /// the fit stopped at level 0 before its adaptive passes (FitOptions::abortLevel0FailureShare): the
    /// mesh is that fit's, projectionFailures its failed projections, the error fields the distance band
    bool aborted = false;
    size_t projectionFailures = 0;     ///< vertices whose final projection onto S^0 failed
    size_t foldedEdgesBeforeRepair = 0; ///< edges folded beyond FitOptions::unfold's angle after the final
                                        ///< projection, before the fold repair (unfold.h)
    size_t foldedEdgesAfterRepair = 0;  ///< ... after it
    size_t foldFlips = 0;               ///< edges the repair flipped (unfold.h, flip_folds(): unrefined one-level fits)
    size_t uncoverUndone = 0;           ///< vertex moves undone at level 0 because they uncovered a crossing
    // output
    size_t vertices = 0, triangles = 0;
    int maxRefinementLevel = 0;        ///< deepest red level of the hierarchy
    size_t greenTriangles = 0;
    int components = 0, genus = 0;
    double valence6 = 0.0;             ///< share of vertices with valence 6
    double minAngleMin = 0.0;          ///< degrees
    double minAngleMean = 0.0;         ///< degrees
    ErrorStats error;
    // seconds per stage
    double secondsRead = 0.0, secondsPrepare = 0.0, secondsPyramid = 0.0, secondsDistance = 0.0;
    double secondsBaseMesh = 0.0, secondsDecimate = 0.0, secondsImprove = 0.0, secondsFit = 0.0;
    double secondsFinal = 0.0, secondsTotal = 0.0;
    std::vector<std::string> warnings;
};

/// Which coarse-to-fine route extract() takes.
enum class FitPath
{
    Auto,     ///< the paper's pyramid path, kept when it reaches S^0 (max error <= autoMaxErrorVoxels, every
              ///< vertex projected) within the triangle budget (ExtractOptions::autoTriangleBudget); else the
              ///< topology path (topology_fit.h) runs too and the output closer to S^0 is taken (a coarse level
              ///< filled a concavity, or dilation changed the topology), or, both within the bound, the one
              ///< within the budget; on level 0 alone beyond the budget the topology path runs first and is
              ///< kept when it reaches S^0; a topology path whose base map stalls is given up
              ///< (ExtractOptions::topologyStallFactor); where both miss (or the pick keeps a folded edge) and
              ///< the level count was automatic, the paper path again on one level fewer, kept when better
              ///< without more folded edges. Cost: one more paper fit, on failure only
    Paper,    ///< always the pyramid path (paper section 4)
    Topology  ///< always the base map of the level-0 surface (base_map.h, topology_fit.h)
};

/// Options of the whole pipeline (extract()).
struct ExtractOptions
{
    /// see FitPath. Auto by default: measured on the 14 benchmark cases (docs/TOPOLOGY_PATH.md, session 3),
    /// the paper path alone leaves the mesh-derived cases 3.9-13.7 voxels off the primal reference (webs
    /// over the concavities its coarse levels filled), and Auto keeps the synthetic cases' paper figures
    /// (their paper fit reaches S^0, so the topology path does not run)
    FitPath path = FitPath::Auto;
    /// Auto: the paper path is kept when its output misses S^0 by at most this (the larger of the max
    /// face-sample and the max vertex error), voxels of level 0 (> 0; the issue-8 target is 1 voxel; the
    /// synthetic cases measure 0.13-0.20)
    double autoMaxErrorVoxels = 1.0;
    BaseMapOptions baseMap;       ///< topology path: the base map (voxelSize is set from level 0)
    TopologyFitOptions topologyFit; ///< topology path: the fit (epsilon, minEdge, maxTriangles are set from fit)
    double topologyTrianglesOfMC = 0.25; ///< topology path: triangle budget, multiple of level 0's MC count, > 0
    /// topology path: the budget is at least min(this, MC's count), triangles (the 25% target is for MC
    /// counts >= 150k; smaller surfaces get up to this many for the error bounds), >= 1
    size_t topologyMinTriangles = 37500;
    /// Auto: the topology path's budget (above) is every path's. An output that reaches S^0 (within
    /// autoMaxErrorVoxels, no folded edge) and fits it is preferred to one that reaches S^0 beyond it: a
    /// paper-path output beyond it lets the topology path run too, and on level 0 alone (the paper path
    /// remeshes marching cubes there: 70-98% of its triangles) the topology path runs first. Measured on
    /// mesh-derived volumes whose handles or gaps dilation closes (docs/TOPOLOGY_PATH.md, session 17): a
    /// camel's fog 173k -> 56k triangles (MC 225k), 8.3 -> 2.6-3.1 s. false: closeness to S^0 alone decides
    bool autoTriangleBudget = true;
    /// Auto: the topology path is given up (its fit not run, its output not weighed) when the base map's
    /// first sweep ends above this multiple of its target count (BaseMapOptions::giveUpAboveTarget): the
    /// level-0 surface does not coarsen under the map's bounds (measured: the MRI scans 2.8-9x, whose fits
    /// ended 534-1436 vertices off S^0; every benchmark case whose topology output was taken, and the
    /// mesh-derived ones, reach the target in that sweep), > 1
    double topologyStallFactor = 2.0;
    /// topology path: components of the level-0 marching-cubes surface whose bounding box is under this on
    /// every axis are dropped before the base map (never the largest), voxels of level 0, >= 0 (0 = keep
    /// all). Such a sub-voxel speck (a corner sample past the iso: 12 triangles within 0.06 voxels on a
    /// level set of the armadillo; 46 of the MRI brain's 103 components) keeps a base tetrahedron whose
    /// uniform steps fold (the armadillo's 5 folded edges); far below the 0.1% of the area the issue-8
    /// topology target ignores
    double topologySpeckVoxels = 1.0;
    /// Auto on a pyramid of two or more levels: the paper path's fits stop at level 0 before their adaptive
    /// passes where more than this share of its vertices (and more than paperAbortMinFailures) failed to project
    /// (FitOptions::abortLevel0FailureShare), and count as missing S^0 at the distance band; where such a
    /// fit would be the pick, the search runs again with every fit finished. [0, 1], 0 = off. Measured:
    /// the benchmark's fits with 73-244 failures there (0.20-0.58% of the vertices: bunny, armadillo, hand)
    /// ended with 1230-4671, the others with 1-34 failures there (0.003-0.1%) with 1-773, and a slotted
    /// test block's with 1-3 failures there with none; the soak's 335 multi-level fits had at most 2. Those
    /// fits' adaptive rounds, final projection and measure were a third of a topology case's time (hand
    /// level set: 1.7 s of the first attempt and 1.0 s of its retry, of 8.4 s).
    double paperAbortFailureShare = 0.001;
    size_t paperAbortMinFailures = 16; ///< ... and more than this many vertices (>= 0)
    PyramidOptions pyramid;       ///< level count (automatic by default), see pyramid.h
    DistanceOptions distance;     ///< how d^l is computed (distance.h; default: local, on demand)
    BaseMeshOptions baseMesh;     ///< marching cubes on the coarsest level, see base_mesh.h
    double alpha = 0.5;           ///< decimation threshold alpha * 2^L h (paper: 0.5), voxels of level L, > 0
    DecimateOptions decimate;     ///< see decimate.h (alpha and voxelSize are set from the fields above)
    bool improveBaseMesh = true;  ///< flips/remeshing/smoothing of the base mesh (beyond the paper)
    ImproveOptions improve;       ///< see improve.h
    /// When the automatic level count was cut short by the topology guard to level 0 alone (pyramid.h: max
    /// dilation closes the handles of real scans, e.g. the MRI brain's sulci at level 1), the base mesh is
    /// the full-resolution marching-cubes mesh and the fit has nothing to refine. true: it is coarsened by
    /// coarsen_base_mesh() (coarsen.h: link condition, so components and genus are kept; error bound
    /// against phi^0, so it does not bridge sulci), improved without remeshing under an error bound, and
    /// (guardedFit) fitted, or output as it is. Off by default (opt-in) because it trades shape for
    /// triangles and accuracy; measured on the MRI brain (--iso 16, against OpenVDB MC's 355k triangles,
    /// main at 86d2ec3 for "before"): before 283k triangles (80%), mean error 0.0444% of the diagonal,
    /// max 4.5 voxels (mesh to MC 2.3), folded edges 263, min-angle mean 52.7 deg, 1.1% below 30 deg,
    /// valence 6 74%; coarsened, guardedFit false: 96.5k (27%), 0.0317%, max 2.8 (mesh to MC 0.63; the
    /// rest is MC specks), 1 folded edge, 41.3 deg, 11% below 30, valence 6 43%, components/genus
    /// 103/16 as MC; guardedFit true: 106k (30%), 0.0413%, mesh to MC 2.2, 57 folded edges, 45.4 deg,
    /// 5% below 30, valence 6 42%. Why the fit does not help there: projecting the full-resolution MC mesh
    /// onto S^0 alone gives 0.036% and ~200 folded edges (trilinear S^0 of the noisy scan has sub-voxel
    /// bumps that OpenVDB's averaged dual vertices do not follow).
    bool coarsenGuardedBase = false;
    CoarsenOptions coarsen;           ///< lengths in voxels of level 0 (divided by 2^L for level L)
    /// That path's fit: true runs the level-0 schedule (projection onto S^0, relaxation, adaptive refinement);
    /// false outputs the coarsened, improved base mesh as it is
    bool guardedFit = false;
    double guardedImproveErrorVoxels = 0.0; ///< error guard of that path's improvement, voxels of level 0; 0 = coarsen's
    int guardedUniformSteps = 0;      ///< guardedFit: uniform red steps after the coarsened base (replaces
                                      ///< minUniformSteps; one does not fit the budget on the brain), >= 0
    double guardedTrianglesOfMC = 0.3; ///< guardedFit: triangle budget, multiple of the MC count, > 0
    /// Triangle budget: the fit stops refining before the leaf mesh would exceed this multiple of the
    /// marching-cubes triangle count of level 0 (estimated as the base mesh's raw MC count times 4^L), so
    /// that noise (a noisy MRI surface exceeds any sub-voxel epsilon everywhere) cannot blow the output up
    /// beyond the reference (brain, before: 2.0M triangles vs MC's 355k); > 0; applied as
    /// FitOptions::maxTriangles when smaller.
    double maxTrianglesOfMC = 1.0;
    FitOptions fit;               ///< the level schedule (and the progress callback)
};

/// The output of extract().
struct FitResult
{
    Mesh mesh;      ///< the fitted leaf mesh: closed, oriented outward, vertexLevel = creation level
    Mesh baseMesh;  ///< the base mesh the hierarchy was built on (after decimation and improvement)
    FitStats stats;
};

/// The whole pipeline on a normalized volume (volume.h): pyramid, distances, base mesh, decimation,
/// base-mesh improvement, the level schedule and the output measurement. Throws OptionError,
/// NoSurfaceError (no surface at the coarsest level), InternalError (a bug).
FitResult extract(const Volume& volume, const ExtractOptions& options = {});

/// The same on a pyramid and distance fields the caller already built (the CLI does, to report and write
/// them); options.pyramid and options.distance are then not used. fields[l] must be level l of pyramid.
FitResult extract(const Volume& volume, const Pyramid& pyramid, const std::vector<LevelField>& fields,
                  const ExtractOptions& options = {});

/// Run the schedule on `hierarchy` (its mesh starts near S^L of levels.back()); levels[l] is level l.
/// With a single level, it fits at level 0 only (projection, rounds, adaptive refinement).
/// Fills stats.perLevel, adaptiveRoundsDone, stopReason, projectionFailures, epsilon*.
/// Throws OptionError on bad options, InternalError if a mutation breaks the mesh.
/// `crossings` (optional): level 0's crossings already indexed, for the coverage guard of a one-level fit
/// (FitOptions::coverageBoundVoxels); computed here when needed and not given.
void fit_hierarchy(Hierarchy& hierarchy, const std::vector<LevelField>& levels, const FitOptions& options,
                   FitStats& stats, const CrossingIndex* crossings = nullptr);

/// Measure the output against level 0 (error, quality and topology fields of `stats`); boundVoxels (voxels
/// of level 0, > 0) sets ErrorStats::areaShareAboveBound and the coverage bound. `crossings`: level 0's
/// surface_crossings() when the caller has them (computed here otherwise).
void measure_output(const Hierarchy& hierarchy, const LevelField& level0, double epsilonWorld, FitStats& stats,
                    double boundVoxels = 1.0, const std::vector<Vec3>* crossings = nullptr);

/// Check FitOptions; throws OptionError naming the field.
void check_options(const FitOptions& options);

/// epsilon in world units from FitOptions and the level-0 voxel size.
double epsilon_world(const FitOptions& options, double h0);

} // namespace vdb_isofit
