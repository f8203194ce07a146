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

Vec3 vertex_normal(const MeshEditor& ed, int v)
{
    Vec3 n(0.0);
    for (int t : ed.vertTris[v]) n += ed.normal(t);
    const double l = n.length();
    return l > 0 ? n / l : n;
}

} // namespace

ImproveStats improve_base_mesh(Mesh& mesh, const openvdb::FloatGrid& phi, const ImproveOptions& opt)
{
    const auto start = std::chrono::steady_clock::now();
    if (opt.rounds < 0 || opt.smoothingIterations < 0 || opt.newtonSteps < 0 || !(opt.targetEdgeVoxels > 0) ||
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
                if (ed.split(u, v, m) >= 0 && ed.checkTouched(minArea, cosTurn)) {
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
                if (ed.collapse(u, v, m) && ed.checkTouched(minArea, cosTurn)) {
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
                if (ed.flip(u, v) && ed.checkTouched(minArea, cosTurn)) {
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

} // namespace vdb_isofit
