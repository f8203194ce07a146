#pragma once
/// @file mesh_edit.h
/// The local edit kernel (collapse, flip, split, move with a journal and a local validity check) that the
/// base-mesh stages share, and the small geometric helpers they use. Internal (namespace detail): the
/// stages' own headers are the API.

#include "vdb_isofit/mesh.h"

#include <cstddef>
#include <utility>
#include <vector>

namespace vdb_isofit {
namespace detail {

/// Triangles of edge (u, v) of a mesh given by its triangles and each vertex's triangle list: t0 holds
/// u->v, t1 holds v->u (the last found when the edge is not manifold). false when either is missing.
/// Cost O(valence of u). Shared by MeshEditor and the base map's simplifier (base_map.cpp).
inline bool edge_triangles(const std::vector<std::vector<int>>& vertTris, const std::vector<Tri>& tris, int u, int v,
                           int& t0, int& t1)
{
    t0 = t1 = -1;
    for (int t : vertTris[u]) {
        const Tri& tri = tris[t];
        const int i = tri[0] == u ? 0 : (tri[1] == u ? 1 : 2);
        if (tri[(i + 1) % 3] == v) t0 = t;
        if (tri[(i + 2) % 3] == v) t1 = t;
    }
    return t0 >= 0 && t1 >= 0;
}

/// Local, journaled edit kernel for closed oriented manifold triangle meshes, shared by the base-mesh
/// repair (base_mesh.cpp), decimate(), improve_base_mesh() and coarsen_base_mesh(). Edits are applied, then checked locally (fans of the
/// touched vertices are single closed cycles of >= 3 triangles; touched triangles are not degenerate and
/// do not turn their normal by more than a bound) and rolled back if the check fails.
class MeshEditor
{
public:
    explicit MeshEditor(const Mesh& mesh);

    std::vector<Vec3> points;
    std::vector<Tri> tris;
    std::vector<char> triAlive, vertAlive;
    std::vector<std::vector<int>> vertTris;   ///< alive triangles incident to each vertex

    /// Triangles of edge (u,v): t0 holds u->v, t1 holds v->u. false when the edge does not exist.
    bool edgeTriangles(int u, int v, int& t0, int& t1) const { return edge_triangles(vertTris, tris, u, v, t0, t1); }
    /// Opposite vertex of edge (u,v) in triangle t.
    int opposite(int t, int u, int v) const;
    std::vector<int> neighbours(int v) const;   ///< sorted unique
    int valence(int v) const { return int(vertTris[v].size()); }

    // Raw edits (journaled when a transaction is open). Return false if the edit cannot even be applied.
    bool collapse(int keep, int remove, const Vec3& position);
    bool flip(int u, int v);
    /// Split edge (u,v) at position: returns the new vertex or -1.
    int split(int u, int v, const Vec3& position);
    void move(int v, const Vec3& position);

    void begin();
    void commit();
    void rollback();
    /// Check the touched vertices' fans and the shape of every triangle the edit changed (rewritten, new, or
    /// moved with one of its vertices); minArea in world units^2, cosMaxTurn: cosine of the largest allowed
    /// normal turn of such a triangle; cosFold: none of its edges may have a dihedral whose normals' cosine
    /// is below this (a fold; -0.9: ~154 deg).
    bool checkTouched(double minArea, double cosMaxTurn, double cosFold = -0.9) const;

    Vec3 normal(int t) const;   ///< unnormalized (twice the area)
    Mesh toMesh() const;        ///< compact: drop dead vertices and triangles (order kept)

private:
    void touchTri(int t);
    void touchVert(int v);
    bool fanOk(int v) const;
    bool inTx = false;
    std::vector<std::pair<int, Tri>> oldTris;
    std::vector<int> oldTriAlive;  // parallel to oldTris
    std::vector<std::pair<int, Vec3>> oldPoints;
    std::vector<std::pair<int, std::vector<int>>> oldVertTris;
    std::vector<char> oldVertAlive;  // parallel to oldPoints
    std::vector<std::pair<int, int>> newParent;  // (new triangle, triangle it was split from)
    size_t pointsSizeAtBegin = 0, trisSizeAtBegin = 0;
};

/// Throws InternalError naming `where` unless every edge of the editor's alive triangles has its twin
/// (closed and consistently oriented). Cost O(triangles * valence).
void require_closed_manifold(const MeshEditor& ed, const char* where);

/// Length of edge (u, v), world units.
inline double edge_length(const MeshEditor& ed, int u, int v) { return (ed.points[u] - ed.points[v]).length(); }

/// Unit area-weighted normal of vertex v (zero when its fan has no area).
Vec3 vertex_normal(const MeshEditor& ed, int v);

/// Smallest angle of triangle (a, b, c), degrees; 0 when degenerate.
double tri_min_angle(const Vec3& a, const Vec3& b, const Vec3& c);

/// Cosine of the smallest angle of triangle (a, b, c) (the largest cosine of its three angles); 1 when
/// degenerate. No acos: callers compare it against a bound's cosine.
double tri_min_angle_cos(const Vec3& a, const Vec3& b, const Vec3& c);

constexpr double kPi = 3.14159265358979323846;

} // namespace detail
} // namespace vdb_isofit
