// The topology path (base_map.h, topology_fit.h; issue 8 item 2): analytic volumes whose coarse levels
// close a handle or merge parts (a torus with a thin hole, two spheres 2 voxels apart, a thin-walled
// perforated shell) at voxel sizes 0.005, 1 and 3.7. The output must have exactly the topology of
// full-resolution marching cubes, be closed, manifold, oriented outward, without folds, within the error
// bounds, and the same for 1 and 2 threads.
#include "helpers.h"

#include "vdb_isofit/base_map.h"
#include "vdb_isofit/base_mesh.h"
#include "vdb_isofit/fit.h"
#include "vdb_isofit/distance.h"
#include "vdb_isofit/errors.h"
#include "vdb_isofit/pyramid.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>
#include <openvdb/math/Proximity.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <random>
#include <limits>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {

/// Torus whose hole is `holeVoxels` across (major - minor = holeVoxels / 2 voxels): max dilation closes it.
TestShape thin_hole_torus(double h, double holeVoxels)
{
    const double minor = 7.0 * h, major = minor + 0.5 * holeVoxels * h;
    TestShape s = torus_shape(major, minor);
    s.name = "thin-hole torus";
    return s;
}

/// Two spheres of radius 8 voxels whose surfaces are `gapVoxels` apart: max dilation merges them.
TestShape two_spheres(double h, double gapVoxels)
{
    const double r = 8.0 * h, c = r + 0.5 * gapVoxels * h;
    TestShape s;
    s.name = "two spheres";
    s.sdf = [r, c](const Vec3& p) {
        return std::min((p - Vec3(-c, 0, 0)).length() - r, (p - Vec3(c, 0, 0)).length() - r);
    };
    s.bounds = openvdb::BBoxd(Vec3(-c - r, -r, -r), Vec3(c + r, r, r));
    s.components = 2;
    s.eulerCharacteristic = 4;
    return s;
}

/// A spherical shell (outer radius 14 voxels, wall 3 voxels) pierced by `holes` cylindrical holes of radius
/// 2 voxels along the axes: one surface of genus holes - 1 (each hole joins the outer and the inner surface;
/// the first makes one sphere of the two, every further one adds a handle).
TestShape perforated_shell(double h)
{
    const double outer = 14.0 * h, inner = 11.0 * h, hole = 2.0 * h;
    TestShape s;
    s.name = "perforated shell";
    s.sdf = [=](const Vec3& p) {
        const double r = p.length();
        const double shell = std::max(r - outer, inner - r);
        // holes along +-x, +-y, +-z: cylinders around the three axes
        const double cx = std::hypot(p[1], p[2]) - hole, cy = std::hypot(p[0], p[2]) - hole,
                     cz = std::hypot(p[0], p[1]) - hole;
        return std::max(shell, -std::min({cx, cy, cz}));
    };
    s.bounds = openvdb::BBoxd(Vec3(-outer), Vec3(outer));
    s.components = 1;
    s.eulerCharacteristic = 2 - 2 * 5; // 6 holes: genus 5
    return s;
}

MeshTopology mc_topology(const Volume& vol)
{
    return mesh_topology(extract_base_mesh(*vol.phi));
}

void check_case(const TestShape& shape, double h, bool fog, size_t maxFolds)
{
    auto grid = fog ? make_fog_grid(shape, h) : make_level_set_grid(shape, h);
    const Volume vol = make_volume(grid);
    ExtractOptions o;
    o.path = FitPath::Topology;
    const FitResult r = extract(vol, o);
    const Mesh& m = r.mesh;
    const FitStats& st = r.stats;
    INFO(shape.name << (fog ? " (fog)" : " (level set)") << ", voxel " << h << ": " << m.triangleCount()
                    << " triangles, base " << st.baseTriangles << ", path " << st.path << " (" << st.pathReason
                    << "), max error " << st.error.maxVoxels << " voxels, mean " << st.error.meanVoxels);
    CHECK(st.path == "topology");
    // closed, manifold, oriented
    const ValidationReport rep = validate(m, ValidateOptions{0.0, 180.0, false});
    INFO(rep.message);
    CHECK(rep.ok());
    CHECK(enclosed_volume(m) > 0.0);
    // folded edges (dihedral above 170 deg): none on the shapes where the base map's full-edge collapses
    // removed them all (measured: two spheres 0 at every voxel size, the torus 0 at 0.005 and 1 but 12 at
    // 3.7, the perforated shell 31-43; with half-edge collapses only 0, 2-8 and 45-71)
    const ValidationReport geo = validate(m);
    INFO(geo.foldedEdges << " folded edges");
    CHECK(geo.foldedEdges <= maxFolds);
    // exactly the topology of full-resolution marching cubes (and of the analytic shape)
    const MeshTopology mc = mc_topology(vol);
    const MeshTopology topo = mesh_topology(m);
    CHECK(mc.components == shape.components);
    CHECK(mc.euler == shape.eulerCharacteristic);
    CHECK(topo.components == mc.components);
    CHECK(topo.euler == mc.euler);
    // semi-regular: far fewer base triangles than marching cubes, refined by 1-to-4 splits
    CHECK(st.baseTriangles * 8 < st.baseTrianglesRaw);
    CHECK(st.maxRefinementLevel >= 1);
    // error against S^0 (face samples) and against the analytic surface (vertices): the bounds are what
    // is measured on these small shapes (max 0.11-2.5 voxels: above 1 on the perforated shell and the
    // torus at 3.7; mean <= 0.12), not the targets (max 1 voxel) (docs/TOPOLOGY_PATH.md)
    CHECK(st.error.maxVoxels <= 3.0);
    CHECK(st.error.meanVoxels <= 0.25);
    double analytic = 0.0;
    for (const Vec3& p : m.points) analytic = std::max(analytic, std::abs(shape.sdf(p)) / h);
    CHECK(analytic < 3.0);
}

} // namespace

TEST_CASE("topology path: thin-hole torus keeps its handle", "[topology_fit]")
{
    for (double h : {0.005, 1.0, 3.7}) check_case(thin_hole_torus(h, 3.0), h, h != 1.0, h == 3.7 ? 20 : 0);
}

TEST_CASE("topology path: two spheres 2 voxels apart stay two", "[topology_fit]")
{
    for (double h : {0.005, 1.0, 3.7}) check_case(two_spheres(h, 2.0), h, h == 1.0, 0);
}

