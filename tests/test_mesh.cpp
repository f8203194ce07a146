// Tests of the mesh type: adjacency, validation, topology and measures on hand-made meshes with exact
// combinatorics.
#include "mesh_fixtures.h"
#include "vdb_isofit/errors.h"
#include "vdb_isofit/mesh.h"

#include <catch2/catch.hpp>

#include <algorithm>
#include <set>

using namespace vdb_isofit;
using namespace vdb_isofit::fixtures;

namespace {

// Every ring entry k of v must satisfy: ringFaces[k] is the triangle (v, ring[k], ring[k+1]) in this
// cyclic order (which is what "counter-clockwise seen from outside" means for outward-wound triangles).
void check_adjacency(const Mesh& m)
{
    const Adjacency adj = Adjacency::build(m);
    REQUIRE(adj.offset.size() == m.vertexCount() + 1);
    REQUIRE(adj.ring.size() == 3 * m.triangleCount());
    REQUIRE(adj.ringFaces.size() == adj.ring.size());
    std::vector<int> faceSeen(m.triangleCount(), 0);
    for (int v = 0; v < static_cast<int>(m.vertexCount()); ++v) {
        const int b = adj.offset[v], n = adj.valence(v);
        REQUIRE(n >= 3);
        std::set<int> uniq(adj.ring.begin() + b, adj.ring.begin() + b + n);
        CHECK(uniq.size() == static_cast<size_t>(n));
        for (int k = 0; k < n; ++k) {
            const int w0 = adj.ring[b + k], w1 = adj.ring[b + (k + 1) % n];
            const Tri& t = m.triangles[adj.ringFaces[b + k]];
            ++faceSeen[adj.ringFaces[b + k]];
            // Rotate t so that v comes first.
            int i = 0;
            while (i < 3 && t[i] != v) ++i;
            REQUIRE(i < 3);
            CHECK(t[(i + 1) % 3] == w0);
            CHECK(t[(i + 2) % 3] == w1);
        }
    }
    for (int c : faceSeen) CHECK(c == 3);
}

Mesh flipped(Mesh m, int t)
{
    std::swap(m.triangles[t][1], m.triangles[t][2]);
    return m;
}

} // namespace

TEST_CASE("closed meshes validate with exact combinatorics", "[mesh]")
{
    struct Case
    {
        const char* name;
        Mesh mesh;
        int v, e, f, genus;
        double volume, area;
    };
    const double s = 2.0;
    std::vector<Case> cases = {
        {"tetrahedron", tetrahedron(), 4, 6, 4, 0, 8.0 / 3.0, 4 * std::sqrt(3.0) / 4 * 8},
        {"octahedron", octahedron(), 6, 12, 8, 0, 4.0 / 3.0, 8 * std::sqrt(3.0) / 4 * 2},
        {"cube", cube(s), 8, 18, 12, 0, s * s * s, 6 * s * s},
        {"torus", torus(12, 8), 96, 288, 192, 1, -1, -1},
        {"sphere", sphere_uv(16, 8), 16 * 7 + 2, 16 * 7 * 3, 2 * 16 * 7, 0, -1, -1},
    };
    for (const Case& c : cases) {
        INFO(c.name);
        const ValidationReport r = validate(c.mesh);
        CHECK(r.ok());
        CHECK(r.message.empty());
        REQUIRE_NOTHROW(require_valid(c.mesh, c.name));
        CHECK(static_cast<int>(c.mesh.vertexCount()) == c.v);
        CHECK(static_cast<int>(edge_count(c.mesh)) == c.e);
        CHECK(static_cast<int>(c.mesh.triangleCount()) == c.f);
        const MeshTopology topo = mesh_topology(c.mesh);
        CHECK(topo.components == 1);
        CHECK(topo.euler == c.v - c.e + c.f);
        CHECK(topo.genus == c.genus);
        CHECK(topo.componentOfTriangle.size() == c.mesh.triangleCount());
        CHECK(enclosed_volume(c.mesh) > 0.0);
        if (c.volume > 0) CHECK(enclosed_volume(c.mesh) == Approx(c.volume));
        if (c.area > 0) CHECK(surface_area(c.mesh) == Approx(c.area));
        check_adjacency(c.mesh);
    }
}

