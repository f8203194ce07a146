/// @file scan_bounds.cpp
/// The header's promise against the file's bytes, for the ITK formats (scan_bounds.h). The headers are
/// parsed here only as far as the size check needs (where the data is, how it is encoded); ITK remains
/// the reader. Every estimate errs upwards (more bytes available than ITK could use), so a valid file is
/// never refused, and a hostile one can make ITK allocate at most what its data really holds.
#include "vdb_isofit/scan_bounds.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/printable.h"

#include <zlib.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <set>
#include <vector>

namespace vdb_isofit {

namespace {

namespace fs = std::filesystem;

enum class Encoding { Raw, Text, Deflate, Unsupported };

/// Where the voxel data of one header lives and how it is stored.
struct DataLayout
{
    Encoding encoding = Encoding::Raw;
    std::string encodingName = "raw";
    std::vector<fs::path> files;  ///< data files; empty = attached after the header
    uint64_t dataStart = 0;       ///< attached: first byte after the header
    uint64_t compressedSize = 0;  ///< MetaImage CompressedDataSize (0 = not given)
    uint64_t lineSkip = 0;        ///< NRRD "line skip": lines of each data file before its data
    int64_t byteSkip = 0;         ///< NRRD "byte skip": bytes after them (decompressed bytes for gzip; -1: data at the end)
    bool skipUnreadable = false;  ///< a skip value teem would refuse or wrap (negative line skip, byte skip < -1)
};

std::string lower(std::string s)
{
    for (auto& c : s) c = char(std::tolower(static_cast<unsigned char>(c)));
    return s;
}

std::string trim(const std::string& s)
{
    const auto b = s.find_first_not_of(" \t\r\n");
    if (b == std::string::npos) return "";
    return s.substr(b, s.find_last_not_of(" \t\r\n") - b + 1);
}

/// Text up to its first NUL byte: teem and MetaIO keep header names and values as C strings.
std::string c_string(const std::string& s) { return s.substr(0, s.find('\0')); }

/// A NRRD field's value as teem sees it: up to a NUL, without surrounding blanks.
std::string c_value(const std::string& s) { return trim(c_string(s)); }

/// A data file name of the header: relative to the header's folder unless absolute.
fs::path data_file(const std::string& header, const std::string& name)
{
    const fs::path p(name);
    return p.is_absolute() ? p : fs::path(header).parent_path() / p;
}

/// The longest NRRD field line (not a comment or key/value pair) and listed data file name read: teem
/// quotes a line (or a file) it refuses in a message of at most 1 KB, after a prefix of up to ~100 bytes.
constexpr size_t kNrrdMaxFieldLine = 512;

/// For the '%' at `i` of `s`: the offset after a "%<digits>d" conversion, or npos when what follows is not
/// one ("%%" is none either: callers skip it first).
size_t int_conversion_end(const std::string& s, size_t i)
{
    size_t j = i + 1;
    while (j < s.size() && std::isdigit((unsigned char)s[j])) ++j;
    return j < s.size() && s[j] == 'd' ? j + 1 : std::string::npos;
}

/// Whether teem takes a NRRD "data file" value as a file-name pattern ("slice%03d.raw 1 40 1"): its first
/// '%' that is not "%%" is followed by digits and 'd' (teem's _nrrdContainsPercentThisAndMore).
bool nrrd_is_pattern(const std::string& value)
{
    for (size_t i = value.find('%'); i != std::string::npos; i = value.find('%', i + 2))
        if (i + 1 >= value.size() || value[i + 1] != '%') return int_conversion_end(value, i) != std::string::npos;
    return false;
}

/// The data files of a NRRD pattern "FORMAT MIN MAX STEP [DIM]", named as teem names them, after checking
/// what teem does not. teem (ITK 5.2's NrrdIO) hands FORMAT to sprintf as the format with one int, into a
/// buffer of its length plus 10 (read in teem's code after a nrrd fuzz abort; in the Release CLI "a%d%n 1 1
/// 1" aborted with "%n in writable segment", "a%9999d 1 1 1" with "malloc(): corrupted top size",
/// "a%d%s%s%s 1 1 1" crashed), and counts the files in an int loop that never ends when MAX is near
/// INT_MAX. So FORMAT may hold one conversion, %d with a width of at most two digits, besides "%%"; the
/// numbers stay within 10^9 and the files at 10^5; every name then fits teem's buffer (checked) and each
/// file is bounded like a single one.
void nrrd_pattern_files(const std::string& path, const std::string& value, DataLayout& d)
{
    const std::string what = "'" + printable(path) + "' names its data as the pattern of files 'data file: " +
                             printable(value.substr(0, 200)) + "'";
    const size_t cut = value.find_first_of(" \t");
    const std::string format = value.substr(0, cut);
    int conversions = 0;
    for (size_t i = 0; i < format.size(); ++i) {
        if (format[i] != '%') continue;
        if (i + 1 < format.size() && format[i + 1] == '%') {
            ++i;
            continue;
        }
        const size_t e = int_conversion_end(format, i);
        if (e == std::string::npos || e - i - 2 > 2 || ++conversions > 1) // e - i - 2: the width's digits
            throw InputError(what + ", whose name holds a '%' other than one %d (with a width of at most two "
                             "digits) and \"%%\"; ITK would hand it to printf as the format. Correct the "
                             "header's data file line (it is text), or save the volume as one file");
        i = e - 1;
    }
    long long num[3] = {0, 0, 0};
    const char* p = value.c_str() + (cut == std::string::npos ? value.size() : cut);
    for (long long& n : num) {
        char* end = nullptr;
        errno = 0;
        n = std::strtoll(p, &end, 10);
        if (end == p || errno != 0 || n < -1000000000LL || n > 1000000000LL)
            throw InputError(what + ", without three whole numbers from -10^9 to 10^9 (first, last, step) after "
                             "the name; correct the header's data file line (it is text)");
        p = end;
    }
    const long long first = num[0], last = num[1], step = num[2];
    if (step == 0 || (last - first) * (step > 0 ? 1 : -1) < 0)
        throw InputError(what + ", whose step does not lead from the first number to the last; correct the "
                         "header's data file line (it is text)");
    const long long count = (last - first) / step + 1;
    if (count > 100000)
        throw InputError(what + ", which names " + std::to_string(count) + " files (100000 at most); the header "
                         "is corrupt, correct its data file line or save the volume as one file");
    for (long long k = 0, n = first; k < count; ++k, n += step) {
        char name[4096];
        const int len = std::snprintf(name, sizeof name, format.c_str(), int(n));
        if (len < 0 || size_t(len) > format.size() + 10 || size_t(len) >= sizeof name)
            throw InputError(what + ", whose file " + std::to_string(n) + " gets a longer name than ITK's "
                             "reader holds; correct the header's data file line (it is text)");
        d.files.push_back(data_file(path, name));
    }
}

/// The data files of a NRRD "data file: LIST": the lines after `from` in `head`, to the file's end.
void nrrd_list_files(const std::string& path, const std::string& head, size_t from, DataLayout& d)
{
    const std::string what = "'" + printable(path) + "' lists its data files ('data file: LIST')";
    std::error_code ec;
    if (fs::file_size(path, ec) > head.size())
        throw InputError(what + " over more than 1 MB of names; the header is corrupt, re-export it");
    size_t pos = from;
    while (pos < head.size()) {
        size_t eol = head.find('\n', pos);
        if (eol == std::string::npos) eol = head.size();
        std::string name = head.substr(pos, eol - pos);
        if (!name.empty() && name.back() == '\r') name.pop_back();
        pos = eol + 1;
        // teem takes an empty line as a name too, i.e. the header's folder.
        if (name.empty())
            throw InputError(what + " with an empty line among the names; remove it (the header is text)");
        if (name.size() > kNrrdMaxFieldLine) // teem quotes a name it cannot open
            throw InputError(what + " with a name of " + std::to_string(name.size()) + " bytes (" +
                             std::to_string(kNrrdMaxFieldLine) + " at most); the header is corrupt, re-export it");
        if (d.files.size() >= 100000)
            throw InputError(what + " with more than 100000 names; the header is corrupt, re-export it");
        d.files.push_back(data_file(path, c_string(name)));
    }
}

/// NRRD: "field: value" lines up to the first empty line; data attached after it unless "data file:".
DataLayout nrrd_layout(const std::string& path, const std::string& head)
{
    DataLayout d;
    size_t pos = 0, lineNumber = 0;
    bool ended = false;
    while (pos < head.size()) {
        size_t eol = head.find('\n', pos);
        const bool last = eol == std::string::npos;
        if (last) eol = head.size();
        std::string line = head.substr(pos, eol - pos);
        if (!line.empty() && line.back() == '\r') line.pop_back();
        pos = last ? eol : eol + 1;
        ++lineNumber;
        if (line.empty()) {
            ended = true;
            break;
        }
        // teem (ITK 5.2's NrrdIO) formats its error messages with vsprintf into a 1 KB stack buffer and
        // quotes the header line (or its value) it refuses: a longer line overflowed it (nrrd fuzz target:
        // a 1161-byte line that is no field, "*** buffer overflow detected ***" in Release; 954 bytes read,
        // 974 did not). Fields are far shorter (3-D space directions at full precision take ~240 bytes);
        // comments and key/value pairs are stored, never quoted, so they may be long, unless a NUL makes
        // what teem sees uncertain. The line counts whole: a NUL does not end the line teem quotes (nrrd
        // fuzz target: 7 NULs 48 bytes into a 1138-byte line, the message still quoted 1080 bytes of it).
        const bool nul = line.find('\0') != std::string::npos;
        if (!nul && (line[0] == '#' || line.find(":=") != std::string::npos)) continue; // comment, key/value
        const size_t quoted = line.size();
        if (quoted > kNrrdMaxFieldLine)
            throw InputError("'" + printable(path) + "' has a NRRD header line of " + std::to_string(quoted) +
                             " bytes (line " + std::to_string(lineNumber) + ": '" + printable(line.substr(0, 24)) +
                             "...'); fields longer than " + std::to_string(kNrrdMaxFieldLine) +
                             " bytes are refused (ITK's NRRD reader overflows its message buffer on them): the "
                             "header is corrupt, shorten the line (it is text) or re-export the file");
        const size_t colon = line.find(':');
        if (colon == std::string::npos) continue;
        const std::string field = lower(trim(line.substr(0, colon)));
        const std::string value = c_value(line.substr(colon + 1));
        if (field == "encoding") {
            const std::string e = lower(value);
            d.encodingName = e;
            if (e == "raw") d.encoding = Encoding::Raw;
            else if (e == "ascii" || e == "text" || e == "txt" || e == "hex") d.encoding = Encoding::Text;
            else if (e == "gzip" || e == "gz") d.encoding = Encoding::Deflate;
            else d.encoding = Encoding::Unsupported;
        } else if (field == "line skip" || field == "lineskip" || field == "byte skip" || field == "byteskip") {
            // teem reads the first number of the value (sscanf "%u" and "%ld")
            const char* v = value.c_str();
            char* endp = nullptr;
            errno = 0;
            const long long n = std::strtoll(v, &endp, 10);
            const bool line = field[0] == 'l';
            if (endp == v || errno != 0 || (line ? n < 0 : n < -1)) d.skipUnreadable = true;
            else if (line) d.lineSkip = uint64_t(n);
            else d.byteSkip = int64_t(n);
        } else if (field == "data file" || field == "datafile") {
            if (value.rfind("LIST", 0) == 0) {
                // teem reads every line after this one, to the file's end, as a data file name.
                nrrd_list_files(path, head, pos, d);
                break;
            }
            if (nrrd_is_pattern(value)) nrrd_pattern_files(path, value, d);
            else d.files.push_back(data_file(path, value));
        }
    }
    d.dataStart = ended ? pos : head.size();
    return d;
}

/// One "Name = value" record of a MetaImage header, split the way MetaIO's MET_Read splits it (ITK 5.2,
/// metaUtils.cxx, which reads every record, known or not, this way): leading white space skipped; the
/// name runs up to '=', ':', CR or LF (500 characters at most, else the header ends); blanks after it
/// are dropped; the value starts after the next '=' or ':' (on a later line if the name's line has
/// none) and its blanks (space, tab), and runs to the end of that line (at most 499 characters), trailing
/// white space dropped (MET_StringStripEnd); a NUL ends both (C
/// strings). Numbers are read with operator>>, which also skips line breaks. Measured before this
/// emulation, with a simpler line split here: "ElementDataFile\r<bytes> = Tr..." was the data file "Tr..."
/// to MetaIO but no ElementDataFile line here, and "ElementDataFile = LOC'<NUL>..%&" the file "LOC'" to
/// MetaIO but a file pattern here; MetaIO then failed to open the file and leaked its ifstream (mha fuzz
/// target).
struct MetaRecord
{
    std::string name, value; ///< value: the rest of the line after the separator, as a C string
    size_t nameBytes = 0;    ///< the name as MetaIO copies it (C string, blanks not yet trimmed)
    size_t valueStart = 0;   ///< offset of the value in the header
    size_t end = 0;          ///< offset after the record's line
    bool tooLong = false;    ///< the value's line runs past MetaIO's 499 characters (the last record split)
};

/// The records up to and including ElementDataFile (where MetaIO stops reading the header).
std::vector<MetaRecord> meta_records(const std::string& head)
{
    std::vector<MetaRecord> out;
    const size_t n = head.size();
    size_t p = 0;
    auto separator = [](char c) { return c == '=' || c == ':'; };
    while (p < n) {
        while (p < n && std::isspace(static_cast<unsigned char>(head[p]))) ++p;
        const size_t nameStart = p;
        while (p < n && !separator(head[p]) && head[p] != '\r' && head[p] != '\n' && p - nameStart < 500) ++p;
        if (p >= n || p - nameStart >= 500) break;
        MetaRecord r;
        // MET_Read trims blanks from the end of its name buffer, then uses it as a C string: blanks before a
        // NUL stay (mha fuzz target in CI: "ElementDataFile <NUL>...= LOCAL" is no ElementDataFile line to
        // MetaIO, which read on to a later "ElementDataFile = LOCHL", failed to open it and leaked its
        // ifstream, while the split here, cutting at the NUL first, saw LOCAL).
        std::string raw = head.substr(nameStart, p - nameStart);
        size_t keep = raw.size();
        while (keep > 1 && (raw[keep - 1] == ' ' || raw[keep - 1] == '\t')) --keep;
        raw.resize(keep);
        r.name = c_string(raw);
        r.nameBytes = r.name.size();
        while (p < n && !separator(head[p])) ++p;
        while (p < n && (separator(head[p]) || head[p] == ' ' || head[p] == '\t')) ++p;
        if (p >= n) break;
        r.valueStart = p;
        size_t eol = head.find('\n', p);
        if (eol == std::string::npos) eol = n;
        // MET_StringStripEnd: trailing white space only. Leading blanks (space, tab) were skipped above;
        // a leading CR stays (mha fuzz target: "ElementDataFile = <CR>LOCAL" is the missing file
        // "<CR>LOCAL" to MetaIO, which leaked its ifstream on the failed open, and was LOCAL here).
        r.value = c_string(head.substr(p, std::min<size_t>(eol - p, 499)));
        while (!r.value.empty() && std::isspace(static_cast<unsigned char>(r.value.back()))) r.value.pop_back();
        r.end = std::min(eol + 1, n);
        r.tooLong = eol - p > 499; // MetaIO's getline fails; what it does then is not emulated here
        out.push_back(r);
        p = r.end;
        if (out.back().name == "ElementDataFile" || out.back().tooLong) break;
    }
    return out;
}

/// A number as MetaIO reads it (operator>> from the value's start: white space and line breaks skipped).
bool meta_number(const std::string& head, const MetaRecord& r, double& v)
{
    std::istringstream in(c_string(head.substr(r.valueStart, 4096)));
    return bool(in >> v);
}

/// MetaImage: the data file (LOCAL: attached after the ElementDataFile line), its encoding and
/// CompressedDataSize, from the records as MetaIO reads them.
DataLayout meta_layout(const std::string& path, const std::string& head)
{
    DataLayout d;
    bool binary = true, compressed = false;
    for (const MetaRecord& r : meta_records(head)) {
        const bool yes = !r.value.empty() && (r.value[0] == 'T' || r.value[0] == 't' || r.value[0] == '1');
        if (r.name == "BinaryData") binary = yes;
        else if (r.name == "CompressedData") compressed = yes;
        else if (r.name == "CompressedDataSize") {
            double v = 0;
            d.compressedSize = meta_number(head, r, v) && v > 0 ? (v < 1e18 ? uint64_t(v) : uint64_t(1e18)) : 0;
        } else if (r.name == "ElementDataFile") {
            // MetaIO takes exactly these spellings as "attached"; any other is a file name ("LoCAL").
            if (r.value == "LOCAL" || r.value == "Local" || r.value == "local") {
                d.dataStart = r.end;
            } else if (r.value.rfind("LIST", 0) == 0 || r.value.find('%') != std::string::npos) {
                // A slice list or a printf pattern ("slice%03d.raw 1 40 1"). Refused, not bounded: MetaIO
                // (ITK 5.2) hands the pattern to sprintf as the format (a hostile "%s%n" reads or writes
                // through stray pointers), loops forever on a step of 0, leaks its stream and word list
                // when a slice is missing (mha fuzz target: "ElementDataFile = LOCA%", 9.3 KB per file),
                // and opens the header's folder itself when a LIST names no files, then meshes what the
                // read gives.
                throw InputError("'" + printable(path) + "' names its data as a " +
                                 (r.value.rfind("LIST", 0) == 0 ? "list of slice files (ElementDataFile = LIST)"
                                                                 : "pattern of slice files ('ElementDataFile = " +
                                                                       printable(r.value) + "')") +
                                 ", which vdb_isofit does not read; save the volume as one .mha, .nrrd or .nii "
                                 "file (e.g. with ITK or 3D Slicer)");
            } else if (r.value.empty()) {
                // MetaIO would open the header's folder as the data file (mha fuzz target).
                throw InputError("'" + printable(path) + "' has an empty ElementDataFile line (no data file); "
                                 "the header is corrupt: name the data file, or LOCAL for data after the header");
            } else {
                d.files.push_back(data_file(path, r.value));
            }
        }
    }
    if (compressed) {
        d.encoding = Encoding::Deflate;
        d.encodingName = "zlib";
    } else if (!binary) {
        d.encoding = Encoding::Text;
        d.encodingName = "ascii";
    }
    return d;
}

/// Size of a regular file (0 for anything else: a device or a pipe delivers no bounded data).
uint64_t regular_size(const fs::path& p)
{
    std::error_code ec;
    if (!fs::is_regular_file(p, ec)) return 0;
    const auto n = fs::file_size(p, ec);
    return ec ? 0 : uint64_t(n);
}

/// What the deflate (zlib or gzip, concatenated members too) data of one file delivers.
struct Inflated
{
    uint64_t bytes = 0;  ///< bytes it inflates to, counted up to the limit (and a little past it)
    std::string corrupt; ///< zlib's reason when the stream breaks before the limit is passed ("" = sound)
    /// the data ran out inside a stream (no end marker or check value) before the limit was passed
    bool truncated = false;
};

/// Inflates the data of `p` from `offset`, counting (not keeping) the output, until more than `limit`
/// bytes came out, the stream ended, or it broke. A stream that breaks (zlib's Z_DATA_ERROR: bad codes,
/// or gzip's/zlib's check value at the end not matching, "incorrect data check") before it has given
/// more than `limit` bytes is corrupt where the reader must read it: `corrupt` says why. Measured: ITK
/// 5.2's NRRD reader (teem's _nrrdEncodingGzip_read) returns on that error without closing its gzip
/// stream, 56 KB leaked per refused file (found by the nrrd fuzz target); refusing it here is also the
/// clearer message. Past the limit the reader stops reading, so what follows is not judged.
/// `inputLimit`: at most that many bytes from `offset` are inflated (a MetaImage's CompressedDataSize,
/// which is all MetaIO inflates).
Inflated inflated_size(const fs::path& p, uint64_t offset, uint64_t limit,
                       uint64_t inputLimit = std::numeric_limits<uint64_t>::max())
{
    Inflated r;
    if (regular_size(p) <= offset) return r;
    std::ifstream in(p, std::ios::binary);
    in.seekg(std::streamoff(offset));
    z_stream z{};
    if (inflateInit2(&z, 15 + 32) != Z_OK) return r; // 15 + 32: zlib or gzip, told by the header
    std::vector<unsigned char> input(1 << 16), output(1 << 16);
    bool done = false, ended = false, freshMember = true;
    uint64_t consumed = 0;
    while (!done && r.bytes <= limit && consumed < inputLimit) {
        in.read(reinterpret_cast<char*>(input.data()),
                std::streamsize(std::min<uint64_t>(input.size(), inputLimit - consumed)));
        const auto got = in.gcount();
        if (got <= 0) {
            r.truncated = !(ended && freshMember); // the file ended, not at a member's end
            break;
        }
        consumed += uint64_t(got);
        z.next_in = input.data();
        z.avail_in = uInt(got);
        while (z.avail_in > 0 && r.bytes <= limit) {
            z.next_out = output.data();
            z.avail_out = uInt(output.size());
            const int rc = inflate(&z, Z_NO_FLUSH);
            const uint64_t out = output.size() - z.avail_out;
            r.bytes += out;
            if (out > 0) freshMember = false;
            if (rc == Z_STREAM_END) {
                ended = true;
                freshMember = true;
                if (inflateReset(&z) != Z_OK) done = true; // another gzip member may follow
            } else if (rc != Z_OK) {
                // Bytes after a complete stream that do not start another one are trailing garbage
                // (gzip(1) ignores them too); a break inside a stream within the limit is corruption.
                if (!(ended && freshMember) && r.bytes <= limit)
                    r.corrupt = z.msg ? z.msg : "zlib error " + std::to_string(rc);
                done = true;
                break;
            }
        }
    }
    inflateEnd(&z);
    return r;
}

/// The first MB of `path` (a header is far shorter; the data after it is not needed here).
std::string read_head(const std::string& path)
{
    std::string head(size_t(std::min<uint64_t>(regular_size(path), 1 << 20)), '\0');
    std::ifstream in(path, std::ios::binary);
    in.read(head.data(), std::streamsize(head.size()));
    head.resize(size_t(std::max<std::streamsize>(in.gcount(), 0)));
    return head;
}

/// The offset after `lines` line breaks of `p` from `offset` (teem's line skip); throws an InputError
/// naming `what` when the file ends first. Cost: reads up to that point.
uint64_t after_lines(const fs::path& p, uint64_t offset, uint64_t lines, const std::string& what)
{
    if (lines == 0) return offset;
    const uint64_t size = regular_size(p);
    if (lines > size)
        throw InputError(what + " skips " + std::to_string(lines) + " lines ('line skip') before its data, more than its " +
                         std::to_string(size) + " bytes hold; the header is corrupt, re-export it");
    std::ifstream in(p, std::ios::binary);
    in.seekg(std::streamoff(offset));
    std::vector<char> buf(1 << 16);
    uint64_t pos = offset, seen = 0;
    while (in) {
        in.read(buf.data(), std::streamsize(buf.size()));
        const auto got = in.gcount();
        if (got <= 0) break;
        for (std::streamsize i = 0; i < got; ++i)
            if (buf[size_t(i)] == '\n' && ++seen == lines) return pos + uint64_t(i) + 1;
        pos += uint64_t(got);
    }
    throw InputError(what + " skips " + std::to_string(lines) + " lines ('line skip') before its data, but its data "
                     "holds only " + std::to_string(seen) + " line breaks; the file is truncated or its header is "
                     "corrupt, re-export it");
}

/// Throws InputError when a data file named in a header is a folder, not a regular file, or cannot be
/// opened (`what` names the header in the message).
void check_data_files(const std::string& what, const DataLayout& d)
{
    // A named data file must open: MetaIO leaks its ifstream when the open fails (mha fuzz target:
    // "ElementDataFile = LOCOAL" with "DimSize = 0 4 3", which announces no bytes and so passed the size
    // bound of check_announced_size()), and the message is clearer here than ITK's.
    for (const auto& f : d.files) {
        std::error_code ec;
        if (fs::is_directory(f, ec))
            throw InputError(what + " names the data file '" + printable(f.string()) +
                             "', which is a folder; correct the header's data file line");
        // A device or a pipe holds no bounded data, and opening a pipe blocks until a writer comes.
        if (fs::exists(f, ec) && !fs::is_regular_file(f, ec))
            throw InputError(what + " names the data file '" + printable(f.string()) +
                             "', which is not a regular file (a device, a pipe or a socket); copy the data to "
                             "a file and name that in the header");
        if (!std::ifstream(f, std::ios::binary).is_open())
            throw InputError(what + " names the data file '" + printable(f.string()) +
                             "', which does not exist or cannot be opened; put the data file next to the "
                             "header, or correct the header's data file line");
    }
}

} // namespace

void check_header_fields(const std::string& path, const std::string& format)
{
    if (format == "nrrd") {
        // teem parses the data file line and opens the first data file (reading its line skip) while ITK
        // reads the header, before check_announced_size() can run: a hostile pattern reached sprintf
        // there, and a pipe would block the open.
        check_data_files("'" + printable(path) + "'", nrrd_layout(path, read_head(path)));
        return;
    }
    if (format != "metaimage") return;
    const std::string head = read_head(path);
    std::set<std::string> seen;
    for (const MetaRecord& r : meta_records(head)) {
        // The split here stops at such a line, MetaIO did not (mha fuzz target: a 503-byte value with NULs,
        // then "ElementDataFile = LOCAN", a missing file MetaIO opened, leaking its 520-byte ifstream, while
        // the checks here saw no data file line). No writer makes such a line.
        if (r.tooLong)
            throw InputError("'" + printable(path) + "' has a MetaImage header line '" + printable(r.name.substr(0, 24)) +
                             " = ...' whose value runs past MetaIO's 499 characters; the header is corrupt, "
                             "shorten the line (it is text) or re-export the file");
        // MET_Read reads a record that comes twice twice, and what depends on it keeps the first one's
        // length: "NDims = 3", "DimSize = 54 4 3", "NDims = 4" left ITK a fourth size MetaIO never set, and
        // MetaIO then wrote its ASCII voxels past ITK's buffer (mha fuzz target: glibc's "free(): invalid
        // pointer" in Release, a corrupted libFuzzer vector under ASan). No writer repeats a record.
        if (!seen.insert(r.name).second)
            throw InputError("'" + printable(path) + "' has the MetaImage header line '" + printable(r.name) +
                             " = ...' twice; the header is corrupt: keep one of them (it is text), or re-export it");
        // MET_Read keeps every record, known or not, in a MET_FieldRecordType whose name is a char[255]
        // filled by strcpy: a longer name overflows it (mha fuzz target: glibc's fortify check aborted the
        // process in MET_InitReadField; without it, memory past the record is overwritten).
        if (r.nameBytes >= 255)
            throw InputError("'" + printable(path) + "' has a MetaImage header line whose name is " +
                             std::to_string(r.nameBytes) + " bytes long ('" + printable(r.name.substr(0, 24)) +
                             "...'; MetaIO holds 254 at most); the header is corrupt, re-export it");
        // MetaObject::M_Read strcpy's these values (trimmed of blanks) into char[255] members: a longer one
        // overflows the object (measured with Debian's ITK 5.2: "*** buffer overflow detected ***", an
        // abort, at 255 characters and above; 254 reads). Other string records are not copied that way.
        static const char* const copied[] = {"Comment", "ObjectType", "ObjectSubType", "Name"};
        if (r.value.size() >= 255 && std::find(std::begin(copied), std::end(copied), r.name) != std::end(copied))
            throw InputError("'" + printable(path) + "' has a MetaImage header line '" + r.name + " = " +
                             printable(r.value.substr(0, 24)) + "...' whose value is " + std::to_string(r.value.size()) +
                             " characters long; ITK's MetaIO holds 254 at most: shorten the line in the header "
                             "(it is text), or re-export the file");
        if (r.name != "NDims") continue;
        // MetaIO reads the value as a double, then casts it to int.
        double n = 0;
        if (!meta_number(head, r, n) || !(n >= 1 && n <= 10) || n != std::floor(n))
            throw InputError("'" + printable(path) + "' has a MetaImage header line 'NDims = " + printable(r.value) +
                             "', which is not a dimension count from 1 to 10; the header is corrupt, re-export it");
    }
}

void check_announced_size(const std::string& path, const AnnouncedScan& scan)
{
    if (scan.format != "nrrd" && scan.format != "metaimage") return;
    const std::string head = read_head(path);
    const DataLayout d = scan.format == "nrrd" ? nrrd_layout(path, head) : meta_layout(path, head);
    const std::string what = "'" + printable(path) + "'";
    if (d.encoding == Encoding::Unsupported)
        throw InputError(what + " has " + printable(d.encodingName) +
                         "-encoded data, which this build of ITK cannot read; re-save it raw or gzip-compressed");
    if (scan.format != "nrrd") check_data_files(what, d); // NRRD's: by check_header_fields(), before ITK read
    const long double announced = (long double)scan.voxels * (long double)scan.bytesPerVoxel;
    // The bytes that can hold data: the attached tail or the named files.
    std::vector<std::pair<fs::path, uint64_t>> sources; // file, offset of its data
    if (d.files.empty()) {
        sources.emplace_back(path, d.dataStart);
    } else {
        for (const auto& f : d.files) sources.emplace_back(f, 0);
    }
    // NRRD's line and byte skips move where teem starts reading each data file (nrrd fuzz target:
    // "lineskip: 1" made teem start its gzip stream at the first line break inside it, fail, and leak the
    // open stream, 23 KB, while this check inflated the stream from the header's end).
    long double skippedInflated = 0; // gzip: byte skip counts decompressed bytes
    if (d.skipUnreadable || d.lineSkip > 0 || d.byteSkip != 0) {
        if (d.skipUnreadable)
            throw InputError(what + " has a 'line skip' below 0 or a 'byte skip' below -1 (or not a number); the "
                             "header is corrupt, correct that line (it is text) or re-export the file");
        if (d.byteSkip == -1 && d.encoding != Encoding::Raw)
            throw InputError(what + " has 'byte skip: -1' (data at the file's end) with " + d.encodingName +
                             " data, which only raw data allows; correct the header (it is text) or re-export");
        for (auto& [f, offset] : sources) {
            offset = after_lines(f, offset, d.lineSkip, what);
            if (d.byteSkip > 0 && d.encoding != Encoding::Deflate) offset += uint64_t(d.byteSkip);
            if (d.byteSkip > 0 && d.encoding == Encoding::Deflate) skippedInflated += (long double)d.byteSkip;
        }
    }
    long double raw = 0;
    for (const auto& [f, offset] : sources) raw += (long double)(regular_size(f) - std::min(regular_size(f), offset));
    long double available = raw;
    std::string unit = "bytes";
    long double need = announced;
    long double cutAfter = -1; // inflated bytes before the file cut a compressed stream (-1: none was cut)
    if (d.encoding == Encoding::Text) {
        need = (long double)scan.voxels; // at least one character per voxel
        unit = "characters (one per voxel at least)";
    } else if (d.encoding == Encoding::Deflate) {
        if (d.compressedSize > 0 && (long double)d.compressedSize > raw)
            throw InputError(what + " announces " + std::to_string(d.compressedSize) +
                             " bytes of compressed data but holds " + std::to_string(uint64_t(raw)) +
                             "; the file is truncated or its header is corrupt, re-export it");
        need = announced + skippedInflated;
        const uint64_t limit = need > 1e18L ? uint64_t(1e18) : uint64_t(need);
        available = 0;
        for (const auto& [f, offset] : sources) {
            if ((long double)available >= need) break;
            // MetaIO inflates CompressedDataSize bytes only, and leaves what they do not fill of ITK's
            // buffer unset (mha fuzz target: "CompressedDataSize = 16" before a 200-byte stream gave a
            // volume of uninitialized memory, valgrind). So only those bytes count.
            const Inflated got = inflated_size(f, offset, limit - std::min(limit, uint64_t(available)),
                                               d.compressedSize > 0 ? d.compressedSize
                                                                    : std::numeric_limits<uint64_t>::max());
            if (!got.corrupt.empty())
                throw InputError(what + " has corrupt " + d.encodingName + " data (zlib: " + printable(got.corrupt) +
                                 ", after " + std::to_string(got.bytes) +
                                 " bytes); the file is damaged, re-download or re-export it");
            if (got.truncated && cutAfter < 0) cutAfter = (long double)available + (long double)got.bytes;
            available += (long double)got.bytes;
        }
        unit = "bytes after decompression";
    }
    if (need > available)
        throw InputError(what + " announces " + std::to_string(scan.voxels) + " voxels (" +
                         (announced > 1e18L ? std::string("over 10^18") : std::to_string(uint64_t(announced))) +
                         " bytes" +
                         (skippedInflated > 0 ? " after a byte skip of " + std::to_string(uint64_t(skippedInflated)) : "") +
                         ") but its " + d.encodingName + " data holds only " +
                         std::to_string(uint64_t(available)) + " " + unit +
                         "; the file (or its data file) is truncated or its header is corrupt, re-export it");
    // Enough data, but a stream that stops before its end: teem's gzip reader (ITK 5.2's NRRD) reads the
    // check value at a stream's end and fails when the file ends first, leaking its open stream (56 KB;
    // nrrd fuzz target: a stream cut inside its check value after all 240 bytes of voxels). MetaIO inflates
    // only what it needs, so this is asked of NRRD alone.
    if (scan.format == "nrrd" && cutAfter >= 0)
        throw InputError(what + " has " + d.encodingName + " data that ends inside its stream (after " +
                         std::to_string(uint64_t(cutAfter)) + " bytes, before the stream's end and check value); "
                         "the file is truncated, re-download or re-export it");
}

} // namespace vdb_isofit