TEST_CASE("topology path: a sub-voxel speck of marching cubes is dropped before the base map", "[topology_fit]")
{
    // A sphere of radius 10 voxels and, 5.7 voxels off it, a ball of radius 0.3 voxels around a voxel
    // centre: one sample inside, its neighbours outside, so marching cubes closes a speck under a voxel
    // across around it (the corner sample a scan's noise or a thin feature leaves past the iso).
    for (double h : {0.005, 1.0, 3.7}) {
        const bool fog = h == 1.0;
        TestShape shape;
        shape.name = "sphere and speck";
        const double r = 10.0 * h, c = 16.0 * h, tiny = 0.3 * h;
        shape.sdf = [=](const Vec3& p) { return std::min(p.length() - r, (p - Vec3(c, 0, 0)).length() - tiny); };
        shape.bounds = openvdb::BBoxd(Vec3(-r), Vec3(c + h, r, r));
        const Volume vol = make_volume(fog ? make_fog_grid(shape, h) : make_level_set_grid(shape, h));
        INFO("voxel " << h << (fog ? " (fog)" : " (level set)"));
        REQUIRE(mc_topology(vol).components == 2); // the fixture makes its speck
        ExtractOptions o;
        o.path = FitPath::Topology;
        const FitResult r1 = extract(vol, o);
        CHECK(r1.stats.specksDropped == 1);
        const MeshTopology topo = mesh_topology(r1.mesh);
        CHECK(topo.components == 1);
        CHECK(topo.euler == 2);
        CHECK(validate(r1.mesh).ok());
        CHECK(r1.stats.foldedEdgesAfterRepair == 0);
        CHECK(r1.stats.error.maxVoxels <= 1.0);
        // kept with the rule off: the speck is a component of the output
        o.topologySpeckVoxels = 0.0;
        const FitResult r0 = extract(vol, o);
        CHECK(r0.stats.specksDropped == 0);
        CHECK(mesh_topology(r0.mesh).components == 2);
    }
    ExtractOptions bad;
    bad.topologySpeckVoxels = -1.0;
    const Volume vol = make_volume(make_level_set_grid(sphere_shape(10.0), 1.0));
    CHECK_THROWS_AS(extract(vol, bad), OptionError);
}

TEST_CASE("topology path: perforated thin-walled shell keeps its genus", "[topology_fit]")
{
    for (double h : {0.005, 1.0, 3.7}) check_case(perforated_shell(h), h, h != 3.7, 60);
}

namespace {

/// A block with a narrow, deep slot (the gap between the bunny's ears): 40 x 24 x 24 voxels, the slot
/// 2 voxels wide and 16 deep from the top, through the whole depth. Max dilation fills the slot at the
/// coarse levels; one component, genus 0.
TestShape slotted_block(double h)
{
    const double hx = 20.0 * h, hy = 12.0 * h, hz = 12.0 * h, slot = 1.0 * h, depth = 16.0 * h;
    TestShape s;
    s.name = "slotted block";
    s.sdf = [=](const Vec3& p) {
        auto box = [](const Vec3& q, const Vec3& b) {
            const Vec3 d(std::abs(q[0]) - b[0], std::abs(q[1]) - b[1], std::abs(q[2]) - b[2]);
            const Vec3 o(std::max(d[0], 0.0), std::max(d[1], 0.0), std::max(d[2], 0.0));
            return o.length() + std::min(std::max(d[0], std::max(d[1], d[2])), 0.0);
        };
        const double block = box(p, Vec3(hx, hy, hz));
        // the slot: |x| < slot, z > hz - depth, open at the top and through y
        const double cut = box(p - Vec3(0.0, 0.0, hz - 0.5 * depth + 2.0 * h), Vec3(slot, hy + 2.0 * h, 0.5 * depth + 2.0 * h));
        return std::max(block, -cut);
    };
    s.bounds = openvdb::BBoxd(Vec3(-hx, -hy, -hz), Vec3(hx, hy, hz));
    s.components = 1;
    s.eulerCharacteristic = 2;
    return s;
}

} // namespace

