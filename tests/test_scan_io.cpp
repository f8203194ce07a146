// Tests of the NIfTI (libnifti) and INR readers (scan_io.h) on small files written here byte by byte,
// so that every header field, data type and byte order is known exactly. NIfTI's world is RAS, the
// project's frame, so world positions are the header's as written.
#include "helpers.h"
#include "vdb_isofit/scan_io.h"
#include "vdb_isofit/errors.h"

#include <catch2/catch.hpp>
#include <zlib.h>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

using namespace vdb_isofit;
using vdb_isofit::test::temp_path;
namespace fs = std::filesystem;

namespace {

/// Little byte writer with a chosen byte order.
struct Bytes
{
    std::vector<unsigned char> b;
    bool big = false;
    void resize(size_t n) { b.resize(n, 0); }
    template<typename T> void put(size_t at, T v)
    {
        unsigned char tmp[sizeof(T)];
        std::memcpy(tmp, &v, sizeof(T));
        if (big) std::reverse(tmp, tmp + sizeof(T));
        if (b.size() < at + sizeof(T)) b.resize(at + sizeof(T), 0);
        std::memcpy(b.data() + at, tmp, sizeof(T));
    }
    template<typename T> void append(T v) { put(b.size(), v); }
};

void write_file(const std::string& path, const std::vector<unsigned char>& data, bool gzip = false)
{
    if (gzip) {
        gzFile gz = gzopen(path.c_str(), "wb");
        REQUIRE(gz != nullptr);
        REQUIRE(gzwrite(gz, data.data(), unsigned(data.size())) == int(data.size()));
        gzclose(gz);
        return;
    }
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data.data()), std::streamsize(data.size()));
    REQUIRE(out.good());
}

/// The value stored at file voxel (i, j, k) in every test volume; never equal to the minimum except at
/// (0,0,0), so that exactly one voxel is background.
double pattern(int i, int j, int k) { return 1.0 * i + 10.0 * j + 100.0 * k; }

struct NiftiSpec
{
    int nx = 5, ny = 4, nz = 3;
    int16_t datatype = 4; // DT_INT16
    int16_t bitpix = 16;
    bool big = false;
    float pixdim[3] = {1, 1, 1};
    float slope = 0, inter = 0;
    int16_t qform = 0, sform = 0;
    float qoffset[3] = {0, 0, 0};
    float srow[3][4] = {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}};
    size_t truncateData = 0; // bytes to cut from the end
};

/// A single-file NIfTI-1 (.nii): 348-byte header, 4-byte extension flag, data at offset 352.
std::vector<unsigned char> make_nifti(const NiftiSpec& s)
{
    Bytes h;
    h.big = s.big;
    h.resize(352);
    h.put<int32_t>(0, 348);
    const int16_t dim[8] = {3, int16_t(s.nx), int16_t(s.ny), int16_t(s.nz), 1, 1, 1, 1};
    for (int d = 0; d < 8; ++d) h.put<int16_t>(40 + 2 * d, dim[d]);
    h.put<int16_t>(70, s.datatype);
    h.put<int16_t>(72, s.bitpix);
    const float pix[8] = {1, s.pixdim[0], s.pixdim[1], s.pixdim[2], 1, 0, 0, 0};
    for (int d = 0; d < 8; ++d) h.put<float>(76 + 4 * d, pix[d]);
    h.put<float>(108, 352.0f);
    h.put<float>(112, s.slope);
    h.put<float>(116, s.inter);
    h.b[123] = 2; // NIFTI_UNITS_MM
    h.put<int16_t>(252, s.qform);
    h.put<int16_t>(254, s.sform);
    for (int d = 0; d < 3; ++d) h.put<float>(268 + 4 * d, s.qoffset[d]);
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c) h.put<float>(280 + 16 * r + 4 * c, s.srow[r][c]);
    std::memcpy(h.b.data() + 344, "n+1\0", 4);
    for (int k = 0; k < s.nz; ++k)
        for (int j = 0; j < s.ny; ++j)
            for (int i = 0; i < s.nx; ++i) {
                const double v = pattern(i, j, k);
                switch (s.datatype) {
                case 2: h.append<uint8_t>(uint8_t(v)); break;
                case 4: h.append<int16_t>(int16_t(v)); break;
                case 16: h.append<float>(float(v)); break;
                case 64: h.append<double>(v); break;
                case 512: h.append<uint16_t>(uint16_t(v)); break;
                default: h.append<uint8_t>(uint8_t(v)); h.append<uint8_t>(0); h.append<uint8_t>(0); break;
                }
            }
    h.b.resize(h.b.size() - s.truncateData);
    return h.b;
}

