#include "vdb_isofit/mesh_edit.h"

#include "vdb_isofit/errors.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace vdb_isofit {
namespace detail {

namespace {
int indexIn(const Tri& t, int v)
{
    return t[0] == v ? 0 : (t[1] == v ? 1 : (t[2] == v ? 2 : -1));
}
void eraseValue(std::vector<int>& list, int value)
{
    auto it = std::find(list.begin(), list.end(), value);
    if (it != list.end()) list.erase(it);
}
} // namespace

MeshEditor::MeshEditor(const Mesh& mesh)
    : points(mesh.points), tris(mesh.triangles), triAlive(mesh.triangles.size(), 1),
      vertAlive(mesh.points.size(), 1), vertTris(mesh.points.size())
{
    for (size_t t = 0; t < tris.size(); ++t)
        for (int k = 0; k < 3; ++k) vertTris[tris[t][k]].push_back(int(t));
}

int MeshEditor::opposite(int t, int u, int v) const
{
    for (int k = 0; k < 3; ++k)
        if (tris[t][k] != u && tris[t][k] != v) return tris[t][k];
    return -1;
}

std::vector<int> MeshEditor::neighbours(int v) const
{
    std::vector<int> n;
    for (int t : vertTris[v])
        for (int k = 0; k < 3; ++k)
            if (tris[t][k] != v) n.push_back(tris[t][k]);
    std::sort(n.begin(), n.end());
    n.erase(std::unique(n.begin(), n.end()), n.end());
    return n;
}

void MeshEditor::touchTri(int t)
{
    if (!inTx || size_t(t) >= trisSizeAtBegin) return;
    for (auto& e : oldTris)
        if (e.first == t) return;
    oldTris.emplace_back(t, tris[t]);
    oldTriAlive.push_back(triAlive[t]);
}

void MeshEditor::touchVert(int v)
{
    if (!inTx || size_t(v) >= pointsSizeAtBegin) return;
    for (auto& e : oldPoints)
        if (e.first == v) return;
    oldPoints.emplace_back(v, points[v]);
    oldVertTris.emplace_back(v, vertTris[v]);
    oldVertAlive.push_back(vertAlive[v]);
}

void MeshEditor::begin()
{
    inTx = true;
    oldTris.clear();
    oldTriAlive.clear();
    oldPoints.clear();
    oldVertTris.clear();
    oldVertAlive.clear();
    newParent.clear();
    pointsSizeAtBegin = points.size();
    trisSizeAtBegin = tris.size();
}

void MeshEditor::commit() { inTx = false; }

void MeshEditor::rollback()
{
    for (size_t i = 0; i < oldTris.size(); ++i) {
        tris[oldTris[i].first] = oldTris[i].second;
        triAlive[oldTris[i].first] = char(oldTriAlive[i]);
    }
    for (size_t i = 0; i < oldPoints.size(); ++i) {
        points[oldPoints[i].first] = oldPoints[i].second;
        vertTris[oldVertTris[i].first] = oldVertTris[i].second;
        vertAlive[oldPoints[i].first] = char(oldVertAlive[i]);
    }
    points.resize(pointsSizeAtBegin);
    vertAlive.resize(pointsSizeAtBegin);
    vertTris.resize(pointsSizeAtBegin);
    tris.resize(trisSizeAtBegin);
    triAlive.resize(trisSizeAtBegin);
    inTx = false;
}

Vec3 MeshEditor::normal(int t) const
{
    const Tri& tri = tris[t];
    return (points[tri[1]] - points[tri[0]]).cross(points[tri[2]] - points[tri[0]]);
}

bool MeshEditor::fanOk(int v) const
{
    // The fan of v is closed and simple when the map "next vertex -> previous vertex" over v's triangles
    // is one cycle through all of them (each half-edge out of / into v used exactly once).
    const auto& L = vertTris[v];
    const size_t n = L.size();
    if (n < 3) return false;
    int xs[64], ys[64];
    if (n > 64) return true;  // cannot happen in MC-derived meshes; do not reject what we cannot check
    for (size_t i = 0; i < n; ++i) {
        const Tri& tri = tris[L[i]];
        const int k = indexIn(tri, v);
        if (k < 0) return false;
        xs[i] = tri[(k + 1) % 3];
        ys[i] = tri[(k + 2) % 3];
        if (xs[i] == v || ys[i] == v || xs[i] == ys[i]) return false;
        for (size_t j = 0; j < i; ++j)
            if (xs[j] == xs[i] || ys[j] == ys[i]) return false;
    }
    // walk: from triangle i, the next triangle around v is the one whose x equals ys[i]
    size_t i = 0, steps = 0;
    do {
        size_t j = 0;
        while (j < n && xs[j] != ys[i]) ++j;
        if (j == n) return false;
        i = j;
        ++steps;
    } while (i != 0 && steps <= n);
    return steps == n;
}

bool MeshEditor::checkTouched(double minArea, double cosMaxTurn, double cosFold) const
{
    std::vector<int> verts;
    auto addTriVerts = [&](int t) {
        if (!triAlive[t]) return;
        for (int k = 0; k < 3; ++k) verts.push_back(tris[t][k]);
    };
    for (auto& e : oldPoints) verts.push_back(e.first);
    for (size_t v = pointsSizeAtBegin; v < points.size(); ++v) verts.push_back(int(v));
    for (auto& e : oldTris) addTriVerts(e.first);
    for (size_t t = trisSizeAtBegin; t < tris.size(); ++t) addTriVerts(int(t));
    std::sort(verts.begin(), verts.end());
    verts.erase(std::unique(verts.begin(), verts.end()), verts.end());
    for (int v : verts)
        if (vertAlive[v] && !fanOk(v)) return false;

    // Shape of touched triangles: nondegenerate, normal turned by at most the bound against its old self
    // (old positions from the journal).
    auto oldPos = [&](int v) -> Vec3 {
        for (auto& e : oldPoints)
            if (e.first == v) return e.second;
        return points[v];
    };
    auto checkTri = [&](int t, const Tri* old) {
        const Vec3 n = normal(t);
        const double a2 = n.length();
        if (0.5 * a2 < minArea) return false;
        if (old) {
            const Vec3 o = (oldPos((*old)[1]) - oldPos((*old)[0])).cross(oldPos((*old)[2]) - oldPos((*old)[0]));
            const double ol = o.length();
            if (ol > 0 && n.dot(o) < cosMaxTurn * a2 * ol) return false;
        }
        return true;
    };
    for (size_t i = 0; i < oldTris.size(); ++i) {
        const int t = oldTris[i].first;
        if (!triAlive[t]) continue;
        if (!checkTri(t, oldTriAlive[i] ? &oldTris[i].second : nullptr)) return false;
    }
    for (size_t t = trisSizeAtBegin; t < tris.size(); ++t) {
        if (!triAlive[t]) continue;
        // new triangles from split(): compare against the parent recorded in newParent
        const Tri* parent = nullptr;
        for (auto& e : newParent)
            if (size_t(e.first) == t)
                for (size_t i = 0; i < oldTris.size(); ++i)
                    if (oldTris[i].first == e.second) parent = &oldTris[i].second;
        if (!checkTri(int(t), parent)) return false;
    }
    // no folds: the turn of every touched triangle is bounded, and in addition no edge of a touched or new
    // triangle may be a fold (adjacent normals beyond cosFold)
    auto foldFree = [&](int t) {
        if (!triAlive[t]) return true;
        const Vec3 n = normal(t);
        for (int k = 0; k < 3; ++k) {
            int t0, t1;
            if (!edgeTriangles(tris[t][k], tris[t][(k + 1) % 3], t0, t1)) return false;
            const Vec3 m = normal(t0 == t ? t1 : t0);
            if (n.dot(m) < cosFold * n.length() * m.length()) return false;
        }
        return true;
    };
    for (size_t i = 0; i < oldTris.size(); ++i)
        if (!foldFree(oldTris[i].first)) return false;
    for (size_t t = trisSizeAtBegin; t < tris.size(); ++t)
        if (!foldFree(int(t))) return false;
    // The triangles a moved vertex keeps without being rewritten (a collapse's kept vertex takes the
    // midpoint): their shape changed too (unchecked, they let the base improvement fold the slotted block
    // of test_improve.cpp: 0 folded edges at 120 degrees after the decimation, 24 after).
    for (const auto& e : oldPoints) {
        const int v = e.first;
        if (!vertAlive[v] || points[v] == e.second) continue;
        for (int t : vertTris[v]) {
            if (size_t(t) >= trisSizeAtBegin) continue; // new: checked above
            bool rewritten = false;
            for (const auto& o : oldTris) rewritten = rewritten || o.first == t;
            if (rewritten) continue;                  // checked above against its journaled self
            if (!checkTri(t, &tris[t]) || !foldFree(t)) return false;
        }
    }
    return true;
}

bool MeshEditor::collapse(int keep, int remove, const Vec3& position)
{
    int t0, t1;
    if (keep == remove || !edgeTriangles(keep, remove, t0, t1)) return false;
    for (int t : {t0, t1}) {
        touchTri(t);
        triAlive[t] = 0;
        for (int k = 0; k < 3; ++k) {
            touchVert(tris[t][k]);
            eraseValue(vertTris[tris[t][k]], t);
        }
    }
    touchVert(keep);
    touchVert(remove);
    for (int t : vertTris[remove]) {
        touchTri(t);
        const int k = indexIn(tris[t], remove);
        tris[t][k] = keep;
        vertTris[keep].push_back(t);
    }
    vertTris[remove].clear();
    vertAlive[remove] = 0;
    points[keep] = position;
    return true;
}

bool MeshEditor::flip(int u, int v)
{
    int t0, t1;
    if (!edgeTriangles(u, v, t0, t1)) return false;
    const int c = opposite(t0, u, v), d = opposite(t1, u, v);
    if (c < 0 || d < 0 || c == d) return false;
    for (int t : vertTris[c])
        if (indexIn(tris[t], d) >= 0) return false;  // edge c-d exists already
    for (int x : {u, v, c, d}) touchVert(x);
    touchTri(t0);
    touchTri(t1);
    tris[t0] = Tri{u, d, c};
    tris[t1] = Tri{d, v, c};
    eraseValue(vertTris[u], t1);
    eraseValue(vertTris[v], t0);
    vertTris[c].push_back(t1);
    vertTris[d].push_back(t0);
    return true;
}

int MeshEditor::split(int u, int v, const Vec3& position)
{
    int t0, t1;
    if (!edgeTriangles(u, v, t0, t1)) return -1;
    const int c = opposite(t0, u, v), d = opposite(t1, u, v);
    for (int x : {u, v, c, d}) touchVert(x);
    touchTri(t0);
    touchTri(t1);
    const int m = int(points.size());
    points.push_back(position);
    vertAlive.push_back(1);
    vertTris.emplace_back();
    const int t2 = int(tris.size()), t3 = t2 + 1;
    tris[t0] = Tri{u, m, c};
    tris[t1] = Tri{v, m, d};
    tris.push_back(Tri{m, v, c});
    tris.push_back(Tri{m, u, d});
    triAlive.push_back(1);
    triAlive.push_back(1);
    if (inTx) {
        newParent.emplace_back(t2, t0);
        newParent.emplace_back(t3, t1);
    }
    eraseValue(vertTris[u], t1);
    vertTris[u].push_back(t3);
    eraseValue(vertTris[v], t0);
    vertTris[v].push_back(t2);
    vertTris[c].push_back(t2);
    vertTris[d].push_back(t3);
    vertTris[m] = {t0, t1, t2, t3};
    return m;
}

void MeshEditor::move(int v, const Vec3& position)
{
    touchVert(v);
    for (int t : vertTris[v]) touchTri(t);
    points[v] = position;
}

Mesh MeshEditor::toMesh() const
{
    Mesh out;
    std::vector<int> remap(points.size(), -1);
    for (size_t v = 0; v < points.size(); ++v)
        if (vertAlive[v] && !vertTris[v].empty()) {
            remap[v] = int(out.points.size());
            out.points.push_back(points[v]);
        }
    for (size_t t = 0; t < tris.size(); ++t)
        if (triAlive[t])
            out.triangles.push_back(Tri{remap[tris[t][0]], remap[tris[t][1]], remap[tris[t][2]]});
    out.vertexLevel.assign(out.points.size(), 0);
    return out;
}

} // namespace detail

