#include "helpers.h"
#include "mesh_fixtures.h"

#include "vdb_isofit/base_mesh.h"
#include "vdb_isofit/errors.h"

#include <catch2/catch.hpp>
#include <openvdb/tools/ValueTransformer.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <random>

#include <openvdb/tools/VolumeToMesh.h>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {

/// The normalized field of field.h from a fog volume: phi = iso - f (phi < 0 inside), background too.
openvdb::FloatGrid::Ptr normalized_fog(const openvdb::FloatGrid& fog, float iso)
{
    auto g = fog.deepCopy();
    openvdb::tools::foreach(g->beginValueAll(), [iso](const openvdb::FloatGrid::ValueAllIter& it) {
        it.setValue(iso - *it);
    });
    g->tree().root().setBackground(iso - fog.background(), /*updateChildNodes=*/false);
    return g;
}

/// A dense block of voxels: phi = -1 where inside(ijk), +1 elsewhere (background +1).
template<typename F>
openvdb::FloatGrid::Ptr voxel_grid(int n, F inside)
{
    auto g = openvdb::FloatGrid::create(1.0f);
    auto acc = g->getAccessor();
    for (int i = -1; i <= n; ++i)
        for (int j = -1; j <= n; ++j)
            for (int k = -1; k <= n; ++k)
                acc.setValue(openvdb::Coord(i, j, k), inside(i, j, k) ? -1.0f : 1.0f);
    return g;
}

void check_shape(const TestShape& shape, const openvdb::FloatGrid& phi, double h)
{
    BaseMeshStats st;
    const Mesh m = extract_base_mesh(phi, {}, &st);
    INFO(shape.name << ": " << st.triangles << " triangles, repaired edges " << st.repairedEdges
                    << ", vertices " << st.repairedVertices);
    REQUIRE_NOTHROW(require_valid(m, "extract_base_mesh"));
    CHECK(st.rawTriangles > 0);
    CHECK(enclosed_volume(m) > 0.0);
    CHECK(m.vertexLevel.size() == m.points.size());
    const MeshTopology topo = mesh_topology(m);
    CHECK(topo.components == shape.components);
    CHECK(topo.euler == shape.eulerCharacteristic);
    // vertices of marching cubes lie within a voxel of the analytic surface
    double maxDist = 0.0;
    for (const Vec3& p : m.points) maxDist = std::max(maxDist, std::abs(shape.sdf(p)));
    CHECK(maxDist < 1.0 * h);
}

} // namespace

TEST_CASE("base mesh of analytic level sets is closed, outward and keeps the topology", "[base_mesh]")
{
    const double h = 1.0;
    for (ShapeKind kind : {ShapeKind::Sphere, ShapeKind::Torus, ShapeKind::HollowSphere, ShapeKind::Vessel}) {
        const TestShape shape = standard_shape(kind, 32, h);
        auto phi = make_level_set_grid(shape, h);
        check_shape(shape, *phi, h);
    }
}

TEST_CASE("base mesh of analytic fog volumes (normalized) is closed, outward and keeps the topology",
          "[base_mesh]")
{
    const double h = 0.5;
    for (ShapeKind kind : {ShapeKind::Sphere, ShapeKind::Torus, ShapeKind::HollowSphere, ShapeKind::Vessel}) {
        const TestShape shape = standard_shape(kind, 32, h);
        auto fog = make_fog_grid(shape, h, 500.0f);
        auto phi = normalized_fog(*fog, 500.0f);
        check_shape(shape, *phi, h);
    }
}

TEST_CASE("base mesh volume and winding of a sphere", "[base_mesh]")
{
    const TestShape shape = sphere_shape(10.0);
    auto phi = make_level_set_grid(shape, 1.0);
    const Mesh m = extract_base_mesh(*phi);
    const double v = enclosed_volume(m);
    CHECK(v == Approx(4.0 / 3.0 * M_PI * 1000.0).epsilon(0.03));
    // every triangle normal points away from the centre (outward winding)
    int inward = 0;
    for (size_t t = 0; t < m.triangles.size(); ++t) {
        const Vec3 c = (m.points[m.triangles[t][0]] + m.points[m.triangles[t][1]] + m.points[m.triangles[t][2]]) / 3.0;
        if (triangle_normal(m, int(t)).dot(c) <= 0) ++inward;
    }
    CHECK(inward == 0);
}

