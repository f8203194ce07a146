// One volume written in every format vdb_isofit reads, with ITK's and GDCM's own writers (NIfTI with
// libnifti2's writer, INR by hand: ITK has no INR writer), must give the same grid values at the same world positions (RAS, scan_io.h) and
// the same marching-cubes mesh within a voxel; DICOM series round trips (shuffled files, flipped stacking
// axis, rescale slope/intercept, oblique orientation); and every bad input is one clear line.
#include "helpers.h"
#include "vdb_isofit/errors.h"
#include "vdb_isofit/iso_value.h"
#include "vdb_isofit/scan_io.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>
#include <nifti2_io.h>

#include <itkGDCMImageIO.h>
#include <itkImage.h>
#include <itkImageFileWriter.h>
#include <itkMetaDataObject.h>
#include <itkMetaImageIO.h>
#include <itkNrrdImageIO.h>
#include <itkRGBPixel.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <string>
#include <vector>

using namespace vdb_isofit;
namespace fs = std::filesystem;

namespace {

fs::path tmp_dir(const std::string& name)
{
    fs::path dir = fs::path(vdb_isofit::test::temp_dir()) / name; // this test case's own folder (helpers.h)
    fs::remove_all(dir);
    fs::create_directories(dir);
    return dir;
}

using ImageS3 = itk::Image<short, 3>;

/// The test scan: a CT-like int16 volume, stored value S (DICOM stores S and slope/intercept; the
/// physical value is slope * S + intercept), a ball of "bone" in "air", with a ramp so that every voxel
/// position is told apart by its value.
struct Scan
{
    int n[3] = {24, 20, 16};
    double spacing[3] = {1.0, 1.25, 1.5};   // mm along i, j, k
    double originLps[3] = {-10.0, 20.0, 5.0};
    // LPS direction cosines, columns = file axes i, j, k. Default: RAS-aligned (x and y negated in LPS),
    // so that INR (no orientation) can hold the same scan.
    double dir[3][3] = {{-1, 0, 0}, {0, -1, 0}, {0, 0, 1}};
    double slope = 1.0, intercept = 0.0;