/// Check that every file voxel (i,j,k), placed in the world by world = A*ijk + t, holds
/// slope*pattern+inter in the grid at that world position.
void check_world_values(const ScanVolume& vol, const NiftiSpec& s,
                        const std::function<openvdb::Vec3d(int, int, int)>& worldOf, double slope = 1.0,
                        double inter = 0.0)
{
    auto acc = vol.grid->getConstAccessor();
    for (int k = 0; k < s.nz; ++k)
        for (int j = 0; j < s.ny; ++j)
            for (int i = 0; i < s.nx; ++i) {
                const openvdb::Vec3d ijk = vol.grid->transform().worldToIndex(worldOf(i, j, k));
                const openvdb::Coord c(openvdb::Coord::round(ijk));
                CHECK((ijk - c.asVec3d()).length() < 1e-6);
                CHECK(acc.getValue(c) == Approx(slope * pattern(i, j, k) + inter));
            }
}

} // namespace

TEST_CASE("NIfTI int16 little endian with sform: voxel size, origin, values, scaling", "[scan_io]")
{
    NiftiSpec s;
    s.sform = 1;
    s.pixdim[0] = 2; s.pixdim[1] = 3; s.pixdim[2] = 4;
    float srow[3][4] = {{2, 0, 0, -10}, {0, 3, 0, 5}, {0, 0, 4, 7}};
    std::memcpy(s.srow, srow, sizeof srow);
    s.slope = 2.0f;
    s.inter = 1.0f;
    const std::string path = temp_path("le_int16.nii");
    write_file(path, make_nifti(s));

    const ScanVolume vol = read_nifti(path);
    REQUIRE(vol.grid);
    CHECK(vol.grid->getName() == "density");
    CHECK(vol.grid->getGridClass() == openvdb::GRID_FOG_VOLUME);
    CHECK(vol.info.format == "nifti1");
    CHECK(vol.info.dataType == "int16");
    CHECK_FALSE(vol.info.bigEndian);
    CHECK(vol.info.dims == std::array<int64_t, 3>{{5, 4, 3}});
    CHECK(vol.info.voxelSize.eq(openvdb::Vec3d(2, 3, 4)));
    CHECK(vol.info.origin.eq(openvdb::Vec3d(-10, 5, 7)));
    CHECK(vol.grid->voxelSize().eq(openvdb::Vec3d(2, 3, 4)));
    CHECK(vol.grid->transform().indexToWorld(openvdb::Coord(0)).eq(openvdb::Vec3d(-10, 5, 7)));
    CHECK(vol.info.scaleSlope == Approx(2.0));
    CHECK(vol.info.scaleIntercept == Approx(1.0));
    CHECK(vol.info.minValue == Approx(1.0));
    CHECK(vol.info.maxValue == Approx(2.0 * pattern(4, 3, 2) + 1.0));
    CHECK(vol.info.transformSource == "sform");
    // Background is the minimum; only voxel (0,0,0) holds it.
    CHECK(vol.grid->background() == Approx(1.0f));
    CHECK(vol.info.activeVoxels == size_t(5 * 4 * 3 - 1));
    CHECK(vol.grid->activeVoxelCount() == openvdb::Index64(5 * 4 * 3 - 1));
    check_world_values(vol, s, [](int i, int j, int k) { return openvdb::Vec3d(2 * i - 10, 3 * j + 5, 4 * k + 7); },
                       2.0, 1.0);
    // Outside the scan's box the grid reads the minimum (outside of a density volume).
    CHECK(vol.grid->getConstAccessor().getValue(openvdb::Coord(-5, 0, 0)) == Approx(1.0f));
}

