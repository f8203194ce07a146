#pragma once
/// @file distance.h
/// The distance fields d^l of the paper, section 4.1: for every pyramid level, the signed distance to S^l
/// (the zero set of trilinear phi^l), world units, positive outside, on a narrow band around S^l.
///
/// Three methods (DistanceOptions::method), all giving the same LevelField interface (field.h):
/// - Local (default): no grid is built; LevelField::Sampler computes d^l on demand at the query point by
///   damped Newton steps along grad phi^l to the surface foot (field.cpp), and where the walk finds no
///   surface (a flat background or label region) or ends beyond a voxel, by the nearest crossing on the voxel
///   edges around the point, refined over S^l. Cost: nothing up front, a few trilinear samples per query
///   near S^l (up to a few hundred voxel reads where the search runs), only where the mesh is. Chosen by measurement (see README "Distance
///   fields", tools/vdb_isofit_measure.cpp): within the band the fit uses it is the most accurate of the
///   three on curved test surfaces and removes the up-front cost that dominated the pipeline.
/// - NewtonBand: the Newton walk alone (LevelField::Sampler::walkDistance: no lattice search, so +-band where
///   the field is flat) evaluated once at every voxel of the band and stored as a grid (then sampled
///   trilinearly); cost O(band voxels), parallel.
/// - FootTransfer: the NewtonBand estimate on the crossing voxels only (those with a face neighbour on the
///   other side, within a voxel of S^l), each keeping its surface foot and the unit normal there; then,
///   layer by layer outward (Chebyshev distance 1, 2, ... to the crossing voxels), every band voxel takes
///   the nearest foot among its 26 neighbours of the layers before and its distance from that foot's
///   tangent plane (a closest-point transfer, as in Danielsson's vector distance transform). Cost
///   O(crossing voxels) Newton walks plus 26 reads per band voxel: ~10x cheaper than NewtonBand, and
///   unlike it exact beyond a fog volume's ramp, where phi is flat and no walk sees the surface.
///   Linear transforms only (every level of a Volume has one); others fall back to NewtonBand.
/// - FastSweeping: OpenVDB's tools::sdfToSdf (the Eikonal solver, first order) on a grid restricted to the
///   band topology; cost O(band voxels) with a larger constant.
/// The band is the set of voxels with a 6-neighbour on the other side of S^l (found leaf by leaf, with a
/// quick test for leaves that lie entirely on one side), dilated by ceil(bandVoxels)+1 voxels: its cost
/// follows the surface's area, not the volume's size. Beyond the band d^l is clamped to +-bandWidth with
/// the right sign (inactive values flood-filled).
///
/// Determinism: every band voxel's value is a function of phi^l alone (Local, NewtonBand), of phi^l and
/// the finished earlier layers (FootTransfer: each layer is a parallel pass that reads only earlier ones)
/// or OpenVDB's sweeps over fixed voxel orderings (FastSweeping); the result does not depend on the thread
/// count.

#include "vdb_isofit/field.h"

#include <openvdb/openvdb.h>

#include <string>
#include <vector>

namespace vdb_isofit {

enum class DistanceMethod
{
    Local,       ///< on demand in the sampler; no grid
    NewtonBand,  ///< local estimate stored on the band
    FootTransfer, ///< local estimate on the crossing voxels, nearest-foot transfer to the rest of the band
    FastSweeping ///< tools::sdfToSdf on the band
};

/// "local", "newton-band", "foot-transfer", "fast-sweeping".
const char* distance_method_name(DistanceMethod m);

struct DistanceOptions
{
    DistanceMethod method = DistanceMethod::Local; ///< see the file comment; default chosen by measurement
    double bandVoxels = 3.0; ///< band half-width, voxels of level l (> 0); the fit keeps vertices within ~2
    int sweeps = 1;          ///< FastSweeping: number of sweep iterations (>= 1)
};

struct DistanceStats
{
    std::string method;               ///< distance_method_name()
    std::vector<size_t> bandVoxels;   ///< per level: voxels of the band (0 for Local)
    std::vector<double> seconds;      ///< per level
    double secondsTotal = 0.0;
};

/// Voxels of phi with a face neighbour on the other side of {phi = 0}, dilated by `dilation` voxels
/// (face, edge and vertex neighbours). Parallel over leaves, deterministic. Cost O(leaves + mask voxels).
openvdb::BoolTree::Ptr surface_band_mask(const openvdb::FloatGrid& phi, int dilation);

/// d^l for one level. `phi` is phi^l (normalized, voxel size 2^l h). Throws OptionError for bad options.
LevelField build_distance_field(openvdb::FloatGrid::ConstPtr phi, int level, const DistanceOptions& options = {},
                                size_t* bandVoxels = nullptr);

/// d^l for every level of a pyramid (pyramid.h: Pyramid::levels).
std::vector<LevelField> build_distance_fields(const std::vector<openvdb::FloatGrid::Ptr>& levels,
                                              const DistanceOptions& options = {},
                                              DistanceStats* stats = nullptr);

} // namespace vdb_isofit