TEST_CASE("base mesh: an empty iso-surface throws NoSurfaceError", "[base_mesh]")
{
    auto outside = voxel_grid(4, [](int, int, int) { return false; });
    CHECK_THROWS_AS(extract_base_mesh(*outside), NoSurfaceError);
    auto empty = openvdb::FloatGrid::create(1.0f);
    CHECK_THROWS_AS(extract_base_mesh(*empty), NoSurfaceError);
}

TEST_CASE("base mesh: voxels touching at an edge or a corner are separated into a valid manifold",
          "[base_mesh]")
{
    SECTION("edge contact")
    {
        auto g = voxel_grid(4, [](int i, int j, int k) {
            return (i == 1 && j == 1 && k == 1) || (i == 2 && j == 2 && k == 1);
        });
        BaseMeshStats st;
        const Mesh m = extract_base_mesh(*g, {}, &st);
        REQUIRE_NOTHROW(require_valid(m, "edge contact"));
        CHECK(enclosed_volume(m) > 0.0);
        CHECK(mesh_topology(m).components == 2);
        CHECK(mesh_topology(m).euler == 4);
    }
    SECTION("corner contact")
    {
        auto g = voxel_grid(4, [](int i, int j, int k) {
            return (i == 1 && j == 1 && k == 1) || (i == 2 && j == 2 && k == 2);
        });
        const Mesh m = extract_base_mesh(*g);
        REQUIRE_NOTHROW(require_valid(m, "corner contact"));
        CHECK(enclosed_volume(m) > 0.0);
        CHECK(mesh_topology(m).components == 2);
        CHECK(mesh_topology(m).euler == 4);
    }
    SECTION("checkerboards of inside/outside voxels")
    {
        for (int n : {3, 4, 6}) {
            auto g = voxel_grid(n, [n](int i, int j, int k) {
                return i >= 0 && j >= 0 && k >= 0 && i < n && j < n && k < n && (i + j + k) % 2 == 0;
            });
            BaseMeshStats st;
            const Mesh m = extract_base_mesh(*g, {}, &st);
            INFO("n " << n << " raw " << st.rawTriangles << " repaired edges " << st.repairedEdges
                      << " vertices " << st.repairedVertices << " degenerate " << st.degenerateFixed);
            REQUIRE_NOTHROW(require_valid(m, "checkerboard"));
            CHECK(enclosed_volume(m) > 0.0);
            // a closed surface around some of the block's material: 0 < volume < block
            CHECK(enclosed_volume(m) < double(n * n * n));
            const MeshTopology topo = mesh_topology(m);
            CHECK(topo.components >= 1);
        }
    }
}

TEST_CASE("make_manifold repairs a non-manifold edge and a bow-tie vertex from a soup", "[base_mesh]")
{
    SECTION("two tetrahedra sharing an edge: 4 triangles on it")
    {
        Mesh a = fixtures::tetrahedron();
        // second tetrahedron: reflect through the plane orthogonal to edge (0,1)'s midpoint direction so
        // it shares the edge 0-1 but lies on the other side
        std::vector<Vec3> P = a.points;
        std::vector<Tri> T = a.triangles;
        const Vec3 p0 = a.points[0], p1 = a.points[1];
        const Vec3 mid = 0.5 * (p0 + p1);
        const Vec3 axis = (p1 - p0).unit();
        // rotate vertices 2,3 by 180 degrees around the edge axis
        auto rot = [&](const Vec3& p) {
            const Vec3 r = p - mid;
            const Vec3 along = axis * r.dot(axis);
            return mid + along - (r - along);
        };
        const int base = int(P.size());
        P.push_back(rot(a.points[2]));
        P.push_back(rot(a.points[3]));
        for (const Tri& t : a.triangles) {
            Tri u = t;
            for (int k = 0; k < 3; ++k)
                if (u[k] >= 2) u[k] = base + (u[k] - 2);
            T.push_back(u);
        }
        BaseMeshStats st;
        const Mesh m = make_manifold(P, T, 1.0, {}, &st);
        REQUIRE_NOTHROW(require_valid(m, "two tetrahedra"));
        CHECK(st.repairedEdges == 1);
        CHECK(st.repairedVertices == 2);
        CHECK(m.points.size() == 8);
        CHECK(m.triangles.size() == 8);
        CHECK(mesh_topology(m).components == 2);
        CHECK(enclosed_volume(m) > 0.0);
    }
    SECTION("two octahedra touching at one vertex")
    {
        Mesh a = fixtures::octahedron();
        std::vector<Vec3> P = a.points;
        std::vector<Tri> T = a.triangles;
        // second octahedron translated by +2 in x: its vertex (-1,0,0) coincides with (1,0,0)
        for (const Vec3& p : a.points) P.push_back(p + Vec3(2, 0, 0));
        for (const Tri& t : a.triangles) T.push_back(Tri{t[0] + 6, t[1] + 6, t[2] + 6});
        BaseMeshStats st;
        const Mesh m = make_manifold(P, T, 1.0, {}, &st);
        REQUIRE_NOTHROW(require_valid(m, "two octahedra"));
        CHECK(st.weldedVertices == 1);
        CHECK(st.repairedEdges == 0);
        CHECK(st.repairedVertices == 1);
        CHECK(m.points.size() == 12);
        CHECK(mesh_topology(m).components == 2);
        CHECK(enclosed_volume(m) == Approx(8.0 / 3.0).epsilon(0.01));
    }
}

