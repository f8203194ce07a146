/// @file scan_io.cpp
/// The scan entry point (dispatch), the NIfTI reader (libnifti) and the INR parser; the formats ITK reads
/// are in scan_itk.cpp.
#include "vdb_isofit/scan_io.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/printable.h"
#include "vdb_isofit/scan_grid.h"

#include <nifti2_io.h>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <sstream>

namespace vdb_isofit {

namespace {

void require_readable(const std::string& path)
{
    std::ifstream in(path, std::ios::binary);
    if (!in) throw InputError("cannot open '" + path + "': no such file or no permission; check the path");
}

std::string nifti_type_name(int datatype)
{
    switch (datatype) {
    case DT_UINT8: return "uint8";
    case DT_INT8: return "int8";
    case DT_UINT16: return "uint16";
    case DT_INT16: return "int16";
    case DT_UINT32: return "uint32";
    case DT_INT32: return "int32";
    case DT_UINT64: return "uint64";
    case DT_INT64: return "int64";
    case DT_FLOAT32: return "float32";
    case DT_FLOAT64: return "float64";
    default: return "";
    }
}

/// true if `path` ends with one of `suffixes`, case-insensitively.
bool ends_with_any(const std::string& path, std::initializer_list<const char*> suffixes)
{
    std::string low = path;
    for (auto& c : low) c = char(std::tolower(static_cast<unsigned char>(c)));
    for (const char* s : suffixes) {
        const size_t n = std::strlen(s);
        if (low.size() >= n && low.compare(low.size() - n, n, s) == 0) return true;
    }
    return false;
}

/// Bounded reading of a single-file NIfTI (.nii, .nii.gz) before libnifti sees it: libnifti allocates
/// what the header announces (the extensions up to vox_offset, then every voxel of every volume) before
/// finding the file short, so a few hundred bytes could make it take gigabytes. Here the header's
/// vox_offset and voxel bytes are checked against the bytes the (decompressed) stream really holds,
/// counted without keeping them. Pairs (.hdr/.img) keep libnifti's own checks.
void check_nifti_size(const std::string& path)
{
    if (!ends_with_any(path, {".nii", ".nii.gz"})) return;
    gzFile gz = gzopen(path.c_str(), "rb");
    if (!gz) throw InputError("cannot open '" + path + "'; check the path and permissions");
    struct Close
    {
        gzFile gz;
        ~Close() { gzclose(gz); }
    } close{gz};
    unsigned char h[540] = {0};
    const int got = gzread(gz, h, sizeof h);
    if (got < 348) throw InputError("'" + path + "' is too short for a NIfTI header (truncated); re-export the scan");
    auto swap = [](unsigned char* p, int n) { std::reverse(p, p + n); };
    int32_t size;
    std::memcpy(&size, h, 4);
    bool swapped = false;
    if (size != 348 && size != 540) {
        swap(h, 4);
        std::memcpy(&size, h, 4);
        swapped = true;
    }
    if (size != 348 && size != 540) return; // not NIfTI: is_nifti_file() says so below
    if (size == 540 && got < 540) throw InputError("'" + path + "' has a truncated NIfTI-2 header; re-export the scan");
    auto i16 = [&](int at) { unsigned char b[2] = {h[at], h[at + 1]}; if (swapped) swap(b, 2); int16_t v; std::memcpy(&v, b, 2); return int64_t(v); };
    auto i64 = [&](int at) { unsigned char b[8]; std::memcpy(b, h + at, 8); if (swapped) swap(b, 8); int64_t v; std::memcpy(&v, b, 8); return v; };
    auto f32 = [&](int at) { unsigned char b[4]; std::memcpy(b, h + at, 4); if (swapped) swap(b, 4); float v; std::memcpy(&v, b, 4); return double(v); };
    const bool two = size == 540;
    const int64_t ndim = two ? i64(16) : i16(40);
    const int64_t bitpix = two ? i16(14) : i16(72);
    const double voxOffset = two ? double(i64(168)) : f32(108);
    if (ndim < 1 || ndim > 7 || bitpix <= 0 || bitpix > 256 || !(voxOffset >= 0.0 && voxOffset < 1e15))
        throw InputError("'" + path + "' has a corrupt NIfTI header (dim[0] " + std::to_string(ndim) + ", bitpix " +
                         std::to_string(bitpix) + "); re-export the scan");
    long double voxels = 1;
    for (int64_t i = 1; i <= ndim; ++i) {
        const int64_t d = two ? i64(16 + 8 * int(i)) : i16(40 + 2 * int(i));
        voxels *= (long double)std::max<int64_t>(d, 1);
    }
    const long double need = (long double)voxOffset + voxels * (long double)bitpix / 8;
    if (need > 1e15L)
        throw InputError("'" + path + "' has a NIfTI header announcing an impossible size; the header is corrupt");
    // Count the stream's bytes up to `need` without keeping them.
    uint64_t have = uint64_t(got);
    unsigned char chunk[1 << 16];
    while ((long double)have < need) {
        const int n = gzread(gz, chunk, sizeof chunk);
        if (n < 0) throw InputError("'" + path + "' is a corrupt gzip stream; re-download the file");
        if (n == 0) break;
        have += uint64_t(n);
    }
    if ((long double)have < need)
        throw InputError("'" + path + "' is truncated: its NIfTI header announces " +
                         std::to_string(uint64_t(need)) + " bytes but the file holds " + std::to_string(have) +
                         "; re-export or re-download the scan");
}

/// nifti_image_read() keeps its state in globals and prints to stderr at debug level > 0; the library
/// must not print, so it runs at level 0, one read at a time.
std::mutex gNiftiMutex;

} // namespace

ScanVolume read_nifti(const std::string& path, const ScanReadOptions& options)
{
    require_readable(path);
    std::lock_guard<std::mutex> lock(gNiftiMutex);
    nifti_set_debug_level(0);
    const int kind = is_nifti_file(path.c_str());
    if (kind < 0)
        throw InputError("'" + path + "' is not a NIfTI file (bad header size or magic); give a .nii or "
                         ".nii.gz file");
    check_nifti_size(path);
    std::unique_ptr<nifti_image, void (*)(nifti_image*)> nim(nifti_image_read(path.c_str(), 1),
                                                             &nifti_image_free);
    if (!nim || !nim->data)
        throw InputError("'" + path + "' is a NIfTI header whose image data cannot be read (truncated or "
                         "missing .img?); re-export the scan");

    ScanInfo info;
    info.format = kind == 0 ? "analyze" : (kind >= 4 ? "nifti2" : "nifti1");
    info.bigEndian = nim->byteorder == 2; // MSB_FIRST in nifti2_io.c (not exported)

    RawScan raw;
    raw.type = nifti_type_name(nim->datatype);
    if (raw.type.empty())
        throw InputError("'" + path + "' has NIfTI datatype " + std::to_string(nim->datatype) +
                         " (RGB, complex or 128-bit), which is not a scalar volume; convert it to a scalar "
                         "type first");
    raw.data = static_cast<const unsigned char*>(nim->data);
    raw.bytes = nim->nbyper;
    raw.swap = false; // nifti_image_read() already swapped the data to native order
    raw.dims = {{nim->nx, std::max<int64_t>(nim->ny, 1), std::max<int64_t>(nim->nz, 1)}};
    if (nim->nvox > raw.dims[0] * raw.dims[1] * raw.dims[2])
        info.notes.push_back("4D or higher: only the first 3D volume was read");
    if (nim->scl_slope != 0.0 && std::isfinite(nim->scl_slope) && std::isfinite(nim->scl_inter)) {
        raw.slope = nim->scl_slope;
        raw.inter = nim->scl_inter;
    }

    // NIfTI's "method 3" (sform) is the scanner/template space when given, then "method 2" (qform),
    // then "method 1" (pixdim only).
    double unit = 1.0;
    switch (nim->xyz_units) {
    case NIFTI_UNITS_METER: unit = 1000.0; info.notes.push_back("units: metres converted to mm"); break;
    case NIFTI_UNITS_MICRON: unit = 0.001; info.notes.push_back("units: microns converted to mm"); break;
    default: break;
    }
    const nifti_dmat44* m = nullptr;
    if (nim->sform_code > 0) {
        m = &nim->sto_xyz;
        info.transformSource = "sform";
    } else if (nim->qform_code > 0) {
        m = &nim->qto_xyz;
        info.transformSource = "qform";
    } else {
        info.transformSource = "pixdim";
    }
    for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c)
            raw.A[r][c] = unit * (m ? m->m[r][c] : (r == c ? std::abs(nim->pixdim[r + 1]) : 0.0));
        raw.t[r] = unit * (m ? m->m[r][3] : 0.0);
    }
    if (!m)
        for (int r = 0; r < 3; ++r)
            if (!(raw.A[r][r] > 0.0)) raw.A[r][r] = unit; // pixdim 0 in old files means "unknown": 1
    return build_scan_grid(raw, info, path, options);
}