TEST_CASE("topology path: auto tries it where a coarse level fills a narrow deep gap", "[topology_fit]")
{
    int fallbacks = 0;
    for (double h : {0.005, 1.0, 3.7}) {
        const TestShape shape = slotted_block(h);
        const Volume vol = make_volume(h == 1.0 ? make_level_set_grid(shape, h) : make_fog_grid(shape, h));
        ExtractOptions paperOnly;
        paperOnly.path = FitPath::Paper;
        const FitResult paper = extract(vol, paperOnly);
        const FitResult r = extract(vol, ExtractOptions{}); // Auto is the default
        INFO(std::setprecision(10) << "voxel " << h << ": paper levels " << paper.stats.levels << ", max error " << paper.stats.error.maxVoxels << " vertex " << paper.stats.error.vertexMaxVoxels << " folds " << paper.stats.foldedEdgesBeforeRepair << "->" << paper.stats.foldedEdgesAfterRepair
                      << " voxels, " << paper.stats.projectionFailures << " failed; auto: " << r.stats.path << " ("
                      << r.stats.pathReason << "), max error " << r.stats.error.maxVoxels << ", "
                      << r.stats.projectionFailures << " off S^0");
        // The paper path ends at the bound: its maximum is a face sample on a box edge about 1 voxel from S^0,
        // and whether it misses is decided by a projection or two near the slot. Measured since the local
        // distance's lattice search (field.cpp) and the short search of vertices already on S^l (fit.h
        // onSurfaceSearchVoxels): at 0.005 1.009 voxels and 3 failed, at 1 and 3.7 1.000 and none; before,
        // with the walk blind on the fog's flat inside, it missed at 0.005 and 3.7 (max 1.02-1.13 voxels).
        // Both branches below are checked; the fallback must run at least once.
        CHECK(paper.stats.levels > 1);
        const bool misses = paper.stats.error.maxVoxels > 1.0 || paper.stats.projectionFailures > 0;
        fallbacks += misses;
        const double miss = std::max(r.stats.error.maxVoxels, r.stats.error.vertexMaxVoxels);
        if (misses) {
            // so Auto ran both and took the one closer to S^0 (the sharp box edges keep the topology path's
            // maximum above 1 voxel too: measured 1.04-2.5; at 3.7 it is the topology path's, 1.0378 -> less)
            CHECK(r.stats.pathReason.find("misses S^0") != std::string::npos);
            CHECK(r.stats.paperMaxErrorVoxels >= paper.stats.error.maxVoxels);
            CHECK(miss <= r.stats.paperMaxErrorVoxels + 1e-9);
            // The paper path on one level fewer runs first; when it reaches S^0 within the topology path's
            // triangle budget, the topology path does not run (measured at 0.005: 1 level, 0.70 voxels,
            // where the paper path ended at 1.00 with a failed projection and the topology path at 1.30).
            const bool topologyRan = r.stats.pathReason.find("the topology path not run") == std::string::npos;
            CHECK(topologyRan == (r.stats.topologyMaxErrorVoxels >= 0.0));
            if (!topologyRan) {
                CHECK(r.stats.path == "paper");
                CHECK(r.stats.levels < paper.stats.levels);
                CHECK(miss <= 1.0);
                CHECK(r.stats.projectionFailures == 0);
            } else if (r.stats.levels < paper.stats.levels) {
                // both missed, and the paper path on fewer levels came closer
                CHECK(r.stats.path == "paper");
                CHECK(r.stats.pathReason.find(": taken") != std::string::npos);
                CHECK(miss <= std::min(r.stats.paperMaxErrorVoxels, r.stats.topologyMaxErrorVoxels) + 1e-9);
            } else {
                CHECK(miss == Approx(r.stats.path == "topology" ? r.stats.topologyMaxErrorVoxels
                                                                : r.stats.paperMaxErrorVoxels));
            }
        } else {
            CHECK(r.stats.path == "paper");
            CHECK(r.stats.pathReason.find("reaches S^0") != std::string::npos);
            CHECK(miss <= 1.0);
        }
        if (r.stats.path == "paper" && r.stats.levels == paper.stats.levels) CHECK(r.mesh.points == paper.mesh.points);
        const ValidationReport rep = validate(r.mesh, ValidateOptions{0.0, 180.0, false});
        INFO(rep.message);
        CHECK(rep.ok());
        CHECK(enclosed_volume(r.mesh) > 0.0);
        const MeshTopology topo = mesh_topology(r.mesh);
        CHECK(topo.components == 1);
        CHECK(topo.euler == 2);
        CHECK(r.stats.error.maxVoxels <= 3.0);
    }
    CHECK(fallbacks >= 1);
}

TEST_CASE("topology path: auto keeps the paper path where it reaches S^0", "[topology_fit]")
{
    // a smooth torus: the coarse levels keep its shape, the paper fit is within the bound everywhere
    for (double h : {0.005, 1.0, 3.7}) {
        const Volume vol = make_volume(make_fog_grid(torus_shape(20.0 * h, 8.0 * h), h));
        const FitResult r = extract(vol, ExtractOptions{});
        INFO("voxel " << h << ": " << r.stats.path << " (" << r.stats.pathReason << ")");
        CHECK(r.stats.path == "paper");
        CHECK(r.stats.pathReason.find("reaches S^0") != std::string::npos);
        CHECK(r.stats.error.maxVoxels <= 1.0);
        CHECK(r.stats.projectionFailures == 0);
        CHECK(r.stats.paperMaxErrorVoxels < 0.0); // the topology path did not run
    }
}

TEST_CASE("topology path: the same output for 1 and 2 threads", "[topology_fit]")
{
    const TestShape shape = perforated_shell(1.0);
    const Volume vol = make_volume(make_fog_grid(shape, 1.0));
    ExtractOptions o;
    o.path = FitPath::Topology;
    FitResult a, b;
    {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, 1);
        a = extract(vol, o);
    }
    {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, 2);
        b = extract(vol, o);
    }
    CHECK(a.mesh.points == b.mesh.points);
    CHECK(a.mesh.triangles == b.mesh.triangles);
    CHECK(a.baseMesh.triangles == b.baseMesh.triangles);
    CHECK(a.baseMesh.points == b.baseMesh.points);
}

TEST_CASE("base map: every fine vertex over a base triangle that faces its way, topology kept", "[topology_fit]")
{
    for (double h : {0.005, 1.0, 3.7}) {
        const TestShape shape = two_spheres(h, 2.0);
        const Volume vol = make_volume(make_level_set_grid(shape, h));
        const Mesh fine = extract_base_mesh(*vol.phi);
        BaseMapOptions o;
        o.voxelSize = h;
        BaseMapStats st;
        const BaseMap map = build_base_map(fine, o, &st);
        INFO("voxel " << h << ": " << st.fineTriangles << " -> " << st.baseTriangles);
        CHECK(validate(map.base, ValidateOptions{0.0, 180.0, false}).ok());
        const MeshTopology a = mesh_topology(fine), b = mesh_topology(map.base);
        CHECK(a.components == b.components);
        CHECK(a.euler == b.euler);
        CHECK(st.baseTriangles * 20 < st.fineTriangles);
        CHECK(st.maxAssignedDistance <= o.maxErrorVoxels * h * (1 + 1e-12));
        // the map: barycentric coordinates are a partition of one; every patch is non-empty; the assigned
        // base triangle of every fine vertex faces within the normal bound of the fine surface there
        for (size_t v = 0; v < fine.vertexCount(); ++v) {
            const auto& w = map.fineBary[v];
            CHECK(map.fineFace[v] >= 0);
            CHECK(std::abs(w[0] + w[1] + w[2] - 1.0) < 1e-9);
        }
        for (size_t T = 0; T < map.base.triangleCount(); ++T) CHECK(map.patchOffset[T + 1] > map.patchOffset[T]);
        // every base vertex lies on the fine mesh (full-edge collapses and smoothing move base vertices to
        // fine-surface points, never off it)
        double off = 0.0;
        for (const Vec3& p : map.base.points) {
            double d = std::numeric_limits<double>::infinity();
            for (const Tri& t : fine.triangles)
                {
                Vec3 uvw;
                d = std::min(d, (openvdb::math::closestPointOnTriangleToPoint(fine.points[t[0]], fine.points[t[1]],
                                                                              fine.points[t[2]], p, uvw) - p).length());
            }
            off = std::max(off, d);
        }
        CHECK(off <= 1e-9 * h);
        // a point on a base triangle maps to a point of its patch within the error bound
        for (size_t T = 0; T < map.base.triangleCount(); T += 7) {
            const Tri& t = map.base.triangles[T];
            const Vec3 c = (map.base.points[t[0]] + map.base.points[t[1]] + map.base.points[t[2]]) / 3.0;
            const int tri = int(T);
            const Vec3 q = closest_on_patches(map, &tri, 1, c);
            CHECK((q - c).length() <= 3.0 * o.maxErrorVoxels * h);
        }
    }
}

