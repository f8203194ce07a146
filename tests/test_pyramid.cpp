#include "helpers.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/pyramid.h"
#include "vdb_isofit/field.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>
#include <openvdb/tools/Interpolation.h>
#include <tbb/global_control.h>

#include <cmath>
#include <random>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {

/// A random sparse phi grid: random voxels (values, active states) around the origin (negative coords
/// too), plus leaf-sized and larger tiles, active and inactive, with background `bg`.
openvdb::FloatGrid::Ptr random_phi(unsigned seed, float bg, bool levelSetLike)
{
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> val(-2.0f, 2.0f);
    std::uniform_int_distribution<int> coord(-20, 19);
    auto g = openvdb::FloatGrid::create(bg);
    auto acc = g->getAccessor();
    for (int n = 0; n < 4000; ++n) {
        const openvdb::Coord c(coord(rng), coord(rng), coord(rng));
        if (rng() % 4 == 0) acc.setValueOff(c, val(rng));
        else acc.setValueOn(c, val(rng));
    }
    // Leaf-sized tiles (8^3), one active and one inactive, at aligned positions outside the voxels.
    g->tree().addTile(1, openvdb::Coord(24, 0, 0), -1.5f, true);
    g->tree().addTile(1, openvdb::Coord(-32, 8, 0), levelSetLike ? -bg : 0.7f, false);
    // A 128^3 tile far away (inactive "inside" for the level-set-like grid, active for the fog-like one).
    g->tree().addTile(2, openvdb::Coord(128, 0, 0), levelSetLike ? -bg : -0.25f, !levelSetLike);
    return g;
}

void check_against_brute_force(const openvdb::FloatGrid& fine, const openvdb::FloatGrid& coarse,
                               const openvdb::CoordBBox& coarseBox)
{
    auto facc = fine.getConstAccessor();
    auto cacc = coarse.getConstAccessor();
    size_t mismatches = 0, checked = 0;
    for (auto it = coarseBox.begin(); it; ++it) {
        const openvdb::Coord c = *it;
        float m = std::numeric_limits<float>::max();
        bool on = false;
        for (int d = 0; d < 8; ++d) {
            const openvdb::Coord f(2 * c.x() + ((d >> 2) & 1), 2 * c.y() + ((d >> 1) & 1), 2 * c.z() + (d & 1));
            m = std::min(m, facc.getValue(f));
            on = on || facc.isValueOn(f);
        }
        ++checked;
        if (cacc.getValue(c) != m || cacc.isValueOn(c) != on) ++mismatches;
    }
    CHECK(checked > 0);
    CHECK(mismatches == 0);
}

} // namespace

TEST_CASE("max_dilate equals a brute-force dense 2x2x2 minimum on random grids, both conventions",
          "[pyramid]")
{
    for (unsigned seed : {1u, 2u, 3u}) {
        for (bool ls : {false, true}) {
            CAPTURE(seed, ls);
            const float bg = ls ? 3.0f : 500.0f;
            auto fine = random_phi(seed, bg, ls);
            auto coarse = max_dilate(*fine);
            CHECK(coarse->background() == bg);
            // Data, tiles and background around them (coarse coords -16..79 cover the 128^3 tile's start).
            check_against_brute_force(*fine, *coarse, openvdb::CoordBBox(openvdb::Coord(-16), openvdb::Coord(20)));
            check_against_brute_force(*fine, *coarse,
                                      openvdb::CoordBBox(openvdb::Coord(60, -4, -4), openvdb::Coord(70, 4, 4)));
            // Two levels down, again against the brute force of the level above.
            auto coarser = max_dilate(*coarse);
            check_against_brute_force(*coarse, *coarser, openvdb::CoordBBox(openvdb::Coord(-10), openvdb::Coord(36)));
        }
    }
}

TEST_CASE("max_dilate on analytic fog and level-set volumes (through make_volume) matches brute force",
          "[pyramid]")
{
    // Voxel sizes 0.005, 1 and 3.7: the step works on indices, so every size must give the brute force's
    // values, and the coarse transform must be the centred one of level 1 (voxel 2h).
    for (double h : {0.005, 1.0, 3.7}) {
        const TestShape shape = standard_shape(ShapeKind::Vessel, 48, h);
        for (bool ls : {false, true}) {
            CAPTURE(h, ls);
            auto grid = ls ? make_level_set_grid(shape, h) : make_fog_grid(shape, h);
            VolumeOptions vo;
            vo.iso = ls ? 0.0 : 500.0;
            const Volume vol = make_volume(grid, vo);
            auto coarse = max_dilate(*vol.phi);
            check_against_brute_force(*vol.phi, *coarse, openvdb::CoordBBox(openvdb::Coord(-16), openvdb::Coord(16)));
            CHECK(coarse->voxelSize()[0] == Approx(2.0 * h));
            CHECK(coarse->transform() == *level_transform(vol.phi->transform(), 1));
        }
    }
}

