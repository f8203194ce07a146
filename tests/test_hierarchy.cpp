// Tests of the red-green refinement hierarchy: exact combinatorics of uniform steps, and after every
// adaptive step a closed, manifold, oriented, balanced, crack-free leaf mesh that traces back to the base.
#include "mesh_fixtures.h"
#include "vdb_isofit/errors.h"
#include "vdb_isofit/hierarchy.h"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cstdint>
#include <map>
#include <set>

using namespace vdb_isofit;
using namespace vdb_isofit::fixtures;

namespace {

// Deterministic generator independent of the standard library's distributions.
struct Lcg
{
    uint64_t s;
    explicit Lcg(uint64_t seed) : s(seed) {}
    uint32_t next()
    {
        s = s * 6364136223846793005ull + 1442695040888963407ull;
        return static_cast<uint32_t>(s >> 33);
    }
};

// Barycentric coordinates of p in triangle (a, b, c) (p assumed in its plane) and distance to the plane.
Vec3 barycentric(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c, double& planeDist)
{
    const Vec3 n = (b - a).cross(c - a);
    const double area2 = n.length();
    planeDist = std::abs((p - a).dot(n)) / area2;
    const double u = (c - b).cross(p - b).dot(n) / (area2 * area2);
    const double v = (a - c).cross(p - c).dot(n) / (area2 * area2);
    return Vec3(u, v, 1 - u - v);
}

// Every invariant of the leaf mesh that holds after any split (positions not moved since the base).
void check_invariants(const Hierarchy& h, int expectEuler, bool unmoved)
{
    const Mesh& m = h.mesh();
    REQUIRE_NOTHROW(require_valid(m, "hierarchy test"));
    REQUIRE(m.vertexLevel.size() == m.points.size());
    CHECK(mesh_topology(m).euler == expectEuler);
    // Leaf edges: balanced levels and no midpoint on any leaf edge (no hanging vertex).
    std::map<std::pair<int, int>, int> firstTri;
    size_t hangingCount = 0, unbalanced = 0;
    for (int t = 0; t < static_cast<int>(m.triangleCount()); ++t) {
        const Tri& tri = m.triangles[t];
        for (int i = 0; i < 3; ++i) {
            const int a = tri[i], b = tri[(i + 1) % 3];
            if (h.midpoint(a, b) >= 0) ++hangingCount;
            const auto key = std::make_pair(std::min(a, b), std::max(a, b));
            auto it = firstTri.find(key);
            if (it == firstTri.end()) {
                firstTri.emplace(key, t);
            } else if (std::abs(h.level(it->second) - h.level(t)) > 1) {
                ++unbalanced;
            }
        }
        // Vertex creation levels: a red leaf at level l has vertices created at levels <= l, one of them
        // at l when l > 0; a green triangle may also use its finer neighbours' midpoints (level l+1).
        int maxv = 0;
        for (int v : tri) maxv = std::max(maxv, m.vertexLevel[v]);
        if (h.isGreen(t)) {
            CHECK(maxv == h.level(t) + 1);
        } else {
            CHECK(maxv == h.level(t));
        }
        CHECK(h.level(t) <= h.maxLevel());
    }
    CHECK(hangingCount == 0);
    CHECK(unbalanced == 0);
    if (!unmoved) return;
    // Trace back: every leaf triangle lies inside its base triangle; the area is unchanged.
    const Mesh& base = h.baseMesh();
    for (int t = 0; t < static_cast<int>(m.triangleCount()); ++t) {
        const Tri& bt = base.triangles[h.baseTriangle(t)];
        for (int v : m.triangles[t]) {
            double dist = 0;
            const Vec3 w = barycentric(m.points[v], base.points[bt[0]], base.points[bt[1]], base.points[bt[2]], dist);
            CHECK(dist < 1e-9);
            CHECK(std::min({w[0], w[1], w[2]}) > -1e-9);
        }
    }
    CHECK(surface_area(m) == Approx(surface_area(base)).epsilon(1e-9));
    CHECK(enclosed_volume(m) == Approx(enclosed_volume(base)).epsilon(1e-9));
}

int euler_of(const Mesh& m) { return mesh_topology(m).euler; }

} // namespace

TEST_CASE("hierarchy starts as the base mesh", "[hierarchy]")
{
    const Mesh base = torus(10, 6);
    Hierarchy h(base);
    CHECK(h.mesh().triangles == base.triangles);
    CHECK(h.mesh().points == base.points);
    CHECK(h.maxLevel() == 0);
    CHECK(h.redTriangleCount() == base.triangleCount());
    for (int t = 0; t < static_cast<int>(base.triangleCount()); ++t) {
        CHECK(h.baseTriangle(t) == t);
        CHECK(h.level(t) == 0);
        CHECK_FALSE(h.isGreen(t));
    }
    CHECK(h.midpoint(0, 1) == -1);
    check_invariants(h, 0, true);
}

