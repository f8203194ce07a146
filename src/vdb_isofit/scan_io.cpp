#include "vdb_isofit/scan_io.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/printable.h"

#include <nifti2_io.h>
#include <openvdb/tools/Dense.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <mutex>
#include <sstream>

namespace vdb_isofit {

namespace {

bool ends_with(const std::string& s, const std::string& suffix)
{
    if (s.size() < suffix.size()) return false;
    return std::equal(suffix.rbegin(), suffix.rend(), s.rbegin(),
                      [](char a, char b) { return std::tolower(a) == std::tolower(b); });
}

void require_readable(const std::string& path)
{
    std::ifstream in(path, std::ios::binary);
    if (!in) throw InputError("cannot open '" + path + "': no such file or no permission; check the path");
}

/// The raw voxels of a scan as the file holds them, plus the index-to-world matrix.
struct RawScan
{
    const unsigned char* data = nullptr;
    std::string type;          // uint8 ... float64
    int bytes = 0;             // bytes per element
    bool swap = false;         // element bytes need swapping to native order
    std::array<int64_t, 3> dims{{0, 0, 0}};
    double A[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}; // world = A * ijk + t, world units (mm)
    double t[3] = {0, 0, 0};
    double slope = 1.0, inter = 0.0;
};

template<typename T>
double load_as(const unsigned char* p, bool swap)
{
    unsigned char b[sizeof(T)];
    std::memcpy(b, p, sizeof(T));
    if (swap) std::reverse(b, b + sizeof(T));
    T v;
    std::memcpy(&v, b, sizeof(T));
    return static_cast<double>(v);
}

using Loader = double (*)(const unsigned char*, bool);

Loader loader_for(const std::string& type)
{
    if (type == "uint8") return &load_as<uint8_t>;
    if (type == "int8") return &load_as<int8_t>;
    if (type == "uint16") return &load_as<uint16_t>;
    if (type == "int16") return &load_as<int16_t>;
    if (type == "uint32") return &load_as<uint32_t>;
    if (type == "int32") return &load_as<int32_t>;
    if (type == "uint64") return &load_as<uint64_t>;
    if (type == "int64") return &load_as<int64_t>;
    if (type == "float32") return &load_as<float>;
    if (type == "float64") return &load_as<double>;
    return nullptr;
}

/// Turn the raw scan into the sparse grid. The matrix A must be a signed permutation of a diagonal
/// (checked here); flips and permutations are undone by reordering the voxels so that the grid's
/// transform is a plain scale + translation with positive voxel sizes and world positions are exact.
ScanVolume build_volume(const RawScan& raw, ScanInfo info, const std::string& path,
                        const ScanReadOptions& options)
{
    const auto& n = raw.dims;
    if (n[0] <= 0 || n[1] <= 0 || n[2] <= 0)
        throw InputError("'" + path + "' has an empty volume (" + std::to_string(n[0]) + "x" +
                         std::to_string(n[1]) + "x" + std::to_string(n[2]) + "); nothing to mesh");
    if (n[0] > (1 << 20) || n[1] > (1 << 20) || n[2] > (1 << 20))
        throw InputError("'" + path + "' has implausible dimensions; the header is corrupt");

    // Which file axis feeds each world axis, and in which direction.
    std::array<int, 3> axis{{0, 1, 2}};
    std::array<bool, 3> flip{{false, false, false}};
    openvdb::Vec3d spacing, origin;
    double maxScale = 0.0;
    for (int w = 0; w < 3; ++w)
        for (int a = 0; a < 3; ++a) maxScale = std::max(maxScale, std::abs(raw.A[w][a]));
    bool axisAligned = maxScale > 0.0;
    for (int w = 0; w < 3 && axisAligned; ++w) {
        int best = 0;
        for (int a = 1; a < 3; ++a)
            if (std::abs(raw.A[w][a]) > std::abs(raw.A[w][best])) best = a;
        axis[w] = best;
        for (int a = 0; a < 3; ++a)
            if (a != best && std::abs(raw.A[w][a]) > 1e-5 * maxScale) axisAligned = false;
    }
    if (axisAligned && (axis[0] == axis[1] || axis[0] == axis[2] || axis[1] == axis[2])) axisAligned = false;
    if (axisAligned) {
        for (int w = 0; w < 3; ++w) {
            const double s = raw.A[w][axis[w]];
            if (!(std::abs(s) > 0.0) || !std::isfinite(s)) axisAligned = false;
            flip[w] = s < 0.0;
            spacing[w] = std::abs(s);
            origin[w] = raw.t[w] + (flip[w] ? s * double(n[axis[w]] - 1) : 0.0);
        }
    }
    if (!axisAligned) {
        if (!options.allowOblique)
            throw InputError("'" + path + "' has an oblique (rotated) voxel-to-world matrix, which is not "
                             "supported; reslice it to the scanner axes first, or allow dropping the "
                             "rotation (--allow-oblique)");
        // Keep the voxel grid as stored: column lengths are the voxel sizes, the offset is the origin.
        for (int w = 0; w < 3; ++w) {
            axis[w] = w;
            flip[w] = false;
            spacing[w] = std::sqrt(raw.A[0][w] * raw.A[0][w] + raw.A[1][w] * raw.A[1][w] +
                                   raw.A[2][w] * raw.A[2][w]);
            if (!(spacing[w] > 0.0) || !std::isfinite(spacing[w]))
                throw InputError("'" + path + "' has a zero or invalid voxel size; the header is corrupt");
            origin[w] = raw.t[w];
        }
        info.notes.push_back("oblique matrix: rotation dropped, world positions differ from the file's");
    }

    const Loader load = loader_for(raw.type);
    if (!load) throw InputError("'" + path + "' has an unsupported data type " + raw.type);

    // Grid dims and the file offset of each grid step (x fastest in the buffer, like both formats).
    const std::array<int64_t, 3> fileStride{{1, n[0], n[0] * n[1]}};
    std::array<int64_t, 3> gdim, gbase, gstep;
    for (int w = 0; w < 3; ++w) {
        const int a = axis[w];
        gdim[w] = n[a];
        gstep[w] = flip[w] ? -fileStride[a] : fileStride[a];
        gbase[w] = flip[w] ? (n[a] - 1) * fileStride[a] : 0;
    }
    const size_t count = size_t(gdim[0]) * size_t(gdim[1]) * size_t(gdim[2]);
    std::vector<float> values(count);
    const double slope = raw.slope, inter = raw.inter;
    struct MinMax
    {
        double lo = std::numeric_limits<double>::infinity();
        double hi = -std::numeric_limits<double>::infinity();
        bool finite = true;
    };
    // One z-slab per task; min/max are order-independent, so the result is the same for any split.
    const MinMax mm = tbb::parallel_reduce(
        tbb::blocked_range<int64_t>(0, gdim[2]), MinMax{},
        [&](const tbb::blocked_range<int64_t>& r, MinMax m) {
            for (int64_t z = r.begin(); z != r.end(); ++z)
                for (int64_t y = 0; y < gdim[1]; ++y) {
                    int64_t src = gbase[0] + gbase[1] + gbase[2] + y * gstep[1] + z * gstep[2];
                    float* dst = values.data() + size_t((z * gdim[1] + y) * gdim[0]);
                    for (int64_t x = 0; x < gdim[0]; ++x, src += gstep[0]) {
                        const double v = load(raw.data + size_t(src) * raw.bytes, raw.swap) * slope + inter;
                        const float f = static_cast<float>(v);
                        if (!std::isfinite(f)) {
                            m.finite = false;
                            dst[x] = 0.0f;
                            continue;
                        }
                        dst[x] = f;
                        m.lo = std::min(m.lo, double(f));
                        m.hi = std::max(m.hi, double(f));
                    }
                }
            return m;
        },
        [](MinMax a, const MinMax& b) {
            a.lo = std::min(a.lo, b.lo);
            a.hi = std::max(a.hi, b.hi);
            a.finite = a.finite && b.finite;
            return a;
        });
    if (!mm.finite) throw InputError("'" + path + "' holds NaN or infinite voxel values; clean the scan first");

    const float background = static_cast<float>(mm.lo);
    auto grid = openvdb::FloatGrid::create(background);
    const openvdb::CoordBBox bbox(openvdb::Coord(0),
                                  openvdb::Coord(int(gdim[0] - 1), int(gdim[1] - 1), int(gdim[2] - 1)));
    openvdb::tools::Dense<float, openvdb::tools::LayoutXYZ> dense(bbox, values.data());
    // Tolerance 0: exactly the minimum value is background, every other voxel stays active.
    openvdb::tools::copyFromDense(dense, grid->tree(), background, /*serial=*/false);
    grid->tree().prune();

    auto map = std::make_shared<openvdb::math::ScaleTranslateMap>(spacing, origin);
    grid->setTransform(std::make_shared<openvdb::math::Transform>(map));
    grid->setName(options.gridName);
    grid->setGridClass(openvdb::GRID_FOG_VOLUME);

    info.dims = raw.dims;
    info.dataType = raw.type;
    info.voxelSize = spacing;
    info.origin = origin;
    info.axisOfFile = axis;
    info.flipped = flip;
    info.scaleSlope = slope;
    info.scaleIntercept = inter;
    info.minValue = mm.lo;
    info.maxValue = mm.hi;
    info.activeVoxels = size_t(grid->activeVoxelCount());
    return ScanVolume{grid, info};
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

/// Bounded reading of a single-file NIfTI (.nii, .nii.gz) before libnifti sees it: libnifti allocates
/// what the header announces (the extensions up to vox_offset, then every voxel of every volume) before
/// finding the file short, so a few hundred bytes could make it take gigabytes. Here the header's
/// vox_offset and voxel bytes are checked against the bytes the (decompressed) stream really holds,
/// counted without keeping them. Pairs (.hdr/.img) keep libnifti's own checks.
void check_nifti_size(const std::string& path)
{
    if (!(ends_with(path, ".nii") || ends_with(path, ".nii.gz"))) return;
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

std::string scan_format_of(const std::string& path)
{
    for (const char* s : {".nii", ".nii.gz", ".hdr", ".hdr.gz", ".img", ".img.gz"})
        if (ends_with(path, s)) return "nifti";
    for (const char* s : {".inr", ".inr.gz"})
        if (ends_with(path, s)) return "inr";
    return "";
}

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
    return build_volume(raw, info, path, options);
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
    if (rx[0] != 0.0 || rx[1] != 0.0 || rx[2] != 0.0) {
        if (!options.allowOblique)
            throw InputError("'" + path + "' has an INR rotation (RX/RY/RZ), which is not supported; resample "
                             "it to the axes first, or allow dropping the rotation (--allow-oblique)");
        info.notes.push_back("INR rotation RX/RY/RZ dropped");
    }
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
    return build_volume(raw, info, path, options);
}

ScanVolume read_scan(const std::string& path, const ScanReadOptions& options)
{
    std::string format = scan_format_of(path);
    if (format.empty()) {
        require_readable(path);
        // Sniff: INR starts with its magic text; NIfTI-1 with sizeof_hdr 348, NIfTI-2 with 540 (either
        // byte order). A gzip stream is opened by zlib to look inside.
        unsigned char head[16] = {0};
        gzFile gz = gzopen(path.c_str(), "rb");
        int got = gz ? gzread(gz, head, sizeof head) : 0;
        if (gz) gzclose(gz);
        if (got >= 13 && std::memcmp(head, "#INRIMAGE-4#{", 13) == 0) format = "inr";
        else if (got >= 4) {
            int32_t le, be;
            std::memcpy(&le, head, 4);
            unsigned char r[4] = {head[3], head[2], head[1], head[0]};
            std::memcpy(&be, r, 4);
            if (le == 348 || le == 540 || be == 348 || be == 540)
                // libnifti finds its files by extension (.nii / .hdr+.img), so it cannot open this name.
                throw InputError("'" + path + "' looks like NIfTI but has no .nii/.nii.gz/.hdr extension, "
                                 "which the NIfTI library needs; rename it to .nii (or .nii.gz if gzipped)");
        }
    }
    if (format == "nifti") return read_nifti(path, options);
    if (format == "inr") return read_inr(path, options);
    throw InputError("'" + path + "' is neither NIfTI nor INR; give a .nii, .nii.gz or .inr scan (or a .vdb "
                     "to vdb_isofit directly)");
}

} // namespace vdb_isofit
