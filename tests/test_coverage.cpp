// The coverage stage (coverage.h): phi^0's crossings, the guard against edits that uncover them, the
// measurement of what a mesh leaves uncovered, and the guarded improvement and fit on narrow gaps, the
// case that made it (issue 8: the MRI brain's sulci bridged by the base improvement and the relaxation).
#include "helpers.h"
#include "fit_fixtures.h"

#include "vdb_isofit/base_mesh.h"
#include "vdb_isofit/bvh.h"
#include "vdb_isofit/coverage.h"
#include "vdb_isofit/decimate.h"
#include "vdb_isofit/fit.h"
#include "vdb_isofit/improve.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>
#include <openvdb/tools/Interpolation.h>

#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <random>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {

/// The sign-changing voxel edges of phi over its active bounding box (plus one voxel), by brute force
/// through an accessor: the reference count for surface_crossings().
size_t brute_force_crossings(const openvdb::FloatGrid& phi)
{
    openvdb::CoordBBox box = phi.evalActiveVoxelBoundingBox();
    box.expand(2);
    auto acc = phi.getConstAccessor();
    size_t n = 0;
    for (auto it = box.begin(); it; ++it) {
        const openvdb::Coord c = *it;
        const bool a = acc.getValue(c) < 0.0f;
        for (int axis = 0; axis < 3; ++axis) {
            openvdb::Coord d = c;
            d[axis] += 1;
            if (!box.isInside(d)) continue;
            n += (acc.getValue(d) < 0.0f) != a;
        }
    }
    return n;
}

} // namespace

TEST_CASE("surface_crossings lists every sign change on a voxel edge and each lies on S^0", "[coverage]")
{
    for (const double h : {0.005, 1.0, 3.7}) {
        INFO("voxel size " << h);
        for (const bool fog : {false, true}) {
            INFO((fog ? "fog" : "level set"));
            const TestShape shape = torus_shape(12 * h, 4 * h);
            const Volume vol = fog ? make_volume(make_fog_grid(shape, h), VolumeOptions{"", 500.0})
                                   : make_volume(make_level_set_grid(shape, h));
            std::vector<Vec3> outward;
            const std::vector<Vec3> x = surface_crossings(*vol.phi, &outward);
            REQUIRE(outward.size() == x.size());
            // exact combinatorics: the brute-force count over the whole box (fog grids have tiles inside)
            CHECK(x.size() == brute_force_crossings(*vol.phi));
            auto acc = vol.phi->getConstAccessor();
            double worstPhi = 0.0, worstDist = 0.0;
            size_t wrongSide = 0;
            for (size_t i = 0; i < x.size(); ++i) {
                const openvdb::Vec3d ijk = vol.phi->worldToIndex(x[i]);
                // an axis direction of unit length (the test grids are axis-aligned)
                int axis = 0;
                for (int d = 1; d < 3; ++d)
                    if (std::abs(outward[i][d]) > std::abs(outward[i][axis])) axis = d;
                CHECK(std::abs(outward[i][axis]) == Approx(1.0));
                const double frac = ijk[axis] - std::floor(ijk[axis]);
                worstPhi = std::max(worstPhi, std::abs(double(openvdb::tools::BoxSampler::sample(acc, ijk))));
                worstDist = std::max(worstDist, std::abs(shape.sdf(x[i])) / h);
                // stepping along the outward axis (along the crossing's own edge) leaves the material
                openvdb::Vec3d step(0.0);
                step[axis] = outward[i][axis] > 0 ? 1e-3 : -1e-3;
                // (a crossing exactly on a voxel, phi == 0 there, may have material on both sides)
                if (frac > 1e-3 && frac < 1.0 - 1e-3) wrongSide += openvdb::tools::BoxSampler::sample(acc, ijk + step) <= 0.0f;
            }
            // trilinear phi is linear on an edge: the crossing is its zero (to float rounding of phi)
            CHECK(worstPhi < 1e-4 * (fog ? 500.0 : h));
            CHECK(worstDist < 0.1); // S^0 of the voxelized torus is within a tenth of a voxel of the analytic one
            CHECK(wrongSide == 0);
        }
    }
}