TEST_CASE("torus volume and area approach the analytic values", "[mesh]")
{
    const double R = 2.0, r = 0.7;
    const Mesh m = torus(200, 120, R, r);
    CHECK(enclosed_volume(m) == Approx(2 * M_PI * M_PI * R * r * r).epsilon(2e-3));
    CHECK(surface_area(m) == Approx(4 * M_PI * M_PI * R * r).epsilon(2e-3));
    CHECK(mesh_topology(m).genus == 1);
}

TEST_CASE("two disjoint surfaces are two components", "[mesh]")
{
    Mesh a = octahedron();
    const Mesh b = torus(10, 6);
    const int off = static_cast<int>(a.points.size());
    for (const Vec3& p : b.points) a.points.push_back(p + Vec3(10, 0, 0));
    for (const Tri& t : b.triangles) a.triangles.push_back(Tri{t[0] + off, t[1] + off, t[2] + off});
    CHECK(validate(a).ok());
    const MeshTopology topo = mesh_topology(a);
    CHECK(topo.components == 2);
    CHECK(topo.genus == 1);
    CHECK(topo.euler == 2 + 0);
    for (size_t t = 0; t < a.triangleCount(); ++t) CHECK(topo.componentOfTriangle[t] == (t < 8 ? 0 : 1));
}

TEST_CASE("remove_small_components drops the small components and keeps the largest", "[mesh]")
{
    // an octahedron (8 triangles, 2 across), a tetrahedron scaled to 0.5 across and another scaled to 3,
    // each appended as its own component; vertex levels carried along
    auto append = [](Mesh& m, const Mesh& b, double scale, const Vec3& at, int level) {
        const int off = static_cast<int>(m.points.size());
        for (const Vec3& p : b.points) {
            m.points.push_back(p * scale + at);
            m.vertexLevel.push_back(level);
        }
        for (const Tri& t : b.triangles) m.triangles.push_back(Tri{t[0] + off, t[1] + off, t[2] + off});
    };
    Mesh m;
    append(m, tetrahedron(), 0.25, Vec3(0, 0, 0), 1);  // 0.5 across
    append(m, octahedron(), 1.0, Vec3(10, 0, 0), 2);   // 2 across
    append(m, tetrahedron(), 1.5, Vec3(-10, 0, 0), 3); // 3 across
    REQUIRE(validate(m).ok());
    REQUIRE(mesh_topology(m).components == 3);
    SECTION("under 1: the small tetrahedron only")
    {
        CHECK(remove_small_components(m, 1.0) == 1);
        CHECK(m.vertexCount() == 6 + 4);
        CHECK(m.triangleCount() == 8 + 4);
        CHECK(validate(m).ok());
        CHECK(mesh_topology(m).components == 2);
        // the kept vertices in their order: the octahedron's first
        CHECK(m.points[0] == octahedron().points[0] + Vec3(10, 0, 0));
        CHECK(m.vertexLevel == std::vector<int>{2, 2, 2, 2, 2, 2, 3, 3, 3, 3});
    }
    SECTION("under 100: every component but the largest (most triangles)")
    {
        CHECK(remove_small_components(m, 100.0) == 2);
        CHECK(m.vertexCount() == 6);
        CHECK(m.triangleCount() == 8);
        CHECK(validate(m).ok());
    }
    SECTION("under 0.1: none")
    {
        CHECK(remove_small_components(m, 0.1) == 0);
        CHECK(m.triangleCount() == 4 + 8 + 4);
    }
    SECTION("a single component is never removed")
    {
        Mesh one = tetrahedron();
        CHECK(remove_small_components(one, 100.0) == 0);
        CHECK(one.triangleCount() == 4);
    }
}

