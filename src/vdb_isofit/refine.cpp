/// @file refine.cpp
/// Error-driven marking (parallel) and red-green splitting (serial) of paper section 4.3.

#include "vdb_isofit/refine.h"

#include "vdb_isofit/errors.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <cstring>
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

namespace {
constexpr uint32_t kNoKey = ~uint32_t(0);

size_t triple_slot(const Tri& t, size_t mask)
{
    const uint64_t h = (uint64_t(uint32_t(t[0])) * 0x9E3779B97F4A7C15ull) ^
                       (uint64_t(uint32_t(t[1])) * 0xC2B2AE3D27D4EB4Full) ^
                       (uint64_t(uint32_t(t[2])) * 0x165667B19E3779F9ull);
    return size_t(h >> 17) & mask;
}

/// Cached error of triangle tri (vertex order as stored), or false.
bool cache_find(const MarkCache& c, const Tri& tri, double& err)
{
    if (c.keys.empty()) return false;
    for (size_t i = triple_slot(tri, c.mask);; i = (i + 1) & c.mask) {
        const uint32_t* k = &c.keys[3 * i];
        if (k[0] == kNoKey) return false;
        if (k[0] == uint32_t(tri[0]) && k[1] == uint32_t(tri[1]) && k[2] == uint32_t(tri[2])) {
            err = c.errors[i];
            return true;
        }
    }
}

bool same_bits(const Vec3& a, const Vec3& b) { return std::memcmp(&a, &b, sizeof(Vec3)) == 0; }
} // namespace

std::vector<int> mark_for_refinement(const Mesh& mesh, const LevelField& field, const RefineOptions& options,
                                     RefineStats* stats, MarkCache* cache)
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
    const bool useCache = cache && cache->field == &field && cache->screen == options.epsilon;
    const size_t np = useCache ? cache->points.size() : 0;
    std::vector<unsigned char> hit(useCache ? nt : 0, 0);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nt, kTriangleGrain), [&](const tbb::blocked_range<size_t>& r) {
        const LevelField::Sampler smp(field);
        for (size_t t = r.begin(); t != r.end(); ++t) {
            const Tri& tri = mesh.triangles[t];
            bool cached = false;
            if (useCache && size_t(tri[0]) < np && size_t(tri[1]) < np && size_t(tri[2]) < np &&
                same_bits(mesh.points[tri[0]], cache->points[tri[0]]) &&
                same_bits(mesh.points[tri[1]], cache->points[tri[1]]) &&
                same_bits(mesh.points[tri[2]], cache->points[tri[2]]))
                cached = cache_find(*cache, tri, err[t]);
            if (cached) hit[t] = 1;
            else err[t] = triangle_error(mesh, int(t), smp, options.epsilon);
            if (err[t] > options.epsilon) flag[t] = mean_edge(mesh, int(t)) < 2.0 * options.minEdge ? 2 : 1;
        }
    });
    if (cache) {
        // This marking's errors for the next one (serial inserts: the table's contents, and so every later
        // lookup, do not depend on the thread count).
        MarkCache& c = *cache;
        c.reused = 0;
        for (unsigned char x : hit) c.reused += x;
        c.field = &field;
        c.screen = options.epsilon;
        c.points = mesh.points;
        size_t slots = 1024;
        while (slots < 2 * nt) slots *= 2;
        c.mask = slots - 1;
        c.keys.assign(3 * slots, kNoKey);
        c.errors.assign(slots, 0.0);
        for (size_t t = 0; t < nt; ++t) {
            const Tri& tri = mesh.triangles[t];
            size_t i = triple_slot(tri, c.mask);
            while (c.keys[3 * i] != kNoKey) i = (i + 1) & c.mask;
            c.keys[3 * i] = uint32_t(tri[0]);
            c.keys[3 * i + 1] = uint32_t(tri[1]);
            c.keys[3 * i + 2] = uint32_t(tri[2]);
            c.errors[i] = err[t];
        }
    }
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
            const Adjacency adj = Adjacency::build(mesh, fresh); // their rings only
            st.projection = project(mesh, adj, field, hierarchy.points(), options.projection, &fresh);
        }
    }
    st.trianglesAfter = hierarchy.mesh().triangles.size();
    return st;
}

SurfaceError surface_error(const Mesh& mesh, const LevelField& field, double threshold, double firstOrderBelow,
                           double threshold2)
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
                const Vec3 p = w[0] * a + w[1] * b + w[2] * c;
                double d = firstOrderBelow > 0.0 ? std::abs(first_order_distance(smp, p)) : firstOrderBelow;
                if (!(d < firstOrderBelow)) d = std::abs(smp.distance(p));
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
        const Tri& tri = mesh.triangles[t];
        const double a = 0.5 * (mesh.points[tri[1]] - mesh.points[tri[0]]).cross(mesh.points[tri[2]] - mesh.points[tri[0]]).length();
        e.area += a;
        if (threshold2 > 0.0 && mx[t] > threshold2) e.areaAbove2 += a;
    }
    e.mean = e.samples ? total / double(e.samples) : 0.0;
    return e;
}

std::vector<int> worst_marked(const Mesh& mesh, const LevelField& f, const std::vector<int>& marked, size_t keep)
{
    if (marked.size() <= keep) return marked;
    std::vector<double> err(marked.size(), 0.0);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, marked.size(), 256), [&](const tbb::blocked_range<size_t>& r) {
        const LevelField::Sampler smp(f);
        for (size_t i = r.begin(); i != r.end(); ++i) {
            const Tri& t = mesh.triangles[marked[i]];
            double e = 0.0;
            for (const auto& w : face_sample_weights())
                e = std::max(e, std::abs(first_order_distance(
                                    smp, w[0] * mesh.points[t[0]] + w[1] * mesh.points[t[1]] + w[2] * mesh.points[t[2]])));
            err[i] = e;
        }
    });
    std::vector<size_t> order(marked.size());
    for (size_t i = 0; i < order.size(); ++i) order[i] = i;
    std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return err[a] != err[b] ? err[a] > err[b] : a < b; });
    std::vector<int> out;
    out.reserve(keep);
    for (size_t i = 0; i < keep; ++i) out.push_back(marked[order[i]]);
    std::sort(out.begin(), out.end());
    return out;
}

} // namespace vdb_isofit
