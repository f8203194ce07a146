// Tests of projection (paper 4.1): normals, the four cases of Fig. 7, accuracy, failure counting,
// subsets and thread-count independence.
#include "fit_fixtures.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/project.h"

#include <catch2/catch.hpp>
#include <tbb/global_control.h>

#include <random>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {
double max_radius_error(const Mesh& m, double r)
{
    double e = 0.0;
    for (const Vec3& p : m.points) e = std::max(e, std::abs(p.length() - r));
    return e;
}
} // namespace

TEST_CASE("vertex normals point outward on sphere and torus", "[project]")
{
    for (int flip = 0; flip < 2; ++flip) {
        Mesh s = icosphere(3, 10.0);
        if (flip) s = flipped(s);
        const Adjacency adj = Adjacency::build(s);
        size_t used = 0;
        const auto n = vertex_normals(s, adj, s.points, {}, &used);
        CHECK(used == s.vertexCount()); // a sphere is curved everywhere: the curvature normal is used
        for (size_t v = 0; v < s.vertexCount(); ++v) {
            const Vec3 radial = s.points[v].unitSafe();
            CHECK(n[v].length() == Approx(1.0));
            CHECK(n[v].dot(radial) * (flip ? -1.0 : 1.0) > 0.999);
        }
    }
    // On the torus the inner ring is saddle-shaped (kappa points in along the hole): the sign must still
    // be outward.
    Mesh t = torus_mesh(40, 20, 10.0, 4.0);
    const Adjacency adj = Adjacency::build(t);
    const auto n = vertex_normals(t, adj, t.points);
    for (size_t v = 0; v < t.vertexCount(); ++v) {
        const Vec3& p = t.points[v];
        const Vec3 c = Vec3(p.x(), p.y(), 0.0).unitSafe() * 10.0;
        CHECK(n[v].dot((p - c).unitSafe()) > 0.98);
    }
}

TEST_CASE("flat rings fall back to the face normal", "[project]")
{
    // Subdivide an icosahedron twice without pushing the midpoints out: each face then holds 3 interior
    // vertices with planar rings (kappa = 0 exactly), which must use the face normal.
    Mesh s = icosphere(0, 1.0);
    for (int round = 0; round < 2; ++round) {
        std::map<std::pair<int, int>, int> mid;
        Mesh t;
        t.points = s.points;
        for (const Tri& tri : s.triangles) {
            int m[3];
            for (int e = 0; e < 3; ++e) {
                const int a = tri[e], b = tri[(e + 1) % 3];
                const auto key = std::make_pair(std::min(a, b), std::max(a, b));
                auto it = mid.find(key);
                if (it == mid.end()) {
                    t.points.push_back(0.5 * (s.points[a] + s.points[b]));
                    it = mid.emplace(key, int(t.points.size()) - 1).first;
                }
                m[e] = it->second;
            }
            t.triangles.push_back({tri[0], m[0], m[2]});
            t.triangles.push_back({tri[1], m[1], m[0]});
            t.triangles.push_back({tri[2], m[2], m[1]});
            t.triangles.push_back({m[0], m[1], m[2]});
        }
        s = t;
    }
    REQUIRE(s.vertexCount() == 162);
    const Adjacency adj = Adjacency::build(s);
    size_t used = 0;
    const auto n = vertex_normals(s, adj, s.points, {}, &used);
    CHECK(used == 162 - 20 * 3);
    for (size_t v = 0; v < s.vertexCount(); ++v) {
        CHECK(n[v].length() == Approx(1.0));
        CHECK(n[v].dot(s.points[v].unitSafe()) > 0.5);
    }
}

TEST_CASE("projection lands on S^l from outside and inside (cases a, b)", "[project]")
{
    const LevelField f = sphere_field(10.0, 1.0);
    for (double r0 : {12.5, 7.5}) {
        Mesh m = icosphere(3, r0);
        const ProjectStats st = project(m, f);
        CHECK(st.failed == 0);
        CHECK(st.projected == m.vertexCount());
        CHECK(st.cases[r0 > 10 ? 0 : 1] == m.vertexCount());
        CHECK(st.maxMove == Approx(2.5).margin(0.05));
        // trilinear S^l of a sampled SDF differs from the analytic sphere by up to ~h^2/(4R) = 0.025 voxel
        CHECK(max_radius_error(m, 10.0) < 0.04);
        const LevelField::Sampler smp(f);
        for (const Vec3& p : m.points) CHECK(std::abs(first_order_distance(smp, p)) < 1e-3);
    }
}