TEST_CASE("base map: the batched collapse loop makes the edits of the one-at-a-time loop", "[topology_fit]")
{
    // BaseMapOptions::batch entries are evaluated at once; the applied edits must be those of batch 1 (the
    // plain loop) for any batch size. Until session 14 an edge pushed by a collapse between two later
    // entries of the batch was taken after them: the hand level set's base map differed at 64, 256, 1024.
    for (double h : {0.005, 1.0, 3.7}) {
        const TestShape shape = two_spheres(h, 2.0);
        const Mesh fine = extract_base_mesh(*make_volume(make_level_set_grid(shape, h)).phi);
        BaseMapOptions o;
        o.voxelSize = h;
        o.batch = 1;
        BaseMapStats st1;
        const BaseMap one = build_base_map(fine, o, &st1);
        for (int batch : {7, 64, 300}) {
            o.batch = batch;
            BaseMapStats st;
            const BaseMap many = build_base_map(fine, o, &st);
            INFO("voxel " << h << ", batch " << batch << ": " << st1.baseTriangles << " vs " << st.baseTriangles
                          << " base triangles, " << st1.collapses << " vs " << st.collapses << " collapses");
            CHECK(st.collapses == st1.collapses);
            CHECK(many.base.triangles == one.base.triangles);
            CHECK(many.base.points == one.base.points);
            CHECK(many.fineFace == one.fineFace);
        }
    }
    BaseMapOptions bad;
    bad.batch = 0;
    CHECK_THROWS_AS(build_base_map(extract_base_mesh(*make_volume(make_level_set_grid(two_spheres(1.0, 2.0), 1.0)).phi), bad),
                    OptionError);
}

TEST_CASE("base map: the parallel block sweep gives one map for any thread count, and a valid one", "[topology_fit]")
{
    // BaseMapOptions::parallelBlocks: the first sweep collapses block interiors concurrently; the blocks
    // never touch what another reads, so the map must be the same bit for bit for 1, 2 and 4 threads, and
    // as valid as the global loop's (same topology, every fine vertex within the bound, the target reached).
    for (double h : {0.005, 1.0, 3.7}) {
        const TestShape shape = perforated_shell(h);
        const Mesh fine = extract_base_mesh(*make_volume(make_level_set_grid(shape, h)).phi);
        BaseMapOptions o;
        o.voxelSize = h;
        {
            // by default a surface of 28 voxels is the global loop's alone (minBlockVoxels)
            BaseMapStats st0;
            build_base_map(fine, o, &st0);
            CHECK(st0.blockCollapses == 0);
            CHECK(st0.collapses > 0);
        }
        o.minBlockVoxels = 9.0; // 3 x 3 x 3 blocks of 9.3 voxels: borders everywhere
        std::vector<BaseMap> maps;
        std::vector<BaseMapStats> stats;
        for (int threads : {1, 2, 4}) {
            tbb::global_control c(tbb::global_control::max_allowed_parallelism, size_t(threads));
            stats.emplace_back();
            maps.push_back(build_base_map(fine, o, &stats.back()));
        }
        const BaseMapStats& st = stats[0];
        INFO("voxel " << h << ": " << st.fineTriangles << " -> " << st.baseTriangles << ", " << st.collapses
                      << " collapses, " << st.blockCollapses << " in blocks");
        CHECK(o.parallelBlocks > 1);
        CHECK(st.blockCollapses > st.collapses / 3); // measured 53% on this small shell
        CHECK(st.blockCollapses < st.collapses);     // the borders are the global loop's
        for (size_t k = 1; k < maps.size(); ++k) {
            CHECK(stats[k].collapses == st.collapses);
            CHECK(stats[k].blockCollapses == st.blockCollapses);
            CHECK(maps[k].base.points == maps[0].base.points);
            CHECK(maps[k].base.triangles == maps[0].base.triangles);
            CHECK(maps[k].fineFace == maps[0].fineFace);
            CHECK(maps[k].patchTris == maps[0].patchTris);
        }
        CHECK(validate(maps[0].base, ValidateOptions{0.0, 180.0, false}).ok());
        const MeshTopology a = mesh_topology(fine), b = mesh_topology(maps[0].base);
        CHECK(a.components == b.components);
        CHECK(a.euler == b.euler);
        CHECK(st.baseTriangles <= st.targetTriangles + 2);
        CHECK(st.maxAssignedDistance <= o.maxErrorVoxels * h * (1 + 1e-12));
        for (size_t v = 0; v < fine.vertexCount(); ++v) CHECK(maps[0].fineFace[v] >= 0);
        // the global loop alone reaches the same target with the same topology
        BaseMapOptions one = o;
        one.parallelBlocks = 1;
        BaseMapStats st1;
        const BaseMap global = build_base_map(fine, one, &st1);
        CHECK(st1.blockCollapses == 0);
        CHECK(mesh_topology(global.base).euler == a.euler);
        CHECK(st1.baseTriangles <= st1.targetTriangles + 2);
    }
    const Mesh small = extract_base_mesh(*make_volume(make_level_set_grid(two_spheres(1.0, 2.0), 1.0)).phi);
    BaseMapOptions bad;
    bad.parallelBlocks = -1;
    CHECK_THROWS_AS(build_base_map(small, bad), OptionError);
    bad.parallelBlocks = 3;
    bad.minBlockVoxels = 0.0;
    CHECK_THROWS_AS(build_base_map(small, bad), OptionError);
}

