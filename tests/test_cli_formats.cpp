// The CLI on one scan in every format it reads (issue 10 item 2): `vdb_isofit FILE -o mesh.ply` on the same
// physical volume written as NIfTI, NRRD, MetaImage, MINC-2, Analyze 7.5, a DICOM series (shuffled file
// order, a flipped axis, rescale slope/intercept), one DICOM file, INR, and a .vdb made by
// vdb_isofit_convert, must give the same fitted mesh at the same place (RAS) within a voxel; and every bad
// scan of the issue (a missing slice, mixed series, a non-scalar image, 2D data, and cut-short files) is one
// clear stderr line, exit 1 and no output file.
#include "cli_run.h"
#include "helpers.h"
#include "scan_fixtures.h"
#include "vdb_isofit/mesh_io.h"
#include "vdb_isofit/scan_io.h"

#include <catch2/catch.hpp>

#include <algorithm>
#include <filesystem>
#include <random>

using namespace vdb_isofit;
using namespace vdb_isofit::test;
namespace fs = std::filesystem;

namespace {

std::vector<openvdb::Vec3d> points_of(const Mesh& m)
{
    std::vector<openvdb::Vec3d> out;
    out.reserve(m.points.size());
    for (const auto& p : m.points) out.emplace_back(p);
    return out;
}

openvdb::BBoxd box_of(const std::vector<openvdb::Vec3d>& pts)
{
    openvdb::BBoxd b;
    for (const auto& p : pts) b.expand(p);
    return b;
}

/// `path` with its last `bytes` bytes cut off.
std::string cut(const std::string& path, uintmax_t bytes)
{
    fs::resize_file(path, fs::file_size(path) - bytes);
    return path;
}

} // namespace

TEST_CASE("CLI: one scan in every format gives the same mesh at the same RAS place", "[cli][scan_formats]")
{
    Scan s;
    // Analyze 7.5 holds no origin (its voxel (0,0,0) is read at 0): the same scan moved there, its mesh
    // compared after moving it back.
    Scan a = s;
    for (double& o : a.originLps) o = 0.0;
    const openvdb::Vec3d shift = s.world(0, 0, 0) - a.world(0, 0, 0);
    // The DICOM series: y flipped in-plane and the slices stacked towards the feet (the same lattice
    // points, so the same physical volume), stored as (value + 1024) / 2, files in shuffled order.
    Scan d = flipped(flipped(s, 1), 2);
    d.slope = 2.0;
    d.intercept = -1024.0;
    std::vector<int> order = identity_order(d.n[2]);
    std::mt19937 rng(11);
    std::shuffle(order.begin(), order.end(), rng);

    const fs::path dir = tmp_dir("cli_every_format");
    const std::string nii = write_nifti(s, dir / "scan.nii.gz");
    const std::string vdb = (dir / "scan.vdb").string();
    const std::string convert = (fs::path(VDB_ISOFIT_CLI).parent_path() / "vdb_isofit_convert").string();
    REQUIRE(std::system((q(convert) + " " + q(nii) + " " + q(vdb) + " --quiet").c_str()) == 0);
    struct Entry
    {
        std::string name, path;
        openvdb::Vec3d shift{0.0};
    };
    const std::vector<Entry> inputs = {
        {"NIfTI", nii},
        {"NRRD", write_itk(s, dir / "scan.nrrd", "nrrd")},
        {"MetaImage", write_itk(s, dir / "scan.mha", "metaimage")},
        {"MINC-2", write_itk(s, dir / "scan.mnc", "minc")},
        {"Analyze 7.5", write_analyze(a, dir / "analyze.hdr"), shift},
        {"DICOM series (shuffled, flipped y and k, rescaled)", write_dicom_series(d, dir / "dicom", order)},
        {"DICOM file", write_dicom_file(s, dir / "scan.dcm")},
        {"INR", write_inr(s, dir / "scan.inr")},
        {".vdb (vdb_isofit_convert)", vdb},
    };
    const double voxel = 1.0; // the scan's smallest spacing (mm): "within a voxel"
    std::vector<openvdb::Vec3d> reference;
    openvdb::BBoxd refBox;
    for (size_t n = 0; n < inputs.size(); ++n) {
        const Entry& e = inputs[n];
        INFO(e.name);
        const std::string mesh = (dir / ("mesh" + std::to_string(n) + ".ply")).string();
        const CliResult r = run_cli(q(e.path) + " --iso 600 -o " + q(mesh) + " --quiet");
        INFO(r.err);
        REQUIRE(r.status == 0);
        CHECK(r.err.empty());
        // The header names the frame (README "World frame").
        CHECK(slurp(mesh).find("world frame: RAS") != std::string::npos);
        std::vector<openvdb::Vec3d> pts = points_of(read_mesh(mesh));
        for (auto& p : pts) p += e.shift;
        REQUIRE(pts.size() > 100);
        const openvdb::BBoxd box = box_of(pts);
        if (n == 0) {
            reference = pts;
            refBox = box;
            // The ball (radius 7 mm) at the lattice's centre, in RAS.
            CHECK((box.getCenter() - s.centre()).length() < 0.5 * voxel);
            CHECK(box.extents().x() == Approx(14.0).margin(voxel));
            continue;
        }
        const double h = hausdorff(pts, reference);
        const double boxMoved = std::max((box.min() - refBox.min()).length(), (box.max() - refBox.max()).length());
        UNSCOPED_INFO(e.name << ": " << pts.size() << " vertices (reference " << reference.size()
                             << "), box moved " << boxMoved << " mm, nearest-vertex distance " << h << " mm");
        CHECK(std::abs(double(pts.size()) - double(reference.size())) <= 0.02 * double(reference.size()));
        CHECK(boxMoved < voxel);
        CHECK(h < voxel);
    }
}

