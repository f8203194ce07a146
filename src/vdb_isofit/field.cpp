/// @file field.cpp
/// LevelField::Sampler: trilinear sampling of phi^l and d^l at world positions.
///
/// Why the gradient is analytic: the fitting stages intersect rays with S^l of the *trilinear* phi^l, so the
/// gradient they need is the gradient of that same piecewise-trilinear function (exact inside a cell, one
/// stencil fetch), not a finite-difference approximation of it.
///
/// Why there is a local distance fallback: when a level carries no distance grid (DistanceOptions can
/// choose not to build one, see distance.h) the fit still needs d^l near S^l. A few damped Newton steps
/// from the query point along the phi gradient land on the surface foot q (phi(q)=0); |p - q| is, to first
/// order in the distance times the curvature, the distance to S^l, and grad phi at q is its gradient.

#include "vdb_isofit/errors.h"
#include "vdb_isofit/field.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

namespace vdb_isofit {

namespace {

using LeafT = openvdb::FloatTree::LeafNodeType;

/// The 2x2x2 stencil at ijk (same values and layout as BoxSampler::getValues). When the stencil lies inside
/// one leaf (7 in 8 positions per axis) it is read from that leaf's buffer, found once per leaf through
/// the cache; otherwise (leaf borders, tiles) the accessor does it.
template<typename AccT>
inline void stencil(const AccT& acc, LevelField::Sampler::LeafCache& cache, const openvdb::Coord& ijk,
                    float (&v)[2][2][2])
{
    const int x = ijk.x() & 7, y = ijk.y() & 7, z = ijk.z() & 7;
    if (x != 7 && y != 7 && z != 7) {
        const openvdb::Coord origin(ijk.x() & ~7, ijk.y() & ~7, ijk.z() & ~7);
        if (origin != cache.origin) {
            const LeafT* leaf = acc.probeConstLeaf(ijk);
            cache.origin = origin;
            cache.data = leaf ? leaf->buffer().data() : nullptr;
        }
        if (cache.data) {
            const float* d = cache.data + ((x << 6) | (y << 3) | z);
            v[0][0][0] = d[0];
            v[0][0][1] = d[1];
            v[0][1][0] = d[8];
            v[0][1][1] = d[9];
            v[1][0][0] = d[64];
            v[1][0][1] = d[65];
            v[1][1][0] = d[72];
            v[1][1][1] = d[73];
            return;
        }
    }
    openvdb::tools::BoxSampler::getValues(v, acc, ijk);
}

/// Trilinear value (bitwise BoxSampler::sample's) and, when gradIndex is given, the index-space gradient of
/// the cell containing index position p.
template<typename AccT>
inline float trilinear(const AccT& acc, LevelField::Sampler::LeafCache& cache, const openvdb::Vec3d& p,
                       openvdb::Vec3d* gradIndex)
{
    const openvdb::Vec3d fl(std::floor(p[0]), std::floor(p[1]), std::floor(p[2]));
    const openvdb::Vec3d t = p - fl;
    const openvdb::Coord ijk(static_cast<int>(fl[0]), static_cast<int>(fl[1]), static_cast<int>(fl[2]));
    float v[2][2][2];
    stencil(acc, cache, ijk, v);
    const float value = openvdb::tools::BoxSampler::trilinearInterpolation(v, t);
    if (gradIndex) {
        const double u = t[0], w = t[1], s = t[2];
        // d/dx: differences along x, weighted bilinearly in (y, z); likewise for y and z.
        double gx = 0, gy = 0, gz = 0;
        for (int b = 0; b < 2; ++b)
            for (int c = 0; c < 2; ++c) {
                const double wy = b ? w : 1 - w, wz = c ? s : 1 - s;
                gx += (double(v[1][b][c]) - double(v[0][b][c])) * wy * wz;
            }
        for (int a = 0; a < 2; ++a)
            for (int c = 0; c < 2; ++c) {
                const double wx = a ? u : 1 - u, wz = c ? s : 1 - s;
                gy += (double(v[a][1][c]) - double(v[a][0][c])) * wx * wz;
            }
        for (int a = 0; a < 2; ++a)
            for (int b = 0; b < 2; ++b) {
                const double wx = a ? u : 1 - u, wy = b ? w : 1 - w;
                gz += (double(v[a][b][1]) - double(v[a][b][0])) * wx * wy;
            }
        *gradIndex = openvdb::Vec3d(gx, gy, gz);
    }
    return value;
}

/// Nearest point of {phi = 0} near `world` where the Newton walk has no gradient to follow: the nearest sign
/// change on the voxel edges of cubes of growing half-width around the point (on an edge the trilinear phi is
/// linear, so the interpolated crossing lies exactly on S^l), then improved by a damped descent of the distance
/// to `world` over S^l (kept only while it gets nearer). Exact for the lattice search: a cube is grown until the
/// best crossing is nearer than the cube's faces. true and `foot` when a crossing lies within maxWalk. Cost:
/// 8, 64, 512 ... voxel reads (the cubes' half-widths 1, 2, 4, ... voxels), then a few stencil fetches.
bool lattice_foot(const LevelField::Sampler& smp, const Vec3& world, double maxWalk, Vec3& foot)
{
    const openvdb::math::MapBase& map = smp.phiMap();
    const openvdb::Vec3d p = map.applyInverseMap(world);
    const openvdb::Coord c0(int(std::floor(p[0])), int(std::floor(p[1])), int(std::floor(p[2])));
    const double h = smp.field().voxelSize;
    const int maxHalf = int(std::ceil(maxWalk / h)) + 1;
    double best2 = std::numeric_limits<double>::infinity();
    Vec3 bestWorld;
    for (int half = 1;; half *= 2) {
        const int r = std::min(half, maxHalf);
        const openvdb::Coord lo = c0.offsetBy(1 - r), hi = c0.offsetBy(r);
        const int nx = hi.x() - lo.x() + 1, ny = hi.y() - lo.y() + 1, nz = hi.z() - lo.z() + 1;
        // no allocation for cubes up to 16^3 (maxHalf is the walk's reach: band + 1 voxel, 5 by default)
        float stackBuf[16 * 16 * 16];
        std::vector<float> heapBuf;
        float* v = stackBuf;
        if (size_t(nx) * ny * nz > sizeof(stackBuf) / sizeof(float)) {
            heapBuf.resize(size_t(nx) * ny * nz);
            v = heapBuf.data();
        }
        for (int i = 0; i < nx; ++i)
            for (int j = 0; j < ny; ++j)
                for (int k = 0; k < nz; ++k)
                    v[(size_t(i) * ny + j) * nz + k] = smp.phiVoxel(lo.offsetBy(i, j, k));
        auto at = [&](int i, int j, int k) { return v[(size_t(i) * ny + j) * nz + k]; };
        auto consider = [&](int i, int j, int k, int axis, float a, float b) {
            if ((a < 0.0f) == (b < 0.0f)) return;
            const double t = double(a) / (double(a) - double(b));
            openvdb::Vec3d q(lo.x() + i, lo.y() + j, lo.z() + k);
            q[axis] += t;
            const Vec3 w = map.applyMap(q);
            const double d2 = (w - world).lengthSqr();
            if (d2 < best2) {
                best2 = d2;
                bestWorld = w;
            }
        };
        for (int i = 0; i < nx; ++i)
            for (int j = 0; j < ny; ++j)
                for (int k = 0; k < nz; ++k) {
                    const float a = at(i, j, k);
                    if (i + 1 < nx) consider(i, j, k, 0, a, at(i + 1, j, k));
                    if (j + 1 < ny) consider(i, j, k, 1, a, at(i, j + 1, k));
                    if (k + 1 < nz) consider(i, j, k, 2, a, at(i, j, k + 1));
                }
        // every crossing outside the cube is farther than the cube's nearest face
        double inner = std::numeric_limits<double>::infinity();
        for (int a = 0; a < 3; ++a) inner = std::min({inner, p[a] - lo[a], hi[a] - p[a]});
        if (std::sqrt(best2) <= inner * h || r == maxHalf) break;
    }
    if (!(std::sqrt(best2) <= maxWalk)) return false;
    foot = bestWorld;
    // The nearest point of S^l is usually not on an edge: descend |world - x| over S^l from the crossing,
    // each step the tangential part of (world - x) (at most a voxel), pulled back onto S^l by Newton steps
    // (one step is exact where S^l is a plane; a rounded box edge takes a few). Kept while it gets nearer.
    double bestDist = std::sqrt(best2);
    Vec3 x = bestWorld, prevT(0.0);
    double scale = 1.0;  // halved when a step overshoots (the tangential direction reverses) or gets no nearer
    for (int it = 0; it < 16 && scale > 1e-3; ++it) {
        const Vec3 g = smp.phiGradient(x);
        const double gl = g.length();
        if (!(gl > 0.0)) break;
        const Vec3 n = g / gl, r = world - x;
        Vec3 t = r - n * r.dot(n);
        if (t.length() < 1e-4 * h) break;
        if (t.dot(prevT) < 0.0) scale *= 0.5;
        t *= scale;
        const double tl = t.length();
        if (tl > h) t *= h / tl;
        Vec3 y = x + t;
        bool on = false;
        for (int k = 0; k < 8; ++k) {
            Vec3 gy;
            const double f = smp.phiAndGradient(y, gy);
            const double g2 = gy.lengthSqr();
            if (!(g2 > 0.0)) break;
            if (std::abs(f) < 1e-4 * h * std::sqrt(g2)) {
                on = true;
                break;
            }
            Vec3 step = gy * (-f / g2);
            const double len = step.length();
            if (len > h) step *= h / len;
            y += step;
        }
        const double d = (y - world).length();
        if (on && d < bestDist) {
            x = y;
            bestDist = d;
            prevT = t;
        } else {
            scale *= 0.5;
        }
    }
    foot = x;
    return true;
}

/// Local signed distance to {phi = 0} near world (see the file comment); foot receives the surface foot,
/// `reached` (optional) whether the walk reached {phi = 0} within maxWalk (world units). A walk that converges
/// within a voxel is taken as it is; beyond, or when it fails, the lattice search looks for a nearer crossing
/// (latticeSearch false: the walk alone, as walkDistance()).
double local_distance(const LevelField::Sampler& smp, const Vec3& world, Vec3& foot, double maxWalk,
                      bool* reached = nullptr, bool latticeSearch = true)
{
    const LevelField& field = smp.field();
    const double h = field.voxelSize;
    // Steps are limited to one voxel and the walk to maxWalk: the estimate is meant for points near S^l
    // (the fit keeps vertices within ~2 voxels); beyond that it only needs the right sign and to be "far"
    // (the caller clamps it to the band).
    const double maxStep = std::min(h, maxWalk);
    const double tol = 1e-5 * h;
    if (reached) *reached = false;
    foot = world;
    Vec3 g0;
    const double phi0 = smp.phiAndGradient(world, g0); // g0: the first Newton step's gradient, one fetch
    if (phi0 == 0.0) {
        if (reached) *reached = true;
        return 0.0;
    }
    const bool inside = phi0 < 0.0;
    const double sign = inside ? -1.0 : 1.0;
    auto sameSide = [inside](double f) { return f != 0.0 && (f < 0.0) == inside; };

    Vec3 q = world;
    double f = phi0;
    bool converged = false;
    for (int it = 0; it < 32 && !converged; ++it) {
        const Vec3 g = it == 0 ? g0 : smp.phiGradient(q);
        const double g2 = g.lengthSqr();
        if (!(g2 > 0.0)) break;  // flat field: no direction to the surface
        Vec3 step = g * (-f / g2);
        const double len = step.length();
        if (len > maxStep) step *= maxStep / len;
        const Vec3 next = q + step;
        const double fn = smp.phi(next);
        if (!sameSide(fn)) {
            // Reached or crossed S^l: q and next bracket a zero of trilinear phi along the step; a few
            // Illinois (regula falsi) steps find it to well below a thousandth of a voxel (cheaper than
            // bisection: the trilinear segment is a cubic, nearly linear at this scale).
            Vec3 a = q, b = next;
            double fa = f, fb = fn;
            Vec3 m = fn == 0.0 ? next : a;
            int side = 0;
            for (int k = 0; k < 12 && fb != 0.0; ++k) {
                const double t = fa / (fa - fb);
                m = a + (b - a) * t;
                const double fm = smp.phi(m);
                if ((b - a).length() * std::min(t, 1.0 - t) < tol || fm == 0.0) break;
                if (sameSide(fm)) {
                    a = m;
                    fa = fm;
                    if (side == -1) fb *= 0.5;
                    side = -1;
                } else {
                    b = m;
                    fb = fm;
                    if (side == 1) fa *= 0.5;
                    side = 1;
                }
            }
            q = m;
            f = 0.0;
            converged = true;
        } else {
            q = next;
            f = fn;
            converged = len < tol;
        }
        if ((q - world).length() > maxWalk) break;
    }
    foot = q;
    const double walked = (q - world).length();
    if (converged && walked <= (latticeSearch ? std::min(h, maxWalk) : maxWalk)) {
        if (reached) *reached = true;
        return sign * walked;
    }
    // The walk found no surface, or one farther than a voxel: the field is flat (the exact background of a
    // skull-stripped MRI or a label map: every sample equal, no gradient to follow), or the walk was caught in
    // a local extremum of noise, or followed a noisy gradient past a nearer sheet. The surface may still be a
    // fraction of a voxel away (measured on the MRI brain: face samples of a fit lying on S^0 read 3 voxels,
    // the band, over 4.5% of the area, while the nearest crossing was 0.25-0.5 voxel away; inside the tissue,
    // walks that ended 3+ voxels away next to a crossing 1-2 voxels away). The lattice search finds the nearest
    // crossing on voxel edges; both are points of S^l, so the nearer one is kept.
    const bool walkOk = converged && walked <= maxWalk;
    Vec3 latticeFoot;
    if (latticeSearch && lattice_foot(smp, world, walkOk ? walked : maxWalk, latticeFoot) &&
        (!walkOk || (latticeFoot - world).length() < walked)) {
        foot = latticeFoot;
        if (reached) *reached = true;
        return sign * (latticeFoot - world).length();
    }
    if (walkOk) {
        if (reached) *reached = true;
        return sign * walked;
    }
    if (reached) *reached = false;
    if (converged) return sign * walked;
    // No surface within reach (or a flat field): report "at least this far" along the last gradient.
    const Vec3 g = smp.phiGradient(q);
    const double gl = g.length();
    const double rest = gl > 0.0 ? std::abs(f) / gl : maxWalk;
    return sign * std::min(walked + rest, maxWalk);
}

/// The walk of the distance estimate: the band plus a voxel (4 voxels without a band).
double default_walk(const LevelField& field)
{
    return field.bandWidth > 0 ? field.bandWidth + field.voxelSize : 4.0 * field.voxelSize;
}

} // namespace

bool LevelField::Sampler::surfaceFoot(const Vec3& world, double maxWalk, Vec3& foot) const
{
    bool reached = false;
    local_distance(*this, world, foot, maxWalk, &reached);
    return reached;
}

LevelField::Sampler::Sampler(const LevelField& field)
    : mField(&field)
    , mPhiAcc(field.phi ? field.phi->getConstAccessor()
                        : throw InternalError("LevelField::Sampler: level has no phi grid (a bug)"))
    // Without a distance grid the accessor is never used for distances; it points at phi's tree so that
    // the member is always valid.
    , mDistAcc(field.distance ? field.distance->getConstAccessor() : field.phi->getConstAccessor())
    , mPhiMap(field.phi->transform().baseMap().get())
    , mDistMap(field.distance ? field.distance->transform().baseMap().get() : nullptr)
{
}

float LevelField::Sampler::phi(const Vec3& world) const
{
    const openvdb::Vec3d p = mPhiMap->applyInverseMap(world);
    return trilinear(mPhiAcc, mPhiLeaf, p, nullptr);
}

Vec3 LevelField::Sampler::phiGradient(const Vec3& world) const
{
    Vec3 g;
    phiAndGradient(world, g);
    return g;
}

float LevelField::Sampler::phiAndGradient(const Vec3& world, Vec3& gradient) const
{
    const openvdb::Vec3d p = mPhiMap->applyInverseMap(world);
    openvdb::Vec3d g;
    const float value = trilinear(mPhiAcc, mPhiLeaf, p, &g);
    // Chain rule: d phi / d world = J^-T (d phi / d index), J the index-to-world Jacobian.
    gradient = mPhiMap->applyIJT(g, p);
    return value;
}

double LevelField::Sampler::walkDistance(const Vec3& world) const
{
    const double band = mField->bandWidth;
    Vec3 foot;
    const double walk = default_walk(*mField);
    const double d = local_distance(*this, world, foot, walk, nullptr, false);
    return band > 0 ? std::clamp(d, -band, band) : d;
}

double LevelField::Sampler::distance(const Vec3& world) const
{
    const double band = mField->bandWidth;
    if (mField->distance) {
        const openvdb::Vec3d p = mDistMap->applyInverseMap(world);
        const double d = trilinear(mDistAcc, mDistLeaf, p, nullptr);
        return band > 0 ? std::clamp(d, -band, band) : d;
    }
    Vec3 foot;
    const double d = local_distance(*this, world, foot, default_walk(*mField));
    return band > 0 ? std::clamp(d, -band, band) : d;
}

Vec3 LevelField::Sampler::distanceGradient(const Vec3& world) const
{
    Vec3 g;
    if (mField->distance) {
        const openvdb::Vec3d p = mDistMap->applyInverseMap(world);
        openvdb::Vec3d gi;
        trilinear(mDistAcc, mDistLeaf, p, &gi);
        g = mDistMap->applyIJT(gi, p);
    } else {
        Vec3 foot;
        local_distance(*this, world, foot, default_walk(*mField));
        g = phiGradient(foot);
        if (g.lengthSqr() == 0.0) g = phiGradient(world);
    }
    const double len = g.length();
    return len > 0.0 ? g / len : Vec3(0.0);
}

} // namespace vdb_isofit
