#include "vdb_isofit/hierarchy.h"

#include "vdb_isofit/errors.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

namespace vdb_isofit {

namespace {

// Child layout of a red split of (v0, v1, v2) with edge midpoints m0 = mid(v0,v1), m1 = mid(v1,v2),
// m2 = mid(v2,v0):
//   c0 = (v0, m0, m2)   c1 = (m0, v1, m1)   c2 = (m2, m1, v2)   c3 = (m0, m1, m2) (centre)
// All four keep the parent's counter-clockwise winding. Edge e of a triangle joins v[e] and v[e+1].
//
// kHalf[i][h]: the (child, child edge) lying on half h of parent edge i, where half 0 starts at v[i].
constexpr int kHalf[3][2][2] = {{{0, 0}, {1, 0}}, {{1, 1}, {2, 1}}, {{2, 2}, {0, 2}}};
// kParentEdge[c][e]: the parent edge that edge e of child c lies on, -1 for an edge inside the parent.
constexpr int kParentEdge[4][3] = {{0, -1, 2}, {0, 1, -1}, {-1, 1, 2}, {-1, -1, -1}};
// Interior adjacency: (child, edge) <-> (child, edge).
constexpr int kInner[3][4] = {{0, 1, 3, 2}, {1, 2, 3, 0}, {2, 0, 3, 1}};

struct Node
{
    Tri v;
    int level = 0;
    int parent = -1;
    int firstChild = -1; // children are firstChild .. firstChild+3 (c0..c3); -1 for a leaf
    int base = -1;       // base-mesh triangle this node descends from
    int childIndex = -1; // 0..3 within the parent, -1 for a root
    int nbr[3] = {-1, -1, -1}; // same-level red node across edge e, -1 when the neighbour there is coarser
};

// Open-addressing hash map from an undirected edge to its midpoint vertex. Edges are only inserted, so
// linear probing without tombstones is enough; it is much cheaper than std::unordered_map here.
class EdgeMap
{
public:
    static uint64_t key(int a, int b)
    {
        const uint32_t lo = static_cast<uint32_t>(std::min(a, b)), hi = static_cast<uint32_t>(std::max(a, b));
        return (static_cast<uint64_t>(lo) << 32) | hi;
    }
    int find(int a, int b) const
    {
        if (mKeys.empty()) return -1;
        const uint64_t k = key(a, b);
        for (size_t i = slot(k);; i = (i + 1) & mMask) {
            if (mKeys[i] == kEmpty) return -1;
            if (mKeys[i] == k) return mValues[i];
        }
    }
    void insert(int a, int b, int value)
    {
        if (2 * (mSize + 1) > mKeys.size()) grow();
        const uint64_t k = key(a, b);
        size_t i = slot(k);
        while (mKeys[i] != kEmpty && mKeys[i] != k) i = (i + 1) & mMask;
        if (mKeys[i] == kEmpty) ++mSize;
        mKeys[i] = k;
        mValues[i] = value;
    }

private:
    static constexpr uint64_t kEmpty = std::numeric_limits<uint64_t>::max();
    size_t slot(uint64_t k) const { return static_cast<size_t>((k * 0x9E3779B97F4A7C15ull) >> 20) & mMask; }
    void grow()
    {
        std::vector<uint64_t> keys = std::move(mKeys);
        std::vector<int> values = std::move(mValues);
        const size_t cap = std::max<size_t>(1024, 2 * keys.size());
        mKeys.assign(cap, kEmpty);
        mValues.assign(cap, -1);
        mMask = cap - 1;
        mSize = 0;
        for (size_t i = 0; i < keys.size(); ++i)
            if (keys[i] != kEmpty) {
                size_t j = slot(keys[i]);
                while (mKeys[j] != kEmpty) j = (j + 1) & mMask;
                mKeys[j] = keys[i];
                mValues[j] = values[i];
                ++mSize;
            }
    }
    std::vector<uint64_t> mKeys;
    std::vector<int> mValues;
    size_t mMask = 0;
    size_t mSize = 0;
};

// Cosine of the smallest interior angle of the triangle (a, b, c): comparing these (smaller is better)
// compares minimum angles without an acos per corner. A degenerate corner counts as angle 0 (cosine 1).
double max_corner_cos(const Vec3& a, const Vec3& b, const Vec3& c)
{
    auto cosAt = [](const Vec3& p, const Vec3& q, const Vec3& r) {
        const Vec3 u = q - p, w = r - p;
        const double d = std::sqrt(u.lengthSqr() * w.lengthSqr());
        return d > 0 ? u.dot(w) / d : 1.0;
    };
    return std::max({cosAt(a, b, c), cosAt(b, c, a), cosAt(c, a, b)});
}

// The red forest's nodes in fixed-size blocks: growing never moves existing nodes, so a big refinement
// step touches only the pages of the nodes it creates (copying a reallocated array dominated the cost).
class NodeStore
{
public:
    static constexpr int kShift = 14;
    static constexpr size_t kBlock = size_t(1) << kShift;
    Node& operator[](size_t i) { return mBlocks[i >> kShift][i & (kBlock - 1)]; }
    const Node& operator[](size_t i) const { return mBlocks[i >> kShift][i & (kBlock - 1)]; }
    size_t size() const { return mSize; }
    void push_back(const Node& n)
    {
        if ((mSize >> kShift) >= mBlocks.size()) {
            mBlocks.emplace_back();
            mBlocks.back().reserve(kBlock);
        }
        mBlocks[mSize >> kShift].push_back(n);
        ++mSize;
    }
    void resize(size_t n)
    {
        while (mSize < n) push_back(Node());
    }

private:
    std::vector<std::vector<Node>> mBlocks;
    size_t mSize = 0;
};

// Grow a vector's capacity ahead of a batch of push_backs. Reallocation copies the whole array into
// fresh pages, and first-touch page faults dominate refinement time on big meshes, so grow by 2x at least
// and only when the batch would not fit.
template <typename T>
void ensure_capacity(std::vector<T>& v, size_t needed)
{
    if (v.capacity() < needed) v.reserve(std::max(needed, 2 * v.capacity()));
}

} // namespace

struct Hierarchy::Impl
{
    Mesh base;
    Mesh leaf;                   // current leaf mesh; leaf.points are the live positions
    NodeStore nodes;             // red forest; roots are nodes 0 .. base triangles-1
    EdgeMap midpoints;
    std::vector<int> leafNode;   // per leaf-mesh triangle: the red leaf it renders
    std::vector<char> leafGreen; // per leaf-mesh triangle: 1 when it is a green closure triangle
    std::vector<int> created;    // vertices created by the last split
    int maxLevel = 0;

