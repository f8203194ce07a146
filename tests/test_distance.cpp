#include "helpers.h"

#include "vdb_isofit/field.h"

#include <catch2/catch.hpp>

#include <random>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

TEST_CASE("Sampler: trilinear phi, analytic gradient and local distance on a sphere level set",
          "[distance][field]")
{
    const double h = 0.5;
    const TestShape shape = sphere_shape(10.0);
    auto grid = make_level_set_grid(shape, h, 4.0);
    LevelField field;
    field.level = 0;
    field.voxelSize = h;
    field.phi = grid;
    field.bandWidth = 3.0 * h;  // distance == null: the local estimate is used
    const auto smp = field.sampler();

    std::mt19937 rng(7);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    int checked = 0;
    while (checked < 300) {
        Vec3 dir(u(rng), u(rng), u(rng));
        if (dir.length() < 0.1 || dir.length() > 1.0) continue;
        dir.normalize();
        const double r = 10.0 + 2.5 * h * u(rng);  // within the band
        const Vec3 p = dir * r;
        const double truth = shape.sdf(p);
        // phi of a level set is the sdf up to the trilinear error (curvature term, ~h^2/R)
        CHECK(smp.phi(p) == Approx(truth).margin(0.02 * h));
        const Vec3 g = smp.phiGradient(p);
        CHECK(g.length() == Approx(1.0).margin(0.05));
        CHECK(g.unit().dot(dir) > 0.995);
        const double d = smp.distance(p);
        CHECK(d == Approx(truth).margin(0.05 * h));
        const Vec3 dg = smp.distanceGradient(p);
        CHECK(dg.length() == Approx(1.0).margin(1e-6));
        CHECK(dg.dot(dir) > 0.99);
        ++checked;
    }
    // Beyond the band the distance is clamped to +-bandWidth with the right sign.
    CHECK(smp.distance(Vec3(0, 0, 10.0 + 5 * h)) == Approx(field.bandWidth));
    CHECK(smp.distance(Vec3(0, 0, 10.0 - 6 * h)) == Approx(-field.bandWidth));
}

TEST_CASE("Sampler: local distance on a fog volume matches the analytic distance", "[distance][field]")
{
    const double h = 1.0;
    const TestShape shape = torus_shape(14.0, 6.0);
    auto fog = make_fog_grid(shape, h, 500.0f, 1000.0f, 2.0);
    // normalize by hand: phi = -(f - iso)
    auto phi = fog->deepCopy();
    for (auto it = phi->beginValueAll(); it; ++it) it.setValue(-(it.getValue() - 500.0f));
    phi->tree().root().setBackground(500.0f, false);
    LevelField field;
    field.phi = phi;
    field.voxelSize = h;
    field.bandWidth = 3.0 * h;
    const auto smp = field.sampler();
    std::mt19937 rng(3);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    int checked = 0;
    while (checked < 300) {
        const Vec3 p(u(rng) * 21.0, u(rng) * 21.0, u(rng) * 7.0);
        const double truth = shape.sdf(p);
        if (std::abs(truth) > 1.5 * h) continue;  // the fit's range: within ~2 voxels
        CHECK(smp.distance(p) == Approx(truth).margin(0.1 * h));
        ++checked;
    }
}

