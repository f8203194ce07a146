#pragma once
/// @file scan_fixtures.h
/// One small CT-like test scan and writers for it in every format vdb_isofit reads, each with a well-kept
/// library's own writer: ITK (NRRD, MetaImage, MINC), GDCM through itk::GDCMImageIO (a DICOM series, one
/// multi-frame DICOM file), libnifti2 (NIfTI-1, Analyze 7.5), INR by hand (nothing on Debian writes it).
/// Used by the library round trips (test_scan_formats.cpp) and the CLI's cross-format runs
/// (test_cli_formats.cpp).
///
/// The scan's physical values are a function of the world position (RAS, mm), so two layouts that sample
/// the same lattice points (e.g. one with a flipped axis, `flipped()`) hold the same physical volume.

#include <openvdb/openvdb.h>

#include <filesystem>
#include <string>
#include <vector>

namespace vdb_isofit {
struct ScanVolume;
}

namespace vdb_isofit::test {

/// A CT-like int16 scan: a ball of "bone" (1200 - 30 d, d < 7 mm from the lattice's centre) in "air"
/// (a ramp 300 + 4x + y + 0.5z mm from the centre, 230..370), physical values even integers. File voxel
/// (i, j, k) lies at LPS originLps + dir * diag(spacing) * (i, j, k); DICOM and NIfTI store S with
/// value = slope * S + intercept.
struct Scan
{
    int n[3] = {24, 20, 16};
    double spacing[3] = {1.0, 1.25, 1.5};   ///< mm along i, j, k
    double originLps[3] = {-10.0, 20.0, 5.0};
    /// LPS direction cosines, columns = file axes i, j, k. Default: RAS-aligned (x and y negated in LPS),
    /// so that INR (no orientation) can hold the same scan.
    double dir[3][3] = {{-1, 0, 0}, {0, -1, 0}, {0, 0, 1}};
    double slope = 1.0, intercept = 0.0;

    /// World position (RAS, mm) of file voxel (i, j, k).
    openvdb::Vec3d world(double i, double j, double k) const;
    /// Centre of the lattice (RAS): the same for every layout of the same lattice points.
    openvdb::Vec3d centre() const { return world((n[0] - 1) / 2.0, (n[1] - 1) / 2.0, (n[2] - 1) / 2.0); }
    /// Physical value at file voxel (i, j, k) (an even integer).
    double value(int i, int j, int k) const;
    /// Stored value: (value - intercept) / slope, exact.
    short stored(int i, int j, int k) const;
};

/// The same lattice points (so the same physical volume), with file axis `axis` running the other way.
Scan flipped(const Scan& s, int axis);

/// `name` as a fresh folder in this test case's own temporary directory (helpers.h temp_dir()).
std::filesystem::path tmp_dir(const std::string& name);

/// NRRD (itk::NrrdImageIO), MetaImage (itk::MetaImageIO) or MINC-2 (itk::MINCImageIO) by ITK's writer,
/// picked by `format` ("nrrd", "metaimage", "minc"); int16 stored values with the scan's geometry.
std::string write_itk(const Scan& s, const std::filesystem::path& path, const std::string& format);

/// NIfTI-1 (single file, or a .hdr/.img pair when `path` ends in .hdr) through libnifti2's writer: int16,
/// the scan's matrix as sform (RAS), scl_slope/scl_inter = slope/intercept.
std::string write_nifti(const Scan& s, const std::filesystem::path& path);
/// Analyze 7.5 (.hdr/.img) through libnifti2's writer: int16, voxel sizes only (Analyze has no origin
/// and no orientation, so the reader places it at pixdim * ijk; `s` must be RAS-aligned).
std::string write_analyze(const Scan& s, const std::filesystem::path& path);

/// A DICOM series, one file per slice, written by GDCM (through itk::GDCMImageIO) with the slice's
/// position and orientation and the rescale tags. `order` maps file number -> slice k (a shuffle), `skip`
/// leaves out slice k (a missing slice), `uid` the series. Returns the folder.
std::string write_dicom_series(const Scan& s, const std::filesystem::path& dir, const std::vector<int>& order,
                               int skip = -1, const std::string& uid = "1.2.826.0.1.3680043.2.1125.1.1",
                               const std::string& description = "test CT");
/// The whole scan as one multi-frame DICOM file, written by GDCM (through itk::GDCMImageIO).
std::string write_dicom_file(const Scan& s, const std::filesystem::path& path);

/// Two series in one folder: `s` as series 1.2.3.4.1 "head" (n[2] files) and its first 4 slices moved
/// 100 mm along x as series 1.2.3.4.2 "neck" (4 files).
void write_mixed_series(const Scan& s, const std::filesystem::path& dir);
/// A non-scalar image: 4x4x4 RGB MetaImage (itk::MetaImageIO).
void write_rgb_mha(const std::filesystem::path& path);
/// 2D data: a 6x6 float MetaImage (itk::MetaImageIO).
void write_2d_mha(const std::filesystem::path& path);

/// INR by hand (the header text the INR parser reads; CGAL writes the same): float32, RAS-aligned only.
std::string write_inr(const Scan& s, const std::filesystem::path& path);

/// 0, 1, ..., n-1.
std::vector<int> identity_order(int n);

/// Every file voxel's value at its world position in `vol` (Catch CHECKs: all equal, positions on voxel
/// centres within 1e-4 voxels).
void check_world_values(const ScanVolume& vol, const Scan& s);

/// Largest distance from a point of `a` to the nearest point of `b` (both ways), brute force.
double hausdorff(const std::vector<openvdb::Vec3d>& a, const std::vector<openvdb::Vec3d>& b);

} // namespace vdb_isofit::test