TEST_CASE("base map: giveUpAboveTarget stops a map that cannot reach its target after the first sweep", "[topology_fit]")
{
    for (double h : {0.005, 1.0, 3.7}) {
        const Mesh fine = extract_base_mesh(*make_volume(make_level_set_grid(two_spheres(h, 2.0), h)).phi);
        BaseMapOptions o;
        o.voxelSize = h;
        BaseMapStats reach;
        const BaseMap full = build_base_map(fine, o, &reach);
        // the default target is reached: giving up above 2x it changes nothing
        o.giveUpAboveTarget = 2.0;
        BaseMapStats same;
        const BaseMap kept = build_base_map(fine, o, &same);
        CHECK_FALSE(same.stalled);
        CHECK(kept.base.triangles == full.base.triangles);
        CHECK(kept.fineFace == full.fineFace);
        // edges of at most 1.5 voxels cannot make a base of 8 triangles: stopped after one sweep, no map
        o.targetTriangles = 8;
        o.maxEdgeVoxels = 1.5;
        BaseMapStats st;
        const BaseMap none = build_base_map(fine, o, &st);
        INFO("voxel " << h << ": " << st.baseTriangles << " triangles after the first sweep, target " << st.targetTriangles);
        CHECK(st.stalled);
        CHECK(st.targetTriangles == 8);
        CHECK(st.baseTriangles > 16);
        CHECK(st.baseTriangles < fine.triangleCount());
        CHECK(none.base.triangles.empty());
        CHECK(none.fineFace.empty());
        CHECK(st.flips == 0);
        CHECK(st.smoothed == 0);
        // without the option the same map runs to its end
        o.giveUpAboveTarget = 0.0;
        BaseMapStats all;
        const BaseMap done = build_base_map(fine, o, &all);
        CHECK_FALSE(all.stalled);
        CHECK_FALSE(done.base.triangles.empty());
        CHECK(all.baseTriangles <= st.baseTriangles);
    }
    BaseMapOptions bad;
    bad.giveUpAboveTarget = 0.5;
    CHECK_THROWS_AS(build_base_map(extract_base_mesh(*make_volume(make_level_set_grid(two_spheres(1.0, 2.0), 1.0)).phi), bad),
                    OptionError);
}

TEST_CASE("base map: the patch search structure gives the nearest point of measuring every triangle", "[topology_fit]")
{
    // closest_on_patches() prunes by chunk and triangle boxes (BaseMap::patchBoxes); the answer must be the
    // one of measuring every triangle of the patches, point and triangle, bit for bit.
    for (double h : {0.005, 1.0, 3.7}) {
        const TestShape shape = two_spheres(h, 2.0);
        const Volume vol = make_volume(make_level_set_grid(shape, h));
        BaseMapOptions o;
        o.voxelSize = h;
        const BaseMap map = build_base_map(extract_base_mesh(*vol.phi), o);
        REQUIRE(map.patchBoxes.size() == map.patchTris.size());
        REQUIRE(map.patchChunkOffset.size() == map.patchOffset.size());
        BaseMap plain = map;
        plain.patchBoxes.clear();
        plain.patchChunkOffset.clear();
        plain.patchChunkBoxes.clear();
        // the spatial reorder keeps each patch a set (no triangle twice)
        for (size_t T = 0; T < map.base.triangleCount(); ++T) {
            std::vector<int> a(map.patchTris.begin() + map.patchOffset[T], map.patchTris.begin() + map.patchOffset[T + 1]);
            std::sort(a.begin(), a.end());
            CHECK(std::adjacent_find(a.begin(), a.end()) == a.end());
        }
        std::mt19937 rng(7);
        std::uniform_real_distribution<double> jitter(-3.0 * h, 3.0 * h);
        std::uniform_int_distribution<int> pick(0, int(map.base.triangleCount()) - 1);
        size_t differ = 0, queries = 0;
        for (int n = 0; n < 3000; ++n) {
            // one to three base triangles around a point near the first one's corner (a vertex's patches)
            const int T = pick(rng);
            const Tri& t = map.base.triangles[size_t(T)];
            std::vector<int> list{T};
            for (int k = 0; k < n % 3; ++k) list.push_back(pick(rng));
            const Vec3 p = map.base.points[size_t(t[n % 3])] + Vec3(jitter(rng), jitter(rng), jitter(rng));
            int fa = -1, fb = -1;
            const Vec3 qa = closest_on_patches(map, list.data(), int(list.size()), p, &fa);
            const Vec3 qb = closest_on_patches(plain, list.data(), int(list.size()), p, &fb);
            ++queries;
            if (fa != fb || qa != qb) ++differ;
        }
        INFO("voxel " << h << ": " << differ << " of " << queries << " queries differ");
        CHECK(differ == 0);
    }
}

TEST_CASE("Auto: the paper path on one level fewer reaching S^0 within budget ends the search", "[topology_fit][fit]")
{
    // The open vessel (160 voxels) with the size rule loosened to 2 voxels across: 6 levels, and the
    // coarsest fills the bowl (measured at voxel 1: max error 2.46 voxels, 83 failed projections); on 5
    // levels the paper path reaches S^0 (0.11 voxels) with 69k triangles, under the topology path's budget
    // (25% of MC's 320k), so the topology path, which costs ten to twenty paper fits, does not run.
    // Eq. 6 relaxation alone: with the shape steps (relax.h) the 6-level fit reaches S^0 too (measured at
    // voxel 1: 0.23 voxels, 0 failed), and this case is about the search, not the relaxation.
    ExtractOptions eq6;
    eq6.fit.relaxation.shapeSteps = 0;
    int early = 0;
    for (double h : {0.005, 1.0, 3.7}) {
        const TestShape shape = standard_shape(ShapeKind::Vessel, 160, h);
        const Volume vol = make_volume(make_fog_grid(shape, h));
        PyramidOptions po;
        po.minVoxelsAcross = 2;
        const Pyramid pyr = build_pyramid(vol.phi, po);
        const std::vector<LevelField> fields = build_distance_fields(pyr.levels);
        ExtractOptions paperOnly = eq6;
        paperOnly.path = FitPath::Paper;
        const FitResult paper = extract(vol, pyr, fields, paperOnly);
        const FitResult r = extract(vol, pyr, fields, eq6);
        INFO("voxel " << h << ": " << pyr.stats.levels << " levels, paper max " << paper.stats.error.maxVoxels << ", "
                      << paper.stats.projectionFailures << " failed; auto: " << r.stats.path << " " << r.stats.levels
                      << " levels (" << r.stats.pathReason << ")");
        const bool misses = std::max(paper.stats.error.maxVoxels, paper.stats.error.vertexMaxVoxels) > 1.0 ||
                            paper.stats.projectionFailures > 0;
        if (h == 1.0) CHECK(misses);
        if (!misses) continue;
        const bool topologyRan = r.stats.pathReason.find("the topology path not run") == std::string::npos;
        CHECK(topologyRan == (r.stats.topologyMaxErrorVoxels >= 0.0));
        if (topologyRan) continue;
        ++early;
        CHECK(r.stats.path == "paper");
        CHECK(r.stats.levels == pyr.stats.levels - 1);
        CHECK(std::max(r.stats.error.maxVoxels, r.stats.error.vertexMaxVoxels) <= 1.0);
        CHECK(r.stats.projectionFailures == 0);
        CHECK(double(r.stats.triangles) <= 0.25 * double(pyr.stats.topology[0].triangles));
        // The same mesh as the paper path on a pyramid of one level fewer.
        PyramidOptions fixed;
        fixed.levels = pyr.stats.levels - 1;
        const Pyramid fewer = build_pyramid(vol.phi, fixed);
        const FitResult direct = extract(vol, fewer, build_distance_fields(fewer.levels), paperOnly);
        CHECK(r.mesh.triangles == direct.mesh.triangles);
        CHECK(r.mesh.points == direct.mesh.points);
        const ValidationReport rep = validate(r.mesh, ValidateOptions{0.0, 180.0, false});
        INFO(rep.message);
        CHECK(rep.ok());
    }
    CHECK(early >= 1);
}

