/// @file refine.cpp
/// Error-driven marking (parallel) and red-green splitting (serial) of paper section 4.3.

#include "vdb_isofit/refine.h"

#include "vdb_isofit/errors.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <string>

namespace vdb_isofit {

namespace {
constexpr size_t kTriangleGrain = 256; // 7 distance samples per triangle

/// Max |d^l| over the face samples of triangle t, or (when `screen` > 0) any value <= screen once every
/// sample's first-order distance |phi|/|grad phi| is below screen/2: near S^l the first-order distance is
/// within a few percent of d^l, so such a triangle cannot exceed `screen`, and the exact (costlier) d^l is
/// only evaluated where the answer could be yes.
double triangle_error(const Mesh& mesh, int t, const LevelField::Sampler& smp, double screen = 0.0)
{
    const Tri& tri = mesh.triangles[t];
    const Vec3& a = mesh.points[tri[0]];
    const Vec3& b = mesh.points[tri[1]];
    const Vec3& c = mesh.points[tri[2]];
    if (screen > 0.0) {
        double fo = 0.0;
        for (const auto& w : face_sample_weights())
            fo = std::max(fo, std::abs(first_order_distance(smp, w[0] * a + w[1] * b + w[2] * c)));
        if (fo < 0.5 * screen) return fo;
    }
    double err = 0.0;
    for (const auto& w : face_sample_weights())
        err = std::max(err, std::abs(smp.distance(w[0] * a + w[1] * b + w[2] * c)));
    return err;
}

double mean_edge(const Mesh& mesh, int t)
{
    const Tri& tri = mesh.triangles[t];
    const Vec3& a = mesh.points[tri[0]];
    const Vec3& b = mesh.points[tri[1]];
    const Vec3& c = mesh.points[tri[2]];
    return ((a - b).length() + (b - c).length() + (c - a).length()) / 3.0;
}
} // namespace

const std::vector<std::array<double, 3>>& face_sample_weights()
{
    static const std::vector<std::array<double, 3>> w = {
        {0.5, 0.5, 0.0}, {0.0, 0.5, 0.5}, {0.5, 0.0, 0.5},                         // edge midpoints
        {1.0 / 3, 1.0 / 3, 1.0 / 3},                                               // centroid
        {4.0 / 6, 1.0 / 6, 1.0 / 6}, {1.0 / 6, 4.0 / 6, 1.0 / 6}, {1.0 / 6, 1.0 / 6, 4.0 / 6}, // inner points
    };
    return w;
}

std::vector<int> mark_for_refinement(const Mesh& mesh, const LevelField& field, const RefineOptions& options,
                                     RefineStats* stats)
{
    const size_t nt = mesh.triangles.size();
    std::vector<int> marked;
    if (options.uniform) {
        marked.resize(nt);
        for (size_t t = 0; t < nt; ++t) marked[t] = int(t);
        if (stats) {
            stats->leafTriangles = nt;
            stats->marked = nt;
        }
        return marked;
    }
    // 0 = keep, 1 = split, 2 = above epsilon but too small to split
    std::vector<unsigned char> flag(nt, 0);
    std::vector<double> err(nt, 0.0);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nt, kTriangleGrain), [&](const tbb::blocked_range<size_t>& r) {
        const LevelField::Sampler smp(field);
        for (size_t t = r.begin(); t != r.end(); ++t) {
            err[t] = triangle_error(mesh, int(t), smp, options.epsilon);
            if (err[t] > options.epsilon) flag[t] = mean_edge(mesh, int(t)) < 2.0 * options.minEdge ? 2 : 1;
        }
    });
    size_t blocked = 0;
    double mx = 0.0;
    for (size_t t = 0; t < nt; ++t) {
        mx = std::max(mx, err[t]);
        if (flag[t] == 1) marked.push_back(int(t));
        else if (flag[t] == 2) ++blocked;
    }
    if (stats) {
        stats->leafTriangles = nt;
        stats->marked = marked.size();
        stats->blockedByMinEdge = blocked;
        stats->maxSampleError = mx;
    }
    return marked;
}

RefineStats refine(Hierarchy& hierarchy, const LevelField& field, const RefineOptions& options,
                   const std::vector<int>* premarked)
{
    if (!options.uniform && !(options.epsilon > 0.0))
        throw OptionError("refinement epsilon must be > 0 world units, got " + std::to_string(options.epsilon));
    if (!(options.minEdge >= 0.0)) throw OptionError("refinement minimum edge must be >= 0 world units");
    check_options(options.projection);
    RefineStats st;
    std::vector<int> ownMarks;
    if (!premarked) ownMarks = mark_for_refinement(hierarchy.mesh(), field, options, &st);
    else {
        st.leafTriangles = hierarchy.mesh().triangleCount();
        st.marked = premarked->size();
    }
    const std::vector<int>& marked = premarked ? *premarked : ownMarks;
    if (!marked.empty()) {
        st.split = options.uniform ? hierarchy.splitAll() : hierarchy.split(marked);
        const std::vector<int> fresh = hierarchy.newVertices();
        if (!fresh.empty()) {
            const Mesh& mesh = hierarchy.mesh();
            const Adjacency adj = Adjacency::build(mesh);
            st.projection = project(mesh, adj, field, hierarchy.points(), options.projection, &fresh);
        }
    }
    st.trianglesAfter = hierarchy.mesh().triangles.size();
    return st;
}

SurfaceError surface_error(const Mesh& mesh, const LevelField& field, double threshold)
{
    const size_t nt = mesh.triangles.size();
    const size_t ns = face_sample_weights().size();
    std::vector<double> sum(nt, 0.0), mx(nt, 0.0);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nt, kTriangleGrain), [&](const tbb::blocked_range<size_t>& r) {
        const LevelField::Sampler smp(field);
        for (size_t t = r.begin(); t != r.end(); ++t) {
            const Tri& tri = mesh.triangles[t];
            const Vec3& a = mesh.points[tri[0]];
            const Vec3& b = mesh.points[tri[1]];
            const Vec3& c = mesh.points[tri[2]];
            for (const auto& w : face_sample_weights()) {
                const double d = std::abs(smp.distance(w[0] * a + w[1] * b + w[2] * c));
                sum[t] += d;
                mx[t] = std::max(mx[t], d);
            }
        }
    });
    SurfaceError e;
    e.samples = nt * ns;
    double total = 0.0;
    for (size_t t = 0; t < nt; ++t) {
        total += sum[t];
        e.max = std::max(e.max, mx[t]);
        if (threshold > 0.0 && mx[t] > threshold) ++e.trianglesAbove;
    }
    e.mean = e.samples ? total / double(e.samples) : 0.0;
    return e;
}

} // namespace vdb_isofit
