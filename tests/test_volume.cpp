#include "helpers.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/field.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>
#include <openvdb/io/File.h>
#include <openvdb/tools/SignedFloodFill.h>

#include <filesystem>
#include <fstream>
#include <random>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {

void write_vdb(const std::string& path, const openvdb::GridPtrVec& grids)
{
    openvdb::io::File f(path);
    f.write(grids);
    f.close();
}

template<typename Fn>
std::string message_of(Fn&& fn)
{
    try {
        fn();
    } catch (const std::exception& e) {
        return e.what();
    }
    return "";
}

/// Max |d_a - d_b| in voxels at random points within `within` voxels of the analytic surface.
double surface_difference(const LevelField& a, const LevelField& b, const TestShape& shape, double within)
{
    const double h = a.voxelSize;
    std::mt19937 rng(21);
    const openvdb::BBoxd bb(shape.bounds.min() - Vec3(2 * h), shape.bounds.max() + Vec3(2 * h));
    std::uniform_real_distribution<double> ux(bb.min()[0], bb.max()[0]), uy(bb.min()[1], bb.max()[1]),
        uz(bb.min()[2], bb.max()[2]);
    const auto sa = a.sampler(), sb = b.sampler();
    double worst = 0.0;
    for (int n = 0; n < 3000;) {
        const Vec3 p(ux(rng), uy(rng), uz(rng));
        if (std::abs(shape.sdf(p)) > within * h) continue;
        worst = std::max(worst, std::abs(sa.distance(p) - sb.distance(p)) / h);
        ++n;
    }
    return worst;
}

LevelField field_of(const Volume& v)
{
    LevelField f;
    f.phi = v.phi;
    f.voxelSize = v.voxelSize;
    f.bandWidth = 3.0 * v.voxelSize;
    return f;
}

} // namespace

TEST_CASE("make_volume: conventions decided once (fog above iso, level set below), phi < 0 inside", "[volume]")
{
    const TestShape shape = standard_shape(ShapeKind::Sphere, 40);
    const Volume fog = make_volume(make_fog_grid(shape, 1.0), VolumeOptions{"", 500.0});
    CHECK(fog.kind == VolumeKind::Fog);
    CHECK(fog.sign == -1.0);
    CHECK(fog.iso == 500.0);
    CHECK(!fog.isoDefaulted);
    CHECK(fog.phi->tree().getValue(openvdb::Coord(0)) < 0.0f);       // centre: inside
    CHECK(fog.phi->background() > 0.0f);                             // far away: outside
    CHECK(fog.to_input_units(fog.phi->tree().getValue(openvdb::Coord(0))) == Approx(1000.0));

    const Volume ls = make_volume(make_level_set_grid(shape, 1.0));
    CHECK(ls.kind == VolumeKind::LevelSet);
    CHECK(ls.sign == 1.0);
    CHECK(ls.iso == 0.0);
    CHECK(ls.phi->tree().getValue(openvdb::Coord(0)) < 0.0f);
    CHECK(ls.phi->background() > 0.0f);

    // Fog without an iso-value: the documented default (midpoint of the range) with a warning.
    const Volume def = make_volume(make_fog_grid(shape, 1.0));
    CHECK(def.isoDefaulted);
    CHECK(def.iso == Approx(500.0));
    REQUIRE(def.warnings.size() == 1);
    CHECK(def.warnings[0].find("--iso") != std::string::npos);
}

TEST_CASE("fog and level-set versions of the same shape give the same S^0 within 0.1 voxel", "[volume]")
{
    for (ShapeKind k : {ShapeKind::Sphere, ShapeKind::Torus, ShapeKind::Vessel}) {
        const TestShape shape = standard_shape(k, 48, 0.5);
        CAPTURE(shape.name);
        const Volume fog = make_volume(make_fog_grid(shape, 0.5), VolumeOptions{"", 500.0});
        const Volume ls = make_volume(make_level_set_grid(shape, 0.5));
        CHECK(surface_difference(field_of(fog), field_of(ls), shape, 1.0) < 0.1);
    }
}

