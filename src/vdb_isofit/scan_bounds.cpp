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
#include <filesystem>
#include <fstream>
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
    bool folderBound = false;     ///< a list or pattern of files: bounded by the folder's files
    uint64_t compressedSize = 0;  ///< MetaImage CompressedDataSize (0 = not given)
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

/// A data file name of the header: relative to the header's folder unless absolute.
fs::path data_file(const std::string& header, const std::string& name)
{
    const fs::path p(name);
    return p.is_absolute() ? p : fs::path(header).parent_path() / p;
}

/// NRRD: "field: value" lines up to the first empty line; data attached after it unless "data file:".
DataLayout nrrd_layout(const std::string& path, const std::string& head)
{
    DataLayout d;
    size_t pos = 0;
    bool ended = false;
    while (pos < head.size()) {
        size_t eol = head.find('\n', pos);
        const bool last = eol == std::string::npos;
        if (last) eol = head.size();
        std::string line = head.substr(pos, eol - pos);
        if (!line.empty() && line.back() == '\r') line.pop_back();
        pos = last ? eol : eol + 1;
        if (line.empty()) {
            ended = true;
            break;
        }
        if (line[0] == '#' || line.find(":=") != std::string::npos) continue; // comment, key/value pair
        const size_t colon = line.find(':');
        if (colon == std::string::npos) continue;
        const std::string field = lower(trim(line.substr(0, colon)));
        const std::string value = trim(line.substr(colon + 1));
        if (field == "encoding") {
            const std::string e = lower(value);
            d.encodingName = e;
            if (e == "raw") d.encoding = Encoding::Raw;
            else if (e == "ascii" || e == "text" || e == "txt" || e == "hex") d.encoding = Encoding::Text;
            else if (e == "gzip" || e == "gz") d.encoding = Encoding::Deflate;
            else d.encoding = Encoding::Unsupported;
        } else if (field == "data file" || field == "datafile") {
            if (value.rfind("LIST", 0) == 0 || value.find('%') != std::string::npos) d.folderBound = true;
            else d.files.push_back(data_file(path, value));
        }
    }
    d.dataStart = ended ? pos : head.size();
    return d;
}

