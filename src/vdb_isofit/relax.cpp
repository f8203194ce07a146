/// @file relax.cpp
/// Tangential Laplacian smoothing (paper eq. 6), double-buffered and parallel.

#include "vdb_isofit/relax.h"

#include "vdb_isofit/errors.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <string>

namespace vdb_isofit {

namespace {
constexpr size_t kRelaxGrain = 1024; // a ring walk per vertex: cheap, so large tasks
}

RelaxStats relax(const Mesh& mesh, const Adjacency& adj, std::vector<Vec3>& points, const RelaxOptions& options,
                 const std::vector<unsigned char>* fixed)
{
    if (!(options.damping > 0.0 && options.damping <= 1.0))
        throw OptionError("relaxation damping must be in (0, 1], got " + std::to_string(options.damping));
    if (options.iterations < 1) throw OptionError("relaxation iterations must be >= 1");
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
    for (int it = 0; it < options.iterations; ++it) {
        const std::vector<Vec3> normals = vertex_normals(mesh, adj, points, options.normals, nullptr, subset);
        tbb::parallel_for(tbb::blocked_range<size_t>(0, m, kRelaxGrain), [&](const tbb::blocked_range<size_t>& r) {
            for (size_t j = r.begin(); j != r.end(); ++j) {
                const size_t v = subset ? size_t(freeList[j]) : j;
                const int b = adj.offset[v], e = adj.offset[v + 1];
                next[j] = points[v];
                moved[j] = 0.0;
                if (e == b) continue;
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
