/// @file mc_topology.cpp
/// Counting volumeToMesh's surface from its cells (see mc_topology.h for what is counted and why it equals
/// the polygon mesh's V, E, F).
///
/// Passes (each parallel over the marked cells' leaves, every write going to the leaf's own cells or
/// vertices, so nothing depends on the thread count):
///   0. OpenVDB marks the cells and corrects their signs; we number the vertices (groups) leaf by leaf.
///   1. vertex positions (volumeToMesh's formula, index space);
///   2. per cell: its own quads (the x, y and z edges at its corner 0: area, faces, used vertices, local
///      unions; unions that leave the leaf are queued) and the polygon edges on its +x, +y, +z faces;
///   3. serially: the queued unions, then the per-component sums in vertex order.

#include "vdb_isofit/mc_topology.h"

#include <openvdb/tools/VolumeToMesh.h>
#include <openvdb/tree/LeafManager.h>

#include <tbb/parallel_for.h>

#include <array>
#include <atomic>
#include <memory>
#include <numeric>

namespace vdb_isofit {

namespace {

namespace vtm = openvdb::tools::volume_to_mesh_internal;
using openvdb::Coord;
using TreeT = openvdb::FloatTree;
using BoolTreeT = TreeT::ValueConverter<bool>::Type;
using Int16TreeT = TreeT::ValueConverter<openvdb::Int16>::Type;
using Index32TreeT = TreeT::ValueConverter<openvdb::Index32>::Type;
/// One marked cell: (first vertex << 16) | volumeToMesh's 16-bit cell flags (corrected sign configuration,
/// INSIDE, XEDGE/YEDGE/ZEDGE). Off = not marked.
using CellTreeT = TreeT::ValueConverter<openvdb::Int64>::Type;
using CellLeafT = CellTreeT::LeafNodeType;
using CellAcc = openvdb::tree::ValueAccessor<const CellTreeT>;

/// volumeToMesh's local cell edges 1..12 (computePoint's order): start corner offset, axis, corner pair.
struct LocalEdge
{
    int d[3];
    int axis;
    int c0, c1;
};
constexpr LocalEdge kEdges[13] = {{{0, 0, 0}, 0, 0, 0},
                                  {{0, 0, 0}, 0, 0, 1}, {{1, 0, 0}, 2, 1, 2}, {{0, 0, 1}, 0, 3, 2},
                                  {{0, 0, 0}, 2, 0, 3}, {{0, 1, 0}, 0, 4, 5}, {{1, 1, 0}, 2, 5, 6},
                                  {{0, 1, 1}, 0, 7, 6}, {{0, 1, 0}, 2, 4, 7}, {{0, 0, 0}, 1, 0, 4},
                                  {{1, 0, 0}, 1, 1, 5}, {{1, 0, 1}, 1, 2, 6}, {{0, 0, 1}, 1, 3, 7}};

/// Local edge index by axis and start offset in the cell (the offset along the axis is 0).
struct LocalEdgeIndex
{
    int index[3][2][2][2] = {};
    LocalEdgeIndex()
    {
        for (int e = 1; e <= 12; ++e) index[kEdges[e].axis][kEdges[e].d[0]][kEdges[e].d[1]][kEdges[e].d[2]] = e;
    }
    int operator()(int axis, const int d[3]) const { return index[axis][d[0]][d[1]][d[2]]; }
};
const LocalEdgeIndex kLocal;

constexpr int kFlagBits = 16;
inline unsigned signs_of(openvdb::Int64 cell) { return unsigned(cell & vtm::SIGNS); }
inline unsigned flags_of(openvdb::Int64 cell) { return unsigned(cell & 0xFFFF); }
inline uint32_t first_vertex(openvdb::Int64 cell) { return uint32_t(cell >> kFlagBits); }
inline bool crosses(unsigned s, int e) { return ((s >> kEdges[e].c0) ^ (s >> kEdges[e].c1)) & 1u; }

/// The vertex of a cell's group holding local edge e (volumeToMesh's indexing: one point per group).
inline uint32_t vertex_of(openvdb::Int64 cell, int e)
{
    const unsigned s = signs_of(cell);
    const uint32_t base = first_vertex(cell);
    return vtm::sEdgeGroupTable[s][0] > 1 ? base + vtm::sEdgeGroupTable[s][e] - 1 : base;
}

/// Cell lookups: straight from the current leaf when the cell lies in it (most do), else the accessor.
struct CellLookup
{
    const CellAcc& acc;
    const CellLeafT* leaf = nullptr;
    Coord origin;
    void set_leaf(const CellLeafT& l)
    {
        leaf = &l;
        origin = l.origin();
    }
    bool operator()(const Coord& c, openvdb::Int64& cell) const
    {
        const Coord r = c - origin;
        if (unsigned(r[0]) < CellLeafT::DIM && unsigned(r[1]) < CellLeafT::DIM && unsigned(r[2]) < CellLeafT::DIM) {
            const openvdb::Index off = CellLeafT::coordToOffset(c);
            if (!leaf->isValueOn(off)) return false;
            cell = leaf->getValue(off);
            return true;
        }
        return acc.probeValue(c, cell);
    }
};

/// The quad of the grid edge from p along `axis` (volumeToMesh's vertex order: the cells p, p - u,
/// p - u - w, p - w), or false when one of the four cells is not marked (volumeToMesh emits none then).
bool quad_at(const CellLookup& look, const Coord& p, int axis, uint32_t v[4])
{
    const int u = axis == 2 ? 1 : (axis + 1) % 3, w = axis == 2 ? 0 : (axis + 2) % 3;
    static constexpr int kOff[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
    for (int k = 0; k < 4; ++k) {
        int d[3] = {0, 0, 0};
        d[u] = kOff[k][0];
        d[w] = kOff[k][1];
        openvdb::Int64 cell;
        if (!look(p - Coord(d[0], d[1], d[2]), cell)) return false;
        v[k] = vertex_of(cell, kLocal(axis, d));
    }
    return true;
}

/// Union-find with path halving; the smaller index becomes the root.
inline uint32_t find(std::vector<uint32_t>& parent, uint32_t a)
{
    while (parent[a] != a) a = parent[a] = parent[parent[a]];
    return a;
}
inline void unite(std::vector<uint32_t>& parent, uint32_t a, uint32_t b)
{
    a = find(parent, a);
    b = find(parent, b);
    if (a != b) parent[std::max(a, b)] = std::min(a, b);
}

inline double tri_area(const openvdb::Vec3d& a, const openvdb::Vec3d& b, const openvdb::Vec3d& c)
{
    return 0.5 * (b - a).cross(c - a).length();
}

} // namespace

McSurface count_mc_surface(const openvdb::FloatGrid& g, double iso)
{
    McSurface out;
    const TreeT& tree = g.tree();
    const float isoF = float(iso);
    // volumeToMesh inverts the orientation of every grid class but level sets (its "inside is above the
    // iso-value" rule); the orientation decides which diagonal the quads' area is summed along.
    const bool invert = g.getGridClass() != openvdb::GRID_LEVEL_SET;

    // 0. OpenVDB's marking and sign correction (what volumeToMesh does first), then one vertex per group.
    Int16TreeT signFlags(0);
    {
        BoolTreeT intersection(false);
        vtm::identifySurfaceIntersectingVoxels(intersection, tree, isoF);
        if (intersection.empty()) return out;
        Index32TreeT pointIndex(std::numeric_limits<openvdb::Index32>::max());
        vtm::computeAuxiliaryData(signFlags, pointIndex, intersection, tree, isoF);
    }
    CellTreeT cells(signFlags, openvdb::Int64(-1), openvdb::TopologyCopy());
    std::vector<CellLeafT*> leaves;
    cells.getNodes(leaves);
    const size_t nLeaves = leaves.size();
    std::vector<uint32_t> leafFirst(nLeaves + 1, 0);
    {
        tbb::parallel_for(tbb::blocked_range<size_t>(0, nLeaves), [&](const tbb::blocked_range<size_t>& r) {
            openvdb::tree::ValueAccessor<const Int16TreeT> sacc(signFlags);
            for (size_t n = r.begin(); n != r.end(); ++n) {
                const auto* sl = sacc.probeConstLeaf(leaves[n]->origin());
                uint32_t count = 0;
                for (auto it = leaves[n]->beginValueOn(); it; ++it)
                    count += vtm::sEdgeGroupTable[uint8_t(vtm::SIGNS & sl->getValue(it.pos()))][0];
                leafFirst[n + 1] = count;
            }
        });
        for (size_t n = 0; n < nLeaves; ++n) leafFirst[n + 1] += leafFirst[n];
        tbb::parallel_for(tbb::blocked_range<size_t>(0, nLeaves), [&](const tbb::blocked_range<size_t>& r) {
            openvdb::tree::ValueAccessor<const Int16TreeT> sacc(signFlags);
            for (size_t n = r.begin(); n != r.end(); ++n) {
                const auto* sl = sacc.probeConstLeaf(leaves[n]->origin());
                openvdb::Int64 next = leafFirst[n];
                for (auto it = leaves[n]->beginValueOn(); it; ++it) {
                    const uint8_t s = uint8_t(vtm::SIGNS & sl->getValue(it.pos()));
                    it.setValue((next << kFlagBits) | openvdb::Int64(uint16_t(sl->getValue(it.pos()))));
                    next += vtm::sEdgeGroupTable[s][0];
                }
            }
        });
    }
    signFlags.clear();
    const size_t nV = leafFirst[nLeaves];

    // 1. Vertex positions, index space: volumeToMesh's average of the group's edge crossings.
    std::vector<openvdb::Vec3d> pos(nV);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nLeaves), [&](const tbb::blocked_range<size_t>& r) {
        openvdb::tree::ValueAccessor<const TreeT> acc(tree);
        std::array<double, 8> values;
        std::array<openvdb::Vec3d, 4> points;
        for (size_t n = r.begin(); n != r.end(); ++n) {
            const TreeT::LeafNodeType* input = acc.probeConstLeaf(leaves[n]->origin());
            for (auto it = leaves[n]->cbeginValueOn(); it; ++it) {
                const Coord ijk = it.getCoord();
                // the eight corners from the leaf's buffer when they are all in it (as volumeToMesh does)
                if (input && vtm::isInternalLeafCoord<TreeT::LeafNodeType>(CellLeafT::offsetToLocalCoord(it.pos())))
                    vtm::getCellVertexValues(*input, it.pos(), values);
                else
                    vtm::getCellVertexValues(acc, ijk, values);
                const size_t count = vtm::computeCellPoints(points, values, uint8_t(signs_of(*it)), iso);
                const uint32_t base = first_vertex(*it);
                for (size_t k = 0; k < count; ++k) pos[base + k] = points[k] + ijk.asVec3d();
            }
        }
    });