TEST_CASE("NIfTI float32 big endian with qform only", "[scan_io]")
{
    NiftiSpec s;
    s.big = true;
    s.datatype = 16;
    s.bitpix = 32;
    s.qform = 1;
    s.pixdim[0] = 1.5f; s.pixdim[1] = 1.5f; s.pixdim[2] = 2.5f;
    s.qoffset[0] = 3; s.qoffset[1] = -4; s.qoffset[2] = 0.5f;
    const std::string path = temp_path("be_float.nii");
    write_file(path, make_nifti(s));

    const ScanVolume vol = read_nifti(path);
    CHECK(vol.info.dataType == "float32");
    CHECK(vol.info.bigEndian);
    CHECK(vol.info.voxelSize.eq(openvdb::Vec3d(1.5, 1.5, 2.5)));
    CHECK(vol.info.origin.eq(openvdb::Vec3d(3, -4, 0.5)));
    check_world_values(vol, s, [](int i, int j, int k) { return openvdb::Vec3d(1.5 * i + 3, 1.5 * j - 4, 2.5 * k + 0.5); });
}

TEST_CASE("NIfTI other data types, no transform code, and gzip", "[scan_io]")
{
    for (int16_t dt : {int16_t(2), int16_t(64), int16_t(512)}) {
        NiftiSpec s;
        s.datatype = dt;
        s.bitpix = dt == 2 ? 8 : dt == 64 ? 64 : 16;
        s.pixdim[0] = 0.5f; s.pixdim[1] = 0.75f; s.pixdim[2] = 1.25f;
        s.nz = 2; // pattern stays below 256 for uint8
        const std::string path = temp_path("type" + std::to_string(dt) + ".nii.gz");
        write_file(path, make_nifti(s), /*gzip=*/true);
        const ScanVolume vol = read_nifti(path);
        CHECK(vol.info.dataType == (dt == 2 ? "uint8" : dt == 64 ? "float64" : "uint16"));
        CHECK(vol.info.voxelSize.eq(openvdb::Vec3d(0.5, 0.75, 1.25)));
        CHECK(vol.info.origin.eq(openvdb::Vec3d(0)));
        check_world_values(vol, s, [](int i, int j, int k) { return openvdb::Vec3d(0.5 * i, 0.75 * j, 1.25 * k); });
    }
}

TEST_CASE("NIfTI flipped and permuted axes keep world positions exact", "[scan_io]")
{
    // Radiological storage: x runs against i; and y comes from k, z from j (a permutation).
    NiftiSpec s;
    s.sform = 2;
    float srow[3][4] = {{-2, 0, 0, 20}, {0, 0, 3, -6}, {0, 1.5f, 0, 1}};
    std::memcpy(s.srow, srow, sizeof srow);
    const std::string path = temp_path("flipped.nii");
    write_file(path, make_nifti(s));
    const ScanVolume vol = read_nifti(path);
    CHECK(vol.info.axisOfFile == std::array<int, 3>{{0, 2, 1}});
    CHECK(vol.info.flipped == std::array<bool, 3>{{true, false, false}});
    CHECK(vol.info.voxelSize.eq(openvdb::Vec3d(2, 3, 1.5)));
    CHECK(vol.info.origin.eq(openvdb::Vec3d(20 - 2 * 4, -6, 1)));
    check_world_values(vol, s, [](int i, int j, int k) { return openvdb::Vec3d(20 - 2 * i, 3 * k - 6, 1.5 * j + 1); });
}

TEST_CASE("NIfTI oblique matrix keeps its rotation in an affine map", "[scan_io]")
{
    NiftiSpec s;
    s.sform = 1;
    const double c = std::cos(0.3), sn = std::sin(0.3);
    float srow[3][4] = {{float(c), float(-sn), 0, 4}, {float(sn), float(c), 0, -2}, {0, 0, 1, 1}};
    std::memcpy(s.srow, srow, sizeof srow);
    const std::string path = temp_path("oblique.nii");
    write_file(path, make_nifti(s));
    const ScanVolume vol = read_nifti(path);
    CHECK(vol.info.oblique);
    CHECK(vol.grid->transform().mapType() == openvdb::math::AffineMap::mapType());
    CHECK(vol.info.voxelSize.eq(openvdb::Vec3d(1, 1, 1), 1e-6));
    check_world_values(vol, s, [&](int i, int j, int k) {
        return openvdb::Vec3d(c * i - sn * j + 4, sn * i + c * j - 2, k + 1);
    });
}