    short stored(int i, int j, int k) const
    {
        const double c[3] = {n[0] / 2.0, n[1] / 2.0, n[2] / 2.0};
        const double d = std::sqrt(std::pow((i - c[0]) * spacing[0], 2) + std::pow((j - c[1]) * spacing[1], 2) +
                                   std::pow((k - c[2]) * spacing[2], 2));
        const double v = d < 7.0 ? 1200.0 - 30.0 * d : 10.0 + 2.0 * i + 0.5 * j + 0.25 * k;
        return short(std::lround(v));
    }
    double value(int i, int j, int k) const { return slope * stored(i, j, k) + intercept; }
    /// World position (RAS) of file voxel (i, j, k).
    openvdb::Vec3d world(int i, int j, int k) const
    {
        const double ijk[3] = {double(i), double(j), double(k)};
        openvdb::Vec3d lps;
        for (int r = 0; r < 3; ++r) {
            lps[r] = originLps[r];
            for (int c = 0; c < 3; ++c) lps[r] += dir[r][c] * spacing[c] * ijk[c];
        }
        return openvdb::Vec3d(-lps[0], -lps[1], lps[2]);
    }
    ImageS3::Pointer image() const
    {
        auto img = ImageS3::New();
        ImageS3::SizeType size;
        for (int a = 0; a < 3; ++a) size[a] = n[a];
        img->SetRegions(ImageS3::RegionType(size));
        img->Allocate();
        ImageS3::SpacingType sp;
        ImageS3::PointType o;
        ImageS3::DirectionType d;
        for (int a = 0; a < 3; ++a) {
            sp[a] = spacing[a];
            o[a] = originLps[a];
            for (int b = 0; b < 3; ++b) d[a][b] = dir[a][b];
        }
        img->SetSpacing(sp);
        img->SetOrigin(o);
        img->SetDirection(d);
        for (int k = 0; k < n[2]; ++k)
            for (int j = 0; j < n[1]; ++j)
                for (int i = 0; i < n[0]; ++i) img->SetPixel({{i, j, k}}, stored(i, j, k));
        return img;
    }
};

template<typename IO>
std::string write_itk(const Scan& s, const fs::path& path)
{
    auto writer = itk::ImageFileWriter<ImageS3>::New();
    writer->SetImageIO(IO::New());
    writer->SetFileName(path.string());
    writer->SetInput(s.image());
    writer->Update();
    return path.string();
}

/// NIfTI-1 through libnifti2's writer: int16, the scan's matrix as sform (RAS: LPS with x, y negated).
std::string write_nifti(const Scan& s, const fs::path& path)
{
    const int64_t dims[8] = {3, s.n[0], s.n[1], s.n[2], 1, 1, 1, 1};
    nifti_image* nim = nifti_make_new_nim(dims, DT_INT16, 1);
    REQUIRE(nim != nullptr);
    const double f[3] = {-1, -1, 1};
    for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) nim->sto_xyz.m[r][c] = (r == 3) ? (c == 3 ? 1.0 : 0.0) : 0.0;
    for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) nim->sto_xyz.m[r][c] = f[r] * s.dir[r][c] * s.spacing[c];
        nim->sto_xyz.m[r][3] = f[r] * s.originLps[r];
    }
    nim->sform_code = NIFTI_XFORM_SCANNER_ANAT;
    nim->qform_code = 0;
    for (int a = 0; a < 3; ++a) nim->pixdim[a + 1] = s.spacing[a];
    nim->dx = s.spacing[0]; nim->dy = s.spacing[1]; nim->dz = s.spacing[2];
    nim->xyz_units = NIFTI_UNITS_MM;
    auto* data = static_cast<int16_t*>(nim->data);
    for (int k = 0; k < s.n[2]; ++k)
        for (int j = 0; j < s.n[1]; ++j)
            for (int i = 0; i < s.n[0]; ++i) data[(size_t(k) * s.n[1] + j) * s.n[0] + i] = s.stored(i, j, k);
    const std::string name = path.string();
    REQUIRE(nifti_set_filenames(nim, name.c_str(), 0, 1) == 0);
    nifti_image_write(nim);
    nifti_image_free(nim);
    return name;
}

/// A DICOM series, one file per slice, written by GDCM (through itk::GDCMImageIO) with the slice's
/// position and orientation and the rescale tags. `order` maps file number -> slice k (a shuffle), and
/// `skip` leaves out slice k (a missing slice), `uid` the series.
std::string write_dicom_series(const Scan& s, const fs::path& dir, const std::vector<int>& order, int skip = -1,
                               const std::string& uid = "1.2.826.0.1.3680043.2.1125.1.1",
                               const std::string& description = "test CT")
{
    fs::create_directories(dir);
    const ImageS3::Pointer full = s.image();
    for (size_t f = 0; f < order.size(); ++f) {
        const int k = order[f];
        if (k == skip) continue;
        auto slice = ImageS3::New();
        ImageS3::SizeType size;
        size[0] = s.n[0];
        size[1] = s.n[1];
        size[2] = 1;
        slice->SetRegions(ImageS3::RegionType(size));
        slice->Allocate();
        slice->SetSpacing(full->GetSpacing());
        slice->SetDirection(full->GetDirection());
        ImageS3::PointType o;
        for (int r = 0; r < 3; ++r) o[r] = s.originLps[r] + s.dir[r][2] * s.spacing[2] * k;
        slice->SetOrigin(o);
        for (int j = 0; j < s.n[1]; ++j)
            // GDCMImageIO takes the image as rescaled values and stores (value - intercept) / slope.
            for (int i = 0; i < s.n[0]; ++i) slice->SetPixel({{i, j, 0}}, short(std::lround(s.value(i, j, k))));
        auto io = itk::GDCMImageIO::New();
        io->KeepOriginalUIDOn();
        // The writer hands the image's dictionary to the IO, so the tags go on the slice image.
        itk::MetaDataDictionary& d = slice->GetMetaDataDictionary();
        itk::EncapsulateMetaData<std::string>(d, "0008|0060", "CT");
        itk::EncapsulateMetaData<std::string>(d, "0008|103e", description);
        itk::EncapsulateMetaData<std::string>(d, "0020|000d", "1.2.826.0.1.3680043.2.1125.1");
        itk::EncapsulateMetaData<std::string>(d, "0020|000e", uid);
        itk::EncapsulateMetaData<std::string>(d, "0008|0018", uid + "." + std::to_string(k + 1));
        itk::EncapsulateMetaData<std::string>(d, "0020|0013", std::to_string(k + 1));
        itk::EncapsulateMetaData<std::string>(d, "0028|1053", std::to_string(s.slope));
        itk::EncapsulateMetaData<std::string>(d, "0028|1052", std::to_string(s.intercept));
        auto writer = itk::ImageFileWriter<ImageS3>::New();
        writer->SetImageIO(io);
        writer->SetFileName((dir / ("IM" + std::to_string(1000 + f) + ".dcm")).string());
        writer->SetInput(slice);
        writer->Update();
    }
    return dir.string();
}