ScanVolume read_inr(const std::string& path, const ScanReadOptions& options)
{
    require_readable(path);
    // gzread reads plain files as they are, so .inr and .inr.gz take the same path.
    gzFile gz = gzopen(path.c_str(), "rb");
    if (!gz) throw InputError("cannot open '" + path + "'; check the path and permissions");
    // Bounded reading: first the header (at most 64 KiB), then exactly the data bytes it announces, so
    // a gzip stream inflating far past what the header says (or a header announcing more than the stream
    // holds) never makes this allocate more than the data really present.
    std::vector<unsigned char> bytes;
    bool failed = false;
    auto readMore = [&](size_t upTo) {
        unsigned char chunk[1 << 16];
        while (!failed && bytes.size() < upTo) {
            const int got = gzread(gz, chunk, unsigned(std::min<size_t>(sizeof chunk, upTo - bytes.size())));
            if (got < 0) failed = true;
            if (got <= 0) break;
            bytes.insert(bytes.end(), chunk, chunk + got);
        }
    };
    struct Close
    {
        gzFile gz;
        ~Close() { gzclose(gz); }
    } close{gz};
    readMore(64 * 1024);
    if (failed) throw InputError("'" + path + "' is a corrupt gzip stream; re-download the file");
    static const char kMagic[] = "#INRIMAGE-4#{";
    if (bytes.size() < sizeof(kMagic) - 1 || std::memcmp(bytes.data(), kMagic, sizeof(kMagic) - 1) != 0)
        throw InputError("'" + path + "' is not an INR file (it does not start with #INRIMAGE-4#{); give an "
                         "INRIMAGE-4 .inr file");
    // The header is text lines up to "##}\n", padded by the writer to a multiple of 256 bytes with blank
    // lines before the terminator, so the data starts right after the terminator line.
    const std::string head(reinterpret_cast<const char*>(bytes.data()),
                           std::min<size_t>(bytes.size(), 64 * 1024));
    const size_t end = head.find("##}");
    if (end == std::string::npos)
        throw InputError("'" + path + "' has an INR header without its ##} terminator; the file is truncated "
                         "or corrupt");
    size_t dataOffset = end + 3;
    if (dataOffset < bytes.size() && bytes[dataOffset] == '\r') ++dataOffset;
    if (dataOffset < bytes.size() && bytes[dataOffset] == '\n') ++dataOffset;

    std::istringstream lines(head.substr(sizeof(kMagic) - 1, end - (sizeof(kMagic) - 1)));
    std::string line;
    int64_t dim[3] = {-1, -1, -1};
    int64_t vdim = 1;
    double vx[3] = {1, 1, 1}, tx[3] = {0, 0, 0}, rx[3] = {0, 0, 0};
    std::string type, cpu;
    int bits = 0;
    auto number = [&](const std::string& key, const std::string& value) {
        std::istringstream s(value);
        double v;
        if (!(s >> v) || !std::isfinite(v))
            throw InputError("'" + path + "' has an INR header line " + printable(key + "=" + value) +
                             " that is not a number; the header is corrupt");
        return v;
    };
    // A dimension: a whole number in [0, 2^31) (a cast of a larger double would be undefined).
    auto count = [&](const std::string& key, const std::string& value) {
        const double v = number(key, value);
        if (!(v >= 0.0 && v < 2147483648.0) || v != std::floor(v))
            throw InputError("'" + path + "' has an INR header line " + printable(key + "=" + value) +
                             " that is not a voxel count; the header is corrupt");
        return int64_t(v);
    };
    while (std::getline(lines, line)) {
        if (!line.empty() && line.back() == '\r') line.pop_back();
        if (line.empty() || line[0] == '#') continue;
        const size_t eq = line.find('=');
        if (eq == std::string::npos) continue;
        const std::string key = line.substr(0, eq), value = line.substr(eq + 1);
        if (key == "XDIM") dim[0] = count(key, value);
        else if (key == "YDIM") dim[1] = count(key, value);
        else if (key == "ZDIM") dim[2] = count(key, value);
        else if (key == "VDIM") vdim = count(key, value);
        else if (key == "VX") vx[0] = number(key, value);
        else if (key == "VY") vx[1] = number(key, value);
        else if (key == "VZ") vx[2] = number(key, value);
        else if (key == "TX") tx[0] = number(key, value);
        else if (key == "TY") tx[1] = number(key, value);
        else if (key == "TZ") tx[2] = number(key, value);
        else if (key == "RX") rx[0] = number(key, value);
        else if (key == "RY") rx[1] = number(key, value);
        else if (key == "RZ") rx[2] = number(key, value);
        else if (key == "TYPE") type = value;
        else if (key == "CPU") cpu = value;
        else if (key == "PIXSIZE") {
            std::istringstream s(value);
            if (!(s >> bits)) bits = 0;
        }
    }
    if (dim[0] < 0 || dim[1] < 0 || dim[2] < 0)
        throw InputError("'" + path + "' has an INR header without XDIM, YDIM and ZDIM; the header is corrupt");
    if (vdim != 1)
        throw InputError("'" + path + "' is a vector INR image (VDIM=" + std::to_string(vdim) +
                         "); give a scalar volume (VDIM=1)");
    for (int a = 0; a < 3; ++a)
        if (!(vx[a] > 0.0))
            throw InputError("'" + path + "' has a non-positive INR voxel size (VX/VY/VZ); the header is corrupt");

    ScanInfo info;
    info.format = "inr";
    info.transformSource = "header";
    RawScan raw;
    if (type == "float" && (bits == 32 || bits == 64)) raw.type = bits == 32 ? "float32" : "float64";
    else if ((type == "unsigned fixed" || type == "signed fixed") &&
             (bits == 8 || bits == 16 || bits == 32 || bits == 64))
        raw.type = std::string(type[0] == 'u' ? "uint" : "int") + std::to_string(bits);
    else
        throw InputError("'" + path + "' has INR TYPE='" + printable(type) + "' PIXSIZE=" + std::to_string(bits) +
                         " bits, which is not supported; use float (32/64) or (un)signed fixed (8..64)");
    raw.bytes = bits / 8;
    if (cpu.empty() || cpu == "decm" || cpu == "alpha" || cpu == "pc") info.bigEndian = false;
    else if (cpu == "sun" || cpu == "sgi") info.bigEndian = true;
    else
        throw InputError("'" + path + "' has INR CPU='" + printable(cpu) + "', which is not a known byte order; use "
                         "decm/alpha/pc (little endian) or sun/sgi (big endian)");
    if (cpu.empty()) info.notes.push_back("INR header has no CPU line: little endian assumed");
    const uint16_t probe = 1;
    const bool hostLittle = *reinterpret_cast<const unsigned char*>(&probe) == 1;
    raw.swap = raw.bytes > 1 && (info.bigEndian == hostLittle);
    // INRIMAGE-4 documents no convention for RX/RY/RZ (CGAL's ImageIO reads and ignores them), so a
    // rotation cannot be applied faithfully: refuse rather than place the mesh wrongly.
    if (rx[0] != 0.0 || rx[1] != 0.0 || rx[2] != 0.0)
        throw InputError("'" + path + "' has an INR rotation (RX/RY/RZ), whose convention INR does not define; "
                         "resample it to the axes first or convert it to NIfTI/NRRD with its orientation");
    raw.dims = {{dim[0], dim[1], dim[2]}};
    for (int a = 0; a < 3; ++a)
        if (dim[a] > (1 << 20))
            throw InputError("'" + path + "' has implausible INR dimensions (" + std::to_string(dim[a]) +
                             " voxels on one axis); the header is corrupt");
    const size_t need = size_t(dim[0]) * size_t(dim[1]) * size_t(dim[2]) * size_t(raw.bytes);
    if (bytes.size() - dataOffset < need) readMore(dataOffset + need);
    if (failed) throw InputError("'" + path + "' is a corrupt gzip stream; re-download the file");
    if (dim[0] > 0 && dim[1] > 0 && dim[2] > 0 && bytes.size() - dataOffset < need)
        throw InputError("'" + path + "' is truncated: its INR header announces " + std::to_string(need) +
                         " data bytes but only " + std::to_string(bytes.size() - dataOffset) +
                         " follow; re-download the file");
    raw.data = bytes.data() + dataOffset;
    for (int a = 0; a < 3; ++a) {
        raw.A[a][a] = vx[a];
        raw.t[a] = tx[a];
    }
    return build_scan_grid(raw, info, path, options);
}

