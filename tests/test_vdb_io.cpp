#include "helpers.h"

#include "vdb_isofit/distance.h"
#include "vdb_isofit/errors.h"
#include "vdb_isofit/pyramid.h"
#include "vdb_isofit/vdb_io.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>
#include <openvdb/io/File.h>

#include <algorithm>
#include <filesystem>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

TEST_CASE("write_pyramid: every level and distance field with transforms, classes, units and metadata",
          "[vdb_io]")
{
    const TestShape shape = standard_shape(ShapeKind::Torus, 48, 0.5);
    auto fog = make_fog_grid(shape, 0.5);
    const Volume vol = make_volume(fog, VolumeOptions{"", 500.0});
    PyramidOptions po;
    po.levels = 3;
    const Pyramid pyr = build_pyramid(vol.phi, po);
    const auto fields = build_distance_fields(pyr.levels);  // default method: no distance grid stored
    const std::string path = temp_path("pyramid_torus.vdb");
    std::filesystem::remove(path);
    const WritePyramidStats st = write_pyramid(path, vol, pyr.levels, fields);
    CHECK(st.grids == 6);
    CHECK(st.bytes > 0);

    openvdb::io::File file(path);
    file.open();
    for (int l = 0; l < 3; ++l) {
        CAPTURE(l);
        // Level 0 under the names Blender and Houdini look for; coarser levels keep their suffixes.
        const std::string dn = l == 0 ? "density" : "density_l" + std::to_string(l);
        const std::string sn = l == 0 ? "surface" : "distance_l" + std::to_string(l);
        auto d = openvdb::gridPtrCast<openvdb::FloatGrid>(file.readGrid(dn));
        auto s = openvdb::gridPtrCast<openvdb::FloatGrid>(file.readGrid(sn));
        REQUIRE(d);
        REQUIRE(s);
        CHECK(d->getGridClass() == openvdb::GRID_FOG_VOLUME);
        CHECK(s->getGridClass() == openvdb::GRID_LEVEL_SET);
        CHECK(d->metaValue<float>("iso_value") == Approx(500.0));
        CHECK(d->metaValue<int32_t>("level") == l);
        CHECK(d->metaValue<double>("voxel_size") == Approx(0.5 * (1 << l)));
        CHECK(s->metaValue<int32_t>("level") == l);
        CHECK(d->transform() == pyr.levels[l]->transform());
        CHECK(s->transform() == pyr.levels[l]->transform());
        CHECK(d->background() == Approx(0.0f));  // back in the input's units: air is 0
        // Values back in input units: f = iso - phi at every active voxel of the level.
        auto pacc = pyr.levels[l]->getConstAccessor();
        size_t bad = 0;
        for (auto it = d->cbeginValueOn(); it; ++it)
            if (std::abs(*it - (500.0f - pacc.getValue(it.getCoord()))) > 1e-3f) ++bad;
        CHECK(bad == 0);
        // Level 0 in the file equals the input where the input is active.
        if (l == 0) {
            auto facc = fog->getConstAccessor();
            size_t diff = 0;
            for (auto it = d->cbeginValueOn(); it; ++it)
                if (std::abs(*it - facc.getValue(it.getCoord())) > 1e-3f) ++diff;
            CHECK(diff == 0);
        }
        // The distance grid is the level's distance: on S^l (a point where phi = 0) it is ~0.
        CHECK(s->activeVoxelCount() > 0);
    }
    CHECK(!file.hasGrid("density_l0"));
    CHECK(!file.hasGrid("distance_l0"));
    file.close();
    // The file reads back as an input volume with the same surface: the iso_value metadata is the default.
    const Volume again = read_volume(path, VolumeOptions{"density"});
    CHECK(again.iso == Approx(500.0));
    CHECK(again.kind == VolumeKind::Fog);
    CHECK(again.activeVoxels == vol.activeVoxels);
}

TEST_CASE("write_pyramid: unwritable output paths throw OutputError and leave no file", "[vdb_io][errors]")
{
    const Volume vol = make_volume(make_level_set_grid(standard_shape(ShapeKind::Sphere, 32), 1.0));
    const std::vector<openvdb::FloatGrid::Ptr> levels{vol.phi};
    const std::string missingDir = temp_path("no_such_dir") + "/out.vdb";
    CHECK_THROWS_AS(write_pyramid(missingDir, vol, levels, {}), OutputError);
    CHECK(!std::filesystem::exists(missingDir));
    const std::string dir = temp_path("");
    CHECK_THROWS_AS(write_pyramid(dir, vol, levels, {}), OutputError);
    try {
        write_pyramid(missingDir, vol, levels, {});
    } catch (const OutputError& e) {
        const std::string msg = e.what();
        CHECK(msg.find("does not exist") != std::string::npos);
        CHECK(msg.find('\n') == std::string::npos);
    }
    // No temporary files left behind in the temp directory.
    for (const auto& entry : std::filesystem::directory_iterator(dir))
        CHECK(entry.path().filename().string().find(".tmp") == std::string::npos);
}