TEST_CASE("pyramid levels: voxel sizes and centred transforms", "[pyramid]")
{
    auto xf = openvdb::math::Transform::createLinearTransform(0.7);
    xf->postTranslate(openvdb::Vec3d(1.25, -3.0, 0.5));
    const TestShape shape = standard_shape(ShapeKind::Sphere, 64, 0.7);
    auto grid = make_level_set_grid(shape, xf);
    const Volume vol = make_volume(grid);
    PyramidOptions po;
    po.levels = 4;
    const Pyramid pyr = build_pyramid(vol.phi, po);
    REQUIRE(pyr.levels.size() == 4);
    REQUIRE(pyr.stats.levels == 4);
    for (int l = 0; l < 4; ++l) {
        CAPTURE(l);
        const auto& g = *pyr.levels[l];
        const double s = std::ldexp(1.0, l);
        CHECK(g.voxelSize()[0] == Approx(0.7 * s));
        CHECK(g.voxelSize()[1] == Approx(0.7 * s));
        CHECK(pyr.stats.voxelSize[l] == Approx(0.7 * s));
        for (const openvdb::Coord i : {openvdb::Coord(0), openvdb::Coord(3, -2, 5), openvdb::Coord(-7, 1, 0)}) {
            const openvdb::Vec3d expected =
                xf->indexToWorld(openvdb::Vec3d(i.x(), i.y(), i.z()) * s + openvdb::Vec3d(0.5 * (s - 1.0)));
            const openvdb::Vec3d got = g.transform().indexToWorld(i);
            CHECK((got - expected).length() < 1e-9);
        }
    }
    // The coarse sample sits at the centre of its 2x2x2 fine block.
    const auto& f = pyr.levels[1]->transform();
    const openvdb::Vec3d centre = 0.5 * (xf->indexToWorld(openvdb::Coord(2, 4, 6)) + xf->indexToWorld(openvdb::Coord(3, 5, 7)));
    CHECK((f.indexToWorld(openvdb::Coord(1, 2, 3)) - centre).length() < 1e-9);
}

TEST_CASE("enclosing property on a random blob volume at every level (trilinear samples)", "[pyramid]")
{
    // Blob of ~56 voxels across: levels 1..3 have >= 7 voxels across the object (what the automatic rule
    // admits): there the property must hold at every sample. Level 4 (3.5 voxels across, below what the
    // rule admits) may violate it only within a fifth of a fine voxel of S^l (measured: max 0.2).
    const TestShape shape = standard_shape(ShapeKind::Blob, 64, 0.5);
    for (bool ls : {false, true}) {
        CAPTURE(ls);
        auto grid = ls ? make_level_set_grid(shape, 0.5) : make_fog_grid(shape, 0.5);
        VolumeOptions vo;
        vo.iso = ls ? 0.0 : 500.0;
        const Volume vol = make_volume(grid, vo);
        PyramidOptions po;
        po.levels = 5;
        const Pyramid pyr = build_pyramid(vol.phi, po);
        REQUIRE(pyr.levels.size() == 5);
        std::mt19937 rng(99);
        const openvdb::BBoxd b(shape.bounds.min() - openvdb::Vec3d(2.0), shape.bounds.max() + openvdb::Vec3d(2.0));
        std::uniform_real_distribution<double> ux(b.min()[0], b.max()[0]), uy(b.min()[1], b.max()[1]),
            uz(b.min()[2], b.max()[2]);
        for (size_t l = 1; l < pyr.levels.size(); ++l) {
            CAPTURE(l);
            openvdb::tools::GridSampler<openvdb::FloatGrid, openvdb::tools::BoxSampler> fine(*pyr.levels[l - 1]),
                coarse(*pyr.levels[l]);
            LevelField lf;
            lf.phi = pyr.levels[l];
            lf.voxelSize = pyr.levels[l]->voxelSize()[0];
            const auto smp = lf.sampler();
            const double hf = pyr.levels[l - 1]->voxelSize()[0];
            size_t inside = 0, violations = 0;
            double worst = 0.0;  // fine voxels from S^l of the worst violation
            for (int n = 0; n < 60000; ++n) {
                const openvdb::Vec3d p(ux(rng), uy(rng), uz(rng));
                if (fine.wsSample(p) < 0.0f) {
                    ++inside;
                    if (!(coarse.wsSample(p) < 0.0f)) {
                        ++violations;
                        worst = std::max(worst, smp.distance(p) / hf);
                    }
                }
            }
            CHECK(inside > 1000);
            if (l <= 3) {
                CHECK(violations == 0);
            } else {
                CHECK(violations < inside / 100);
                CHECK(worst < 0.25);
            }
        }
    }
}