namespace {

/// OpenVDB files start with the magic number 0x56444220 ("VDB " little endian).
bool has_vdb_magic(const std::string& path)
{
    std::ifstream in(path, std::ios::binary);
    unsigned char m[4] = {0, 0, 0, 0};
    in.read(reinterpret_cast<char*>(m), 4);
    return in.gcount() == 4 && m[0] == 0x20 && m[1] == 0x42 && m[2] == 0x44 && m[3] == 0x56;
}

bool has_inr_magic(const std::string& path)
{
    unsigned char head[13] = {0};
    gzFile gz = gzopen(path.c_str(), "rb");
    const int got = gz ? gzread(gz, head, sizeof head) : 0;
    if (gz) gzclose(gz);
    return got == 13 && std::memcmp(head, "#INRIMAGE-4#{", 13) == 0;
}


} // namespace

bool is_scan_path(const std::string& path)
{
    namespace fs = std::filesystem;
    std::error_code ec;
    if (fs::is_directory(path, ec)) return true;
    if (ends_with_any(path, {".vdb"})) return false;
    if (ends_with_any(path, {".nii", ".nii.gz", ".hdr", ".img", ".img.gz", ".hdr.gz", ".nrrd", ".nhdr", ".mha",
                             ".mhd", ".mnc", ".dcm", ".inr", ".inr.gz"}))
        return true;
    // Unknown name: a scan unless it is (or could be) a .vdb; read_volume() reports unreadable files.
    return fs::is_regular_file(path, ec) && !has_vdb_magic(path);
}

ScanVolume read_scan(const std::string& path, const ScanReadOptions& options)
{
    namespace fs = std::filesystem;
    std::error_code ec;
    if (path.empty()) throw InputError("no input given: pass a scan file or a DICOM folder");
    if (!fs::exists(path, ec)) throw InputError("cannot open '" + path + "': no such file or folder; check the path");
    if (fs::is_directory(path, ec)) return read_dicom_series(path, options);
    require_readable(path);
    if (has_inr_magic(path)) return read_inr(path, options);
    if (ends_with_any(path, {".nii", ".nii.gz", ".hdr", ".hdr.gz", ".img", ".img.gz"})) return read_nifti(path, options);
    return read_itk_file(path, options);
}

} // namespace vdb_isofit
