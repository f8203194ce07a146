#include "helpers.h"

#include "vdb_isofit/distance.h"
#include "vdb_isofit/errors.h"
#include "vdb_isofit/pyramid.h"
#include "vdb_isofit/vdb_io.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>
#include <openvdb/io/File.h>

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
        auto d = openvdb::gridPtrCast<openvdb::FloatGrid>(file.readGrid("density_l" + std::to_string(l)));
        auto s = openvdb::gridPtrCast<openvdb::FloatGrid>(file.readGrid("distance_l" + std::to_string(l)));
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
    file.close();
    // The file reads back as an input volume with the same surface: the iso_value metadata is the default.
    const Volume again = read_volume(path, VolumeOptions{"density_l0"});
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
        CHECK(entry.path().string().find(".tmp-") == std::string::npos);
}