TEST_CASE("DoubleGrid input is converted to float; anisotropic voxels resampled to cubic", "[volume]")
{
    const TestShape shape = standard_shape(ShapeKind::Sphere, 40);
    auto fg = make_level_set_grid(shape, 1.0);
    auto dg = openvdb::DoubleGrid::create(double(fg->background()));
    dg->setTransform(fg->transform().copy());
    dg->setGridClass(openvdb::GRID_LEVEL_SET);
    for (auto it = fg->cbeginValueOn(); it; ++it) dg->tree().setValue(it.getCoord(), double(*it));
    openvdb::tools::signedFloodFill(dg->tree());
    const Volume v = make_volume(dg);
    CHECK(v.inputValueType == "double");
    CHECK(v.kind == VolumeKind::LevelSet);
    CHECK(v.activeVoxels == fg->activeVoxelCount());
    CHECK(surface_difference(field_of(v), field_of(make_volume(fg)), shape, 1.0) < 1e-3);

    // CT-like anisotropic voxels 0.5 x 0.5 x 1.25.
    auto xf = openvdb::math::Transform::createLinearTransform(1.0);
    xf->preScale(openvdb::Vec3d(0.5, 0.5, 1.25));
    const TestShape s2 = sphere_shape(9.0);
    for (bool ls : {true, false}) {
        CAPTURE(ls);
        auto g = ls ? make_level_set_grid(s2, xf, 4.0) : make_fog_grid(s2, xf);
        VolumeOptions vo;
        vo.iso = ls ? 0.0 : 500.0;
        const Volume a = make_volume(g, vo);
        CHECK(a.resampled);
        CHECK(a.voxelSize == Approx(0.5));
        CHECK(a.phi->transform().hasUniformScale());
        CHECK(a.inputVoxelSize[2] == Approx(1.25));
        // S^0 of the resampled grid against the analytic sphere (resampling is trilinear: a few % voxel).
        const LevelField f = field_of(a);
        const auto smp = f.sampler();
        double worst = 0.0;
        for (int i = 0; i < 500; ++i) {
            const double th = 0.37 * i, ph = 0.11 * i;
            const Vec3 dir(std::sin(ph) * std::cos(th), std::sin(ph) * std::sin(th), std::cos(ph));
            const Vec3 p = dir * (9.0 + 0.3 * std::sin(1.7 * i));
            worst = std::max(worst, std::abs(smp.distance(p) - s2.sdf(p)));
        }
        CHECK(worst < 0.1 * 1.25);  // a tenth of the coarsest input spacing
    }
}

TEST_CASE("bad input through the library: typed exceptions with one-line messages", "[volume][errors]")
{
    namespace fs = std::filesystem;
    const std::string good = temp_path("good.vdb");
    const TestShape shape = standard_shape(ShapeKind::Sphere, 32);
    auto density = make_fog_grid(shape, 1.0);
    auto vel = openvdb::Vec3SGrid::create();
    vel->setName("velocity");
    vel->tree().setValue(openvdb::Coord(0), openvdb::Vec3s(1, 0, 0));
    auto empty = openvdb::FloatGrid::create(0.0f);
    empty->setName("empty");
    write_vdb(good, {vel, density, empty});

    auto check_one_line = [](const std::string& msg) {
        CHECK(!msg.empty());
        CHECK(msg.find('\n') == std::string::npos);
    };
    // The default grid is the first float grid, not the vec3 one before it.
    CHECK(read_volume(good, VolumeOptions{"", 500.0}).gridName == "density");
    CHECK_THROWS_AS(read_volume(temp_path("missing.vdb")), InputError);
    check_one_line(message_of([&] { read_volume(temp_path("missing.vdb")); }));
    CHECK(message_of([&] { read_volume(temp_path("missing.vdb")); }).find("no such file") != std::string::npos);

    const std::string text = temp_path("not_a_vdb.vdb");
    std::ofstream(text) << "this is not a vdb file\n";
    CHECK_THROWS_AS(read_volume(text), InputError);
    check_one_line(message_of([&] { read_volume(text); }));

    const std::string truncated = temp_path("truncated.vdb");
    fs::copy_file(good, truncated, fs::copy_options::overwrite_existing);
    fs::resize_file(truncated, fs::file_size(good) / 2);
    CHECK_THROWS_AS(read_volume(truncated), InputError);
    check_one_line(message_of([&] { read_volume(truncated); }));

    const std::string noSuch = message_of([&] { read_volume(good, VolumeOptions{"nope"}); });
    CHECK_THROWS_AS(read_volume(good, VolumeOptions{"nope"}), InputError);
    CHECK(noSuch.find("density") != std::string::npos);  // lists the grids that exist
    CHECK(noSuch.find("velocity") != std::string::npos);
    check_one_line(noSuch);

    CHECK_THROWS_AS(read_volume(good, VolumeOptions{"velocity"}), InputError);
    CHECK(message_of([&] { read_volume(good, VolumeOptions{"velocity"}); }).find("vec3s") != std::string::npos);
    CHECK_THROWS_AS(read_volume(good, VolumeOptions{"empty"}), InputError);
    CHECK(message_of([&] { read_volume(good, VolumeOptions{"empty"}); }).find("empty") != std::string::npos);

    const std::string onlyVec = temp_path("only_vec3.vdb");
    write_vdb(onlyVec, {vel});
    CHECK_THROWS_AS(read_volume(onlyVec), InputError);

    // No surface: iso above every value (fog) / below every value; iso putting the background inside.
    CHECK_THROWS_AS(read_volume(good, VolumeOptions{"density", 2000.0}), NoSurfaceError);
    CHECK_THROWS_AS(read_volume(good, VolumeOptions{"density", -1.0}), NoSurfaceError);
    check_one_line(message_of([&] { read_volume(good, VolumeOptions{"density", 2000.0}); }));

    // Frustum transform.
    auto fr = make_fog_grid(shape, 1.0);
    fr->setTransform(openvdb::math::Transform::createFrustumTransform(
        openvdb::BBoxd(Vec3(0), Vec3(32)), 0.5, 10.0, 1.0));
    CHECK_THROWS_AS(make_volume(fr, VolumeOptions{"", 500.0}), InputError);
    CHECK_THROWS_AS(make_volume(openvdb::GridBase::ConstPtr()), InputError);
    CHECK_THROWS_AS(make_volume(density, VolumeOptions{"", std::nan("")}), OptionError);
}
