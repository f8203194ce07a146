#pragma once
/// @file iso_pull.h
/// The Newton pull-back onto {phi = 0} and the first-order face-sample error test for the base-mesh stages
/// (improve, coarsen), on LevelField::Sampler's trilinear phi and gradient.
/// Internal (namespace detail).

#include "vdb_isofit/field.h"
#include "vdb_isofit/mesh_edit.h"

#include <openvdb/openvdb.h>

#include <cmath>

namespace vdb_isofit {
namespace detail {

/// Newton pull-back onto {phi = 0} of trilinear phi: p -= phi g / |g|^2, with phi and its analytic gradient
/// from LevelField::Sampler (field.h), each step clamped to half a voxel. Serial: one puller per thread.
class IsoPuller
{
public:
    /// `grid` (phi, linear transform, uniform voxels) must outlive the puller.
    explicit IsoPuller(const openvdb::FloatGrid& grid) : mField(view(grid)), mSampler(mField), mVoxel(mField.voxelSize) {}
    IsoPuller(const IsoPuller&) = delete;
    IsoPuller& operator=(const IsoPuller&) = delete;

    double voxel() const { return mVoxel; }
    /// Trilinear phi at world point w.
    double phi(const Vec3& w) const { return mSampler.phi(w); }
    /// Trilinear phi and its gradient (world units) from one stencil fetch.
    double phiAndGradient(const Vec3& w, Vec3& gradWorld) const { return mSampler.phiAndGradient(w, gradWorld); }
    /// `steps` Newton steps from p (world units); stops early when converged or the gradient vanishes.
    Vec3 pull(Vec3 p, int steps) const
    {
        for (int s = 0; s < steps; ++s) {
            Vec3 g;
            const double f = phiAndGradient(p, g);
            const double g2 = g.lengthSqr();
            if (g2 <= 0 || !std::isfinite(f)) break;
            Vec3 d = g * (f / g2);
            const double dl = d.length();
            if (dl > 0.5 * mVoxel) d *= 0.5 * mVoxel / dl;
            p -= d;
            if (dl < 1e-6 * mVoxel) break;
        }
        return p;
    }

private:
    /// A level view of the caller's grid: the pointer shares no ownership (aliasing constructor with an
    /// empty owner), the caller keeps the grid alive.
    static LevelField view(const openvdb::FloatGrid& grid)
    {
        LevelField f;
        f.voxelSize = grid.voxelSize()[0];
        f.phi = openvdb::FloatGrid::ConstPtr(openvdb::FloatGrid::ConstPtr(), &grid);
        return f;
    }
    LevelField mField; // before mSampler, which points to it
    LevelField::Sampler mSampler;
    double mVoxel;
};

/// True when every sample of triangle (a, b, c) at the barycentric points of refine.h's face samples lies
/// within maxDist (world units) of {phi = 0}, measured to first order (|phi| / |grad phi|: exact for a
/// linear field, and an over-estimate in a gap between two sheets, which is what must be refused).
/// skipEdge (0..2, or -1): the midpoint of edge (k, k+1) is not sampled (an edge the edit did not change).
inline bool triangle_near_surface(const IsoPuller& puller, const Vec3& a, const Vec3& b, const Vec3& c, double maxDist,
                           int skipEdge = -1)
{
    static const double W[7][3] = {{0.5, 0.5, 0.0}, {0.0, 0.5, 0.5}, {0.5, 0.0, 0.5},
                                   {1.0 / 3, 1.0 / 3, 1.0 / 3}, {4.0 / 6, 1.0 / 6, 1.0 / 6},
                                   {1.0 / 6, 4.0 / 6, 1.0 / 6}, {1.0 / 6, 1.0 / 6, 4.0 / 6}};
    // centroid first: it is the sample most likely to fail
    static const int order[7] = {3, 0, 1, 2, 4, 5, 6};
    for (int i : order) {
        if (i == skipEdge) continue;
        const Vec3 p = W[i][0] * a + W[i][1] * b + W[i][2] * c;
        Vec3 g;
        const double f = std::abs(puller.phiAndGradient(p, g));
        if (!std::isfinite(f) || f > maxDist * g.length()) return false;
    }
    return true;
}

/// True unless triangle (a, b, c)'s normal points against grad phi at its centroid (n . grad phi < 0). The
/// meshes are oriented outward, where phi rises: a triangle facing the other way is a patch of the surface
/// turned inside out, which the fold checks between neighbours miss when the turn is spread over several
/// edges. One sample.
inline bool triangle_faces_out(const IsoPuller& puller, const Vec3& a, const Vec3& b, const Vec3& c)
{
    Vec3 g;
    puller.phiAndGradient((a + b + c) / 3.0, g);
    return !((b - a).cross(c - a).dot(g) < 0.0);
}

/// The same for alive triangle t of the editor.
inline bool triangle_near_surface(const IsoPuller& puller, const MeshEditor& ed, int t, double maxDist)
{
    const Tri& tri = ed.tris[t];
    return triangle_near_surface(puller, ed.points[tri[0]], ed.points[tri[1]], ed.points[tri[2]], maxDist);
}

} // namespace detail
} // namespace vdb_isofit