TEST_CASE("inverted mesh has negative volume and translation does not change it", "[mesh]")
{
    Mesh m = cube(1.0);
    for (Tri& t : m.triangles) std::swap(t[1], t[2]);
    CHECK(validate(m).ok()); // consistently oriented, just inward
    CHECK(enclosed_volume(m) == Approx(-1.0));
    Mesh far = cube(1.0);
    for (Vec3& p : far.points) p += Vec3(1e6, -2e6, 3e6);
    CHECK(enclosed_volume(far) == Approx(1.0).epsilon(1e-9));
}

TEST_CASE("triangle normal is the unit outward normal", "[mesh]")
{
    const Mesh m = octahedron();
    const Vec3 n = triangle_normal(m, 0); // (0,2,4): +x +y +z octant
    CHECK(n.x() == Approx(1 / std::sqrt(3.0)));
    CHECK(n.y() == Approx(1 / std::sqrt(3.0)));
    CHECK(n.z() == Approx(1 / std::sqrt(3.0)));
    Mesh d = m;
    d.points[4] = (d.points[0] + d.points[2]) * 0.5; // collapse triangle 0 to a segment
    CHECK(triangle_normal(d, 0).length() == 0.0);
}

TEST_CASE("validate reports a flipped triangle as not oriented", "[mesh]")
{
    const Mesh m = flipped(octahedron(), 3);
    const ValidationReport r = validate(m);
    CHECK_FALSE(r.ok());
    CHECK_FALSE(r.oriented);
    CHECK(r.closed);
    CHECK_FALSE(r.message.empty());
    CHECK_THROWS_AS(require_valid(m, "test"), InternalError);
    CHECK_THROWS_AS(Adjacency::build(m), InternalError);
}

TEST_CASE("validate reports a hole as not closed", "[mesh]")
{
    Mesh m = torus(8, 6);
    m.triangles.erase(m.triangles.begin() + 5);
    const ValidationReport r = validate(m);
    CHECK_FALSE(r.closed);
    CHECK(r.oriented);
    CHECK_FALSE(r.ok());
    CHECK(r.message.find("hole") != std::string::npos);
    CHECK_THROWS_AS(Adjacency::build(m), InternalError);
}

TEST_CASE("validate reports a non-manifold edge", "[mesh]")
{
    // Two octahedra sharing the edge (0,2): take a second octahedron, map its vertices 0 and 2 onto ours.
    Mesh m = octahedron();
    const Mesh o = octahedron();
    std::vector<int> map(6);
    for (int i = 0; i < 6; ++i) {
        if (i == 0 || i == 2) {
            map[i] = i;
        } else {
            map[i] = static_cast<int>(m.points.size());
            m.points.push_back(o.points[i] * 0.5 + Vec3(0.6, 0.6, 0)); // shrunk copy, touching on the edge
        }
    }
    for (const Tri& t : o.triangles) m.triangles.push_back(Tri{map[t[0]], map[t[1]], map[t[2]]});
    const ValidationReport r = validate(m, ValidateOptions{1e-12, 170.0, false});
    CHECK_FALSE(r.manifold);
    CHECK_FALSE(r.ok());
    CHECK(r.message.find("non-manifold edge") != std::string::npos);
    CHECK_THROWS_AS(Adjacency::build(m), InternalError);
}

TEST_CASE("validate reports a bow-tie vertex as non-manifold", "[mesh]")
{
    // Two tetrahedra sharing one vertex: every edge has two triangles, oriented, but the link of the
    // shared vertex is two cycles.
    Mesh m = tetrahedron();
    const Mesh t2 = tetrahedron();
    std::vector<int> map = {0, -1, -1, -1};
    for (int i = 1; i < 4; ++i) {
        map[i] = static_cast<int>(m.points.size());
        m.points.push_back(2.0 * t2.points[0] - t2.points[i]); // point reflection through vertex 0
    }
    // A point reflection reverses orientation: wind the copy the other way to keep it outward.
    for (const Tri& t : t2.triangles) m.triangles.push_back(Tri{map[t[0]], map[t[2]], map[t[1]]});
    CHECK(enclosed_volume(m) == Approx(2 * 8.0 / 3.0));
    const ValidationReport r = validate(m);
    CHECK(r.closed);
    CHECK(r.oriented);
    CHECK_FALSE(r.manifold);
    CHECK(r.message.find("vertex 0") != std::string::npos);
    CHECK_THROWS_AS(Adjacency::build(m), InternalError);
    // Edge-connected components: the two tetrahedra stay apart.
    CHECK(mesh_topology(m).components == 2);
}

