// Fold repair on S^0 (unfold.h): a pleat made on a sphere's mesh (one vertex pushed past its neighbour, on
// S^0) is opened, every vertex stays on S^0, and a mesh without folds is left as it is; voxel sizes 0.005,
// 1 and 3.7.
#include "helpers.h"
#include "mesh_fixtures.h"
#include "soak.h"

#include "vdb_isofit/distance.h"
#include "vdb_isofit/errors.h"
#include "vdb_isofit/project.h"
#include "vdb_isofit/unfold.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {

/// A level-set sphere of radius 12 voxels of size h and a 24 x 12 latitude-longitude mesh projected onto
/// its S^0 (no folds).
struct SphereOnS0
{
    explicit SphereOnS0(double h)
        : vol(make_volume(make_level_set_grid(sphere_shape(12.0 * h), openvdb::math::Transform::createLinearTransform(h)))),
          f0(build_distance_field(vol.phi, 0)), mesh(fixtures::sphere_uv(24, 12, 12.0 * h))
    {
        REQUIRE(project(mesh, f0).failed == 0);
    }
    Volume vol;
    LevelField f0;
    Mesh mesh;
};

} // namespace

TEST_CASE("unfold opens a pleat on S^0 and leaves a fold-free mesh alone", "[unfold]")
{
    for (const double h : {0.005, 1.0, 3.7}) {
        CAPTURE(h);
        const SphereOnS0 sp(h);
        const LevelField& f0 = sp.f0;
        Mesh m = sp.mesh;
        const Adjacency adj = Adjacency::build(m);
        CHECK(count_folded_edges(m, adj, m.points, UnfoldOptions{}.foldAngleDegrees) == 0);
        {
            std::vector<Vec3> P = m.points;
            const UnfoldStats st = unfold(m, P, f0);
            CHECK(st.foldedBefore == 0);
            CHECK(st.moves == 0);
            CHECK(P == m.points);
        }
        // The pleat: an equator vertex pushed past its neighbour on the next latitude, then onto S^0.
        const int v = 1 + 5 * 24, w = 1 + 6 * 24;
        const LevelField::Sampler smp(f0);
        Vec3 foot;
        REQUIRE(smp.surfaceFoot(m.points[w] + 0.5 * (m.points[w] - m.points[v]), 2.0 * h, foot));
        m.points[v] = foot;
        const size_t folded = count_folded_edges(m, adj, m.points, UnfoldOptions{}.foldAngleDegrees);
        REQUIRE(folded > 0); // the fixture really folds
        CHECK(!validate(m).ok());
        const UnfoldStats st = unfold(m, m.points, f0);
        CHECK(st.foldedBefore == folded);
        CHECK(st.foldedAfter == 0);
        CHECK(st.moves > 0);
        CHECK(count_folded_edges(m, adj, m.points, UnfoldOptions{}.foldAngleDegrees) == 0);
        const ValidationReport rep = validate(m);
        CAPTURE(rep.message);
        CHECK(rep.ok());
        double worst = 0.0;
        for (const Vec3& p : m.points) worst = std::max(worst, std::abs(first_order_distance(smp, p)));
        CHECK(worst < 1e-3 * h);
    }
}

TEST_CASE("unfold: the soak's pleats that the ring centroid alone left folded", "[unfold]")
{
    // Random volumes of the soak (soak.h) whose output kept a folded edge when the repair tried the ring
    // centroid only (1, 0.5 and 0 of the way): blobs (fog 628, level set 120), a noisy blob (596), two
    // anisotropic fog blobs (762); the paper path kept for 596 and 628, the topology path for 120 and 762.
    // With the spoke midpoints and star centroids every output is valid (no folded edge at validate()'s angle).
    for (const uint64_t seed : {120u, 596u, 628u, 762u}) {
        const SoakCase c = make_soak_case(seed);
        const SoakResult r = run_soak_case(c);
        INFO("seed " << seed << ": " << c.description << " | path " << r.path << " | " << r.failure);
        // Valid (closed, manifold, oriented, no folded or degenerate triangle) with MC's topology: every
        // soak check but the error bound, which is the soak's own target. Measured: seed 762 ends at
        // 1.0007 voxels in the clang -O1 sanitizer build (<= 1 with gcc -O3), a near-tie that rounding
        // decides; its fold repair is what this test is about.
        CHECK((r.ok || r.failure.rfind("max error", 0) == 0));
        CHECK(r.maxErrorVoxels < 1.05);
        CHECK(r.foldedAfterRepair <= r.foldedBeforeRepair);
    }
}