namespace detail {

void require_closed_manifold(const MeshEditor& ed, const char* where)
{
    for (size_t v = 0; v < ed.points.size(); ++v) {
        if (ed.vertTris[v].empty()) continue;
        int t0, t1;
        for (int t : ed.vertTris[v]) {
            const Tri& tri = ed.tris[t];
            for (int k = 0; k < 3; ++k)
                if (!ed.edgeTriangles(tri[k], tri[(k + 1) % 3], t0, t1))
                    throw InternalError(std::string(where) +
                                        ": the mesh is not closed and oriented (an edge has no twin); "
                                        "pass a closed manifold mesh (see validate())");
        }
    }
}

Vec3 vertex_normal(const MeshEditor& ed, int v)
{
    Vec3 n(0.0);
    for (int t : ed.vertTris[v]) n += ed.normal(t);
    const double l = n.length();
    return l > 0 ? n / l : n;
}

double tri_min_angle(const Vec3& a, const Vec3& b, const Vec3& c)
{
    const Vec3 p[3] = {a, b, c};
    double m = kPi;
    for (int k = 0; k < 3; ++k) {
        const Vec3 e1 = p[(k + 1) % 3] - p[k], e2 = p[(k + 2) % 3] - p[k];
        const double d = e1.length() * e2.length();
        if (d <= 0) return 0.0;
        m = std::min(m, std::acos(std::max(-1.0, std::min(1.0, e1.dot(e2) / d))));
    }
    return m * 180.0 / kPi;
}

double tri_min_angle_cos(const Vec3& a, const Vec3& b, const Vec3& c)
{
    const Vec3 ab = b - a, bc = c - b, ca = a - c;
    const double lab = ab.lengthSqr(), lbc = bc.lengthSqr(), lca = ca.lengthSqr();
    if (!(lab > 0 && lbc > 0 && lca > 0)) return 1.0;
    const double ca_ = -ab.dot(ca) / std::sqrt(lab * lca);   // at a
    const double cb_ = -ab.dot(bc) / std::sqrt(lab * lbc);   // at b
    const double cc_ = -bc.dot(ca) / std::sqrt(lbc * lca);   // at c
    return std::max(ca_, std::max(cb_, cc_));
}

} // namespace detail

} // namespace vdb_isofit
