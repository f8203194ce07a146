/// Bounded reading of DICOM files (dicom_check.h): a DICOM file cut short anywhere is one InputError, never
/// an abort of the process by GDCM's asserts (this test process would die with it).

#include "scan_fixtures.h"

#include "vdb_isofit/dicom_check.h"
#include "vdb_isofit/errors.h"
#include "vdb_isofit/scan_io.h"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

using namespace vdb_isofit;
using namespace vdb_isofit::test;
namespace fs = std::filesystem;

namespace {

std::vector<unsigned char> bytes_of(const fs::path& p)
{
    std::ifstream in(p, std::ios::binary);
    return std::vector<unsigned char>(std::istreambuf_iterator<char>(in), {});
}

void write_bytes(const fs::path& p, const std::vector<unsigned char>& b, size_t n)
{
    std::ofstream(p, std::ios::binary).write(reinterpret_cast<const char*>(b.data()), std::streamsize(n));
}

std::string message_of(const std::vector<unsigned char>& b)
{
    try {
        check_dicom_bytes(b.data(), b.size(), "x.dcm");
    } catch (const InputError& e) {
        return e.what();
    }
    return "";
}

/// Little-endian writers for hand-made streams.
struct Stream
{
    std::vector<unsigned char> b;
    void u16(unsigned v) { b.push_back(uint8_t(v)), b.push_back(uint8_t(v >> 8)); }
    void u32(uint32_t v) { u16(v & 0xFFFF), u16(v >> 16); }
    void tag(unsigned g, unsigned e) { u16(g), u16(e); }
    void text(const std::string& s) { b.insert(b.end(), s.begin(), s.end()); }
    /// preamble, DICM, and a meta group holding the transfer syntax `ts`
    void meta(const std::string& ts)
    {
        b.assign(128, 0);
        text("DICM");
        std::string v = ts;
        if (v.size() % 2) v.push_back('\0');
        tag(2, 0), text("UL"), u16(4), u32(uint32_t(8 + v.size()));
        tag(2, 0x10), text("UI"), u16(unsigned(v.size())), text(v);
    }
};

} // namespace

TEST_CASE("a GDCM-written DICOM file cut at any length is one InputError", "[dicom_check][scan_formats]")
{
    Scan s;
    s.n[0] = 8, s.n[1] = 8, s.n[2] = 6;
    const fs::path dir = tmp_dir("dicom_cut");
    const fs::path good = write_dicom_file(s, dir / "good.dcm");
    const std::vector<unsigned char> all = bytes_of(good);
    REQUIRE(all.size() > 1200);
    CHECK(looks_like_dicom(all.data(), all.size()));
    CHECK(message_of(all).empty());
    REQUIRE(read_scan(good.string()).grid);
    // Every length through the meta group and the data set's elements (GDCM aborted on 338 of the first
    // 1400 cut lengths of such a file before the walk), then the pixel data in steps.
    const fs::path cut = dir / "cut.dcm";
    size_t refused = 0, tried = 0;
    std::vector<size_t> lengths;
    for (size_t n = 0; n < 1200; ++n) lengths.push_back(n);
    for (size_t n = 1200; n < all.size(); n += 97) lengths.push_back(n);
    for (size_t n : lengths) {
        write_bytes(cut, all, n);
        ++tried;
        try {
            read_scan(cut.string());
        } catch (const InputError& e) {
            ++refused;
            // once "DICM" is there the message says what the file is
            if (n >= 132) {
                INFO("cut at " << n << ": " << e.what());
                CHECK(std::string(e.what()).find("truncated") != std::string::npos);
            }
        }
    }
    CHECK(refused == tried);
}

TEST_CASE("a DICOM folder with one slice cut inside its meta information is refused, naming the file",
          "[dicom_check][scan_formats]")
{
    Scan s;
    s.n[0] = 8, s.n[1] = 8, s.n[2] = 5;
    const fs::path dir = tmp_dir("dicom_cut_series");
    write_dicom_series(s, dir / "series", identity_order(s.n[2]));
    std::vector<fs::path> files;
    for (const auto& f : fs::directory_iterator(dir / "series")) files.push_back(f.path());
    std::sort(files.begin(), files.end());
    REQUIRE(files.size() == 5);
    const std::vector<unsigned char> b = bytes_of(files[2]);
    write_bytes(files[2], b, 200); // inside the File Meta Information (GDCM asserted there)
    try {
        read_scan((dir / "series").string());
        FAIL("read without an error");
    } catch (const InputError& e) {
        const std::string m = e.what();
        INFO(m);
        CHECK(m.find(files[2].filename().string()) != std::string::npos);
        CHECK(m.find("truncated") != std::string::npos);
    }
}

