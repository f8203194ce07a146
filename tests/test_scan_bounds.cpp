/// @file test_scan_bounds.cpp
/// Bounded reading of the ITK formats (scan_bounds.h): every layout ITK writes (NRRD and MetaImage,
/// attached and detached data, raw and compressed) still reads, the same files cut short are refused by
/// the size check before ITK allocates, and hostile headers (sizes far beyond the file, a data file that
/// is a device, a CompressedDataSize beyond the file) end in one InputError naming what the header
/// announced and what the file holds.
#include "helpers.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/scan_io.h"

#include <itkImage.h>
#include <itkImageFileWriter.h>
#include <itkMetaImageIO.h>
#include <itkNrrdImageIO.h>

#include <catch2/catch.hpp>

#include <zlib.h>

#include <cstring>
#include <sys/stat.h>
#include <filesystem>
#include <fstream>
#include <functional>

using namespace vdb_isofit;
using vdb_isofit::test::temp_path;
namespace fs = std::filesystem;

namespace {

using ImageS3 = itk::Image<int16_t, 3>;

/// 20x16x12 int16, a ramp with noise-like variation (compresses, but not to nothing).
ImageS3::Pointer ramp_image()
{
    auto img = ImageS3::New();
    ImageS3::RegionType region;
    region.SetSize({{20, 16, 12}});
    img->SetRegions(region);
    img->Allocate();
    for (int k = 0; k < 12; ++k)
        for (int j = 0; j < 16; ++j)
            for (int i = 0; i < 20; ++i) img->SetPixel({{i, j, k}}, int16_t((i * 37 + j * 11 + k * 101) % 997));
    return img;
}

template<typename IO>
void write(const std::string& path, bool compress)
{
    auto writer = itk::ImageFileWriter<ImageS3>::New();
    writer->SetImageIO(IO::New());
    writer->SetFileName(path);
    writer->SetUseCompression(compress);
    writer->SetInput(ramp_image());
    writer->Update();
}

/// The whole file.
std::string slurp(const std::string& path)
{
    std::ifstream in(path, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), {});
}

/// The file `path` cut to `size` bytes.
void cut(const std::string& path, uintmax_t size) { fs::resize_file(path, size); }

std::string error_of(const std::string& path)
{
    try {
        read_scan(path);
    } catch (const InputError& e) {
        return e.what();
    }
    return "";
}

/// One file of a table test: its name, its bytes, and what reading it gives ("" = it reads; else a part
/// of the InputError's message).
struct FileCase { std::string name, text, expect; };

/// Writes each case to its own file and reads it: a case that reads must have `dims` and `maxValue` (and
/// pass `more`), any other must end in an InputError holding its text.
void check_files(const std::vector<FileCase>& cases, const std::array<int64_t, 3>& dims, double maxValue,
                 const std::function<void(const ScanVolume&)>& more = {})
{
    for (const auto& c : cases) {
        INFO(c.name);
        const std::string path = temp_path(c.name);
        std::ofstream(path, std::ios::binary) << c.text;
        if (c.expect.empty()) {
            const ScanVolume vol = read_scan(path);
            CHECK(vol.info.dims == dims);
            CHECK(vol.info.maxValue == maxValue);
            if (more) more(vol);
        } else {
            const std::string msg = error_of(path);
            CAPTURE(msg);
            CHECK(msg.find(c.expect) != std::string::npos);
        }
    }
}

} // namespace