TEST_CASE("validate reports unreferenced vertices, degenerate and folded triangles", "[mesh]")
{
    {
        Mesh m = cube();
        m.points.push_back(Vec3(5, 5, 5));
        const ValidationReport r = validate(m);
        CHECK(r.unreferencedVertices == 1);
        CHECK(r.closed);
        CHECK_FALSE(r.ok());
    }
    {
        Mesh m = octahedron();
        m.points[4] = Vec3(0.5, 0.5, 0); // apex of triangle (0,2,4) onto the segment 0-2: zero area
        const ValidationReport r = validate(m);
        CHECK(r.degenerateTriangles == 1);
        CHECK_FALSE(r.ok());
        CHECK(r.closed);
        CHECK(validate(m, ValidateOptions{1e-12, 170.0, false}).ok()); // combinatorially fine
    }
    {
        Mesh m = octahedron();
        m.triangles[0][1] = m.triangles[0][0];
        const ValidationReport r = validate(m);
        CHECK(r.degenerateTriangles >= 1);
        CHECK_FALSE(r.ok());
    }
    {
        // Push the top vertex through the bottom: the top triangles fold onto the bottom ones.
        Mesh m = octahedron();
        m.points[4] = Vec3(0, 0, -0.999);
        const ValidationReport r = validate(m);
        CHECK(r.closed);
        CHECK(r.oriented);
        CHECK(r.foldedEdges > 0);
        CHECK_FALSE(r.ok());
    }
    {
        Mesh m = octahedron();
        m.triangles[2][0] = 17;
        const ValidationReport r = validate(m);
        CHECK_FALSE(r.ok());
        CHECK_THROWS_AS(Adjacency::build(m), InternalError);
    }
}

TEST_CASE("validate and adjacency scale to a large mesh", "[mesh]")
{
    const Mesh m = torus(400, 250); // 200k triangles
    REQUIRE(m.triangleCount() == 200000);
    CHECK(validate(m).ok());
    const Adjacency adj = Adjacency::build(m);
    for (int v = 0; v < static_cast<int>(m.vertexCount()); v += 997) CHECK(adj.valence(v) == 6);
    CHECK(mesh_topology(m).genus == 1);
}

