#pragma once
/// @file helpers.h
/// Analytic test volumes for the vdb_isofit test suite. Each shape has an analytic signed distance (world
/// units, negative inside the material, exact near the surface) and can be voxelized both as a fog volume
/// (density, material ABOVE the iso-value) and as an OpenVDB level set (GRID_LEVEL_SET, inside below 0).
///
/// Fog voxelization: density = clamp(iso - (high - iso) * sdf / (rampVoxels * h), 0, high), a linear ramp
/// that reaches `high` rampVoxels voxels inside the surface: density == iso exactly where sdf == 0,
/// and because the ramp is linear in the distance, trilinear S^0 of the fog grid and of the level set of
/// the same shape coincide up to the curvature term. Uniform interior leaves are pruned to active tiles,
/// so fog grids also exercise tiles.

#include "vdb_isofit/mesh.h"

#include <openvdb/openvdb.h>

#include <functional>
#include <string>

namespace vdb_isofit::test {

/// An analytic solid.
struct TestShape
{
    std::string name;
    std::function<double(const Vec3&)> sdf;  ///< signed distance, world units, < 0 inside the material
    openvdb::BBoxd bounds;                   ///< world box that contains the material
    int components = -1;                     ///< surface components (-1 when not known, e.g. the blob)
    int eulerCharacteristic = 0;             ///< sum over components of 2 - 2 genus (valid if components >= 0)
};

enum class ShapeKind { Sphere, Torus, HollowSphere, Vessel, Blob };

/// Exact signed distance of the axis-aligned box centre +- half (world units).
double box_sdf(const Vec3& p, const Vec3& centre, const Vec3& half);

/// A block 36 x 36 x 20 voxels with five parallel slots cut into its top, `width` voxels wide and 8 deep:
/// narrow gaps whose walls a smoothing step pulls together.
TestShape slotted_block(double h, double width);

/// Sphere of `radius` at `centre` (world units). One component, genus 0.
TestShape sphere_shape(double radius, const Vec3& centre = Vec3(0.0));
/// Torus around the z axis: `major` radius of the tube's centre circle, `minor` tube radius. Genus 1.
TestShape torus_shape(double major, double minor);
/// Thick hollow sphere: material between radii `inner` < `outer`. Two surfaces (outer and inner).
TestShape hollow_sphere_shape(double outer, double inner);
/// Open thin-walled vessel (a bowl): the spherical shell of mid-radius `radius` and thickness `wall`, cut
/// open above z = cutHeight (world units, |cutHeight| < radius), with a rounded rim. Exact SDF (the "cut
/// hollow sphere"). One component, genus 0 (a thick bowl is a topological ball).
TestShape vessel_shape(double radius, double wall, double cutHeight);
/// Union of `count` random spheres (fixed `seed`) inside a ball of radius `size`. SDF = min of the
/// spheres' (exact outside, a lower bound of |d| inside, exact zero set). Topology not asserted.
TestShape blob_shape(unsigned seed, int count, double size);

/// The standard shape of each kind sized for a grid of about `resolution` voxels across (object spans
/// ~resolution-8 voxels), voxel size `voxelSize`; the vessel's wall is 3 voxels thick.
TestShape standard_shape(ShapeKind kind, int resolution, double voxelSize = 1.0);

/// What the coarsest level of a 128^3..256^3 volume looks like (the base-mesh stages' test cases), each
/// with its name: sphere (grid of sphereResolution voxels), torus, hollow sphere and vessel (32 voxels), a
/// thin shell (wall 1.5 voxels). Voxel size h.
std::vector<TestShape> coarse_level_shapes(int sphereResolution, double h);

/// Fog volume (GRID_FOG_VOLUME, name "density", background 0) of `shape` with the given transform.
openvdb::FloatGrid::Ptr make_fog_grid(const TestShape& shape, openvdb::math::Transform::Ptr xform,
                                      float iso = 500.0f, float high = 1000.0f, double rampVoxels = 2.0);
openvdb::FloatGrid::Ptr make_fog_grid(const TestShape& shape, double voxelSize, float iso = 500.0f,
                                      float high = 1000.0f, double rampVoxels = 2.0);

/// Narrow-band level set (GRID_LEVEL_SET, name "surface", background halfWidthVoxels*h, inactive inside
/// voxels negative by signed flood fill) of `shape`; values are the exact sdf inside the band.
openvdb::FloatGrid::Ptr make_level_set_grid(const TestShape& shape, openvdb::math::Transform::Ptr xform,
                                            double halfWidthVoxels = 3.0);
openvdb::FloatGrid::Ptr make_level_set_grid(const TestShape& shape, double voxelSize,
                                            double halfWidthVoxels = 3.0);

/// The current test case's own temporary directory: made fresh (mkdtemp under $TMPDIR, else /tmp) on first
/// use in each test case of each process, so `ctest -j` and two suites of two checkouts at once never share
/// a file. The listener in main.cpp removes it when the test case passes and keeps it (and prints where)
/// when it fails. Throws std::runtime_error if the directory cannot be made.
std::string temp_dir();
/// `name` inside temp_dir(). The name is the test's own; no other test case or process sees it.
std::string temp_path(const std::string& name);
/// Called by the listener in main.cpp at the end of each test case: removes temp_dir() if `passed`, else
/// reports its path on stderr; the next temp_dir() call makes a new one.
void end_test_case_temp(bool passed);

} // namespace vdb_isofit::test