TEST_CASE("ITK layouts: attached and detached, raw and compressed, read, and cut short, refused before ITK reads",
          "[scan_bounds]")
{
    struct Case { std::string name; bool nrrd, compress; std::string data; };
    // data: the detached data file ITK writes next to the header ("" = attached).
    const std::vector<Case> cases = {
        {"scan.nrrd", true, false, ""},       {"scanz.nrrd", true, true, ""},
        {"scan.nhdr", true, false, "scan.raw"}, {"scanz.nhdr", true, true, "scanz.raw.gz"},
        {"scan.mha", false, false, ""},       {"scanz.mha", false, true, ""},
        {"scan.mhd", false, false, "scan.raw"}, {"scanz.mhd", false, true, "scanz.zraw"},
    };
    for (const auto& c : cases) {
        INFO(c.name);
        const std::string path = temp_path(c.name);
        if (c.nrrd) write<itk::NrrdImageIO>(path, c.compress);
        else write<itk::MetaImageIO>(path, c.compress);
        const std::string data = c.data.empty() ? path : temp_path(c.data);
        REQUIRE(fs::exists(data));
        const ScanVolume vol = read_scan(path);
        CHECK(vol.info.dims == std::array<int64_t, 3>{{20, 16, 12}});
        CHECK(vol.info.maxValue == 996.0);
        // One byte short (raw) or half the stream gone (compressed): refused, with what it announces.
        const auto size = fs::file_size(data);
        cut(data, c.compress ? size / 2 : size - 1);
        const std::string msg = error_of(path);
        CAPTURE(msg);
        CHECK(msg.find("announces") != std::string::npos);
    }
}

TEST_CASE("hostile ITK headers: sizes beyond the file are refused in a moment, without the allocation",
          "[scan_bounds]")
{
    struct Case { std::string name, text, expect; };
    const std::vector<Case> cases = {
        {"huge.nrrd", "NRRD0004\ntype: float\ndimension: 3\nsizes: 1000 1000 1000\nendian: little\nencoding: raw\n\nxxxx",
         "announces 1000000000 voxels (4000000000 bytes) but its raw data holds only 4 bytes"},
        {"huge_gzip.nrrd", "NRRD0004\ntype: short\ndimension: 3\nsizes: 4000 4000 4000\nendian: little\nencoding: gzip\n\nxxxx",
         "has corrupt gzip data (zlib: incorrect header check, after 0 bytes)"}, // not a deflate stream at all
        {"ascii.nrrd", "NRRD0004\ntype: float\ndimension: 3\nsizes: 100 100 100\nencoding: ascii\n\n1 2 3\n",
         "characters"},
        {"zero.nrrd", "NRRD0004\ntype: float\ndimension: 3\nsizes: 512 512 512\nendian: little\nencoding: raw\ndata file: /dev/zero\n",
         "names the data file '/dev/zero', which is not a regular file"},
        {"list.nrrd", "NRRD0004\ntype: float\ndimension: 3\nsizes: 512 512 512\nendian: little\nencoding: raw\ndata file: LIST 3\n/dev/zero\n",
         "names the data file '/dev/zero', which is not a regular file"},
        {"bzip2.nrrd", "NRRD0004\ntype: float\ndimension: 3\nsizes: 2 2 2\nendian: little\nencoding: bzip2\n\nxx",
         "bzip2-encoded"},
        {"huge.mha", "ObjectType = Image\nNDims = 3\nDimSize = 1000 1000 1000\nElementType = MET_FLOAT\nElementDataFile = LOCAL\nxx",
         "holds only 2 bytes"},
        {"zlib.mha", "ObjectType = Image\nNDims = 3\nDimSize = 1000 1000 1000\nElementType = MET_FLOAT\nCompressedData = True\nCompressedDataSize = 2\nElementDataFile = LOCAL\nxx",
         "has corrupt zlib data"},
        {"compressed_size.mha", "ObjectType = Image\nNDims = 3\nDimSize = 10 10 10\nElementType = MET_FLOAT\nCompressedData = True\nCompressedDataSize = 100000000000\nElementDataFile = LOCAL\nxx",
         "announces 100000000000 bytes of compressed data but holds 2"},
        {"detached.mhd", "ObjectType = Image\nNDims = 3\nDimSize = 512 512 512\nElementType = MET_FLOAT\nElementDataFile = /dev/zero\n",
         "names the data file '/dev/zero', which is not a regular file"},
        // Slice lists and printf patterns: refused (MetaIO passes the pattern to sprintf as the format).
        {"pattern.mhd", "ObjectType = Image\nNDims = 3\nDimSize = 4 4 3\nElementType = MET_SHORT\nElementDataFile = s%s%n%03d.raw 1 3 1\n",
         "names its data as a pattern of slice files ('ElementDataFile = s%s%n%03d.raw 1 3 1')"},
        {"list.mhd", "ObjectType = Image\nNDims = 3\nDimSize = 4 4 3\nElementType = MET_SHORT\nElementDataFile = LIST\n",
         "names its data as a list of slice files (ElementDataFile = LIST), which vdb_isofit does not read; save"},
        // No data file named, or a folder as the data file: MetaIO opened the header's folder and, compressed,
        // asked for a buffer of 2^64 - 1 bytes (mha fuzz target); a size of 0 on an axis holds no volume.
        {"no_file.mhd", "ObjectType = Image\nNDims = 3\nDimSize = 4 4 3\nElementType = MET_SHORT\nElementDataFile = \n",
         "has an empty ElementDataFile line (no data file)"},
        {"folder.mhd", "ObjectType = Image\nNDims = 3\nDimSize = 4 4 3\nElementType = MET_SHORT\nElementDataFile = .\n",
         "/.', which is a folder"},
        {"folder.nhdr", "NRRD0004\ntype: short\ndimension: 3\nsizes: 4 4 3\nendian: little\nencoding: raw\ndata file: .\n",
         "/.', which is a folder"},
        {"zero_size.mha", "ObjectType = Image\nNDims = 3\nDimSize = 0 4 3\nElementType = MET_ULONG\nCompressedData = True\nElementDataFile = LOCAL\nxx",
         "announces a volume of 0 x 4 x 3 voxels, which holds none"},
    };
    for (const auto& c : cases) {
        INFO(c.name);
        const std::string path = temp_path(c.name);
        std::ofstream(path, std::ios::binary) << c.text;
        const std::string msg = error_of(path);
        CAPTURE(msg);
        CHECK(msg.find(c.expect) != std::string::npos);
    }
}

