#include "helpers.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/field.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>
#include <openvdb/io/File.h>
#include <openvdb/tools/SignedFloodFill.h>
#include <openvdb/tools/ValueTransformer.h>
#include <openvdb/tools/VolumeToMesh.h>
#include <tbb/global_control.h>

#include <filesystem>
#include <fstream>
#include <array>
#include <cstring>
#include <functional>
#include <numeric>
#include <random>
#include <set>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {

/// Values of `a` (all of them, tiles included) that differ from `b`'s bit for bit or in their active state.
size_t values_differ(const openvdb::FloatGrid& a, const openvdb::FloatGrid& b)
{
    auto acc = b.getConstAccessor();
    size_t differ = 0;
    for (auto it = a.cbeginValueAll(); it; ++it) {
        const float x = *it, y = acc.getValue(it.getCoord());
        differ += std::memcmp(&x, &y, sizeof(float)) != 0 || acc.isValueOn(it.getCoord()) != it.isValueOn();
    }
    return differ;
}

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

/// The i-th of a fixed spiral of unit directions (spread over the sphere).
Vec3 sphere_direction(int i)
{
    const double th = 0.37 * i, ph = 0.11 * i;
    return Vec3(std::sin(ph) * std::cos(th), std::sin(ph) * std::sin(th), std::cos(ph));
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

TEST_CASE("DoubleGrid input is converted to float, anisotropic voxels resampled to cubic on request", "[volume]")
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
        vo.anisotropy = Anisotropy::Resample;
        const Volume a = make_volume(g, vo);
        CHECK(a.resampled);
        CHECK_FALSE(a.inputTransform);
        CHECK(a.voxelSize == Approx(0.5));
        CHECK(a.phi->transform().hasUniformScale());
        CHECK(a.inputVoxelSize[2] == Approx(1.25));
        // S^0 of the resampled grid against the analytic sphere (resampling is trilinear: a few % voxel).
        const LevelField f = field_of(a);
        const auto smp = f.sampler();
        double worst = 0.0;
        for (int i = 0; i < 500; ++i) {
            const Vec3 p = sphere_direction(i) * (9.0 + 0.3 * std::sin(1.7 * i));
            worst = std::max(worst, std::abs(smp.distance(p) - s2.sdf(p)));
        }
        CHECK(worst < 0.1 * 1.25);  // a tenth of the coarsest input spacing
    }
}

