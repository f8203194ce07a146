#pragma once
/// @file scan_io.h
/// Scan input: one entry point, read_scan(), turns a medical scan (a file, or a folder holding a DICOM
/// series) into a sparse OpenVDB FloatGrid in one world frame.
///
/// Readers (a folder: DICOM; INR by its magic; NIfTI by its name, as libnifti needs; the rest by content):
/// - ITK 5.2 (Debian libinsighttoolkit5-dev) for NRRD (`.nrrd`, `.nhdr`, 3D Slicer's format), MetaImage
///   (`.mha`, `.mhd`, ITK's own), MINC-2 (`.mnc`), and DICOM: a single file, or a folder of slices through
///   GDCM's series reader (itk::GDCMSeriesFileNames orders the slices by their position along the slice
///   normal, GDCMImageIO applies the rescale slope and intercept and reads the direction cosines).
/// - NIfTI-1/-2 and Analyze 7.5 (`.nii`, `.nii.gz`, `.hdr/.img`) with Debian's libnifti2 (nifti2_io.h), not
///   with ITK's NiftiImageIO (which is built on the same library), because ITK 5.2 measurably does worse
///   on NIfTI here: it refuses a flipped and permuted sform without a qform ("ITK only supports
///   orthonormal direction cosines"), reads a .nii cut short by 10 bytes without an error, places a
///   pixdim-only file elsewhere, and hides the file's byte order and the stored type behind its rescale
///   (tests/test_scan_io.cpp, run against ITK's reader on 2026-12-16: 5 of its 6 NIfTI cases failed).
/// - INRIMAGE-4 (`.inr`, `.inr.gz`, the format of CGAL's sample images), parsed here by hand: ITK 5.2 has
///   no INR reader (no InrImageIO among its IO modules; CGAL's own ImageIO is the only C++ reader), so
///   this one stays. Its header is plain text padded to a multiple of 256 bytes; zlib reads plain and
///   gzip files alike.
///
/// World frame: RAS in millimetres (NIfTI's and 3D Slicer's): +x towards the patient's Right, +y
/// Anterior, +z Superior. ITK and DICOM work in LPS (+x Left, +y Posterior): their positions and axes are
/// turned into RAS by negating x and y; NIfTI's sform/qform are RAS already. INR has no orientation: its axes are taken as x, y, z as they are.
///
/// The grid keeps the values of the scan (after NIfTI scl_slope/scl_inter or DICOM rescale slope/intercept)
/// as floats, in a density ("fog") convention: material has values above the iso-value. The grid's
/// background is the scan's minimum value, and voxels equal to it are inactive, so a skull-stripped MRI or
/// a CT with clean air becomes sparse, and everything outside the scan's box reads as the lowest value.
/// The grid carries string metadata "world_frame" = kScanWorldFrame.
///
/// Transform (scan_grid.h): axis-aligned scans (also flipped or permuted axes) get a ScaleTranslateMap,
/// world = voxelSize * ijk + origin, voxel centres at integer ijk, positive voxel sizes (voxels reordered);
/// oblique scans keep their rotation in an AffineMap. Either way world positions are exactly the file's.
/// Anisotropic voxels are kept (vdb_isofit fits them in index space).
///
/// Cost: O(voxels of the scan): the reader's own pass, one conversion pass and one parallel dense-to-sparse
/// copy; peak memory about the raw data plus one float per voxel plus the sparse grid.

