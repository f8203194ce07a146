#include "scan_fixtures.h"

#include "helpers.h"
#include "vdb_isofit/scan_io.h"

#include <catch2/catch.hpp>
#include <nifti2_io.h>

#include <gdcmTrace.h>
#include <itkGDCMImageIO.h>
#include <itkImage.h>
#include <itkImageFileWriter.h>
#include <itkMINCImageIO.h>
#include <itkMetaDataObject.h>
#include <itkMetaImageIO.h>
#include <itkNrrdImageIO.h>
#include <itkRGBPixel.h>

#include <algorithm>
#include <cmath>
#include <fstream>

namespace fs = std::filesystem;

namespace vdb_isofit::test {

namespace {

using ImageS3 = itk::Image<short, 3>;

ImageS3::Pointer image_of(const Scan& s)
{
    auto img = ImageS3::New();
    ImageS3::SizeType size;
    for (int a = 0; a < 3; ++a) size[a] = s.n[a];
    img->SetRegions(ImageS3::RegionType(size));
    img->Allocate();
    ImageS3::SpacingType sp;
    ImageS3::PointType o;
    ImageS3::DirectionType d;
    for (int a = 0; a < 3; ++a) {
        sp[a] = s.spacing[a];
        o[a] = s.originLps[a];
        for (int b = 0; b < 3; ++b) d[a][b] = s.dir[a][b];
    }
    img->SetSpacing(sp);
    img->SetOrigin(o);
    img->SetDirection(d);
    for (int k = 0; k < s.n[2]; ++k)
        for (int j = 0; j < s.n[1]; ++j)
            for (int i = 0; i < s.n[0]; ++i) img->SetPixel({{i, j, k}}, s.stored(i, j, k));
    return img;
}

/// GDCM's writer warns for every file ("No PhotometricInterpretation found, default to MONOCHROME2"): kept
/// out of the test log. (The library's readers capture GDCM's messages themselves, scan_itk.cpp.)
void quiet_gdcm_writer()
{
    gdcm::Trace::WarningOff();
}

/// The study/series tags GDCM needs to group the files, and the rescale tags.
void dicom_tags(itk::MetaDataDictionary& d, const Scan& s, const std::string& uid, const std::string& description)
{
    itk::EncapsulateMetaData<std::string>(d, "0008|0060", "CT");
    itk::EncapsulateMetaData<std::string>(d, "0008|103e", description);
    itk::EncapsulateMetaData<std::string>(d, "0020|000d", "1.2.826.0.1.3680043.2.1125.1");
    itk::EncapsulateMetaData<std::string>(d, "0020|000e", uid);
    itk::EncapsulateMetaData<std::string>(d, "0028|1053", std::to_string(s.slope));
    itk::EncapsulateMetaData<std::string>(d, "0028|1052", std::to_string(s.intercept));
}

nifti_image* make_nim(const Scan& s)
{
    const int64_t dims[8] = {3, s.n[0], s.n[1], s.n[2], 1, 1, 1, 1};
    nifti_image* nim = nifti_make_new_nim(dims, DT_INT16, 1);
    REQUIRE(nim != nullptr);
    for (int a = 0; a < 3; ++a) nim->pixdim[a + 1] = s.spacing[a];
    nim->dx = s.spacing[0];
    nim->dy = s.spacing[1];
    nim->dz = s.spacing[2];
    nim->xyz_units = NIFTI_UNITS_MM;
    if (s.slope != 1.0 || s.intercept != 0.0) {
        nim->scl_slope = s.slope;
        nim->scl_inter = s.intercept;
    }
    auto* data = static_cast<int16_t*>(nim->data);
    for (int k = 0; k < s.n[2]; ++k)
        for (int j = 0; j < s.n[1]; ++j)
            for (int i = 0; i < s.n[0]; ++i) data[(size_t(k) * s.n[1] + j) * s.n[0] + i] = s.stored(i, j, k);
    return nim;
}

void write_nim(nifti_image* nim, const fs::path& path)
{
    const std::string name = path.string();
    REQUIRE(nifti_set_filenames(nim, name.c_str(), 0, 1) == 0);
    nifti_image_write(nim);
    nifti_image_free(nim);
}

} // namespace

openvdb::Vec3d Scan::world(double i, double j, double k) const
{
    const double ijk[3] = {i, j, k};
    openvdb::Vec3d lps;
    for (int r = 0; r < 3; ++r) {
        lps[r] = originLps[r];
        for (int c = 0; c < 3; ++c) lps[r] += dir[r][c] * spacing[c] * ijk[c];
    }
    return openvdb::Vec3d(-lps[0], -lps[1], lps[2]);
}

double Scan::value(int i, int j, int k) const
{
    const openvdb::Vec3d p = world(i, j, k) - centre();
    const double d = p.length();
    const double v = d < 7.0 ? 1200.0 - 30.0 * d : 300.0 + 4.0 * p.x() + 1.0 * p.y() + 0.5 * p.z();
    return 2.0 * std::round(v / 2.0);
}

short Scan::stored(int i, int j, int k) const
{
    return short(std::lround((value(i, j, k) - intercept) / slope));
}

Scan flipped(const Scan& s, int axis)
{
    Scan f = s;
    for (int r = 0; r < 3; ++r) {
        f.originLps[r] += s.dir[r][axis] * s.spacing[axis] * (s.n[axis] - 1);
        f.dir[r][axis] = -s.dir[r][axis];
    }
    return f;
}

fs::path tmp_dir(const std::string& name)
{
    fs::path dir = fs::path(temp_dir()) / name;
    fs::remove_all(dir);
    fs::create_directories(dir);
    return dir;
}

std::string write_itk(const Scan& s, const fs::path& path, const std::string& format)
{
    auto writer = itk::ImageFileWriter<ImageS3>::New();
    if (format == "nrrd") writer->SetImageIO(itk::NrrdImageIO::New());
    else if (format == "metaimage") writer->SetImageIO(itk::MetaImageIO::New());
    else if (format == "minc") writer->SetImageIO(itk::MINCImageIO::New());
    else FAIL("write_itk: unknown format " << format);
    writer->SetFileName(path.string());
    writer->SetInput(image_of(s));
    writer->Update();
    return path.string();
}

std::string write_nifti(const Scan& s, const fs::path& path)
{
    nifti_image* nim = make_nim(s);
    const double f[3] = {-1, -1, 1};
    for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) nim->sto_xyz.m[r][c] = (r == 3 && c == 3) ? 1.0 : 0.0;
    for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) nim->sto_xyz.m[r][c] = f[r] * s.dir[r][c] * s.spacing[c];
        nim->sto_xyz.m[r][3] = f[r] * s.originLps[r];
    }
    nim->sform_code = NIFTI_XFORM_SCANNER_ANAT;
    nim->qform_code = 0;
    // A .hdr name: the NIfTI-1 pair ("ni1" magic, .hdr + .img).
    if (path.extension() == ".hdr") nim->nifti_type = NIFTI_FTYPE_NIFTI1_2;
    write_nim(nim, path);
    return path.string();
}

