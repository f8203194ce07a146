// End-to-end tests of extract() (issue 3): analytic sphere, torus, thick hollow sphere and open thin-walled
// vessel, each as a fog volume and as a level set. Checks topology, orientation, distance to S^0 and to
// the analytic surface, face-sample error, valence and angle quality, thread-count independence.
#include "helpers.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/fit.h"
#include "vdb_isofit/mesh_io.h"
#include "vdb_isofit/stats.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>
#include <tbb/global_control.h>

#include <openvdb/tools/VolumeToMesh.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <cstdlib>
#include <iostream>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {

constexpr int kResolution = 64; // 64^3 volumes keep the suite fast

/// Full-resolution marching cubes on phi^0 (the reference of the issue): its vertices' largest distance to
/// the analytic surface measures how far S^0 itself is from the analytic shape.
double mc_vertex_analytic_max(const Volume& vol, const TestShape& shape)
{
    std::vector<openvdb::Vec3s> pts;
    std::vector<openvdb::Vec3I> tris;
    std::vector<openvdb::Vec4I> quads;
    openvdb::tools::volumeToMesh(*vol.phi, pts, tris, quads, 0.0, 0.0);
    double mx = 0.0;
    for (auto& p : pts) mx = std::max(mx, std::abs(shape.sdf(Vec3(p[0], p[1], p[2]))));
    return mx / vol.voxelSize;
}

double min_angle_degrees(const Mesh& m)
{
    double mn = 180.0;
    for (const Tri& t : m.triangles)
        for (int i = 0; i < 3; ++i) {
            const Vec3 a = (m.points[t[(i + 1) % 3]] - m.points[t[i]]).unitSafe();
            const Vec3 b = (m.points[t[(i + 2) % 3]] - m.points[t[i]]).unitSafe();
            mn = std::min(mn, std::acos(std::max(-1.0, std::min(1.0, a.dot(b)))) * 180.0 / M_PI);
        }
    return mn;
}

double valence6_fraction(const Mesh& m)
{
    std::vector<int> val(m.vertexCount(), 0);
    for (const Tri& t : m.triangles)
        for (int v : t) ++val[v];
    size_t six = 0;
    for (int v : val) six += v == 6;
    return double(six) / double(m.vertexCount());
}

void check_shape(ShapeKind kind, bool fog)
{
    const TestShape shape = standard_shape(kind, kResolution);
    auto grid = fog ? make_fog_grid(shape, 1.0) : make_level_set_grid(shape, 1.0);
    const Volume vol = make_volume(grid);
    const ExtractOptions opt;
    const FitResult r = extract(vol, opt);
    const Mesh& m = r.mesh;
    const FitStats& st = r.stats;
    const double h = vol.voxelSize;
    INFO(shape.name << (fog ? " (fog)" : " (level set)") << ": " << m.vertexCount() << " vertices, "
                    << m.triangleCount() << " triangles, " << st.levels << " levels");

    // closed, manifold, oriented, no degenerate or folded triangles; normals out of the material
    const ValidationReport rep = validate(m);
    INFO(rep.message);
    CHECK(rep.ok());
    CHECK(enclosed_volume(m) > 0.0);
    const MeshTopology topo = mesh_topology(m);
    CHECK(topo.components == shape.components);
    CHECK(topo.euler == shape.eulerCharacteristic);
    CHECK(st.projectionFailures == 0);
    CHECK(int(m.vertexLevel.size()) == int(m.vertexCount()));

    // every vertex on S^0 (first-order distance phi/|grad phi| of trilinear phi^0)
    LevelField f0;
    f0.phi = vol.phi;
    f0.voxelSize = h;
    f0.bandWidth = 3 * h;
    const LevelField::Sampler smp(f0);
    double onS0 = 0.0, analytic = 0.0;
    for (const Vec3& p : m.points) {
        onS0 = std::max(onS0, std::abs(first_order_distance(smp, p)) / h);
        analytic = std::max(analytic, std::abs(shape.sdf(p)) / h);
    }
    CHECK(onS0 < 0.05);
    // ... and near the analytic surface. Where S^0 of the sampled input is itself farther than 0.1 voxel
    // from the analytic surface (the 3-voxel vessel wall: the medial kink of the SDF sits inside the cells
    // that S^0 crosses), no mesh on S^0 can do better than the full-resolution marching cubes vertices,
    // which lie exactly on S^0 along grid edges: the bound is then theirs plus 0.01 voxel.
    const double mcAnalytic = mc_vertex_analytic_max(vol, shape);
    INFO("analytic distance: ours " << analytic << " voxel, marching cubes " << mcAnalytic);
    CHECK(analytic < std::max(0.1, mcAnalytic + 0.01));

    // face samples within epsilon plus a small tolerance
    CHECK(st.error.maxVoxels < st.epsilonVoxels + 0.05);
    CHECK(st.error.meanVoxels < 0.25 * st.epsilonVoxels);

    // regularity and shape
    const double v6 = valence6_fraction(m);
    INFO("valence-6 fraction " << v6 << ", min angle " << min_angle_degrees(m));
    CHECK(v6 >= 0.9);
    CHECK(v6 == Approx(st.valence6));
    if (kind == ShapeKind::Sphere || kind == ShapeKind::Torus) CHECK(min_angle_degrees(m) >= 10.0);

    // a uniform step multiplies the triangles by exactly 4
    bool anyUniform = false;
    for (const LevelStats& ls : st.perLevel)
        if (ls.uniform) {
            anyUniform = true;
            CHECK(ls.trianglesOut == 4 * ls.trianglesIn);
        }
    CHECK(anyUniform);
    CHECK(st.baseTrianglesDecimated <= st.baseTrianglesRaw);
}

} // namespace

