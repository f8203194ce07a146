// Thin features (issue 8, item 3): plates and fins 1-2 voxels thick, a thin rod, small holes and a narrow
// gap between two parts, as level sets and as fog volumes. At default settings no vertex may be left off
// S^0: a vertex whose normal line finds no valid crossing takes the nearest-point walk (project.h).
#include "helpers.h"

#include "vdb_isofit/fit.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <vector>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {

/// Exact SDF of the capsule of radius r around the segment a-b.
double capsule_sdf(const Vec3& p, const Vec3& a, const Vec3& b, double r)
{
    const Vec3 ab = b - a;
    const double t = std::clamp((p - a).dot(ab) / ab.dot(ab), 0.0, 1.0);
    return (p - (a + t * ab)).length() - r;
}

openvdb::BBoxd box_bounds(const Vec3& centre, const Vec3& half) { return openvdb::BBoxd(centre - half, centre + half); }

/// The thin shapes, lengths in voxels times h (object ~40 voxels across, fits a 56^3 grid).
std::vector<TestShape> thin_shapes(double h)
{
    std::vector<TestShape> out;
    {
        // A block with two fins on top, 1 and 1.5 voxels thick, 14 voxels tall.
        TestShape s;
        s.name = "fins 1 and 1.5 voxels";
        const Vec3 bc(0, 0, -8 * h), bh(18 * h, 18 * h, 6 * h);
        const Vec3 f1c(-6 * h, 0, 5 * h), f1h(0.5 * h, 14 * h, 7.5 * h);
        const Vec3 f2c(6 * h, 0, 5 * h), f2h(0.75 * h, 14 * h, 7.5 * h);
        s.sdf = [=](const Vec3& p) { return std::min({box_sdf(p, bc, bh), box_sdf(p, f1c, f1h), box_sdf(p, f2c, f2h)}); };
        s.bounds = box_bounds(bc, bh);
        s.bounds.expand(box_bounds(f1c, f1h));
        s.bounds.expand(box_bounds(f2c, f2h));
        s.components = 1;
        s.eulerCharacteristic = 2;
        out.push_back(s);
    }
    {
        // A sphere with a rod of radius 1 voxel through it (sticking out 12 voxels each side).
        TestShape s;
        s.name = "rod radius 1 voxel";
        const double R = 10 * h;
        const Vec3 a(-22 * h, 0, 0), b(22 * h, 0, 0);
        s.sdf = [=](const Vec3& p) { return std::min(p.length() - R, capsule_sdf(p, a, b, 1.0 * h)); };
        s.bounds = openvdb::BBoxd(Vec3(-23 * h, -R, -R), Vec3(23 * h, R, R));
        s.components = 1;
        s.eulerCharacteristic = 2;
        out.push_back(s);
    }
    {
        // Two blocks 2 voxels apart (a narrow gap between two parts).
        TestShape s;
        s.name = "two blocks 2 voxels apart";
        const Vec3 ac(-11 * h, 0, 0), bc(11 * h, 0, 0), half(10 * h, 14 * h, 14 * h);
        s.sdf = [=](const Vec3& p) { return std::min(box_sdf(p, ac, half), box_sdf(p, bc, half)); };
        s.bounds = box_bounds(ac, half);
        s.bounds.expand(box_bounds(bc, half));
        s.components = 2;
        s.eulerCharacteristic = 4;
        out.push_back(s);
    }
    {
        // A plate 2 voxels thick with four round holes of radius 2 voxels (genus 4). max(plate, -holes) is
        // a bound of the distance off the hole rims, exact where the fit samples it (on the zero set).
        TestShape s;
        s.name = "plate 2 voxels thick, four holes";
        const Vec3 pc(0, 0, 0), ph(20 * h, 20 * h, 1.0 * h);
        const double r = 2.0 * h;
        s.sdf = [=](const Vec3& p) {
            double hole = 1e30;
            for (int i = 0; i < 4; ++i) {
                const double cx = (i & 1 ? 8 : -8) * h, cy = (i & 2 ? 8 : -8) * h;
                hole = std::min(hole, std::hypot(p[0] - cx, p[1] - cy) - r);
            }
            return std::max(box_sdf(p, pc, ph), -hole);
        };
        s.bounds = box_bounds(pc, ph);
        s.components = 1;
        s.eulerCharacteristic = 2 - 2 * 4;
        out.push_back(s);
    }
    return out;
}

} // namespace

TEST_CASE("thin features: no failed projection at default settings, error within epsilon", "[thin][end_to_end]")
{
    for (double h : {0.005, 1.0, 3.7}) {
        for (const TestShape& shape : thin_shapes(h)) {
            for (bool fog : {false, true}) {
                CAPTURE(shape.name, fog, h);
                auto xf = openvdb::math::Transform::createLinearTransform(h);
                const Volume vol = fog ? make_volume(make_fog_grid(shape, xf), VolumeOptions{"", 500.0})
                                       : make_volume(make_level_set_grid(shape, xf));
                const FitResult r = extract(vol, ExtractOptions{});
                const FitStats& st = r.stats;
                CAPTURE(st.levels, st.levelReason, st.error.maxVoxels, st.error.meanVoxels, st.triangles);
                CHECK(st.projectionFailures == 0);
                // closed, manifold, oriented; folds and slivers only where the run without the walk has them
                const ValidationReport rep = validate(r.mesh);
                CAPTURE(rep.message);
                if (!rep.ok()) {
                    ExtractOptions o;
                    o.fit.projection.fallbackRadiusVoxels = 0.0;
                    const ValidationReport without = validate(extract(vol, o).mesh);
                    CAPTURE(without.message);
                    CHECK(!without.ok());
                }
                ValidateOptions topologyOnly;
                topologyOnly.checkGeometry = false;
                CHECK(validate(r.mesh, topologyOnly).ok());
                CHECK(enclosed_volume(r.mesh) > 0.0);
                // the mesh stays on S^0: every vertex within a hundredth of a voxel, face samples within
                // epsilon plus what triangles at the minimum edge cannot resolve (measured: see the report)
                CHECK(st.error.vertexMaxVoxels < 0.01);
                CHECK(st.error.maxVoxels < 1.0);
                CHECK(st.error.meanVoxels < 0.05);
            }
        }
    }
}

TEST_CASE("thin features: the nearest-point walk never adds failures", "[thin][project]")
{
    // Measured: on these shapes the normal-line search already places every vertex (0 failures without
    // the walk too); the scans have the failures (skull, brain: see docs). The walk must not add any.
    size_t failuresWithout = 0, failuresWith = 0;
    for (const TestShape& shape : thin_shapes(1.0)) {
        for (bool fog : {false, true}) {
            auto xf = openvdb::math::Transform::createLinearTransform(1.0);
            const Volume vol = fog ? make_volume(make_fog_grid(shape, xf), VolumeOptions{"", 500.0})
                                   : make_volume(make_level_set_grid(shape, xf));
            ExtractOptions o;
            failuresWith += extract(vol, o).stats.projectionFailures;
            o.fit.projection.fallbackRadiusVoxels = 0.0;
            const size_t without = extract(vol, o).stats.projectionFailures;
            CAPTURE(shape.name, fog, without);
            failuresWithout += without;
        }
    }
    CAPTURE(failuresWithout);
    CHECK(failuresWith <= failuresWithout);
    CHECK(failuresWith == 0);
}