TEST_CASE("NIfTI bad files are InputErrors", "[scan_io]")
{
    CHECK_THROWS_AS(read_nifti(temp_path("does_not_exist.nii")), InputError);

    const std::string garbage = temp_path("garbage.nii");
    write_file(garbage, std::vector<unsigned char>(400, 'x'));
    CHECK_THROWS_AS(read_nifti(garbage), InputError);
    CHECK_THROWS_AS(read_scan(garbage), InputError);

    NiftiSpec t;
    t.truncateData = 10;
    const std::string truncated = temp_path("truncated.nii");
    write_file(truncated, make_nifti(t));
    CHECK_THROWS_AS(read_nifti(truncated), InputError);

    NiftiSpec rgb;
    rgb.datatype = 128; // DT_RGB24
    rgb.bitpix = 24;
    const std::string rgbPath = temp_path("rgb.nii");
    write_file(rgbPath, make_nifti(rgb));
    CHECK_THROWS_AS(read_nifti(rgbPath), InputError);

    try {
        read_nifti(garbage);
        FAIL("no exception");
    } catch (const InputError& e) {
        const std::string msg = e.what();
        CHECK(msg.find("garbage.nii") != std::string::npos);
        CHECK(msg.find('\n') == std::string::npos);
    }
}

namespace {

struct InrSpec
{
    int nx = 4, ny = 3, nz = 2, vdim = 1;
    std::string type = "float";
    int bits = 32;
    std::string cpu = "decm";
    std::string extra;            // more header lines
    bool omitZdim = false;
    size_t truncateData = 0;
    std::string magic = "#INRIMAGE-4#{";
};

std::vector<unsigned char> make_inr(const InrSpec& s)
{
    std::string head = s.magic + "\nXDIM=" + std::to_string(s.nx) + "\nYDIM=" + std::to_string(s.ny) + "\n";
    if (!s.omitZdim) head += "ZDIM=" + std::to_string(s.nz) + "\n";
    head += "VDIM=" + std::to_string(s.vdim) + "\nTYPE=" + s.type + "\nPIXSIZE=" + std::to_string(s.bits) +
            " bits\nCPU=" + s.cpu + "\n" + s.extra;
    const std::string tail = "##}\n";
    head += std::string(256 - head.size() - tail.size(), '\n') + tail;
    REQUIRE(head.size() == 256);
    Bytes b;
    b.big = s.cpu == "sun" || s.cpu == "sgi";
    b.b.assign(head.begin(), head.end());
    for (int k = 0; k < s.nz; ++k)
        for (int j = 0; j < s.ny; ++j)
            for (int i = 0; i < s.nx; ++i) {
                const double v = pattern(i, j, k);
                if (s.type == "float") {
                    if (s.bits == 32) b.append<float>(float(v)); else b.append<double>(v);
                } else if (s.type == "unsigned fixed") {
                    if (s.bits == 8) b.append<uint8_t>(uint8_t(v)); else b.append<uint16_t>(uint16_t(v));
                } else {
                    if (s.bits == 8) b.append<int8_t>(int8_t(v - 100)); else b.append<int16_t>(int16_t(v - 100));
                }
            }
    b.b.resize(b.b.size() - s.truncateData);
    return b.b;
}

} // namespace

TEST_CASE("INR float32 little endian with anisotropic voxels and origin", "[scan_io]")
{
    InrSpec s;
    s.extra = "VX=3.943050\nVY=3.943050\nVZ=3.650790\nTX=1.5\nTY=-2\nTZ=10\n";
    const std::string path = temp_path("aniso.inr");
    write_file(path, make_inr(s));
    const ScanVolume vol = read_scan(path);
    CHECK(vol.info.format == "inr");
    CHECK(vol.info.dataType == "float32");
    CHECK_FALSE(vol.info.bigEndian);
    CHECK(vol.info.dims == std::array<int64_t, 3>{{4, 3, 2}});
    CHECK(vol.info.voxelSize.eq(openvdb::Vec3d(3.943050, 3.943050, 3.650790), 1e-9));
    CHECK(vol.info.origin.eq(openvdb::Vec3d(1.5, -2, 10)));
    CHECK(vol.grid->voxelSize().eq(openvdb::Vec3d(3.943050, 3.943050, 3.650790), 1e-9));
    auto acc = vol.grid->getConstAccessor();
    for (int k = 0; k < s.nz; ++k)
        for (int j = 0; j < s.ny; ++j)
            for (int i = 0; i < s.nx; ++i) CHECK(acc.getValue(openvdb::Coord(i, j, k)) == Approx(pattern(i, j, k)));
    CHECK(vol.info.activeVoxels == size_t(4 * 3 * 2 - 1));
}

