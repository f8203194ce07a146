#include "vdb_isofit/mesh.h"

#include "vdb_isofit/errors.h"

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <sstream>

namespace vdb_isofit {

namespace {

// Vertex-to-wedge incidence in CSR form. A wedge of vertex a in triangle (a, b, c) is the pair (b, c):
// walking around a counter-clockwise (seen from outside) goes from b to c. Counting sort by vertex keeps
// this O(triangles) with no per-edge map; it is the common core of Adjacency::build and validate().
struct Wedges
{
    std::vector<int> offset; // size V+1
    std::vector<int> from;   // b
    std::vector<int> to;     // c
    std::vector<int> face;   // triangle
};

bool index_ok(const Tri& t, int n)
{
    return t[0] >= 0 && t[0] < n && t[1] >= 0 && t[1] < n && t[2] >= 0 && t[2] < n;
}

bool repeated(const Tri& t) { return t[0] == t[1] || t[1] == t[2] || t[0] == t[2]; }

// Triangles with an index out of range or a repeated vertex are left out (validate() reports them).
// `wanted` (optional, one flag per vertex): only the wedges at those vertices, in the same order as in the
// full build, so partial rings equal the full ones.
Wedges build_wedges(const Mesh& mesh, const std::vector<unsigned char>* wanted = nullptr)
{
    const int n = static_cast<int>(mesh.points.size());
    auto take = [&](int v) { return !wanted || (*wanted)[v]; };
    Wedges w;
    w.offset.assign(n + 1, 0);
    for (const Tri& t : mesh.triangles) {
        if (!index_ok(t, n) || repeated(t)) continue;
        for (int i = 0; i < 3; ++i)
            if (take(t[i])) ++w.offset[t[i] + 1];
    }
    for (int v = 0; v < n; ++v) w.offset[v + 1] += w.offset[v];
    const size_t m = static_cast<size_t>(w.offset[n]);
    w.from.resize(m);
    w.to.resize(m);
    w.face.resize(m);
    std::vector<int> fill(w.offset.begin(), w.offset.end() - 1);
    for (size_t f = 0; f < mesh.triangles.size(); ++f) {
        const Tri& t = mesh.triangles[f];
        if (!index_ok(t, n) || repeated(t)) continue;
        for (int i = 0; i < 3; ++i) {
            if (!take(t[i])) continue;
            const int k = fill[t[i]]++;
            w.from[k] = t[(i + 1) % 3];
            w.to[k] = t[(i + 2) % 3];
            w.face[k] = static_cast<int>(f);
        }
    }
    return w;
}

// Order the wedges of vertex v into one counter-clockwise cycle (in place). Returns false when the
// wedges do not form exactly one closed cycle (boundary, non-manifold edge or vertex, flipped triangle).
// Valences are small, so a sort by `from` plus binary search per step is cheap.
struct LinkScratch
{
    std::vector<int> sorted, order, from, to, face;
};

bool order_link(Wedges& w, int v, LinkScratch& s)
{
    std::vector<int>& scratch = s.sorted;
    const int b = w.offset[v], e = w.offset[v + 1], k = e - b;
    if (k == 0) return true;
    scratch.resize(k);
    std::iota(scratch.begin(), scratch.end(), b);
    std::sort(scratch.begin(), scratch.end(), [&](int x, int y) { return w.from[x] < w.from[y]; });
    for (int i = 1; i < k; ++i)
        if (w.from[scratch[i]] == w.from[scratch[i - 1]]) return false; // edge (v, from) used twice
    auto find = [&](int key) -> int {
        int lo = 0, hi = k;
        while (lo < hi) {
            const int mid = (lo + hi) / 2;
            if (w.from[scratch[mid]] < key) lo = mid + 1;
            else hi = mid;
        }
        return (lo < k && w.from[scratch[lo]] == key) ? scratch[lo] : -1;
    };
    // Start at the wedge with the smallest `from` for a canonical (deterministic) ring start.
    std::vector<int>& order = s.order;
    order.clear();
    int cur = scratch[0];
    for (int step = 0; step < k; ++step) {
        order.push_back(cur);
        const int next = find(w.to[cur]);
        if (next < 0) return false; // open link: boundary or flipped neighbour
        if (step + 1 < k && next == scratch[0]) return false; // closed early: several cycles (bow-tie)
        cur = next;
    }
    if (cur != scratch[0]) return false;
    std::vector<int>& f = s.from; std::vector<int>& t = s.to; std::vector<int>& fa = s.face;
    f.resize(k);
    t.resize(k);
    fa.resize(k);
    for (int i = 0; i < k; ++i) {
        f[i] = w.from[order[i]];
        t[i] = w.to[order[i]];
        fa[i] = w.face[order[i]];
    }
    std::copy(f.begin(), f.end(), w.from.begin() + b);
    std::copy(t.begin(), t.end(), w.to.begin() + b);
    std::copy(fa.begin(), fa.end(), w.face.begin() + b);
    return true;
}

// order_link() for the listed vertices (all when `vertices` is null), in parallel: every call touches only
// its own vertex's wedge range. ok[v] (size V) receives the result of each listed vertex (others 1).
void order_links(Wedges& w, const std::vector<int>* vertices, std::vector<unsigned char>& ok)
{
    const size_t n = w.offset.size() - 1;
    ok.assign(n, 1);
    const size_t m = vertices ? vertices->size() : n;
    tbb::enumerable_thread_specific<LinkScratch> scratch;
    tbb::parallel_for(tbb::blocked_range<size_t>(0, m, 2048), [&](const tbb::blocked_range<size_t>& r) {
        LinkScratch& s = scratch.local();
        for (size_t j = r.begin(); j != r.end(); ++j) {
            const int v = vertices ? (*vertices)[j] : int(j);
            ok[v] = order_link(w, v, s) ? 1 : 0;
        }
    });
}

Vec3 cross_of(const Mesh& mesh, const Tri& t)
{
    const Vec3& a = mesh.points[t[0]];
    return (mesh.points[t[1]] - a).cross(mesh.points[t[2]] - a);
}

// Undirected edges in CSR buckets keyed by the smaller endpoint: each entry records the larger endpoint,
// the triangle, and whether the triangle uses the edge low->high. Sorting inside the (small) buckets
// groups the uses of each edge.
struct EdgeUse
{
    int hi;
    int face;
    bool forward;
};

std::vector<int> bucket_edges(const Mesh& mesh, std::vector<EdgeUse>& uses)
{
    const int n = static_cast<int>(mesh.points.size());
    std::vector<int> offset(n + 1, 0);
    for (const Tri& t : mesh.triangles) {
        if (!index_ok(t, n) || repeated(t)) continue;
        for (int i = 0; i < 3; ++i) ++offset[std::min(t[i], t[(i + 1) % 3]) + 1];
    }
    for (int v = 0; v < n; ++v) offset[v + 1] += offset[v];
    uses.resize(static_cast<size_t>(offset[n]));
    std::vector<int> fill(offset.begin(), offset.end() - 1);
    for (size_t f = 0; f < mesh.triangles.size(); ++f) {
        const Tri& t = mesh.triangles[f];
        if (!index_ok(t, n) || repeated(t)) continue;
        for (int i = 0; i < 3; ++i) {
            const int a = t[i], b = t[(i + 1) % 3];
            uses[fill[std::min(a, b)]++] = EdgeUse{std::max(a, b), static_cast<int>(f), a < b};
        }
    }
    // Buckets are independent: sorted in parallel (same result for any thread count).
    tbb::parallel_for(tbb::blocked_range<int>(0, n, 4096), [&](const tbb::blocked_range<int>& r) {
        for (int v = r.begin(); v != r.end(); ++v)
            std::sort(uses.begin() + offset[v], uses.begin() + offset[v + 1],
                [](const EdgeUse& x, const EdgeUse& y) {
                    return x.hi != y.hi ? x.hi < y.hi : x.face < y.face;
                });
    });
    return offset;
}

} // namespace

namespace {

/// Order the links of `subset` (null: every vertex), check that each closed into one oriented cycle (the
/// first bad vertex in `subset` order, whatever the thread count), and move the wedges into an Adjacency.
Adjacency ordered_adjacency(Wedges& w, const std::vector<int>* subset)
{
    std::vector<unsigned char> ok;
    order_links(w, subset, ok);
    auto check = [&](int v) {
        if (!ok[v])
            throw InternalError("Adjacency::build: the link of vertex " + std::to_string(v) +
                                " is not a single oriented cycle (mesh not closed, manifold and oriented)");
    };
    if (subset) {
        for (int v : *subset) check(v);
    } else {
        for (int v = 0; v + 1 < int(w.offset.size()); ++v) check(v);
    }
    Adjacency adj;
    adj.offset = std::move(w.offset);
    adj.ring = std::move(w.from);
    adj.ringFaces = std::move(w.face);
    return adj;
}

} // namespace

Adjacency Adjacency::build(const Mesh& mesh)
{
    const int n = static_cast<int>(mesh.points.size());
    for (size_t f = 0; f < mesh.triangles.size(); ++f) {
        const Tri& t = mesh.triangles[f];
        if (!index_ok(t, n) || repeated(t)) {
            throw InternalError("Adjacency::build: triangle " + std::to_string(f) +
                                " has an out-of-range or repeated vertex index");
        }
    }
    Wedges w = build_wedges(mesh);
    return ordered_adjacency(w, nullptr);
}

Adjacency Adjacency::build(const Mesh& mesh, const std::vector<int>& vertices)
{
    const int n = static_cast<int>(mesh.points.size());
    std::vector<unsigned char> wanted(n, 0);
    for (int v : vertices) {
        if (v < 0 || v >= n) throw InternalError("Adjacency::build: vertex " + std::to_string(v) + " out of range");
        wanted[v] = 1;
    }
    // A bad triangle at a wanted vertex is an error here (build_wedges() would leave it out).
    for (size_t f = 0; f < mesh.triangles.size(); ++f) {
        const Tri& t = mesh.triangles[f];
        for (int i = 0; i < 3; ++i)
            if (t[i] >= 0 && t[i] < n && wanted[t[i]] && (!index_ok(t, n) || repeated(t)))
                throw InternalError("Adjacency::build: triangle " + std::to_string(f) +
                                    " has an out-of-range or repeated vertex index");
    }
    // order_link() starts every ring at its smallest neighbour, so the rings equal those of the full build.
    Wedges w = build_wedges(mesh, &wanted);
    // Distinct listed vertices (a vertex listed twice must not be ordered by two threads at once).
    std::vector<int> distinct;
    distinct.reserve(vertices.size());
    for (int v : vertices)
        if (wanted[v] == 1) {
            wanted[v] = 2;
            distinct.push_back(v);
        }
    return ordered_adjacency(w, &distinct);
}

ValidationReport validate(const Mesh& mesh, const ValidateOptions& options)
{
    ValidationReport r;
    auto note = [&r](const std::string& msg) {
        if (r.message.empty()) r.message = msg;
    };
    const int n = static_cast<int>(mesh.points.size());

    // Index range and repeated vertices.
    for (size_t f = 0; f < mesh.triangles.size(); ++f) {
        const Tri& t = mesh.triangles[f];
        if (!index_ok(t, n)) {
            ++r.degenerateTriangles;
            r.closed = r.manifold = false; // the triangle cannot be placed at all
            note("triangle " + std::to_string(f) + " has a vertex index out of range");
        } else if (repeated(t)) {
            ++r.degenerateTriangles;
            note("triangle " + std::to_string(f) + " repeats a vertex");
        }
    }

    // Edges: closed (two uses), manifold (not more), oriented (one use in each direction).
    std::vector<EdgeUse> uses;
    const std::vector<int> offset = bucket_edges(mesh, uses);
    std::vector<Vec3> normals;
    if (options.checkGeometry) {
        normals.resize(mesh.triangles.size());
        for (size_t f = 0; f < mesh.triangles.size(); ++f) {
            const Tri& t = mesh.triangles[f];
            if (!index_ok(t, n) || repeated(t)) continue;
            const Vec3 c = cross_of(mesh, t);
            const double len = c.length();
            if (0.5 * len <= options.areaTolerance) {
                ++r.degenerateTriangles;
                note("triangle " + std::to_string(f) + " has zero area");
            } else {
                normals[f] = c / len;
            }
        }
    }
    const double cosFold = std::cos(options.foldAngleDegrees * M_PI / 180.0);
    for (int v = 0; v < n; ++v) {
        for (int i = offset[v]; i < offset[v + 1];) {
            int j = i;
            while (j < offset[v + 1] && uses[j].hi == uses[i].hi) ++j;
            const int count = j - i;
            // Built only when reported: string work per edge would dominate the cost.
            auto name = [&] { return "edge (" + std::to_string(v) + ", " + std::to_string(uses[i].hi) + ")"; };
            if (count == 1) {
                r.closed = false;
                note(name() + " has one triangle (hole)");
            } else if (count > 2) {
                r.manifold = false;
                note(name() + " has " + std::to_string(count) + " triangles (non-manifold edge)");
            } else if (uses[i].forward == uses[i + 1].forward) {
                r.oriented = false;
                note(name() + " is used twice in the same direction (triangles " +
                     std::to_string(uses[i].face) + " and " + std::to_string(uses[i + 1].face) +
                     " inconsistently oriented)");
            } else if (options.checkGeometry) {
                const Vec3& n0 = normals[uses[i].face];
                const Vec3& n1 = normals[uses[i + 1].face];
                if (n0.lengthSqr() > 0 && n1.lengthSqr() > 0 && n0.dot(n1) < cosFold) {
                    ++r.foldedEdges;
                    note(name() + " is folded (its triangles face opposite ways)");
                }
            }
            i = j;
        }
    }

    // Vertex links: a single cycle each (catches bow-tie vertices whose edges all look fine).
    // Only meaningful once edges are two-sided and oriented; otherwise the edge message says enough.
    Wedges w = build_wedges(mesh);
    // Links ordered in parallel up front (each touches only its own vertex), reported in vertex order.
    std::vector<unsigned char> linkOk;
    if (r.closed && r.oriented && r.manifold) order_links(w, nullptr, linkOk);
    for (int v = 0; v < n; ++v) {
        if (w.offset[v + 1] == w.offset[v]) {
            ++r.unreferencedVertices;
            note("vertex " + std::to_string(v) + " is used by no triangle");
            continue;
        }
        if (r.closed && r.oriented && r.manifold && !linkOk[v]) {
            r.manifold = false;
            note("the link of vertex " + std::to_string(v) + " is not a single cycle (non-manifold vertex)");
        }
    }
    return r;
}

void require_valid(const Mesh& mesh, const char* where, const ValidateOptions& options)
{
    const ValidationReport r = validate(mesh, options);
    if (!r.ok()) {
        throw InternalError(std::string(where) + ": invalid mesh (" + std::to_string(mesh.vertexCount()) +
                            " vertices, " + std::to_string(mesh.triangleCount()) + " triangles): " +
                            r.message);
    }
}

MeshTopology mesh_topology(const Mesh& mesh)
{
    MeshTopology topo;
    const int n = static_cast<int>(mesh.points.size());
    const int nt = static_cast<int>(mesh.triangles.size());
    // Union-find on triangles, joined through shared edges (edge-connected components, so that a
    // bow-tie vertex does not merge two surfaces).
    std::vector<int> parent(nt);
    std::iota(parent.begin(), parent.end(), 0);
    auto findRoot = [&parent](int x) {
        while (parent[x] != x) {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        return x;
    };
    std::vector<EdgeUse> uses;
    const std::vector<int> offset = bucket_edges(mesh, uses);
    size_t edges = 0;
    for (int v = 0; v < n; ++v) {
        for (int i = offset[v]; i < offset[v + 1];) {
            int j = i + 1;
            while (j < offset[v + 1] && uses[j].hi == uses[i].hi) {
                const int a = findRoot(uses[i].face), b = findRoot(uses[j].face);
                if (a != b) parent[std::max(a, b)] = std::min(a, b);
                ++j;
            }
            ++edges;
            i = j;
        }
    }
    topo.componentOfTriangle.assign(nt, -1);
    std::vector<int> label(nt, -1);
    for (int t = 0; t < nt; ++t) {
        const int root = findRoot(t);
        if (label[root] < 0) label[root] = topo.components++;
        topo.componentOfTriangle[t] = label[root];
    }
    std::vector<char> used(n, 0);
    int usedCount = 0;
    for (const Tri& t : mesh.triangles)
        for (int i = 0; i < 3; ++i)
            if (t[i] >= 0 && t[i] < n && !used[t[i]]) {
                used[t[i]] = 1;
                ++usedCount;
            }
    topo.euler = usedCount - static_cast<int>(edges) + nt;
    topo.genus = (2 * topo.components - topo.euler) / 2;
    return topo;
}

size_t remove_small_components(Mesh& mesh, double maxExtent)
{
    const MeshTopology topo = mesh_topology(mesh);
    if (topo.components < 2) return 0;
    const size_t nc = size_t(topo.components);
    std::vector<size_t> tris(nc, 0);
    std::vector<Vec3> lo(nc, Vec3(std::numeric_limits<double>::infinity())), hi(nc, Vec3(-std::numeric_limits<double>::infinity()));
    for (size_t t = 0; t < mesh.triangles.size(); ++t) {
        const size_t c = size_t(topo.componentOfTriangle[t]);
        ++tris[c];
        for (int v : mesh.triangles[t])
            for (int d = 0; d < 3; ++d) {
                lo[c][d] = std::min(lo[c][d], mesh.points[size_t(v)][d]);
                hi[c][d] = std::max(hi[c][d], mesh.points[size_t(v)][d]);
            }
    }
    const size_t largest = size_t(std::max_element(tris.begin(), tris.end()) - tris.begin());
    std::vector<unsigned char> drop(nc, 0);
    size_t dropped = 0;
    for (size_t c = 0; c < nc; ++c) {
        if (c == largest || tris[c] == 0) continue;
        bool small = true;
        for (int d = 0; d < 3; ++d) small = small && hi[c][d] - lo[c][d] < maxExtent;
        drop[c] = small;
        dropped += small;
    }
    if (dropped == 0) return 0;
    std::vector<int> newIndex(mesh.points.size(), -1);
    std::vector<Tri> kept;
    kept.reserve(mesh.triangles.size());
    for (size_t t = 0; t < mesh.triangles.size(); ++t)
        if (!drop[size_t(topo.componentOfTriangle[t])]) {
            kept.push_back(mesh.triangles[t]);
            for (int v : mesh.triangles[t]) newIndex[size_t(v)] = 0;
        }
    int next = 0;
    std::vector<Vec3> points;
    std::vector<int> levels;
    for (size_t v = 0; v < newIndex.size(); ++v) {
        if (newIndex[v] < 0) continue;
        newIndex[v] = next++;
        points.push_back(mesh.points[v]);
        if (!mesh.vertexLevel.empty()) levels.push_back(mesh.vertexLevel[v]);
    }
    for (Tri& t : kept)
        for (int& v : t) v = newIndex[size_t(v)];
    mesh.points = std::move(points);
    mesh.triangles = std::move(kept);
    if (!mesh.vertexLevel.empty()) mesh.vertexLevel = std::move(levels);
    return dropped;
}

double enclosed_volume(const Mesh& mesh)
{
    if (mesh.points.empty()) return 0.0;
    // Tetrahedra against a point near the mesh (the first vertex) instead of the origin: the same sum
    // for a closed mesh, with far less cancellation when the mesh sits far from the origin.
    const Vec3 o = mesh.points[0];
    double sum = 0.0;
    for (const Tri& t : mesh.triangles) {
        const Vec3 a = mesh.points[t[0]] - o, b = mesh.points[t[1]] - o, c = mesh.points[t[2]] - o;
        sum += a.dot(b.cross(c));
    }
    return sum / 6.0;
}

double surface_area(const Mesh& mesh)
{
    double sum = 0.0;
    for (const Tri& t : mesh.triangles) sum += cross_of(mesh, t).length();
    return 0.5 * sum;
}

Vec3 triangle_normal(const Mesh& mesh, int t)
{
    const Vec3 c = cross_of(mesh, mesh.triangles[t]);
    const double len = c.length();
    return len > 0.0 ? c / len : Vec3(0.0);
}

MeshStats mesh_stats(const Mesh& mesh)
{
    MeshStats st;
    const int n = static_cast<int>(mesh.points.size());
    st.triangles = mesh.triangles.size();
    // Angles per triangle.
    size_t below10 = 0, below20 = 0, below30 = 0, counted = 0;
    double sumMin = 0, minMin = 180.0;
    const double toDeg = 180.0 / M_PI;
    for (const Tri& t : mesh.triangles) {
        if (!index_ok(t, n)) continue;
        double smallest = 180.0;
        for (int i = 0; i < 3; ++i) {
            const Vec3& p = mesh.points[t[i]];
            const Vec3 u = mesh.points[t[(i + 1) % 3]] - p, w = mesh.points[t[(i + 2) % 3]] - p;
            const double d = std::sqrt(u.lengthSqr() * w.lengthSqr());
            const double a = d > 0 ? std::acos(std::max(-1.0, std::min(1.0, u.dot(w) / d))) * toDeg : 0.0;
            smallest = std::min(smallest, a);
        }
        ++counted;
        sumMin += smallest;
        minMin = std::min(minMin, smallest);
        below10 += smallest < 10.0;
        below20 += smallest < 20.0;
        below30 += smallest < 30.0;
    }
    if (counted > 0) {
        st.minAngleMeanDegrees = sumMin / counted;
        st.minAngleMinDegrees = minMin;
        st.shareMinAngleBelow10 = double(below10) / counted;
        st.shareMinAngleBelow20 = double(below20) / counted;
        st.shareMinAngleBelow30 = double(below30) / counted;
    }
    // Distinct edges: valences and lengths.
    std::vector<EdgeUse> uses;
    const std::vector<int> offset = bucket_edges(mesh, uses);
    std::vector<int> valence(n, 0);
    double sumLen = 0, sumLen2 = 0, minLen = std::numeric_limits<double>::max(), maxLen = 0;
    for (int v = 0; v < n; ++v) {
        for (int i = offset[v]; i < offset[v + 1];) {
            const int w = uses[i].hi;
            int j = i;
            while (j < offset[v + 1] && uses[j].hi == w) ++j;
            ++valence[v];
            ++valence[w];
            const double len = (mesh.points[w] - mesh.points[v]).length();
            sumLen += len;
            sumLen2 += len * len;
            minLen = std::min(minLen, len);
            maxLen = std::max(maxLen, len);
            ++st.edges;
            i = j;
        }
    }
    if (st.edges > 0) {
        st.edgeLengthMin = minLen;
        st.edgeLengthMax = maxLen;
        st.edgeLengthMean = sumLen / st.edges;
        st.edgeLengthStddev =
            std::sqrt(std::max(0.0, sumLen2 / st.edges - st.edgeLengthMean * st.edgeLengthMean));
    }
    size_t six = 0;
    for (int v = 0; v < n; ++v) {
        if (valence[v] == 0) continue; // unreferenced (or only in broken triangles)
        ++st.vertices;
        if (static_cast<size_t>(valence[v]) >= st.valenceHistogram.size())
            st.valenceHistogram.resize(valence[v] + 1, 0);
        ++st.valenceHistogram[valence[v]];
        six += valence[v] == 6;
    }
    if (st.vertices > 0) st.shareValence6 = double(six) / st.vertices;
    return st;
}

// Undo the moves that turned a triangle over: every triangle whose normal now points against its normal
// in `before` gets its three vertices back to `before`, repeated until none is left (restoring a vertex
// can turn a neighbour; `before` itself is the previous state, so this ends). Serial, fixed order:
// deterministic. Returns the vertices restored. Used at level 0 (FitOptions::undoFlips).
size_t undo_flips(const Mesh& mesh, std::vector<Vec3>& P, const std::vector<Vec3>& before,
                  const std::vector<unsigned char>* mayTurn, std::vector<std::pair<int, Vec3>>* restoredMoves)
{
    if (mayTurn && mayTurn->size() != mesh.triangles.size())
        throw InternalError("undo_flips: mayTurn has " + std::to_string(mayTurn->size()) + " entries for " +
                            std::to_string(mesh.triangles.size()) + " triangles (a bug)");
    auto flipped = [&](size_t ti) {
        if (mayTurn && (*mayTurn)[ti]) return false;
        const Tri& t = mesh.triangles[ti];
        const Vec3 n = (P[t[1]] - P[t[0]]).cross(P[t[2]] - P[t[0]]);
        const Vec3 o = (before[t[1]] - before[t[0]]).cross(before[t[2]] - before[t[0]]);
        return n.dot(o) <= 0.0;
    };
    // Almost always nothing flipped: find out in parallel (a pure test), and pay the serial pass only
    // when something did (serially over all triangles it cost 0.27 s of the 256^3 vessel's fit).
    std::vector<unsigned char> any(mesh.triangles.size(), 0);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, mesh.triangles.size(), 4096),
                      [&](const tbb::blocked_range<size_t>& r) {
                          for (size_t t = r.begin(); t != r.end(); ++t) any[t] = flipped(t);
                      });
    if (std::find(any.begin(), any.end(), 1) == any.end()) return 0;
    size_t restored = 0;
    for (int it = 0; it < 20; ++it) {
        size_t now = 0;
        for (size_t ti = 0; ti < mesh.triangles.size(); ++ti) {
            if (!flipped(ti)) continue;
            const Tri& t = mesh.triangles[ti];
            for (int k = 0; k < 3; ++k)
                if (P[t[k]] != before[t[k]]) {
                    if (restoredMoves) restoredMoves->emplace_back(t[k], P[t[k]]);
                    P[t[k]] = before[t[k]];
                    ++now;
                }
        }
        restored += now;
        if (now == 0) break;
    }
    return restored;
}