namespace {

/// `bytes` as one gzip member (zlib's deflate with a gzip wrapper).
std::string gzip(const std::string& bytes)
{
    z_stream z{};
    REQUIRE(deflateInit2(&z, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) == Z_OK);
    std::string out(deflateBound(&z, uLong(bytes.size())) + 32, '\0');
    z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(bytes.data()));
    z.avail_in = uInt(bytes.size());
    z.next_out = reinterpret_cast<Bytef*>(out.data());
    z.avail_out = uInt(out.size());
    REQUIRE(deflate(&z, Z_FINISH) == Z_STREAM_END);
    out.resize(out.size() - z.avail_out);
    deflateEnd(&z);
    return out;
}

} // namespace

TEST_CASE("NRRD lists and patterns of data files: read file by file, hostile patterns refused before ITK reads",
          "[scan_bounds]")
{
    // 4 x 4 x 3 uchar, one 16-byte slice per file, 20 voxels at 200: the same voxels through every layout.
    std::string voxels(48, '\0');
    for (int i = 10; i < 30; ++i) voxels[size_t(i)] = char(200);
    for (int k = 0; k < 3; ++k) {
        std::ofstream(temp_path("s0" + std::to_string(k + 1) + ".raw"), std::ios::binary) << voxels.substr(size_t(16 * k), 16);
        std::ofstream(temp_path("t" + std::to_string(11 - 2 * k) + "%.raw"), std::ios::binary) << voxels.substr(size_t(16 * k), 16);
    }
    const std::string head = "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4 4 3\nencoding: raw\n";
    const std::string one = temp_path("one.nrrd");
    std::ofstream(one, std::ios::binary) << head << "\n" << voxels;
    const ScanVolume ref = read_scan(one);
    REQUIRE(ref.grid->activeVoxelCount() == 20);
    const std::vector<FileCase> cases = {
        {"pattern.nhdr", head + "data file: s%02d.raw 1 3 1\n", ""},
        {"pattern_down.nhdr", head + "data file: t%d%%.raw 11 7 -2\n", ""}, // "%%": a '%' in the names
        {"list.nhdr", head + "data file: LIST\ns01.raw\ns02.raw\ns03.raw\n", ""},
        {"list_crlf.nhdr", head + "data file: LIST\r\ns01.raw\r\ns02.raw\r\ns03.raw\r\n", ""},
        // ITK 5.2's teem hands the name to sprintf as the format, into a buffer of its length + 10 (found
        // reading teem's code after the nrrd fuzz target's abort; in the Release CLI these aborted: "%n in
        // writable segment", "malloc(): corrupted top size", or crashed reading stray pointers for %s).
        {"percent_n.nhdr", head + "data file: a%d%n 1 3 1\n", "whose name holds a '%' other than one %d"},
        {"wide.nhdr", head + "data file: a%9999d 1 3 1\n", "whose name holds a '%' other than one %d"},
        {"percent_s.nhdr", head + "data file: a%d%s%s%s 1 3 1\n", "whose name holds a '%' other than one %d"},
        {"trailing_percent.nhdr", head + "data file: a%d% 1 3 1\n", "whose name holds a '%' other than one %d"},
        {"width_99.nhdr", head + "data file: s%99d.raw 1 3 1\n", "gets a longer name than ITK's reader holds"},
        // teem counts the files in an int loop that never ends (ITK's header read hung).
        {"int_max.nhdr", head + "data file: s%d.raw 0 2147483647 1\n", "without three whole numbers from -10^9 to 10^9"},
        {"many.nhdr", head + "data file: s%d.raw 0 999999999 1\n", "which names 1000000000 files (100000 at most)"},
        {"step_0.nhdr", head + "data file: s%d.raw 1 3 0\n", "whose step does not lead from the first number to the last"},
        {"backwards.nhdr", head + "data file: s%d.raw 3 1 1\n", "whose step does not lead from the first number to the last"},
        {"missing.nhdr", head + "data file: s%02d.raw 1 4 1\n", "s04.raw', which does not exist or cannot be opened"},
        {"list_gap.nhdr", head + "data file: LIST\ns01.raw\n\ns02.raw\n", "with an empty line among the names"},
        {"list_dev.nhdr", head + "data file: LIST\ns01.raw\n/dev/zero\ns03.raw\n", "'/dev/zero', which is not a regular file"},
        {"list_folder.nhdr", head + "data file: LIST\ns01.raw\n.\ns03.raw\n", "/.', which is a folder"},
        // teem quotes a listed name it cannot open into its 1 KB message buffer.
        {"list_long_name.nhdr", head + "data file: LIST\ns01.raw\n" + std::string(600, 'n') + "\ns03.raw\n",
         "with a name of 600 bytes (512 at most)"},
    };
    check_files(cases, {{4, 4, 3}}, 200.0, [&](const ScanVolume& vol) {
        // the voxels of the single file, one by one
        CHECK(vol.grid->activeVoxelCount() == 20);
        CHECK(vol.grid->transform() == ref.grid->transform());
        auto a = vol.grid->getConstAccessor();
        auto r = ref.grid->getConstAccessor();
        int differ = 0;
        for (int k = -2; k < 6; ++k)
            for (int j = -6; j < 8; ++j)
                for (int i = -6; i < 8; ++i) differ += a.getValue({i, j, k}) != r.getValue({i, j, k});
        CHECK(differ == 0);
    });
    // A pipe as the data file: refused without opening it (teem's open would wait for a writer).
    const std::string fifo = temp_path("slices.fifo");
    REQUIRE(mkfifo(fifo.c_str(), 0600) == 0);
    const std::string path = temp_path("fifo.nhdr");
    std::ofstream(path, std::ios::binary) << head << "data file: slices.fifo\n";
    CHECK(error_of(path).find("slices.fifo', which is not a regular file") != std::string::npos);
}

