#include "helpers.h"

#include <openvdb/tools/Prune.h>
#include <openvdb/tools/SignedFloodFill.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <random>
#include <stdexcept>
#include <vector>

namespace vdb_isofit::test {

namespace {

openvdb::BBoxd cube(double r) { return openvdb::BBoxd(Vec3(-r), Vec3(r)); }

/// Index box covering the world box `b` grown by `padWorld`, for a linear transform.
openvdb::CoordBBox index_box(const openvdb::math::Transform& xform, const openvdb::BBoxd& b,
                             double padWorld)
{
    openvdb::BBoxd w(b.min() - Vec3(padWorld), b.max() + Vec3(padWorld));
    openvdb::CoordBBox out;
    for (int c = 0; c < 8; ++c) {
        const Vec3 corner((c & 1) ? w.max()[0] : w.min()[0], (c & 2) ? w.max()[1] : w.min()[1],
                          (c & 4) ? w.max()[2] : w.min()[2]);
        const Vec3 i = xform.worldToIndex(corner);
        out.expand(openvdb::Coord(int(std::floor(i[0])), int(std::floor(i[1])), int(std::floor(i[2]))));
        out.expand(openvdb::Coord(int(std::ceil(i[0])), int(std::ceil(i[1])), int(std::ceil(i[2]))));
    }
    return out;
}

double min_voxel(const openvdb::math::Transform& xform)
{
    const Vec3 v = xform.voxelSize();
    return std::min(v[0], std::min(v[1], v[2]));
}

} // namespace

double box_sdf(const Vec3& p, const Vec3& centre, const Vec3& half)
{
    const Vec3 q(std::abs(p[0] - centre[0]) - half[0], std::abs(p[1] - centre[1]) - half[1],
                 std::abs(p[2] - centre[2]) - half[2]);
    const Vec3 out(std::max(q[0], 0.0), std::max(q[1], 0.0), std::max(q[2], 0.0));
    return out.length() + std::min(std::max({q[0], q[1], q[2]}), 0.0);
}

TestShape slotted_block(double h, double width)
{
    TestShape s;
    s.name = "slotted block";
    const Vec3 bc(0, 0, 0), bh(18 * h, 18 * h, 10 * h);
    s.sdf = [=](const Vec3& p) {
        double d = box_sdf(p, bc, bh);
        for (int k = -2; k <= 2; ++k) {
            const Vec3 sc(k * 6.0 * h + 0.3 * h, 0, 10 * h), sh(0.5 * width * h, 14 * h, 8 * h);
            d = std::max(d, -box_sdf(p, sc, sh));
        }
        return d;
    };
    s.bounds = openvdb::BBoxd(bc - bh, bc + bh);
    s.components = 1;
    s.eulerCharacteristic = 2;
    return s;
}

TestShape sphere_shape(double radius, const Vec3& centre)
{
    TestShape s;
    s.name = "sphere";
    s.sdf = [radius, centre](const Vec3& p) { return (p - centre).length() - radius; };
    s.bounds = openvdb::BBoxd(centre - Vec3(radius), centre + Vec3(radius));
    s.components = 1;
    s.eulerCharacteristic = 2;
    return s;
}

TestShape torus_shape(double major, double minor)
{
    TestShape s;
    s.name = "torus";
    s.sdf = [major, minor](const Vec3& p) {
        const double q = std::hypot(p[0], p[1]) - major;
        return std::hypot(q, p[2]) - minor;
    };
    s.bounds = openvdb::BBoxd(Vec3(-major - minor, -major - minor, -minor),
                              Vec3(major + minor, major + minor, minor));
    s.components = 1;
    s.eulerCharacteristic = 0;
    return s;
}

TestShape hollow_sphere_shape(double outer, double inner)
{
    TestShape s;
    s.name = "hollow_sphere";
    s.sdf = [outer, inner](const Vec3& p) {
        const double r = p.length();
        return std::max(r - outer, inner - r);
    };
    s.bounds = cube(outer);
    s.components = 2;
    s.eulerCharacteristic = 4;
    return s;
}

TestShape vessel_shape(double radius, double wall, double cutHeight)
{
    TestShape s;
    s.name = "vessel";
    const double t = 0.5 * wall;
    const double w = std::sqrt(radius * radius - cutHeight * cutHeight);
    // Cut hollow sphere (exact): in the (rho, z) half-plane the wall is the arc of radius `radius` below
    // z = cutHeight, thickened by t; above the cut line the nearest point of the arc is its rim (w, h).
    s.sdf = [radius, t, w, cutHeight](const Vec3& p) {
        const double qx = std::hypot(p[0], p[1]), qy = p[2];
        const double d = (cutHeight * qx < w * qy) ? std::hypot(qx - w, qy - cutHeight)
                                                   : std::abs(std::hypot(qx, qy) - radius);
        return d - t;
    };
    s.bounds = openvdb::BBoxd(Vec3(-radius - t, -radius - t, -radius - t),
                              Vec3(radius + t, radius + t, cutHeight + t));
    s.components = 1;
    s.eulerCharacteristic = 2;
    return s;
}

TestShape blob_shape(unsigned seed, int count, double size)
{
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    std::vector<std::pair<Vec3, double>> balls;
    while (int(balls.size()) < count) {
        Vec3 c(u(rng), u(rng), u(rng));
        if (c.length() > 1.0) continue;
        const double r = size * (0.25 + 0.15 * (u(rng) + 1.0));  // 0.25..0.55 size
        c *= 0.5 * size;                                           // centres within half the size
        balls.emplace_back(c, r);
    }
    TestShape s;
    s.name = "blob";
    s.sdf = [balls](const Vec3& p) {
        double d = 1e300;
        for (const auto& b : balls) d = std::min(d, (p - b.first).length() - b.second);
        return d;
    };
    openvdb::BBoxd b;
    for (const auto& ball : balls) {
        b.expand(ball.first - Vec3(ball.second));
        b.expand(ball.first + Vec3(ball.second));
    }
    s.bounds = b;
    s.components = -1;
    return s;
}

TestShape standard_shape(ShapeKind kind, int resolution, double voxelSize)
{
    const double R = 0.5 * (resolution - 8) * voxelSize;  // half the object's extent, world units
    switch (kind) {
    case ShapeKind::Sphere: return sphere_shape(R);
    case ShapeKind::Torus: return torus_shape(0.65 * R, 0.3 * R);
    case ShapeKind::HollowSphere: return hollow_sphere_shape(R, 0.6 * R);
    case ShapeKind::Vessel: return vessel_shape(R - 1.5 * voxelSize, 3.0 * voxelSize, 0.5 * R);
    case ShapeKind::Blob: return blob_shape(12345u, 7, R / 1.05);
    }
    return sphere_shape(R);
}

std::vector<TestShape> coarse_level_shapes(int sphereResolution, double h)
{
    std::vector<TestShape> out = {standard_shape(ShapeKind::Sphere, sphereResolution, h),
                                  standard_shape(ShapeKind::Torus, 32, h),
                                  standard_shape(ShapeKind::HollowSphere, 32, h), hollow_sphere_shape(12.0, 10.5),
                                  standard_shape(ShapeKind::Vessel, 32, h)};
    const char* names[] = {"sphere", "torus", "hollow sphere", "thin shell", "vessel"};
    for (size_t k = 0; k < out.size(); ++k) out[k].name = names[k];
    return out;
}

openvdb::FloatGrid::Ptr make_fog_grid(const TestShape& shape, openvdb::math::Transform::Ptr xform,
                                      float iso, float high, double rampVoxels)
{
    const double h = min_voxel(*xform);
    const double ramp = rampVoxels * h;
    auto grid = openvdb::FloatGrid::create(0.0f);
    grid->setTransform(xform);
    grid->setName("density");
    grid->setGridClass(openvdb::GRID_FOG_VOLUME);
    auto acc = grid->getAccessor();
    const openvdb::CoordBBox box = index_box(*xform, shape.bounds, ramp + 2 * h);
    for (auto it = box.begin(); it; ++it) {
        const openvdb::Coord ijk = *it;
        const double d = shape.sdf(xform->indexToWorld(ijk));
        const double v = std::clamp(double(iso) - double(high - iso) * d / ramp, 0.0, double(high));
        if (v > 0.0) acc.setValue(ijk, float(v));
    }
    openvdb::tools::prune(grid->tree());
    return grid;
}

openvdb::FloatGrid::Ptr make_fog_grid(const TestShape& shape, double voxelSize, float iso, float high,
                                      double rampVoxels)
{
    return make_fog_grid(shape, openvdb::math::Transform::createLinearTransform(voxelSize), iso, high,
                         rampVoxels);
}

openvdb::FloatGrid::Ptr make_level_set_grid(const TestShape& shape, openvdb::math::Transform::Ptr xform,
                                            double halfWidthVoxels)
{
    const double h = min_voxel(*xform);
    const double band = halfWidthVoxels * h;
    auto grid = openvdb::FloatGrid::create(float(band));
    grid->setTransform(xform);
    grid->setName("surface");
    grid->setGridClass(openvdb::GRID_LEVEL_SET);
    auto acc = grid->getAccessor();
    const openvdb::CoordBBox box = index_box(*xform, shape.bounds, band + 2 * h);
    for (auto it = box.begin(); it; ++it) {
        const openvdb::Coord ijk = *it;
        const double d = shape.sdf(xform->indexToWorld(ijk));
        if (std::abs(d) < band) acc.setValue(ijk, float(d));
    }
    openvdb::tools::signedFloodFill(grid->tree());
    return grid;
}

openvdb::FloatGrid::Ptr make_level_set_grid(const TestShape& shape, double voxelSize,
                                            double halfWidthVoxels)
{
    return make_level_set_grid(shape, openvdb::math::Transform::createLinearTransform(voxelSize),
                               halfWidthVoxels);
}

namespace {
// The directory of the running test case; empty until its first temp_dir() call. Test cases run one
// after another in a process (Catch2), so one slot is enough.
std::string g_caseDir;
} // namespace

std::string temp_dir()
{
    if (!g_caseDir.empty()) return g_caseDir;
    // mkdtemp, not a name derived from the test: unique across test cases, processes and checkouts.
    std::string pattern = (std::filesystem::temp_directory_path() / "vdb_isofit_test-XXXXXX").string();
    if (!mkdtemp(pattern.data()))
        throw std::runtime_error("temp_dir: mkdtemp(" + pattern + ") failed: " + std::strerror(errno));
    g_caseDir = pattern;
    return g_caseDir;
}

std::string temp_path(const std::string& name) { return (std::filesystem::path(temp_dir()) / name).string(); }

void end_test_case_temp(bool passed)
{
    if (g_caseDir.empty()) return;
    if (passed) {
        std::error_code ec;
        std::filesystem::remove_all(g_caseDir, ec);
    } else {
        std::fprintf(stderr, "test files kept in %s\n", g_caseDir.c_str());
    }
    g_caseDir.clear();
}

} // namespace vdb_isofit::test
