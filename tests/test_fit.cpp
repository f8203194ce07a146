// Tests of the fitting schedule (fit_hierarchy) on analytic fields, and of the stats JSON.
#include "fit_fixtures.h"
#include "helpers.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/fit.h"
#include "vdb_isofit/stats.h"

#include <catch2/catch.hpp>

#include <filesystem>
#include <fstream>
#include <sstream>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {
/// A three-level "pyramid" of a sphere (radius 20 at level 0; coarser levels dilated spheres).
std::vector<LevelField> sphere_levels()
{
    std::vector<LevelField> lv;
    lv.push_back(sphere_field(20.0, 1.0, 4.0));
    for (int l = 1; l <= 2; ++l) {
        LevelField c = sphere_field(20.0 + l, std::ldexp(1.0, l), 4.0);
        c.level = l;
        lv.push_back(c);
    }
    return lv;
}

} // namespace

TEST_CASE("fit_hierarchy shrinks a coarse mesh onto S^0 level by level", "[fit]")
{
    const auto levels = sphere_levels();
    Hierarchy h(icosphere(2, 22.0)); // near S^2, 320 triangles
    FitOptions o;
    o.minUniformSteps = 1;
    FitStats st;
    fit_hierarchy(h, levels, o, st);
    require_valid(h.mesh(), "fitted");
    CHECK(hanging_vertices(h) == 0);
    CHECK(st.projectionFailures == 0);
    // level 1 had a uniform step: exactly 4x
    REQUIRE(st.perLevel.size() >= 2);
    CHECK(st.perLevel[0].level == 1);
    CHECK(st.perLevel[0].uniform);
    CHECK(st.perLevel[0].trianglesOut == 4 * 320);
    const LevelField::Sampler smp(levels[0]);
    for (const Vec3& p : h.mesh().points) CHECK(std::abs(first_order_distance(smp, p)) < 1e-3);
    measure_output(h, levels[0], st.epsilonWorld, st);
    CHECK(st.components == 1);
    CHECK(st.genus == 0);
    CHECK(st.error.maxVoxels < st.epsilonVoxels + 0.05);
    CHECK(st.vertices == h.mesh().vertexCount());
}

TEST_CASE("adaptive rounds at level 0 refine only where the error exceeds epsilon", "[fit]")
{
    // Sphere with a bump; start from a coarse icosphere; a small epsilon forces adaptive refinement near
    // the bump, balanced red-green, with no hanging vertex left.
    const LevelField f = dense_field(
        [](const Vec3& p) { return std::min(p.length() - 10.0, (p - Vec3(0, 0, 11)).length() - 3.0); }, 16.0, 1.0,
        6.0);
    Hierarchy h(icosphere(2, 10.0));
    FitOptions o;
    o.minUniformSteps = 0;
    o.epsilonVoxels = 0.05;
    o.minEdgeVoxels = 0.4;
    FitStats st;
    fit_hierarchy(h, {f}, o, st);
    require_valid(h.mesh(), "adaptive fit");
    CHECK(hanging_vertices(h) == 0);
    CHECK(h.maxLevel() >= 2);
    size_t coarse = 0;
    for (size_t t = 0; t < h.mesh().triangleCount(); ++t) coarse += h.level(int(t)) < h.maxLevel();
    CHECK(coarse > 0); // not uniform: the sphere far from the bump stays coarser
    CHECK(st.adaptiveRoundsDone >= 1);
    CHECK(!st.stopReason.empty());
}

TEST_CASE("fit options are checked", "[fit]")
{
    const auto levels = sphere_levels();
    Hierarchy h(icosphere(1, 22.0));
    FitStats st;
    FitOptions o;
    o.roundsPerLevel = -1;
    CHECK_THROWS_AS(fit_hierarchy(h, levels, o, st), OptionError);
    o = {};
    o.epsilonVoxels = 0.0;
    CHECK_THROWS_AS(fit_hierarchy(h, levels, o, st), OptionError);
    o = {};
    o.relaxation.damping = 1.5;
    CHECK_THROWS_AS(fit_hierarchy(h, levels, o, st), OptionError);
}

TEST_CASE("stats JSON is written via a temporary file and names its fields", "[fit]")
{
    FitStats st;
    st.input = "a \"quoted\" path";
    st.levels = 3;
    st.voxelSize = {1.0, 2.0, 4.0};
    st.perLevel.resize(2);
    st.error.maxVoxels = 0.125;
    const std::string text = stats_json(st);
    CHECK(text.find("\"levels\": 3") != std::string::npos);
    CHECK(text.find("\\\"quoted\\\"") != std::string::npos);
    CHECK(text.find("\"max_voxels\": 0.125") != std::string::npos);
    CHECK(text.find("\"triangles_decimated\"") != std::string::npos);

    namespace fs = std::filesystem;
    const fs::path dir = temp_dir();
    const fs::path file = dir / "s.json";
    write_stats_json(file.string(), st);
    std::ifstream in(file);
    std::stringstream ss;
    ss << in.rdbuf();
    CHECK(ss.str() == text);
    for (const auto& e : fs::directory_iterator(dir)) CHECK(e.path().filename() == "s.json"); // no temp left
    CHECK_THROWS_AS(write_stats_json((dir / "missing" / "s.json").string(), st), OutputError);
}
