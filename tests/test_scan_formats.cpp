// One volume written in every format vdb_isofit reads, each by a library's own writer (scan_fixtures.h: ITK
// for NRRD, MetaImage and MINC; GDCM for a DICOM series and a single DICOM file; libnifti2 for NIfTI and
// Analyze; INR by hand, nothing on Debian writes it), must give the same grid values at the same world
// positions (RAS, scan_io.h) and the same marching-cubes mesh within a voxel; DICOM series round trips
// (shuffled files, flipped stacking axis, rescale slope/intercept, oblique orientation); and every bad
// input is one clear line. The CLI's runs on the same files: test_cli_formats.cpp.
#include "helpers.h"
#include "scan_fixtures.h"
#include "vdb_isofit/errors.h"
#include "vdb_isofit/iso_value.h"
#include "vdb_isofit/scan_io.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <random>
#include <string>
#include <vector>

#include <fcntl.h>
#include <unistd.h>

using namespace vdb_isofit;
using namespace vdb_isofit::test;
namespace fs = std::filesystem;

namespace {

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
    // Analyze 7.5 has no origin (the reader places voxel (0,0,0) at 0): the same scan moved there.
    Scan a = s;
    for (double& o : a.originLps) o = 0.0;
    const openvdb::Vec3d shift = s.world(0, 0, 0) - a.world(0, 0, 0);
    const fs::path dir = tmp_dir("every_format");
    struct Entry { std::string name, path, format; const Scan* scan; };
    std::vector<Entry> files = {
        {"NIfTI", write_nifti(s, dir / "scan.nii.gz"), "nifti1", &s},
        {"NIfTI pair", write_nifti(s, dir / "pair.hdr"), "nifti1", &s},
        {"Analyze 7.5", write_analyze(a, dir / "analyze.hdr"), "analyze", &a},
        {"NRRD", write_itk(s, dir / "scan.nrrd", "nrrd"), "nrrd", &s},
        {"MetaImage", write_itk(s, dir / "scan.mha", "metaimage"), "metaimage", &s},
        {"MINC-2", write_itk(s, dir / "scan.mnc", "minc"), "minc", &s},
        {"DICOM series", write_dicom_series(s, dir / "dicom", identity_order(s.n[2])), "dicom-series", &s},
        {"DICOM file", write_dicom_file(s, dir / "scan.dcm"), "dicom", &s},
        {"INR", write_inr(s, dir / "scan.inr"), "inr", &s},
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
        check_world_values(vol, *f.scan);
        auto pts = mc_points(f.path, iso);
        REQUIRE(pts.size() > 100);
        if (f.scan == &a)
            for (auto& p : pts) p += shift;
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
    double lowest = 1e300;
    for (int k = 0; k < s.n[2]; ++k)
        for (int j = 0; j < s.n[1]; ++j)
            for (int i = 0; i < s.n[0]; ++i) lowest = std::min(lowest, s.value(i, j, k));
    CHECK(vol.info.minValue == Approx(lowest));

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
    write_mixed_series(s, mixed);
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
    const fs::path bad = tmp_dir("bad_files");
    write_rgb_mha(bad / "rgb.mha");
    msg = error_of([&] { read_scan((bad / "rgb.mha").string()); });
    CHECK(msg.find("not a scalar volume") != std::string::npos);
    CHECK(msg.find('\n') == std::string::npos);

    // 2D data: a 2D MetaImage, a one-slice 3D NRRD, and a DICOM folder with one slice.
    write_2d_mha(bad / "flat.mha");
    msg = error_of([&] { read_scan((bad / "flat.mha").string()); });
    CHECK(msg.find("2D data") != std::string::npos);
    Scan one = s;
    one.n[2] = 1;
    msg = error_of([&] { read_scan(write_itk(one, bad / "one_slice.nrrd", "nrrd")); });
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

namespace {

/// Everything written to file descriptor 2 (stderr: std::cerr, fprintf, ITK's output window, HDF5's and
/// libminc's error printers alike) while `f` runs.
std::string stderr_of(const std::function<void()>& f)
{
    const std::string path = temp_path("captured_stderr.txt");
    std::fflush(stderr);
    std::cerr.flush();
    const int saved = dup(2);
    const int fd = open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
    REQUIRE(saved >= 0);
    REQUIRE(fd >= 0);
    dup2(fd, 2);
    close(fd);
    try {
        f();
    } catch (...) {
        std::fflush(stderr);
        dup2(saved, 2);
        close(saved);
        throw;
    }
    std::fflush(stderr);
    std::cerr.flush();
    dup2(saved, 2);
    close(saved);
    std::ifstream in(path);
    return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

} // namespace

TEST_CASE("reading scans prints nothing on stderr, good files and bad alike", "[scan_formats]")
{
    openvdb::initialize();
    Scan s;
    s.n[0] = 10; s.n[1] = 9; s.n[2] = 8;
    const fs::path dir = tmp_dir("quiet");
    std::vector<std::string> good = {
        write_nifti(s, dir / "scan.nii.gz"), write_itk(s, dir / "scan.nrrd", "nrrd"),
        write_itk(s, dir / "scan.mha", "metaimage"), write_itk(s, dir / "scan.mnc", "minc"),
        write_dicom_series(s, dir / "dicom", identity_order(s.n[2])), write_dicom_file(s, dir / "scan.dcm"),
        write_inr(s, dir / "scan.inr")};
    Scan a = s;
    for (double& o : a.originLps) o = 0.0;
    good.push_back(write_analyze(a, dir / "analyze.hdr"));
    std::vector<std::string> bad = {
        write_dicom_series(s, dir / "missing_slice", identity_order(s.n[2]), /*skip=*/3),
        (write_mixed_series(s, dir / "mixed"), (dir / "mixed").string()),
        (write_rgb_mha(dir / "rgb.mha"), (dir / "rgb.mha").string()),
        (write_2d_mha(dir / "flat.mha"), (dir / "flat.mha").string()),
        write_dicom_series(s, dir / "one_slice", {0})};
    // Garbage and truncated files under every scan name, and a truncated copy of each good file.
    for (const char* ext : {".nrrd", ".mha", ".mnc", ".dcm", ".nii", ".hdr", ".inr"}) {
        const fs::path g = dir / (std::string("garbage") + ext);
        std::ofstream(g) << "not a scan at all, just text\n";
        bad.push_back(g.string());
    }
    for (const std::string& f : good) {
        if (fs::is_directory(f) || fs::path(f).extension() == ".hdr") continue;
        const fs::path t = dir / ("truncated_" + fs::path(f).filename().string());
        fs::copy_file(f, t);
        fs::resize_file(t, fs::file_size(t) * 2 / 3);
        bad.push_back(t.string());
    }
    // A series with one slice file cut short.
    const fs::path cut = dir / "cut_series";
    write_dicom_series(s, cut, identity_order(s.n[2]));
    const fs::path victim = *fs::directory_iterator(cut);
    fs::resize_file(victim, fs::file_size(victim) - 40);
    bad.push_back(cut.string());

    // The capture itself sees both C and C++ writes to stderr.
    CHECK(stderr_of([] {
              std::fprintf(stderr, "c ");
              std::cerr << "c++";
          }) == "c c++");

    size_t read = 0, refused = 0;
    std::vector<std::string> errors;
    const std::string printed = stderr_of([&] {
        for (const auto& f : good) read += read_scan(f).grid ? 1 : 0;
        for (const auto& f : bad) {
            const std::string e = error_of([&] { read_scan(f); });
            refused += e.empty() ? 0 : 1;
            errors.push_back(f + ": " + (e.empty() ? "(read without error)" : e));
        }
        list_dicom_series((dir / "mixed").string());
    });
    CHECK(read == good.size());
    {
        INFO("stderr: " << printed);
        CHECK(printed.empty());
    }
    // The garbage and truncated files are refused (the listing says which, if one is not).
    for (const auto& e : errors) UNSCOPED_INFO(e);
    CHECK(refused == bad.size());
}
