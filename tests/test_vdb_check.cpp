/// Bounded reading (vdb_check.h, issue 11): the structural check of .vdb files, hostile headers, the
/// escaping of file bytes in messages, and the fuzzers' regression inputs.

#include "helpers.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/mesh_io.h"
#include "vdb_isofit/printable.h"
#include "vdb_isofit/scan_io.h"
#include "vdb_isofit/vdb_check.h"
#include "vdb_isofit/volume.h"

#include <openvdb/io/File.h>

#include <catch2/catch.hpp>

#include <cctype>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {

std::string slurp(const std::string& path)
{
    std::ifstream in(path, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

void spit(const std::string& path, const std::string& bytes)
{
    std::ofstream(path, std::ios::binary).write(bytes.data(), std::streamsize(bytes.size()));
}

std::string write_grid(const std::string& name, openvdb::FloatGrid::Ptr grid, uint32_t compression, bool half)
{
    const std::string path = temp_path(name);
    grid->setSaveFloatAsHalf(half);
    openvdb::io::File f(path);
    f.setCompression(compression);
    f.write({grid});
    f.close();
    return path;
}

VdbLayout check(const std::string& bytes)
{
    return check_vdb_bytes(reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size(), "test.vdb");
}

std::string message_of(const std::function<void()>& f)
{
    try {
        f();
    } catch (const std::exception& e) {
        return e.what();
    }
    return "";
}

} // namespace

TEST_CASE("printable: control bytes and broken UTF-8 escaped, text and valid UTF-8 kept", "[vdb_check][errors]")
{
    CHECK(printable("grid 'density' [float]") == "grid 'density' [float]");
    CHECK(printable(std::string("a\x01" "b\n\x7f", 5)) == "a\\x01b\\x0a\\x7f");
    CHECK(printable("caf\xc3\xa9 \xe2\x82\xac") == "caf\xc3\xa9 \xe2\x82\xac");  // é, €
    CHECK(printable("\xff\xc3(\xe2\x82") == "\\xff\\xc3(\\xe2\\x82");           // invalid, truncated
    CHECK(printable("\xc0\xaf\xed\xa0\x80") == "\\xc0\\xaf\\xed\\xa0\\x80");    // overlong, surrogate
    CHECK(printable(std::string("\0x", 2)) == "\\x00x");
}

TEST_CASE("check_vdb: files OpenVDB writes pass, with every compression and half floats", "[vdb_check]")
{
    const TestShape shape = standard_shape(ShapeKind::Torus, 40);
    auto grid = make_fog_grid(shape, 1.0);
    grid->setName("density");
    const uint32_t zip = openvdb::io::COMPRESS_ZIP | openvdb::io::COMPRESS_ACTIVE_MASK;
    const uint32_t blosc = openvdb::io::COMPRESS_BLOSC | openvdb::io::COMPRESS_ACTIVE_MASK;
    int n = 0;
    for (uint32_t c : {uint32_t(openvdb::io::COMPRESS_NONE), uint32_t(openvdb::io::COMPRESS_ACTIVE_MASK), zip, blosc}) {
        for (bool half : {false, true}) {
            CAPTURE(c, half);
            const std::string path = write_grid("check_" + std::to_string(n++) + ".vdb", grid->deepCopy(), c, half);
            const VdbLayout layout = check_vdb_file(path);
            REQUIRE(layout.grids.size() == 1);
            CHECK(layout.grids[0].treeChecked);
            CHECK(layout.grids[0].halfFloat == half);
            CHECK(layout.grids[0].leaves == grid->tree().leafCount());
            CHECK(layout.grids[0].endPos == int64_t(layout.fileBytes));
            VolumeOptions vo;
            vo.iso = 500.0;
            CHECK(read_volume(path, vo).activeVoxels == grid->activeVoxelCount());
        }
    }
    // Several grids, a double grid and an instance (shared tree) in one file.
    auto dbl = openvdb::DoubleGrid::create(0.0);
    dbl->tree().setValue(openvdb::Coord(1, 2, 3), 7.0);
    dbl->setName("d");
    auto inst = grid->copyGrid();
    inst->setName("instance");
    const std::string multi = temp_path("check_multi.vdb");
    openvdb::io::File f(multi);
    f.write({grid, dbl, inst});
    f.close();
    const VdbLayout layout = check_vdb_file(multi);
    REQUIRE(layout.grids.size() == 3);
    CHECK(layout.grids[1].treeChecked);
    CHECK(layout.grids[1].leaves == 1);
    CHECK(layout.grids[2].instance);
}

TEST_CASE("printable_excerpt: a long library message is cut, with its full length said", "[vdb_check][errors]")
{
    CHECK(printable_excerpt("Map AffineMap is not registered") == "Map AffineMap is not registered");
    const std::string longName = "Map " + std::string(5000, ' ') + "\x01 is not registered";
    const std::string cut = printable_excerpt(longName, 100);
    CHECK(cut == "Map " + std::string(96, ' ') + "... (" + std::to_string(longName.size()) + " bytes in all)");
    CHECK(printable_excerpt(longName).size() < 1100);
}

TEST_CASE("check_vdb: the file UUID must be OpenVDB's 36 characters, as boost's operator>> reads them",
          "[vdb_check][errors]")
{
    auto grid = make_fog_grid(standard_shape(ShapeKind::Sphere, 16), 1.0);
    grid->setName("density");
    const std::string whole = slurp(write_grid("uuid.vdb", grid, openvdb::io::COMPRESS_BLOSC, false));
    const size_t uuidAt = 8 + 4 + 8 + 1;
    REQUIRE_NOTHROW(check(whole));
    // OpenVDB 11 and later write upper-case hex in the same 8-4-4-4-12 form: it passes.
    std::string upper = whole;
    for (size_t i = uuidAt; i < uuidAt + 36; ++i) upper[i] = char(std::toupper(static_cast<unsigned char>(upper[i])));
    CHECK_NOTHROW(check(upper));
    // A byte inserted into the UUID (a space: boost skips it, so OpenVDB reads everything after it one
    // byte later than a fixed 36-byte skip would), a hex digit replaced, a hyphen moved: refused.
    std::string inserted = whole;
    inserted.insert(uuidAt + 3, " ");
    CHECK_THAT(message_of([&] { check(inserted); }), Catch::Contains("file UUID"));
    std::string notHex = whole;
    notHex[uuidAt] = 'g';
    CHECK_THAT(message_of([&] { check(notHex); }), Catch::Contains("is not 36 hex digits and hyphens"));
    std::string moved = whole;
    std::swap(moved[uuidAt + 8], moved[uuidAt + 9]);
    CHECK_THAT(message_of([&] { check(moved); }), Catch::Contains("file UUID"));
    // The vdb fuzz target's input (a space inserted at the UUID's fourth byte): OpenVDB read its transform
    // type name as 2.4 GB long and quoted all of it in its error; now refused by the check, in a short line.
    const std::string path = temp_path("vdb_uuid_space.vdb");
    std::filesystem::copy_file(std::filesystem::path(VDB_ISOFIT_SOURCE_DIR) / "tests" / "fuzz" / "regressions" /
                                   "vdb_uuid_space_inserted_transform_string_2gb.vdb",
                               path);
    const std::string msg = message_of([&] { read_volume(path); });
    CHECK_THAT(msg, Catch::Contains("the file UUID 'f3a 0c6a0"));
    CHECK(msg.size() < 400);
    CHECK_THROWS_AS(list_grids(path), InputError);
}

TEST_CASE("check_vdb: every cut of a file fails at once, and hostile counts and lengths are refused",
          "[vdb_check][errors]")
{
    const TestShape shape = standard_shape(ShapeKind::Sphere, 24);
    auto grid = make_fog_grid(shape, 1.0);
    grid->setName("density");
    const std::string whole = slurp(write_grid("hostile.vdb", grid, openvdb::io::COMPRESS_BLOSC |
                                                                          openvdb::io::COMPRESS_ACTIVE_MASK, false));
    REQUIRE_NOTHROW(check(whole));
    // Every prefix (a truncated download) is refused by the check itself.
    size_t refused = 0, cuts = 0;
    for (size_t cut = 0; cut < whole.size(); cut += 1 + cut / 16, ++cuts)
        refused += message_of([&] { check(whole.substr(0, cut)); }).empty() ? 0 : 1;
    CHECK(refused == cuts);

    // A file of a few hundred bytes announcing huge counts: found at the field, not by allocating.
    const size_t uuidEnd = 8 + 4 + 8 + 1 + 36;
    std::string bad = whole;
    const uint32_t huge = 0x7fffffff;
    std::memcpy(&bad[uuidEnd], &huge, 4); // file metadata count
    CHECK_THAT(message_of([&] { check(bad); }), Catch::Contains("metadata items"));
    bad = whole;
    std::memcpy(&bad[uuidEnd + 8], &huge, 4); // length of the first grid name (no file metadata, 1 grid)
    CHECK_THAT(message_of([&] { check(bad); }), Catch::Contains("bytes but only"));
    // The root's child count, found after the topology's buffer count and background.
    const VdbLayout layout = check(whole);
    const std::string transformName = "UniformScaleMap";
    size_t at = whole.find(transformName, size_t(layout.grids[0].gridPos));
    if (at == std::string::npos) at = whole.find("ScaleMap", size_t(layout.grids[0].gridPos));
    REQUIRE(at != std::string::npos);
    const size_t nameEnd = whole.find("Map", at) + 3;
    const std::string mapName = whole.substr(at, nameEnd - at);
    const size_t mapBytes = mapName.find("Translate") != std::string::npos ? 144 : 120;
    const size_t root = nameEnd + mapBytes + 4 /*buffer count*/ + 4 /*background*/;
    bad = whole;
    std::memcpy(&bad[root + 4], &huge, 4); // numChildren
    CHECK_THAT(message_of([&] { check(bad); }), Catch::Contains("children"));
    // The same file through read_volume: an InputError naming the file, one line, printable.
    const std::string path = temp_path("hostile_children.vdb");
    spit(path, bad);
    CHECK_THROWS_AS(read_volume(path), InputError);
    // Grid offsets beyond the file.
    bad = whole;
    const int64_t far = int64_t(1) << 40;
    std::memcpy(&bad[size_t(layout.grids[0].gridPos) - 8], &far, 8); // endPos
    CHECK_THAT(message_of([&] { check(bad); }), Catch::Contains("offsets"));
}

TEST_CASE("check_vdb: the half-float flag is read from the grid's metadata, as OpenVDB reads it",
          "[vdb_check][errors]")
{
    // OpenVDB decodes the values as halves by the grid's "is_saved_as_half_float" item, not by the
    // descriptor's "_HalfFloat" suffix: a file whose item is altered makes it read float-sized blocks,
    // and a size from the middle of the data once reached bloscFromStream (fuzz finding).
    const TestShape shape = standard_shape(ShapeKind::Sphere, 24);
    auto grid = make_fog_grid(shape, 1.0);
    grid->setName("density");
    const std::string item = std::string(openvdb::GridBase::META_SAVE_HALF_FLOAT) + std::string("\x04\0\0\0bool\x01\0\0\0", 12);
    int n = 0;
    for (uint32_t c : {uint32_t(openvdb::io::COMPRESS_NONE),
                       uint32_t(openvdb::io::COMPRESS_BLOSC | openvdb::io::COMPRESS_ACTIVE_MASK),
                       uint32_t(openvdb::io::COMPRESS_ZIP | openvdb::io::COMPRESS_ACTIVE_MASK)}) {
        for (bool half : {false, true}) {
            CAPTURE(c, half);
            const std::string whole = slurp(write_grid("half_" + std::to_string(n++) + ".vdb", grid->deepCopy(), c, half));
            REQUIRE(check(whole).grids[0].halfFloat == half);
            const size_t at = whole.find(item);
            REQUIRE(at != std::string::npos);
            const size_t value = at + item.size();
            REQUIRE(uint8_t(whole[value]) == (half ? 1 : 0));
            // The flag says the other width: the values no longer fit the file's structure.
            std::string bad = whole;
            bad[value] = half ? 0 : 1;
            CHECK_FALSE(message_of([&] { check(bad); }).empty());
            const std::string path = temp_path("half_bad_" + std::to_string(n) + ".vdb");
            spit(path, bad);
            CHECK_THROWS_AS(read_volume(path), InputError);
            // The item renamed: OpenVDB then takes the values for floats, and so does the check.
            bad = whole;
            bad[at + 6] = ']';
            if (half) {
                CHECK_FALSE(message_of([&] { check(bad); }).empty());
                spit(path, bad);
                CHECK_THROWS_AS(read_volume(path), InputError);
            } else {
                CHECK(check(bad).grids[0].halfFloat == false);
            }
            // A bool that is neither 0 nor 1.
            bad = whole;
            bad[value] = 2;
            CHECK_THAT(message_of([&] { check(bad); }), Catch::Contains("of type bool holds the byte 2"));
        }
    }
}

TEST_CASE("check_vdb: 300 copies with bytes flipped, inserted or deleted near the header all end in an "
          "InputError or a volume",
          "[vdb_check][errors]")
{
    // The experiment of issue 11 (there: 14 of 100 hung, one 287-byte file took 5 GB), as a test: every
    // mutated file must end in a typed error or a normal read. Memory and time bounds are checked by the
    // fuzzers' limits (scripts/fuzz.sh, scripts/mutate_vdb.sh).
    auto grid = openvdb::FloatGrid::create(0.0f);
    grid->setName("density");
    for (int i = 0; i < 6; ++i) grid->tree().setValue(openvdb::Coord(i, 2 * i, 3), 1000.0f);
    grid->insertMeta("iso_value", openvdb::FloatMetadata(500.0f));
    const std::string whole = slurp(write_grid("mutate.vdb", grid, openvdb::io::COMPRESS_BLOSC |
                                                                        openvdb::io::COMPRESS_ACTIVE_MASK, false));
    std::mt19937 rng(11);
    const std::string path = temp_path("mutated.vdb");
    int errors = 0, reads = 0;
    for (int m = 0; m < 300; ++m) {
        std::string bytes = whole;
        const int edits = 1 + int(rng() % 4);
        for (int e = 0; e < edits; ++e) {
            const size_t at = rng() % std::min<size_t>(bytes.size(), 400);
            switch (rng() % 3) {
            case 0: bytes[at] = char(bytes[at] ^ (1 << (rng() % 8))); break;
            case 1: bytes.insert(at, 1, char(rng())); break;
            default: bytes.erase(at, 1); break;
            }
        }
        spit(path, bytes);
        try {
            read_volume(path);
            ++reads;
        } catch (const InputError& e) {
            ++errors;
            const std::string what = e.what();
            CHECK(what.find('\n') == std::string::npos);
            CHECK(printable(what) == what);
        }
    }
    CHECK(errors + reads == 300);
    CHECK(errors > 200);
}

TEST_CASE("fuzz corpus: every seed (and every minimized regression input) ends in a typed error or a read",
          "[vdb_check][errors]")
{
    namespace fs = std::filesystem;
    // tests/fuzz/<reader>/ holds the seed corpora; minimized crash inputs join them as regressions.
    const fs::path dir = fs::path(VDB_ISOFIT_SOURCE_DIR) / "tests" / "fuzz";
    size_t files = 0;
    for (const auto& entry : fs::recursive_directory_iterator(dir)) {
        if (!entry.is_regular_file()) continue;
        const std::string name = entry.path().filename().string();
        if (name == "README.md") continue;
        CAPTURE(name);
        ++files;
        // The file's extension picks the reader (the fuzz target it came from).
        const std::string ext = entry.path().extension().string();
        const std::string path = temp_path("regression" + ext);
        fs::copy_file(entry.path(), path, fs::copy_options::overwrite_existing);
        try {
            if (ext == ".vdb") {
                list_grids(path);
                read_volume(path);
            } else if (ext == ".nii") {
                read_nifti(path);
            } else if (ext == ".inr") {
                read_inr(path);
            } else if (ext == ".nrrd" || ext == ".mha") {
                read_scan(path);
            } else {
                read_mesh(path);
            }
        } catch (const Error& e) {
            CHECK(printable(e.what()) == e.what());
        }
    }
    CHECK(files >= 8); // one seed per reader at least: the corpus was found
}