TEST_CASE("anisotropic voxels in index space: the input's samples in a cubic index space, mapped back exactly",
          "[volume]")
{
    auto xf = openvdb::math::Transform::createLinearTransform(1.0);
    xf->preScale(openvdb::Vec3d(0.5, 0.5, 1.25));
    xf->postTranslate(openvdb::Vec3d(3.0, -2.0, 1.0));
    const Vec3 c0(3.0, -2.0, 1.0);
    const TestShape s2 = sphere_shape(9.0, c0);
    for (bool ls : {true, false}) {
        CAPTURE(ls);
        auto g = ls ? make_level_set_grid(s2, xf, 4.0) : make_fog_grid(s2, xf);
        VolumeOptions vo;
        vo.iso = ls ? 0.0 : 500.0;
        vo.anisotropy = Anisotropy::IndexSpace; // (the default, Auto, resamples a stretch of 2.5)
        const Volume a = make_volume(g, vo);
        CHECK_FALSE(a.resampled);
        REQUIRE(a.inputTransform);
        CHECK(a.activeVoxels == g->activeVoxelCount());  // no new samples
        CHECK(a.voxelSize == Approx(0.5));
        CHECK(a.phi->transform().hasUniformScale());
        CHECK_FALSE(a.input_world_mirrors());
        // index i of phi's working space is index i of the input: the map is the input's transform
        for (const openvdb::Vec3d ijk : {openvdb::Vec3d(0, 0, 0), openvdb::Vec3d(3, -7, 11), openvdb::Vec3d(-5, 2, 9)}) {
            const openvdb::Vec3d w = a.to_input_world(a.phi->transform().indexToWorld(ijk));
            const openvdb::Vec3d e = xf->indexToWorld(ijk);
            CHECK((w - e).length() < 1e-9);
        }
        // S^0 in the working space, mapped to the world, is the sampled sphere: points of the analytic
        // sphere pulled into the working space have |phi| within a tenth of the coarsest spacing.
        const LevelField f = field_of(a);
        const auto smp = f.sampler();
        double worst = 0.0;
        for (int i = 0; i < 500; ++i) {
            const openvdb::Vec3d p = c0 + sphere_direction(i) * 9.0;
            const openvdb::Vec3d q = a.phi->transform().indexToWorld(xf->worldToIndex(p));
            worst = std::max(worst, std::abs(smp.distance(q)));  // working-space units
        }
        CHECK(worst < 0.1 * 1.25);
    }
    // a mirroring transform is reported, so callers can keep meshes wound outward
    auto mx = openvdb::math::Transform::createLinearTransform(1.0);
    mx->preScale(openvdb::Vec3d(-0.5, 0.5, 1.25));
    VolumeOptions index;
    index.iso = 500.0;
    index.anisotropy = Anisotropy::IndexSpace;
    const Volume m = make_volume(make_fog_grid(sphere_shape(9.0), mx), index);
    REQUIRE(m.inputTransform);
    CHECK(m.input_world_mirrors());
    // refusing is still possible
    VolumeOptions refuse;
    refuse.iso = 500.0;
    refuse.anisotropy = Anisotropy::Refuse;
    CHECK_THROWS_AS(make_volume(make_fog_grid(sphere_shape(9.0), xf), refuse), InputError);
    // Anisotropic voxels too small for OpenVDB's cubic working transform (its maps refuse a determinant
    // below 3e-15, so createLinearTransform(smallest voxel) throws): an InputError naming the fix, not
    // OpenVDB's untyped ArithmeticError (vdb fuzz target). The input's own map is allowed (its determinant
    // is 0.625 k); a smallest voxel of 5e-4 still reads.
    auto grid = make_fog_grid(sphere_shape(9.0, c0), xf);
    for (const double k : {1e-3, 1e-6}) {
        CAPTURE(k);
        auto g = grid->deepCopy();
        auto thin = openvdb::math::Transform::createLinearTransform(1.0);
        thin->preScale(openvdb::Vec3d(0.5, 0.5 * k, 1.25));
        g->setTransform(thin);
        if (k > 1e-5) {
            CHECK(make_volume(g, VolumeOptions{"", 500.0}).voxelSize == Approx(0.5 * k));
        } else {
            CHECK_THROWS_AS(make_volume(g, VolumeOptions{"", 500.0}), InputError);
            CHECK_THAT(message_of([&] { make_volume(g, VolumeOptions{"", 500.0}); }),
                       Catch::Contains("OpenVDB cannot build a transform with voxels below"));
        }
    }
}