TEST_CASE("CLI: every bad scan gives one stderr line, exit 1 and no output file", "[cli][errors][scan_formats]")
{
    Scan s;
    s.n[0] = 8;
    s.n[1] = 8;
    s.n[2] = 6;
    const fs::path dir = tmp_dir("cli_bad_scans");
    Scan one = s;
    one.n[2] = 1;
    struct Case
    {
        std::string name, path, expect;
    };
    const std::vector<Case> cases = {
        {"missing slice", write_dicom_series(s, dir / "missing_slice", identity_order(s.n[2]), /*skip=*/3),
         "missing a slice"},
        {"mixed series", (write_mixed_series(s, dir / "mixed"), (dir / "mixed").string()), "--series UID"},
        {"RGB image", (write_rgb_mha(dir / "rgb.mha"), (dir / "rgb.mha").string()), "not a scalar volume"},
        {"2D image", (write_2d_mha(dir / "flat.mha"), (dir / "flat.mha").string()), "2D data"},
        {"one-slice NRRD", write_itk(one, dir / "one_slice.nrrd", "nrrd"), "2D data"},
        {"one-slice DICOM folder", write_dicom_series(s, dir / "one_slice", {0}), "2D data"},
        // Cut short: ITK 5.2 read both without an error before scan_itk.cpp listened to MetaIO and GDCM.
        {"truncated MetaImage", cut(write_itk(s, dir / "cut.mha", "metaimage"), 100), "truncated"},
        {"truncated DICOM file", cut(write_dicom_file(s, dir / "cut.dcm"), 100), "truncated"},
    };
    const std::string mesh = (dir / "out.ply").string(), pyramid = (dir / "out.vdb").string();
    for (const Case& c : cases) {
        INFO(c.name);
        const CliResult r = run_cli(q(c.path) + " --iso 600 -o " + q(mesh) + " --write-pyramid " + q(pyramid));
        INFO(r.err);
        CHECK(r.status == 1);
        CHECK(lines(r.err) == 1);
        CHECK(r.err.find("vdb_isofit: error: ") == 0);
        CHECK(r.err.find(c.expect) != std::string::npos);
        CHECK(r.out.empty());
        CHECK_FALSE(fs::exists(mesh));
        CHECK_FALSE(fs::exists(pyramid));
        // No temporary file left beside the outputs either (output_file.h: temp file + rename).
        size_t leftovers = 0;
        for (const auto& f : fs::directory_iterator(dir))
            leftovers += f.path().filename().string().rfind("out.", 0) == 0 ||
                         f.path().filename().string().find(".tmp") != std::string::npos;
        CHECK(leftovers == 0);
    }
    // The way out the mixed-series line names: --series UID reads the one series (the 8x8 scan is all ball,
    // 998..1166: an iso inside that range).
    const std::vector<DicomSeries> listed = list_dicom_series((dir / "mixed").string());
    REQUIRE(listed.size() == 2);
    for (const DicomSeries& one : listed) {
        INFO(one.uid);
        const CliResult r = run_cli(q((dir / "mixed").string()) + " --series " + q(one.uid) + " --iso 1100 -o " +
                                    q(mesh) + " --quiet");
        INFO(r.err);
        CHECK(r.status == 0);
        CHECK(r.err.empty());
        CHECK(fs::exists(mesh));
        fs::remove(mesh);
    }
}
