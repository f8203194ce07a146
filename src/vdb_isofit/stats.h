#pragma once
/// @file stats.h
/// The --stats JSON of a run: levels, voxels per level, base triangles before and after decimation,
/// triangles after each level, final counts, failed projections, seconds per stage, and the output's error
/// against S^0 (|d^0| at face samples: mean and max, world units and voxels of level 0).

#include "vdb_isofit/fit.h"

#include <string>

namespace vdb_isofit {

/// The stats as a JSON object (UTF-8, 2-space indent, keys in a fixed order; non-finite numbers as null).
std::string stats_json(const FitStats& stats);

/// Write stats_json() to `path` via a temporary file in the same directory, then rename.
/// Throws OutputError (directory missing, no permission, disk full) with the path in the message.
void write_stats_json(const std::string& path, const FitStats& stats);

} // namespace vdb_isofit
