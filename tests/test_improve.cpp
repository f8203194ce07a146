#include "helpers.h"

#include "vdb_isofit/base_mesh.h"
#include "vdb_isofit/coarsen.h"
#include "vdb_isofit/improve.h"
#include "vdb_isofit/iso_pull.h"
#include "vdb_isofit/decimate.h"
#include "vdb_isofit/errors.h"
#include "vdb_isofit/unfold.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>
#include <openvdb/tools/Interpolation.h>

#include <algorithm>
#include <cmath>

#include <tbb/global_control.h>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

TEST_CASE("improve_base_mesh raises the shape quality and keeps topology on coarse meshes", "[improve]")
{
    // what the coarsest level of a 128^3..256^3 volume looks like: 24^3..32^3 voxels
    const double h = 1.0;
    for (const TestShape& shape : coarse_level_shapes(24, h)) {
        auto phi = make_level_set_grid(shape, h);
        Mesh m = extract_base_mesh(*phi);
        DecimateOptions dopt;
        dopt.voxelSize = h;
        decimate(m, dopt);
        const MeshTopology before = mesh_topology(m);
        const MeshStats q0 = mesh_stats(m);
        const ImproveStats st = improve_base_mesh(m, *phi);
        const MeshStats q1 = mesh_stats(m);
        INFO(shape.name << ": min angle mean " << q0.minAngleMeanDegrees << " -> " << q1.minAngleMeanDegrees << ", <30 "
                    << q0.shareMinAngleBelow30 << " -> " << q1.shareMinAngleBelow30 << ", valence 6 " << q0.shareValence6 << " -> "
                    << q1.shareValence6 << "; flips " << st.flips << " splits " << st.splits << " collapses "
                    << st.collapses);
        REQUIRE_NOTHROW(require_valid(m, "improve_base_mesh"));
        CHECK(enclosed_volume(m) > 0.0);
        const MeshTopology after = mesh_topology(m);
        CHECK(after.components == before.components);
        CHECK(after.euler == before.euler);
        CHECK(after.components == shape.components);
        CHECK(q1.minAngleMeanDegrees > q0.minAngleMeanDegrees);
        CHECK(q1.shareValence6 > q0.shareValence6);
        CHECK(q1.shareMinAngleBelow30 < q0.shareMinAngleBelow30);
        // issue 4's shape targets hold on the base mesh already (valence: red splits add valence-6 vertices)
        CHECK(q1.minAngleMeanDegrees >= 50.0);
        CHECK(q1.shareMinAngleBelow30 < 0.01);
        CHECK(q1.shareValence6 > 0.7);
        CHECK(st.minAngleMeanAfter == Approx(q1.minAngleMeanDegrees));
        CHECK(st.valence6Before == Approx(q0.shareValence6));
        // edge lengths near the target (one voxel of phi's level)
        CHECK(q1.edgeLengthMean == Approx(h).epsilon(0.25));
        // the vertices sit on the trilinear iso-surface of phi (world units = voxels here)
        auto acc = phi->getConstAccessor();
        double meanAbs = 0.0, maxAbs = 0.0;
        for (const Vec3& p : m.points) {
            const double a = std::abs(openvdb::tools::BoxSampler::sample(acc, phi->worldToIndex(p)));
            meanAbs += a;
            maxAbs = std::max(maxAbs, a);
        }
        meanAbs /= double(m.points.size());
        CHECK(meanAbs < 0.01 * h);
        CHECK(maxAbs < 0.25 * h);
    }
}

TEST_CASE("improve_base_mesh keeps a closed manifold after every edit kind alone", "[improve]")
{
    const TestShape shape = standard_shape(ShapeKind::Torus, 24, 1.0);
    auto phi = make_level_set_grid(shape, 1.0);
    const Mesh base = extract_base_mesh(*phi);
    for (int variant = 0; variant < 3; ++variant) {
        Mesh m = base;
        ImproveOptions opt;
        opt.rounds = 2;
        opt.finalRoundsWithoutRemesh = 0;
        opt.remesh = variant == 0;
        opt.flips = variant == 1;
        opt.smoothingIterations = variant == 2 ? 3 : 0;
        const ImproveStats st = improve_base_mesh(m, *phi, opt);
        INFO("variant " << variant);
        REQUIRE_NOTHROW(require_valid(m, "improve variant"));
        CHECK(mesh_topology(m).genus == 1);
        if (variant == 0) CHECK(st.splits + st.collapses > 0);
        if (variant == 1) CHECK(st.flips > 0);
        if (variant != 1) CHECK(st.flips == 0);
        if (variant == 2) CHECK(m.triangles.size() == base.triangles.size());
    }
    Mesh m = base;
    ImproveOptions bad;
    bad.smoothingDamping = 0.0;
    CHECK_THROWS_AS(improve_base_mesh(m, *phi, bad), OptionError);
}