    int edgeIndex(const Node& n, int a, int b) const
    {
        for (int j = 0; j < 3; ++j)
            if (n.v[j] == a && n.v[(j + 1) % 3] == b) return j;
        return -1;
    }

    // Red 1-to-4 split of leaf t; every same-level neighbour must exist (balance).
    void splitRed(int t, SplitStats& stats)
    {
        const Node p = nodes[t]; // copy: nodes[t] is written below
        int mid[3];
        int nbrEdge[3];
        for (int i = 0; i < 3; ++i) {
            const int a = p.v[i], b = p.v[(i + 1) % 3];
            const int n = p.nbr[i];
            if (n < 0) throw InternalError("Hierarchy: red split of an unbalanced triangle");
            nbrEdge[i] = edgeIndex(nodes[n], b, a);
            if (nbrEdge[i] < 0) throw InternalError("Hierarchy: neighbour pointers out of sync");
            if (nodes[n].firstChild >= 0) {
                mid[i] = nodes[nodes[n].firstChild + 3].v[nbrEdge[i]];
            } else {
                mid[i] = static_cast<int>(leaf.points.size());
                leaf.points.push_back(0.5 * (leaf.points[a] + leaf.points[b]));
                leaf.vertexLevel.push_back(p.level + 1);
                midpoints.insert(a, b, mid[i]);
                created.push_back(mid[i]);
                ++stats.newVertices;
            }
        }
        const int first = static_cast<int>(nodes.size());
        const Tri tris[4] = {Tri{p.v[0], mid[0], mid[2]}, Tri{mid[0], p.v[1], mid[1]},
                             Tri{mid[2], mid[1], p.v[2]}, Tri{mid[0], mid[1], mid[2]}};
        for (int c = 0; c < 4; ++c) {
            Node n;
            n.v = tris[c];
            n.level = p.level + 1;
            n.parent = t;
            n.base = p.base;
            n.childIndex = c;
            nodes.push_back(n);
        }
        nodes[t].firstChild = first;
        for (const auto& in : kInner) {
            nodes[first + in[0]].nbr[in[1]] = first + in[2];
            nodes[first + in[2]].nbr[in[3]] = first + in[0];
        }
        // Outer edges: link to the neighbour's children when the neighbour is already split. Our half h
        // of edge i runs opposite to the neighbour's half 1-h of its edge j.
        for (int i = 0; i < 3; ++i) {
            const Node& n = nodes[p.nbr[i]];
            if (n.firstChild < 0) continue;
            const int j = nbrEdge[i];
            for (int h = 0; h < 2; ++h) {
                const int ours = first + kHalf[i][h][0], oursEdge = kHalf[i][h][1];
                const int theirs = n.firstChild + kHalf[j][1 - h][0], theirsEdge = kHalf[j][1 - h][1];
                nodes[ours].nbr[oursEdge] = theirs;
                nodes[theirs].nbr[theirsEdge] = ours;
            }
        }
        maxLevel = std::max(maxLevel, p.level + 1);
        ++stats.redSplits;
    }