TEST_CASE("CoverageGuard refuses a move that uncovers crossings its star covered and only such moves", "[coverage]")
{
    for (const double h : {0.005, 1.0, 3.7}) {
        INFO("voxel size " << h);
        // crossings on the plane z = 0 on a 0.5-voxel lattice, outward +z; a hexagonal star around the origin
        std::vector<Vec3> x;
        std::vector<Vec3> out;
        for (int i = -6; i <= 6; ++i)
            for (int j = -6; j <= 6; ++j) {
                x.emplace_back(0.5 * i * h, 0.5 * j * h, 0.0);
                out.emplace_back(0.0, 0.0, 1.0);
            }
        // and a pit: a crossing 3 voxels below the origin (the bottom of a narrow gap)
        x.emplace_back(0.0, 0.0, -3.0 * h);
        out.emplace_back(0.0, 0.0, 1.0);
        const CrossingIndex index(x, out, 2.0 * h);
        const CoverageGuard guard(index, 1.0 * h);
        std::vector<CoverageGuard::Corners> star(6), moved(6), lifted(6);
        const double r = 1.5 * h;
        auto ring = [&](int k) { return Vec3(r * std::cos(k * M_PI / 3), r * std::sin(k * M_PI / 3), 0.0); };
        for (int k = 0; k < 6; ++k) {
            star[k] = {Vec3(0, 0, -3.0 * h), ring(k), ring(k + 1)};     // down into the pit: covers it
            moved[k] = {Vec3(0, 0, -2.9 * h), ring(k), ring(k + 1)};    // a small move: still covers it
            lifted[k] = {Vec3(0, 0, 0), ring(k), ring(k + 1)};          // flat: the pit is 3 voxels away
        }
        CHECK(guard.keeps(star, moved, 0.1 * h));
        CHECK(!guard.keeps(star, lifted, 2.0 * h));
        // without a bound on the move the same answers (the shortcut only skips measuring)
        CHECK(guard.keeps(star, moved));
        CHECK(!guard.keeps(star, lifted));
        std::vector<int> failing;
        CHECK(!guard.keeps(star, lifted, 2.0 * h, &failing));
        REQUIRE(failing.size() == 1);
        CHECK(failing[0] == int(x.size()) - 1);
        // the reverse is a loss too: the plane's crossings above the apex are 1.3 voxels from the pit's star
        CHECK(!guard.keeps(lifted, star, 2.0 * h));
        // a crossing beyond two bounds is not the edit's to keep: the flat star, its centre moved sideways,
        // still misses the pit (3 voxels) and still covers the plane
        std::vector<CoverageGuard::Corners> shifted(6);
        for (int k = 0; k < 6; ++k) shifted[k] = {Vec3(0.3 * h, 0, 0), ring(k), ring(k + 1)};
        CHECK(guard.keeps(lifted, shifted, 0.3 * h));
        // a crossing facing the other way (the other wall of a gap) is not this star's to keep
        std::vector<Vec3> down(out);
        down.back() = Vec3(0.0, 0.0, -1.0);
        const CrossingIndex index2(x, down, 2.0 * h);
        const CoverageGuard guard2(index2, 1.0 * h);
        std::vector<CoverageGuard::Corners> flipped(6), flippedFlat(6);
        for (int k = 0; k < 6; ++k) {
            flipped[k] = {Vec3(0, 0, -3.0 * h), ring(k + 1), ring(k)};  // facing -z
            flippedFlat[k] = {Vec3(0, 0, 0), ring(k + 1), ring(k)};
        }
        CHECK(guard2.keeps(star, lifted, 2.0 * h));
        CHECK(!guard2.keeps(flipped, flippedFlat, 2.0 * h));
    }
}

TEST_CASE("TriangleBvh: nearest and anyWithin agree with brute force and with any thread count", "[coverage]")
{
    const Mesh m = icosphere(3, 10.0);
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> u(-14.0, 14.0);
    std::vector<Vec3> q(2000);
    for (Vec3& p : q) p = Vec3(u(rng), u(rng), u(rng));
    const TriangleBvh bvh(m);
    for (const Vec3& p : q) {
        double brute = 1e300;
        for (const Tri& t : m.triangles)
            brute = std::min(brute, (closest_on_triangle(p, m.points[t[0]], m.points[t[1]], m.points[t[2]]) - p).length());
        double d = -1.0;
        const int t = bvh.nearest(p, std::numeric_limits<double>::infinity(), d);
        REQUIRE(t >= 0);
        CHECK(d == Approx(brute).margin(1e-12));
        CHECK(bvh.distance(p) == Approx(brute).margin(1e-12));
        CHECK(bvh.anyWithin(p, brute * 1.001 + 1e-9));
        CHECK(!bvh.anyWithin(p, brute * 0.999 - 1e-9));
        double dd = 5.0;
        CHECK((bvh.nearest(p, 0.5 * brute, dd) == -1 || brute == 0.0));
    }
    // a mesh large enough for the parallel build: the same answers with one thread
    const Mesh big = icosphere(6, 10.0); // 81920 triangles
    std::vector<int> many, one;
    {
        const TriangleBvh b(big);
        for (const Vec3& p : q) {
            double d;
            many.push_back(b.nearest(p, std::numeric_limits<double>::infinity(), d));
        }
    }
    {
        tbb::global_control gc(tbb::global_control::max_allowed_parallelism, 1);
        const TriangleBvh b(big);
        for (const Vec3& p : q) {
            double d;
            one.push_back(b.nearest(p, std::numeric_limits<double>::infinity(), d));
        }
    }
    CHECK(many == one);
}

