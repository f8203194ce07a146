// Units (issue 8, item 1): every length of the pipeline is in world units or voxels of a named level, so
// the same shape sampled at any voxel size gives the same level count, the same stats in voxels and the
// same mesh up to the scale (by counts and errors, see check_same_up_to_scale). Every other test uses
// voxels of size 1, where a world/index mix-up is invisible
// (surface_topology() once mapped volumeToMesh's world points through indexToWorld a second time: the
// object's box and the speck areas were off by the voxel size, and the level count followed).
#include "helpers.h"

#include "vdb_isofit/fit.h"
#include "vdb_isofit/pyramid.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <vector>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {

constexpr int kResolution = 48;  // 48^3 grids keep these runs fast
const double kVoxelSizes[] = {0.001, 0.005, 1.0, 3.7};

Volume make(const TestShape& shape, openvdb::math::Transform::Ptr xf, bool fog)
{
    return fog ? make_volume(make_fog_grid(shape, xf), VolumeOptions{"", 500.0})
               : make_volume(make_level_set_grid(shape, xf));
}

/// One run, everything that must not depend on the scale.
struct Run
{
    double h = 1.0;       ///< the scale: voxel size (of the smallest spacing)
    FitResult result;
};

/// The scale-free part of two runs must agree: level count, marching-cubes count, topology, failures,
/// epsilon and voxel sizes in voxels; the output up to the last bits of the samples. Measured: marching
/// cubes gives the same count at every scale, but the decimated and improved base meshes differ on a few
/// triangles (1.2-1.3% in base triangles and output vertices, errors in voxels within 5%; even fog, whose
/// samples do not depend on h: torus 6836 against 6880 base triangles at h = 1 and 0.005). Which edit
/// decision flips on the last bits of the positions is not isolated, so the meshes are compared by counts
/// and errors, not vertex by vertex.
void check_same_up_to_scale(const Run& a, const Run& b)
{
    const FitStats& sa = a.result.stats;
    const FitStats& sb = b.result.stats;
    CAPTURE(a.h, b.h, sa.levelReason, sb.levelReason);
    CHECK(sa.levels == sb.levels);
    CHECK(sa.baseTrianglesRaw == sb.baseTrianglesRaw);
    CHECK(sa.components == sb.components);
    CHECK(sa.genus == sb.genus);
    CHECK(sa.projectionFailures == sb.projectionFailures);
    CHECK(sa.epsilonVoxels == Approx(sb.epsilonVoxels));
    CHECK(sa.epsilonWorld / a.h == Approx(sb.epsilonWorld / b.h));
    REQUIRE(sa.voxelSize.size() == sb.voxelSize.size());
    for (size_t l = 0; l < sa.voxelSize.size(); ++l) CHECK(sa.voxelSize[l] / a.h == Approx(sb.voxelSize[l] / b.h));
    CHECK(double(sa.triangles) == Approx(double(sb.triangles)).epsilon(0.03));
    CHECK(sa.error.meanVoxels == Approx(sb.error.meanVoxels).epsilon(0.1).margin(1e-3));
    CHECK(sa.error.maxVoxels == Approx(sb.error.maxVoxels).epsilon(0.1).margin(1e-2));
}

} // namespace