TEST_CASE("end to end: sphere", "[end_to_end]")
{
    check_shape(ShapeKind::Sphere, true);
    check_shape(ShapeKind::Sphere, false);
}

TEST_CASE("end to end: torus (genus 1)", "[end_to_end]")
{
    check_shape(ShapeKind::Torus, true);
    check_shape(ShapeKind::Torus, false);
}

TEST_CASE("end to end: thick hollow sphere (two components)", "[end_to_end]")
{
    check_shape(ShapeKind::HollowSphere, true);
    check_shape(ShapeKind::HollowSphere, false);
}

TEST_CASE("end to end: open thin-walled vessel with 3-voxel walls", "[end_to_end]")
{
    check_shape(ShapeKind::Vessel, true);
    check_shape(ShapeKind::Vessel, false);
}

TEST_CASE("end to end: the same mesh for 1 and 2 threads", "[end_to_end]")
{
    const TestShape shape = standard_shape(ShapeKind::Torus, 48);
    const Volume vol = make_volume(make_fog_grid(shape, 1.0));
    FitResult a, b;
    {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, 1);
        a = extract(vol);
    }
    {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, 2);
        b = extract(vol);
    }
    CHECK(a.mesh.points == b.mesh.points);
    CHECK(a.mesh.triangles == b.mesh.triangles);
    CHECK(a.baseMesh.triangles == b.baseMesh.triangles);
    CHECK(a.stats.error.maxWorld == b.stats.error.maxWorld);
}

TEST_CASE("end to end: anisotropic voxels, fitted in index space, land on the input's surface", "[end_to_end]")
{
    // CT-like spacing 0.5 x 0.5 x 0.8, and the same mirrored in x (a scanner's flipped axis).
    const TestShape shape = standard_shape(ShapeKind::Torus, 40);  // 40 world units: 80 x 80 x 50 voxels
    for (double sx : {0.5, -0.5}) {
        CAPTURE(sx);
        auto xf = openvdb::math::Transform::createLinearTransform(1.0);
        xf->preScale(openvdb::Vec3d(sx, 0.5, 0.8));
        const Volume vol = make_volume(make_fog_grid(shape, xf), VolumeOptions{"", 500.0});
        REQUIRE(vol.inputTransform);
        const FitResult r = extract(vol, ExtractOptions{});
        const Mesh& m = r.mesh;
        const ValidationReport rep = validate(m);
        INFO(rep.message);
        CHECK(rep.ok());
        CHECK(enclosed_volume(m) > 0.0);  // outward in the input's world, mirrored or not
        CHECK(enclosed_volume(r.baseMesh) > 0.0);
        const MeshTopology topo = mesh_topology(m);
        CHECK(topo.components == shape.components);
        CHECK(topo.euler == shape.eulerCharacteristic);
        // vertices on the analytic torus, in world units, within a tenth of the coarsest spacing
        double worst = 0.0;
        for (const Vec3& p : m.points) worst = std::max(worst, std::abs(shape.sdf(p)));
        CHECK(worst < 0.1 * 0.8);
        CHECK(r.stats.error.maxVoxels < r.stats.epsilonVoxels + 0.05);
    }
}