TEST_CASE("Sampler: local distance over a flat background finds the surface a fraction of a voxel away",
          "[distance][field]")
{
    // A label-map step (a skull-stripped MRI's background, a CT label map): material -500, air +500 exactly,
    // so every cell off the boundary is flat and the Newton walk has no gradient to follow. S^0 is the box's
    // faces half a voxel outside its last voxels. Before the lattice search these points read the band.
    for (const double h : {0.005, 1.0, 3.7}) {
        CAPTURE(h);
        const int N = 20;
        auto phi = openvdb::FloatGrid::create(500.0f);
        phi->setTransform(openvdb::math::Transform::createLinearTransform(h));
        auto acc = phi->getAccessor();
        for (int i = -8; i <= N + 8; ++i)
            for (int j = -8; j <= N + 8; ++j)
                for (int k = -8; k <= N + 8; ++k) {
                    const bool in = i >= 0 && i <= N && j >= 0 && j <= N && k >= 0 && k <= N;
                    acc.setValue(openvdb::Coord(i, j, k), in ? -500.0f : 500.0f);
                }
        LevelField field;
        field.phi = phi;
        field.voxelSize = h;
        field.bandWidth = 3.0 * h;
        const auto smp = field.sampler();
        const double face = N + 0.5;  // index x of S^0 on the +x side
        // (index x offset from the face, y, z): outside in flat cells, inside in flat cells, and one where the
        // nearest point is an edge of the box (distance to the edge line)
        struct Q { double x, y, z, truth; };
        // Off the box's +x/+y edge S^0 is rounded: in the corner cell phi = 500 - 1000 (1 - u)(1 - v), zero on
        // (1 - u)(1 - v) = 1/2 (u, v in [0, 1/2]), the faces beyond it. The query (1.3, 1.4) from the cell's
        // corner: its distance to that curve, by dense sampling.
        double e = std::sqrt(0.8 * 0.8 + 1.4 * 1.4);  // the +x face's nearest point (y = N)
        for (int s = 0; s <= 100000; ++s) {
            const double u = 0.5 * s / 100000.0, v = 1.0 - 0.5 / (1.0 - u);
            e = std::min(e, std::hypot(1.3 - u, 1.4 - v));
        }
        for (const Q& q : {Q{0.8, 9.37, 10.21, 0.8}, Q{2.1, 11.6, 8.45, 2.1}, Q{1.35, 10.5, 10.5, 1.35},
                           Q{-1.9, 9.81, 10.33, -1.9}, Q{-2.6, 7.2, 12.9, -2.6}, Q{0.8, N + 1.4, 10.0, e}}) {
            CAPTURE(q.x, q.y, q.z);
            const Vec3 p = phi->transform().indexToWorld(openvdb::Vec3d(face + q.x, q.y, q.z));
            REQUIRE(smp.phiGradient(p).length() == 0.0);  // a flat cell: the walk alone finds nothing
            CHECK(smp.distance(p) / h == Approx(q.truth).margin(0.01));
            Vec3 foot;
            REQUIRE(smp.surfaceFoot(p, 3.0 * h, foot));
            CHECK(std::abs(smp.phi(foot)) < 1e-3 * h * smp.phiGradient(foot).length());  // on S^0: 1e-3 voxel
            CHECK((foot - p).length() / h == Approx(std::abs(q.truth)).margin(0.01));
            if (q.y < N) {  // off the box's edges: the gradient of d is the face normal
                const Vec3 g = smp.distanceGradient(p);
                CHECK(g.x() == Approx(1.0).margin(1e-6));
            }
        }
        // farther than the walk's reach (band + 1 voxel): clamped to the band with the sign of phi
        const Vec3 far = phi->transform().indexToWorld(openvdb::Vec3d(face + 4.6, 10.0, 10.0));
        CHECK(smp.distance(far) == Approx(field.bandWidth));
    }
}

#include "vdb_isofit/distance.h"
#include "vdb_isofit/errors.h"
#include "vdb_isofit/pyramid.h"
#include "vdb_isofit/volume.h"

#include <tbb/global_control.h>

namespace {

struct ErrorStats
{
    double mean = 0.0, max = 0.0;
    size_t n = 0;
};

/// |d^0 - analytic| in voxels at random points with |sdf| <= maxVoxels voxels.
ErrorStats distance_error(const LevelField& f, const TestShape& shape, double maxVoxels, unsigned seed)
{
    const double h = f.voxelSize;
    std::mt19937 rng(seed);
    const openvdb::BBoxd b(shape.bounds.min() - Vec3(4 * h), shape.bounds.max() + Vec3(4 * h));
    std::uniform_real_distribution<double> ux(b.min()[0], b.max()[0]), uy(b.min()[1], b.max()[1]),
        uz(b.min()[2], b.max()[2]);
    const auto smp = f.sampler();
    ErrorStats e;
    while (e.n < 4000) {
        const Vec3 p(ux(rng), uy(rng), uz(rng));
        const double truth = shape.sdf(p);
        if (std::abs(truth) > maxVoxels * h) continue;
        const double err = std::abs(smp.distance(p) - truth) / h;
        e.mean += err;
        e.max = std::max(e.max, err);
        ++e.n;
    }
    e.mean /= double(e.n);
    return e;
}

} // namespace