/// MetaImage: "Key = Value" lines, ElementDataFile last; LOCAL data follows that line.
DataLayout meta_layout(const std::string& path, const std::string& head)
{
    DataLayout d;
    bool binary = true, compressed = false;
    size_t pos = 0;
    while (pos < head.size()) {
        size_t eol = head.find('\n', pos);
        const bool last = eol == std::string::npos;
        if (last) eol = head.size();
        const std::string line = head.substr(pos, eol - pos);
        pos = last ? eol : eol + 1;
        const size_t eq = line.find('=');
        if (eq == std::string::npos) continue;
        const std::string key = lower(trim(line.substr(0, eq)));
        const std::string value = trim(line.substr(eq + 1));
        const bool yes = !value.empty() && (value[0] == 'T' || value[0] == 't' || value[0] == '1');
        if (key == "binarydata") binary = yes;
        else if (key == "compresseddata") compressed = yes;
        else if (key == "compresseddatasize") {
            try {
                d.compressedSize = uint64_t(std::max(0.0, std::stod(value)));
            } catch (const std::exception&) {
            }
        } else if (key == "elementdatafile") {
            // MetaIO takes exactly these spellings as "attached"; any other is a file name ("LoCAL").
            if (value == "LOCAL" || value == "Local" || value == "local") {
                d.dataStart = pos;
            } else if (value.rfind("LIST", 0) == 0 || value.find('%') != std::string::npos) {
                d.folderBound = true;
            } else {
                d.files.push_back(data_file(path, value));
            }
            break; // MetaIO stops reading the header here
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

/// Bytes the deflate (zlib or gzip, concatenated members too) data of `p` from `offset` inflates to,
/// counted up to `limit`.
uint64_t inflated_size(const fs::path& p, uint64_t offset, uint64_t limit)
{
    if (regular_size(p) <= offset) return 0;
    std::ifstream in(p, std::ios::binary);
    in.seekg(std::streamoff(offset));
    z_stream z{};
    if (inflateInit2(&z, 15 + 32) != Z_OK) return 0; // 15 + 32: zlib or gzip, told by the header
    std::vector<unsigned char> input(1 << 16), output(1 << 16);
    uint64_t total = 0;
    bool done = false;
    while (!done && total < limit) {
        in.read(reinterpret_cast<char*>(input.data()), std::streamsize(input.size()));
        const auto got = in.gcount();
        if (got <= 0) break;
        z.next_in = input.data();
        z.avail_in = uInt(got);
        while (z.avail_in > 0 && total < limit) {
            z.next_out = output.data();
            z.avail_out = uInt(output.size());
            const int rc = inflate(&z, Z_NO_FLUSH);
            total += output.size() - z.avail_out;
            if (rc == Z_STREAM_END) {
                if (inflateReset(&z) != Z_OK) done = true; // another gzip member may follow
            } else if (rc != Z_OK) {
                done = true; // corrupt data: what it inflated to so far is all it delivers
                break;
            }
        }
    }
    inflateEnd(&z);
    return total;
}

} // namespace

void check_announced_size(const std::string& path, const AnnouncedScan& scan)
{
    if (scan.format != "nrrd" && scan.format != "metaimage") return;
    std::string head(size_t(std::min<uint64_t>(regular_size(path), 1 << 20)), '\0');
    {
        std::ifstream in(path, std::ios::binary);
        in.read(head.data(), std::streamsize(head.size()));
        head.resize(size_t(std::max<std::streamsize>(in.gcount(), 0)));
    }
    const DataLayout d = scan.format == "nrrd" ? nrrd_layout(path, head) : meta_layout(path, head);
    const std::string what = "'" + printable(path) + "'";
    if (d.encoding == Encoding::Unsupported)
        throw InputError(what + " has " + printable(d.encodingName) +
                         "-encoded data, which this build of ITK cannot read; re-save it raw or gzip-compressed");
    const long double announced = (long double)scan.voxels * (long double)scan.bytesPerVoxel;
    // The bytes that can hold data: the attached tail, the named files, or every file of the folder.
    std::vector<std::pair<fs::path, uint64_t>> sources; // file, offset of its data
    if (d.folderBound) {
        std::error_code ec;
        const fs::path dir = fs::path(path).parent_path().empty() ? fs::path(".") : fs::path(path).parent_path();
        for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec))
            sources.emplace_back(it->path(), 0);
    } else if (d.files.empty()) {
        sources.emplace_back(path, d.dataStart);
    } else {
        for (const auto& f : d.files) sources.emplace_back(f, 0);
    }
    long double raw = 0;
    for (const auto& [f, offset] : sources) raw += (long double)(regular_size(f) - std::min(regular_size(f), offset));
    long double available = raw;
    std::string unit = "bytes";
    long double need = announced;
    if (d.encoding == Encoding::Text) {
        need = (long double)scan.voxels; // at least one character per voxel
        unit = "characters (one per voxel at least)";
    } else if (d.encoding == Encoding::Deflate) {
        if (d.compressedSize > 0 && (long double)d.compressedSize > raw)
            throw InputError(what + " announces " + std::to_string(d.compressedSize) +
                             " bytes of compressed data but holds " + std::to_string(uint64_t(raw)) +
                             "; the file is truncated or its header is corrupt, re-export it");
        const uint64_t limit = announced > 1e18L ? uint64_t(1e18) : uint64_t(announced);
        available = 0;
        for (const auto& [f, offset] : sources) {
            if ((long double)available >= need) break;
            available += (long double)inflated_size(f, offset, limit - std::min(limit, uint64_t(available)));
        }
        unit = "bytes after decompression";
    }
    if (need > available)
        throw InputError(what + " announces " + std::to_string(scan.voxels) + " voxels (" +
                         (announced > 1e18L ? std::string("over 10^18") : std::to_string(uint64_t(announced))) +
                         " bytes) but its " + d.encodingName + " data holds only " +
                         std::to_string(uint64_t(available)) + " " + unit +
                         "; the file (or its data file) is truncated or its header is corrupt, re-export it");
}

} // namespace vdb_isofit
