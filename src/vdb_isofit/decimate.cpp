#include "vdb_isofit/decimate.h"

#include "vdb_isofit/errors.h"

#include <openvdb/tools/Interpolation.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <queue>
#include <string>
#include <tuple>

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

bool MeshEditor::edgeTriangles(int u, int v, int& t0, int& t1) const
{
    t0 = t1 = -1;
    for (int t : vertTris[u]) {
        const Tri& tri = tris[t];
        const int i = indexIn(tri, u);
        if (tri[(i + 1) % 3] == v) t0 = t;
        if (tri[(i + 2) % 3] == v) t1 = t;
    }
    return t0 >= 0 && t1 >= 0;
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

bool MeshEditor::checkTouched(double minArea, double cosMaxTurn) const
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
    // no folds: the turn of every touched triangle is bounded, and in addition no edge of a touched
    // triangle may become a near-fold (adjacent normals opposite).
    for (size_t i = 0; i < oldTris.size(); ++i) {
        const int t = oldTris[i].first;
        if (!triAlive[t]) continue;
        const Vec3 n = normal(t);
        for (int k = 0; k < 3; ++k) {
            int t0, t1;
            if (!edgeTriangles(tris[t][k], tris[t][(k + 1) % 3], t0, t1)) return false;
            const Vec3 m = normal(t1);
            if (n.dot(m) < -0.9 * n.length() * m.length()) return false;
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

namespace {

using detail::MeshEditor;
constexpr double kPi = 3.14159265358979323846;

double seconds_since(std::chrono::steady_clock::time_point t0)
{
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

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

double edge_len(const MeshEditor& ed, int u, int v) { return (ed.points[u] - ed.points[v]).length(); }

} // namespace

DecimateStats decimate(Mesh& mesh, const DecimateOptions& opt)
{
    const auto start = std::chrono::steady_clock::now();
    if (!(opt.alpha > 0) || !(opt.voxelSize > 0))
        throw OptionError("decimate: alpha and voxelSize must be positive; pass e.g. --alpha 0.5");
    if (!(opt.maxNormalChangeDegrees > 0 && opt.maxNormalChangeDegrees <= 180))
        throw OptionError("decimate: maxNormalChangeDegrees must be in (0, 180]");
    DecimateStats st;
    st.trianglesBefore = mesh.triangleCount();
    st.verticesBefore = mesh.vertexCount();
    MeshEditor ed(mesh);
    require_closed_manifold(ed, "decimate");
    const double thr = opt.alpha * opt.voxelSize;
    const double minArea = opt.minAreaVoxels2 * opt.voxelSize * opt.voxelSize;
    const double cosTurn = std::cos(opt.maxNormalChangeDegrees * kPi / 180.0);

    // Pass 1: triangles with three short edges -> one vertex at the barycentre. Smallest perimeter first.
    {
        std::vector<std::pair<double, int>> cand;
        for (size_t t = 0; t < ed.tris.size(); ++t) {
            const Tri& tri = ed.tris[t];
            const double a = edge_len(ed, tri[0], tri[1]), b = edge_len(ed, tri[1], tri[2]),
                         c = edge_len(ed, tri[2], tri[0]);
            if (a < thr && b < thr && c < thr) cand.emplace_back(a + b + c, int(t));
        }
        std::sort(cand.begin(), cand.end());
        for (auto& [perim, t] : cand) {
            (void)perim;
            if (!ed.triAlive[t]) continue;
            const Tri tri = ed.tris[t];
            if (!(edge_len(ed, tri[0], tri[1]) < thr && edge_len(ed, tri[1], tri[2]) < thr &&
                  edge_len(ed, tri[2], tri[0]) < thr))
                continue;  // an earlier collapse moved a corner
            const Vec3 bary = (ed.points[tri[0]] + ed.points[tri[1]] + ed.points[tri[2]]) / 3.0;
            const int keep = std::min({tri[0], tri[1], tri[2]});
            ed.begin();
            bool ok = true;
            for (int k = 0; k < 3 && ok; ++k)
                if (tri[k] != keep) ok = ed.collapse(keep, tri[k], bary);
            if (ok && ed.checkTouched(minArea, cosTurn)) {
                ed.commit();
                ++st.pass1Collapses;
            } else {
                ed.rollback();
                ++st.pass1Skipped;
            }
        }
    }

    // Pass 2: remaining short edges -> midpoint, shortest first (ties by vertex indices).
    {
        using Entry = std::tuple<double, int, int>;
        std::priority_queue<Entry, std::vector<Entry>, std::greater<Entry>> pq;
        auto pushEdgesOf = [&](int v) {
            for (int n : ed.neighbours(v)) {
                const double l = edge_len(ed, v, n);
                if (l < thr) pq.emplace(l, std::min(v, n), std::max(v, n));
            }
        };
        for (size_t t = 0; t < ed.tris.size(); ++t) {
            if (!ed.triAlive[t]) continue;
            const Tri& tri = ed.tris[t];
            for (int k = 0; k < 3; ++k) {
                const int u = tri[k], v = tri[(k + 1) % 3];
                if (u < v && edge_len(ed, u, v) < thr) pq.emplace(edge_len(ed, u, v), u, v);
            }
        }
        while (!pq.empty()) {
            auto [l, u, v] = pq.top();
            pq.pop();
            if (!ed.vertAlive[u] || !ed.vertAlive[v]) continue;
            int t0, t1;
            if (!ed.edgeTriangles(u, v, t0, t1)) continue;
            const double now = edge_len(ed, u, v);
            if (now != l) {
                if (now < thr) pq.emplace(now, u, v);
                continue;
            }
            ed.begin();
            bool ok = ed.collapse(u, v, 0.5 * (ed.points[u] + ed.points[v]));
            if (ok && ed.checkTouched(minArea, cosTurn)) {
                ed.commit();
                ++st.pass2Collapses;
                pushEdgesOf(u);
            } else {
                ed.rollback();
                ++st.pass2Skipped;
            }
        }
    }
    mesh = ed.toMesh();
    st.trianglesAfter = mesh.triangleCount();
    st.verticesAfter = mesh.vertexCount();
    st.seconds = seconds_since(start);
    return st;
}

MeshQuality mesh_quality(const Mesh& mesh)
{
    MeshQuality q;
    if (mesh.triangles.empty()) return q;
    double sum = 0.0, minAll = 180.0, edges = 0.0;
    size_t b30 = 0, b10 = 0;
    std::vector<int> val(mesh.points.size(), 0);
    for (const Tri& t : mesh.triangles) {
        double m = 180.0;
        for (int k = 0; k < 3; ++k) {
            const Vec3 a = mesh.points[t[k]], b = mesh.points[t[(k + 1) % 3]], c = mesh.points[t[(k + 2) % 3]];
            const Vec3 e1 = b - a, e2 = c - a;
            const double d = e1.length() * e2.length();
            const double ang = d > 0 ? std::acos(std::max(-1.0, std::min(1.0, e1.dot(e2) / d))) * 180.0 / kPi : 0.0;
            m = std::min(m, ang);
            edges += e1.length();
            ++val[t[k]];  // each triangle contributes one to each corner; closed manifold: valence = faces
        }
        sum += m;
        minAll = std::min(minAll, m);
        if (m < 30.0) ++b30;
        if (m < 10.0) ++b10;
    }
    const double nt = double(mesh.triangles.size());
    q.minAngleMean = sum / nt;
    q.minAngleMin = minAll;
    q.below30 = double(b30) / nt;
    q.below10 = double(b10) / nt;
    q.edgeMean = edges / (3.0 * nt);
    size_t used = 0, six = 0;
    for (int v : val)
        if (v > 0) {
            ++used;
            if (v == 6) ++six;
        }
    q.valence6 = used ? double(six) / double(used) : 0.0;
    return q;
}

namespace {

/// Newton pull-back onto {phi = 0} of trilinear phi: p -= phi g / |g|^2, gradient by central differences
/// of the trilinear field with a half-voxel step, each step clamped to half a voxel.
class IsoPuller
{
public:
    explicit IsoPuller(const openvdb::FloatGrid& grid)
        : mGrid(grid), mAcc(grid.getConstAccessor()), mVoxel(grid.voxelSize()[0])
    {
    }
    double voxel() const { return mVoxel; }
    double phi(const Vec3& w) const
    {
        return openvdb::tools::BoxSampler::sample(mAcc, mGrid.worldToIndex(w));
    }
    /// Trilinear phi (the BoxSampler convention: samples at integer index coordinates) and its analytic
    /// gradient inside the cell, from one fetch of the cell's 8 corners; gradient in world units.
    double phiAndGradient(const Vec3& w, Vec3& gradWorld) const
    {
        const Vec3 p = mGrid.worldToIndex(w);
        const openvdb::Coord c(int(std::floor(p[0])), int(std::floor(p[1])), int(std::floor(p[2])));
        const double fx = p[0] - c[0], fy = p[1] - c[1], fz = p[2] - c[2];
        double v[2][2][2];
        for (int i = 0; i < 2; ++i)
            for (int j = 0; j < 2; ++j)
                for (int k = 0; k < 2; ++k) v[i][j][k] = mAcc.getValue(c.offsetBy(i, j, k));
        auto lerp = [](double a, double b, double t) { return a + (b - a) * t; };
        double vx[2];
        // along z first
        double e[2][2];
        for (int i = 0; i < 2; ++i)
            for (int j = 0; j < 2; ++j) e[i][j] = lerp(v[i][j][0], v[i][j][1], fz);
        for (int i = 0; i < 2; ++i) vx[i] = lerp(e[i][0], e[i][1], fy);
        const double value = lerp(vx[0], vx[1], fx);
        const double gx = vx[1] - vx[0];
        const double gy = lerp(e[0][1] - e[0][0], e[1][1] - e[1][0], fx);
        double ez[2][2];
        for (int i = 0; i < 2; ++i)
            for (int j = 0; j < 2; ++j) ez[i][j] = v[i][j][1] - v[i][j][0];
        const double gz = lerp(lerp(ez[0][0], ez[0][1], fy), lerp(ez[1][0], ez[1][1], fy), fx);
        gradWorld = mGrid.transform().baseMap()->applyIJT(Vec3(gx, gy, gz), p);
        return value;
    }
    Vec3 pull(Vec3 p, int steps) const
    {
        for (int s = 0; s < steps; ++s) {
            Vec3 g;
            const double f = phiAndGradient(p, g);
            const double g2 = g.lengthSqr();
            if (g2 <= 0 || !std::isfinite(f)) break;
            Vec3 d = g * (f / g2);
            const double dl = d.length();
            if (dl > 0.5 * mVoxel) d *= 0.5 * mVoxel / dl;
            p -= d;
            if (dl < 1e-6 * mVoxel) break;
        }
        return p;
    }

private:
    const openvdb::FloatGrid& mGrid;
    openvdb::FloatGrid::ConstAccessor mAcc;
    double mVoxel;
};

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

/// Cosine of the smallest angle of triangle (a, b, c) (the largest cosine of its three angles); 1 when
/// degenerate. No acos: the coarsening compares it against a bound's cosine.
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

Vec3 vertex_normal(const MeshEditor& ed, int v)
{
    Vec3 n(0.0);
    for (int t : ed.vertTris[v]) n += ed.normal(t);
    const double l = n.length();
    return l > 0 ? n / l : n;
}


/// True when every sample of triangle (a, b, c) at the barycentric points of refine.h's face samples lies
/// within maxDist (world units) of {phi = 0}, measured to first order (|phi| / |grad phi|: exact for a
/// linear field, and an over-estimate in a gap between two sheets, which is what must be refused).
/// skipEdge (0..2, or -1): the midpoint of edge (k, k+1) is not sampled (an edge the edit did not change).
bool triangle_near_surface(const IsoPuller& puller, const Vec3& a, const Vec3& b, const Vec3& c, double maxDist,
                           int skipEdge = -1)
{
    static const double W[7][3] = {{0.5, 0.5, 0.0}, {0.0, 0.5, 0.5}, {0.5, 0.0, 0.5},
                                   {1.0 / 3, 1.0 / 3, 1.0 / 3}, {4.0 / 6, 1.0 / 6, 1.0 / 6},
                                   {1.0 / 6, 4.0 / 6, 1.0 / 6}, {1.0 / 6, 1.0 / 6, 4.0 / 6}};
    // centroid first: it is the sample most likely to fail
    static const int order[7] = {3, 0, 1, 2, 4, 5, 6};
    for (int i : order) {
        if (i == skipEdge) continue;
        const Vec3 p = W[i][0] * a + W[i][1] * b + W[i][2] * c;
        Vec3 g;
        const double f = std::abs(puller.phiAndGradient(p, g));
        if (!std::isfinite(f) || f > maxDist * g.length()) return false;
    }
    return true;
}

bool triangle_near_surface(const IsoPuller& puller, const MeshEditor& ed, int t, double maxDist)
{
    const Tri& tri = ed.tris[t];
    return triangle_near_surface(puller, ed.points[tri[0]], ed.points[tri[1]], ed.points[tri[2]], maxDist);
}

} // namespace

ImproveStats improve_base_mesh(Mesh& mesh, const openvdb::FloatGrid& phi, const ImproveOptions& opt)
{
    const auto start = std::chrono::steady_clock::now();
    if (opt.rounds < 0 || opt.smoothingIterations < 0 || opt.newtonSteps < 0 || !(opt.targetEdgeVoxels > 0) ||
        !(opt.maxErrorVoxels >= 0) ||
        !(opt.smoothingDamping > 0 && opt.smoothingDamping <= 1))
        throw OptionError("improve_base_mesh: rounds, smoothingIterations, newtonSteps must be >= 0, "
                          "targetEdgeVoxels > 0 and smoothingDamping in (0, 1]");
    if (!phi.transform().isLinear() || !phi.hasUniformVoxels())
        throw InputError("improve_base_mesh: phi needs a linear transform with uniform voxels; "
                         "resample the grid to cubic voxels");
    ImproveStats st;
    {
        const MeshQuality q = mesh_quality(mesh);
        st.minAngleMeanBefore = q.minAngleMean;
        st.below30Before = q.below30;
        st.valence6Before = q.valence6;
    }
    MeshEditor ed(mesh);
    require_closed_manifold(ed, "improve_base_mesh");
    const IsoPuller puller(phi);
    const double vs = puller.voxel();
    const double target = opt.targetEdgeVoxels * vs;
    const double minArea = opt.minAreaVoxels2 * vs * vs;
    const double cosTurn = std::cos(opt.maxNormalChangeDegrees * kPi / 180.0);
    const double cosFlip = std::cos(opt.maxFlipDihedralDegrees * kPi / 180.0);
    const double maxErr = opt.maxErrorVoxels * vs;
    // error guard: every triangle of v's fan stays near {phi = 0} (always true without the guard)
    auto fanNear = [&](int v) {
        if (maxErr <= 0) return true;
        for (int t : ed.vertTris[v])
            if (!triangle_near_surface(puller, ed, t, maxErr)) {
                ++st.rejectedError;
                return false;
            }
        return true;
    };

    auto sortedEdges = [&](bool longestFirst) {
        std::vector<std::tuple<double, int, int>> edges;
        for (size_t t = 0; t < ed.tris.size(); ++t) {
            if (!ed.triAlive[t]) continue;
            const Tri& tri = ed.tris[t];
            for (int k = 0; k < 3; ++k) {
                const int u = tri[k], v = tri[(k + 1) % 3];
                if (u < v) edges.emplace_back(longestFirst ? -edge_len(ed, u, v) : edge_len(ed, u, v), u, v);
            }
        }
        std::sort(edges.begin(), edges.end());
        return edges;
    };

    for (int round = 0; round < opt.rounds; ++round) {
        size_t changed = 0;
        if (opt.remesh && round < opt.rounds - opt.finalRoundsWithoutRemesh) {
            // split long edges (longest first) at the midpoint pulled onto the surface
            for (auto& [negl, u, v] : sortedEdges(true)) {
                if (-negl <= 4.0 / 3.0 * target) break;
                int t0, t1;
                if (!ed.edgeTriangles(u, v, t0, t1)) continue;
                if (edge_len(ed, u, v) <= 4.0 / 3.0 * target) continue;
                ed.begin();
                const Vec3 m = puller.pull(0.5 * (ed.points[u] + ed.points[v]), opt.newtonSteps);
                const int mv = ed.split(u, v, m);
                if (mv >= 0 && ed.checkTouched(minArea, cosTurn) && fanNear(mv)) {
                    ed.commit();
                    ++st.splits;
                    ++changed;
                } else {
                    ed.rollback();
                }
            }
            // collapse short edges (shortest first) when no edge of the result becomes long
            for (auto& [l, u, v] : sortedEdges(false)) {
                if (l >= 0.8 * target) break;
                if (!ed.vertAlive[u] || !ed.vertAlive[v]) continue;
                int t0, t1;
                if (!ed.edgeTriangles(u, v, t0, t1)) continue;
                if (edge_len(ed, u, v) >= 0.8 * target) continue;
                const Vec3 m = puller.pull(0.5 * (ed.points[u] + ed.points[v]), opt.newtonSteps);
                bool longEdge = false;
                for (int w : {u, v})
                    for (int n : ed.neighbours(w))
                        if (n != u && n != v && (ed.points[n] - m).length() > 4.0 / 3.0 * target) longEdge = true;
                if (longEdge) continue;
                ed.begin();
                if (ed.collapse(u, v, m) && ed.checkTouched(minArea, cosTurn) && fanNear(u)) {
                    ed.commit();
                    ++st.collapses;
                    ++changed;
                } else {
                    ed.rollback();
                }
            }
        }
        if (opt.flips) {
            for (auto& [l, u, v] : sortedEdges(false)) {
                (void)l;
                int t0, t1;
                if (!ed.edgeTriangles(u, v, t0, t1)) continue;
                const int c = ed.opposite(t0, u, v), d = ed.opposite(t1, u, v);
                const Vec3 n0 = ed.normal(t0), n1 = ed.normal(t1);
                if (n0.dot(n1) < cosFlip * n0.length() * n1.length()) continue;  // not flat enough
                auto dev = [](int val) { return (val - 6) * (val - 6); };
                const int vu = ed.valence(u), vv = ed.valence(v), vc = ed.valence(c), vd = ed.valence(d);
                const int before = dev(vu) + dev(vv) + dev(vc) + dev(vd);
                const int after = dev(vu - 1) + dev(vv - 1) + dev(vc + 1) + dev(vd + 1);
                const Vec3 &pu = ed.points[u], &pv = ed.points[v], &pc = ed.points[c], &pd = ed.points[d];
                const double angBefore = std::min(tri_min_angle(pu, pv, pc), tri_min_angle(pv, pu, pd));
                const double angAfter = std::min(tri_min_angle(pu, pd, pc), tri_min_angle(pd, pv, pc));
                // valence first (without a bad angle loss), else a clear min-angle gain at equal valence
                const bool want = (after < before && angAfter >= std::min(angBefore, 25.0) - 1e-9) ||
                                  (after == before && angAfter > angBefore + 5.0);
                if (!want) continue;
                ed.begin();
                if (ed.flip(u, v) && ed.checkTouched(minArea, cosTurn) &&
                    (maxErr <= 0 || (triangle_near_surface(puller, ed, t0, maxErr) &&
                                     triangle_near_surface(puller, ed, t1, maxErr)))) {
                    ed.commit();
                    ++st.flips;
                    ++changed;
                } else {
                    ed.rollback();
                }
            }
        }
        // tangential smoothing (area-weighted centroid of the incident triangles' centroids, tangential
        // part only), Jacobi-style into a buffer, then pull back onto the iso-surface; moves that fold or
        // degenerate a triangle are undone vertex by vertex in index order (deterministic).
        std::vector<Vec3> scratchNormals;
        for (int it = 0; it < opt.smoothingIterations; ++it) {
            const size_t nv = ed.points.size();
            std::vector<Vec3> next(ed.points);
            for (size_t v = 0; v < nv; ++v) {
                if (!ed.vertAlive[v] || ed.vertTris[v].empty()) continue;
                Vec3 c(0.0);
                double w = 0.0;
                for (int t : ed.vertTris[v]) {
                    const Tri& tri = ed.tris[t];
                    const double a = 0.5 * ed.normal(t).length();
                    c += a * (ed.points[tri[0]] + ed.points[tri[1]] + ed.points[tri[2]]) / 3.0;
                    w += a;
                }
                if (w <= 0) continue;
                Vec3 d = c / w - ed.points[v];
                const Vec3 n = vertex_normal(ed, int(v));
                d -= n * d.dot(n);
                next[v] = puller.pull(ed.points[v] + opt.smoothingDamping * d, opt.newtonSteps);
            }
            for (size_t v = 0; v < nv; ++v) {
                if (!ed.vertAlive[v] || ed.vertTris[v].empty()) continue;
                // a move changes no connectivity: check only v's triangles (area, normal turn, no fold
                // against their neighbours across v's edges)
                const Vec3 old = ed.points[v];
                std::vector<Vec3>& oldN = scratchNormals;
                oldN.clear();
                for (int t : ed.vertTris[v]) oldN.push_back(ed.normal(t));
                ed.points[v] = next[v];
                bool ok = true;
                for (size_t i = 0; i < ed.vertTris[v].size() && ok; ++i) {
                    const int t = ed.vertTris[v][i];
                    const Vec3 n = ed.normal(t);
                    const double nl = n.length(), ol = oldN[i].length();
                    if (0.5 * nl < minArea || n.dot(oldN[i]) < cosTurn * nl * ol) ok = false;
                    const Tri& tri = ed.tris[t];
                    for (int k = 0; k < 3 && ok; ++k) {
                        int t0, t1;
                        if (!ed.edgeTriangles(tri[k], tri[(k + 1) % 3], t0, t1)) { ok = false; break; }
                        const Vec3 m = ed.normal(t1);
                        if (n.dot(m) < -0.9 * nl * m.length()) ok = false;
                    }
                }
                if (ok && !fanNear(int(v))) ok = false;
                if (!ok) {
                    ed.points[v] = old;
                    ++st.rejectedMoves;
                }
            }
        }
        if (changed == 0 && opt.smoothingIterations == 0) break;
    }
    mesh = ed.toMesh();
    {
        const MeshQuality q = mesh_quality(mesh);
        st.minAngleMeanAfter = q.minAngleMean;
        st.below30After = q.below30;
        st.valence6After = q.valence6;
    }
    st.seconds = seconds_since(start);
    return st;
}

CoarsenStats coarsen_base_mesh(Mesh& mesh, const openvdb::FloatGrid& phi, const CoarsenOptions& opt)
{
    const auto start = std::chrono::steady_clock::now();
    if (!(opt.targetEdgeVoxels > 0) || !(opt.maxEdgeVoxels >= opt.targetEdgeVoxels) || !(opt.maxErrorVoxels > 0) ||
        !(opt.maxNormalChangeDegrees > 0 && opt.maxNormalChangeDegrees <= 180) ||
        !(opt.maxGradientAngleDegrees > 0 && opt.maxGradientAngleDegrees <= 180) ||
        !(opt.minAngleDegrees >= 0 && opt.minAngleDegrees <= 60) || opt.maxValence < 4 || opt.passes < 1 ||
        opt.newtonSteps < 0 || !(opt.minAreaVoxels2 > 0))
        throw OptionError("coarsen_base_mesh: need targetEdgeVoxels > 0, maxEdgeVoxels >= targetEdgeVoxels, "
                          "maxErrorVoxels > 0, maxNormalChangeDegrees and maxGradientAngleDegrees in (0, 180], "
                          "minAngleDegrees in [0, 60], "
                          "maxValence >= 4, passes >= 1, newtonSteps >= 0, minAreaVoxels2 > 0");
    if (!phi.transform().isLinear() || !phi.hasUniformVoxels())
        throw InputError("coarsen_base_mesh: phi needs a linear transform with uniform voxels; "
                         "resample the grid to cubic voxels");
    CoarsenStats st;
    st.trianglesBefore = mesh.triangleCount();
    MeshEditor ed(mesh);
    require_closed_manifold(ed, "coarsen_base_mesh");
    const IsoPuller puller(phi);
    const double vs = puller.voxel();
    const double target = opt.targetEdgeVoxels * vs;
    const double maxEdge2 = opt.maxEdgeVoxels * vs * opt.maxEdgeVoxels * vs;
    const double maxErr = opt.maxErrorVoxels * vs;
    const double minArea2 = 4.0 * opt.minAreaVoxels2 * vs * vs * opt.minAreaVoxels2 * vs * vs; // |n|^2 bound
    const double cosTurn = std::cos(opt.maxNormalChangeDegrees * kPi / 180.0);
    const double cosMinAngle = std::cos(opt.minAngleDegrees * kPi / 180.0);
    const double cosGrad = std::cos(opt.maxGradientAngleDegrees * kPi / 180.0);

    // version[v] changes whenever v's fan changes: queue entries of an older version are stale.
    std::vector<unsigned> version(ed.points.size(), 0);
    using Entry = std::tuple<double, int, int, unsigned, unsigned>;
    std::priority_queue<Entry, std::vector<Entry>, std::greater<Entry>> pq;
    auto push = [&](int u, int v) {
        if (u > v) std::swap(u, v);
        const double l = edge_len(ed, u, v);
        if (l < target) pq.emplace(l, u, v, version[u], version[v]);
    };

    std::vector<int> nu, nv;
    struct NewTri { int t; Vec3 n; };
    std::vector<NewTri> newTris;
    // Check the collapse of edge (u, v) to p; all checks before any edit.
    auto feasible = [&](int u, int v, int t0, int t1, const Vec3& p) -> int {
        // 0 ok, 1 link/valence, 2 turn/fold, 3 error, 4 angle, 5 long edge
        const int c = ed.opposite(t0, u, v), d = ed.opposite(t1, u, v);
        if (c == d || ed.valence(c) <= 3 || ed.valence(d) <= 3) return 1;
        const int merged = ed.valence(u) + ed.valence(v) - 4;
        if (merged < 3 || merged > opt.maxValence) return 1;
        nu = ed.neighbours(u);
        nv = ed.neighbours(v);
        int common = 0;
        for (size_t i = 0, j = 0; i < nu.size() && j < nv.size();) {
            if (nu[i] < nv[j]) ++i;
            else if (nv[j] < nu[i]) ++j;
            else { ++common; ++i; ++j; }
        }
        if (common != 2) return 1; // link condition: only c and d are common neighbours
        // the triangles that change: those of u and v except t0, t1
        newTris.clear();
        double worstOldCos = -1.0; // cosine of the worst (smallest) angle among the replaced triangles
        for (int w : {u, v})
            for (int t : ed.vertTris[w]) {
                const Tri& tri = ed.tris[t];
                worstOldCos = std::max(worstOldCos, tri_min_angle_cos(ed.points[tri[0]], ed.points[tri[1]], ed.points[tri[2]]));
                if (t != t0 && t != t1) newTris.push_back({t, ed.normal(t)});
            }
        const double minAngleCos = std::max(cosMinAngle, worstOldCos);
        for (const NewTri& nt : newTris) {
            const Tri& tri = ed.tris[nt.t];
            Vec3 q[3];
            int k0 = -1;
            for (int k = 0; k < 3; ++k) {
                const bool moved = tri[k] == u || tri[k] == v;
                q[k] = moved ? p : ed.points[tri[k]];
                if (moved) k0 = k;
            }
            const Vec3 n = (q[1] - q[0]).cross(q[2] - q[0]);
            const double n2 = n.lengthSqr(), o2 = nt.n.lengthSqr();
            if (n2 < minArea2) return 2;
            const double dot = n.dot(nt.n);
            if (dot <= 0 || dot * dot < cosTurn * cosTurn * n2 * o2) return 2;
            if ((q[(k0 + 1) % 3] - p).lengthSqr() > maxEdge2 || (q[(k0 + 2) % 3] - p).lengthSqr() > maxEdge2) return 5;
            if (tri_min_angle_cos(q[0], q[1], q[2]) > minAngleCos) return 4;
            // no fold against the unchanged neighbour across the outer edge (k0+1, k0+2)
            const int a = tri[(k0 + 1) % 3], b = tri[(k0 + 2) % 3];
            int s0, s1;
            if (!ed.edgeTriangles(a, b, s0, s1)) return 1;
            const int other = s0 == nt.t ? s1 : s0;
            const Tri& ot = ed.tris[other];
            const bool otherChanges = ot[0] == u || ot[1] == u || ot[2] == u || ot[0] == v || ot[1] == v || ot[2] == v;
            if (!otherChanges) {
                const Vec3 m = ed.normal(other);
                const double oldDot = nt.n.dot(m) / std::sqrt(o2 * m.lengthSqr());
                if (n.dot(m) / std::sqrt(n2 * m.lengthSqr()) < std::min(oldDot, 0.0)) return 2;
            }
        }
        // Error: the centroid and the (4,1,1)/6 point at the new vertex of every new triangle, and the
        // midpoint of every spoke (each spoke is shared by two of them); the ring's own edges did not change.
        auto near = [&](const Vec3& q) {
            Vec3 g;
            const double f = std::abs(puller.phiAndGradient(q, g));
            return std::isfinite(f) && f <= maxErr * g.length();
        };
        // the centroid's sample also checks the orientation: the triangle's normal within
        // maxGradientAngleDegrees of grad phi there (the surface's own normal), so nothing folds over
        auto nearAndFacing = [&](const Vec3& q, const Vec3& n) {
            Vec3 g;
            const double f = std::abs(puller.phiAndGradient(q, g));
            const double gl = g.length();
            return std::isfinite(f) && f <= maxErr * gl && n.dot(g) >= cosGrad * gl * n.length();
        };
        for (const NewTri& nt : newTris) {
            const Tri& tri = ed.tris[nt.t];
            int k0 = 0;
            for (int k = 0; k < 3; ++k)
                if (tri[k] == u || tri[k] == v) k0 = k;
            const Vec3& a = ed.points[tri[(k0 + 1) % 3]];
            const Vec3& b = ed.points[tri[(k0 + 2) % 3]];
            const Vec3 n = (a - p).cross(b - p);
            if (!nearAndFacing((p + a + b) / 3.0, n) || !near(0.5 * (p + a)) || !near((4.0 * p + a + b) / 6.0))
                return 3;
        }
        return 0;
    };

    // dirty[v]: v's fan changed since its edges were last queued. A later pass re-queues only edges with
    // a dirty end (the others were tried on the same fans and would be refused again).
    std::vector<char> dirty(ed.points.size(), 1), queued;
    for (int pass = 0; pass < opt.passes; ++pass) {
        const size_t before = st.collapses;
        queued.swap(dirty);
        dirty.assign(ed.points.size(), 0);
        for (size_t t = 0; t < ed.tris.size(); ++t) {
            if (!ed.triAlive[t]) continue;
            const Tri& tri = ed.tris[t];
            for (int k = 0; k < 3; ++k)
                if (tri[k] < tri[(k + 1) % 3] && (queued[tri[k]] || queued[tri[(k + 1) % 3]]))
                    push(tri[k], tri[(k + 1) % 3]);
        }
        while (!pq.empty()) {
            const auto [l, u, v, vu, vv] = pq.top();
            pq.pop();
            (void)l;
            if (!ed.vertAlive[u] || !ed.vertAlive[v] || version[u] != vu || version[v] != vv) continue;
            int t0, t1;
            if (!ed.edgeTriangles(u, v, t0, t1)) continue;
            // Candidate positions: the endpoints (half-edge collapses keep the input's vertices, which lie
            // on its surface) or the midpoint pulled onto {phi = 0}; the first that passes every check.
            Vec3 p;
            int why = 1;
            const int ncand = opt.keepInputVertices ? 2 : 1;
            for (int ci = 0; ci < ncand; ++ci) {
                const Vec3 cand = !opt.keepInputVertices
                                      ? puller.pull(0.5 * (ed.points[u] + ed.points[v]), opt.newtonSteps)
                                      : ed.points[ci == 0 ? u : v];
                why = feasible(u, v, t0, t1, cand);
                if (why == 0) { p = cand; break; }
                if (why == 1) break; // combinatorial: the same for every position
            }
            if (why != 0) {
                if (why == 1) ++st.rejectedLink;
                else if (why == 3) ++st.rejectedError;
                else ++st.rejectedShape;
                if (why == 2) ++st.rejectedTurn;
                if (why == 4) ++st.rejectedAngle;
                if (why == 5) ++st.rejectedLong;
                continue;
            }
            for (int t : ed.vertTris[u])
                for (int k = 0; k < 3; ++k) dirty[ed.tris[t][k]] = 1;
            for (int t : ed.vertTris[v])
                for (int k = 0; k < 3; ++k) dirty[ed.tris[t][k]] = 1;
            ed.collapse(u, v, p);
            ++st.collapses;
            ++version[u]; // u moved: its queued edges are stale (other lengths did not change)
            for (int w : ed.neighbours(u)) push(u, w);
        }
        if (st.collapses == before) break;
    }
    mesh = ed.toMesh();
    st.trianglesAfter = mesh.triangleCount();
    st.seconds = seconds_since(start);
    return st;
}

} // namespace vdb_isofit