    // 2a. Quads, owned by the cell at their edge's start (its x, y and z edges at corner 0); the counts go
    //     to the owner's vertex in the quad, the emitted edges to emitted[first vertex of the cell].
    std::vector<uint32_t> parent(nV);
    std::iota(parent.begin(), parent.end(), 0u);
    std::unique_ptr<std::atomic<uint8_t>[]> used(new std::atomic<uint8_t>[nV]);
    for (size_t v = 0; v < nV; ++v) used[v].store(0, std::memory_order_relaxed);
    std::vector<uint8_t> facesOwn(nV, 0), edgesOwn(nV, 0), emitted(nV, 0);
    std::vector<double> areaOwn(nV, 0.0);
    std::vector<std::vector<std::array<uint32_t, 4>>> crossing(nLeaves);  // quads joining other leaves
    std::atomic<size_t> quads{0};
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nLeaves), [&](const tbb::blocked_range<size_t>& r) {
        CellAcc acc(cells);
        CellLookup look{acc, nullptr, Coord()};
        size_t localQuads = 0;
        for (size_t n = r.begin(); n != r.end(); ++n) {
            const CellLeafT& leaf = *leaves[n];
            look.set_leaf(leaf);
            for (auto it = leaf.cbeginValueOn(); it; ++it) {
                const Coord ijk = it.getCoord();
                const Coord local = CellLeafT::offsetToLocalCoord(it.pos());
                const openvdb::Int64 cell = *it;
                const unsigned flags = flags_of(cell);
                // volumeToMesh's orientation of this cell's quads (addPrim's `reverse`): INSIDE is corner 0's
                // side before the ambiguity correction (which complements the signs, so signs & 1 may differ)
                const bool inside = bool(flags & vtm::INSIDE) != invert;
                uint8_t emits = 0;
                for (int axis = 0; axis < 3; ++axis) {
                    if (!(flags & (unsigned(vtm::XEDGE) << axis))) continue;  // volumeToMesh's own edge flags
                    uint32_t v[4];
                    if (!quad_at(look, ijk, axis, v)) continue;
                    emits |= uint8_t(1u << axis);
                    ++localQuads;
                    ++facesOwn[v[0]];
                    // The area of the two triangles a user gets when splitting the returned quad along its 0-2
                    // diagonal: a reversed quad is (v3, v2, v1, v0), so its diagonal is v1-v3. On a non-planar
                    // quad the two diagonals give different areas (white noise: up to 0.3% per component).
                    const bool reversed = axis == 2 ? !inside : inside;
                    areaOwn[v[0]] += reversed
                        ? tri_area(pos[v[1]], pos[v[2]], pos[v[3]]) + tri_area(pos[v[1]], pos[v[3]], pos[v[0]])
                        : tri_area(pos[v[0]], pos[v[1]], pos[v[2]]) + tri_area(pos[v[0]], pos[v[2]], pos[v[3]]);
                    for (uint32_t x : v) used[x].store(1, std::memory_order_relaxed);
                    const int u = axis == 2 ? 1 : (axis + 1) % 3, w = axis == 2 ? 0 : (axis + 2) % 3;
                    if (local[u] > 0 && local[w] > 0) {
                        for (int k = 1; k < 4; ++k) unite(parent, v[0], v[k]);
                    } else {
                        crossing[n].push_back({v[0], v[1], v[2], v[3]});
                    }
                }
                emitted[first_vertex(cell)] = emits;
            }
        }
        quads += localQuads;
    });
    out.quads = quads;

    // 2b. Polygon edges, owned by the lower cell of the face they cross: per +x, +y, +z face shared with a
    //     marked cell, the distinct (group, group) pairs of the face's grid edges that carry a quad.
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nLeaves), [&](const tbb::blocked_range<size_t>& r) {
        CellAcc acc(cells);
        CellLookup look{acc, nullptr, Coord()};
        for (size_t n = r.begin(); n != r.end(); ++n) {
            const CellLeafT& leaf = *leaves[n];
            look.set_leaf(leaf);
            for (auto it = leaf.cbeginValueOn(); it; ++it) {
                const Coord ijk = it.getCoord();
                const openvdb::Int64 cell = *it;
                const unsigned s = signs_of(cell);
                for (int axis = 0; axis < 3; ++axis) {
                    const int u = (axis + 1) % 3, w = (axis + 2) % 3;
                    openvdb::Int64 other = -1;
                    bool otherKnown = false;
                    uint32_t pairs[4][2];
                    int nPairs = 0;
                    for (int along : {u, w}) {
                        const int across = along == u ? w : u;
                        for (int o = 0; o < 2; ++o) {
                            int d[3] = {0, 0, 0};
                            d[axis] = 1;
                            d[across] = o;
                            const int le = kLocal(along, d);
                            if (!crosses(s, le)) continue;  // only a filter: the correction complements signs, keeping crossings
                            if (!otherKnown) {
                                Coord nb = ijk;
                                nb[axis] += 1;
                                otherKnown = true;
                                if (!look(nb, other)) other = -1;
                            }
                            if (other < 0) break;
                            openvdb::Int64 owner;  // the cell at the grid edge's start owns its quad
                            if (!look(ijk + Coord(d[0], d[1], d[2]), owner)) continue;
                            if (!(emitted[first_vertex(owner)] & (1u << along))) continue;
                            const uint32_t a = vertex_of(cell, le);
                            d[axis] = 0;
                            const uint32_t b = vertex_of(other, kLocal(along, d));
                            bool seen = false;
                            for (int k = 0; k < nPairs; ++k) seen |= (pairs[k][0] == a && pairs[k][1] == b);
                            if (!seen) {
                                pairs[nPairs][0] = a;
                                pairs[nPairs][1] = b;
                                ++nPairs;
                                ++edgesOwn[a];
                            }
                        }
                        if (otherKnown && other < 0) break;
                    }
                }
            }
        }
    });

    // 3. Serial: unions across leaves (in leaf order), then components in vertex order.
    for (const auto& list : crossing)
        for (const auto& q : list)
            for (int k = 1; k < 4; ++k) unite(parent, q[0], q[k]);
    std::vector<int> compOf(nV, -1);
    for (uint32_t v = 0; v < nV; ++v) {
        if (!used[v].load(std::memory_order_relaxed)) continue;
        const uint32_t root = find(parent, v);
        if (compOf[root] < 0) {
            compOf[root] = int(out.components.size());
            out.components.emplace_back();
        }
        McComponent& c = out.components[size_t(compOf[root])];
        ++c.vertices;
        c.edges += edgesOwn[v];
        c.faces += facesOwn[v];
        c.area += areaOwn[v];
        c.bounds.expand(pos[v]);
    }
    return out;
}

} // namespace vdb_isofit