TEST_CASE("automatic level count: size rule and topology guard", "[pyramid]")
{
    SECTION("sphere: several levels, topology kept")
    {
        const TestShape shape = standard_shape(ShapeKind::Sphere, 96);
        const Volume vol = make_volume(make_level_set_grid(shape, 1.0));
        const Pyramid pyr = build_pyramid(vol.phi);
        CHECK(pyr.stats.automatic);
        CHECK(pyr.stats.levels >= 3);
        CHECK(pyr.stats.refusedByGuard == 0);
        REQUIRE(!pyr.stats.topology.empty());
        CHECK(pyr.stats.topology[0].components == 1);
        CHECK(pyr.stats.topology[0].eulerCharacteristic == 2);
    }
    SECTION("hollow sphere and torus keep their topology at every chosen level")
    {
        for (ShapeKind k : {ShapeKind::HollowSphere, ShapeKind::Torus}) {
            const TestShape shape = standard_shape(k, 96);
            const Volume vol = make_volume(make_fog_grid(shape, 1.0), VolumeOptions{"", 500.0});
            const Pyramid pyr = build_pyramid(vol.phi);
            CAPTURE(shape.name, pyr.stats.reason);
            REQUIRE(!pyr.stats.topology.empty());
            CHECK(pyr.stats.topology[0].components == shape.components);
            CHECK(pyr.stats.topology[0].eulerCharacteristic == shape.eulerCharacteristic);
            CHECK(pyr.stats.levels >= 2);
            for (int l = 0; l < pyr.stats.levels; ++l) {
                CHECK(pyr.stats.topology[l].components == shape.components);
                CHECK(pyr.stats.topology[l].eulerCharacteristic == shape.eulerCharacteristic);
            }
        }
    }
    SECTION("two spheres 3 voxels apart: the guard refuses the level that merges them")
    {
        TestShape a = sphere_shape(20.0, Vec3(-21.5, 0, 0)), b = sphere_shape(20.0, Vec3(21.5, 0, 0));
        TestShape two;
        two.name = "two spheres";
        two.sdf = [a, b](const Vec3& p) { return std::min(a.sdf(p), b.sdf(p)); };
        two.bounds = a.bounds;
        two.bounds.expand(b.bounds);
        const Volume vol = make_volume(make_level_set_grid(two, 1.0));
        const Pyramid pyr = build_pyramid(vol.phi);
        CAPTURE(pyr.stats.reason);
        CHECK(pyr.stats.topology[0].components == 2);
        CHECK(pyr.stats.refusedByGuard >= 1);
        CHECK(pyr.stats.levels < pyr.stats.sizeLimit);
        for (int l = 0; l < pyr.stats.levels; ++l) CHECK(pyr.stats.topology[l].components == 2);
    }
    SECTION("explicit levels override the rule")
    {
        const Volume vol = make_volume(make_level_set_grid(standard_shape(ShapeKind::Sphere, 48), 1.0));
        PyramidOptions po;
        po.levels = 2;
        CHECK(build_pyramid(vol.phi, po).levels.size() == 2);
        po.levels = -1;
        CHECK_THROWS_AS(build_pyramid(vol.phi, po), OptionError);
    }
}

TEST_CASE("pyramid is identical for 1 and 2 threads", "[pyramid][threads]")
{
    const TestShape shape = standard_shape(ShapeKind::Blob, 80);
    const Volume vol = make_volume(make_fog_grid(shape, 1.0), VolumeOptions{"", 500.0});
    PyramidOptions po;
    po.levels = 4;
    auto build = [&](int threads) {
        tbb::global_control gc(tbb::global_control::max_allowed_parallelism, size_t(threads));
        return build_pyramid(vol.phi, po);
    };
    const Pyramid p1 = build(1), p2 = build(2);
    REQUIRE(p1.levels.size() == p2.levels.size());
    for (size_t l = 0; l < p1.levels.size(); ++l) {
        CAPTURE(l);
        CHECK(p1.levels[l]->activeVoxelCount() == p2.levels[l]->activeVoxelCount());
        CHECK(p1.levels[l]->tree().leafCount() == p2.levels[l]->tree().leafCount());
        auto a2 = p2.levels[l]->getConstAccessor();
        size_t diff = 0;
        for (auto it = p1.levels[l]->cbeginValueAll(); it; ++it) {
            openvdb::CoordBBox b;
            it.getBoundingBox(b);
            if (a2.getValue(b.min()) != *it || a2.isValueOn(b.min()) != it.isValueOn()) ++diff;
        }
        CHECK(diff == 0);
    }
}
