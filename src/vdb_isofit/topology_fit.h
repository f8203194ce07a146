#pragma once
/// @file topology_fit.h
/// The topology-exact coarse-to-fine fit (beyond the paper): where max dilation changes the topology of
/// the coarse levels (scans: sulci, handles, narrow gaps) or fills concavities the paper's projection never
/// recovers, the hierarchy is built over a base mesh of the level-0 surface itself (base_map.h) instead of
/// one of a coarse level, and every vertex is placed from the map rather than by a ray search on a surface
/// of another shape.
///
///   base map of the level-0 marching-cubes mesh (link-condition collapses: its components and genus)
///   -> uniform red 1-to-4 steps -> adaptive red-green passes (|d^0| > epsilon at a face sample)
///   each new vertex: the closest point of the fine mesh on the patches of the base triangles it descends
///   from (so on the right sheet), then snapped onto S^0 by Newton steps on phi^0 only when the snap stays
///   within snapMaxVoxels and ends on a surface facing the patch's way;
///   after each refinement: rounds of tangential relaxation (relax.h) and the same placement, moves that
///   turn a triangle over undone (and tried again at half and a quarter of their length).
/// The output is semi-regular (the base, refined by the red-green hierarchy of hierarchy.h), has the base's
/// topology (refinement and vertex moves never change it), and every vertex is on S^0 or on the fine mesh.
/// Parallel per vertex into a buffer, serial splits: the same output for any thread count.

#include "vdb_isofit/base_map.h"
#include "vdb_isofit/field.h"
#include "vdb_isofit/hierarchy.h"
#include "vdb_isofit/relax.h"
#include "vdb_isofit/unfold.h"

#include <cstddef>

namespace vdb_isofit {

struct TopologyFitOptions
{
    double epsilon = 0.0;        ///< refinement tolerance on |d^0| at face samples, world units; > 0
    double minEdge = 0.0;        ///< world units, >= 0: triangles of mean edge < 2 minEdge are not split
    int uniformSteps = 2;        ///< red 1-to-4 steps of the whole base, >= 0 (each multiplies by 4)
    int adaptiveRounds = 2;      ///< adaptive red-green passes after them, >= 0
    int relaxRounds = 3;         ///< (relax, place) rounds after the uniform steps and each adaptive pass, >= 0
    size_t maxTriangles = 20000000; ///< no pass makes the leaf mesh exceed this (it refines the worst first), >= 1
    double snapMaxVoxels = 1.0;  ///< a snap onto S^0 moves a point at most this far, voxels of level 0; > 0
    int snapNewtonSteps = 5;     ///< Newton steps of the snap, >= 1
    /// landing (at the end, topology_fit.cpp finish()): a vertex off S^0 whose snap is refused walks to
    /// the nearest point of S^0 within this, voxels of level 0, on a sheet facing its patch's way; > 0
    double walkMaxVoxels = 2.0;
    /// relax.h; 3 shape steps after each eq. 6 step: the closure triangles of the adaptive passes stay in the
    /// output (measured on 6 mesh-derived volumes: min-angle mean 48.2-52.3 -> 50.7-54.3 degrees, under 30
    /// degrees 0.3-3.5% -> 0.01-1.4%). No crease limit (unlike the paper fit's): every vertex is placed
    /// from the map after a relaxation (the closest point of its patches), so a tangential move cannot
    /// leave S^0's sheet; with the paper fit's 45 degrees hand_ls kept vertices 1.77 voxels off (0.45 without).
    RelaxOptions relaxation = {0.5, 1, NormalOptions{}, 3, 180.0};
    UnfoldOptions unfold;        ///< fold repair at the end (unfold.h; maxPasses 0 = off)
};

struct TopologyFitStats
{
    int uniformSteps = 0;         ///< done
    int adaptiveRounds = 0;       ///< done
    size_t placed = 0;            ///< vertex placements (all rounds)
    size_t snapped = 0;           ///< of which ended on S^0
    size_t snapRefused = 0;       ///< of which stayed on the fine mesh (no snap within the bound)
    size_t lastRefused = 0;       ///< vertices of the output not on S^0 (first order > 1e-3 voxel after landing)
    int landings = 0;             ///< landing passes that found vertices off S^0 (0 or 1)
    size_t landed = 0;            ///< vertices the landing put on S^0
    bool landingKept = false;     ///< the landing was kept (it left no more folded edges after the repair)
    size_t foldedBefore = 0;      ///< folded edges (UnfoldOptions::foldAngleDegrees) before the fold repair
    size_t foldedAfter = 0;       ///< ... after it
    size_t undone = 0;            ///< vertex moves undone because they turned a triangle over
    size_t marked = 0;            ///< triangles above epsilon in the last marking
    std::string stopReason;       ///< why the adaptive passes stopped
    double seconds = 0.0;
};

/// Fit `hierarchy` (built on map.base) to S^0 of `level0` (see the file comment). Throws OptionError on bad
/// options, InternalError if a mutation breaks the mesh.
TopologyFitStats topology_fit(Hierarchy& hierarchy, const BaseMap& map, const LevelField& level0,
                              const TopologyFitOptions& options = {});

} // namespace vdb_isofit