TEST_CASE("INR integer types, big endian, and gzip", "[scan_io]")
{
    struct Case { std::string type; int bits; std::string cpu; double offset; const char* name; };
    for (const Case& c : {Case{"unsigned fixed", 16, "sun", 0.0, "uint16"}, Case{"unsigned fixed", 8, "pc", 0.0, "uint8"},
                          Case{"signed fixed", 16, "sgi", -100.0, "int16"}, Case{"signed fixed", 8, "alpha", -100.0, "int8"},
                          Case{"float", 64, "sun", 0.0, "float64"}}) {
        InrSpec s;
        s.type = c.type;
        s.bits = c.bits;
        s.cpu = c.cpu;
        s.nz = 1; // keep values within 8 bits
        const std::string path = temp_path(std::string("int_") + c.name + ".inr.gz");
        write_file(path, make_inr(s), /*gzip=*/true);
        const ScanVolume vol = read_inr(path);
        CHECK(vol.info.dataType == c.name);
        CHECK(vol.info.bigEndian == (c.cpu == "sun" || c.cpu == "sgi"));
        auto acc = vol.grid->getConstAccessor();
        for (int j = 0; j < s.ny; ++j)
            for (int i = 0; i < s.nx; ++i)
                CHECK(acc.getValue(openvdb::Coord(i, j, 0)) == Approx(pattern(i, j, 0) + c.offset));
    }
}

TEST_CASE("INR bad files are InputErrors", "[scan_io]")
{
    auto expect_error = [](const InrSpec& s, const std::string& name) {
        const std::string path = temp_path(name);
        write_file(path, make_inr(s));
        CHECK_THROWS_AS(read_inr(path), InputError);
    };
    CHECK_THROWS_AS(read_inr(temp_path("missing.inr")), InputError);
    InrSpec magic; magic.magic = "#INRIMAGE-3#{";
    expect_error(magic, "magic.inr");
    InrSpec nodim; nodim.omitZdim = true;
    expect_error(nodim, "nodim.inr");
    InrSpec truncated; truncated.truncateData = 1;
    expect_error(truncated, "truncated.inr");
    InrSpec vector; vector.vdim = 3;
    expect_error(vector, "vector.inr");
    InrSpec type; type.type = "packed";
    expect_error(type, "type.inr");
    InrSpec cpu; cpu.cpu = "vax";
    expect_error(cpu, "cpu.inr");
    InrSpec voxel; voxel.extra = "VX=0\n";
    expect_error(voxel, "voxel.inr");
    // No terminator at all.
    const std::string noEnd = temp_path("noend.inr");
    const std::string text = "#INRIMAGE-4#{\nXDIM=2\nYDIM=2\nZDIM=2\n";
    write_file(noEnd, std::vector<unsigned char>(text.begin(), text.end()));
    CHECK_THROWS_AS(read_inr(noEnd), InputError);
}

TEST_CASE("is_scan_path and read_scan dispatch", "[scan_io]")
{
    CHECK(is_scan_path("a/b/brain.nii.gz"));
    CHECK(is_scan_path("BRAIN.NII"));
    CHECK(is_scan_path("x.hdr"));
    CHECK(is_scan_path("skull.inr"));
    CHECK(is_scan_path("skull.inr.gz"));
    CHECK(is_scan_path("ct.nrrd"));
    CHECK(is_scan_path("ct.mha"));
    CHECK_FALSE(is_scan_path("volume.vdb"));
    CHECK(is_scan_path(vdb_isofit::test::temp_dir())); // a folder: a DICOM series
    // A name that says nothing: the content decides.
    InrSpec s;
    const std::string inr = temp_path("no_extension_inr");
    write_file(inr, make_inr(s));
    CHECK(is_scan_path(inr));
    CHECK(read_scan(inr).info.format == "inr");
    NiftiSpec n;
    const std::string renamed = temp_path("with_extension.nii");
    write_file(renamed, make_nifti(n));
    CHECK(read_scan(renamed).info.format == "nifti1");
    const std::string other = temp_path("other.bin");
    write_file(other, std::vector<unsigned char>(64, 7));
    CHECK_THROWS_AS(read_scan(other), InputError);
}