TEST_CASE("hierarchy rejects an invalid base mesh", "[hierarchy]")
{
    Mesh m = octahedron();
    m.triangles.pop_back();
    CHECK_THROWS_AS(Hierarchy(m), InputError);
    Mesh f = octahedron();
    std::swap(f.triangles[0][0], f.triangles[0][1]);
    CHECK_THROWS_AS(Hierarchy(f), InputError);
}

TEST_CASE("uniform red steps have exact combinatorics", "[hierarchy]")
{
    for (const Mesh& base : {octahedron(), torus(9, 5), tetrahedron(), cube()}) {
        Hierarchy h(base);
        const int euler = euler_of(base);
        for (int step = 1; step <= 3; ++step) {
            const size_t V = h.mesh().vertexCount(), E = edge_count(h.mesh()), F = h.mesh().triangleCount();
            const SplitStats s = h.splitAll();
            CHECK(h.mesh().triangleCount() == 4 * F);
            CHECK(h.mesh().vertexCount() == V + E);
            CHECK(s.redSplits == F);
            CHECK(s.forcedByBalance == 0);
            CHECK(s.newVertices == E);
            CHECK(s.greenTriangles == 0);
            CHECK(h.newVertices().size() == E);
            CHECK(h.maxLevel() == step);
            for (int t = 0; t < static_cast<int>(h.mesh().triangleCount()); ++t) {
                CHECK(h.level(t) == step);
                CHECK_FALSE(h.isGreen(t));
            }
            check_invariants(h, euler, true);
        }
        CHECK(h.mesh().triangleCount() == 64 * base.triangleCount());
    }
}

TEST_CASE("new vertices sit at midpoints of the current positions", "[hierarchy]")
{
    Hierarchy h(octahedron());
    h.points()[4] = Vec3(0, 0, 3); // the fitting stages move vertices between splits
    REQUIRE(&h.points() == &h.mesh().points);
    h.splitAll();
    const int m = h.midpoint(0, 4);
    REQUIRE(m >= 6);
    CHECK(h.midpoint(4, 0) == m);
    CHECK(h.mesh().points[m] == Vec3(0.5, 0, 1.5));
    CHECK(h.mesh().vertexLevel[m] == 1);
    CHECK(h.mesh().vertexLevel[0] == 0);
    const std::vector<int>& nv = h.newVertices();
    CHECK(std::find(nv.begin(), nv.end(), m) != nv.end());
    // Vertices are append-only: old indices keep their positions.
    CHECK(h.mesh().points[4] == Vec3(0, 0, 3));
    check_invariants(h, 2, false);
}

TEST_CASE("one split gives green closure on its neighbours", "[hierarchy]")
{
    Hierarchy h(octahedron());
    const SplitStats s = h.split({0});
    CHECK(s.requested == 1);
    CHECK(s.redSplits == 1);
    CHECK(s.newVertices == 3);
    CHECK(s.forcedByBalance == 0);
    // Triangle 0 shares an edge with three others; each gets one hanging midpoint: 2 greens each.
    CHECK(s.greenTriangles == 6);
    CHECK(h.mesh().triangleCount() == 4 + 6 + 4);
    CHECK(h.mesh().vertexCount() == 9);
    size_t green = 0;
    for (int t = 0; t < static_cast<int>(h.mesh().triangleCount()); ++t) {
        if (h.isGreen(t)) {
            ++green;
            CHECK(h.level(t) == 0);
        }
    }
    CHECK(green == 6);
    check_invariants(h, 2, true);
}

TEST_CASE("splitting a green triangle splits its red parent", "[hierarchy]")
{
    Hierarchy h(octahedron());
    h.split({0});
    int g = -1;
    for (int t = 0; t < static_cast<int>(h.mesh().triangleCount()); ++t)
        if (h.isGreen(t)) {
            g = t;
            break;
        }
    REQUIRE(g >= 0);
    const int base = h.baseTriangle(g);
    const SplitStats s = h.split({g});
    CHECK(s.redSplits == 1);
    CHECK(s.forcedByBalance == 0);
    // The base triangle of the green one is now split red: its area is covered by level-1 red leaves
    // and the green closure that remains belongs to other leaves.
    for (int t = 0; t < static_cast<int>(h.mesh().triangleCount()); ++t)
        if (h.baseTriangle(t) == base) {
            CHECK(h.level(t) == 1);
            CHECK_FALSE(h.isGreen(t));
        }
    check_invariants(h, 2, true);
}

TEST_CASE("two hanging midpoints close with three green triangles, three with a red split", "[hierarchy]")
{
    // On the octahedron, triangle 0 = (0,2,4) has neighbours 1 (edge 2-4), 3 (edge 4-0) and 4 (edge 0-2).
    // Triangle 1 = (2,1,4) shares (2,4) with 0 and (1,4) with 2. Split 0 and 2: triangle 1 gets two
    // hanging midpoints; triangle 3 = (3,0,4) shares (4,0) with 0 and (3,4) with 2: also two.
    Hierarchy h(octahedron());
    const SplitStats s = h.split({0, 2});
    CHECK(s.redSplits == 2);
    CHECK(s.closureSplits == 0);
    CHECK(s.greenTriangles == 3 + 3 + 2 + 2); // triangles 1 and 3: two midpoints; 4 and 6: one
    check_invariants(h, 2, true);
    // Triangle 1 = (2,1,4) has neighbours 0 (edge 4-2), 2 (edge 1-4) and 5 (edge 2-1): splitting all three
    // leaves it with three hanging midpoints, which is closed by a red split instead of green.
    Hierarchy k(octahedron());
    const SplitStats s2 = k.split({0, 2, 5});
    CHECK(s2.closureSplits == 1); // triangle 1 is split red instead of a 1-to-4 green closure
    CHECK(s2.redSplits == 4);
    check_invariants(k, 2, true);
}

