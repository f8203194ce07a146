// Tests of tangential relaxation (paper 4.2): evens out the vertex distribution, moves tangentially only,
// keeps the mesh valid, thread-count independent.
#include "fit_fixtures.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/hierarchy.h"
#include "vdb_isofit/relax.h"

#include <catch2/catch.hpp>
#include <tbb/global_control.h>

#include <random>
#include <utility>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {
/// Coefficient of variation of the edge lengths.
double edge_spread(const Mesh& m)
{
    double s = 0, s2 = 0;
    size_t n = 0;
    for (const Tri& t : m.triangles)
        for (int e = 0; e < 3; ++e) {
            const double l = (m.points[t[e]] - m.points[t[(e + 1) % 3]]).length();
            s += l;
            s2 += l * l;
            ++n;
        }
    const double mean = s / n;
    return std::sqrt(std::max(0.0, s2 / n - mean * mean)) / mean;
}

/// Slide every vertex of a sphere mesh tangentially by a random amount (stays on the sphere).
Mesh jittered_sphere(int subdiv, double r, double amount, unsigned seed)
{
    Mesh m = icosphere(subdiv, r);
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> u(-amount, amount);
    for (Vec3& p : m.points) {
        const Vec3 q = p + Vec3(u(rng), u(rng), u(rng));
        p = q.unitSafe() * r;
    }
    return m;
}
} // namespace

TEST_CASE("relaxation evens out the vertex distribution tangentially", "[relax]")
{
    const double r = 10.0;
    Mesh m = jittered_sphere(3, r, 0.35, 3);
    require_valid(m, "jittered sphere");
    const double spread0 = edge_spread(m);
    RelaxOptions opt;
    opt.iterations = 10;
    const RelaxStats st = relax(m, opt);
    require_valid(m, "after relax");
    const double spread1 = edge_spread(m);
    INFO("edge-length spread " << spread0 << " -> " << spread1);
    CHECK(spread1 < 0.6 * spread0);
    CHECK(st.iterations == 10);
    CHECK(st.maxDisplacement > 0.0);
    // Tangential moves: the radius changes only to second order (no Laplacian shrinking of ~h^2/R per step).
    double maxDr = 0.0, meanR = 0.0;
    for (const Vec3& p : m.points) {
        maxDr = std::max(maxDr, std::abs(p.length() - r));
        meanR += p.length();
    }
    meanR /= m.vertexCount();
    CHECK(maxDr < 0.1);
    CHECK(std::abs(meanR - r) < 0.05);
}

TEST_CASE("relaxation leaves a regular configuration nearly in place and respects fixed vertices", "[relax]")
{
    Mesh m = torus_mesh(48, 24, 10.0, 3.0);
    const Mesh before = m;
    const Adjacency adj = Adjacency::build(m);
    std::vector<unsigned char> fixed(m.vertexCount(), 0);
    for (size_t v = 0; v < fixed.size(); v += 2) fixed[v] = 1;
    relax(m, adj, m.points, {}, &fixed);
    double maxMoveFree = 0.0;
    for (size_t v = 0; v < fixed.size(); ++v) {
        if (fixed[v]) CHECK(m.points[v] == before.points[v]);
        else maxMoveFree = std::max(maxMoveFree, (m.points[v] - before.points[v]).length());
    }
    // The torus grid is not uniform in 3D (inner ring shorter), so vertices move a little, tangentially.
    CHECK(maxMoveFree < 0.3);
    require_valid(m, "relaxed torus");
}

namespace {
/// `m` relaxed with `opt` on 1 and on 2 threads: the two results.
std::pair<Mesh, Mesh> relaxed_on_1_and_2_threads(const Mesh& m, const RelaxOptions& opt)
{
    Mesh a = m, b = m;
    {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, 1);
        relax(a, opt);
    }
    {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, 2);
        relax(b, opt);
    }
    return {a, b};
}
} // namespace