TEST_CASE("projection handles vertices beyond the medial axis (cases c, d)", "[project]")
{
    // Shell: material between r = 9 and r = 11, medial sphere r = 10. The mesh stands for the *inner*
    // surface (normals toward the centre, i.e. out of the material into the cavity).
    const LevelField f = shell_field(9.0, 11.0);
    ProjectOptions opt;
    opt.maxDistanceVoxels = 6.0;
    const LevelField::Sampler smp(f);

    SECTION("case c: inside the wall, past the medial axis")
    {
        Mesh m = flipped(icosphere(2, 10.5));
        const ProjectStats st = project(m, f, opt);
        CHECK(st.cases[2] == m.vertexCount());
        CHECK(st.failed == 0);
        CHECK(max_radius_error(m, 9.0) < 0.03);
    }
    SECTION("case d: outside beyond the far sheet, the second crossing is the right one")
    {
        Mesh m = flipped(icosphere(2, 11.8));
        const ProjectStats st = project(m, f, opt);
        CHECK(st.cases[3] == m.vertexCount());
        CHECK(st.failed == 0);
        CHECK(max_radius_error(m, 9.0) < 0.03);
    }
    SECTION("case a for the inner surface: in the cavity")
    {
        Mesh m = flipped(icosphere(2, 7.0));
        const ProjectStats st = project(m, f, opt);
        CHECK(st.cases[0] == m.vertexCount());
        CHECK(max_radius_error(m, 9.0) < 0.03);
    }
    SECTION("outer surface from inside the wall, nearer the inner sheet (case c) reaches r = 11, not r = 9")
    {
        Mesh m = icosphere(2, 9.6);
        const ProjectStats st = project(m, f, opt);
        CHECK(st.cases[2] == m.vertexCount());
        CHECK(max_radius_error(m, 11.0) < 0.03);
    }
}

TEST_CASE("vertices with no crossing within the bound stay and are counted", "[project]")
{
    const LevelField f = sphere_field(10.0, 1.0);
    Mesh m = icosphere(2, 16.0);
    const Mesh before = m;
    ProjectOptions opt;
    opt.maxDistanceVoxels = 4.0;
    const ProjectStats st = project(m, f, opt);
    CHECK(st.failed == m.vertexCount());
    CHECK(st.projected == 0);
    CHECK(m.points == before.points);
}

TEST_CASE("projection of a subset moves only the subset", "[project]")
{
    const LevelField f = sphere_field(10.0, 1.0);
    Mesh m = icosphere(2, 11.0);
    const Mesh before = m;
    std::vector<int> subset;
    for (int v = 0; v < int(m.vertexCount()); v += 3) subset.push_back(v);
    const Adjacency adj = Adjacency::build(m);
    const ProjectStats st = project(m, adj, f, m.points, {}, &subset);
    CHECK(st.considered == subset.size());
    CHECK(st.projected == subset.size());
    for (int v = 0; v < int(m.vertexCount()); ++v) {
        if (v % 3 == 0) CHECK(std::abs(m.points[v].length() - 10.0) < 0.04);
        else CHECK(m.points[v] == before.points[v]);
    }
}

TEST_CASE("projection is the same for 1 and 2 threads", "[project]")
{
    const LevelField f = sphere_field(10.0, 1.0);
    Mesh base = torus_mesh(60, 30, 10.0, 3.0);
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> u(-0.4, 0.4);
    for (Vec3& p : base.points) p += Vec3(u(rng), u(rng), u(rng));
    // project the torus onto itself would need a torus field; the sphere field is fine: rays hit it or fail
    Mesh a = base, b = base;
    ProjectStats sa, sb;
    {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, 1);
        sa = project(a, f);
    }
    {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, 2);
        sb = project(b, f);
    }
    CHECK(a.points == b.points);
    CHECK(sa.failed == sb.failed);
    CHECK(sa.meanMove == sb.meanMove);
}

TEST_CASE("projection options are checked", "[project]")
{
    const LevelField f = sphere_field(10.0, 1.0);
    Mesh m = icosphere(1, 11.0);
    ProjectOptions o;
    o.stepVoxels = 0.0;
    CHECK_THROWS_AS(project(m, f, o), OptionError);
    o = {};
    o.toleranceVoxels = 0.5;
    CHECK_THROWS_AS(project(m, f, o), OptionError);
    o = {};
    o.maxDistanceVoxels = -1;
    CHECK_THROWS_AS(project(m, f, o), OptionError);
}

TEST_CASE("a misleading distance gradient falls back to the opposite direction", "[project]")
{
    // phi: sphere of radius 10; d^l deliberately wrong: its gradient points inwards everywhere (as noise in
    // a flat region of a scan can make it). Outside vertices are then classified (d) and find nothing
    // along +n; the opposite search must find the sphere, and without it they fail.
    LevelField f = sphere_field(10.0, 1.0);
    auto wrong = openvdb::tools::createLevelSetSphere<openvdb::FloatGrid>(10.0f, openvdb::Vec3f(0.0f), 1.0f, 6.0f);
    for (auto it = wrong->tree().beginValueAll(); it; ++it) it.setValue(-*it);
    f.distance = wrong;
    Mesh m = icosphere(2, 12.0);
    Mesh copy = m;
    const ProjectStats st = project(m, f);
    CHECK(st.cases[3] == m.vertexCount());
    CHECK(st.oppositeDirection == m.vertexCount());
    CHECK(st.failed == 0);
    CHECK(max_radius_error(m, 10.0) < 0.04);
    ProjectOptions strict;
    strict.tryOppositeDirection = false;
    // and no nearest-point route either: the vertices are exactly its 2-voxel radius from the sphere, where
    // the lattice search of the local distance (field.cpp) places some of them
    strict.fallbackRadiusVoxels = 0.0;
    const ProjectStats st2 = project(copy, f, strict);
    CHECK(st2.failed == copy.vertexCount());
}