TEST_CASE("make_manifold welds a soup in first-occurrence order, cancels opposite pairs, drops repeats",
          "[base_mesh]")
{
    // Every octahedron triangle with its own three point copies (zeros written as -0.0 in every second
    // copy: equal coordinates), a floating triangle with its reverse (a coincident opposite pair), and a
    // triangle with a repeated vertex.
    const Mesh o = fixtures::octahedron();
    std::vector<Vec3> P;
    std::vector<Tri> T;
    std::vector<int> firstSeen;  // octahedron vertex -> order of first appearance in the soup
    for (size_t t = 0; t < o.triangles.size(); ++t) {
        Tri u;
        for (int k = 0; k < 3; ++k) {
            Vec3 p = o.points[size_t(o.triangles[t][k])];
            if (t % 2 == 1)
                for (int d = 0; d < 3; ++d)
                    if (p[d] == 0.0) p[d] = -0.0;
            u[k] = int(P.size());
            P.push_back(p);
            if (std::find(firstSeen.begin(), firstSeen.end(), o.triangles[t][k]) == firstSeen.end())
                firstSeen.push_back(o.triangles[t][k]);
        }
        T.push_back(u);
    }
    const int f = int(P.size());
    P.push_back(Vec3(5, 0, 0));
    P.push_back(Vec3(6, 0, 0));
    P.push_back(Vec3(5, 1, 0));
    T.push_back(Tri{f, f + 1, f + 2});
    T.push_back(Tri{f + 1, f, f + 2});
    T.push_back(Tri{0, 1, 0});
    BaseMeshStats st;
    const Mesh m = make_manifold(P, T, 1.0, {}, &st);
    REQUIRE_NOTHROW(require_valid(m, "soup"));
    CHECK(st.weldedVertices == 24 - 6);
    CHECK(st.droppedRepeated == 1);
    CHECK(st.cancelledPairs == 1);
    CHECK(m.triangles.size() == 8);
    CHECK(enclosed_volume(m) == Approx(4.0 / 3.0));
    // the welded points keep the order of their first occurrence (the floating triangle's, unreferenced
    // once cancelled, are dropped)
    REQUIRE(m.points.size() == 6);
    for (size_t i = 0; i < 6; ++i) CHECK(m.points[i] == o.points[size_t(firstSeen[i])]);
}

TEST_CASE("make_manifold removes zero-area triangles without opening holes", "[base_mesh]")
{
    SECTION("a cap: vertex on the opposite edge")
    {
        // octahedron with face (0,2,4) split at the midpoint m of edge 0-2, plus the zero-area cap (0,2,m)
        // closing the hole against the neighbour (2,0,5): the cap is removed by flipping edge 0-2.
        Mesh o = fixtures::octahedron();
        std::vector<Vec3> P = o.points;
        const int m = int(P.size());
        P.push_back(0.5 * (P[0] + P[2]));
        std::vector<Tri> T;
        for (const Tri& t : o.triangles)
            if (!(t == Tri{0, 2, 4})) T.push_back(t);
        T.push_back(Tri{0, m, 4});
        T.push_back(Tri{m, 2, 4});
        T.push_back(Tri{0, 2, m});  // the cap: zero area
        BaseMeshStats st;
        const Mesh out = make_manifold(P, T, 1.0, {}, &st);
        REQUIRE_NOTHROW(require_valid(out, "cap"));
        CHECK(st.degenerateFixed == 1);
        CHECK(out.points.size() == 7);
        CHECK(out.triangles.size() == 10);
        CHECK(enclosed_volume(out) == Approx(4.0 / 3.0));
    }
    SECTION("a needle: an edge of almost zero length")
    {
        // split edge 0-2 of the octahedron at a point 1e-9 from vertex 0: two needles, collapsed back
        Mesh o = fixtures::octahedron();
        std::vector<Vec3> P = o.points;
        const int m = int(P.size());
        P.push_back(P[0] + 1e-9 * (P[2] - P[0]));
        std::vector<Tri> T;
        for (const Tri& t : o.triangles) {
            if (t == Tri{0, 2, 4}) {
                T.push_back(Tri{0, m, 4});
                T.push_back(Tri{m, 2, 4});
            } else if (t == Tri{2, 0, 5}) {
                T.push_back(Tri{2, m, 5});
                T.push_back(Tri{m, 0, 5});
            } else {
                T.push_back(t);
            }
        }
        BaseMeshStats st;
        const Mesh out = make_manifold(P, T, 1.0, {}, &st);
        REQUIRE_NOTHROW(require_valid(out, "needle"));
        CHECK(st.degenerateFixed >= 1);
        CHECK(out.points.size() == 6);
        CHECK(out.triangles.size() == 8);
        CHECK(enclosed_volume(out) == Approx(4.0 / 3.0).epsilon(1e-6));
    }
}