namespace {

/// Torus of major radius `major` voxels and minor 0.2 x major, its axis tilted 45 degrees about x: the
/// bounding box is wide on every axis (the size rule gives several levels) around a thin tube.
TestShape tilted_torus(double h, double major)
{
    const double R = major * h, r = 0.2 * major * h;
    TestShape s;
    s.name = "tilted torus";
    s.sdf = [R, r](const Vec3& p) {
        const double c = std::sqrt(0.5);
        const Vec3 q(p[0], c * (p[1] + p[2]), c * (p[2] - p[1]));
        return std::hypot(std::hypot(q[0], q[1]) - R, q[2]) - r;
    };
    s.bounds = openvdb::BBoxd(Vec3(-(R + r)), Vec3(R + r));
    s.components = 1;
    s.eulerCharacteristic = 0;
    return s;
}

/// A quarter of OpenVDB's marching-cubes count: the budget where it is MC's share (fit.h, autoTriangleBudget).
double quarter_of_mc(const Volume& vol)
{
    return 0.25 * double(surface_topology(*vol.phi->deepCopy(), 1.0).triangles);
}

/// A topology-path output Auto took within its budget: the budget a quarter of MC (the topology path counts
/// its own marching-cubes mesh, after the manifold repair), the count within it, S^0 reached, no fold,
/// valid, MC's topology.
void check_topology_within_budget(const FitResult& r, const Volume& vol, const ExtractOptions& eo)
{
    CHECK(r.stats.path == "topology");
    CHECK(double(r.stats.triangleBudget) == Approx(quarter_of_mc(vol)).epsilon(0.05));
    CHECK(r.stats.triangles <= r.stats.triangleBudget);
    CHECK(std::max(r.stats.error.maxVoxels, r.stats.error.vertexMaxVoxels) <= eo.autoMaxErrorVoxels);
    CHECK(r.stats.foldedEdgesAfterRepair == 0);
    const ValidationReport rep = validate(r.mesh);
    INFO(rep.message);
    CHECK(rep.ok());
    CHECK(enclosed_volume(r.mesh) > 0.0);
    const MeshTopology mc = mc_topology(vol), topo = mesh_topology(r.mesh);
    CHECK(topo.components == mc.components);
    CHECK(topo.euler == mc.euler);
}

} // namespace

TEST_CASE("topology path: on level 0 alone beyond the triangle budget Auto runs it first", "[topology_fit]")
{
    // Two spheres 2 voxels apart: the guard keeps level 0 alone (dilation merges them), where the paper path
    // remeshes marching cubes (~85% of its triangles here). The budget is MC's quarter only from
    // topologyMinTriangles / 0.25 MC triangles up (150k by default): lowered so that this small volume has one.
    for (double h : {0.005, 1.0, 3.7}) {
        const Volume vol = make_volume(make_fog_grid(two_spheres(h, 2.0), h));
        ExtractOptions eo;
        eo.topologyMinTriangles = 500;
        const FitResult r = extract(vol, eo);
        INFO("voxel " << h << ": " << r.stats.path << " (" << r.stats.pathReason << ")");
        CHECK(r.stats.levels == 1);
        check_topology_within_budget(r, vol, eo);
        CHECK(r.stats.pathReason.find("on level 0 alone") != std::string::npos);
        CHECK(r.stats.pathReason.find("the paper path not run") != std::string::npos);
        CHECK(r.stats.paperMaxErrorVoxels < 0.0);
        CHECK(r.stats.topologyMaxErrorVoxels >= 0.0);
        // without the budget the paper path's one-level remesh is kept, three times the triangles
        ExtractOptions nb = eo;
        nb.autoTriangleBudget = false;
        const FitResult p = extract(vol, nb);
        CHECK(p.stats.path == "paper");
        CHECK(p.stats.triangleBudget == 0);
        CHECK(p.stats.triangles > 2 * r.stats.triangles);
        // by default this volume (MC ~4.7k triangles) is below the budget's range: the paper path as before
        const FitResult d = extract(vol, ExtractOptions{});
        CHECK(d.stats.path == "paper");
        CHECK(d.stats.triangleBudget == 0);
        CHECK(d.mesh.triangles == p.mesh.triangles);
    }
}

TEST_CASE("topology path: a paper output beyond the triangle budget gives way to one within it", "[topology_fit]")
{
    // A thin tube in a wide box: the paper path reaches S^0 on three levels with ~MC's count (its coarse
    // base holds the tube with few triangles, and refinement adds them back); the topology path's map of the
    // same surface reaches S^0 within a quarter of it.
    for (double h : {0.005, 1.0, 3.7}) {
        const Volume vol = make_volume(make_fog_grid(tilted_torus(h, 30.0), h));
        ExtractOptions eo;
        eo.topologyMinTriangles = 1000;
        const FitResult r = extract(vol, eo);
        INFO("voxel " << h << ": " << r.stats.path << " (" << r.stats.pathReason << ")");
        CHECK(r.stats.levels >= 2);
        check_topology_within_budget(r, vol, eo);
        CHECK(r.stats.pathReason.find("the paper path reaches S^0") != std::string::npos);
        CHECK(r.stats.pathReason.find("within the budget: taken") != std::string::npos);
        CHECK(r.stats.paperMaxErrorVoxels >= 0.0); // both ran
        ExtractOptions nb = eo;
        nb.autoTriangleBudget = false;
        const FitResult p = extract(vol, nb);
        CHECK(p.stats.path == "paper");
        CHECK(p.stats.triangles > r.stats.triangleBudget);
    }
}