std::vector<int> identity_order(int n)
{
    std::vector<int> o(size_t(n), 0);
    for (int k = 0; k < n; ++k) o[size_t(k)] = k;
    return o;
}

/// INR by hand (the header text the INR parser reads; CGAL writes the same): float32, RAS-aligned only.
std::string write_inr(const Scan& s, const fs::path& path)
{
    const openvdb::Vec3d o = s.world(0, 0, 0);
    std::string head = "#INRIMAGE-4#{\nXDIM=" + std::to_string(s.n[0]) + "\nYDIM=" + std::to_string(s.n[1]) +
                       "\nZDIM=" + std::to_string(s.n[2]) + "\nVDIM=1\nTYPE=float\nPIXSIZE=32 bits\nCPU=decm\nVX=" +
                       std::to_string(s.spacing[0]) + "\nVY=" + std::to_string(s.spacing[1]) + "\nVZ=" +
                       std::to_string(s.spacing[2]) + "\nTX=" + std::to_string(o[0]) + "\nTY=" + std::to_string(o[1]) +
                       "\nTZ=" + std::to_string(o[2]) + "\n";
    while ((head.size() + 4) % 256 != 0) head += "\n";
    head += "##}\n";
    std::ofstream out(path, std::ios::binary);
    out.write(head.data(), std::streamsize(head.size()));
    for (int k = 0; k < s.n[2]; ++k)
        for (int j = 0; j < s.n[1]; ++j)
            for (int i = 0; i < s.n[0]; ++i) {
                const float v = float(s.value(i, j, k));
                out.write(reinterpret_cast<const char*>(&v), 4);
            }
    return path.string();
}

/// Every file voxel's value at its world position.
void check_world_values(const ScanVolume& vol, const Scan& s)
{
    auto acc = vol.grid->getConstAccessor();
    double worst = 0.0;
    size_t wrong = 0;
    for (int k = 0; k < s.n[2]; ++k)
        for (int j = 0; j < s.n[1]; ++j)
            for (int i = 0; i < s.n[0]; ++i) {
                const openvdb::Vec3d ijk = vol.grid->transform().worldToIndex(s.world(i, j, k));
                const openvdb::Coord c(openvdb::Coord::round(ijk));
                worst = std::max(worst, (ijk - c.asVec3d()).length());
                if (std::abs(acc.getValue(c) - s.value(i, j, k)) > 1e-3 * (1.0 + std::abs(s.value(i, j, k)))) {
                    if (wrong == 0) UNSCOPED_INFO("first wrong voxel " << i << " " << j << " " << k << ": grid " << acc.getValue(c) << " at " << c << ", expected " << s.value(i, j, k));
                    ++wrong;
                }
            }
    CHECK(wrong == 0);
    CHECK(worst < 1e-4);
}