TEST_CASE("measure_coverage finds the crossings a mesh does not follow", "[coverage]")
{
    for (const double h : {0.005, 1.0, 3.7}) {
        INFO("voxel size " << h);
        // a sphere of radius 10 voxels with a bump: a second sphere of radius 3 centred 11 voxels out
        TestShape s;
        s.sdf = [=](const Vec3& p) {
            return std::min(p.length() - 10 * h, (p - Vec3(11 * h, 0, 0)).length() - 3 * h);
        };
        s.bounds = openvdb::BBoxd(Vec3(-10 * h), Vec3(14 * h, 10 * h, 10 * h));
        const auto phi = make_level_set_grid(s, h);
        const std::vector<Vec3> x = surface_crossings(*phi);
        // an icosphere of radius 10 voxels follows the sphere and misses the bump, by up to 4 voxels
        const Mesh ball = icosphere(5, 10 * h);
        const CoverageStats c = measure_coverage(ball, x, 1.0 * h, h);
        CHECK(c.crossings == x.size());
        CHECK(c.misses > 0);
        CHECK(c.maxMissVoxels == Approx(4.0).margin(0.2));
        // the marching-cubes mesh of the same field misses nothing: its vertices are the crossings
        // OpenVDB's marching cubes (dual vertices, not on the crossings) covers them within 0.28 voxel here
        const Mesh mc = extract_base_mesh(*phi);
        const CoverageStats c2 = measure_coverage(mc, x, 0.5 * h, h);
        CHECK(c2.misses == 0);
        CHECK(c2.maxMissVoxels == 0.0);
        CHECK(measure_coverage(mc, x, 0.1 * h, h).misses > 0);
    }
}

