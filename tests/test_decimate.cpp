#include "helpers.h"
#include "mesh_fixtures.h"

#include "vdb_isofit/base_mesh.h"
#include "vdb_isofit/decimate.h"
#include "vdb_isofit/errors.h"

#include <catch2/catch.hpp>

#include <cmath>


using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {

size_t count_short_edges(const Mesh& m, double thr)
{
    size_t n = 0;
    for (const Tri& t : m.triangles)
        for (int k = 0; k < 3; ++k) {
            const int u = t[k], v = t[(k + 1) % 3];
            if (u < v && (m.points[u] - m.points[v]).length() < thr) ++n;
        }
    return n;
}

/// Octahedron whose face (0,2,4) holds a tiny inner triangle (p,q,r) near its centroid, connected by a
/// ring of 6 triangles: V = 9, F = 14.
Mesh octahedron_with_tiny_triangle(double size)
{
    Mesh m = fixtures::octahedron();
    const Vec3 a = m.points[0], b = m.points[2], c = m.points[4];
    const Vec3 g = (a + b + c) / 3.0;
    const int p = 6, q = 7, r = 8;
    m.points.push_back(g + size * (a - g));
    m.points.push_back(g + size * (b - g));
    m.points.push_back(g + size * (c - g));
    std::vector<Tri> T;
    for (const Tri& t : m.triangles)
        if (!(t == Tri{0, 2, 4})) T.push_back(t);
    const int A = 0, B = 2, C = 4;
    for (Tri t : {Tri{p, q, r}, Tri{A, B, q}, Tri{A, q, p}, Tri{B, C, r}, Tri{B, r, q}, Tri{C, A, p}, Tri{C, p, r}})
        T.push_back(t);
    m.triangles = T;
    m.vertexLevel.assign(m.points.size(), 0);
    return m;
}


} // namespace

TEST_CASE("decimate pass 1: a triangle with three short edges becomes its barycentre", "[decimate]")
{
    Mesh m = octahedron_with_tiny_triangle(0.05);
    REQUIRE_NOTHROW(require_valid(m, "fixture"));
    const Vec3 g = (m.points[6] + m.points[7] + m.points[8]) / 3.0;
    DecimateOptions opt;
    opt.voxelSize = 1.0;  // threshold 0.5: the inner edges (~0.04) are short, the ring edges (>0.75) not
    const DecimateStats st = decimate(m, opt);
    REQUIRE_NOTHROW(require_valid(m, "decimate"));
    CHECK(st.trianglesBefore == 14);
    CHECK(st.trianglesAfter == 10);
    CHECK(st.pass1Collapses == 1);
    CHECK(st.pass2Collapses == 0);
    CHECK(m.points.size() == 7);
    // the new vertex sits at the tiny triangle's barycentre
    double best = 1e9;
    for (const Vec3& p : m.points) best = std::min(best, (p - g).length());
    CHECK(best < 1e-12);
    CHECK(enclosed_volume(m) == Approx(4.0 / 3.0));
}

TEST_CASE("decimate pass 2: a short edge collapses to its midpoint", "[decimate]")
{
    // octahedron with edge 0-2 split at 0.1 of its length from vertex 0: V = 7, F = 10
    Mesh m = fixtures::octahedron();
    const int s = 6;
    m.points.push_back(m.points[0] + 0.1 * (m.points[2] - m.points[0]));
    std::vector<Tri> T;
    for (const Tri& t : m.triangles) {
        if (t == Tri{0, 2, 4}) {
            T.push_back(Tri{0, s, 4});
            T.push_back(Tri{s, 2, 4});
        } else if (t == Tri{2, 0, 5}) {
            T.push_back(Tri{2, s, 5});
            T.push_back(Tri{s, 0, 5});
        } else {
            T.push_back(t);
        }
    }
    m.triangles = T;
    REQUIRE_NOTHROW(require_valid(m, "fixture"));
    const Vec3 mid = 0.5 * (m.points[0] + m.points[s]);
    DecimateOptions opt;
    opt.voxelSize = 1.0;
    const DecimateStats st = decimate(m, opt);
    REQUIRE_NOTHROW(require_valid(m, "decimate"));
    CHECK(st.pass1Collapses == 0);
    CHECK(st.pass2Collapses == 1);
    CHECK(m.triangles.size() == 8);
    CHECK(m.points.size() == 6);
    double best = 1e9;
    for (const Vec3& p : m.points) best = std::min(best, (p - mid).length());
    CHECK(best < 1e-12);
}

TEST_CASE("decimate skips collapses that would break the manifold", "[decimate]")
{
    // a tetrahedron with all edges short: every collapse would leave two coincident triangles
    Mesh m = fixtures::tetrahedron();
    DecimateOptions opt;
    opt.voxelSize = 100.0;
    const DecimateStats st = decimate(m, opt);
    REQUIRE_NOTHROW(require_valid(m, "decimate"));
    CHECK(m.triangles.size() == 4);
    CHECK(st.pass1Collapses == 0);
    CHECK(st.pass2Collapses == 0);
    CHECK(st.pass1Skipped == 4);
    CHECK(st.pass2Skipped == 6);

    // a torus fixture at a huge threshold keeps its genus and stays valid however much it collapses
    Mesh t = fixtures::torus(12, 8);
    decimate(t, opt);
    REQUIRE_NOTHROW(require_valid(t, "decimate torus"));
    CHECK(mesh_topology(t).genus == 1);
    CHECK(t.triangles.size() >= 14);  // the minimal torus triangulation has 14 triangles
}

TEST_CASE("decimate rejects bad options and open meshes", "[decimate]")
{
    Mesh m = fixtures::octahedron();
    DecimateOptions bad;
    bad.alpha = 0.0;
    CHECK_THROWS_AS(decimate(m, bad), OptionError);
    Mesh open = fixtures::octahedron();
    open.triangles.pop_back();
    CHECK_THROWS_AS(decimate(open, {}), InternalError);
}

TEST_CASE("decimate on base meshes of sphere, torus, thin shell keeps topology and removes short edges",
          "[decimate]")
{
    const double h = 1.0;
    for (const TestShape& shape : coarse_level_shapes(32, h)) {
        auto phi = make_level_set_grid(shape, h);
        Mesh m = extract_base_mesh(*phi);
        const MeshTopology before = mesh_topology(m);
        DecimateOptions opt;
        opt.voxelSize = h;
        const DecimateStats st = decimate(m, opt);
        INFO(shape.name << ": " << st.trianglesBefore << " -> " << st.trianglesAfter << " (pass1 "
                    << st.pass1Collapses << ", pass2 " << st.pass2Collapses << ", skipped "
                    << st.pass1Skipped << "/" << st.pass2Skipped << ")");
        REQUIRE_NOTHROW(require_valid(m, "decimate"));
        CHECK(enclosed_volume(m) > 0.0);
        const MeshTopology after = mesh_topology(m);
        CHECK(after.components == before.components);
        CHECK(after.euler == before.euler);
        CHECK(after.components == shape.components);
        CHECK(st.trianglesAfter < st.trianglesBefore);
        // every short edge left was one whose collapse was refused
        CHECK(count_short_edges(m, opt.alpha * h) <= st.pass2Skipped);
        CHECK(st.trianglesBefore - st.trianglesAfter == 4 * st.pass1Collapses + 2 * st.pass2Collapses);
    }
}