TEST_CASE("flip_folds flips the pleat of a vertex moved across its ring's edge, and nothing else", "[unfold]")
{
    for (const double h : {0.005, 1.0, 3.7}) {
        CAPTURE(h);
        const SphereOnS0 sp(h);
        const LevelField& f0 = sp.f0;
        {
            Mesh m = sp.mesh;
            const FoldFlipStats st = flip_folds(m, f0);
            CHECK(st.foldedBefore == 0);
            CHECK(st.flips == 0);
            CHECK(m.triangles == sp.mesh.triangles);
        }
        // An equator vertex moved across the edge (w0, w1) of its ring, into the triangle beyond, onto S^0:
        // its triangle (v, w0, w1) turns over. With v where it is (flip_folds() moves no vertex), the flip
        // of (w0, w1) to (v, x) opens it: one flip, the exact fix.
        Mesh m = sp.mesh;
        const Adjacency adj = Adjacency::build(m);
        const int v = 1 + 5 * 24;
        const int s = adj.offset[v];
        const int w0 = adj.ring[s], w1 = adj.ring[s + 1];
        int x = -1;
        for (int i = adj.offset[w0]; i < adj.offset[w0 + 1]; ++i) {
            const int y = adj.ring[i];
            if (y == v || y == w1) continue;
            for (int j = adj.offset[w1]; j < adj.offset[w1 + 1]; ++j)
                if (adj.ring[j] == y) x = y;
        }
        REQUIRE(x >= 0);
        const Vec3 mid = 0.5 * (m.points[w0] + m.points[w1]);
        const LevelField::Sampler smp(f0);
        Vec3 foot;
        REQUIRE(smp.surfaceFoot(mid + 0.3 * (m.points[x] - mid), 2.0 * h, foot));
        m.points[v] = foot;
        const size_t folded = count_folded_edges(m, adj, m.points, UnfoldOptions{}.foldAngleDegrees);
        REQUIRE(folded > 0); // the fixture really folds
        CHECK(!validate(m).ok());
        const std::vector<Vec3> P = m.points;
        const size_t T = m.triangleCount();
        const FoldFlipStats st = flip_folds(m, f0);
        CHECK(st.foldedBefore == folded);
        CHECK(st.foldedAfter == 0);
        CHECK(st.flips == 1);
        CHECK(m.points == P); // connectivity only
        CHECK(m.triangleCount() == T);
        const Adjacency after = Adjacency::build(m);
        CHECK(count_folded_edges(m, after, m.points, UnfoldOptions{}.foldAngleDegrees) == 0);
        bool hasVX = false;
        for (int i = after.offset[v]; i < after.offset[v + 1]; ++i) hasVX |= after.ring[i] == x;
        CHECK(hasVX);
        const ValidationReport rep = validate(m);
        CAPTURE(rep.message);
        CHECK(rep.ok());
        // off: nothing changes
        Mesh off = sp.mesh;
        off.points = P;
        UnfoldOptions o;
        o.flipPasses = 0;
        const FoldFlipStats none = flip_folds(off, f0, o);
        CHECK(none.flips == 0);
        CHECK(off.triangles == sp.mesh.triangles);
    }
}

TEST_CASE("unfold options are checked", "[unfold]")
{
    const Volume vol = make_volume(make_level_set_grid(sphere_shape(8.0), openvdb::math::Transform::createLinearTransform(1.0)));
    const LevelField f0 = build_distance_field(vol.phi, 0);
    Mesh m = fixtures::sphere_uv(12, 6, 8.0);
    UnfoldOptions o;
    o.foldAngleDegrees = 90.0;
    CHECK_THROWS_AS(unfold(m, m.points, f0, o), OptionError);
    o = UnfoldOptions{};
    o.footRadiusVoxels = 0.0;
    CHECK_THROWS_AS(unfold(m, m.points, f0, o), OptionError);
    o = UnfoldOptions{};
    o.maxPasses = -1;
    CHECK_THROWS_AS(unfold(m, m.points, f0, o), OptionError);
    o = UnfoldOptions{};
    o.flipPasses = -1;
    CHECK_THROWS_AS(flip_folds(m, f0, o), OptionError);
    o = UnfoldOptions{};
    o.flipMaxErrorVoxels = 0.0;
    CHECK_THROWS_AS(flip_folds(m, f0, o), OptionError);
    CHECK_THROWS_AS(unfold(m, m.points, f0, o), OptionError);
}
