/// @file project.cpp
/// Vertex normals and the ray/iso-surface intersection of paper section 4.1.

#include "vdb_isofit/project.h"

#include "vdb_isofit/errors.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <string>

namespace vdb_isofit {

namespace {

// Grain sizes: a vertex costs a few dozen trilinear samples (projection) or one ring walk (normals);
// a few hundred vertices per task keeps the scheduling overhead small and the load balanced.
constexpr size_t kProjectGrain = 128;
constexpr size_t kNormalGrain = 512;

/// cot of the angle at o in the triangle (o, a, b); 0 for a degenerate corner (no information there).
inline double cot_at(const Vec3& o, const Vec3& a, const Vec3& b)
{
    const Vec3 u = a - o, w = b - o;
    const double s = u.cross(w).length();
    if (!(s > 1e-300)) return 0.0;
    return u.dot(w) / s;
}

struct VertexResult
{
    Vec3 pos;
    double move = 0.0;
    signed char kase = -1; // 0..3 for (a)..(d); -1 not considered
    bool failed = false;
    bool fallback = false; // found only in the opposite direction
    bool walked = false;   // placed by the nearest-point walk
};

/// March from p (where phi is fp) along dir (unit) up to tMax in steps dt; return true and the crossing in `out` when a
/// crossing with the wanted orientation is found: rising (phi from <0 to >=0) when `rising`, else falling.
bool find_crossing(const LevelField::Sampler& smp, const Vec3& p, double fp, const Vec3& dir, bool rising,
                   double dt, double tMax, double tol, int maxIter, Vec3& out)
{
    double ta = 0.0;
    double fa = fp; // phi(p), known to the caller
    if (fa == 0.0) {
        out = p;
        return true;
    }
    const int steps = std::max(1, int(std::ceil(tMax / dt)));
    for (int i = 1; i <= steps; ++i) {
        const double tb = std::min(tMax, i * dt);
        const double fb = smp.phi(p + tb * dir);
        const bool hit = rising ? (fa < 0.0 && fb >= 0.0) : (fa > 0.0 && fb <= 0.0);
        if (hit) {
            if (fb == 0.0) {
                out = p + tb * dir;
                return true;
            }
            // Illinois regula falsi on [ta, tb]: superlinear on the smooth cubic that trilinear phi is
            // along a ray inside a cell, and it never leaves the bracket (unlike Newton).
            double a = ta, b = tb, ga = fa, gb = fb;
            int side = 0;
            double c = 0.5 * (a + b);
            for (int it = 0; it < maxIter && (b - a) > tol; ++it) {
                c = (a * gb - b * ga) / (gb - ga);
                if (!(c > a && c < b)) c = 0.5 * (a + b); // rounding: fall back to bisection
                const double gc = smp.phi(p + c * dir);
                if (gc == 0.0) {
                    a = b = c;
                    break;
                }
                if ((gc < 0.0) == (ga < 0.0)) {
                    a = c;
                    ga = gc;
                    if (side == -1) gb *= 0.5;
                    side = -1;
                } else {
                    b = c;
                    gb = gc;
                    if (side == +1) ga *= 0.5;
                    side = +1;
                }
            }
            // The crossing lies in [a, b] (width <= tol, or a == b); take the regula-falsi estimate.
            double t = (a == b) ? a : (a * gb - b * ga) / (gb - ga);
            if (!(t >= a && t <= b)) t = 0.5 * (a + b);
            out = p + t * dir;
            return true;
        }
        ta = tb;
        fa = fb;
    }
    return false;
}

} // namespace

void ProjectStats::accumulate(const ProjectStats& o)
{
    const size_t n = projected + o.projected;
    meanMove = n ? (meanMove * double(projected) + o.meanMove * double(o.projected)) / double(n) : 0.0;
    considered += o.considered;
    projected = n;
    failed += o.failed;
    for (int i = 0; i < 4; ++i) cases[i] += o.cases[i];
    curvatureNormals += o.curvatureNormals;
    oppositeDirection += o.oppositeDirection;
    walked += o.walked;
    maxMove = std::max(maxMove, o.maxMove);
}

void check_options(const ProjectOptions& o)
{
    if (!(o.stepVoxels > 0.0 && o.stepVoxels <= 1.0))
        throw OptionError("projection step must be in (0, 1] voxels, got " + std::to_string(o.stepVoxels));
    if (!(o.maxDistanceVoxels > 0.0))
        throw OptionError("projection bound must be > 0 voxels, got " + std::to_string(o.maxDistanceVoxels));
    if (!(o.toleranceVoxels > 0.0 && o.toleranceVoxels <= 0.01))
        throw OptionError("projection tolerance must be in (0, 0.01] voxels, got " +
                          std::to_string(o.toleranceVoxels));
    if (o.maxRefineIterations < 1) throw OptionError("projection iterations must be >= 1");
    if (!(o.fallbackRadiusVoxels >= 0.0))
        throw OptionError("projection fallback radius must be >= 0 voxels, got " +
                          std::to_string(o.fallbackRadiusVoxels));
    if (!(o.normals.minCosToFaceNormal >= 0.0 && o.normals.minCosToFaceNormal <= 1.0))
        throw OptionError("normals.minCosToFaceNormal must be in [0, 1]");
    if (!(o.normals.minRelativeCurvature >= 0.0))
        throw OptionError("normals.minRelativeCurvature must be >= 0");
}

std::vector<Vec3> vertex_normals(const Mesh& mesh, const Adjacency& adj, const std::vector<Vec3>& points,
                                 const NormalOptions& options, size_t* curvatureUsed,
                                 const std::vector<int>* subset)
{
    const size_t n = points.size();
    if (adj.offset.size() != n + 1)
        throw InternalError("vertex_normals: adjacency does not match the mesh (rebuild it after a split)");
    (void)mesh;
    std::vector<Vec3> normals(n, Vec3(0.0));
    const size_t m = subset ? subset->size() : n;
    std::vector<unsigned char> used(m, 0);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, m, kNormalGrain), [&](const tbb::blocked_range<size_t>& r) {
        for (size_t j = r.begin(); j != r.end(); ++j) {
            const size_t v = subset ? size_t((*subset)[j]) : j;
            const int b = adj.offset[v], e = adj.offset[v + 1], k = e - b;
            if (k < 3) continue;
            const Vec3& pv = points[v];
            Vec3 face(0.0), kappa(0.0);
            double sumW = 0.0, sumEdge = 0.0;
            // Ring neighbours i-1, i, i+1 (cyclic) walked without a division per step.
            int iPrev = k - 1;
            for (int i = 0; i < k; ++i) {
                const int iNext = i + 1 == k ? 0 : i + 1;
                const Vec3& pw = points[adj.ring[b + i]];
                const Vec3& pPrev = points[adj.ring[b + iPrev]];
                const Vec3& pNext = points[adj.ring[b + iNext]];
                iPrev = i;
                face += (pw - pv).cross(pNext - pv);
                // Eq. 4: the angles opposite edge (v, w) sit at the previous and next ring vertices.
                const double w = cot_at(pPrev, pv, pw) + cot_at(pNext, pv, pw);
                kappa += w * (pv - pw);
                sumW += std::abs(w);
                sumEdge += (pw - pv).length();
            }
            const double fl = face.length();
            if (!(fl > 0.0)) continue;
            face /= fl;
            Vec3 nv = face;
            if (options.curvatureNormal) {
                const double kl = kappa.length();
                const double scale = sumW * (sumEdge / k);
                if (kl > options.minRelativeCurvature * scale && kl > 0.0) {
                    // kappa points out on convex and in on concave regions: orient it by the face normal,
                    // and distrust it where it strays far from the face normal (irregular rings).
                    const double c = kappa.dot(face) / kl;
                    if (std::abs(c) >= options.minCosToFaceNormal) {
                        nv = (c >= 0.0 ? 1.0 : -1.0) * kappa / kl;
                        used[j] = 1;
                    }
                }
            }
            normals[v] = nv;
        }
    });
    if (curvatureUsed) {
        size_t c = 0;
        for (unsigned char u : used) c += u;
        *curvatureUsed = c;
    }
    return normals;
}