/// Marching cubes of the volume at `iso`, in the input's world (what extract() writes).
std::vector<openvdb::Vec3d> mc_points(const std::string& path, double iso)
{
    VolumeOptions vo;
    vo.iso = iso;
    const Volume v = read_volume(path, vo);
    const IsoPolygons p = marching_cubes(*v.phi);
    std::vector<openvdb::Vec3d> out;
    for (const auto& q : p.points) out.push_back(v.to_input_world(openvdb::Vec3d(q)));
    return out;
}

/// Largest distance from a point of `a` to the nearest point of `b` (both ways), brute force.
double hausdorff(const std::vector<openvdb::Vec3d>& a, const std::vector<openvdb::Vec3d>& b)
{
    auto one = [](const std::vector<openvdb::Vec3d>& x, const std::vector<openvdb::Vec3d>& y) {
        double worst = 0.0;
        for (const auto& p : x) {
            double best = 1e300;
            for (const auto& q : y) best = std::min(best, (p - q).lengthSqr());
            worst = std::max(worst, best);
        }
        return std::sqrt(worst);
    };
    return std::max(one(a, b), one(b, a));
}

std::string error_of(const std::function<void()>& f)
{
    try {
        f();
    } catch (const InputError& e) {
        return e.what();
    }
    return "";
}

} // namespace

TEST_CASE("one scan in every format: same values at the same RAS positions, same mesh", "[scan_formats]")
{
    openvdb::initialize();
    Scan s;
    const fs::path dir = tmp_dir("every_format");
    struct Entry { std::string name, path, format; };
    std::vector<Entry> files = {
        {"NIfTI", write_nifti(s, dir / "scan.nii.gz"), "nifti1"},
        {"NRRD", write_itk<itk::NrrdImageIO>(s, dir / "scan.nrrd"), "nrrd"},
        {"MetaImage", write_itk<itk::MetaImageIO>(s, dir / "scan.mha"), "metaimage"},
        {"DICOM series", write_dicom_series(s, dir / "dicom", identity_order(s.n[2])), "dicom-series"},
        {"INR", write_inr(s, dir / "scan.inr"), "inr"},
    };
    const double iso = 600.0;
    std::vector<openvdb::Vec3d> reference;
    for (const auto& f : files) {
        INFO(f.name);
        const ScanVolume vol = read_scan(f.path);
        CHECK(vol.info.format == f.format);
        CHECK(vol.info.dims == std::array<int64_t, 3>{{24, 20, 16}});
        CHECK_FALSE(vol.info.oblique);
        CHECK(vol.grid->getMetadata<openvdb::StringMetadata>("world_frame")->value() == "RAS");
        check_world_values(vol, s);
        const auto pts = mc_points(f.path, iso);
        REQUIRE(pts.size() > 100);
        if (reference.empty()) reference = pts;
        CHECK(pts.size() == reference.size());
        CHECK(hausdorff(pts, reference) < 1e-3);  // far within a voxel (1 mm): the same grid
    }
}

TEST_CASE("DICOM series round trips: shuffled files, flipped stacking axis, rescale, oblique", "[scan_formats]")
{
    openvdb::initialize();
    Scan s;
    s.slope = 2.0;
    s.intercept = -1024.0;
    // Slices stacked against the normal (a flipped axis: k runs towards the feet) and y flipped in-plane.
    s.dir[1][1] = 1.0;
    s.dir[2][2] = -1.0;
    std::vector<int> order = identity_order(s.n[2]);
    std::mt19937 rng(7);
    std::shuffle(order.begin(), order.end(), rng);
    const fs::path dir = tmp_dir("dicom_shuffled");
    write_dicom_series(s, dir, order);
    const ScanVolume vol = read_scan(dir.string());
    CHECK(vol.info.format == "dicom-series");
    CHECK(vol.info.slices == size_t(s.n[2]));
    CHECK(vol.info.scaleSlope == Approx(2.0));
    CHECK(vol.info.scaleIntercept == Approx(-1024.0));
    CHECK_FALSE(vol.info.oblique);
    check_world_values(vol, s);
    CHECK(vol.info.minValue == Approx(2.0 * 10 - 1024.0));

    // Oblique: rotated 20 degrees about the LPS z axis; the rotation stays in the grid's AffineMap.
    Scan r;
    const double c = std::cos(0.35), sn = std::sin(0.35);
    const double rot[3][3] = {{c, -sn, 0}, {sn, c, 0}, {0, 0, 1}};
    std::memcpy(r.dir, rot, sizeof rot);
    const fs::path odir = tmp_dir("dicom_oblique");
    write_dicom_series(r, odir, identity_order(r.n[2]));
    const ScanVolume ob = read_scan(odir.string());
    CHECK(ob.info.oblique);
    CHECK(ob.grid->transform().mapType() == openvdb::math::AffineMap::mapType());
    check_world_values(ob, r);
    // The same oblique scan as NIfTI (its sform): same world positions and same mesh.
    const std::string nii = write_nifti(r, odir.parent_path() / "oblique.nii.gz");
    const ScanVolume obn = read_scan(nii);
    CHECK(obn.info.oblique);
    check_world_values(obn, r);
    CHECK(hausdorff(mc_points(odir.string(), 600.0), mc_points(nii, 600.0)) < 1e-3);
}