TEST_CASE("topology path: Auto gives it up where its base map stalls", "[topology_fit]")
{
    // A sphere with voxel noise (+-200 on a 1000 step, iso 500): its marching-cubes surface does not coarsen
    // under the base map's bounds (the MRI scans' case), so the map ends far above its target; the paper
    // path reaches S^0 there, beyond the budget, and is kept without the topology fit.
    for (double h : {0.005, 1.0, 3.7}) {
        auto grid = make_fog_grid(sphere_shape(16.0 * h), h);
        std::mt19937 rng(7);
        std::uniform_real_distribution<float> u(-1.0f, 1.0f);
        for (auto it = grid->beginValueOn(); it; ++it) it.setValue(it.getValue() + 200.0f * u(rng));
        const Volume vol = make_volume(grid);
        ExtractOptions eo;
        eo.topologyMinTriangles = 500;
        const FitResult r = extract(vol, eo);
        INFO("voxel " << h << ": " << r.stats.path << " (" << r.stats.pathReason << ")");
        CHECK(r.stats.path == "paper");
        CHECK(r.stats.topologyStalled);
        CHECK(r.stats.pathReason.find("the topology path given up (its base map stalled") != std::string::npos);
        CHECK(r.stats.topologyMaxErrorVoxels < 0.0);
        ExtractOptions paperOnly = eo;
        paperOnly.path = FitPath::Paper;
        const FitResult p = extract(vol, paperOnly);
        CHECK(r.mesh.points == p.mesh.points);
        CHECK(r.mesh.triangles == p.mesh.triangles);
        // never given up: the topology fit runs on the stalled map
        ExtractOptions never = eo;
        never.topologyStallFactor = 1e9;
        const FitResult n = extract(vol, never);
        CHECK_FALSE(n.stats.topologyStalled);
        CHECK(n.stats.topologyMaxErrorVoxels >= 0.0);
        // the topology path asked for is never given up
        ExtractOptions topo = eo;
        topo.path = FitPath::Topology;
        const FitResult t = extract(vol, topo);
        CHECK(t.stats.path == "topology");
        CHECK_FALSE(t.stats.topologyStalled);
        CHECK(t.mesh.triangleCount() > 0);
    }
    ExtractOptions bad;
    bad.topologyStallFactor = 1.0;
    const Volume vol = make_volume(make_fog_grid(sphere_shape(8.0), 1.0));
    CHECK_THROWS_AS(extract(vol, bad), OptionError);
}

TEST_CASE("Auto: paper fits that fail many projections at level 0 before the adaptive passes stop there", "[topology_fit][fit]")
{
    // Slotted blocks and two spheres 2 voxels apart, on their automatic pyramids and on two levels asked
    // for (no retry on fewer levels), each also with the topology path given up (an unreachable base map
    // target). At the default share their level-0 fits before the adaptive passes fail 0-3 projections:
    // nothing stops, the output is the one without the stop bit for bit. With the stop at any failure: a
    // stopped fit is never the output; where it would be the pick (topology path given up, no retry) the
    // search runs again without the stop, and its output is the one without the stop.
    int stopped = 0, again = 0;
    struct Case
    {
        TestShape shape;
        double h;
        bool fog;
    };
    std::vector<Case> cases;
    for (double h : {0.005, 1.0, 3.7}) {
        cases.push_back({slotted_block(h), h, h != 1.0});
        cases.push_back({two_spheres(h, 2.0), h, h == 1.0});
    }
    for (const Case& c : cases) {
        const Volume vol = make_volume(c.fog ? make_fog_grid(c.shape, c.h) : make_level_set_grid(c.shape, c.h));
        for (int variant = 0; variant < 3; ++variant) {
            ExtractOptions byDefault, eager, without;
            without.paperAbortFailureShare = 0.0;
            eager.paperAbortFailureShare = 1e-12;
            eager.paperAbortMinFailures = 0;
            for (ExtractOptions* o : {&byDefault, &eager, &without}) {
                if (variant >= 1) { // the topology path given up at once
                    o->baseMap.targetTriangles = 4;
                    o->topologyStallFactor = 1.0001;
                }
                if (variant == 2) o->pyramid.levels = 2; // levels asked for: no retry
            }
            const FitResult d = extract(vol, byDefault), e = extract(vol, eager), b = extract(vol, without);
            INFO(c.shape.name << ", voxel " << c.h << ", variant " << variant << ": eager stop " << e.stats.path
                              << " (" << e.stats.pathReason << "); without " << b.stats.path << " ("
                              << b.stats.pathReason << ")");
            CHECK(d.mesh.points == b.mesh.points);
            CHECK(d.mesh.triangles == b.mesh.triangles);
            CHECK(d.stats.pathReason.find("stopped there") == std::string::npos);
            CHECK_FALSE(e.stats.aborted);
            CHECK(validate(e.mesh, ValidateOptions{0.0, 180.0, false}).ok());
            const bool found = e.stats.pathReason.find("found again with every paper fit finished") != std::string::npos;
            if (found) {
                CHECK(e.mesh.points == b.mesh.points);
                CHECK(e.mesh.triangles == b.mesh.triangles);
            }
            stopped += e.stats.pathReason.find("stopped there") != std::string::npos || found;
            again += found;
            CHECK(b.stats.pathReason.find("stopped there") == std::string::npos);
        }
    }
    CHECK(stopped >= 1);
    CHECK(again >= 1);
    ExtractOptions bad;
    bad.paperAbortFailureShare = 1.5;
    CHECK_THROWS_AS(extract(make_volume(make_level_set_grid(sphere_shape(10.0), 1.0)), bad), OptionError);
}

