// Tests of tangential relaxation (paper 4.2): evens out the vertex distribution, moves tangentially only,
// keeps the mesh valid, thread-count independent.
#include "fit_fixtures.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/relax.h"

#include <catch2/catch.hpp>
#include <tbb/global_control.h>

#include <random>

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

TEST_CASE("relaxation is the same for 1 and 2 threads", "[relax]")
{
    Mesh a = jittered_sphere(4, 10.0, 0.2, 11), b = a;
    RelaxOptions opt;
    opt.iterations = 3;
    {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, 1);
        relax(a, opt);
    }
    {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, 2);
        relax(b, opt);
    }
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
}