TEST_CASE("anisotropic voxels (default, Auto): index space up to a stretch of 2, resampled beyond", "[volume]")
{
    auto with = [](openvdb::math::Mat4d m) {
        return openvdb::math::Transform::createLinearTransform(m);
    };
    auto scale = [&](double x, double y, double z) {
        openvdb::math::Mat4d m = openvdb::math::Mat4d::identity();
        m.preScale(openvdb::Vec3d(x, y, z));
        return with(m);
    };
    auto has = [](const Volume& v, const std::string& what) {
        for (const std::string& w : v.warnings)
            if (w.find(what) != std::string::npos) return true;
        return false;
    };
    const TestShape s = sphere_shape(9.0);
    for (bool ls : {true, false}) {
        CAPTURE(ls);
        auto grid = [&](openvdb::math::Transform::Ptr xf) { return ls ? make_level_set_grid(s, xf, 4.0) : make_fog_grid(s, xf); };
        VolumeOptions vo;
        vo.iso = ls ? 0.0 : 500.0;
        // 0.5 x 0.5 x 0.8: a stretch of 1.6, kept in index space
        const Volume mild = make_volume(grid(scale(0.5, 0.5, 0.8)), vo);
        CHECK_FALSE(mild.resampled);
        CHECK(mild.inputTransform);
        // 0.5 x 0.5 x 1.25 (CT slices 2.5x their pixels): resampled to cubic voxels of 0.5
        const Volume ct = make_volume(grid(scale(0.5, 0.5, 1.25)), vo);
        CHECK(ct.resampled);
        CHECK_FALSE(ct.inputTransform);
        CHECK(ct.voxelSize == Approx(0.5));
        CHECK(has(ct, "stretches 2.5:1"));
        // a shear with equal voxel edges along x and z but a stretch of 4 (singular values 2 and 0.5)
        openvdb::math::Mat4d sh = openvdb::math::Mat4d::identity();
        sh(1, 0) = 1.5; // row-vector convention: index y adds 1.5 along world x
        const Volume sheared = make_volume(grid(with(sh)), vo);
        CHECK(sheared.resampled);
        CHECK(has(sheared, "stretches 4:1"));
        // the threshold is an option
        VolumeOptions loose = vo;
        loose.resampleAboveStretch = 3.0;
        CHECK_FALSE(make_volume(grid(scale(0.5, 0.5, 1.25)), loose).resampled);
        // a stretch so large that resampling would multiply the voxels by more than 16 stays in index
        // space, with a warning (memory stays bounded by what the file holds)
        const Volume thin = make_volume(grid(scale(0.5, 0.5, 9.0)), vo);
        CHECK_FALSE(thin.resampled);
        CHECK(has(thin, "would multiply the voxels by 18"));
    }
    VolumeOptions bad;
    bad.iso = 500.0;
    bad.resampleAboveStretch = 0.5;
    CHECK_THROWS_AS(make_volume(make_fog_grid(s, scale(0.5, 0.5, 1.25)), bad), OptionError);
}

TEST_CASE("anisotropic voxels resampled: bit for bit the same grid for any thread count and run", "[volume][threads]")
{
    // OpenVDB's GridTransformer gave the CT liver (0.62 x 0.62 x 1.33) a different resampled grid from run
    // to run (per-thread trees merged in any order, each leaf's box stepped by accumulated increments), so
    // the mesh differed too; resample_trilinear() in volume.cpp samples each voxel at its own position.
    for (double h : {0.005, 1.0, 3.7}) {
        const TestShape shape = standard_shape(ShapeKind::Vessel, 48, h);
        auto xf = openvdb::math::Transform::createLinearTransform(h);
        xf->preScale(openvdb::Vec3d(0.5, 0.5, 1.4)); // stretch 2.8: resampled by default
        for (bool ls : {false, true}) {
            CAPTURE(h, ls);
            auto grid = ls ? make_level_set_grid(shape, xf, 3.0) : make_fog_grid(shape, xf);
            VolumeOptions vo;
            vo.iso = ls ? 0.0 : 500.0;
            std::vector<Volume> runs;
            for (int threads : {2, 1, 2, 2}) {
                tbb::global_control gc(tbb::global_control::max_allowed_parallelism, size_t(threads));
                runs.push_back(make_volume(grid, vo));
            }
            const Volume& ref = runs.front();
            REQUIRE(ref.resampled);
            CHECK(ref.voxelSize == Approx(0.5 * h));
            CHECK(ref.phi->tree().leafCount() > 100); // enough leaves for the threads to share them
            for (size_t k = 1; k < runs.size(); ++k) {
                CAPTURE(k);
                const Volume& v = runs[k];
                CHECK(v.activeVoxels == ref.activeVoxels);
                CHECK(v.phi->tree().leafCount() == ref.phi->tree().leafCount());
                CHECK(values_differ(*v.phi, *ref.phi) == 0);
            }
        }
    }
}