TEST_CASE("balance forces coarser neighbours to split first", "[hierarchy]")
{
    Hierarchy h(octahedron());
    // Refine repeatedly at the leaf containing vertex 4's corner of base triangle 0.
    size_t forced = 0;
    for (int round = 0; round < 6; ++round) {
        int pick = -1;
        for (int t = 0; t < static_cast<int>(h.mesh().triangleCount()); ++t) {
            const Tri& tri = h.mesh().triangles[t];
            if (h.baseTriangle(t) == 0 && std::find(tri.begin(), tri.end(), 4) != tri.end() &&
                (pick < 0 || h.level(t) > h.level(pick)))
                pick = t;
        }
        REQUIRE(pick >= 0);
        const int before = h.level(pick);
        const SplitStats s = h.split({pick});
        forced += s.forcedByBalance;
        CHECK(h.maxLevel() == before + 1);
        check_invariants(h, 2, true);
    }
    CHECK(h.maxLevel() == 6);
    CHECK(forced > 0);
}

TEST_CASE("random adaptive refinement keeps every invariant", "[hierarchy]")
{
    struct Case
    {
        const char* name;
        Mesh mesh;
    };
    for (const Case& c : {Case{"octahedron", octahedron()}, Case{"torus", torus(10, 6)},
                          Case{"sphere", sphere_uv(12, 6)}}) {
        INFO(c.name);
        Hierarchy h(c.mesh);
        const int euler = euler_of(c.mesh);
        Lcg rng(12345);
        size_t greens = 0, closures = 0, forced = 0;
        for (int round = 0; round < 12 && h.mesh().triangleCount() < 20000; ++round) {
            std::vector<int> pick;
            const int n = static_cast<int>(h.mesh().triangleCount());
            // A few sparse picks per round, plus some greens on purpose.
            for (int t = 0; t < n; ++t)
                if (rng.next() % 100 < (round % 3 == 0 ? 20u : 4u)) pick.push_back(t);
            const size_t verticesBefore = h.mesh().vertexCount();
            const SplitStats s = h.split(pick);
            CHECK(s.requested == pick.size());
            CHECK(h.mesh().vertexCount() == verticesBefore + s.newVertices);
            CHECK(h.newVertices().size() == s.newVertices);
            for (int v : h.newVertices()) CHECK(v >= static_cast<int>(verticesBefore));
            greens += s.greenTriangles;
            closures += s.closureSplits;
            forced += s.forcedByBalance;
            check_invariants(h, euler, true);
        }
        CHECK(greens > 0);
        CHECK(forced > 0);
        CHECK(h.maxLevel() >= 3);
        (void)closures;
    }
}

TEST_CASE("refinement is deterministic whatever the request order", "[hierarchy]")
{
    auto run = [](bool reverse) {
        Hierarchy h(torus(12, 7));
        Lcg rng(777);
        for (int round = 0; round < 6; ++round) {
            std::vector<int> pick;
            for (int t = 0; t < static_cast<int>(h.mesh().triangleCount()); ++t)
                if (rng.next() % 10 == 0) pick.push_back(t);
            std::vector<int> req = pick;
            if (reverse) std::reverse(req.begin(), req.end());
            req.insert(req.end(), pick.begin(), pick.begin() + pick.size() / 2); // duplicates too
            h.split(req);
        }
        return h.mesh();
    };
    const Mesh a = run(false), b = run(true);
    CHECK(a.triangles == b.triangles);
    CHECK(a.points == b.points);
    CHECK(a.vertexLevel == b.vertexLevel);
    CHECK(a.triangleCount() > 4 * 12 * 7 * 2);
}

TEST_CASE("splitAll after adaptive steps splits every red leaf once", "[hierarchy]")
{
    Hierarchy h(torus(8, 5));
    h.split({0, 1, 2, 30});
    h.split({0, 5, 6});
    const size_t redLeaves = [&] {
        size_t n = 0; // red leaves rendered as themselves (green-closed ones come on top)
        for (int t = 0; t < static_cast<int>(h.mesh().triangleCount()); ++t)
            if (!h.isGreen(t)) ++n;
        return n;
    }();
    const size_t before = h.redTriangleCount();
    const SplitStats s = h.splitAll();
    CHECK(s.redSplits >= redLeaves);
    CHECK(h.redTriangleCount() == before + 4 * s.redSplits);
    check_invariants(h, 0, true);
}