TEST_CASE("end to end: voxels stretched 3:1 are resampled, so the triangles are well shaped in world units",
          "[end_to_end]")
{
    // CT-like slices three times their pixel size. Fitted on the input's samples in index space the mesh's
    // triangles are well shaped there and stretched 3:1 in world units (measured: 9.0% under 30 degrees);
    // Anisotropy::Auto resamples to cubic voxels first (volume.h).
    const TestShape shape = standard_shape(ShapeKind::Torus, 40);  // 40 world units: 80 x 80 x 27 voxels
    auto xf = openvdb::math::Transform::createLinearTransform(1.0);
    xf->preScale(openvdb::Vec3d(0.5, 0.5, 1.5));
    const auto grid = make_fog_grid(shape, xf);
    const Volume vol = make_volume(grid, VolumeOptions{"", 500.0});
    REQUIRE(vol.resampled);
    VolumeOptions index{"", 500.0};
    index.anisotropy = Anisotropy::IndexSpace;
    const Volume kept = make_volume(grid, index);
    const FitResult r = extract(vol, ExtractOptions{}), k = extract(kept, ExtractOptions{});
    const MeshStats a = mesh_stats(r.mesh), b = mesh_stats(k.mesh);
    INFO("under 30 degrees in world units: resampled " << 100.0 * a.shareMinAngleBelow30 << "%, index space "
                                                      << 100.0 * b.shareMinAngleBelow30 << "%");
    CHECK(b.shareMinAngleBelow30 > 0.02); // the case is real
    CHECK(a.shareMinAngleBelow30 < 0.005);
    CHECK(a.minAngleMeanDegrees > 50.0);
    CHECK(validate(r.mesh).ok());
    const MeshTopology topo = mesh_topology(r.mesh);
    CHECK(topo.components == shape.components);
    CHECK(topo.euler == shape.eulerCharacteristic);
    double worst = 0.0;
    for (const Vec3& p : r.mesh.points) worst = std::max(worst, std::abs(shape.sdf(p)));
    CHECK(worst < 0.1 * 1.5);
}

TEST_CASE("end to end: bad options give clear errors", "[end_to_end]")
{
    const TestShape shape = standard_shape(ShapeKind::Sphere, 32);
    const Volume vol = make_volume(make_level_set_grid(shape, 1.0));
    ExtractOptions o;
    o.alpha = 0.0;
    CHECK_THROWS_AS(extract(vol, o), OptionError);
    o = {};
    o.fit.epsilonVoxels = 0.0;
    CHECK_THROWS_AS(extract(vol, o), OptionError);
    o = {};
    o.fit.epsilon = -1.0;
    CHECK_THROWS_AS(extract(vol, o), OptionError);
    o = {};
    o.fit.projection.stepVoxels = 2.0;
    CHECK_THROWS_WITH(extract(vol, o), Catch::Contains("projection step"));
    o = {};
    o.pyramid.levels = 99;
    CHECK_THROWS_AS(extract(vol, o), OptionError);
}

TEST_CASE("end to end: the CLI writes the mesh, the base mesh and the stats", "[end_to_end][cli]")
{
    namespace fs = std::filesystem;
    const TestShape shape = standard_shape(ShapeKind::Torus, 48);
    auto grid = make_fog_grid(shape, 1.0);
    const std::string in = temp_path("e2e_torus.vdb");
    openvdb::io::File(in).write({grid});
    const std::string out = temp_path("e2e_torus.ply"), base = temp_path("e2e_torus_base.obj"),
                      stats = temp_path("e2e_torus.json"), err = temp_path("e2e_torus.err");
    for (const auto& f : {out, base, stats}) fs::remove(f);
    const std::string cmd = std::string("\"") + VDB_ISOFIT_CLI + "\" \"" + in + "\" --iso 500 -o \"" + out +
                            "\" --base-mesh \"" + base + "\" --stats \"" + stats + "\" --threads 2 2> \"" + err + "\"";
    REQUIRE(std::system(cmd.c_str()) == 0);
    std::ifstream e(err);
    const std::string log((std::istreambuf_iterator<char>(e)), std::istreambuf_iterator<char>());
    CHECK(log.find("level 0 of") != std::string::npos);
    CHECK(log.find("done: ") != std::string::npos);
    const Mesh m = read_mesh(out);
    CHECK(validate(m).ok());
    CHECK(mesh_topology(m).genus == 1);
    CHECK(m.vertexLevel.size() == m.vertexCount());
    const Mesh b = read_mesh(base);
    CHECK(validate(b).ok());
    CHECK(b.triangleCount() <= m.triangleCount()); // equal when no refinement was needed
    std::ifstream js(stats);
    const std::string json((std::istreambuf_iterator<char>(js)), std::istreambuf_iterator<char>());
    CHECK(json.find("\"triangles\": " + std::to_string(m.triangleCount())) != std::string::npos);
    CHECK(json.find("\"max_voxels\"") != std::string::npos);
    // --quiet: nothing on stderr
    fs::remove(out);
    const std::string quiet = std::string("\"") + VDB_ISOFIT_CLI + "\" \"" + in + "\" --iso 500 --quiet -o \"" + out +
                              "\" 2> \"" + err + "\"";
    REQUIRE(std::system(quiet.c_str()) == 0);
    CHECK(fs::file_size(err) == 0);
    CHECK(fs::exists(out));
}
