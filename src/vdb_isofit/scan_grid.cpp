/// @file scan_grid.cpp
/// Raw scan voxels + matrix -> sparse FloatGrid (see scan_grid.h).

#include "vdb_isofit/scan_grid.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/printable.h"

#include <openvdb/tools/Dense.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>
#include <vector>

namespace vdb_isofit {

namespace {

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

} // namespace

ScanVolume build_scan_grid(const RawScan& raw, ScanInfo info, const std::string& path,
                           const ScanReadOptions& options)
{
    const auto& n = raw.dims;
    if (n[0] <= 0 || n[1] <= 0 || n[2] <= 0)
        throw InputError("'" + path + "' has an empty volume (" + std::to_string(n[0]) + "x" +
                         std::to_string(n[1]) + "x" + std::to_string(n[2]) + "); nothing to mesh");
    if (n[0] > (1 << 20) || n[1] > (1 << 20) || n[2] > (1 << 20))
        throw InputError("'" + path + "' has implausible dimensions; the header is corrupt");
    for (int r = 0; r < 3; ++r) {
        if (!std::isfinite(raw.t[r]))
            throw InputError("'" + path + "' has a non-finite origin; the header is corrupt");
        for (int c = 0; c < 3; ++c)
            if (!std::isfinite(raw.A[r][c]))
                throw InputError("'" + path + "' has a non-finite voxel-to-world matrix; the header is corrupt");
    }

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
        // 1e-5 of the largest entry: float headers of axis-aligned scans carry rounding noise (a DICOM
        // direction cosine of 1e-7), which should not turn them into oblique ones.
        for (int a = 0; a < 3; ++a)
            if (a != best && std::abs(raw.A[w][a]) > 1e-5 * maxScale) axisAligned = false;
    }
    if (axisAligned && (axis[0] == axis[1] || axis[0] == axis[2] || axis[1] == axis[2])) axisAligned = false;
    if (axisAligned) {
        for (int w = 0; w < 3; ++w) {
            const double s = raw.A[w][axis[w]];
            if (!(std::abs(s) > 0.0)) axisAligned = false;
            flip[w] = s < 0.0;
            spacing[w] = std::abs(s);
            origin[w] = raw.t[w] + (flip[w] ? s * double(n[axis[w]] - 1) : 0.0);
        }
    }
    openvdb::math::MapBase::Ptr map;
    openvdb::math::Transform::Ptr transform;
    // OpenVDB's maps refuse a determinant below 3e-15 (ArithmeticError, e.g. "Non-zero scale values
    // required"), which a header's positive but tiny voxel sizes reach (found by the nifti fuzz target:
    // the exception escaped the reader untyped); that is a corrupt header to the user. The Transform is
    // made here too: its constructor simplifies an affine map and can throw the same way (found by the
    // nifti fuzz target again: an sform with a z origin of -1.4e20, an ArithmeticError from
    // math::simplify out of read_nifti).
    try {
    if (axisAligned) {
        map = std::make_shared<openvdb::math::ScaleTranslateMap>(spacing, origin);
    } else {
        // Oblique: voxels stay in file order; the map holds the whole matrix (OpenVDB's row-vector
        // convention: world = [i j k 1] * M, so M is A transposed with t in the last row).
        axis = {{0, 1, 2}};
        flip = {{false, false, false}};
        openvdb::math::Mat4d m = openvdb::math::Mat4d::identity();
        for (int r = 0; r < 3; ++r) {
            for (int c = 0; c < 3; ++c) m[c][r] = raw.A[r][c];
            m[3][r] = raw.t[r];
            spacing[r] = std::sqrt(raw.A[0][r] * raw.A[0][r] + raw.A[1][r] * raw.A[1][r] + raw.A[2][r] * raw.A[2][r]);
            origin[r] = raw.t[r];
        }
        const double det = m.getMat3().det();
        if (!(std::abs(det) > 1e-12 * spacing[0] * spacing[1] * spacing[2]) || !(spacing[0] > 0.0) ||
            !(spacing[1] > 0.0) || !(spacing[2] > 0.0))
            throw InputError("'" + path + "' has a singular voxel-to-world matrix (a zero voxel size or two "
                             "parallel axes); the header is corrupt");
        map = std::make_shared<openvdb::math::AffineMap>(m);
        info.oblique = true;
    }
    transform = std::make_shared<openvdb::math::Transform>(map);
    } catch (const openvdb::ArithmeticError& e) {
        std::ostringstream os;
        os << "'" << path << "' has a voxel-to-world transform OpenVDB cannot hold (voxel sizes " << spacing[0]
           << " x " << spacing[1] << " x " << spacing[2] << ", origin " << origin[0] << ", " << origin[1] << ", "
           << origin[2] << ": " << printable_excerpt(e.what()) << "); the header is corrupt";
        throw InputError(os.str());
    }

    const Loader load = loader_for(raw.type);
    if (!load) throw InputError("'" + path + "' has an unsupported data type " + raw.type);

    // Grid dims and the file offset of each grid step (x fastest in the buffer, like every format read).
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
    // Tolerance 0 (the third argument is the tolerance, not the background: passing the background made
    // every voxel within |min| of the minimum inactive): exactly the minimum value is background, every
    // other voxel stays active.
    openvdb::tools::copyFromDense(dense, grid->tree(), 0.0f, /*serial=*/false);
    grid->tree().prune();

    grid->setTransform(transform);
    grid->setName(options.gridName);
    grid->setGridClass(openvdb::GRID_FOG_VOLUME);
    grid->insertMeta("world_frame", openvdb::StringMetadata(kScanWorldFrame));

    info.dims = raw.dims;
    if (info.dataType.empty()) info.dataType = raw.type;
    info.voxelSize = spacing;
    info.origin = origin;
    info.axisOfFile = axis;
    info.flipped = flip;
    if (raw.slope != 1.0 || raw.inter != 0.0) {
        info.scaleSlope = slope;
        info.scaleIntercept = inter;
    }
    info.minValue = mm.lo;
    info.maxValue = mm.hi;
    info.activeVoxels = size_t(grid->activeVoxelCount());
    return ScanVolume{grid, info};
}

} // namespace vdb_isofit