TEST_CASE("NRRD header lines: fields over 512 bytes refused before teem quotes them, long comments and "
          "key/value pairs read, a name's format the only one tried", "[scan_bounds]")
{
    const std::string voxels(48, char(9));
    auto nrrd = [&](const std::string& extra) {
        return "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4 4 3\n" + extra + "encoding: raw\n\n" + voxels;
    };
    const std::vector<FileCase> cases = {
        {"comment.nrrd", nrrd("# " + std::string(3000, 'c') + "\n"), ""},
        {"keyvalue.nrrd", nrrd("note:=" + std::string(3000, 'v') + "\n"), ""},
        {"comment_nul.nrrd", nrrd("# c" + std::string(1, '\0') + std::string(2000, 'c') + "\n"),
         "has a NRRD header line of 2004 bytes (line 5: '# c\\x00"},
        {"field_512.nrrd", nrrd("content: " + std::string(512 - 9, 'x') + "\n"), ""},
        {"field_513.nrrd", nrrd("content: " + std::string(513 - 9, 'x') + "\n"),
         "has a NRRD header line of 513 bytes (line 5: 'content: xxxxxxxxxxxxxxx...'); fields longer than 512"},
        {"junk_line.nrrd", nrrd(std::string(2000, 'I') + "\n"), "has a NRRD header line of 2000 bytes (line 5"},
        // A NUL does not end the line teem quotes (nrrd fuzz target): the whole line counts.
        {"nul.nrrd", nrrd("content: x" + std::string(1, '\0') + std::string(2000, 'y') + "\n"),
         "has a NRRD header line of 2011 bytes (line 5: 'content: x\\x00yyyyyyyyyyyyy...')"},
        {"meta.mha", "ObjectType = Image\nNDims = 3\nDimSize = 4 4 3\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n" + voxels, ""},
        {"meta_named_nrrd.nrrd", "ObjectType = Image\nNDims = 3\nDimSize = 4 4 3\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n" + voxels,
         "is named as a NRRD file but its content does not start as one does"},
        {"nrrd_named_mha.mha", nrrd(""), "is named as a MetaImage file but its content does not start as one does"},
    };
    check_files(cases, {{4, 4, 3}}, 9.0);
}

