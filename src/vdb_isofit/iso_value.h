#pragma once
/// @file iso_value.h
/// Iso-value help for scans that come without one: the value range and an Otsu threshold of the
/// histogram (the value that best splits the voxels into two classes, maximising the between-class
/// variance; Otsu 1979). On a CT or MRI with a dark background it separates air from tissue, a reasonable
/// first iso-value for a density (fog) volume; `vdb_isofit --iso auto` uses it.
///
/// The histogram counts every voxel of the grid's active bounding box: the values of the leaf voxels
/// (active or not), active tiles at their value times their voxel count, and every other voxel of the box
/// (pruned inactive regions) at the background value, so a scan's air counts as much as it covers.

#include <openvdb/openvdb.h>

#include <cstdint>

namespace vdb_isofit {

struct IsoSuggestion
{
    double lo = 0.0, hi = 0.0; ///< value range (input units) over the box, background included
    double otsu = 0.0;         ///< Otsu threshold, input units, in (lo, hi) when lo < hi (else lo)
    uint64_t samples = 0;      ///< voxels counted
};

/// Otsu threshold of `grid`'s values over `bins` equal bins of [lo, hi] (bins in [2, 65536]); the
/// threshold is the upper edge of the last bin of the lower class. Deterministic (integer counts reduced
/// in parallel over leaves). Cost: O(active leaf voxels + bins). Throws OptionError for bad `bins`.
IsoSuggestion suggest_iso(const openvdb::FloatGrid& grid, int bins = 256);

} // namespace vdb_isofit