std::string write_analyze(const Scan& s, const fs::path& path)
{
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) REQUIRE(s.dir[r][c] == (r != c ? 0.0 : (r < 2 ? -1.0 : 1.0)));
    nifti_image* nim = make_nim(s);
    nim->nifti_type = NIFTI_FTYPE_ANALYZE;
    nim->sform_code = 0;
    nim->qform_code = 0;
    write_nim(nim, path);
    return path.string();
}

std::string write_dicom_series(const Scan& s, const fs::path& dir, const std::vector<int>& order, int skip,
                               const std::string& uid, const std::string& description)
{
    quiet_gdcm_writer();
    fs::create_directories(dir);
    const ImageS3::Pointer full = image_of(s);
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
        dicom_tags(d, s, uid, description);
        itk::EncapsulateMetaData<std::string>(d, "0008|0018", uid + "." + std::to_string(k + 1));
        itk::EncapsulateMetaData<std::string>(d, "0020|0013", std::to_string(k + 1));
        auto writer = itk::ImageFileWriter<ImageS3>::New();
        writer->SetImageIO(io);
        writer->SetFileName((dir / ("IM" + std::to_string(1000 + f) + ".dcm")).string());
        writer->SetInput(slice);
        writer->Update();
    }
    return dir.string();
}

std::string write_dicom_file(const Scan& s, const fs::path& path)
{
    quiet_gdcm_writer();
    ImageS3::Pointer img = image_of(s);
    // GDCMImageIO takes the image as rescaled values (see write_dicom_series).
    for (int k = 0; k < s.n[2]; ++k)
        for (int j = 0; j < s.n[1]; ++j)
            for (int i = 0; i < s.n[0]; ++i) img->SetPixel({{i, j, k}}, short(std::lround(s.value(i, j, k))));
    auto io = itk::GDCMImageIO::New();
    io->KeepOriginalUIDOn();
    const std::string uid = "1.2.826.0.1.3680043.2.1125.1.9";
    dicom_tags(img->GetMetaDataDictionary(), s, uid, "test CT, one file");
    itk::EncapsulateMetaData<std::string>(img->GetMetaDataDictionary(), "0008|0018", uid + ".1");
    auto writer = itk::ImageFileWriter<ImageS3>::New();
    writer->SetImageIO(io);
    writer->SetFileName(path.string());
    writer->SetInput(img);
    writer->Update();
    return path.string();
}