size_t undo_folds(const Mesh& mesh, const Adjacency& adj, std::vector<Vec3>& P, const std::vector<Vec3>& before,
                  double foldAngleDegrees)
{
    const size_t n = P.size();
    if (adj.offset.size() != n + 1) throw InternalError("undo_folds: adjacency of another mesh (a bug)");
    const double cosFold = std::cos(foldAngleDegrees * M_PI / 180.0);
    auto folded = [&](const std::vector<Vec3>& X, int t0, int t1) {
        const Tri &a = mesh.triangles[t0], &b = mesh.triangles[t1];
        const Vec3 na = (X[a[1]] - X[a[0]]).cross(X[a[2]] - X[a[0]]);
        const Vec3 nb = (X[b[1]] - X[b[0]]).cross(X[b[2]] - X[b[0]]);
        return na.dot(nb) < cosFold * na.length() * nb.length();
    };
    // The edges (v, ring[k]) with v the lower end, between faces ringFaces[k] and ringFaces[k - 1]; one
    // that moves made a fold calls for its triangles' vertices back.
    auto newFold = [&](int v, int k) {
        const int s = adj.offset[v], K = adj.offset[v + 1] - s;
        const int w = adj.ring[s + k];
        if (w < v) return false;
        const int t0 = adj.ringFaces[s + k], t1 = adj.ringFaces[s + (k + K - 1) % K];
        bool moved = false;
        for (int t : {t0, t1})
            for (int x : mesh.triangles[t]) moved = moved || P[x] != before[x];
        return moved && folded(P, t0, t1) && !folded(before, t0, t1);
    };
    size_t restored = 0;
    std::vector<unsigned char> mark(n);
    for (int it = 0; it < 20; ++it) {
        std::fill(mark.begin(), mark.end(), 0);
        tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 2048), [&](const tbb::blocked_range<size_t>& r) {
            for (size_t v = r.begin(); v != r.end(); ++v)
                for (int k = 0; k < adj.offset[v + 1] - adj.offset[v]; ++k)
                    if (newFold(int(v), k)) {
                        mark[v] = 1;
                        break;
                    }
        });
        size_t now = 0;
        for (size_t v = 0; v < n; ++v) {
            if (!mark[v]) continue;
            const int s = adj.offset[v], K = adj.offset[v + 1] - s;
            for (int k = 0; k < K; ++k) {
                if (!newFold(int(v), k)) continue;
                for (int t : {adj.ringFaces[s + k], adj.ringFaces[s + (k + K - 1) % K]})
                    for (int x : mesh.triangles[t])
                        if (P[x] != before[x]) {
                            P[x] = before[x];
                            ++now;
                        }
            }
        }
        restored += now;
        if (now == 0) break;
    }
    return restored;
}

} // namespace vdb_isofit