TEST_CASE("base mesh, decimation and improvement are the same for 1 and 2 threads", "[improve]")
{
    const TestShape shape = standard_shape(ShapeKind::Vessel, 32, 1.0);
    auto phi = make_level_set_grid(shape, 1.0);
    auto run = [&](int threads) {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, threads);
        Mesh m = extract_base_mesh(*phi);
        decimate(m, {});
        improve_base_mesh(m, *phi);
        return m;
    };
    const Mesh a = run(1), b = run(2);
    REQUIRE(a.triangles == b.triangles);
    REQUIRE(a.points == b.points);
}

TEST_CASE("improve_base_mesh's parallel move checks give the serial result, also where many moves are undone", "[improve]")
{
    // A tight normal-turn bound and an error guard make smoothing undo many moves (kinds: fold/turn and
    // distance), so the vertices after each undone one take the serial re-check; the parallel guess must
    // then still give exactly the serial mesh, for 1 and 2 threads, at each voxel size.
    for (double h : {0.005, 1.0, 3.7}) {
        auto phi = make_level_set_grid(standard_shape(ShapeKind::Torus, 24, h), h);
        const Mesh base = extract_base_mesh(*phi);
        for (double turn : {60.0, 4.0}) {
            auto run = [&](bool parallel, int threads, ImproveStats& st) {
                tbb::global_control c(tbb::global_control::max_allowed_parallelism, threads);
                Mesh m = base;
                ImproveOptions io;
                io.maxNormalChangeDegrees = turn;
                io.maxErrorVoxels = 0.12;
                io.parallelChecks = parallel;
                st = improve_base_mesh(m, *phi, io);
                return m;
            };
            ImproveStats s0, s1, s2;
            const Mesh serial = run(false, 1, s0), p1 = run(true, 1, s1), p2 = run(true, 2, s2);
            INFO("voxel " << h << ", turn bound " << turn << ": " << s0.rejectedMoves << " moves undone, "
                          << s0.rejectedError << " by the guard, " << s0.flips << " flips");
            CHECK(s0.rejectedMoves > 20);
            CHECK(s0.rejectedError > 0);
            REQUIRE(p1.triangles == serial.triangles);
            REQUIRE(p1.points == serial.points);
            REQUIRE(p2.triangles == serial.triangles);
            REQUIRE(p2.points == serial.points);
            CHECK(s1.rejectedMoves == s0.rejectedMoves);
            CHECK(s2.rejectedError == s0.rejectedError);
            REQUIRE_NOTHROW(require_valid(p2, "improve, parallel move checks"));
        }
    }
}

TEST_CASE("improve_base_mesh with an error guard keeps every face near the surface", "[improve]")
{
    auto phi = make_level_set_grid(torus_shape(14.0, 12.75), 1.0);
    Mesh m = extract_base_mesh(*phi);
    coarsen_base_mesh(m, *phi);
    ImproveOptions io;
    io.remesh = false;
    io.maxErrorVoxels = 0.3;
    const ImproveStats st = improve_base_mesh(m, *phi, io);
    INFO(st.flips << " flips, " << st.rejectedMoves << " moves undone, " << st.rejectedError << " by the guard");
    REQUIRE_NOTHROW(require_valid(m, "improve with guard"));
    CHECK(mesh_topology(m).genus == 1);
    const TestShape torus = torus_shape(14.0, 12.75);
    double worst = 0.0;
    for (const Tri& t : m.triangles)
        worst = std::max(worst, std::abs(torus.sdf((m.points[t[0]] + m.points[t[1]] + m.points[t[2]]) / 3.0)));
    CHECK(worst <= 0.35);
    CHECK(st.minAngleMeanAfter >= st.minAngleMeanBefore);
}