TEST_CASE("NRRD line and byte skips: honoured where teem reads the data, refused where they cannot hold",
          "[scan_bounds]")
{
    // 60 floats, 20 of them 100: the same block read through each layout, or the named error.
    std::string voxels(240, '\0');
    const float hundred = 100.0f;
    for (int i = 20; i < 40; ++i) std::memcpy(&voxels[size_t(4 * i)], &hundred, 4);
    auto header = [](const std::string& encoding, const std::string& extra) {
        return "NRRD0004\ntype: float\ndimension: 3\nsizes: 5 4 3\nendian: little\nencoding: " + encoding + "\n" +
               extra + "\n";
    };
    const std::vector<FileCase> cases = {
        {"skip_raw.nrrd", header("raw", "line skip: 2\nbyte skip: 4\n") + "junk line\nmore\nABCD" + voxels, ""},
        {"skip_gzip.nrrd", header("gzip", "line skip: 1\nbyte skip: 8\n") + "skip me\n" + gzip("12345678" + voxels), ""},
        {"skip_end.nrrd", header("raw", "byte skip: -1\n") + "some bytes before the data" + voxels, ""},
        {"skip_gzip_short.nrrd", header("gzip", "byte skip: 100\n") + gzip(voxels),
         "(240 bytes after a byte skip of 100) but its gzip data holds only 240"},
        {"skip_gzip_end.nrrd", header("gzip", "byte skip: -1\n") + gzip(voxels), "'byte skip: -1'"},
        // teem takes -2 as 4294967294 and refuses the file while ITK reads its header, before this check
        {"skip_negative.nrrd", header("raw", "line skip: -2\n") + voxels, "skipping line 2 of 4294967294"},
    };
    check_files(cases, {{5, 4, 3}}, 100.0);
}