TEST_CASE("mesh_stats on meshes with known shape", "[mesh]")
{
    {
        const MeshStats s = mesh_stats(octahedron());
        CHECK(s.vertices == 6);
        CHECK(s.triangles == 8);
        CHECK(s.edges == 12);
        CHECK(s.minAngleMeanDegrees == Approx(60.0));
        CHECK(s.minAngleMinDegrees == Approx(60.0));
        CHECK(s.shareMinAngleBelow30 == 0.0);
        REQUIRE(s.valenceHistogram.size() == 5);
        CHECK(s.valenceHistogram[4] == 6);
        CHECK(s.shareValence6 == 0.0);
        CHECK(s.edgeLengthMin == Approx(std::sqrt(2.0)));
        CHECK(s.edgeLengthMax == Approx(std::sqrt(2.0)));
        CHECK(s.edgeLengthStddev == Approx(0.0).margin(1e-12));
    }
    {
        // Cube: every triangle is a right isosceles one (45, 45, 90); 12 edges of length 2, 6 diagonals.
        const MeshStats s = mesh_stats(cube(2.0));
        CHECK(s.edges == 18);
        CHECK(s.minAngleMeanDegrees == Approx(45.0));
        CHECK(s.shareMinAngleBelow30 == 0.0);
        CHECK(s.edgeLengthMin == Approx(2.0));
        CHECK(s.edgeLengthMax == Approx(2 * std::sqrt(2.0)));
        CHECK(s.edgeLengthMean == Approx((12 * 2.0 + 6 * 2 * std::sqrt(2.0)) / 18));
        size_t sum = 0;
        for (size_t k = 0; k < s.valenceHistogram.size(); ++k) sum += k * s.valenceHistogram[k];
        CHECK(sum == 2 * 18);
    }
    {
        // A regular grid torus: every vertex has valence 6.
        const MeshStats s = mesh_stats(torus(20, 10));
        CHECK(s.vertices == 200);
        CHECK(s.shareValence6 == 1.0);
        CHECK(s.valenceHistogram[6] == 200);
        CHECK(s.minAngleMinDegrees > 10.0);
    }
    {
        // A sliver: flatten one octahedron vertex towards an edge.
        Mesh m = octahedron();
        m.points[4] = Vec3(0.45, 0.45, 0.05);
        const MeshStats s = mesh_stats(m);
        CHECK(s.minAngleMinDegrees < 10.0);
        CHECK(s.shareMinAngleBelow10 > 0.0);
        CHECK(s.shareMinAngleBelow10 <= s.shareMinAngleBelow20);
        CHECK(s.shareMinAngleBelow20 <= s.shareMinAngleBelow30);
        Mesh extra = octahedron();
        extra.points.push_back(Vec3(9, 9, 9)); // unreferenced: not counted
        CHECK(mesh_stats(extra).vertices == 6);
        CHECK(mesh_stats(Mesh()).triangles == 0);
    }
}

TEST_CASE("undo_folds takes back exactly the moves that fold an edge", "[mesh]")
{
    const Mesh m = octahedron(); // dihedral 109.5 degrees: normals 70.5 degrees apart, nothing folded
    const Adjacency adj = Adjacency::build(m);
    int top = -1;
    for (size_t v = 0; v < m.vertexCount(); ++v)
        if (m.points[v][2] > 0.5) top = int(v);
    REQUIRE(top >= 0);
    const std::vector<Vec3> before = m.points;
    // Top vertex pulled down to z = 0.05: the four equator edges fold (normals 121 degrees apart).
    std::vector<Vec3> P = before;
    P[top] = Vec3(0, 0, 0.05);
    CHECK(undo_folds(m, adj, P, before, 150.0) == 0); // not folded at 150
    CHECK(P[top] == Vec3(0, 0, 0.05));
    CHECK(undo_folds(m, adj, P, before, 120.0) == 1);
    CHECK(P == before);
    // Down to z = 0.5 only: normals 90 degrees apart, kept.
    P[top] = Vec3(0, 0, 0.5);
    CHECK(undo_folds(m, adj, P, before, 120.0) == 0);
    CHECK(P[top] == Vec3(0, 0, 0.5));
    // A fold that was there before is not the move's: kept (the fold repair's business).
    std::vector<Vec3> foldedBefore = before;
    foldedBefore[top] = Vec3(0, 0, 0.05);
    P = foldedBefore;
    P[top] = Vec3(0, 0, 0.04);
    CHECK(undo_folds(m, adj, P, foldedBefore, 120.0) == 0);
    CHECK(P[top] == Vec3(0, 0, 0.04));
    // Every moved vertex of a folded edge's two triangles goes back (the bottom vertex's slide alone
    // folds nothing, but it is a corner of the equator edges' lower triangles).
    int bottom = -1;
    for (size_t v = 0; v < m.vertexCount(); ++v)
        if (m.points[v][2] < -0.5) bottom = int(v);
    P = before;
    P[bottom] = Vec3(0.1, 0, -1.0);
    CHECK(undo_folds(m, adj, P, before, 120.0) == 0);
    P[top] = Vec3(0, 0, 0.05);
    CHECK(undo_folds(m, adj, P, before, 120.0) == 2);
    CHECK(P == before);
    // another mesh's adjacency is a bug
    const Mesh c = cube();
    CHECK_THROWS_AS(undo_folds(c, Adjacency::build(c), P, before, 120.0), InternalError);
}
