/// @file relax.cpp
/// Tangential Laplacian smoothing (paper eq. 6), double-buffered and parallel.

#include "vdb_isofit/relax.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/mesh_edit.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

namespace vdb_isofit {

namespace {
constexpr size_t kRelaxGrain = 1024; // a ring walk per vertex: cheap, so large tasks

/// sum over the star of 1/q = S / (4 sqrt 3 A) at x (2D, tangent plane), S the squared edge lengths, A the
/// signed area; +inf when a triangle is not positive. g: its gradient (when not null).
double mean_ratio_energy(double x, double y, const double* px, const double* py, int n, double* gx, double* gy)
{
    constexpr double k = 1.0 / (4.0 * 1.7320508075688772);
    double e = 0.0, dx = 0.0, dy = 0.0;
    for (int i = 0; i < n; ++i) {
        const int j = i + 1 == n ? 0 : i + 1;
        const double ax = px[i] - x, ay = py[i] - y, bx = px[j] - x, by = py[j] - y;
        const double A = 0.5 * (ax * by - ay * bx);
        if (!(A > 0)) return std::numeric_limits<double>::infinity();
        const double cx = px[j] - px[i], cy = py[j] - py[i];
        const double S = ax * ax + ay * ay + bx * bx + by * by + cx * cx + cy * cy;
        e += k * S / A;
        if (gx) {
            // dS/dx = -2(a - x) - 2(b - x); dA/dx = 0.5 (a.y - b.y, b.x - a.x)
            const double sX = -2.0 * (ax + bx), sY = -2.0 * (ay + by);
            const double aX = 0.5 * (py[i] - py[j]), aY = 0.5 * (px[j] - px[i]);
            dx += k * (sX * A - S * aX) / (A * A);
            dy += k * (sY * A - S * aY) / (A * A);
        }
    }
    if (gx) {
        *gx = dx;
        *gy = dy;
    }
    return e;
}

/// The shape step of one vertex: a backtracking step down the energy's gradient in the tangent plane of
/// n, at most damping x the mean ring edge length. Returns the displacement (zero when no step lowers it, or
/// when a triangle of the star turns from n by more than acos(creaseCos)).
Vec3 mean_ratio_move(const Vec3& p, const Vec3& n, const std::vector<Vec3>& points, const int* ring, int count,
                     double damping, double creaseCos)
{
    if (count < 3 || !(n.lengthSqr() > 0)) return Vec3(0.0);
    Vec3 t1 = std::abs(n.x()) < 0.9 ? Vec3(1, 0, 0) : Vec3(0, 1, 0);
    t1 = t1 - t1.dot(n) * n;
    t1.normalize();
    const Vec3 t2 = n.cross(t1);
    double px[64], py[64];
    if (count > 64) return Vec3(0.0); // (a star that large does not occur in a fitted mesh: it stays put)
    double len = 0.0;
    for (int i = 0; i < count; ++i) {
        const Vec3 d = points[ring[i]] - p;
        px[i] = d.dot(t1);
        py[i] = d.dot(t2);
        len += std::sqrt(px[i] * px[i] + py[i] * py[i]);
        const Vec3 fn = d.cross(points[ring[i + 1 == count ? 0 : i + 1]] - p);
        const double fl = fn.length();
        if (fl > 0 && fn.dot(n) < creaseCos * fl) return Vec3(0.0); // a crease: the tangent plane is no guide
    }
    len /= count;
    double gx = 0, gy = 0;
    const double e0 = mean_ratio_energy(0, 0, px, py, count, &gx, &gy);
    const double gl = std::sqrt(gx * gx + gy * gy);
    if (!std::isfinite(e0) || !(gl > 0)) return Vec3(0.0);
    double s = damping * len;
    for (int k = 0; k < 8; ++k, s *= 0.5) {
        const double x = -s * gx / gl, y = -s * gy / gl;
        // Armijo: at least a tenth of the first-order decrease
        if (mean_ratio_energy(x, y, px, py, count, nullptr, nullptr) < e0 - 0.1 * s * gl) return x * t1 + y * t2;
    }
    return Vec3(0.0);
}
} // namespace

RelaxStats relax(const Mesh& mesh, const Adjacency& adj, std::vector<Vec3>& points, const RelaxOptions& options,
                 const std::vector<unsigned char>* fixed)
{
    if (!(options.damping > 0.0 && options.damping <= 1.0))
        throw OptionError("relaxation damping must be in (0, 1], got " + std::to_string(options.damping));
    if (options.iterations < 1) throw OptionError("relaxation iterations must be >= 1");
    if (options.shapeSteps < 0) throw OptionError("relaxation shapeSteps must be >= 0");
    if (!(options.shapeMaxTurnDegrees > 0.0 && options.shapeMaxTurnDegrees <= 180.0))
        throw OptionError("relaxation shapeMaxTurnDegrees must be in (0, 180]");
    const size_t n = points.size();
    if (fixed && fixed->size() != n) throw InternalError("relax: fixed mask size does not match the mesh");

    // The vertices that move (all, or those not fixed): only they need a normal and a new position, so a
    // relaxation of a small neighbourhood costs that neighbourhood (and adj needs only their rings).
    std::vector<int> freeList;
    if (fixed) {
        for (size_t v = 0; v < n; ++v)
            if (!(*fixed)[v]) freeList.push_back(int(v));
    }
    const std::vector<int>* subset = fixed ? &freeList : nullptr;
    const size_t m = fixed ? freeList.size() : n;

    RelaxStats st;
    std::vector<Vec3> next(m);
    std::vector<double> moved(m, 0.0);
    const int steps = options.iterations + options.shapeSteps;
    const double creaseCos = std::cos(options.shapeMaxTurnDegrees * detail::kPi / 180.0);
    for (int it = 0; it < steps; ++it) {
        const bool shape = it >= options.iterations;
        const std::vector<Vec3> normals = vertex_normals(mesh, adj, points, options.normals, nullptr, subset);
        tbb::parallel_for(tbb::blocked_range<size_t>(0, m, kRelaxGrain), [&](const tbb::blocked_range<size_t>& r) {
            for (size_t j = r.begin(); j != r.end(); ++j) {
                const size_t v = subset ? size_t(freeList[j]) : j;
                const int b = adj.offset[v], e = adj.offset[v + 1];
                next[j] = points[v];
                moved[j] = 0.0;
                if (e == b) continue;
                if (shape) {
                    const Vec3 d = mean_ratio_move(points[v], normals[v], points, adj.ring.data() + b, e - b,
                                                   options.damping, creaseCos);
                    next[j] = points[v] + d;
                    moved[j] = d.length();
                    continue;
                }
                Vec3 lap(0.0);
                for (int k = b; k < e; ++k) lap += points[adj.ring[k]];
                lap = lap / double(e - b) - points[v];
                const Vec3& nv = normals[v];
                const Vec3 t = lap - lap.dot(nv) * nv; // eq. 6 (nv is zero only on degenerate rings)
                next[j] = points[v] + options.damping * t;
                moved[j] = options.damping * t.length();
            }
        });
        // Every new position depends only on the old ones (double buffer); write back after the sweep.
        if (subset) {
            for (size_t j = 0; j < m; ++j) points[freeList[j]] = next[j];
        } else {
            points.swap(next);
        }
        double sum = 0.0, mx = 0.0;
        for (double d : moved) { // serial: order-independent result (fixed vertices add exactly 0)
            sum += d;
            mx = std::max(mx, d);
        }
        st.meanDisplacement = n ? sum / double(n) : 0.0;
        st.maxDisplacement = mx;
        st.iterations = it + 1;
    }
    return st;
}

RelaxStats relax(Mesh& mesh, const RelaxOptions& options)
{
    const Adjacency adj = Adjacency::build(mesh);
    return relax(mesh, adj, mesh.points, options, nullptr);
}

} // namespace vdb_isofit
