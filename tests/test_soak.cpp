// The random-volume soak's CTest part (issue 11): 30 seeds of soak.h's generator, every output closed,
// manifold, oriented, with MC's significant components and genus and a maximum error <= 1 voxel. The seeds
// are the first 30, not a chosen set; scripts/soak.sh runs 1000.
// The 30-seed case was hidden while the fit failed it (seed 16: a folded edge); with the fold repair
// (unfold.h) and the level-0 undo that lets pleats turn back, seeds 1..30 pass, so CTest runs it.
#include "mesh_fixtures.h"
#include "soak.h"

#include "vdb_isofit/fit.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

TEST_CASE("soak: 30 random volumes mesh closed, manifold, oriented, with MC's topology, error <= 1 voxel",
          "[soak][soak30]")
{
    for (uint64_t seed = 1; seed <= 30; ++seed) {
        const SoakCase c = make_soak_case(seed);
        const SoakResult r = run_soak_case(c);
        INFO("seed " << seed << ": " << c.description);
        INFO(r.failure);
        CHECK(r.ok);
    }
}

TEST_CASE("soak: the generator is deterministic and the checks see a wrong topology", "[soak]")
{
    const SoakCase a = make_soak_case(7), b = make_soak_case(7);
    CHECK(a.description == b.description);
    CHECK(a.grid->activeVoxelCount() == b.grid->activeVoxelCount());
    CHECK(make_soak_case(8).description != a.description);
    // significant_topology: a torus mesh is one component of genus 1; a tiny octahedron beside it (area
    // below 0.1% of the total) is a speck, a large one is a second component.
    const Mesh t = vdb_isofit::fixtures::torus();
    for (const double scale : {1e-3, 10.0}) {
        Mesh m = t;
        const Mesh o = vdb_isofit::fixtures::octahedron();
        const int base = int(m.points.size());
        for (const Vec3& p : o.points) m.points.push_back(p * scale + Vec3(100.0, 0.0, 0.0));
        for (Tri tri : o.triangles) {
            for (int& v : tri) v += base;
            m.triangles.push_back(tri);
        }
        const SignificantTopology st = significant_topology(m);
        CHECK(st.components == (scale < 1.0 ? 1 : 2));
        CHECK(st.genus == 1);
        CHECK(st.specks == (scale < 1.0 ? 1 : 0));
    }
}

TEST_CASE("soak: where both paths miss S^0, the paper path on fewer levels reaches it", "[soak][fit]")
{
    // The six volumes of seeds 1..1000 that the paper path (a concavity filled at level 1 of 2) and the
    // topology path both left 1.3-2.1 voxels off S^0, two of them with a folded edge: the paper path on
    // level 0 alone ends 0.32-0.48 voxels off, valid, with MC's topology (measured with gcc -O3).
    // Without the retry these fail r.ok (gcc -O3).
    for (const uint64_t seed : {505u, 708u, 796u, 857u, 877u, 932u}) {
        const SoakCase c = make_soak_case(seed);
        const SoakResult r = run_soak_case(c);
        INFO("seed " << seed << ": " << c.description << " | path " << r.path << " | " << r.pathReason);
        INFO(r.failure);
        CHECK(r.ok);
        // With gcc -O3 the pyramid has two levels and the retry is what reaches S^0; in the clang -O1
        // sanitizer build four of them get one level from the start (the level rule's rounding), and the
        // paper path reaches S^0 there directly. Seed 932 reaches it directly on its two levels since the
        // base stages refuse folds (ImproveOptions::maxFoldDegrees): 0.45 voxels.
        // Since the topology fit's partial moves (topology_fit.cpp, undo_turned()), that build's topology
        // path reaches the bound on seed 877 (0.84 voxels, 3 vertices off S^0) and is closer than the
        // retry (0.88): Auto keeps it, having weighed the retry. The retry still runs there.
        const bool retried = r.pathReason.find("the paper path on 1 level(s)") != std::string::npos;
        const bool direct = r.pathReason.find("the paper path reaches S^0") != std::string::npos;
        const bool topologyCloser = r.path == "topology" && retried && r.maxErrorVoxels <= 1.0;
        CHECK((retried || direct));
        CHECK((r.levels == 1 || direct || topologyCloser));
    }
}

TEST_CASE("soak: on level 0 alone within the bound Auto does not try the topology path", "[soak][fit]")
{
    // Seed 120 is the one volume of seeds 1..300 whose paper fit, on level 0 alone (the topology guard
    // refused level 1), missed S^0 only by a failed projection: 0.94 voxels, 1 failed (gcc -O2). Auto then
    // ran the topology path too (0.98 voxels, 13 vertices off S^0) and kept the paper path; the topology
    // path is no longer tried there (fit.cpp). One level is asked for here: the clang -O1 sanitizer build
    // gives this volume two levels (the level rule's rounding) and another route. Where that build's
    // floating point lets the one-level fit reach S^0 outright, the search ends before the topology path too.
    const SoakCase c = make_soak_case(120);
    const Volume vol = soak_volume(c);
    ExtractOptions eo;
    eo.pyramid.levels = 1;
    const FitResult r = extract(vol, eo);
    ExtractOptions paperOnly = eo;
    paperOnly.path = FitPath::Paper;
    const FitResult paper = extract(vol, paperOnly);
    INFO(c.description << " | path " << r.stats.path << " | " << r.stats.pathReason);
    CHECK(r.stats.path == "paper");
    CHECK(r.stats.levels == 1);
    CHECK(r.stats.topologyMaxErrorVoxels < 0.0); // not run
    CHECK(r.stats.pathReason.find("the topology path's") == std::string::npos);
    const bool notTried = r.stats.pathReason.find("not tried") != std::string::npos;
    const bool reached = r.stats.pathReason.find("the paper path reaches S^0") != std::string::npos;
    CHECK((notTried || reached));
    CHECK(notTried == (paper.stats.projectionFailures > 0));
    CHECK(r.mesh.points == paper.mesh.points);
    CHECK(r.mesh.triangles == paper.mesh.triangles);
}

TEST_CASE("soak: the topology fit's moves sent back by a turned triangle take part of the move instead",
          "[soak][topology]")
{
    // Seed 505's topology path left 32 vertices off S^0 (gcc -O2) where a move to the patch turned a
    // triangle over and undo_flips() kept a split's midpoint; with the half and quarter moves none is left
    // (topology_fit.cpp, undo_turned()). Seeds 1..1000: 86 -> 20 vertices off S^0 over all topology fits.
    const SoakCase c = make_soak_case(505);
    const Volume vol = soak_volume(c);
    ExtractOptions eo;
    eo.path = FitPath::Topology;
    const FitResult r = extract(vol, eo);
    INFO(c.description << " | " << r.stats.projectionFailures << " off S^0, max " << r.stats.error.maxVoxels);
    REQUIRE_NOTHROW(require_valid(r.mesh, "seed 505, topology path"));
    CHECK(r.stats.projectionFailures <= 3);
}