TEST_CASE("improve_base_mesh makes no folded edge beyond maxFoldDegrees", "[improve]")
{
    // A fog block with slots 0.8 voxel wide: the improvement's edits there would fold edges (normals more
    // than 120 degrees apart: measured 154-156 with the former check, against opposite normals only); no
    // edit may add one (each edit's changed triangles are checked, also those a collapse's kept vertex
    // moves without rewriting them), so there are never more than before (measured 0 and 0).
    for (const double h : {0.005, 1.0, 3.7}) {
        INFO("voxel size " << h);
        const TestShape shape = slotted_block(h, 0.8);
        const auto fog = make_fog_grid(shape, h);
        const Volume vol = make_volume(fog, VolumeOptions{"", 500.0});
        Mesh base = extract_base_mesh(*vol.phi);
        DecimateOptions dopt;
        dopt.voxelSize = h;
        decimate(base, dopt);
        auto folds = [](const Mesh& m) { return count_folded_edges(m, Adjacency::build(m), m.points, 120.0); };
        const size_t before = folds(base);
        Mesh strict = base, loose = base;
        ImproveOptions io;
        io.coverageBoundVoxels = 0.0; // the fold rule alone
        const ImproveStats st = improve_base_mesh(strict, *vol.phi, io);
        io.maxFoldDegrees = 154.16; // the former check: opposite normals only
        improve_base_mesh(loose, *vol.phi, io);
        const size_t after = folds(strict), former = folds(loose);
        INFO("folded edges at 120 degrees: decimated " << before << ", improved " << after << ", with the former check "
                                                       << former << "; " << st.collapses << " collapses");
        CHECK(after <= before);
        CHECK(former > after);
        CHECK(st.collapses > 0);
        REQUIRE_NOTHROW(require_valid(strict, "improve, fold rule", ValidateOptions{1e-12, 180.0, false}));
    }
    Mesh m = extract_base_mesh(*make_level_set_grid(standard_shape(ShapeKind::Sphere, 16, 1.0), 1.0));
    ImproveOptions bad;
    bad.maxFoldDegrees = 90.0;
    CHECK_THROWS_AS(improve_base_mesh(m, *make_level_set_grid(standard_shape(ShapeKind::Sphere, 16, 1.0), 1.0), bad),
                    OptionError);
}

namespace {
/// Triangles of m facing against grad phi at their centroid (the check of ImproveOptions::keepOrientation).
size_t inside_out(const Mesh& m, const openvdb::FloatGrid& phi)
{
    const detail::IsoPuller pl(phi);
    size_t n = 0;
    for (const Tri& t : m.triangles)
        n += detail::triangle_faces_out(pl, m.points[t[0]], m.points[t[1]], m.points[t[2]]) ? 0 : 1;
    return n;
}
} // namespace

TEST_CASE("improve_base_mesh turns no triangle inside out", "[improve]")
{
    // A noisy fog sphere (as a CT scan: +-400 on a 1000 step, 2 voxels of ramp; its marching cubes is a
    // full-resolution base, as on a one-level scan). Without the orientation check the edits leave
    // triangles facing against grad phi: patches turned inside out whose edges each turn less than
    // maxFoldDegrees (measured on the MRI brain's base: 10 -> 1350 triangles with n . grad phi below
    // -0.5 |n| |grad phi|; with it 5). With it no edit makes one, so there are never more than the decimated
    // base had (measured here: 78 decimated, 28-29 improved, 102-104 without the check).
    for (const double h : {0.005, 1.0, 3.7}) {
        INFO("voxel size " << h);
        auto g = openvdb::FloatGrid::create(0.0f);
        g->setTransform(openvdb::math::Transform::createLinearTransform(h));
        auto acc = g->getAccessor();
        for (int i = -24; i < 24; ++i)
            for (int j = -24; j < 24; ++j)
                for (int k = -24; k < 24; ++k) {
                    const double r = std::sqrt(double(i * i + j * j + k * k));
                    uint32_t x = uint32_t(i * 73856093) ^ uint32_t(j * 19349663) ^ uint32_t(k * 83492791);
                    x ^= x >> 13;
                    x *= 0x5bd1e995u;
                    x ^= x >> 15;
                    const double noise = double(x & 0xffffu) / 32767.5 - 1.0;
                    acc.setValue(openvdb::Coord(i, j, k), float(1000.0 / (1.0 + std::exp((r - 16.0) / 0.5)) + 400.0 * noise));
                }
        const Volume vol = make_volume(g, VolumeOptions{"", 500.0});
        Mesh base = extract_base_mesh(*vol.phi);
        DecimateOptions dopt;
        dopt.voxelSize = h;
        decimate(base, dopt);
        const size_t before = inside_out(base, *vol.phi);
        Mesh checked = base, unchecked = base;
        ImproveOptions io;
        const ImproveStats st = improve_base_mesh(checked, *vol.phi, io);
        io.keepOrientation = false;
        improve_base_mesh(unchecked, *vol.phi, io);
        const size_t after = inside_out(checked, *vol.phi), without = inside_out(unchecked, *vol.phi);
        INFO("inside-out triangles: decimated " << before << ", improved " << after << ", without the check " << without
                                                 << "; " << st.rejectedOrientation << " edits refused");
        CHECK(after <= before);
        CHECK(without > after);
        CHECK(st.rejectedOrientation > 0);
        REQUIRE_NOTHROW(require_valid(checked, "improve, orientation", ValidateOptions{1e-12, 180.0, false}));
    }
}
