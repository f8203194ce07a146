/// @file test_real_cases.cpp
/// Regression tests for behaviour first seen on real scans (MRI brain, CT skull): a noisy surface makes
/// every triangle exceed a sub-voxel epsilon, and the refinement used to multiply the output far beyond
/// the marching-cubes count (brain: 2.0M triangles vs MC's 355k). The triangle budget of fit.h
/// (ExtractOptions::maxTrianglesOfMC) bounds it.

#include "helpers.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/fit.h"
#include "vdb_isofit/unfold.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>

#include <cmath>
#include <cstdint>

#include <tbb/global_control.h>

using namespace vdb_isofit;

namespace {

/// Deterministic noise in [-1, 1] from the voxel index (integer hash).
double hash_noise(int i, int j, int k)
{
    uint32_t h = uint32_t(i) * 73856093u ^ uint32_t(j) * 19349663u ^ uint32_t(k) * 83492791u;
    h ^= h >> 13;
    h *= 0x5bd1e995u;
    h ^= h >> 15;
    return double(h & 0xffffu) / 32767.5 - 1.0;
}

/// CT-like fog volume of a sphere at 64^3: material 1000, air 0, a ramp about 2 voxels wide, noise of
/// +-amplitude (input units) on every voxel. Iso 500.
Volume noisy_sphere(double radius, double amplitude)
{
    auto g = openvdb::FloatGrid::create(0.0f);
    g->setTransform(openvdb::math::Transform::createLinearTransform(1.0));
    auto acc = g->getAccessor();
    for (int i = -32; i < 32; ++i)
        for (int j = -32; j < 32; ++j)
            for (int k = -32; k < 32; ++k) {
                const double r = std::sqrt(double(i * i + j * j + k * k));
                const double v = 1000.0 / (1.0 + std::exp((r - radius) / 0.5)) + amplitude * hash_noise(i, j, k);
                acc.setValue(openvdb::Coord(i, j, k), float(v));
            }
    VolumeOptions vo;
    vo.iso = 500.0;
    return make_volume(g, vo);
}

} // namespace

TEST_CASE("real cases: a noisy surface does not blow the output up beyond the MC count", "[real_cases]")
{
    const Volume vol = noisy_sphere(20.0, 300.0);
    ExtractOptions o;
    o.path = FitPath::Paper;        // the paper path's triangle budget (Auto may take the topology path)
    o.pyramid.levels = 1;           // as on the scans where the topology guard refuses every level
    o.fit.epsilonVoxels = 0.02;     // far below the noise: every triangle exceeds it
    o.fit.minEdgeVoxels = 0.1;      // and the size floor does not stop refinement either
    const FitResult r = extract(vol, o);
    const FitStats& st = r.stats;
    INFO("MC " << st.baseTrianglesRaw << ", output " << st.triangles << ", stop: " << st.stopReason);
    REQUIRE(st.levels == 1);
    CHECK(st.triangles <= size_t(o.maxTrianglesOfMC * double(st.baseTrianglesRaw)));
    ValidateOptions topologyOnly;
    topologyOnly.checkGeometry = false; // as the pipeline's own check: closed, manifold, oriented
    const ValidationReport rep = validate(r.mesh, topologyOnly);
    INFO(rep.message);
    CHECK(rep.ok());
    const MeshTopology topo = mesh_topology(r.mesh);
    CHECK(topo.genus == 0);
    CHECK(st.error.meanVoxels < 0.15);

    SECTION("without the budget (as before) the output exceeds the MC count")
    {
        ExtractOptions old = o;
        old.maxTrianglesOfMC = 1000.0;
        const FitResult t = extract(vol, old);
        INFO("MC " << t.stats.baseTrianglesRaw << ", output " << t.stats.triangles);
        CHECK(t.stats.triangles > t.stats.baseTrianglesRaw);
    }
    SECTION("the budget is an option")
    {
        ExtractOptions tight = o;
        tight.maxTrianglesOfMC = 0.5;
        const FitResult t = extract(vol, tight);
        // refinement stops at the budget; the base mesh itself is never cut
        CHECK(t.stats.triangles == t.stats.baseTriangles);
        CHECK(t.stats.baseTriangles > size_t(0.5 * double(t.stats.baseTrianglesRaw)));
        ExtractOptions bad = o;
        bad.maxTrianglesOfMC = 0.0;
        CHECK_THROWS_AS(extract(vol, bad), OptionError);
    }
}