TEST_CASE("relaxation is the same for 1 and 2 threads", "[relax]")
{
    RelaxOptions opt;
    opt.iterations = 3;
    const auto [a, b] = relaxed_on_1_and_2_threads(jittered_sphere(4, 10.0, 0.2, 11), opt);
    CHECK(a.points == b.points);
}

TEST_CASE("relaxation options are checked", "[relax]")
{
    Mesh m = icosphere(1, 1.0);
    RelaxOptions o;
    o.damping = 0.0;
    CHECK_THROWS_AS(relax(m, o), OptionError);
    o = {};
    o.iterations = 0;
    CHECK_THROWS_AS(relax(m, o), OptionError);
    o = {};
    o.shapeSteps = -1;
    CHECK_THROWS_AS(relax(m, o), OptionError);
}

namespace {
/// Smallest angle of triangle t, degrees.
double min_angle(const Mesh& m, const Tri& t)
{
    double best = 180.0;
    for (int k = 0; k < 3; ++k) {
        const Vec3 a = m.points[t[(k + 1) % 3]] - m.points[t[k]], b = m.points[t[(k + 2) % 3]] - m.points[t[k]];
        const double c = a.dot(b) / std::sqrt(a.lengthSqr() * b.lengthSqr());
        best = std::min(best, std::acos(std::max(-1.0, std::min(1.0, c))) * 180.0 / 3.14159265358979);
    }
    return best;
}

struct AngleSummary
{
    double greenMin = 180.0, greenMean = 0.0, allMin = 180.0, allMean = 0.0;
    size_t greens = 0, turned = 0;
};

/// A red-green refined sphere (the cap z > 0.4 r split twice, green closure around it), relaxed `rounds`
/// times with `opt` and put back on the sphere after each round (the projection's role in the fit).
AngleSummary relaxed_red_green_sphere(const RelaxOptions& opt, int rounds)
{
    const double r = 10.0;
    Hierarchy h(icosphere(2, r));
    for (int pass = 0; pass < 2; ++pass) {
        std::vector<int> cap;
        const Mesh& m = h.mesh();
        for (size_t t = 0; t < m.triangles.size(); ++t) {
            const Vec3 c = (m.points[m.triangles[t][0]] + m.points[m.triangles[t][1]] + m.points[m.triangles[t][2]]) / 3.0;
            if (c.z() > 0.4 * r) cap.push_back(int(t));
        }
        h.split(cap);
        for (Vec3& p : h.points()) p = p.unitSafe() * r;
    }
    const Mesh& m = h.mesh();
    const Adjacency adj = Adjacency::build(m);
    for (int k = 0; k < rounds; ++k) {
        relax(m, adj, h.points(), opt);
        for (Vec3& p : h.points()) p = p.unitSafe() * r;
    }
    AngleSummary s;
    for (size_t t = 0; t < m.triangles.size(); ++t) {
        const Tri& c = m.triangles[t];
        const double a = min_angle(m, c);
        const Vec3 n = (m.points[c[1]] - m.points[c[0]]).cross(m.points[c[2]] - m.points[c[0]]);
        s.turned += n.dot(m.points[c[0]] + m.points[c[1]] + m.points[c[2]]) <= 0.0;
        s.allMin = std::min(s.allMin, a);
        s.allMean += a;
        if (h.isGreen(int(t))) {
            ++s.greens;
            s.greenMin = std::min(s.greenMin, a);
            s.greenMean += a;
        }
    }
    s.allMean /= double(m.triangles.size());
    s.greenMean /= double(std::max<size_t>(1, s.greens));
    return s;
}
} // namespace