TEST_CASE("bad scans: one clear line each, no volume", "[scan_formats]")
{
    openvdb::initialize();
    Scan s;
    s.n[0] = 8; s.n[1] = 8; s.n[2] = 6;
    // A missing slice.
    const fs::path gap = tmp_dir("missing_slice");
    write_dicom_series(s, gap, identity_order(s.n[2]), /*skip=*/3);
    std::string msg = error_of([&] { read_scan(gap.string()); });
    INFO(msg);
    CHECK(msg.find("missing a slice") != std::string::npos);
    CHECK(msg.find('\n') == std::string::npos);

    // Mixed series in one folder: listed with UIDs, descriptions and counts, and a way to pick one.
    const fs::path mixed = tmp_dir("mixed_series");
    write_dicom_series(s, mixed, identity_order(s.n[2]), -1, "1.2.3.4.1", "head");
    Scan t = s;
    t.n[2] = 4;
    t.originLps[0] = 100.0;
    std::vector<int> four = identity_order(4);
    // different file names: offset the file numbers by writing into a sub-step then moving
    const fs::path tmpd = tmp_dir("mixed_series_second");
    write_dicom_series(t, tmpd, four, -1, "1.2.3.4.2", "neck");
    for (const auto& e : fs::directory_iterator(tmpd)) fs::rename(e.path(), mixed / ("B" + e.path().filename().string()));
    msg = error_of([&] { read_scan(mixed.string()); });
    CHECK(msg.find("2 DICOM series") != std::string::npos);
    CHECK(msg.find("head") != std::string::npos);
    CHECK(msg.find("neck") != std::string::npos);
    CHECK(msg.find("--series") != std::string::npos);
    CHECK(msg.find('\n') == std::string::npos);
    const auto listed = list_dicom_series(mixed.string());
    REQUIRE(listed.size() == 2);
    size_t six = 0, fourFiles = 0;
    for (const auto& l : listed) (l.files == 6 ? six : fourFiles) += (l.files == 6 || l.files == 4) ? 1 : 0;
    CHECK(six == 1);
    CHECK(fourFiles == 1);
    // Picking one reads it.
    for (const auto& l : listed) {
        ScanReadOptions o;
        o.series = l.uid;
        CHECK(read_scan(mixed.string(), o).info.slices == l.files);
    }
    ScanReadOptions wrong;
    wrong.series = "no.such.uid";
    CHECK(error_of([&] { read_scan(mixed.string(), wrong); }).find("no DICOM series") != std::string::npos);

    // A non-scalar (RGB) image.
    using RgbImage = itk::Image<itk::RGBPixel<unsigned char>, 3>;
    auto rgb = RgbImage::New();
    RgbImage::SizeType size;
    size.Fill(4);
    rgb->SetRegions(RgbImage::RegionType(size));
    rgb->Allocate();
    rgb->FillBuffer(itk::RGBPixel<unsigned char>(7));
    const fs::path bad = tmp_dir("bad_files");
    auto rw = itk::ImageFileWriter<RgbImage>::New();
    rw->SetFileName((bad / "rgb.mha").string());
    rw->SetImageIO(itk::MetaImageIO::New());
    rw->SetInput(rgb);
    rw->Update();
    msg = error_of([&] { read_scan((bad / "rgb.mha").string()); });
    CHECK(msg.find("not a scalar volume") != std::string::npos);
    CHECK(msg.find('\n') == std::string::npos);

    // 2D data: a 2D MetaImage, a one-slice 3D NRRD, and a DICOM folder with one slice.
    using Image2 = itk::Image<float, 2>;
    auto flat = Image2::New();
    Image2::SizeType s2;
    s2.Fill(6);
    flat->SetRegions(Image2::RegionType(s2));
    flat->Allocate();
    flat->FillBuffer(1.0f);
    auto w2 = itk::ImageFileWriter<Image2>::New();
    w2->SetFileName((bad / "flat.mha").string());
    w2->SetImageIO(itk::MetaImageIO::New());
    w2->SetInput(flat);
    w2->Update();
    msg = error_of([&] { read_scan((bad / "flat.mha").string()); });
    CHECK(msg.find("2D data") != std::string::npos);
    Scan one = s;
    one.n[2] = 1;
    msg = error_of([&] { read_scan(write_itk<itk::NrrdImageIO>(one, bad / "one_slice.nrrd")); });
    CHECK(msg.find("2D data") != std::string::npos);
    const fs::path oneDir = tmp_dir("one_slice_dicom");
    write_dicom_series(s, oneDir, {0});
    msg = error_of([&] { read_scan(oneDir.string()); });
    CHECK(msg.find("2D data") != std::string::npos);

    // An empty folder, a folder of non-DICOM files, and garbage with a scan name.
    const fs::path empty = tmp_dir("empty_folder");
    CHECK(error_of([&] { read_scan(empty.string()); }).find("no DICOM files") != std::string::npos);
    std::ofstream(bad / "garbage.nrrd") << "not a nrrd at all";
    msg = error_of([&] { read_scan((bad / "garbage.nrrd").string()); });
    CHECK_FALSE(msg.empty());
    CHECK(msg.find('\n') == std::string::npos);
}