void write_mixed_series(const Scan& s, const fs::path& dir)
{
    write_dicom_series(s, dir, identity_order(s.n[2]), -1, "1.2.3.4.1", "head");
    Scan t = s;
    t.n[2] = 4;
    t.originLps[0] += 100.0;
    // Its own file names: written apart, then moved in.
    const fs::path apart = dir.string() + "_second";
    fs::remove_all(apart);
    write_dicom_series(t, apart, identity_order(4), -1, "1.2.3.4.2", "neck");
    for (const auto& e : fs::directory_iterator(apart)) fs::rename(e.path(), dir / ("B" + e.path().filename().string()));
    fs::remove_all(apart);
}

void write_rgb_mha(const fs::path& path)
{
    using RgbImage = itk::Image<itk::RGBPixel<unsigned char>, 3>;
    auto rgb = RgbImage::New();
    RgbImage::SizeType size;
    size.Fill(4);
    rgb->SetRegions(RgbImage::RegionType(size));
    rgb->Allocate();
    rgb->FillBuffer(itk::RGBPixel<unsigned char>(7));
    auto w = itk::ImageFileWriter<RgbImage>::New();
    w->SetFileName(path.string());
    w->SetImageIO(itk::MetaImageIO::New());
    w->SetInput(rgb);
    w->Update();
}

void write_2d_mha(const fs::path& path)
{
    using Image2 = itk::Image<float, 2>;
    auto flat = Image2::New();
    Image2::SizeType s2;
    s2.Fill(6);
    flat->SetRegions(Image2::RegionType(s2));
    flat->Allocate();
    flat->FillBuffer(1.0f);
    auto w = itk::ImageFileWriter<Image2>::New();
    w->SetFileName(path.string());
    w->SetImageIO(itk::MetaImageIO::New());
    w->SetInput(flat);
    w->Update();
}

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

std::vector<int> identity_order(int n)
{
    std::vector<int> o(size_t(n), 0);
    for (int k = 0; k < n; ++k) o[size_t(k)] = k;
    return o;
}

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
                    if (wrong == 0)
                        UNSCOPED_INFO("first wrong voxel " << i << " " << j << " " << k << ": grid " << acc.getValue(c)
                                                           << " at " << c << ", expected " << s.value(i, j, k));
                    ++wrong;
                }
            }
    CHECK(wrong == 0);
    CHECK(worst < 1e-4);
}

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

} // namespace vdb_isofit::test