TEST_CASE("fuzz findings: a gzip stream whose check value fails, a runaway NDims, a NUL in a data file name: "
          "one InputError before ITK reads", "[scan_bounds]")
{
    // The NRRD one: ITK's gzip reader (teem) failed on it and leaked its open stream (56 KB per file); the
    // first MetaImage one kept MetaIO's header parser busy past 20 s. The files are the fuzzers' own.
    const fs::path dir = fs::path(VDB_ISOFIT_SOURCE_DIR) / "tests" / "fuzz" / "regressions";
    struct Case { std::string file, expect; };
    const std::vector<Case> cases = {
        {"nrrd_gzip_bad_crc_teem_leak.nrrd", "has corrupt gzip data (zlib: incorrect data check, after 240 bytes)"},
        // The same leak (CI's nrrd fuzz run, seed 1, after 20,122 executions): a stream cut inside its check
        // value after all 240 bytes of voxels; teem reads the check value at the stream's end and fails.
        {"nrrd_gzip_cut_in_check_value_teem_leak.nrrd", "has gzip data that ends inside its stream (after 240 bytes"},
        // "lineskip: 1 9 1" (teem reads the first number) before gzip data without a line break: teem started
        // its stream elsewhere, failed and leaked it (CI's nrrd fuzz run at 62e9769, after 5,750 executions).
        {"nrrd_gzip_line_skip_teem_leak.nrrd", "skips 1 lines ('line skip') before its data, but its data holds only 0"},
        {"mha_ndims_4e29_metaio_hang.mha", "'NDims = 444444444444444444444444444443', which is not a dimension count from 1 to 10"},
        // ElementDataFile "LOC'<NUL>...%&...": MetaIO's file "LOC'" (missing; MetaIO leaked its ifstream).
        // (The fuzzer's file also repeats records, refused first since; "_deduplicated" keeps each once.)
        {"mha_data_file_nul_in_name_metaio_leak.mha", "has the MetaImage header line 'ElementSpacing = ...' twice"},
        {"mha_data_file_nul_in_name_metaio_leak_deduplicated.mha", "/LOC'', which does not exist or cannot be opened"},
        // "ElementDataFile\r<bytes> = Tr<bytes>": to MetaIO the (missing) file "Tr..."; the same leak.
        {"mha_data_file_name_after_cr_metaio_leak.mha", "/Tr\\x91"},
        // "ElementDataFile = LOCOAL" with "DimSize = 0 4 3": no bytes announced, so the size bound passed
        // and MetaIO leaked its ifstream on the failed open; a size of 0 is refused first since (the open
        // check is the deduplicated NUL case's above).
        {"mha_missing_data_file_zero_voxels_metaio_leak.mha", "announces a volume of 0 x 4 x 3 voxels, which holds none"},
        // "ElementDataFile = LOCA%": a slice pattern to MetaIO, which leaked its stream and word list (9.3 KB)
        // when the slice was missing; refused before ITK reads.
        {"mha_data_file_pattern_metaio_leak.mha", "has the MetaImage header line 'DimSize = ...' twice"},
        {"mha_data_file_pattern_metaio_leak_deduplicated.mha",
         "names its data as a pattern of slice files ('ElementDataFile = LOCA%')"},
        // A header record whose name is longer than MetaIO's char[255] (strcpy in MET_InitReadField):
        // glibc's fortify check aborted the process.
        {"mha_field_name_261_bytes_metaio_strcpy_overflow.mha", "has a MetaImage header line whose name is "},
        // "NDims = 3", "DimSize = 54 4 3", then "NDims = 4" and ASCII data: ITK got a fourth size MetaIO never
        // set, and MetaIO wrote its voxels past ITK's buffer ("free(): invalid pointer" in Release).
        {"mha_ndims_twice_ascii_write_past_itk_buffer.mha", "has the MetaImage header line 'NDims = ...' twice"},
        // "ElementDataFile = <CR>LOCAL": to MetaIO (which strips white space at a value's end only) the
        // missing file "<CR>LOCAL"; it leaked its ifstream on the failed open.
        {"mha_data_file_leading_cr_metaio_leak.mha", "/\\x0dLOCAL', which does not exist or cannot be opened"},
        // "ElementDataFile <NUL>...= LOCAL": a blank before NULs ends MetaIO's name, which is then no
        // ElementDataFile; it read on to a second header's "ElementDataFile = LOCHL" and leaked its ifstream
        // (CI's mha fuzz run, seed 1, at a8f3d72); its repeated records are refused first.
        {"mha_data_file_blank_before_nul_metaio_leak.mha", "has the MetaImage header line 'DimSize = ...' twice"},
        // A Name of 300 characters: MetaIO strcpy's it into a char[255] (glibc aborted the process).
        {"mha_name_value_300_chars_metaio_strcpy_overflow.mha", "whose value is 300 characters long"},
        // A value of 503 bytes (NULs in it), after which the split here stopped and MetaIO did not: it read
        // "ElementDataFile = LOCAN", failed to open it and leaked its ifstream (local mha fuzz run, seed 22,
        // after 583,142 executions).
        {"mha_value_503_bytes_then_missing_data_file_metaio_leak.mha", "whose value runs past MetaIO's 499 characters"},
        // A 1161-byte line that is no field: teem quoted it in an error message formatted with vsprintf into
        // a 1 KB stack buffer ("*** stack smashing detected ***" under the fuzzer, glibc's "buffer overflow
        // detected" in Release; local nrrd fuzz run, seed 3, after 522,404 executions).
        {"nrrd_field_line_1161_bytes_teem_message_overflow.nrrd", "has a NRRD header line of 1161 bytes (line 2: 'cont"},
        // Not NRRD content, but "DICM" at byte 128: the content sniffing handed it to GDCM, whose assert
        // aborted the process (local nrrd fuzz run, seed 4); a .nrrd is now read as NRRD only.
        {"nrrd_dicm_at_128_gdcm_assert.nrrd", "is named as a NRRD file but its content does not start as one does"},
        // The same overflow with 7 NULs 48 bytes into the line: teem's line does not end at a NUL (local nrrd
        // fuzz run, seed 13, after 67,382 executions, once the line length was counted up to a NUL).
        {"nrrd_field_line_nul_at_48_teem_message_overflow.nrrd", "has a NRRD header line of 1138 bytes (line 2: 'cont"},
    };
    for (const auto& c : cases) {
        INFO(c.file);
        const std::string path = temp_path(c.file);
        fs::copy_file(dir / c.file, path);
        const std::string msg = error_of(path);
        CAPTURE(msg);
        CHECK(msg.find(c.expect) != std::string::npos);
    }
    // The same check value flipped in a file ITK wrote itself: refused; the file as written: read.
    const std::string good = temp_path("good.nrrd");
    write<itk::NrrdImageIO>(good, true);
    CHECK(read_scan(good).grid);
    std::string bytes = slurp(good);
    bytes[bytes.size() - 8] = char(bytes[bytes.size() - 8] ^ 0x5a); // gzip trailer: CRC-32, then size
    const std::string bad = temp_path("bad_crc.nrrd");
    std::ofstream(bad, std::ios::binary) << bytes;
    CHECK(error_of(bad).find("incorrect data check") != std::string::npos);
    const std::string ndims = temp_path("ndims11.mha");
    std::ofstream(ndims, std::ios::binary)
        << "ObjectType = Image\nNDims = 11\nDimSize = 2 2 2 2 2 2 2 2 2 2 2\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n"
        << std::string(2048, 'x');
    CHECK(error_of(ndims).find("not a dimension count from 1 to 10") != std::string::npos);
}