double first_order_distance(const LevelField::Sampler& sampler, const Vec3& p)
{
    Vec3 grad;
    const double f = sampler.phiAndGradient(p, grad);
    const double g = grad.length();
    if (!(g > 0.0)) return f == 0.0 ? 0.0 : (f > 0 ? 1e30 : -1e30);
    return f / g;
}

ProjectStats project(const Mesh& mesh, const Adjacency& adj, const LevelField& field,
                     std::vector<Vec3>& points, const ProjectOptions& options, const std::vector<int>* subset,
                     std::vector<int>* failedVertices, std::vector<int>* walkedVertices)
{
    if (failedVertices) failedVertices->clear();
    if (walkedVertices) walkedVertices->clear();
    check_options(options);
    if (!field.phi) throw InternalError("project: level has no phi grid (a bug)");
    const size_t n = points.size();
    size_t curvatureUsed = 0;
    const std::vector<Vec3> normals = vertex_normals(mesh, adj, points, options.normals, &curvatureUsed, subset);

    const double h = field.voxelSize;
    const double dt = options.stepVoxels * h;
    const double tMax = options.maxDistanceVoxels * h;
    const double tol = options.toleranceVoxels * h;
    const double radius = options.fallbackRadiusVoxels * h;

    const size_t m = subset ? subset->size() : n;
    std::vector<VertexResult> results(m);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, m, kProjectGrain), [&](const tbb::blocked_range<size_t>& r) {
        const LevelField::Sampler smp(field);
        for (size_t i = r.begin(); i != r.end(); ++i) {
            const size_t v = subset ? size_t((*subset)[i]) : i;
            VertexResult& res = results[i];
            const Vec3 p = points[v];
            res.pos = p;
            const Vec3& nv = normals[v];
            if (nv.lengthSqr() == 0.0) { // unreferenced or degenerate ring: nowhere to go
                res.failed = true;
                continue;
            }
            Vec3 gphi;
            const double f = smp.phiAndGradient(p, gphi);
            {
                // Already on S^l (to the tolerance): nothing to search for. This also keeps a vertex on a
                // fold or a sub-voxel feature, whose normal may disagree with the local sheet, in place.
                const double gl = gphi.length();
                if (f == 0.0 || (gl > 0.0 && std::abs(f) / gl < 0.5 * tol)) {
                    res.kase = static_cast<signed char>(f > 0.0 ? 0 : 1);
                    continue;
                }
            }
            Vec3 g = field.distance ? smp.distanceGradient(p) : gphi;
            const bool aligned = nv.dot(g) >= 0.0;
            const bool outside = f > 0.0;
            // Fig. 7: (a) outside+aligned -> along -n; (b),(c),(d) -> along +n.
            res.kase = static_cast<signed char>(aligned ? (outside ? 0 : 1) : (outside ? 3 : 2));
            const bool alongNormal = !(outside && aligned);
            const Vec3 dir = alongNormal ? nv : -nv;
            Vec3 q;
            // Along +n the right sheet is crossed from inside to outside (rising phi), along -n falling.
            bool found = find_crossing(smp, p, f, dir, alongNormal, dt, tMax, tol, options.maxRefineIterations, q);
            if (!found && options.tryOppositeDirection) {
                // The case choice rests on the sign of <n, g>, and g is noise where phi is flat (air or
                // material far from S^l in a noisy scan): look the other way along the normal line, still
                // for a crossing whose orientation agrees with n.
                found = find_crossing(smp, p, f, -dir, !alongNormal, dt, tMax, tol, options.maxRefineIterations, q);
                res.fallback = found;
            }
            if (!found && radius > 0.0 && smp.surfaceFoot(p, radius, q)) {
                // Second route (thin features): the nearest point of S^l, on a sheet facing the vertex's
                // way; the walk's steps follow grad phi, so within the radius it stays on this side.
                const Vec3 gq = smp.phiGradient(q);
                found = gq.dot(nv) > 0.0;
                res.walked = found;
            }
            if (found) {
                res.pos = q;
                res.move = (q - p).length();
            } else {
                res.failed = true;
            }
        }
    });

    // Serial write-back and reduction in vertex order: deterministic for any thread count.
    ProjectStats st;
    st.considered = m;
    st.curvatureNormals = curvatureUsed;
    double sum = 0.0;
    for (size_t i = 0; i < m; ++i) {
        const size_t v = subset ? size_t((*subset)[i]) : i;
        const VertexResult& res = results[i];
        if (res.kase >= 0) ++st.cases[int(res.kase)];
        if (res.fallback) ++st.oppositeDirection;
        if (res.walked) {
            ++st.walked;
            if (walkedVertices) walkedVertices->push_back(int(v));
        }
        if (res.failed) {
            ++st.failed;
            if (failedVertices) failedVertices->push_back(int(v));
            continue;
        }
        points[v] = res.pos;
        ++st.projected;
        sum += res.move;
        st.maxMove = std::max(st.maxMove, res.move);
    }
    st.meanMove = st.projected ? sum / double(st.projected) : 0.0;
    return st;
}

ProjectStats project(Mesh& mesh, const LevelField& field, const ProjectOptions& options)
{
    const Adjacency adj = Adjacency::build(mesh);
    return project(mesh, adj, field, mesh.points, options, nullptr);
}

} // namespace vdb_isofit
