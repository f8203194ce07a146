#pragma once
/// @file soak.h
/// The random-volume soak of issue 11: a seed gives one random volume (blobs, noisy shapes, thin walls,
/// narrow gaps, plates with tiny holes; fog or level set; random voxel size, anisotropy, rotation and
/// translation), and run_soak_case() meshes it with extract() and checks the output against full-resolution
/// marching cubes of the same phi^0:
///   - closed, manifold, oriented (validate(): also no degenerate or folded triangles), enclosed volume > 0;
///   - significant components and their total genus equal MC's (a component is significant when its area
///     is at least 0.1% of its mesh's total area: bench/mesh_compare's speck rule);
///   - maximum face-sample error to S^0 (FitStats::error.maxVoxels) <= 1 voxel of level 0.
/// The CTest test_soak.cpp runs 30 seeds; tests/soak_main.cpp (vdb_isofit_soak, scripts/soak.sh) any range.

#include "vdb_isofit/mesh.h"
#include "vdb_isofit/volume.h"

#include <openvdb/openvdb.h>

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace vdb_isofit::test {

struct SoakCase
{
    uint64_t seed = 0;
    std::string description;        ///< one line: shape kind and parameters, class, voxel size, transform
    openvdb::FloatGrid::Ptr grid;   ///< fog (GRID_FOG_VOLUME, iso in `iso`) or level set (iso 0)
    double iso = 0.0;               ///< input units
};

/// The volume of `seed` (deterministic: the same seed gives the same grid on every machine). Small:
/// 20..44 voxels across the object. Cost: one voxelization, milliseconds.
SoakCase make_soak_case(uint64_t seed);

/// Topology of a triangle mesh's significant components (area >= speckFraction of the total).
struct SignificantTopology
{
    int components = 0;  ///< significant components
    int genus = 0;       ///< sum over them of (2 - V + E - F) / 2
    int specks = 0;      ///< components below the area threshold
};
SignificantTopology significant_topology(const Mesh& mesh, double speckFraction = 0.001);

struct SoakResult
{
    bool ok = false;
    std::string failure;           ///< first failed check, one line; empty when ok
    SignificantTopology mc, out;   ///< full-resolution marching cubes of phi^0, and extract()'s mesh
    double maxErrorVoxels = 0.0;   ///< extract()'s face-sample maximum |d^0|, voxels of level 0
    size_t triangles = 0, mcTriangles = 0;
    int levels = 0;
    std::string path, pathReason;  ///< the path extract() kept (FitStats::path) and why
    size_t foldedBeforeRepair = 0, foldedAfterRepair = 0; ///< FitStats' fold-repair figures of that path
};

/// The case's volume as extract() takes it (make_volume() at the case's iso, default VolumeOptions).
Volume soak_volume(const SoakCase& c);

/// Mesh the case with default ExtractOptions and check it (see the file comment). Never throws: an
/// exception is a failure with its message. `progress` (optional) receives extract()'s progress lines
/// (vdb_isofit_soak --verbose); `meshOut` (optional) receives the output mesh (--dump).
SoakResult run_soak_case(const SoakCase& c, const std::function<void(const std::string&)>& progress = {},
                         Mesh* meshOut = nullptr);

} // namespace vdb_isofit::test