    // Split leaf t red after splitting every coarser edge neighbour first (recursively), so that the
    // forest stays balanced.
    void splitBalanced(int t, SplitStats& stats, bool forced)
    {
        if (nodes[t].firstChild >= 0) return;
        for (int i = 0; i < 3; ++i) {
            if (nodes[t].nbr[i] >= 0) continue;
            // The leaf across edge i is one level coarser: it is the parent's neighbour across the parent
            // edge this edge lies on.
            const Node& n = nodes[t];
            const int pe = n.childIndex >= 0 ? kParentEdge[n.childIndex][i] : -1;
            const int coarse = (pe >= 0 && n.parent >= 0) ? nodes[n.parent].nbr[pe] : -1;
            if (coarse < 0 || nodes[coarse].firstChild >= 0)
                throw InternalError("Hierarchy: balance invariant broken (neighbour more than one level coarser)");
            splitBalanced(coarse, stats, true);
        }
        splitRed(t, stats);
        if (forced) ++stats.forcedByBalance;
    }

    bool hanging(const Node& n, int i) const { return n.nbr[i] >= 0 && nodes[n.nbr[i]].firstChild >= 0; }

    int hangingMid(const Node& n, int i) const
    {
        const Node& o = nodes[n.nbr[i]];
        return nodes[o.firstChild + 3].v[edgeIndex(o, n.v[(i + 1) % 3], n.v[i])];
    }