TEST_CASE("a MetaImage CompressedDataSize short of the stream is refused (MetaIO inflates only that much)",
          "[scan_bounds]")
{
    // MetaIO inflates CompressedDataSize bytes and leaves the rest of ITK's buffer unset: a volume of
    // uninitialized memory (mha fuzz target, seen with valgrind). ITK's own compressed file, its size
    // record cut to a quarter: refused, naming what it announces; as written: read.
    const std::string good = temp_path("written_z.mha");
    write<itk::MetaImageIO>(good, true);
    const std::string bytes = slurp(good);
    CHECK(read_scan(good).grid);
    const std::string key = "CompressedDataSize = ";
    const size_t at = bytes.find(key);
    REQUIRE(at != std::string::npos);
    const size_t eol = bytes.find('\n', at);
    const uint64_t size = std::stoull(bytes.substr(at + key.size(), eol - at - key.size()));
    REQUIRE(size > 100);
    std::string edited = bytes;
    edited.replace(at + key.size(), eol - at - key.size(), std::to_string(size / 4));
    const std::string path = temp_path("short_z.mha");
    std::ofstream(path, std::ios::binary) << edited;
    const std::string msg = error_of(path);
    CAPTURE(msg);
    CHECK(msg.find("announces 3840 voxels (7680 bytes) but its zlib data holds only") != std::string::npos);
    CHECK(msg.find("bytes after decompression") != std::string::npos);
}