TEST_CASE("base mesh is the same for 1 and 2 threads", "[base_mesh]")
{
    const TestShape shape = standard_shape(ShapeKind::Torus, 32, 1.0);
    auto phi = make_level_set_grid(shape, 1.0);
    Mesh m1, m2;
    {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, 1);
        m1 = extract_base_mesh(*phi);
    }
    {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, 2);
        m2 = extract_base_mesh(*phi);
    }
    REQUIRE(m1.triangles == m2.triangles);
    REQUIRE(m1.points == m2.points);
}

namespace {
/// 8^3 random volume whose samples are -1, 0 (exactly the iso-value) or +1: the mesher then emits
/// coincident points, and welding them gives non-manifold edges and pinched vertices.
openvdb::FloatGrid::Ptr exact_iso_volume(unsigned seed, double zeroShare)
{
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(0, 1);
    auto g = openvdb::FloatGrid::create(1.0f);
    auto acc = g->getAccessor();
    for (int i = 0; i < 8; ++i)
        for (int j = 0; j < 8; ++j)
            for (int k = 0; k < 8; ++k) {
                const float r = u(rng);
                const float lo = 0.5f * float(1.0 - zeroShare);
                acc.setValue(openvdb::Coord(i, j, k), r < lo ? -1.f : (r < lo + float(zeroShare) ? 0.f : 1.f));
            }
    return g;
}
} // namespace

TEST_CASE("base mesh: samples exactly at the iso-value give a valid manifold", "[base_mesh]")
{
    int shifted = 0;
    for (double share : {0.3, 0.6}) {
        for (unsigned seed = 0; seed < 25; ++seed) {
            auto g = exact_iso_volume(seed, share);
            BaseMeshStats st;
            const Mesh m = extract_base_mesh(*g, {}, &st);
            INFO("share " << share << " seed " << seed);
            REQUIRE_NOTHROW(require_valid(m, "exact iso"));
            CHECK(enclosed_volume(m) > 0.0);
            shifted += st.isoShift > 0;
        }
    }
    CHECK(shifted == 50);
}

TEST_CASE("make_manifold repairs the welded marching-cubes soup of volumes with exact-iso samples",
          "[base_mesh]")
{
    // The raw volumeToMesh output at the exact iso-value, welded: non-manifold edges and vertices occur.
    size_t edges = 0, vertices = 0;
    for (unsigned seed = 0; seed < 200; ++seed) {
        auto g = exact_iso_volume(seed, 0.3);
        g->setGridClass(openvdb::GRID_LEVEL_SET);
        std::vector<openvdb::Vec3s> pts;
        std::vector<openvdb::Vec3I> tris;
        std::vector<openvdb::Vec4I> quads;
        openvdb::tools::volumeToMesh(*g, pts, tris, quads, 0.0, 0.0, false);
        std::vector<Vec3> P;
        for (const auto& p : pts) P.push_back(Vec3(p[0], p[1], p[2]));
        std::vector<Tri> T;
        for (const auto& q : quads) {
            T.push_back(Tri{int(q[0]), int(q[2]), int(q[1])});
            T.push_back(Tri{int(q[0]), int(q[3]), int(q[2])});
        }
        BaseMeshStats st;
        const Mesh m = make_manifold(P, T, 1.0, {}, &st);
        INFO("seed " << seed);
        REQUIRE_NOTHROW(require_valid(m, "make_manifold"));
        CHECK(enclosed_volume(m) > 0.0);
        edges += st.repairedEdges;
        vertices += st.repairedVertices;
    }
    CHECK(edges > 0);
    CHECK(vertices > 0);
}