TEST_CASE("the DICOM walk: sequences, items and encapsulated pixel data must end before the file does",
          "[dicom_check]")
{
    SECTION("implicit VR: a sequence of undefined length and its item")
    {
        Stream d;
        d.meta("1.2.840.10008.1.2");
        d.tag(0x0008, 0x1140), d.u32(0xFFFFFFFF);     // sequence, undefined length
        d.tag(0xFFFE, 0xE000), d.u32(0xFFFFFFFF);     // item, undefined length
        d.tag(0x0008, 0x1150), d.u32(4), d.text("1.2");
        d.b.push_back(0);
        const size_t beforeDelimiters = d.b.size();
        d.tag(0xFFFE, 0xE00D), d.u32(0);              // item delimitation
        d.tag(0xFFFE, 0xE0DD), d.u32(0);              // sequence delimitation
        d.tag(0x0010, 0x0010), d.u32(2), d.text("AB");
        CHECK(message_of(d.b).empty());
        std::vector<unsigned char> cut(d.b.begin(), d.b.begin() + long(beforeDelimiters));
        CHECK(message_of(cut).find("without its delimiter") != std::string::npos);
        cut.assign(d.b.begin(), d.b.begin() + long(beforeDelimiters + 8)); // item closed, sequence not
        CHECK(message_of(cut).find("without its delimiter") != std::string::npos);
    }
    SECTION("explicit VR: a value longer than the file, a defined-length sequence with an item beyond it")
    {
        Stream d;
        d.meta("1.2.840.10008.1.2.1");
        d.tag(0x0010, 0x0010), d.text("PN"), d.u16(40), d.text("AB"); // 40 announced, 2 there
        CHECK(message_of(d.b).find("(0010,0010)'s value of 40 bytes") != std::string::npos);
        Stream q;
        q.meta("1.2.840.10008.1.2.1");
        q.tag(0x0008, 0x1140), q.text("SQ"), q.u16(0), q.u32(8 + 4); // sequence of 12 bytes
        q.tag(0xFFFE, 0xE000), q.u32(20);                            // an item of 20 in it
        q.b.resize(q.b.size() + 40, 0);
        CHECK(message_of(q.b).find("beyond its sequence") != std::string::npos);
    }
    SECTION("encapsulated pixel data: fragments up to the sequence delimiter")
    {
        Stream d;
        d.meta("1.2.840.10008.1.2.4.50"); // JPEG baseline: explicit VR little endian, encapsulated
        d.tag(0x7FE0, 0x0010), d.text("OB"), d.u16(0), d.u32(0xFFFFFFFF);
        d.tag(0xFFFE, 0xE000), d.u32(0);                             // basic offset table
        d.tag(0xFFFE, 0xE000), d.u32(6), d.text("JPEG..");           // a fragment
        const size_t open = d.b.size();
        d.tag(0xFFFE, 0xE0DD), d.u32(0);
        CHECK(message_of(d.b).empty());
        std::vector<unsigned char> cut(d.b.begin(), d.b.begin() + long(open));
        CHECK(message_of(cut).find("without its delimiter") != std::string::npos);
    }
    SECTION("the meta group's length beyond the file, and meta information alone")
    {
        Stream d;
        d.meta("1.2.840.10008.1.2.1");
        CHECK(message_of(d.b).find("the data set after the File Meta Information") != std::string::npos);
        d.b[140] = uint8_t(d.b[140] + 100); // (0002,0000) now announces 100 bytes more than the group has
        d.tag(0x0010, 0x0010), d.text("PN"), d.u16(2), d.text("AB");
        CHECK(message_of(d.b).find("the File Meta Information of") != std::string::npos);
    }
    SECTION("values GDCM asserts on: an orientation that is not 6 numbers, Samples per Pixel beyond 4, a "
            "sequence delimiter inside an item")
    {
        auto with = [](const std::string& iop, unsigned spp) {
            Stream d;
            d.meta("1.2.840.10008.1.2");
            d.tag(0x0020, 0x0037), d.u32(uint32_t(iop.size())), d.text(iop);
            d.tag(0x0028, 0x0002), d.u32(2), d.u16(spp);
            return message_of(d.b);
        };
        CHECK(with("1\\0\\0\\0\\1\\0 ", 1).empty());
        CHECK(with("1\\0\\0\\0\\1\\0\\", 1).find("not 6 numbers") != std::string::npos);
        CHECK(with("1\\0\\0\\0\\1 ", 1).find("not 6 numbers") != std::string::npos);
        CHECK(with("1\\0\\0\\0\\1\\x ", 1).find("not 6 numbers") != std::string::npos);
        CHECK(with("1\\0\\0\\0\\1\\0 ", 0).find("Samples per Pixel is 0") != std::string::npos);
        CHECK(with("1\\0\\0\\0\\1\\0 ", 3).empty());
        CHECK(with("1\\0\\0\\0\\1\\0 ", 9).find("Samples per Pixel is 9") != std::string::npos);
        Stream q;
        q.meta("1.2.840.10008.1.2");
        q.tag(0x0008, 0x1140), q.u32(0xFFFFFFFF);
        q.tag(0xFFFE, 0xE000), q.u32(0xFFFFFFFF);
        q.tag(0xFFFE, 0xE0DD), q.u32(0); // the sequence's delimiter where the item's belongs
        q.tag(0xFFFE, 0xE0DD), q.u32(0);
        CHECK(message_of(q.b).find("inside an item") != std::string::npos);
    }
    SECTION("what the walk does not know ends the walk, not the read; other formats are not walked")
    {
        Stream d;
        d.meta("1.2.840.10008.1.2.1");
        d.tag(0x0009, 0x0010), d.b.push_back('a'), d.b.push_back('b'), d.u16(2); // not a VR
        CHECK(message_of(d.b).empty());
        d.meta("1.2.840.10008.1.2.1.99"); // deflated: the data set is not walked
        d.text("deflated bytes");
        CHECK(message_of(d.b).empty());
        const std::string nrrd = "NRRD0004\ntype: short\n";
        const std::vector<unsigned char> n(nrrd.begin(), nrrd.end());
        CHECK_FALSE(looks_like_dicom(n.data(), n.size()));
        CHECK(message_of(n).empty());
    }
}
