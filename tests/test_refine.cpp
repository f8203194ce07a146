// Tests of refinement (paper 4.3): uniform step counts, adaptive marking where the error is, the minimum
// edge guard, no hanging vertex after balanced red-green refinement, projection of new vertices,
// thread-count independence.
#include "fit_fixtures.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/hierarchy.h"
#include "vdb_isofit/refine.h"

#include <catch2/catch.hpp>
#include <tbb/global_control.h>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {
/// A sphere of radius 10 with a bump: union with a sphere of radius 3 centred at (0, 0, 11).
LevelField bumpy_field()
{
    return dense_field(
        [](const Vec3& p) {
            return std::min(p.length() - 10.0, (p - Vec3(0, 0, 11)).length() - 3.0);
        },
        16.0, 1.0, 6.0);
}

} // namespace

TEST_CASE("a uniform refinement step multiplies the triangles by 4 and projects the new vertices", "[refine]")
{
    const LevelField f = sphere_field(10.0, 1.0);
    Hierarchy h(icosphere(2, 10.0));
    const size_t t0 = h.mesh().triangleCount(), v0 = h.mesh().vertexCount();
    RefineOptions ro;
    ro.uniform = true;
    const RefineStats st = refine(h, f, ro);
    require_valid(h.mesh(), "after uniform refine");
    CHECK(h.mesh().triangleCount() == 4 * t0);
    CHECK(st.trianglesAfter == 4 * t0);
    CHECK(st.split.newVertices == t0 * 3 / 2); // one midpoint per edge, E = 3F/2
    CHECK(h.newVertices().size() == t0 * 3 / 2);
    CHECK(st.projection.considered == t0 * 3 / 2);
    CHECK(st.projection.failed == 0);
    const LevelField::Sampler smp(f);
    for (int v : h.newVertices()) CHECK(std::abs(first_order_distance(smp, h.mesh().points[v])) < 1e-3);
    // old vertices untouched
    const Mesh base = icosphere(2, 10.0);
    for (size_t v = 0; v < v0; ++v) CHECK(h.mesh().points[v] == base.points[v]);
    CHECK(hanging_vertices(h) == 0);
}

TEST_CASE("adaptive refinement splits where the error is and leaves no hanging vertex", "[refine]")
{
    const LevelField f = bumpy_field();
    // Start from the sphere projected onto the bumpy surface: with edges ~1.2 only the triangles on the
    // bump and around its crease (around +z) are off the surface.
    Mesh start = icosphere(3, 10.0);
    project(start, f);
    require_valid(start, "projected start");
    Hierarchy h(start);
    RefineOptions ro;
    ro.epsilon = 0.25;
    ro.minEdge = 0.5;
    RefineStats st;
    const std::vector<int> marked = mark_for_refinement(h.mesh(), f, ro, &st);
    REQUIRE(!marked.empty());
    CHECK(marked.size() < h.mesh().triangleCount() / 4);
    for (int t : marked) {
        const Tri& tri = h.mesh().triangles[t];
        const Vec3 c = (h.mesh().points[tri[0]] + h.mesh().points[tri[1]] + h.mesh().points[tri[2]]) / 3.0;
        CHECK(c.z() > 5.0); // near the bump
    }
    CHECK(std::is_sorted(marked.begin(), marked.end()));
    size_t lastMarked = 0;
    for (int round = 0; round < 3; ++round) {
        const RefineStats rs = refine(h, f, ro);
        lastMarked = rs.marked;
        require_valid(h.mesh(), "after adaptive refine");
        CHECK(hanging_vertices(h) == 0);
        CHECK(rs.projection.failed == 0);
        const LevelField::Sampler smp(f);
        for (int v : h.newVertices()) CHECK(std::abs(first_order_distance(smp, h.mesh().points[v])) < 1e-3);
    }
    // Edges ~1.2 -> 0.6: a second split would go below 2 * minEdge, so refinement stops at level 1.
    CHECK(h.maxLevel() == 1);
    CHECK(lastMarked == 0);
    // Far from the bump the mesh stayed at level 0.
    size_t coarseFar = 0;
    for (size_t t = 0; t < h.mesh().triangleCount(); ++t) {
        const Vec3& p = h.mesh().points[h.mesh().triangles[t][0]];
        if (p.z() < -5.0) coarseFar += h.level(int(t)) == 0 ? 1 : 0;
    }
    CHECK(coarseFar > 0);
}

TEST_CASE("refinement never splits below the minimum edge length", "[refine]")
{
    const LevelField f = bumpy_field();
    Hierarchy h(icosphere(3, 10.0)); // edges ~1.2
    RefineOptions ro;
    ro.epsilon = 1e-6;   // everything is "above epsilon"
    ro.minEdge = 1.0;    // children would have edges ~0.6 < 1
    const RefineStats st = refine(h, f, ro);
    CHECK(st.marked == 0);
    CHECK(st.blockedByMinEdge == h.mesh().triangleCount());
    CHECK(st.trianglesAfter == st.leafTriangles);
}

TEST_CASE("surface error measures |d| at the face samples", "[refine]")
{
    const LevelField f = sphere_field(10.0, 1.0);
    const Mesh m = icosphere(2, 10.0); // vertices on the sphere, faces inside by the sagitta
    const SurfaceError e = surface_error(m, f, 0.1);
    CHECK(e.samples == m.triangleCount() * face_sample_weights().size());
    // Icosphere(2): edge ~ 3.1, so face centres sit ~ l^2/(6R)... ~0.1-0.3 inside the sphere.
    CHECK(e.max > 0.1);
    CHECK(e.max < 0.6);
    CHECK(e.mean < e.max);
    CHECK(e.trianglesAbove > 0);
}

TEST_CASE("refinement is the same for 1 and 2 threads", "[refine]")
{
    const LevelField f = bumpy_field();
    auto run = [&](int threads) {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, threads);
        Hierarchy h(icosphere(3, 10.0));
        RefineOptions ro;
        ro.epsilon = 0.2;
        ro.minEdge = 0.3;
        for (int r = 0; r < 2; ++r) refine(h, f, ro);
        return h.mesh();
    };
    const Mesh a = run(1), b = run(2);
    CHECK(a.points == b.points);
    CHECK(a.triangles == b.triangles);
}

TEST_CASE("refinement options are checked", "[refine]")
{
    const LevelField f = sphere_field(10.0, 1.0);
    Hierarchy h(icosphere(1, 10.0));
    RefineOptions ro;
    ro.epsilon = 0.0;
    CHECK_THROWS_AS(refine(h, f, ro), OptionError);
    ro.epsilon = 0.1;
    ro.minEdge = -1.0;
    CHECK_THROWS_AS(refine(h, f, ro), OptionError);
}