TEST_CASE("units: the guard's object box and speck areas are world units at every voxel size", "[units][pyramid]")
{
    // A sphere of 16 voxels' radius, a small one of 3 voxels (area ~113 voxels^2: significant, >= 64 and
    // 3.5% of the total) and a speck of 1.5 voxels (~28 voxels^2 < 64): 2 components and 1 speck at every
    // voxel size, and the box of the significant components ~ their world extent.
    for (double h : kVoxelSizes) {
        CAPTURE(h);
        const TestShape big = sphere_shape(16.0 * h, Vec3(-4.0 * h, 0, 0));
        const TestShape small = sphere_shape(3.0 * h, Vec3(17.0 * h, 0, 0));
        const TestShape speck = sphere_shape(1.5 * h, Vec3(0, 0, 20.0 * h));
        TestShape all;
        all.sdf = [=](const Vec3& p) { return std::min({big.sdf(p), small.sdf(p), speck.sdf(p)}); };
        all.bounds = big.bounds;
        all.bounds.expand(small.bounds);
        all.bounds.expand(speck.bounds);
        for (bool fog : {false, true}) {
            CAPTURE(fog);
            Volume vol = make(all, openvdb::math::Transform::createLinearTransform(h), fog);
            const SurfaceTopology t = surface_topology(*vol.phi, h);
            CHECK(t.components == 2);
            CHECK(t.specks == 1);
            CHECK(t.eulerCharacteristic == 4);
            // x from -20 to 20 voxels, y and z +-16 (the speck is left out): within a voxel of MC
            const openvdb::Vec3d ext = t.bounds.extents() / h;
            CHECK(ext[0] == Approx(40.0).margin(1.0));
            CHECK(ext[1] == Approx(32.0).margin(1.0));
            CHECK(ext[2] == Approx(32.0).margin(1.0));
            CHECK(t.bounds.min()[0] / h == Approx(-20.0).margin(0.5));
        }
    }
}

TEST_CASE("units: same shape at voxel sizes 0.001, 0.005, 1, 3.7: same levels, stats in voxels, mesh up to scale",
          "[units][end_to_end]")
{
    for (ShapeKind kind : {ShapeKind::Sphere, ShapeKind::Torus, ShapeKind::HollowSphere}) {
        for (bool fog : {false, true}) {
            std::vector<Run> runs;
            for (double h : kVoxelSizes) {
                const TestShape shape = standard_shape(kind, kResolution, h);
                CAPTURE(shape.name, fog, h);
                const Volume vol = make(shape, openvdb::math::Transform::createLinearTransform(h), fog);
                Run r;
                r.h = h;
                r.result = extract(vol, ExtractOptions{});
                // the size rule must see the object, not the object times h: 40 voxels across give 3 levels
                // (>= 8 voxels across at level 2); the torus's tube is 12 voxels thick: 1 level
                CHECK(r.result.stats.levels == (kind == ShapeKind::Torus ? 1 : 3));
                CHECK(r.result.stats.projectionFailures == 0);
                runs.push_back(std::move(r));
            }
            for (size_t i = 1; i < runs.size(); ++i) {
                CAPTURE(int(kind), fog);
                // 1e-4 voxel: float samples of values and positions at each scale, the 1e-4 voxel
                // projection tolerance
                check_same_up_to_scale(runs[2], runs[i == 2 ? 0 : i]);
            }
        }
    }
}

TEST_CASE("units: anisotropic voxels 1 x 1 x 1.5 at every scale give the same levels and mesh up to scale",
          "[units][end_to_end]")
{
    // README 'Voxels': the stages work in the input's index space with cubic voxels of the smallest
    // spacing; the output goes back through the input's transform. Scaling the whole transform by s must
    // scale the output by s and change nothing else.
    for (ShapeKind kind : {ShapeKind::Torus, ShapeKind::HollowSphere}) {
        for (bool fog : {false, true}) {
            std::vector<Run> runs;
            for (double s : kVoxelSizes) {
                const TestShape shape = standard_shape(kind, kResolution, s);
                CAPTURE(shape.name, fog, s);
                auto xf = openvdb::math::Transform::createLinearTransform(1.0);
                xf->preScale(openvdb::Vec3d(s, s, 1.5 * s));
                const Volume vol = make(shape, xf, fog);
                REQUIRE(vol.inputTransform);
                CHECK(vol.voxelSize == Approx(s));
                Run r;
                r.h = s;
                r.result = extract(vol, ExtractOptions{});
                CHECK(r.result.stats.projectionFailures == 0);
                CHECK(r.result.stats.components == shape.components);
                runs.push_back(std::move(r));
            }
            for (size_t i : {0, 1, 3}) check_same_up_to_scale(runs[2], runs[i]);
        }
    }
}
