#pragma once
/// @file iso_pull.h
/// Sampling of a level's normalized field for the base-mesh stages (improve, coarsen): trilinear phi and
/// its gradient, the Newton pull-back onto {phi = 0}, and the first-order face-sample error test.
/// Internal (namespace detail).

#include "vdb_isofit/mesh_edit.h"

#include <openvdb/openvdb.h>
#include <openvdb/tools/Interpolation.h>

#include <cmath>

namespace vdb_isofit {
namespace detail {

/// Newton pull-back onto {phi = 0} of trilinear phi: p -= phi g / |g|^2, gradient by central differences
/// of the trilinear field with a half-voxel step, each step clamped to half a voxel.
class IsoPuller
{
public:
    explicit IsoPuller(const openvdb::FloatGrid& grid)
        : mGrid(grid), mAcc(grid.getConstAccessor()), mVoxel(grid.voxelSize()[0])
    {
    }
    double voxel() const { return mVoxel; }
    /// Trilinear phi at world point w.
    double phi(const Vec3& w) const
    {
        return openvdb::tools::BoxSampler::sample(mAcc, mGrid.worldToIndex(w));
    }
    /// Trilinear phi (the BoxSampler convention: samples at integer index coordinates) and its analytic
    /// gradient inside the cell, from one fetch of the cell's 8 corners; gradient in world units.
    double phiAndGradient(const Vec3& w, Vec3& gradWorld) const
    {
        const Vec3 p = mGrid.worldToIndex(w);
        const openvdb::Coord c(int(std::floor(p[0])), int(std::floor(p[1])), int(std::floor(p[2])));
        const double fx = p[0] - c[0], fy = p[1] - c[1], fz = p[2] - c[2];
        double v[2][2][2];
        for (int i = 0; i < 2; ++i)
            for (int j = 0; j < 2; ++j)
                for (int k = 0; k < 2; ++k) v[i][j][k] = mAcc.getValue(c.offsetBy(i, j, k));
        auto lerp = [](double a, double b, double t) { return a + (b - a) * t; };
        double vx[2];
        // along z first
        double e[2][2];
        for (int i = 0; i < 2; ++i)
            for (int j = 0; j < 2; ++j) e[i][j] = lerp(v[i][j][0], v[i][j][1], fz);
        for (int i = 0; i < 2; ++i) vx[i] = lerp(e[i][0], e[i][1], fy);
        const double value = lerp(vx[0], vx[1], fx);
        const double gx = vx[1] - vx[0];
        const double gy = lerp(e[0][1] - e[0][0], e[1][1] - e[1][0], fx);
        double ez[2][2];
        for (int i = 0; i < 2; ++i)
            for (int j = 0; j < 2; ++j) ez[i][j] = v[i][j][1] - v[i][j][0];
        const double gz = lerp(lerp(ez[0][0], ez[0][1], fy), lerp(ez[1][0], ez[1][1], fy), fx);
        gradWorld = mGrid.transform().baseMap()->applyIJT(Vec3(gx, gy, gz), p);
        return value;
    }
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
    const openvdb::FloatGrid& mGrid;
    openvdb::FloatGrid::ConstAccessor mAcc;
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

/// The same for alive triangle t of the editor.
inline bool triangle_near_surface(const IsoPuller& puller, const MeshEditor& ed, int t, double maxDist)
{
    const Tri& tri = ed.tris[t];
    return triangle_near_surface(puller, ed.points[tri[0]], ed.points[tri[1]], ed.points[tri[2]], maxDist);
}

} // namespace detail
} // namespace vdb_isofit