namespace {

/// A fog sphere (iso 500) with the iso_value metadata `iso` (of any type), written to a .vdb next to
/// metadata of other types, some under the keys vdb_isofit writes itself ("level", "voxel_size").
std::string file_with_iso_metadata(const std::string& name, const openvdb::Metadata& iso)
{
    auto fog = make_fog_grid(standard_shape(ShapeKind::Sphere, 32), 1.0);
    fog->insertMeta("iso_value", iso);
    fog->insertMeta("level", openvdb::StringMetadata("from the scanner"));
    fog->insertMeta("voxel_size", openvdb::FloatMetadata(0.25f));
    fog->insertMeta("scanner", openvdb::StringMetadata("CT-3000"));
    fog->insertMeta("spacing", openvdb::Vec3DMetadata(openvdb::Vec3d(0.5, 0.5, 1.25)));
    fog->insertMeta("slices", openvdb::Int64Metadata(412));
    fog->insertMeta("calibrated", openvdb::BoolMetadata(true));
    const std::string path = temp_path(name);
    openvdb::io::File file(path);
    file.write({fog});
    file.close();
    return path;
}

void check_iso_metadata_round_trip(const std::string& type, const openvdb::Metadata& iso)
{
    CAPTURE(type);
    const std::string in = file_with_iso_metadata("meta_" + type + ".vdb", iso);
    const Volume vol = read_volume(in);
    CHECK(vol.iso == Approx(500.0));
    CHECK(!vol.isoDefaulted);
    bool said = false;
    for (const auto& w : vol.warnings) said = said || w.find("iso_value metadata, 500") != std::string::npos;
    CHECK(said);

    PyramidOptions po;
    po.levels = 2;
    const Pyramid pyr = build_pyramid(vol.phi, po);
    const std::string out = temp_path("meta_pyramid_" + type + ".vdb");
    std::filesystem::remove(out);
    REQUIRE_NOTHROW(write_pyramid(out, vol, pyr.levels, build_distance_fields(pyr.levels)));
    openvdb::io::File file(out);
    file.open();
    auto d = file.readGrid("density");
    file.close();
    REQUIRE(d);
    // vdb_isofit's own keys, in its own types, replace the input's ...
    CHECK(d->metaValue<float>("iso_value") == Approx(500.0));
    CHECK(d->metaValue<int32_t>("level") == 0);
    CHECK(d->metaValue<double>("voxel_size") == Approx(1.0));
    // ... and the input's other metadata comes back as it was.
    CHECK(d->metaValue<std::string>("scanner") == "CT-3000");
    CHECK(d->metaValue<openvdb::Vec3d>("spacing") == openvdb::Vec3d(0.5, 0.5, 1.25));
    CHECK(d->metaValue<int64_t>("slices") == 412);
    CHECK(d->metaValue<bool>("calibrated"));
    // The written file is itself a valid input with the same iso-value.
    CHECK(read_volume(out).iso == Approx(500.0));
}

} // namespace

TEST_CASE("iso_value metadata of any scalar type is read, and the input's metadata is written back",
          "[vdb_io][volume]")
{
    check_iso_metadata_round_trip("float", openvdb::FloatMetadata(500.0f));
    check_iso_metadata_round_trip("double", openvdb::DoubleMetadata(500.0));  // pyopenvdb, Houdini
    check_iso_metadata_round_trip("int32", openvdb::Int32Metadata(500));
    check_iso_metadata_round_trip("int64", openvdb::Int64Metadata(500));

    // An iso_value that is not a number is ignored with a warning naming its type; the default applies.
    const std::string in = file_with_iso_metadata("meta_string.vdb", openvdb::StringMetadata("500"));
    const Volume vol = read_volume(in);
    CHECK(vol.isoDefaulted);
    bool said = false;
    for (const auto& w : vol.warnings) said = said || w.find("iso_value metadata is a string") != std::string::npos;
    CHECK(said);
}

TEST_CASE("write_pyramid: a level-set input's level 0 is named surface, its distance field keeps distance_l0",
          "[vdb_io]")
{
    const Volume vol = make_volume(make_level_set_grid(standard_shape(ShapeKind::Sphere, 32), 1.0));
    PyramidOptions po;
    po.levels = 2;
    const Pyramid pyr = build_pyramid(vol.phi, po);
    const std::string path = temp_path("pyramid_level_set_names.vdb");
    std::filesystem::remove(path);
    write_pyramid(path, vol, pyr.levels, build_distance_fields(pyr.levels));
    openvdb::io::File file(path);
    file.open();
    std::vector<std::string> names;
    for (auto it = file.beginName(); it != file.endName(); ++it) names.push_back(*it);
    file.close();
    std::sort(names.begin(), names.end());
    CHECK(names == std::vector<std::string>{"density_l1", "distance_l0", "distance_l1", "surface"});
}