TEST_CASE("MetaImage records that come twice are refused before ITK reads", "[scan_bounds]")
{
    // A header ITK wrote, with one of its records repeated: NDims, DimSize, ElementType or the data file
    // line. Each repeat is refused with the record named; the header as written reads.
    const std::string good = temp_path("written.mha");
    write<itk::MetaImageIO>(good, false);
    const std::string bytes = slurp(good);
    CHECK(read_scan(good).grid);
    const size_t data = bytes.find("ElementDataFile");
    REQUIRE(data != std::string::npos);
    for (const std::string line : {"NDims = 4", "DimSize = 20 16 13", "ElementType = MET_UCHAR", "BinaryData = False"}) {
        CAPTURE(line);
        std::string edited = bytes;
        edited.insert(data, line + "\n");
        const std::string path = temp_path("twice.mha");
        std::ofstream(path, std::ios::binary | std::ios::trunc) << edited;
        const std::string name = line.substr(0, line.find(' '));
        CHECK(error_of(path).find("has the MetaImage header line '" + name + " = ...' twice") != std::string::npos);
    }
}

TEST_CASE("MetaImage string records longer than MetaIO's char[255] are refused before ITK reads, 254 read",
          "[scan_bounds]")
{
    // MetaObject::M_Read strcpy's Comment, ObjectType, ObjectSubType and Name (trimmed) into char[255]
    // members: at 255 characters Debian's ITK aborted ("buffer overflow detected"), which no caller can
    // catch. A header ITK wrote itself, with one record inserted (or replaced) before ElementDataFile.
    const std::string good = temp_path("written.mha");
    write<itk::MetaImageIO>(good, false);
    const std::string bytes = slurp(good);
    const size_t ndims = bytes.find("NDims");
    REQUIRE(ndims != std::string::npos);
    for (const std::string name : {"Comment", "ObjectType", "ObjectSubType", "Name"}) {
        for (const size_t length : {254, 255, 400}) {
            CAPTURE(name, length);
            std::string edited = bytes;
            const std::string value(length, 'A');
            if (name == "ObjectType") {
                const size_t at = edited.find("ObjectType = Image");
                REQUIRE(at != std::string::npos);
                edited.replace(at, 18, "ObjectType = " + value + " \t");
            } else {
                edited.insert(ndims, name + " = " + value + "  \r\n");
            }
            const std::string path = temp_path(name + "_" + std::to_string(length) + ".mha");
            std::ofstream(path, std::ios::binary) << edited;
            if (length < 255) {
                // an ObjectType that is not "Image" is ITK's to refuse (typed); the others read
                if (name == "ObjectType") CHECK(error_of(path).find("MetaIO holds 254 at most") == std::string::npos);
                else CHECK(read_scan(path).grid);
            } else {
                const std::string msg = error_of(path);
                CAPTURE(msg);
                CHECK(msg.find("'" + name + " = AAAAAAAAAAAAAAAAAAAAAAAA...' whose value is " +
                               std::to_string(length) + " characters long; ITK's MetaIO holds 254 at most") !=
                      std::string::npos);
            }
        }
    }
}