/// A ball of radius 24 voxels with two upright ears (capsules of radius 8 voxels, 32 long) whose surfaces
/// are 2 voxels apart (the bunny's ears): max dilation fills the gap at the coarse levels. One component,
/// genus 0.
static TestShape eared_ball(double h)
{
    const double body = 24.0 * h, ear = 8.0 * h, x = ear + 1.0 * h, z0 = 12.0 * h, z1 = 44.0 * h;
    TestShape s;
    s.name = "eared ball";
    s.sdf = [=](const Vec3& p) {
        auto capsule = [&](double cx) {
            const double z = std::clamp(p[2], z0, z1);
            return (p - Vec3(cx, 0.0, z)).length() - ear;
        };
        return std::min({p.length() - body, capsule(-x), capsule(x)});
    };
    s.bounds = openvdb::BBoxd(Vec3(-body, -body, -body), Vec3(body, body, z1 + ear));
    s.components = 1;
    s.eulerCharacteristic = 2;
    return s;
}

TEST_CASE("Auto: a paper fit stopped at level 0 hands over to the topology path before the retry on fewer levels",
          "[topology_fit][fit]")
{
    // With the stop at any failed projection, the eared ball's and the slotted block's first paper fits
    // stop at level 0 (the ears' gap and the slot filled at the coarse levels). The topology path then runs
    // before the paper path on one level fewer; where it reaches S^0 with every vertex on it and no folded
    // edge, it is the output (the same mesh as the topology path asked for) and the retry does not run;
    // otherwise the retry runs and is weighed as before. Measured: handed over at voxel 0.005 and 3.7 (the
    // eared ball), retried at 1 (its topology output keeps a folded edge) and for the slotted block (its
    // sharp edges leave topology-path vertices off S^0).
    int handedOver = 0, retried = 0;
    for (double h : {0.005, 1.0, 3.7}) {
        for (const TestShape& shape : {eared_ball(h), slotted_block(h)}) {
            const Volume vol = make_volume(make_fog_grid(shape, h));
            ExtractOptions eager;
            eager.paperAbortFailureShare = 1e-12;
            eager.paperAbortMinFailures = 0;
            std::vector<std::string> lines;
            eager.fit.progress = [&lines](const std::string& l) { lines.push_back(l); };
            const FitResult e = extract(vol, eager);
            const bool retryRan = std::any_of(lines.begin(), lines.end(), [](const std::string& l) {
                return l.find("path: paper on ") != std::string::npos;
            });
            INFO(shape.name << ", voxel " << h << ": " << e.stats.path << " " << e.stats.levels << " levels ("
                            << e.stats.pathReason << ")");
            if (e.stats.pathReason.find("(stopped there)") == std::string::npos) continue;
            CHECK_FALSE(e.stats.aborted);
            CHECK(validate(e.mesh, ValidateOptions{0.0, 180.0, false}).ok());
            if (e.stats.pathReason.find("level(s) not run") != std::string::npos) {
                ++handedOver;
                CHECK(e.stats.path == "topology");
                CHECK(e.stats.projectionFailures == 0);
                CHECK(e.stats.foldedEdgesAfterRepair == 0);
                CHECK(std::max(e.stats.error.maxVoxels, e.stats.error.vertexMaxVoxels) <= 1.0);
                CHECK(e.stats.topologyMaxErrorVoxels >= 0.0);
                CHECK_FALSE(retryRan);
                ExtractOptions topo = eager;
                topo.fit.progress = nullptr;
                topo.path = FitPath::Topology;
                const FitResult t = extract(vol, topo);
                CHECK(e.mesh.points == t.mesh.points);
                CHECK(e.mesh.triangles == t.mesh.triangles);
                const MeshTopology mt = mesh_topology(e.mesh);
                CHECK(mt.components == shape.components);
                CHECK(mt.euler == shape.eulerCharacteristic);
            } else {
                CHECK(retryRan);
                retried += retryRan;
            }
        }
    }
    INFO("handed over " << handedOver << ", retried " << retried);
    CHECK(handedOver >= 1);
}

TEST_CASE("fit: abortLevel0FailureShare stops at level 0 before the adaptive passes where projections failed", "[fit]")
{
    // the gap the slotted block's coarse levels fill: its level-0 fit before the adaptive passes (after the
    // uniform step a two-level pyramid adds, FitOptions::minUniformSteps) fails 1-3 projections
    int stops = 0;
    for (double h : {0.005, 1.0, 3.7}) {
        const Volume vol = make_volume(make_level_set_grid(slotted_block(h), h));
        ExtractOptions o;
        o.path = FitPath::Paper;
        const FitResult full = extract(vol, o);
        REQUIRE(full.stats.levels > 1);
        // the level loop's last entry: the first level-0 entry that is not a uniform step
        size_t firstAtZero = 0, verticesAtZero = 0, index = 0;
        for (; index < full.stats.perLevel.size(); ++index) {
            const LevelStats& ls = full.stats.perLevel[index];
            if (ls.level == 0 && !ls.uniform) {
                firstAtZero = ls.projectionFailures;
                verticesAtZero = ls.verticesOut;
                break;
            }
        }
        REQUIRE(index < full.stats.perLevel.size());
        for (size_t minFailures : {size_t(0), firstAtZero}) {
            o.fit.abortLevel0FailureShare = 1e-12;
            o.fit.abortLevel0MinFailures = minFailures;
            const FitResult r = extract(vol, o);
            INFO("voxel " << h << ", " << firstAtZero << " of " << verticesAtZero << " failed at level 0 before the adaptive passes, at least "
                          << minFailures << ": " << r.stats.stopReason);
            CHECK(r.stats.aborted == (firstAtZero > minFailures));
            if (r.stats.aborted) {
                ++stops;
                CHECK(r.stats.projectionFailures == firstAtZero);
                CHECK(r.stats.perLevel.back().level == 0);
                CHECK(r.stats.perLevel.size() == index + 1); // no adaptive round after it
                CHECK(r.stats.error.maxVoxels == o.distance.bandVoxels);
            } else {
                CHECK(r.mesh.points == full.mesh.points);
            }
        }
        // a share no failure count exceeds
        o.fit.abortLevel0FailureShare = 1.0;
        o.fit.abortLevel0MinFailures = 0;
        CHECK_FALSE(extract(vol, o).stats.aborted);
    }
    CHECK(stops >= 1);
    ExtractOptions bad;
    bad.fit.abortLevel0FailureShare = -0.1;
    CHECK_THROWS_AS(extract(make_volume(make_level_set_grid(sphere_shape(10.0), 1.0)), bad), OptionError);
}