TEST_CASE("real cases: a guard-limited pyramid gets a coarsened base mesh with level-0 topology", "[real_cases][coarsen]")
{
    // A torus whose hole (radius 1.25 voxels) max dilation closes at level 1: the topology guard keeps one
    // level, as on the brain and skull scans.
    const Volume vol = make_volume(make_level_set_grid(test::torus_shape(14.0, 12.75), 1.0));
    ExtractOptions o;
    o.coarsenGuardedBase = true;
    o.path = FitPath::Paper; // the paper path's guarded coarsening (Auto would take the topology path here)
    const bool fitted = GENERATE(false, true);
    o.guardedFit = fitted;
    auto run = [&](int threads, bool coarsen) {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, threads);
        ExtractOptions oo = o;
        oo.coarsenGuardedBase = coarsen;
        oo.path = FitPath::Paper;
        return extract(vol, oo);
    };
    const FitResult r = run(2, true);
    CAPTURE(fitted);
    const FitStats& st = r.stats;
    INFO("levels " << st.levels << " (" << st.levelReason << "), MC " << st.baseTrianglesRaw << ", base "
                   << st.baseTriangles << ", output " << st.triangles << ", error mean " << st.error.meanVoxels
                   << " max " << st.error.maxVoxels);
    REQUIRE(st.levels == 1);
    const ValidationReport rep = validate(r.mesh); // closed, manifold, oriented, no folds
    INFO(rep.message);
    CHECK(rep.ok());
    const MeshTopology topo = mesh_topology(r.mesh);
    CHECK(topo.components == 1);
    CHECK(topo.genus == 1);
    CHECK(st.baseTriangles * 3 < st.baseTrianglesRaw);
    CHECK(double(st.triangles) <= o.guardedTrianglesOfMC * double(st.baseTrianglesRaw));
    if (fitted) {
        // the adaptive pass refines until no face sample exceeds epsilon (measured: mean 0.062, max 0.19 voxel)
        CHECK(st.error.meanVoxels < 0.1);
        CHECK(st.error.maxVoxels < 1.25 * o.fit.epsilonVoxels);
    } else {
        // the coarsening's own bound (first order at its samples; d^0 at all face samples here)
        CHECK(st.baseTriangles == st.triangles);
        CHECK(st.error.meanVoxels < 0.5 * o.coarsen.maxErrorVoxels);
        CHECK(st.error.maxVoxels < 1.5 * o.coarsen.maxErrorVoxels);
    }
    SECTION("the same mesh for 1 and 2 threads")
    {
        const FitResult one = run(1, true);
        CHECK(one.mesh.triangles == r.mesh.triangles);
        CHECK(one.mesh.points == r.mesh.points);
    }
    SECTION("off: the base mesh is the level-0 marching-cubes mesh")
    {
        const FitResult off = run(2, false);
        CHECK(off.stats.baseTriangles > 2 * st.baseTriangles);
        CHECK(mesh_topology(off.mesh).genus == 1);
    }
}

TEST_CASE("real cases: level-0 moves that turn a triangle over are undone (noisy S^0)", "[real_cases]")
{
    // Noise makes the trilinear S^0 bumpy below the voxel scale; projecting onto it folds triangles over
    // (MRI brain: 263 folded edges). FitOptions::undoFlips (default) takes those moves back at level 0.
    // Noise +-400 on a 1000 step: measured 2 folded edges (validate()) without, 0 with.
    const Volume vol = noisy_sphere(20.0, 400.0);
    ExtractOptions o;
    o.path = FitPath::Paper; // the paper path's level-0 undo (Auto may take the topology path)
    o.pyramid.levels = 1;
    const FitResult guarded = extract(vol, o); // the defaults, with the coverage guard (coverage.h)
    // The undo alone: the coverage guard also holds relaxation moves back (measured: 3 folded edges
    // without the undo when guarded, 21 unguarded), which would hide what the undo does.
    o.improve.coverageBoundVoxels = 0.0;
    o.fit.coverageBoundVoxels = 0.0;
    // and with the base stages' former fold check (opposite normals only, ~154 degrees): under the 120
    // degrees of ImproveOptions/DecimateOptions::maxFoldDegrees this base has no fold left for the fit
    o.improve.maxFoldDegrees = o.decimate.maxFoldDegrees = 154.16;
    o.improve.keepOrientation = false; // (with it, too, this base has no fold left for the fit: measured 0)
    // and eq. 6 alone: with the shape steps (relax.h, default 3) the fit folds no edge here even without
    // the undo (measured: 0)
    o.fit.relaxation.shapeSteps = 0;
    ExtractOptions without = o;
    without.fit.undoFlips = false;
    const FitResult with = extract(vol, o), old = extract(vol, without);
    const ValidationReport a = validate(with.mesh), b = validate(old.mesh), g = validate(guarded.mesh);
    INFO("folded edges: undo " << a.foldedEdges << ", no undo " << b.foldedEdges << ", defaults " << g.foldedEdges);
    CHECK(b.foldedEdges > 0);  // the case does fold without it
    CHECK(a.foldedEdges * 4 < b.foldedEdges);
    CHECK(g.foldedEdges * 4 < b.foldedEdges);
    CHECK(with.stats.error.meanVoxels <= old.stats.error.meanVoxels * 1.05);
    ValidateOptions topologyOnly;
    topologyOnly.checkGeometry = false;
    CHECK(validate(with.mesh, topologyOnly).ok());
}

