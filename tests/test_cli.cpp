#include "cli_run.h"
#include "helpers.h"

#include <catch2/catch.hpp>
#include <openvdb/io/File.h>

#include <algorithm>
#include <filesystem>
#include <fstream>

using namespace vdb_isofit::test;
namespace fs = std::filesystem;

namespace {

/// A .vdb with a vec3 grid, a fog sphere "density" and an empty float grid.
std::string sample_file()
{
    const std::string path = temp_path("cli_sample.vdb");
    auto density = make_fog_grid(standard_shape(ShapeKind::Sphere, 32), 1.0);
    auto vel = openvdb::Vec3SGrid::create();
    vel->setName("velocity");
    vel->tree().setValue(openvdb::Coord(0), openvdb::Vec3s(1, 0, 0));
    auto empty = openvdb::FloatGrid::create(0.0f);
    empty->setName("empty");
    openvdb::io::File f(path);
    f.write({vel, density, empty});
    f.close();
    return path;
}

} // namespace

TEST_CASE("CLI: --help, --version, usage errors exit 2", "[cli]")
{
    CliResult r = run_cli("--help");
    CHECK(r.status == 0);
    CHECK(r.out.find("usage: vdb_isofit") != std::string::npos);
    CHECK(r.out.find("examples:") != std::string::npos);
    r = run_cli("--version");
    CHECK(r.status == 0);
    CHECK(r.out.find("vdb_isofit ") == 0);
    for (const char* bad : {"", "--bogus x.vdb", "x.vdb --levels 2.5", "x.vdb --levels", "x.vdb --iso abc",
                            "x.vdb --epsilon 0.1 --epsilon-voxels 0.2", "x.vdb -o out.stl", "x.vdb --threads 0",
                            "a.vdb b.vdb", "x.vdb --alpha -1", "x.vdb --anisotropy cubic", "x.vdb --path fast"}) {
        CAPTURE(bad);
        r = run_cli(bad);
        CHECK(r.status == 2);
        CHECK(lines(r.err) == 1);
    }
}

TEST_CASE("CLI: runs input, pyramid and distance fields and writes --write-pyramid", "[cli]")
{
    const std::string in = sample_file();
    const std::string pyr = temp_path("cli_pyramid.vdb");
    fs::remove(pyr);
    CliResult r = run_cli(q(in) + " --iso 500 --levels 3 --write-pyramid " + q(pyr));
    CHECK(r.status == 0);
    CHECK(r.err.find("pyramid: 3 level(s)") != std::string::npos);
    CHECK(r.err.find("level 2 of 2") != std::string::npos);
    CHECK(r.err.find("done:") != std::string::npos);
    REQUIRE(fs::exists(pyr));
    openvdb::io::File f(pyr);
    f.open();
    CHECK(f.hasGrid("density_l2"));
    CHECK(f.hasGrid("distance_l2"));
    f.close();
    // --quiet: nothing on stderr.
    r = run_cli(q(in) + " --iso 500 --quiet --threads 1");
    CHECK(r.status == 0);
    CHECK(r.err.empty());
    // --no-budget (Auto's triangle budget off; fit.h, autoTriangleBudget): this sphere's MC is below the
    // budget's range, so the same mesh either way, and the stats say there was no budget
    const std::string a = temp_path("cli_budget_a.ply"), b = temp_path("cli_budget_b.ply");
    const std::string js = temp_path("cli_budget.json");
    CHECK(run_cli(q(in) + " -o " + q(a) + " --iso 500 --quiet").status == 0);
    CHECK(run_cli(q(in) + " -o " + q(b) + " --iso 500 --quiet --no-budget --stats " + q(js)).status == 0);
    CHECK(slurp(a) == slurp(b));
    CHECK(slurp(js).find("\"triangle_budget\": 0") != std::string::npos);
    CHECK(run_cli("--help").out.find("--no-budget") != std::string::npos);
}

TEST_CASE("CLI: the same mesh bytes with and without huge pages for the heap, for 1 and 2 threads", "[cli][threads]")
{
    // The launcher starts the CLI proper with glibc.malloc.hugetlb=1 when the kernel offers huge pages on
    // request (huge_pages.h); VDB_ISOFIT_HUGETLB=0 turns that off. Allocation never reaches the results.
    const std::string in = temp_path("cli_hugetlb.vdb");
    {
        openvdb::io::File f(in);
        f.write({make_fog_grid(standard_shape(ShapeKind::Torus, 40), 1.0)});
        f.close();
    }
    std::vector<std::string> meshes;
    for (bool huge : {true, false})
        for (int threads : {1, 2}) {
            CAPTURE(huge, threads);
            if (huge) unsetenv("VDB_ISOFIT_HUGETLB");
            else setenv("VDB_ISOFIT_HUGETLB", "0", 1);
            const std::string out = temp_path("cli_hugetlb_" + std::to_string(meshes.size()) + ".ply");
            const CliResult r = run_cli(q(in) + " -o " + q(out) + " --iso 500 --quiet --threads " + std::to_string(threads));
            unsetenv("VDB_ISOFIT_HUGETLB");
            CHECK(r.status == 0);
            meshes.push_back(slurp(out));
            CHECK(!meshes.back().empty());
        }
    for (size_t k = 1; k < meshes.size(); ++k) CHECK(meshes[k] == meshes[0]);
}

