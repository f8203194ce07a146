#pragma once
/// @file scan_grid.h
/// The one step every scan reader ends with: raw voxels in file order plus the file's voxel-to-world
/// matrix, already in vdb_isofit's world frame (RAS, see scan_io.h), become the sparse FloatGrid.
///
/// - An axis-aligned matrix (a signed permutation of a diagonal: plain, flipped or permuted axes, e.g.
///   radiological LAS storage or a DICOM series stacked head first) is undone by reordering the voxels, so
///   that the grid's transform is a ScaleTranslateMap with positive voxel sizes and world positions are
///   exactly the file's.
/// - Any other (oblique: rotated or sheared) matrix keeps the voxels in file order and becomes an
///   AffineMap holding the whole matrix, so world positions are again exactly the file's; volume.cpp fits
///   such a grid in its index space and maps the mesh back through that map.
///
/// Cost: O(voxels), one parallel conversion pass (min/max reduced per z slab, so the result is the same
/// for any thread count) and one parallel dense-to-sparse copy.

#include "vdb_isofit/scan_io.h"

#include <array>
#include <cstdint>
#include <string>

namespace vdb_isofit {

/// The raw voxels of a scan as a reader holds them.
struct RawScan
{
    const unsigned char* data = nullptr; ///< first voxel, x (file i) fastest, then j, then k
    std::string type;          ///< element type: uint8, int8, uint16, int16, uint32, int32, uint64, int64, float32, float64
    int bytes = 0;             ///< bytes per element (matches type)
    bool swap = false;         ///< element bytes need swapping to native order
    std::array<int64_t, 3> dims{{0, 0, 0}}; ///< voxels along file i, j, k (each >= 1)
    double A[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}; ///< world (RAS, mm) = A * ijk + t
    double t[3] = {0, 0, 0};   ///< world position of file voxel (0,0,0), mm
    double slope = 1.0;        ///< value = stored * slope + inter (1 when the reader applied it already)
    double inter = 0.0;
};

/// Build the grid (name options.gridName, class fog volume, background = the minimum value, voxels equal
/// to it inactive) and fill in the info fields that come from the voxels and the matrix (dims, dataType,
/// voxelSize, origin, axisOfFile, flipped, oblique, minValue, maxValue, activeVoxels). `path` names the
/// file in messages. Throws InputError for empty or implausible dimensions, an unknown type, a singular
/// or non-finite matrix, or NaN/infinite values.
ScanVolume build_scan_grid(const RawScan& raw, ScanInfo info, const std::string& path,
                           const ScanReadOptions& options);

} // namespace vdb_isofit