TEST_CASE("Otsu threshold splits a two-class volume between its classes", "[scan_formats]")
{
    openvdb::initialize();
    // 32^3 box: background 0 (pruned), a ball of 1000, the rest of the box 100 (active): Otsu between
    // 100 and 1000 when the ball is a large class, between 0 and 100 is worse.
    auto grid = openvdb::FloatGrid::create(0.0f);
    auto acc = grid->getAccessor();
    for (int k = 0; k < 32; ++k)
        for (int j = 0; j < 32; ++j)
            for (int i = 0; i < 32; ++i) {
                const double d = std::sqrt(double((i - 16) * (i - 16) + (j - 16) * (j - 16) + (k - 16) * (k - 16)));
                acc.setValue(openvdb::Coord(i, j, k), d < 10 ? 1000.0f : 100.0f);
            }
    const IsoSuggestion sug = suggest_iso(*grid);
    CHECK(sug.lo == 0.0);
    CHECK(sug.hi == 1000.0);
    CHECK(sug.samples == uint64_t(32 * 32 * 32));
    CHECK(sug.otsu > 100.0);
    CHECK(sug.otsu < 1000.0);
    // The same for any bin count that resolves the classes, and deterministic.
    CHECK(suggest_iso(*grid).otsu == sug.otsu);
    CHECK_THROWS_AS(suggest_iso(*grid, 1), OptionError);
    // --iso auto in read_volume/make_volume uses it; the midpoint default's warning names it.
    VolumeOptions vo;
    vo.isoAuto = true;
    const Volume v = make_volume(grid, vo);
    CHECK(v.iso == sug.otsu);
    CHECK(v.isoSource == "otsu");
    const Volume m = make_volume(grid, {});
    CHECK(m.isoSource == "midpoint");
    REQUIRE_FALSE(m.warnings.empty());
    CHECK(m.warnings.front().find("[0, 1000]") != std::string::npos);
    CHECK(m.warnings.front().find("Otsu") != std::string::npos);
}