TEST_CASE("d^0 of an analytic sphere and a hollow shell within 0.1 voxel across the band", "[distance]")
{
    for (ShapeKind k : {ShapeKind::Sphere, ShapeKind::HollowSphere}) {
        const TestShape shape = standard_shape(k, 64, 0.5);
        for (bool ls : {true, false}) {
            // Level sets: the whole 3-voxel band. Fog volumes: where the fog's 2-voxel ramp gives phi a
            // gradient (beyond it the density is constant and no local method can see the surface).
            const double across = ls ? 3.0 : 1.5;
            auto grid = ls ? make_level_set_grid(shape, 0.5, 4.0) : make_fog_grid(shape, 0.5);
            VolumeOptions vo;
            vo.iso = ls ? 0.0 : 500.0;
            const Volume vol = make_volume(grid, vo);
            for (DistanceMethod m : {DistanceMethod::Local, DistanceMethod::NewtonBand, DistanceMethod::FootTransfer}) {
                CAPTURE(shape.name, ls, distance_method_name(m));
                DistanceOptions dopt;
                dopt.method = m;
                const LevelField f = build_distance_field(vol.phi, 0, dopt);
                CHECK(f.bandWidth == Approx(3.0 * 0.5));
                CHECK((f.distance == nullptr) == (m == DistanceMethod::Local));
                // FootTransfer passes the feet on beyond the fog's ramp: the whole band for both kinds.
                const double range = m == DistanceMethod::FootTransfer ? 2.5
                                     : m == DistanceMethod::NewtonBand ? across - 0.5
                                                                       : across;
                const ErrorStats e = distance_error(f, shape, range, 11);
                CAPTURE(e.mean, e.max);
                CHECK(e.max < 0.1);
                CHECK(e.mean < 0.03);
            }
        }
    }
}

TEST_CASE("fast sweeping distance on the band: first-order accurate, right signs, clamped", "[distance]")
{
    const TestShape shape = standard_shape(ShapeKind::HollowSphere, 64, 0.5);
    const Volume vol = make_volume(make_level_set_grid(shape, 0.5, 4.0));
    DistanceOptions dopt;
    dopt.method = DistanceMethod::FastSweeping;
    size_t band = 0;
    const LevelField f = build_distance_field(vol.phi, 0, dopt, &band);
    REQUIRE(f.distance);
    CHECK(band > 0);
    CHECK(f.distance->getGridClass() == openvdb::GRID_LEVEL_SET);
    const ErrorStats e = distance_error(f, shape, 2.5, 12);
    CAPTURE(e.mean, e.max);
    CHECK(e.mean < 0.1);
    CHECK(e.max < 0.6);  // measured ~0.5 voxel: the Eikonal solver is first order
    const auto smp = f.sampler();
    // Far inside the material and far outside: clamped to the band with the right sign.
    CHECK(smp.distance(Vec3(0.8 * shape.bounds.max()[0], 0, 0)) == Approx(-f.bandWidth));
    CHECK(smp.distance(Vec3(0, 0, 0)) == Approx(f.bandWidth));
    CHECK(smp.distance(Vec3(100, 0, 0)) == Approx(f.bandWidth));
}

TEST_CASE("surface band mask: crossing voxels dilated, follows the surface not the volume", "[distance]")
{
    const TestShape shape = standard_shape(ShapeKind::Sphere, 64, 1.0);
    const Volume vol = make_volume(make_fog_grid(shape, 1.0), VolumeOptions{"", 500.0});
    const auto m0 = surface_band_mask(*vol.phi, 0);
    const auto m3 = surface_band_mask(*vol.phi, 3);
    // A sphere of radius 28: ~4 pi r^2 ~ 9850 voxels of surface; crossing voxels on both sides ~2x.
    CHECK(m0->activeVoxelCount() > 10000);
    CHECK(m0->activeVoxelCount() < 40000);
    CHECK(m3->activeVoxelCount() > 3 * m0->activeVoxelCount());
    CHECK(m3->activeVoxelCount() < vol.phi->activeVoxelCount());
    // Every mask voxel is within 1 voxel (dilation 0) of the analytic surface.
    size_t far = 0;
    for (auto it = m0->cbeginValueOn(); it; ++it)
        if (std::abs(shape.sdf(vol.phi->transform().indexToWorld(it.getCoord()))) > 1.0) ++far;
    CHECK(far == 0);
}