TEST_CASE("read_volume: a file cut anywhere in its voxel data is an InputError, a whole one reads exactly",
          "[volume][errors]")
{
    namespace fs = std::filesystem;
    const TestShape shape = standard_shape(ShapeKind::Torus, 48);
    auto density = make_fog_grid(shape, 1.0);
    density->setName("density");
    for (bool blosc : {false, true}) {
        CAPTURE(blosc);
        const std::string whole = temp_path(blosc ? "whole_blosc.vdb" : "whole_zip.vdb");
        {
            openvdb::io::File f(whole);
            if (blosc && openvdb::io::Archive::hasBloscCompression())
                f.setCompression(openvdb::io::COMPRESS_BLOSC | openvdb::io::COMPRESS_ACTIVE_MASK);
            f.write({density});
            f.close();
        }
        VolumeOptions vo;
        vo.iso = 500.0;
        const Volume v = read_volume(whole, vo);  // loaded in parallel: the same values as the grid
        size_t differ = 0;
        for (auto it = density->cbeginValueOn(); it; ++it)
            differ += v.phi->tree().getValue(it.getCoord()) != float(-(double(*it) - 500.0));
        CHECK(differ == 0);
        CHECK(v.activeVoxels == density->activeVoxelCount());
        const auto size = fs::file_size(whole);
        for (double cut : {0.2, 0.5, 0.8, 0.95, 0.99, 0.999}) {
            CAPTURE(cut);
            const std::string part = temp_path("cut.vdb");
            fs::copy_file(whole, part, fs::copy_options::overwrite_existing);
            fs::resize_file(part, uintmax_t(double(size) * cut));
            CHECK_THROWS_AS(read_volume(part, vo), InputError);
        }
    }
}

