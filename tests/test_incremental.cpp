// Tests of the shortcuts the fitting takes for speed: each must give exactly what the full computation
// gives (partial rings, cached marking, subset relaxation, one-fetch phi and gradient), or stay within a
// stated bound of it (first-order face samples in surface_error).
#include "fit_fixtures.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/hierarchy.h"
#include "vdb_isofit/project.h"
#include "vdb_isofit/refine.h"
#include "vdb_isofit/relax.h"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {
bool same_bits(const Vec3& a, const Vec3& b) { return std::memcmp(&a, &b, sizeof(Vec3)) == 0; }

/// A sphere of radius 10 with a bump (as in test_refine): marking finds work around the bump.
LevelField bumpy()
{
    return dense_field(
        [](const Vec3& p) { return std::min(p.length() - 10.0, (p - Vec3(0, 0, 11)).length() - 3.0); }, 16.0, 1.0,
        6.0);
}
} // namespace

TEST_CASE("Adjacency::build for listed vertices gives the full build's rings for them, empty for the rest",
          "[mesh]")
{
    const Mesh m = icosphere(3, 10.0);
    const Adjacency full = Adjacency::build(m);
    const std::vector<int> some = {5, 0, 17, 400, 17, 641};
    const Adjacency part = Adjacency::build(m, some);
    REQUIRE(part.offset.size() == full.offset.size());
    for (int v = 0; v < int(m.vertexCount()); ++v) {
        const bool listed = std::find(some.begin(), some.end(), v) != some.end();
        if (!listed) {
            CHECK(part.valence(v) == 0);
            continue;
        }
        REQUIRE(part.valence(v) == full.valence(v));
        for (int k = 0; k < full.valence(v); ++k) {
            CHECK(part.ring[part.offset[v] + k] == full.ring[full.offset[v] + k]);
            CHECK(part.ringFaces[part.offset[v] + k] == full.ringFaces[full.offset[v] + k]);
        }
    }
    CHECK_THROWS_AS(Adjacency::build(m, std::vector<int>{int(m.vertexCount())}), InternalError);
}

TEST_CASE("normals, relaxation and projection of a subset equal those of the full computation there",
          "[project][relax]")
{
    const LevelField f = sphere_field(10.0, 1.0);
    Mesh m = icosphere(3, 9.0);
    const Adjacency full = Adjacency::build(m);
    std::vector<int> subset;
    for (int v = 0; v < int(m.vertexCount()); v += 7) subset.push_back(v);
    const Adjacency part = Adjacency::build(m, subset);

    const std::vector<Vec3> nFull = vertex_normals(m, full, m.points);
    const std::vector<Vec3> nPart = vertex_normals(m, part, m.points, {}, nullptr, &subset);
    for (int v : subset) CHECK(same_bits(nFull[v], nPart[v]));

    std::vector<unsigned char> fixed(m.vertexCount(), 1);
    for (int v : subset) fixed[v] = 0;
    std::vector<Vec3> a = m.points, b = m.points;
    const RelaxStats ra = relax(m, full, a, {}, &fixed);
    const RelaxStats rb = relax(m, part, b, {}, &fixed);
    for (size_t v = 0; v < a.size(); ++v) CHECK(same_bits(a[v], b[v]));
    CHECK(ra.meanDisplacement == rb.meanDisplacement);
    CHECK(ra.maxDisplacement == rb.maxDisplacement);
    for (size_t v = 0; v < a.size(); ++v)
        if (fixed[v]) CHECK(same_bits(a[v], m.points[v]));

    std::vector<Vec3> pa = m.points, pb = m.points;
    const ProjectStats sa = project(m, full, f, pa, {}, &subset);
    const ProjectStats sb = project(m, part, f, pb, {}, &subset);
    CHECK(sa.projected == sb.projected);
    CHECK(sa.failed == 0);
    for (size_t v = 0; v < pa.size(); ++v) CHECK(same_bits(pa[v], pb[v]));
}

TEST_CASE("a marking with the cache of the previous one equals a fresh marking", "[refine]")
{
    const LevelField f = bumpy();
    Hierarchy h(icosphere(4, 10.0)); // fine enough that only the bump is marked
    RefineOptions ro;
    ro.epsilon = 0.05;
    MarkCache cache;
    RefineStats s0;
    std::vector<int> marked = mark_for_refinement(h.mesh(), f, ro, &s0, &cache);
    CHECK(cache.reused == 0);
    REQUIRE(!marked.empty());
    for (int round = 0; round < 3 && !marked.empty(); ++round) {
        refine(h, f, ro, &marked);
        // Move a few old vertices as a relaxation would: their triangles must be re-evaluated.
        for (int v = 0; v < 30; v += 3) h.points()[v] += Vec3(0.01, -0.02, 0.015);
        RefineStats withCache, fresh;
        marked = mark_for_refinement(h.mesh(), f, ro, &withCache, &cache);
        const std::vector<int> again = mark_for_refinement(h.mesh(), f, ro, &fresh);
        CHECK(marked == again);
        CHECK(withCache.maxSampleError == fresh.maxSampleError);
        CHECK(withCache.blockedByMinEdge == fresh.blockedByMinEdge);
        CHECK(cache.reused > 0);
        CHECK(cache.reused < h.mesh().triangleCount());
    }
    // Another epsilon (or field) is not served from the cache.
    RefineOptions other = ro;
    other.epsilon = 0.02;
    RefineStats s1, s2;
    const std::vector<int> a = mark_for_refinement(h.mesh(), f, other, &s1, &cache);
    CHECK(cache.reused == 0);
    CHECK(a == mark_for_refinement(h.mesh(), f, other, &s2));
}

TEST_CASE("phiAndGradient is bitwise phi and phiGradient, inside leaves and across their borders", "[field]")
{
    const LevelField f = sphere_field(10.0, 1.0);
    const LevelField::Sampler s(f), t(f);
    for (int i = 0; i < 400; ++i) {
        // Points around the sphere, many on leaf borders (index coordinates near multiples of 8).
        const double a = 0.137 * i, b = 0.071 * i;
        const Vec3 p(10.3 * std::cos(a) * std::sin(b), 10.3 * std::sin(a) * std::sin(b), 10.3 * std::cos(b));
        const Vec3 q = (i % 3 == 0) ? Vec3(7.5 + 0.01 * i, -0.5, 8.0 - 0.02 * i) : p;
        Vec3 g;
        const float v = s.phiAndGradient(q, g);
        CHECK(v == t.phi(q));
        CHECK(same_bits(g, t.phiGradient(q)));
        CHECK(v == openvdb::tools::BoxSampler::sample(f.phi->getConstAccessor(), f.phi->transform().worldToIndex(q)));
    }
}

TEST_CASE("surface_error with first-order samples near S^l stays within a small bound of the exact one",
          "[refine]")
{
    const LevelField f = bumpy();
    Hierarchy h(icosphere(3, 10.0));
    RefineOptions ro;
    ro.epsilon = 0.05;
    refine(h, f, ro);
    const SurfaceError exact = surface_error(h.mesh(), f, 0.05);
    const SurfaceError quick = surface_error(h.mesh(), f, 0.05, 0.05);
    CHECK(quick.samples == exact.samples);
    CHECK(exact.mean > 0.0);
    CHECK(std::abs(quick.mean - exact.mean) < 0.01 * exact.mean);
    CHECK(quick.max == Approx(exact.max).epsilon(0.01));
}