TEST_CASE("the guarded base improvement and fit keep most of the narrow gaps that unguarded they bridge", "[coverage][end_to_end]")
{
    for (const double h : {0.005, 1.0, 3.7}) {
        INFO("voxel size " << h);
        const TestShape shape = slotted_block(h, 0.8);
        const Volume vol = make_volume(make_fog_grid(shape, h), VolumeOptions{"", 500.0});
        const std::vector<Vec3> x = surface_crossings(*vol.phi);
        // The stage: marching cubes, decimation, improvement with and without the guard.
        Mesh base = extract_base_mesh(*vol.phi);
        DecimateOptions dopt;
        dopt.voxelSize = h;
        decimate(base, dopt);
        const CoverageStats cDec = measure_coverage(base, x, 0.5 * h, h);
        INFO("decimated: " << cDec.misses << " misses, max " << cDec.maxMissVoxels);
        Mesh off = base, on = base;
        ImproveOptions io;
        // The coverage guard alone: the orientation check (keepOrientation) also refuses many bridging edits,
        // whose triangles face against grad phi (measured with it, unguarded: max 1.1-2.0 voxels).
        io.keepOrientation = false;
        io.coverageBoundVoxels = 0.0;
        improve_base_mesh(off, *vol.phi, io);
        io.coverageBoundVoxels = 0.5;
        const ImproveStats is = improve_base_mesh(on, *vol.phi, io);
        REQUIRE_NOTHROW(require_valid(on, "guarded improvement"));
        const CoverageStats cOff = measure_coverage(off, x, 1.0 * h, h);
        const CoverageStats cOn = measure_coverage(on, x, 0.5 * h, h);
        INFO("unguarded: " << cOff.misses << " misses, max " << cOff.maxMissVoxels << "; guarded (0.5): " << cOn.misses
                           << " misses, max " << cOn.maxMissVoxels << ", " << is.rejectedCoverage << " edits refused");
        CHECK(cOff.maxMissVoxels > 1.5); // the case is real: unguarded, the gaps are bridged
        // Guarded, the crossings the decimated base covered within half a voxel stay covered; those the
        // decimation (the paper's step) already left farther may still drift (measured 0.94 -> 1.6-1.9
        // voxels; watching them too cost twice the time on the scans, see coverage.cpp), but not as far.
        const CoverageStats cOn1 = measure_coverage(on, x, 1.0 * h, h);
        INFO("guarded at 1 voxel: " << cOn1.misses << " misses");
        CHECK(cOn1.misses < cOff.misses);
        CHECK(cOn.maxMissVoxels < cOff.maxMissVoxels - 0.5); // measured 1.58-1.84 against 2.48-2.84
        CHECK(cOn.maxMissVoxels <= 2.0);
        CHECK(mesh_topology(on).euler == 2);

        // The whole single-level pipeline: guarded (default) and not.
        ExtractOptions eo;
        eo.path = FitPath::Paper;
        eo.pyramid.levels = 1;
        const FitResult guarded = extract(vol, eo);
        eo.improve.coverageBoundVoxels = 0.0;
        eo.fit.coverageBoundVoxels = 0.0;
        const FitResult orientOnly = extract(vol, eo);
        // the coverage guard alone: the orientation checks (ImproveOptions and FitOptions::keepOrientation)
        // also keep some of the gaps, whose bridging triangles face against grad phi
        eo.improve.keepOrientation = false;
        eo.fit.keepOrientation = false;
        const FitResult plain = extract(vol, eo);
        INFO("extract: unguarded max miss " << plain.stats.error.coverage.maxMissVoxels << " ("
                                             << plain.stats.error.coverage.misses << "), guarded "
                                             << guarded.stats.error.coverage.maxMissVoxels << " ("
                                             << guarded.stats.error.coverage.misses << "), orientation checks only "
                                             << orientOnly.stats.error.coverage.maxMissVoxels << " ("
                                             << orientOnly.stats.error.coverage.misses << ")");
        CHECK(orientOnly.stats.error.coverage.maxMissVoxels < plain.stats.error.coverage.maxMissVoxels);
        REQUIRE_NOTHROW(require_valid(guarded.mesh, "guarded extract"));
        // measured (h = 0.005, 1, 3.7): unguarded (and without the orientation checks) max 2.91-3.64 voxels,
        // 678-813 misses; guarded (the improvement and fit under the guard) 1.52-1.58, 61-109; the
        // orientation checks without the guard 1.55-1.98, 106-253
        CHECK(plain.stats.error.coverage.maxMissVoxels > 2.2);
        CHECK(guarded.stats.error.coverage.maxMissVoxels < plain.stats.error.coverage.maxMissVoxels - 0.5);
        CHECK(guarded.stats.error.coverage.maxMissVoxels <= 2.0);
        CHECK(guarded.stats.error.coverage.misses < plain.stats.error.coverage.misses);
        CHECK(guarded.stats.error.maxVoxels <= 1.0);
        CHECK(guarded.stats.components == 1);
        CHECK(guarded.stats.genus == 0);
        // the measurement agrees with an independent one: the farthest crossing from the output, brute force
        double worst = 0.0;
        for (const Vec3& c : x) {
            double d = 1e300;
            for (const Tri& t : guarded.mesh.triangles)
                d = std::min(d, (closest_on_triangle(c, guarded.mesh.points[t[0]], guarded.mesh.points[t[1]],
                                                     guarded.mesh.points[t[2]]) - c).length());
            worst = std::max(worst, d);
        }
        CHECK(worst / h == Approx(guarded.stats.error.coverage.maxMissVoxels).epsilon(1e-9));
    }
}

TEST_CASE("the guarded fit is the same for 1 and 2 threads", "[coverage]")
{
    const double h = 1.0;
    const Volume vol = make_volume(make_fog_grid(slotted_block(h, 0.8), h), VolumeOptions{"", 500.0});
    ExtractOptions eo;
    eo.path = FitPath::Paper;
    eo.pyramid.levels = 1;
    const FitResult two = extract(vol, eo);
    FitResult one;
    {
        tbb::global_control gc(tbb::global_control::max_allowed_parallelism, 1);
        one = extract(vol, eo);
    }
    CHECK(one.mesh.triangles == two.mesh.triangles);
    CHECK(one.mesh.points == two.mesh.points);
    CHECK(one.stats.uncoverUndone == two.stats.uncoverUndone);
}