TEST_CASE("read_volume gives make_volume's phi bit for bit, at any voxel size and thread count", "[volume][threads]")
{
    // The read stage decodes the leaves in parallel from the mapped file (no private copy of it) and checks
    // every value for NaN straight over the leaf buffers: the result must be the in-memory normalization's.
    for (double h : {0.005, 1.0, 3.7}) {
        const TestShape shape = standard_shape(ShapeKind::Vessel, 40, h);
        for (bool ls : {false, true}) {
            CAPTURE(h, ls);
            auto grid = ls ? make_level_set_grid(shape, h) : make_fog_grid(shape, h);
            const std::string path = temp_path("read.vdb");
            {
                openvdb::io::File f(path);
                f.write({grid});
                f.close();
            }
            VolumeOptions vo;
            vo.iso = ls ? 0.0 : 500.0;
            const Volume ref = make_volume(grid, vo);
            for (int threads : {1, 2}) {
                CAPTURE(threads);
                tbb::global_control gc(tbb::global_control::max_allowed_parallelism, size_t(threads));
                const Volume v = read_volume(path, vo);
                CHECK(v.voxelSize == Approx(h));
                CHECK(v.activeVoxels == ref.activeVoxels);
                CHECK(v.phi->tree().leafCount() == ref.phi->tree().leafCount());
                CHECK(v.phi->background() == ref.phi->background());
                CHECK(values_differ(*v.phi, *ref.phi) == 0);
            }
        }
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

    // Transforms OpenVDB reads but cannot use (vdb fuzz target, minimized inputs): a scale of
    // 1 x 2.4e-299 x 1, and a map it cannot make affine. Both are InputErrors naming the transform, not
    // OpenVDB's untyped ArithmeticError.
    const fs::path regressions = fs::path(VDB_ISOFIT_SOURCE_DIR) / "tests" / "fuzz" / "regressions";
    for (const char* name : {"vdb_tiny_anisotropic_voxels_arithmeticerror.vdb",
                             "vdb_singular_scale_map_getaffinemap_arithmeticerror.vdb"}) {
        CAPTURE(name);
        const std::string copy = temp_path(name);
        fs::copy_file(regressions / name, copy, fs::copy_options::overwrite_existing);
        CHECK_THROWS_AS(read_volume(copy), InputError);
        const std::string msg = message_of([&] { read_volume(copy); });
        check_one_line(msg);
        CHECK_THAT(msg, Catch::Contains("transform"));
    }

    // The far end: voxels or an origin whose world coordinates leave 32-bit float range (mha fuzz input:
    // spacing 1e300) are refused by name; a voxel of 1e30 still reads.
    for (const double h : {1e30, 1e35}) {
        CAPTURE(h);
        auto g = density->deepCopy();
        g->setTransform(openvdb::math::Transform::createLinearTransform(h));
        if (h < 1e33) {
            CHECK(make_volume(g, VolumeOptions{"", 500.0}).voxelSize == Approx(h));
        } else {
            const std::string msg = message_of([&] { make_volume(g, VolumeOptions{"", 500.0}); });
            check_one_line(msg);
            CHECK_THAT(msg, Catch::Contains("beyond what 32-bit float coordinates and distances hold"));
        }
    }
    auto far = density->deepCopy();
    auto moved = openvdb::math::Transform::createLinearTransform(1.0);
    moved->postTranslate(openvdb::Vec3d(0.0, 2e36, 0.0));
    far->setTransform(moved);
    CHECK_THROWS_AS(make_volume(far, VolumeOptions{"", 500.0}), InputError);
}

namespace {

struct PolyTopology
{
    size_t points = 0, polygons = 0;
    long euler = 0;
    int components = 0;
    double signedVolume = 0.0;  ///< divergence theorem over the polygons (fan-split): > 0 when wound outward
};

PolyTopology poly_topology(const std::vector<openvdb::Vec3s>& P, const std::vector<openvdb::Vec3I>& T,
                           const std::vector<openvdb::Vec4I>& Q)
{
    PolyTopology t;
    t.points = P.size();
    t.polygons = T.size() + Q.size();
    std::vector<int> parent(P.size());
    std::iota(parent.begin(), parent.end(), 0);
    std::function<int(int)> find = [&](int x) { return parent[x] == x ? x : parent[x] = find(parent[x]); };
    std::set<std::pair<unsigned, unsigned>> edges;
    std::vector<char> used(P.size(), 0);
    auto poly = [&](const unsigned* v, int n) {
        for (int k = 0; k < n; ++k) {
            const unsigned a = v[k], b = v[(k + 1) % n];
            used[a] = 1;
            parent[find(int(a))] = find(int(b));
            edges.insert({std::min(a, b), std::max(a, b)});
        }
        for (int k = 1; k + 1 < n; ++k) {
            const openvdb::Vec3d a(P[v[0]]), b(P[v[k]]), c(P[v[k + 1]]);
            t.signedVolume += a.dot(b.cross(c)) / 6.0;
        }
    };
    for (const auto& x : T) poly(x.asPointer(), 3);
    for (const auto& x : Q) poly(x.asPointer(), 4);
    std::set<int> roots;
    long V = 0;
    for (size_t i = 0; i < P.size(); ++i)
        if (used[i]) {
            ++V;
            roots.insert(find(int(i)));
        }
    t.components = int(roots.size());
    t.euler = V - long(edges.size()) + long(t.polygons);
    return t;
}

/// White-noise density on the box [lo, hi)^3: uniform reals in [0, top), or integers 0..top when `integer`.
openvdb::FloatGrid::Ptr noise_grid(unsigned seed, int lo, int hi, float top, bool integer)
{
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(0.0f, top);
    std::uniform_int_distribution<int> n(0, int(top));
    auto f = openvdb::FloatGrid::create(0.0f);
    auto acc = f->getAccessor();
    for (int i = lo; i < hi; ++i)
        for (int j = lo; j < hi; ++j)
            for (int k = lo; k < hi; ++k) acc.setValue({i, j, k}, integer ? float(n(rng)) : u(rng));
    return f;
}

} // namespace

TEST_CASE("marching_cubes: the topology OpenVDB's mesher gives on the input grid, wound outward", "[volume]")
{
    // Random density (white noise) has many ambiguous cells, where meshing phi instead of the density
    // connects the other side; marching_cubes must reproduce volumeToMesh on the input exactly.
    auto f = noise_grid(7, 2, 22, 1000.0f, false);
    VolumeOptions vo;
    vo.iso = 500.0;
    const Volume fog = make_volume(f, vo);
    REQUIRE(phi_is_density(*fog.phi));

    std::vector<openvdb::Vec3s> P;
    std::vector<openvdb::Vec3I> T;
    std::vector<openvdb::Vec4I> Q;
    openvdb::tools::volumeToMesh(*f, P, T, Q, 500.0, 0.0, false);
    const PolyTopology ref = poly_topology(P, T, Q);

    const IsoPolygons mc = marching_cubes(*fog.phi);
    CHECK(mc.isoShift == 0.0);
    const PolyTopology got = poly_topology(mc.points, mc.triangles, mc.quads);
    CHECK(got.points == ref.points);
    CHECK(got.polygons == ref.polygons);
    CHECK(got.euler == ref.euler);
    CHECK(got.components == ref.components);
    CHECK(got.signedVolume > 0.0);  // outward: the material is above the iso-value, inside the noise box

    // In place: the same polygons, and phi comes back bit for bit.
    {
        auto work = fog.phi->deepCopy();
        const IsoPolygons ip = marching_cubes_in_place(*work);
        CHECK(ip.points == mc.points);
        CHECK(ip.quads == mc.quads);
        CHECK(ip.triangles == mc.triangles);
        CHECK(work->getGridClass() == fog.phi->getGridClass());
        CHECK(work->background() == fog.phi->background());
        size_t differ = 0;
        for (auto it = fog.phi->cbeginValueAll(); it; ++it) {
            const float a = *it, b = work->tree().getValue(it.getCoord());
            differ += std::memcmp(&a, &b, sizeof(float)) != 0;
        }
        CHECK(differ == 0);
    }

    // Meshing phi as it is resolves the ambiguous cells the other way: the test above can tell them apart.
    auto tagged = fog.phi->deepCopy();
    tagged->setGridClass(openvdb::GRID_LEVEL_SET);
    const IsoPolygons other = marching_cubes(*tagged);
    const PolyTopology alt = poly_topology(other.points, other.triangles, other.quads);
    CHECK(alt.polygons == ref.polygons);
    CHECK((alt.euler != ref.euler || alt.components != ref.components));
    CHECK(alt.signedVolume > 0.0);

    // A level set is meshed as it is: same as volumeToMesh on it.
    auto ls = f->deepCopy();
    openvdb::tools::foreach(ls->beginValueAll(),
                            [](const openvdb::FloatGrid::ValueAllIter& it) { it.setValue(500.0f - *it); });
    ls->tree().root().setBackground(500.0f, false);
    ls->setGridClass(openvdb::GRID_LEVEL_SET);
    const Volume lsv = make_volume(ls);
    REQUIRE_FALSE(phi_is_density(*lsv.phi));
    P.clear(); T.clear(); Q.clear();
    openvdb::tools::volumeToMesh(*ls, P, T, Q, 0.0, 0.0, false);
    const PolyTopology lref = poly_topology(P, T, Q);
    const PolyTopology lgot = poly_topology(marching_cubes(*lsv.phi).points, marching_cubes(*lsv.phi).triangles,
                                            marching_cubes(*lsv.phi).quads);
    CHECK(lgot.polygons == lref.polygons);
    CHECK(lgot.euler == lref.euler);
    CHECK(lgot.components == lref.components);
    CHECK(lgot.euler == alt.euler);  // same field, same side
    CHECK(lgot.signedVolume > 0.0);
}

TEST_CASE("marching_cubes: samples exactly at the iso-value count as inside, points stay distinct", "[volume]")
{
    // Integer density with an integer iso: many samples equal it.
    auto f = noise_grid(11, 1, 15, 4.0f, true);
    VolumeOptions vo;
    vo.iso = 2.0;
    const Volume fog = make_volume(f, vo);
    const IsoPolygons mc = marching_cubes(*fog.phi);
    CHECK(mc.isoShift > 0.0);
    CHECK(mc.isoShift < 1e-3 * (fog.phiMax - fog.phiMin));
    // Samples equal to the iso count as material, as in OpenVDB on the density (value < iso is outside):
    // same polygons as volumeToMesh on the density at the iso-value itself.
    std::vector<openvdb::Vec3s> P;
    std::vector<openvdb::Vec3I> T;
    std::vector<openvdb::Vec4I> Q;
    openvdb::tools::volumeToMesh(*f, P, T, Q, 2.0, 0.0, false);
    const PolyTopology ref = poly_topology(P, T, Q);
    const PolyTopology got = poly_topology(mc.points, mc.triangles, mc.quads);
    CHECK(got.polygons == ref.polygons);
    // distinct points: no two share a position
    std::set<std::array<float, 3>> pos;
    for (const auto& p : mc.points) pos.insert({p[0], p[1], p[2]});
    CHECK(pos.size() == mc.points.size());
}
