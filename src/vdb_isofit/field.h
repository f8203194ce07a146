#pragma once
/// @file field.h
/// One level of the volume hierarchy as the fitting stages see it: the normalized scalar field f^l and
/// the signed distance d^l to its iso-surface S^l, with thread-safe trilinear samplers.
///
/// Convention (decided once, in volume.h, at input): every grid here holds the *normalized* field
///   phi = s * (f - iso),  s = +1 for level sets, s = -1 for fog/density volumes,
/// so that phi < 0 is inside the material, phi > 0 outside, and S^l = { phi^l = 0 } of the trilinear
/// extension of phi^l. d^l is a signed distance in world units, positive outside.
///
/// Thread safety: a LevelField is immutable and shared; each thread makes its own Sampler (it owns
/// OpenVDB ValueAccessors, which are not thread-safe). Making a Sampler is cheap (no allocation of voxels).

#include "vdb_isofit/mesh.h"

#include <openvdb/openvdb.h>
#include <openvdb/tools/Interpolation.h>

namespace vdb_isofit {

/// Immutable view of level l for the fitting stages.
struct LevelField
{
    int level = 0;                         ///< l: 0 is the input resolution
    double voxelSize = 1.0;                ///< 2^l h, world units
    openvdb::FloatGrid::ConstPtr phi;      ///< f^l, normalized (phi < 0 inside), world transform of level l
    openvdb::FloatGrid::ConstPtr distance; ///< d^l, world units, positive outside; narrow band, may be null
    double bandWidth = 0.0;                ///< world units: |d^l| is exact below this; beyond it d^l is clamped

    /// Per-thread sampler. All positions and results are in world units.
    class Sampler
    {
    public:
        explicit Sampler(const LevelField& field);

        /// Trilinear phi^l at a world position.
        float phi(const Vec3& world) const;
        /// Gradient of trilinear phi^l (central differences of the trilinear extension, world units).
        Vec3 phiGradient(const Vec3& world) const;
        /// phi(world) and phiGradient(world) from one stencil fetch (bitwise the same values as the two
        /// separate calls, about half their cost).
        float phiAndGradient(const Vec3& world, Vec3& gradient) const;
        /// Signed distance d^l (world units, positive outside); clamped to +-bandWidth outside the band.
        double distance(const Vec3& world) const;
        /// The local estimate of d^l by the Newton walk alone, without distance()'s lattice search (so +-band
        /// where the field is flat). For filling a band grid (DistanceMethod::NewtonBand, as it always was):
        /// the search around every band voxel cost 12-15x the walk (tools/vdb_isofit_measure 256: 0.49 ->
        /// 6.1-7.4 s on the dense vessel); DistanceMethod::FootTransfer is the grid that is right there.
        double walkDistance(const Vec3& world) const;
        /// Gradient of d^l (unit length where defined; zero vector where it vanishes).
        Vec3 distanceGradient(const Vec3& world) const;
        /// Nearest point of S^l by the local distance's walk (damped Newton steps along grad phi^l, each at
        /// most one voxel of level l, then regula falsi on the bracketing step): true and the foot when it
        /// reaches {phi^l = 0} within maxWalk (world units) of `world`; false (foot = where it stopped) on a
        /// flat field or beyond maxWalk. Cost: a few stencil fetches.
        bool surfaceFoot(const Vec3& world, double maxWalk, Vec3& foot) const;

        const LevelField& field() const { return *mField; }
        /// phi^l's value at voxel ijk (index space of level l).
        float phiVoxel(const openvdb::Coord& ijk) const { return mPhiAcc.getValue(ijk); }
        /// phi^l's index-to-world map.
        const openvdb::math::MapBase& phiMap() const { return *mPhiMap; }

        /// The last leaf a stencil came from (origin and voxel buffer), per grid: most consecutive samples
        /// fall in the same 8^3 leaf, and reading its buffer directly skips the accessor's per-voxel lookups.
        struct LeafCache
        {
            openvdb::Coord origin = openvdb::Coord::max();
            const float* data = nullptr;
        };

    private:
        const LevelField* mField;
        openvdb::FloatGrid::ConstAccessor mPhiAcc;
        openvdb::FloatGrid::ConstAccessor mDistAcc;
        mutable LeafCache mPhiLeaf;
        mutable LeafCache mDistLeaf;
        // The grids' index-to-world maps, held as plain pointers: Transform::baseMap() returns a shared_ptr
        // by value, and its atomic count, shared by every thread's sampler, cost ~6% of a band-distance
        // run in contention alone. The grids are const and outlive the sampler.
        const openvdb::math::MapBase* mPhiMap;
        const openvdb::math::MapBase* mDistMap;
    };

    Sampler sampler() const { return Sampler(*this); }
};

} // namespace vdb_isofit