    // Rebuild the leaf mesh: red leaves as they are, leaves with hanging midpoints closed green.
    // A leaf with three hanging midpoints is split red first (its neighbours are all at its level, so
    // this needs no balancing and creates no new hanging vertex). Cost O(red nodes).
    void rebuild(SplitStats& stats)
    {
        for (size_t t = 0; t < nodes.size(); ++t) {
            const Node& n = nodes[t];
            if (n.firstChild < 0 && hanging(n, 0) && hanging(n, 1) && hanging(n, 2)) {
                splitRed(static_cast<int>(t), stats);
                ++stats.closureSplits;
            }
        }
        leaf.triangles.clear();
        leafNode.clear();
        leafGreen.clear();
        const size_t estimate = nodes.size();
        ensure_capacity(leaf.triangles, estimate);
        ensure_capacity(leafNode, estimate);
        ensure_capacity(leafGreen, estimate);
        const std::vector<Vec3>& P = leaf.points;
        auto emit = [&](const Tri& tri, int node, bool green) {
            leaf.triangles.push_back(tri);
            leafNode.push_back(node);
            leafGreen.push_back(green ? 1 : 0);
        };
        size_t green = 0;
        for (size_t ti = 0; ti < nodes.size(); ++ti) {
            const Node& n = nodes[ti];
            if (n.firstChild >= 0) continue;
            const int t = static_cast<int>(ti);
            const bool h[3] = {hanging(n, 0), hanging(n, 1), hanging(n, 2)};
            const int count = h[0] + h[1] + h[2];
            if (count == 0) {
                emit(n.v, t, false);
            } else if (count == 1) {
                const int i = h[0] ? 0 : h[1] ? 1 : 2;
                const int a = n.v[i], b = n.v[(i + 1) % 3], c = n.v[(i + 2) % 3], m = hangingMid(n, i);
                emit(Tri{a, m, c}, t, true);
                emit(Tri{m, b, c}, t, true);
                green += 2;
            } else if (count == 2) {
                // e is the edge without a midpoint; a=v[e], b=v[e+1], c=v[e+2]; p on (b,c), q on (c,a).
                const int e = !h[0] ? 0 : !h[1] ? 1 : 2;
                const int a = n.v[e], b = n.v[(e + 1) % 3], c = n.v[(e + 2) % 3];
                const int p = hangingMid(n, (e + 1) % 3), q = hangingMid(n, (e + 2) % 3);
                emit(Tri{p, c, q}, t, true);
                // The quad (a, b, p, q): take the diagonal whose two triangles have the larger minimum
                // angle (ties: diagonal a-p, so the choice is deterministic).
                const double viaAP = std::max(max_corner_cos(P[a], P[b], P[p]), max_corner_cos(P[a], P[p], P[q]));
                const double viaBQ = std::max(max_corner_cos(P[a], P[b], P[q]), max_corner_cos(P[b], P[p], P[q]));
                if (viaAP <= viaBQ) {
                    emit(Tri{a, b, p}, t, true);
                    emit(Tri{a, p, q}, t, true);
                } else {
                    emit(Tri{a, b, q}, t, true);
                    emit(Tri{b, p, q}, t, true);
                }
                green += 3;
            } else {
                throw InternalError("Hierarchy: leaf with three hanging midpoints survived closure");
            }
        }
        stats.greenTriangles = green;
    }
};

Hierarchy::Hierarchy(const Mesh& base) : mImpl(std::make_unique<Impl>())
{
    ValidateOptions vo;
    vo.checkGeometry = false; // the topology is what the forest needs; geometry is the fitting's business
    const ValidationReport r = validate(base, vo);
    if (!r.ok())
        throw InputError("Hierarchy: the base mesh is not a closed, oriented 2-manifold: " + r.message);
    Impl& m = *mImpl;
    m.base = base;
    m.base.vertexLevel.assign(base.points.size(), 0);
    m.leaf.points = base.points;
    m.leaf.vertexLevel.assign(base.points.size(), 0);
    const int nt = static_cast<int>(base.triangles.size());
    m.nodes.resize(nt);
    // Pair each directed edge with its reverse by sorting (undirected key, direction, triangle*3+edge);
    // validation guaranteed exactly one use in each direction.
    struct Half
    {
        uint64_t key;
        int dir;
        int id;
        bool operator<(const Half& o) const { return key != o.key ? key < o.key : dir < o.dir; }
    };
    std::vector<Half> half(3 * static_cast<size_t>(nt));
    for (int t = 0; t < nt; ++t) {
        Node& n = m.nodes[t];
        n.v = base.triangles[t];
        n.base = t;
        for (int e = 0; e < 3; ++e) {
            const int a = n.v[e], b = n.v[(e + 1) % 3];
            half[3 * t + e] = Half{EdgeMap::key(a, b), a < b ? 0 : 1, 3 * t + e};
        }
    }
    std::sort(half.begin(), half.end());
    for (size_t k = 0; k + 1 < half.size(); k += 2) {
        const int x = half[k].id, y = half[k + 1].id;
        m.nodes[x / 3].nbr[x % 3] = y / 3;
        m.nodes[y / 3].nbr[y % 3] = x / 3;
    }
    SplitStats unused;
    m.rebuild(unused);
}

Hierarchy::~Hierarchy() = default;
Hierarchy::Hierarchy(Hierarchy&&) noexcept = default;
Hierarchy& Hierarchy::operator=(Hierarchy&&) noexcept = default;

const Mesh& Hierarchy::mesh() const { return mImpl->leaf; }
std::vector<Vec3>& Hierarchy::points() { return mImpl->leaf.points; }
int Hierarchy::level(int t) const { return mImpl->nodes[mImpl->leafNode[t]].level; }
bool Hierarchy::isGreen(int t) const { return mImpl->leafGreen[t] != 0; }
int Hierarchy::baseTriangle(int t) const { return mImpl->nodes[mImpl->leafNode[t]].base; }
int Hierarchy::maxLevel() const { return mImpl->maxLevel; }
const Mesh& Hierarchy::baseMesh() const { return mImpl->base; }
const std::vector<int>& Hierarchy::newVertices() const { return mImpl->created; }
int Hierarchy::midpoint(int a, int b) const { return mImpl->midpoints.find(a, b); }
size_t Hierarchy::redTriangleCount() const { return mImpl->nodes.size(); }

SplitStats Hierarchy::split(const std::vector<int>& leafTriangles)
{
    Impl& m = *mImpl;
    SplitStats stats;
    stats.requested = leafTriangles.size();
    m.created.clear();
    // Requests become red leaves (a green triangle stands for the red leaf it closes), sorted and
    // deduplicated so the edits happen in one fixed order whatever order the caller marked them in.
    std::vector<int> targets;
    targets.reserve(leafTriangles.size());
    const int nl = static_cast<int>(m.leafNode.size());
    for (int t : leafTriangles) {
        if (t < 0 || t >= nl)
            throw InternalError("Hierarchy::split: leaf triangle " + std::to_string(t) + " out of range");
        targets.push_back(m.leafNode[t]);
    }
    std::sort(targets.begin(), targets.end());
    targets.erase(std::unique(targets.begin(), targets.end()), targets.end());
    // Room for the new vertices of the requested splits and as many forced ones, so the position arrays
    // rarely reallocate mid-batch.
    ensure_capacity(m.leaf.points, m.leaf.points.size() + 6 * targets.size());
    ensure_capacity(m.leaf.vertexLevel, m.leaf.points.capacity());
    for (int node : targets) m.splitBalanced(node, stats, false);
    m.rebuild(stats);
    return stats;
}

SplitStats Hierarchy::splitAll()
{
    Impl& m = *mImpl;
    SplitStats stats;
    m.created.clear();
    // Red leaves in node order; each is at its neighbours' level or finer after its predecessors split,
    // but balance forcing may split some first; splitBalanced skips those already split.
    std::vector<int> leaves;
    for (size_t t = 0; t < m.nodes.size(); ++t)
        if (m.nodes[t].firstChild < 0) leaves.push_back(static_cast<int>(t));
    stats.requested = m.leaf.triangles.size();
    ensure_capacity(m.leaf.points, m.leaf.points.size() + 3 * leaves.size());
    ensure_capacity(m.leaf.vertexLevel, m.leaf.points.capacity());
    for (int t : leaves) m.splitBalanced(t, stats, false);
    m.rebuild(stats);
    return stats;
}

} // namespace vdb_isofit
