#pragma once
/// @file vdb_io.h
/// .vdb output of the volume hierarchy (`--write-pyramid FILE.vdb`): every pyramid level and every distance
/// field, each with its world transform and metadata, so that Houdini and Blender open the file and show
/// the levels lined up.
///
/// Grids written, for l = 0..L (level 0 under the names Blender and Houdini look for, see below):
/// - `density_l<l>`: f^l in the INPUT's units and convention (f = iso + s phi, see volume.h) with the
///   input's grid class (GRID_FOG_VOLUME / GRID_LEVEL_SET / ...), transform of level l (centred alignment,
///   pyramid.h). Metadata: iso_value (float), level (int), voxel_size (double, world units),
///   source_grid (string), vdb_isofit_version (string); level 0 also keeps the input grid's own metadata
///   (of any type; a key vdb_isofit writes replaces the input's, whatever its type).
/// - `distance_l<l>`: d^l in world units, positive outside, GRID_LEVEL_SET, background = band width, same
///   metadata (iso_value 0). When a level's LevelField has no distance grid (DistanceMethod::Local) the
///   grid written is the NewtonBand evaluation of the same local estimate on the band.
/// Level 0's names: a fog input's value grid is `density` (Blender's default volume material renders
/// only a grid of that name) and its distance grid `surface` (Houdini's name for an SDF); a level-set
/// input's value grid is `surface` and its distance grid keeps `distance_l0`.
/// The file is written to a temporary file in the same directory and renamed: a failure never leaves a
/// partial output.

#include "vdb_isofit/field.h"
#include "vdb_isofit/volume.h"

#include <openvdb/openvdb.h>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace vdb_isofit {

/// Write `grids` (and file metadata `meta`) as a .vdb at `path` through an OutputFile (output_file.h):
/// temporary file, every write checked, rename. `compression`: io::COMPRESS_* flags; empty = OpenVDB's
/// default. Throws OutputError (directory missing, no permission, disk full: no file is left). Cost: the
/// serialization, O(grid size).
void write_vdb(const std::string& path, const openvdb::GridCPtrVec& grids, const openvdb::MetaMap& meta = {},
               std::optional<uint32_t> compression = std::nullopt);

struct WritePyramidStats
{
    size_t grids = 0;      ///< grids written
    size_t bytes = 0;      ///< file size
    double seconds = 0.0;  ///< conversion, distance grids and writing, seconds
    double secondsLevels = 0.0;   ///< of which converting the levels back to the input's units, seconds
    double secondsDistance = 0.0; ///< of which building the distance grids the fit did not keep, seconds
    double secondsWrite = 0.0;    ///< of which serializing the finished grids to the file, seconds
};

/// Write the hierarchy. `levels` are phi^0..phi^L (pyramid.h), `fields` the matching LevelFields (may be
/// empty: then no distance grids are written). Throws OutputError when the file cannot be written
/// (directory missing, no permission, disk full), InternalError when levels and fields disagree.
WritePyramidStats write_pyramid(const std::string& path, const Volume& volume,
                                const std::vector<openvdb::FloatGrid::Ptr>& levels,
                                const std::vector<LevelField>& fields);

/// Check that `path` can be created (its directory exists and is writable; path is not a directory),
/// without creating it. Throws OutputError naming the problem. Used to fail before long computations.
void check_writable(const std::string& path);

} // namespace vdb_isofit
