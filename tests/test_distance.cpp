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