TEST_CASE("CLI launcher: starts the CLI proper and exits 2 with one line when it is missing", "[cli][errors]")
{
    // VDB_ISOFIT_CLI is the launcher (bin/vdb_isofit); the CLI proper, vdb_isofit-core, is next to it here.
    CHECK(fs::exists(fs::path(VDB_ISOFIT_CLI).parent_path() / "vdb_isofit-core"));
    const CliResult ok = run_cli("--version");
    CHECK(ok.status == 0);
    CHECK(ok.out.rfind("vdb_isofit ", 0) == 0);
    // A launcher alone (no vdb_isofit-core beside it, no ../libexec): one line naming the fix.
    const fs::path bin = fs::path(temp_path("lonely")) / "bin";
    fs::create_directories(bin);
    fs::copy_file(VDB_ISOFIT_CLI, bin / "vdb_isofit");
    const std::string err = temp_path("lonely_err.txt");
    const int rc = std::system((q((bin / "vdb_isofit").string()) + " --version >/dev/null 2>" + q(err)).c_str());
    CHECK(WIFEXITED(rc));
    CHECK(WEXITSTATUS(rc) == 2);
    const std::string msg = slurp(err);
    CHECK(std::count(msg.begin(), msg.end(), '\n') == 1);
    CHECK(msg.find("cannot start the CLI proper") != std::string::npos);
    CHECK(msg.find("vdb_isofit-core") != std::string::npos);
    CHECK(msg.find("reinstall vdb_isofit") != std::string::npos);
}

TEST_CASE("CLI: every bad input gives one stderr line, exit 1 and no output file", "[cli][errors]")
{
    const std::string in = sample_file();
    const std::string text = temp_path("cli_not_a_vdb.vdb");
    std::ofstream(text) << "plain text\n";
    const std::string truncated = temp_path("cli_truncated.vdb");
    fs::copy_file(in, truncated, fs::copy_options::overwrite_existing);
    fs::resize_file(truncated, fs::file_size(in) / 2);
    const std::string out = temp_path("cli_out.vdb");

    struct Case
    {
        std::string args, expect;
    };
    const std::vector<Case> cases = {
        {q(temp_path("cli_missing.vdb")), "no such file"},
        {q(text), "not a readable .vdb"},
        {q(truncated), "truncated"},
        {q(in) + " --grid nope", "density"},
        {q(in) + " --grid velocity", "vec3s"},
        {q(in) + " --grid empty", "empty"},
        {q(in) + " --iso 5000", "crossed by no voxel"},
        {q(in) + " --iso 500 --stats " + q(temp_path("no_such_dir") + "/s.json"), "does not exist"},
        {q(in) + " --iso 500 -o " + q(temp_path("no_such_dir") + "/cli_mesh.ply"), "does not exist"},
    };
    for (const Case& c : cases) {
        CAPTURE(c.args);
        fs::remove(out);
        const CliResult r = run_cli(c.args + " --quiet --write-pyramid " + q(out));
        CHECK(r.status == 1);
        CHECK(lines(r.err) == 1);
        CHECK(r.err.find(c.expect) != std::string::npos);
        CHECK(r.err.find("vdb_isofit: error: ") == 0);
        CHECK(!fs::exists(out));
        CHECK(!fs::exists(temp_path("cli_mesh.ply")));
    }
    // The pyramid file itself into a directory that does not exist.
    const std::string bad = temp_path("no_such_dir") + "/p.vdb";
    const CliResult r = run_cli(q(in) + " --iso 500 --quiet --write-pyramid " + q(bad));
    CHECK(r.status == 1);
    CHECK(lines(r.err) == 1);
    CHECK(r.err.find("does not exist") != std::string::npos);
    CHECK(!fs::exists(bad));
}

TEST_CASE("CLI: iso_value metadata of every scalar type, with -o and --write-pyramid", "[cli][vdb_io]")
{
    const std::vector<std::pair<std::string, openvdb::Metadata::Ptr>> types = {
        {"float", openvdb::FloatMetadata(500.0f).copy()},
        {"double", openvdb::DoubleMetadata(500.0).copy()},  // as pyopenvdb and Houdini write it
        {"int32", openvdb::Int32Metadata(500).copy()},
        {"int64", openvdb::Int64Metadata(500).copy()},
    };
    for (const auto& [type, meta] : types) {
        CAPTURE(type);
        auto fog = make_fog_grid(standard_shape(ShapeKind::Sphere, 32), 1.0);
        fog->insertMeta("iso_value", *meta);
        fog->insertMeta("level", openvdb::StringMetadata("a key vdb_isofit also writes"));
        fog->insertMeta("scanner", openvdb::StringMetadata("CT-3000"));
        const std::string in = temp_path("cli_meta_" + type + ".vdb");
        {
            openvdb::io::File f(in);
            f.write({fog});
            f.close();
        }
        const std::string mesh = temp_path("cli_meta_" + type + ".ply");
        const std::string pyr = temp_path("cli_meta_pyramid_" + type + ".vdb");
        fs::remove(mesh);
        fs::remove(pyr);
        // No --iso: the metadata gives it.
        const CliResult r = run_cli(q(in) + " --levels 2 -o " + q(mesh) + " --write-pyramid " + q(pyr));
        CHECK(r.status == 0);
        CHECK(r.err.find("vdb_isofit: error") == std::string::npos);
        CHECK(r.err.find("internal error") == std::string::npos);
        CHECK(r.err.find("iso_value metadata, 500") != std::string::npos);
        CHECK(fs::exists(mesh));
        REQUIRE(fs::exists(pyr));
        openvdb::io::File f(pyr);
        f.open();
        auto d = f.readGrid("density");
        f.close();
        REQUIRE(d);
        CHECK(d->metaValue<float>("iso_value") == Approx(500.0));
        CHECK(d->metaValue<int32_t>("level") == 0);
        CHECK(d->metaValue<std::string>("scanner") == "CT-3000");
    }
}