TEST_CASE("distance fields are identical for 1 and 2 threads", "[distance][threads]")
{
    const TestShape shape = standard_shape(ShapeKind::Blob, 64, 1.0);
    const Volume vol = make_volume(make_fog_grid(shape, 1.0), VolumeOptions{"", 500.0});
    PyramidOptions po;
    po.levels = 3;
    const Pyramid pyr = build_pyramid(vol.phi, po);
    for (DistanceMethod m : {DistanceMethod::FastSweeping, DistanceMethod::NewtonBand, DistanceMethod::FootTransfer}) {
        CAPTURE(distance_method_name(m));
        DistanceOptions dopt;
        dopt.method = m;
        auto build = [&](int threads) {
            tbb::global_control gc(tbb::global_control::max_allowed_parallelism, size_t(threads));
            return build_distance_fields(pyr.levels, dopt);
        };
        const auto a = build(1), b = build(2);
        REQUIRE(a.size() == b.size());
        for (size_t l = 0; l < a.size(); ++l) {
            CAPTURE(l);
            REQUIRE(a[l].distance);
            REQUIRE(b[l].distance);
            CHECK(a[l].distance->activeVoxelCount() == b[l].distance->activeVoxelCount());
            auto acc = b[l].distance->getConstAccessor();
            size_t diff = 0;
            for (auto it = a[l].distance->cbeginValueAll(); it; ++it) {
                openvdb::CoordBBox bb;
                it.getBoundingBox(bb);
                if (acc.getValue(bb.min()) != *it || acc.isValueOn(bb.min()) != it.isValueOn()) ++diff;
            }
            CHECK(diff == 0);
        }
    }
}

TEST_CASE("distance options out of range throw OptionError", "[distance]")
{
    const Volume vol = make_volume(make_level_set_grid(standard_shape(ShapeKind::Sphere, 32), 1.0));
    DistanceOptions d;
    d.bandVoxels = 0.0;
    CHECK_THROWS_AS(build_distance_field(vol.phi, 0, d), OptionError);
    d.bandVoxels = 3.0;
    d.sweeps = 0;
    CHECK_THROWS_AS(build_distance_field(vol.phi, 0, d), OptionError);
}

TEST_CASE("foot transfer: within 0.1 voxel at voxel sizes 0.005 and 3.7 and on anisotropic voxels", "[distance]")
{
    DistanceOptions dopt;
    dopt.method = DistanceMethod::FootTransfer;
    for (double h : {0.005, 3.7}) {
        CAPTURE(h);
        const TestShape shape = standard_shape(ShapeKind::HollowSphere, 64, h);
        const Volume vol = make_volume(make_level_set_grid(shape, h, 4.0));
        size_t band = 0;
        const LevelField f = build_distance_field(vol.phi, 0, dopt, &band);
        REQUIRE(f.distance);
        CHECK(f.bandWidth == Approx(3.0 * h));
        CHECK(band > 0);
        const ErrorStats e = distance_error(f, shape, 2.5, 5);
        CAPTURE(e.mean, e.max);
        CHECK(e.max < 0.1);
        CHECK(e.mean < 0.03);
    }
    // Voxels 1 x 1 x 2 (the distance stage takes any linear map; the feet are compared in world units).
    const TestShape shape = standard_shape(ShapeKind::Sphere, 64, 1.0);
    openvdb::math::Transform::Ptr xf = openvdb::math::Transform::createLinearTransform(
        openvdb::math::Mat4d(1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1));
    auto ls = make_level_set_grid(shape, xf, 4.0);
    const LevelField f = build_distance_field(ls, 0, dopt);
    REQUIRE(f.distance);
    DistanceOptions nb;
    nb.method = DistanceMethod::NewtonBand;
    const LevelField g = build_distance_field(ls, 0, nb);
    // Errors in x voxels (1). Within 1.5 of them: as on cubic voxels. Across the band: no worse than the
    // Newton walk at every voxel (both measured 0.27 at the band's edge, where the trilinear stencil
    // spans 2 along z and reaches the clamped values).
    const ErrorStats near = distance_error(f, shape, 1.5, 6), all = distance_error(f, shape, 2.5, 6),
                     ref = distance_error(g, shape, 2.5, 6);
    CAPTURE(near.mean, near.max, all.mean, all.max, ref.mean, ref.max);
    CHECK(near.max < 0.05);
    CHECK(near.mean < 0.03);
    CHECK(all.max <= ref.max + 0.01);
    CHECK(all.mean <= ref.mean + 0.005);
}
