#pragma once
/// @file scan_io.h
/// Readers for the two scan formats the benchmark's real data comes in, turning a dense scan into a
/// sparse OpenVDB FloatGrid with the scan's voxel size and origin:
/// - NIfTI-1 / NIfTI-2 (`.nii`, `.nii.gz`, `.hdr/.img`), read with Debian's libnifti2 (nifti2_io.h), which
///   handles both versions, gzip and byte swapping;
/// - INR (INRIMAGE-4, the format of CGAL's sample images; `.inr`, `.inr.gz`), whose header is plain text
///   padded to a multiple of 256 bytes, parsed here by hand (zlib reads plain and gzip files alike).
///
/// The grid keeps the values of the scan (NIfTI: after scl_slope/scl_inter) as floats, in a density
/// ("fog") convention: material has values above the iso-value. The grid's background is the scan's
/// minimum value, and voxels equal to it are inactive, so a skull-stripped MRI or a CT with clean air
/// becomes sparse, and everything outside the scan's box reads as the lowest value (outside).
///
/// Transform: a ScaleTranslateMap, world = voxelSize * ijk + origin, with the voxel centre at integer
/// ijk; voxel sizes may differ per axis (anisotropic voxels are kept; vdb_isofit resamples at input).
/// NIfTI: the sform when sform_code > 0, else the qform when qform_code > 0, else pixdim with origin 0.
/// Axis flips and permutations in that matrix (e.g. radiological LAS storage) are undone by reordering
/// the voxels, so that world positions are exactly the file's; an oblique (rotated) matrix is an
/// InputError. INR: VX/VY/VZ are the voxel sizes and TX/TY/TZ (when present) the origin.
///
/// Cost: O(voxels of the scan), one pass to convert and one parallel dense-to-sparse copy; peak memory
/// about the raw data plus one float per voxel plus the sparse grid.

#include <openvdb/openvdb.h>

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace vdb_isofit {

/// What the reader found in the file, for reports and tests.
struct ScanInfo
{
    std::string format;                 ///< "nifti1", "nifti2", "analyze" or "inr"
    std::array<int64_t, 3> dims{{0, 0, 0}}; ///< voxels along the file's i, j, k axes
    openvdb::Vec3d voxelSize{1.0};      ///< world units (mm for both formats) along the grid's x, y, z, > 0
    openvdb::Vec3d origin{0.0};         ///< world position of the centre of the grid's voxel (0,0,0)
    std::string dataType;               ///< element type in the file: uint8, int8, uint16, int16, uint32,
                                        ///< int32, uint64, int64, float32, float64
    bool bigEndian = false;             ///< byte order of the voxel data in the file
    double scaleSlope = 1.0;            ///< NIfTI scl_slope applied to the stored values (1 for INR)
    double scaleIntercept = 0.0;        ///< NIfTI scl_inter applied to the stored values (0 for INR)
    std::string transformSource;        ///< "sform", "qform", "pixdim" (NIfTI) or "header" (INR)
    std::array<int, 3> axisOfFile{{0, 1, 2}}; ///< grid axis x,y,z comes from the file axis axisOfFile[]
    std::array<bool, 3> flipped{{false, false, false}}; ///< grid axis x,y,z runs against its file axis
    double minValue = 0.0;              ///< smallest voxel value (also the grid's background)
    double maxValue = 0.0;              ///< largest voxel value
    size_t activeVoxels = 0;            ///< voxels whose value differs from the minimum
    std::vector<std::string> notes;     ///< things the caller may want to print (e.g. "4D: first volume")
};

/// A scan read into a sparse grid.
struct ScanVolume
{
    openvdb::FloatGrid::Ptr grid; ///< values of the scan; name "density", class GRID_FOG_VOLUME
    ScanInfo info;
};

/// Options of the scan readers.
struct ScanReadOptions
{
    std::string gridName = "density"; ///< name given to the grid (Blender renders a grid named density)
    bool allowOblique = false;        ///< true: drop the rotation of an oblique NIfTI matrix, keep pixdim
                                      ///< voxel sizes and the matrix's offset (world positions then differ)
};

/// Which reader a path needs, from its name: ".nii", ".nii.gz", ".hdr", ".img" -> "nifti";
/// ".inr", ".inr.gz" -> "inr"; anything else -> "" (then read_scan() sniffs the file's first bytes).
std::string scan_format_of(const std::string& path);

/// Read a NIfTI-1 or NIfTI-2 file (also gzip-compressed, also .hdr/.img pairs).
/// Throws InputError (one line: problem and fix) for a missing or unreadable file, a file that is not
/// NIfTI, truncated data, an unsupported data type (RGB, complex), an empty volume, or an oblique matrix.
ScanVolume read_nifti(const std::string& path, const ScanReadOptions& options = {});

/// Read an INRIMAGE-4 file (also gzip-compressed). Throws InputError for a missing file, a header that is
/// not INR or lacks XDIM/YDIM/ZDIM, VDIM > 1, an unknown TYPE/PIXSIZE/CPU, or truncated data.
ScanVolume read_inr(const std::string& path, const ScanReadOptions& options = {});

/// Read either format, chosen by scan_format_of() or, when the name says nothing, by the file's magic.
ScanVolume read_scan(const std::string& path, const ScanReadOptions& options = {});

} // namespace vdb_isofit