TEST_CASE("shape steps even out a red-green mesh's closure triangles", "[relax]")
{
    // A bisected equilateral triangle is 30-60-90: the uniform Laplacian keeps the green closure near 30
    // degrees; the mean-ratio steps even them out. Measured: 134 greens, smallest angle 32.2 -> 36.8 degrees,
    // mean 39.0 -> 41.0; all triangles' mean 55.2 -> 56.5.
    RelaxOptions eq6, shape;
    shape.shapeSteps = 3;
    const AngleSummary a = relaxed_red_green_sphere(eq6, 6), b = relaxed_red_green_sphere(shape, 6);
    INFO("greens " << a.greens << ": smallest angle " << a.greenMin << " -> " << b.greenMin << ", mean " << a.greenMean
                   << " -> " << b.greenMean << "; all: smallest " << a.allMin << " -> " << b.allMin << ", mean "
                   << a.allMean << " -> " << b.allMean);
    REQUIRE(a.greens > 20);
    CHECK(a.greens == b.greens);
    CHECK(a.turned == 0);
    CHECK(b.turned == 0);
    CHECK(b.greenMin > a.greenMin + 3.0);
    CHECK(b.greenMean > a.greenMean + 1.5);
    CHECK(b.allMin > a.allMin);
    CHECK(b.allMean > a.allMean);
}

TEST_CASE("shape steps are the same for 1 and 2 threads and respect fixed vertices", "[relax]")
{
    RelaxOptions opt;
    opt.shapeSteps = 3;
    const auto [a, b] = relaxed_on_1_and_2_threads(jittered_sphere(4, 10.0, 0.3, 5), opt);
    CHECK(a.points == b.points);
    CHECK(a.points != jittered_sphere(4, 10.0, 0.3, 5).points);
    Mesh m = jittered_sphere(3, 10.0, 0.3, 6);
    const Mesh before = m;
    const Adjacency adj = Adjacency::build(m);
    std::vector<unsigned char> fixed(m.vertexCount(), 0);
    for (size_t v = 0; v < fixed.size(); v += 3) fixed[v] = 1;
    const RelaxStats st = relax(m, adj, m.points, opt, &fixed);
    CHECK(st.iterations == 4);
    CHECK(st.maxDisplacement > 0.0);
    for (size_t v = 0; v < fixed.size(); v += 3) CHECK(m.points[v] == before.points[v]);
    require_valid(m, "after shape steps");
}

TEST_CASE("shape steps leave crease vertices where they are when shapeMaxTurnDegrees says so", "[relax]")
{
    // A sphere flattened to a disc (z x 0.05): the vertices on its rim (z = 0) have star triangles facing
    // up and down, ~90 degrees from their normal. With a 45-degree limit the shape steps do not move them, so
    // they end where eq. 6 alone puts them; elsewhere the shape steps move the vertices.
    Mesh disc = icosphere(2, 10.0);
    for (Vec3& p : disc.points) p = Vec3(p.x(), p.y(), 0.05 * p.z());
    RelaxOptions eq6, limited;
    limited.shapeSteps = 3;
    limited.shapeMaxTurnDegrees = 45.0;
    RelaxOptions unlimited = limited;
    unlimited.shapeMaxTurnDegrees = 180.0;
    Mesh a = disc, b = disc, c = disc;
    relax(a, eq6);
    relax(b, limited);
    relax(c, unlimited);
    size_t rim = 0, movedInside = 0, rimMovedUnlimited = 0;
    for (size_t v = 0; v < disc.points.size(); ++v) {
        if (std::abs(disc.points[v].z()) < 1e-12) {
            ++rim;
            CHECK(a.points[v] == b.points[v]);
            rimMovedUnlimited += a.points[v] != c.points[v];
        } else {
            movedInside += a.points[v] != b.points[v];
        }
    }
    INFO(rim << " rim vertices (" << rimMovedUnlimited << " moved without the limit), " << movedInside
              << " others moved by the shape steps");
    CHECK(rim >= 10);
    CHECK(movedInside > 0);
    CHECK(rimMovedUnlimited > 0);
    RelaxOptions bad;
    bad.shapeMaxTurnDegrees = 0.0;
    CHECK_THROWS_AS(relax(a, bad), OptionError);
}