#include <openvdb/openvdb.h>

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace vdb_isofit {

/// The world frame of every grid read_scan() returns (also its "world_frame" metadata and the mesh
/// files' comment): RAS, mm.
inline constexpr const char* kScanWorldFrame = "RAS";

/// What the reader found, for reports and tests.
struct ScanInfo
{
    std::string format;                 ///< "nifti1", "nifti2", "analyze", "nrrd", "metaimage", "minc",
                                        ///< "dicom" (one file), "dicom-series" (a folder) or "inr"
    std::array<int64_t, 3> dims{{0, 0, 0}}; ///< voxels along the file's i, j, k axes
    openvdb::Vec3d voxelSize{1.0};      ///< mm along the grid's x, y, z (oblique: along the file axes), > 0
    openvdb::Vec3d origin{0.0};         ///< world position (RAS, mm) of the centre of the grid's voxel (0,0,0)
    std::string dataType;               ///< element type in the file: uint8, int8, uint16, int16, uint32,
                                        ///< int32, uint64, int64, float32, float64
    bool bigEndian = false;             ///< byte order of the voxel data in the file
    double scaleSlope = 1.0;            ///< slope applied to the stored values (NIfTI scl_slope, DICOM rescale)
    double scaleIntercept = 0.0;        ///< intercept applied to the stored values
    std::string transformSource;        ///< where the matrix came from: "sform", "qform", "pixdim" (NIfTI),
                                        ///< "header" (INR, NRRD, MetaImage, MINC), "slices" (DICOM series)
    std::array<int, 3> axisOfFile{{0, 1, 2}}; ///< grid axis x,y,z comes from the file axis axisOfFile[]
    std::array<bool, 3> flipped{{false, false, false}}; ///< grid axis x,y,z runs against its file axis
    bool oblique = false;               ///< the matrix is rotated/sheared: the grid has an AffineMap
    std::string seriesUid;              ///< DICOM series read (empty otherwise)
    size_t slices = 0;                  ///< DICOM files read (0 otherwise)
    double minValue = 0.0;              ///< smallest voxel value (also the grid's background)
    double maxValue = 0.0;              ///< largest voxel value
    size_t activeVoxels = 0;            ///< voxels whose value differs from the minimum
    std::vector<std::string> notes;     ///< things the caller may want to print (e.g. "4D: first volume")
};

/// A scan read into a sparse grid.
struct ScanVolume
{
    openvdb::FloatGrid::Ptr grid; ///< values of the scan; name options.gridName, class GRID_FOG_VOLUME
    ScanInfo info;
};

/// Options of the scan readers.
struct ScanReadOptions
{
    std::string gridName = "density"; ///< name given to the grid (Blender renders a grid named density)
    std::string series;               ///< DICOM folder with several series: the series UID to read (as
                                      ///< listed by the error or list_dicom_series()); empty = the only one
};

/// One DICOM series found in a folder.
struct DicomSeries
{
    std::string uid;          ///< the identifier to pass as ScanReadOptions::series (--series)
    std::string description;  ///< SeriesDescription (0008,103e), may be empty
    std::string modality;     ///< Modality (0008,0060), may be empty
    size_t files = 0;         ///< slice files of the series in the folder
};

/// true when `path` names a file vdb_isofit reads as a scan instead of a .vdb: a directory, or a name
/// ending in a scan extension (.nii, .nii.gz, .hdr, .img, .nrrd, .nhdr, .mha, .mhd, .mnc, .dcm, .inr,
/// .inr.gz), or a file whose first bytes are not OpenVDB's magic but one of the formats read here.
bool is_scan_path(const std::string& path);

/// Read a scan: a directory is read as a DICOM series, an INR file by the INR parser, anything else by
/// ITK (which picks its reader by content). The one entry point for every format (and the fuzz target).
/// Throws InputError (one line: what is wrong and how to fix it) for a missing or unreadable path, a file
/// no reader recognises, a non-scalar (RGB, vector, complex) image, 2D data (one slice), truncated data,
/// NaN values, a folder without DICOM files or with several series (the message lists them and says
/// --series UID), a series with a missing slice, duplicated or unevenly spaced slices, a truncated slice.
/// Prints nothing: what ITK, GDCM, MetaIO and libminc would print while reading is caught (scan_itk.cpp),
/// and a message that means cut-short data becomes the InputError. Thread-safe: ITK reads run one at a
/// time (during a MINC read file descriptor 2 points to a temporary file, since libminc writes to it
/// directly).
ScanVolume read_scan(const std::string& path, const ScanReadOptions& options = {});

/// The DICOM series in a folder (GDCM's grouping by series UID and image geometry), sorted by UID.
/// Throws InputError when `dir` is not a readable directory.
std::vector<DicomSeries> list_dicom_series(const std::string& dir);

/// Read an INRIMAGE-4 file (also gzip-compressed). Throws InputError for a missing file, a header that is
/// not INR or lacks XDIM/YDIM/ZDIM, VDIM > 1, an unknown TYPE/PIXSIZE/CPU, or truncated data. INR has no
/// orientation: its axes are taken as the world's x, y, z, RX/RY/RZ (a rotation) are refused.
ScanVolume read_inr(const std::string& path, const ScanReadOptions& options = {});

/// Read a file with ITK (NRRD, MetaImage, MINC, single-file DICOM: the first ITK reader that recognises
/// the content).
ScanVolume read_itk_file(const std::string& path, const ScanReadOptions& options = {});

/// Read a NIfTI-1 or NIfTI-2 file (also gzip-compressed, also .hdr/.img pairs and Analyze 7.5) with
/// libnifti: the sform when sform_code > 0, else the qform when qform_code > 0, else pixdim with origin 0
/// (all RAS). Throws InputError for a missing or unreadable file, a file that is not NIfTI, truncated
/// data, an unsupported data type (RGB, complex), an empty volume.
ScanVolume read_nifti(const std::string& path, const ScanReadOptions& options = {});

/// Read a folder's DICOM series with GDCM (see read_scan()).
ScanVolume read_dicom_series(const std::string& dir, const ScanReadOptions& options = {});

} // namespace vdb_isofit