TEST_CASE("real cases: a one-level fit turns fewer patches of a noisy surface inside out", "[real_cases]")
{
    // Noise makes the trilinear S^0 bumpy below the voxel scale. On a single-level run the base stages
    // (ImproveOptions::keepOrientation) and the level-0 moves (undo_flips_at_level0 in fit.cpp, with
    // FitOptions::keepOrientation) may not leave a triangle facing against grad phi^0 that did not before.
    // The adaptive passes' new vertices and the final repair are not held to it, so the output has some
    // (measured: base 45, 165 without the improvement's check; output 226 of 22578, 277 without the undo).
    const Volume vol = noisy_sphere(20.0, 400.0);
    ExtractOptions o;
    o.path = FitPath::Paper;
    o.pyramid.levels = 1;
    LevelField f0;
    f0.voxelSize = vol.phi->voxelSize()[0];
    f0.phi = vol.phi;
    auto against = [&](const Mesh& m) {
        const std::vector<unsigned char> a = triangles_against_surface(m, m.points, f0);
        return size_t(std::count(a.begin(), a.end(), 1));
    };
    const FitResult r = extract(vol, o);
    ExtractOptions plain = o;
    plain.improve.keepOrientation = false;
    const FitResult p = extract(vol, plain);
    ExtractOptions noUndo = o;
    noUndo.fit.keepOrientation = false;
    const FitResult u = extract(vol, noUndo);
    INFO("triangles facing against grad phi: base " << against(r.baseMesh) << " (without the improvement's check "
                                                    << against(p.baseMesh) << "), output " << against(r.mesh) << " of "
                                                    << r.mesh.triangleCount() << " (without the level-0 orientation undo "
                                                    << against(u.mesh) << ")");
    CHECK(against(p.baseMesh) > against(r.baseMesh));
    CHECK(against(u.mesh) > against(r.mesh));
    CHECK(validate(r.mesh).ok());
}

TEST_CASE("real cases: a one-level fit flips the folds its vertex moves leave, and its base with it",
          "[real_cases][unfold]")
{
    // On an unrefined one-level fit the output's connectivity is the base mesh's, so the fold repair may
    // flip edges (unfold.h, flip_folds(); fit.cpp). The noisy sphere at +-500 on one level, with an
    // epsilon no triangle exceeds (no refinement): 10 folded edges after the final projection. The
    // moves are held to a foot radius no candidate reaches, so what opens a fold here is a flip
    // (measured: 7 flips, 10 -> 5 folded edges; with the default radius the moves open all 10).
    const Volume vol = noisy_sphere(20.0, 500.0);
    ExtractOptions o;
    o.path = FitPath::Paper;
    o.pyramid.levels = 1;
    o.fit.epsilonVoxels = 50.0;
    o.fit.unfold.footRadiusVoxels = 1e-9;
    ExtractOptions noFlips = o;
    noFlips.fit.unfold.flipPasses = 0;
    const FitResult r = extract(vol, o), n = extract(vol, noFlips);
    INFO("folded edges " << r.stats.foldedEdgesBeforeRepair << " -> " << r.stats.foldedEdgesAfterRepair << " ("
                         << r.stats.foldFlips << " flipped), without flips -> " << n.stats.foldedEdgesAfterRepair);
    REQUIRE(r.stats.levels == 1);
    REQUIRE(n.stats.foldedEdgesAfterRepair > 0); // the case keeps folds without the flips
    CHECK(n.stats.foldFlips == 0);
    CHECK(r.stats.foldFlips > 0);
    CHECK(r.stats.foldedEdgesAfterRepair < n.stats.foldedEdgesAfterRepair);
    // unrefined: the output is the base's connectivity, before and after the flips; the base keeps its
    // positions and takes the flipped triangles
    CHECK(n.mesh.vertexCount() == n.baseMesh.vertexCount());
    CHECK(n.baseMesh.triangles == n.mesh.triangles);
    CHECK(r.baseMesh.triangles == r.mesh.triangles);
    CHECK(r.baseMesh.points == n.baseMesh.points);
    CHECK(r.mesh.triangles != n.mesh.triangles);
    CHECK(r.mesh.triangleCount() == n.mesh.triangleCount());
    ValidateOptions topologyOnly;
    topologyOnly.checkGeometry = false;
    CHECK(validate(r.mesh, topologyOnly).ok());
    CHECK(validate(r.mesh).ok());
    CHECK(r.stats.error.maxVoxels <= 1.0);
}
