/// @file base_map.cpp
/// Edge-collapse simplification with a closest-point map of the fine vertices over the base triangles
/// (base_map.h). Flat arrays and per-vertex triangle lists: the edit is local, the checks are done before it
/// (nothing is rolled back), so a collapse costs its fan plus the fine vertices assigned to it.

#include "vdb_isofit/base_map.h"

#include "vdb_isofit/errors.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <queue>
#include <tuple>

namespace vdb_isofit {

Vec3 closest_point_on_triangle(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c,
                               std::array<double, 3>* bary)
{
    auto out = [&](double u, double v, double w) {
        if (bary) *bary = {u, v, w};
        return a * u + b * v + c * w;
    };
    const Vec3 ab = b - a, ac = c - a, ap = p - a;
    const double d1 = ab.dot(ap), d2 = ac.dot(ap);
    if (d1 <= 0 && d2 <= 0) return out(1, 0, 0);
    const Vec3 bp = p - b;
    const double d3 = ab.dot(bp), d4 = ac.dot(bp);
    if (d3 >= 0 && d4 <= d3) return out(0, 1, 0);
    const double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) {
        const double v = d1 / (d1 - d3);
        return out(1 - v, v, 0);
    }
    const Vec3 cp = p - c;
    const double d5 = ab.dot(cp), d6 = ac.dot(cp);
    if (d6 >= 0 && d5 <= d6) return out(0, 0, 1);
    const double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) {
        const double w = d2 / (d2 - d6);
        return out(1 - w, 0, w);
    }
    const double va = d3 * d6 - d5 * d4;
    if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
        const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return out(0, 1 - w, w);
    }
    const double den = va + vb + vc;
    if (!(std::abs(den) > 0)) return out(1, 0, 0); // degenerate triangle: its first corner
    const double v = vb / den, w = vc / den;
    return out(1 - v - w, v, w);
}

Vec3 closest_on_patches(const BaseMap& map, const int* baseTriangles, int count, const Vec3& p, int* fineTriangle)
{
    double best = std::numeric_limits<double>::infinity();
    Vec3 bestQ = p;
    int bestT = -1;
    for (int i = 0; i < count; ++i) {
        const int T = baseTriangles[i];
        for (int k = map.patchOffset[T]; k < map.patchOffset[T + 1]; ++k) {
            const int f = map.patchTris[k];
            const Tri& t = map.fine.triangles[f];
            const Vec3 q = closest_point_on_triangle(p, map.fine.points[t[0]], map.fine.points[t[1]],
                                                     map.fine.points[t[2]]);
            const double d = (q - p).lengthSqr();
            if (d < best || (d == best && f < bestT)) {
                best = d;
                bestQ = q;
                bestT = f;
            }
        }
    }
    if (fineTriangle) *fineTriangle = bestT;
    return bestQ;
}

namespace {

double min_angle_cos_max(const Vec3& a, const Vec3& b, const Vec3& c)
{
    // the largest cosine of the three angles = cosine of the smallest angle
    auto cosAt = [](const Vec3& o, const Vec3& p, const Vec3& q) {
        const Vec3 u = p - o, v = q - o;
        const double l = u.length() * v.length();
        return l > 0 ? u.dot(v) / l : 1.0;
    };
    return std::max({cosAt(a, b, c), cosAt(b, c, a), cosAt(c, a, b)});
}

class Simplifier
{
public:
    Simplifier(const Mesh& fine, const BaseMapOptions& o, BaseMapStats& st)
        : P0(fine.points), P(fine.points), T(fine.triangles), fineTris(fine.triangles), opt(o), stats(st)
    {
        const size_t nv = P.size(), nt = T.size();
        triAlive.assign(nt, 1);
        vertAlive.assign(nv, 0);
        vt.assign(nv, {});
        for (size_t t = 0; t < nt; ++t)
            for (int c : T[t]) {
                vt[c].push_back(int(t));
                vertAlive[c] = 1;
            }
        fineVT = vt;
        faceVerts.assign(nt, {});
        fineFace.assign(nv, -1);
        fineN.assign(nv, Vec3(0.0));
        for (size_t t = 0; t < nt; ++t) {
            const Vec3 n = normal(int(t));
            for (int c : T[t]) fineN[c] += n;
        }
        for (Vec3& n : fineN) {
            const double l = n.length();
            if (l > 0) n /= l;
        }
        aliveTris = nt;
        fineC.resize(nt);
        fineR.resize(nt);
        for (size_t t = 0; t < nt; ++t) {
            const Tri& c = T[t];
            fineC[t] = (P[c[0]] + P[c[1]] + P[c[2]]) / 3.0;
            fineR[t] = std::sqrt(std::max({(P[c[0]] - fineC[t]).lengthSqr(), (P[c[1]] - fineC[t]).lengthSqr(),
                                           (P[c[2]] - fineC[t]).lengthSqr()}));
        }
        const double h = o.voxelSize;
        maxEdge2 = (o.maxEdgeVoxels * h) * (o.maxEdgeVoxels * h);
        maxErr2 = (o.maxErrorVoxels * h) * (o.maxErrorVoxels * h);
        cosNormal = std::cos(o.maxNormalDeviationDegrees * M_PI / 180.0);
        cosTurn = std::cos(o.maxTurnDegrees * M_PI / 180.0);
        cosMinAngle = std::cos(o.minAngleDegrees * M_PI / 180.0);
        minArea2 = std::pow(1e-6 * h * h, 2);
    }

    Vec3 normal(int t) const
    {
        const Tri& c = T[t];
        return (P[c[1]] - P[c[0]]).cross(P[c[2]] - P[c[0]]);
    }

    void neighbours(int v, std::vector<int>& out) const
    {
        out.clear();
        for (int t : vt[v])
            for (int c : T[t])
                if (c != v) out.push_back(c);
        std::sort(out.begin(), out.end());
        out.erase(std::unique(out.begin(), out.end()), out.end());
    }

    bool hasEdge(int u, int v) const
    {
        for (int t : vt[u])
            for (int c : T[t])
                if (c == v) return true;
        return false;
    }

    /// A point of the fine surface near x (a point on edge (u, v)): the nearest on the fine triangles around
    /// the fine vertex nearest to x among u, v and those over the edge's two triangles.
    Vec3 fineNear(int u, int v, const Vec3& x)
    {
        cand.clear();
        cand.push_back(u);
        cand.push_back(v);
        for (int t : vt[u]) {
            const Tri& c = T[t];
            if (c[0] == v || c[1] == v || c[2] == v) cand.insert(cand.end(), faceVerts[t].begin(), faceVerts[t].end());
        }
        // the fine vertex nearest to x, then the nearest point on the fine triangles of its 2-ring (the fine
        // mesh is a marching-cubes mesh, near x on the scale of a voxel)
        int nearest = cand[0];
        double bestV = std::numeric_limits<double>::infinity();
        for (int f : cand) {
            const double d = (P0[f] - x).lengthSqr();
            if (d < bestV || (d == bestV && f < nearest)) { bestV = d; nearest = f; }
        }
        double best = std::numeric_limits<double>::infinity();
        Vec3 q = x;
        for (int ft0 : fineVT[nearest])
            for (int f : fineTris[ft0])
                for (int ft : fineVT[f]) {
                    const double lower = (x - fineC[ft]).length() - fineR[ft]; // bounding sphere: skip far ones
                    if (lower > 0 && lower * lower >= best) continue;
                    const Tri& ct = fineTris[ft];
                    const Vec3 y = closest_point_on_triangle(x, P0[ct[0]], P0[ct[1]], P0[ct[2]]);
                    const double dd = (y - x).lengthSqr();
                    if (dd < best) { best = dd; q = y; }
                }
        return q;
    }

    /// Try the collapse of edge (u, v) into v (u removed), v moved to *x when x is given (a full-edge
    /// collapse), else kept where it is (a half-edge collapse). All checks before the edit.
    bool collapse(int u, int v, const Vec3* x = nullptr)
    {
        // the two triangles of the edge and their opposite vertices
        int shared = 0;
        for (int t : vt[u])
            for (int c : T[t])
                if (c == v) ++shared;
        if (shared != 2) {
            ++stats.rejectedLink;
            return false;
        }
        neighbours(u, nu);
        neighbours(v, nv);
        common.clear();
        std::set_intersection(nu.begin(), nu.end(), nv.begin(), nv.end(), std::back_inserter(common));
        // link condition: the endpoints share exactly the two opposite vertices
        if (common.size() != 2 || vt[common[0]].size() <= 3 || vt[common[1]].size() <= 3) {
            ++stats.rejectedLink;
            return false;
        }
        const int newValence = int(nu.size() + nv.size()) - 4;
        if (newValence > opt.maxValence || newValence < 3) {
            ++stats.rejectedLink;
            return false;
        }
        const Vec3 pv = x ? *x : P[v];
        // the triangles that keep living, u replaced by v, with v at pv
        mod.clear();
        modTri.clear();
        modN.clear();
        for (int w : {u, v}) {
            if (w == v && !x) break; // v's own triangles do not change in a half-edge collapse
            for (int t : vt[w]) {
                const Tri& c = T[t];
                const bool hasU = c[0] == u || c[1] == u || c[2] == u, hasV = c[0] == v || c[1] == v || c[2] == v;
                if (hasU && hasV) continue;
                if (w == v && hasU) continue;
                Tri n = c;
                for (int& y : n)
                    if (y == u) y = v;
                auto pos = [&](int y) -> const Vec3& { return y == v ? pv : P[y]; };
                const Vec3 nn = (pos(n[1]) - pos(n[0])).cross(pos(n[2]) - pos(n[0]));
                const Vec3 no = normal(t);
                const double ln = nn.length(), lo = no.length();
                bool ok = ln * ln > minArea2 && nn.dot(no) > cosTurn * ln * lo;
                if (ok) {
                    const double cNew = min_angle_cos_max(pos(n[0]), pos(n[1]), pos(n[2]));
                    const double cOld = min_angle_cos_max(P[c[0]], P[c[1]], P[c[2]]);
                    ok = cNew <= std::max(cosMinAngle, cOld) + 1e-12;
                }
                if (ok)
                    for (int i = 0; i < 3; ++i)
                        if (n[i] == v)
                            ok = ok && (pos(n[(i + 1) % 3]) - pv).lengthSqr() <= maxEdge2 &&
                                 (pos(n[(i + 2) % 3]) - pv).lengthSqr() <= maxEdge2;
                if (!ok) {
                    ++stats.rejectedShape;
                    return false;
                }
                mod.push_back(t);
                modTri.push_back(n);
                modN.push_back(ln > 0 ? nn / ln : nn);
            }
        }
        // the map: u (and v when it moves) and every fine vertex over the changed fans go to the nearest new
        // triangle that faces their way
        // (a base vertex's own fine vertex is in no list until its base vertex moves or goes: fineFace < 0)
        cand.clear();
        if (fineFace[u] < 0) cand.push_back(u);
        if (x && fineFace[v] < 0) cand.push_back(v);
        for (int w : {u, v}) {
            if (w == v && !x) break;
            for (int t : vt[w]) cand.insert(cand.end(), faceVerts[t].begin(), faceVerts[t].end());
        }
        assign.resize(cand.size());
        // bounding spheres of the new triangles: most are too far from a fine vertex to be its nearest, and
        // the sphere test skips their closest-point computation
        modC.resize(mod.size());
        modR.resize(mod.size());
        for (size_t k = 0; k < mod.size(); ++k) {
            const Tri& n = modTri[k];
            const Vec3& a = n[0] == v ? pv : P[n[0]];
            const Vec3& b = n[1] == v ? pv : P[n[1]];
            const Vec3& c = n[2] == v ? pv : P[n[2]];
            modC[k] = (a + b + c) / 3.0;
            modR[k] = std::sqrt(std::max({(a - modC[k]).lengthSqr(), (b - modC[k]).lengthSqr(), (c - modC[k]).lengthSqr()}));
        }
        double farthest = 0.0;
        for (size_t i = 0; i < cand.size(); ++i) {
            const int y = cand[i];
            double best = std::numeric_limits<double>::infinity();
            int bestK = -1;
            // the new form of the vertex's old triangle first: it is usually the nearest, and then the sphere
            // test skips most of the others (ties go to the lowest k, as in a plain scan)
            int first = -1;
            for (size_t k = 0; k < mod.size() && first < 0; ++k)
                if (mod[k] == fineFace[y]) first = int(k);
            for (int j = first < 0 ? 0 : -1; j < int(mod.size()); ++j) {
                const int k = j < 0 ? first : j;
                if (j >= 0 && k == first) continue;
                if (fineN[y].dot(modN[k]) < cosNormal) continue;
                const double lower = (P0[y] - modC[k]).length() - modR[k];
                if (lower > 0 && lower * lower > std::min(best, maxErr2 * (1 + 1e-9))) continue;
                const Tri& n = modTri[k];
                const Vec3& a = n[0] == v ? pv : P[n[0]];
                const Vec3& b = n[1] == v ? pv : P[n[1]];
                const Vec3& c = n[2] == v ? pv : P[n[2]];
                const double d = (closest_point_on_triangle(P0[y], a, b, c) - P0[y]).lengthSqr();
                if (d < best || (d == best && k < bestK)) {
                    best = d;
                    bestK = k;
                }
            }
            if (bestK < 0 || best > maxErr2) {
                ++stats.rejectedMap;
                return false;
            }
            assign[i] = mod[bestK];
            farthest = std::max(farthest, best);
        }
        maxAssigned2 = std::max(maxAssigned2, farthest);
        // apply
        for (int w : {u, v}) {
            if (w == v && !x) break;
            for (int t : vt[w]) faceVerts[t].clear();
        }
        for (int t : vt[u]) {
            const Tri& c = T[t];
            if (c[0] == v || c[1] == v || c[2] == v) {
                triAlive[t] = 0;
                --aliveTris;
                for (int y : c)
                    if (y != u) vt[y].erase(std::find(vt[y].begin(), vt[y].end(), t));
            }
        }
        for (size_t k = 0; k < mod.size(); ++k) {
            if (T[mod[k]] == modTri[k]) continue; // one of v's own triangles: already in vt[v]
            T[mod[k]] = modTri[k];
            vt[v].push_back(mod[k]);
        }
        vt[u].clear();
        vertAlive[u] = 0;
        P[v] = pv;
        for (size_t i = 0; i < cand.size(); ++i) {
            faceVerts[assign[i]].push_back(cand[i]);
            fineFace[cand[i]] = assign[i];
        }
        ++stats.collapses;
        return true;
    }

    /// Flip edge (u, v) when it lowers the valence deviation, keeps shapes and the map (base_map.h).
    bool flip(int u, int v)
    {
        int t0 = -1, t1 = -1, a = -1, b = -1;
        for (int t : vt[u]) {
            const Tri& c = T[t];
            for (int i = 0; i < 3; ++i) {
                if (c[i] == u && c[(i + 1) % 3] == v) { t0 = t; a = c[(i + 2) % 3]; }
                if (c[i] == v && c[(i + 1) % 3] == u) { t1 = t; b = c[(i + 2) % 3]; }
            }
        }
        if (t0 < 0 || t1 < 0 || a == b || vt[u].size() <= 3 || vt[v].size() <= 3 || hasEdge(a, b)) return false;
        auto dev = [](int x) { return (x - 6) * (x - 6); };
        const int vu = int(vt[u].size()), vv = int(vt[v].size()), va = int(vt[a].size()), vb = int(vt[b].size());
        const int before = dev(vu) + dev(vv) + dev(va) + dev(vb);
        const int after = dev(vu - 1) + dev(vv - 1) + dev(va + 1) + dev(vb + 1);
        if (after >= before) return false;
        const Tri n0{u, b, a}, n1{v, a, b};
        const Vec3 o0 = normal(t0), o1 = normal(t1);
        const Vec3 m0 = (P[n0[1]] - P[n0[0]]).cross(P[n0[2]] - P[n0[0]]);
        const Vec3 m1 = (P[n1[1]] - P[n1[0]]).cross(P[n1[2]] - P[n1[0]]);
        const double lm0 = m0.length(), lm1 = m1.length();
        if (!(lm0 * lm0 > minArea2 && lm1 * lm1 > minArea2)) return false;
        // nearly flat edges only, and the new pair must agree with the old pair
        const double cosFlat = std::cos(30.0 * M_PI / 180.0);
        if (o0.dot(o1) < cosFlat * o0.length() * o1.length() || m0.dot(m1) < cosFlat * lm0 * lm1) return false;
        const double cOld = std::max(min_angle_cos_max(P[u], P[v], P[a]), min_angle_cos_max(P[v], P[u], P[b]));
        const double cNew = std::max(min_angle_cos_max(P[u], P[b], P[a]), min_angle_cos_max(P[v], P[a], P[b]));
        if (cNew > std::max(cOld, std::cos(20.0 * M_PI / 180.0))) return false;
        const Vec3 mn[2] = {m0 / lm0, m1 / lm1};
        const Tri* nt[2] = {&n0, &n1};
        double farthest = 0.0;
        cand.clear();
        cand.insert(cand.end(), faceVerts[t0].begin(), faceVerts[t0].end());
        cand.insert(cand.end(), faceVerts[t1].begin(), faceVerts[t1].end());
        assign.resize(cand.size());
        for (size_t i = 0; i < cand.size(); ++i) {
            const int x = cand[i];
            double best = std::numeric_limits<double>::infinity();
            int bestK = -1;
            for (int k = 0; k < 2; ++k) {
                if (fineN[x].dot(mn[k]) < cosNormal) continue;
                const Tri& n = *nt[k];
                const double d = (closest_point_on_triangle(P0[x], P[n[0]], P[n[1]], P[n[2]]) - P0[x]).lengthSqr();
                if (d < best) { best = d; bestK = k; }
            }
            if (bestK < 0 || best > maxErr2) return false;
            assign[i] = bestK == 0 ? t0 : t1;
            farthest = std::max(farthest, best);
        }
        maxAssigned2 = std::max(maxAssigned2, farthest);
        faceVerts[t0].clear();
        faceVerts[t1].clear();
        T[t0] = n0;
        T[t1] = n1;
        vt[u].erase(std::find(vt[u].begin(), vt[u].end(), t1));
        vt[v].erase(std::find(vt[v].begin(), vt[v].end(), t0));
        vt[a].push_back(t1);
        vt[b].push_back(t0);
        for (size_t i = 0; i < cand.size(); ++i) {
            faceVerts[assign[i]].push_back(cand[i]);
            fineFace[cand[i]] = assign[i];
        }
        ++stats.flips;
        return true;
    }

    /// Move base vertex v towards the centroid of its neighbours, tangentially, onto the nearest point of
    /// the fine surface under its fan; kept only when the fan's worst angle improves, no triangle turns
    /// beyond the bound and every fine vertex over the fan still finds a base triangle facing its way.
    bool smooth(int v, double damping)
    {
        neighbours(v, nv);
        Vec3 c(0.0), n(0.0);
        for (int w : nv) c += P[w];
        c /= double(nv.size());
        for (int t : vt[v]) n += normal(t);
        const double ln = n.length();
        if (!(ln > 0)) return false;
        n /= ln;
        Vec3 d = c - P[v];
        d -= n * n.dot(d);
        const Vec3 x = P[v] + d * damping;
        // the fine surface under the fan: fine triangles of v and of the fine vertices over its triangles
        cand.clear();
        if (fineFace[v] < 0) cand.push_back(v); // else it is in a list already (moved before)
        for (int t : vt[v]) cand.insert(cand.end(), faceVerts[t].begin(), faceVerts[t].end());
        double best = std::numeric_limits<double>::infinity();
        Vec3 q = x;
        for (int f : cand)
            for (int ft : fineVT[f]) {
                const Tri& ct = fineTris[ft];
                const Vec3 y = closest_point_on_triangle(x, P0[ct[0]], P0[ct[1]], P0[ct[2]]);
                const double dd = (y - x).lengthSqr();
                if (dd < best) { best = dd; q = y; }
            }
        double oldWorst = -1.0, newWorst = -1.0; // largest cosine = smallest angle
        modN.clear();
        for (int t : vt[v]) {
            const Tri& ct = T[t];
            Vec3 a[3];
            for (int i = 0; i < 3; ++i) a[i] = ct[i] == v ? q : P[ct[i]];
            const Vec3 nn = (a[1] - a[0]).cross(a[2] - a[0]);
            const Vec3 no = normal(t);
            const double l1 = nn.length(), l0 = no.length();
            if (!(l1 * l1 > minArea2) || nn.dot(no) < cosTurn * l1 * l0) return false;
            oldWorst = std::max(oldWorst, min_angle_cos_max(P[ct[0]], P[ct[1]], P[ct[2]]));
            newWorst = std::max(newWorst, min_angle_cos_max(a[0], a[1], a[2]));
            modN.push_back(nn / l1);
        }
        if (newWorst >= oldWorst) return false;
        assign.resize(cand.size());
        double farthest = 0.0;
        for (size_t i = 0; i < cand.size(); ++i) {
            const int f = cand[i];
            double bd = std::numeric_limits<double>::infinity();
            int bk = -1;
            for (size_t k = 0; k < vt[v].size(); ++k) {
                if (fineN[f].dot(modN[k]) < cosNormal) continue;
                const Tri& ct = T[vt[v][k]];
                Vec3 a[3];
                for (int j = 0; j < 3; ++j) a[j] = ct[j] == v ? q : P[ct[j]];
                const double dd = (closest_point_on_triangle(P0[f], a[0], a[1], a[2]) - P0[f]).lengthSqr();
                if (dd < bd) { bd = dd; bk = int(k); }
            }
            if (bk < 0 || bd > maxErr2) return false;
            assign[i] = vt[v][bk];
            farthest = std::max(farthest, bd);
        }
        maxAssigned2 = std::max(maxAssigned2, farthest);
        for (int t : vt[v]) faceVerts[t].clear();
        P[v] = q;
        for (size_t i = 0; i < cand.size(); ++i) {
            faceVerts[assign[i]].push_back(cand[i]);
            fineFace[cand[i]] = assign[i];
        }
        ++stats.smoothed;
        return true;
    }

    void run(size_t target)
    {
        using Entry = std::tuple<double, int, int>;
        for (int pass = 0; pass < opt.passes && aliveTris > target; ++pass) {
            const size_t before = stats.collapses;
            std::priority_queue<Entry, std::vector<Entry>, std::greater<Entry>> q;
            for (size_t t = 0; t < T.size(); ++t) {
                if (!triAlive[t]) continue;
                for (int i = 0; i < 3; ++i) {
                    const int a = T[t][i], b = T[t][(i + 1) % 3];
                    if (a < b) q.emplace((P[a] - P[b]).lengthSqr(), a, b);
                }
            }
            while (!q.empty() && aliveTris > target) {
                const auto [len, a, b] = q.top();
                q.pop();
                if (!vertAlive[a] || !vertAlive[b] || !hasEdge(a, b)) continue;
                int kept = -1;
                const size_t link0 = stats.rejectedLink;
                if (opt.fullEdgeCollapses) {
                    // the midpoint keeps both fans' shapes better than either end; on the fine surface so the
                    // base vertex stays on it
                    const Vec3 x = fineNear(a, b, (P[a] + P[b]) * 0.5);
                    if (collapse(b, a, &x)) kept = a;
                }
                // the link condition and the valence bound are the same for all three collapses of the edge
                const auto linkRefused = [&] { return stats.rejectedLink != link0; };
                if (kept < 0 && !linkRefused() && collapse(b, a)) kept = a;
                if (kept < 0 && !linkRefused() && collapse(a, b)) kept = b;
                if (kept < 0) continue;
                neighbours(kept, nv);
                for (int w : nv) q.emplace((P[kept] - P[w]).lengthSqr(), std::min(kept, w), std::max(kept, w));
            }
            if (stats.collapses == before) break;
        }
        for (int r = 0; r < std::max(opt.flipRounds, opt.smoothRounds); ++r) {
            size_t flips = 0;
            for (size_t t = 0; t < T.size() && r < opt.flipRounds; ++t) {
                if (!triAlive[t]) continue;
                for (int i = 0; i < 3; ++i) {
                    const int a = T[t][i], b = T[t][(i + 1) % 3];
                    if (a < b && flip(a, b)) {
                        ++flips;
                        break; // triangle t changed
                    }
                }
            }
            size_t moved = 0;
            if (r < opt.smoothRounds)
                for (size_t v = 0; v < P.size(); ++v)
                    if (vertAlive[v] && smooth(int(v), 0.5)) ++moved;
            if (flips == 0 && moved == 0) break;
        }
    }

    const std::vector<Vec3>& P0; ///< fine vertex positions
    std::vector<Vec3> P;         ///< positions of the current mesh (base vertices move when smoothed)
    std::vector<Tri> T;
    std::vector<std::vector<int>> fineVT; ///< fine triangles of each fine vertex
    const std::vector<Tri>& fineTris;     ///< the fine triangles
    std::vector<char> triAlive, vertAlive;
    std::vector<std::vector<int>> vt, faceVerts;
    std::vector<int> fineFace;
    std::vector<Vec3> fineN;
    std::vector<Vec3> fineC;     ///< bounding sphere of each fine triangle: centre ...
    std::vector<double> fineR;   ///< ... and radius
    size_t aliveTris = 0;
    double maxAssigned2 = 0.0;

private:
    const BaseMapOptions& opt;
    BaseMapStats& stats;
    double maxEdge2 = 0, maxErr2 = 0, cosNormal = 0, cosTurn = 0, cosMinAngle = 0, minArea2 = 0;
    std::vector<int> nu, nv, common, mod, cand, assign;
    std::vector<Tri> modTri;
    std::vector<Vec3> modN, modC;
    std::vector<double> modR;
};

} // namespace

BaseMap build_base_map(const Mesh& fine, const BaseMapOptions& o, BaseMapStats* statsOut)
{
    const auto start = std::chrono::steady_clock::now();
    if (!(o.voxelSize > 0) || !(o.trianglesPerBase >= 1) || !(o.maxEdgeVoxels > 0) || !(o.maxErrorVoxels > 0) ||
        !(o.maxNormalDeviationDegrees > 0 && o.maxNormalDeviationDegrees <= 180) ||
        !(o.maxTurnDegrees > 0 && o.maxTurnDegrees <= 180) || !(o.minAngleDegrees >= 0 && o.minAngleDegrees <= 60) ||
        o.maxValence < 4 || o.passes < 1 || o.flipRounds < 0 || o.smoothRounds < 0)
        throw OptionError("build_base_map: need voxelSize > 0, trianglesPerBase >= 1, maxEdgeVoxels > 0, "
                          "maxErrorVoxels > 0, angles in range, maxValence >= 4, passes >= 1, flipRounds and smoothRounds >= 0");
    const ValidationReport rep = validate(fine, ValidateOptions{0.0, 180.0, false});
    if (!rep.ok()) throw InputError("build_base_map: the fine mesh must be closed, manifold and oriented: " + rep.message);
    BaseMapStats st;
    st.fineTriangles = fine.triangleCount();
    const size_t target = o.targetTriangles > 0 ? o.targetTriangles
                                                : size_t(double(fine.triangleCount()) / o.trianglesPerBase);
    Simplifier s(fine, o, st);
    s.run(std::max<size_t>(target, 4));

    BaseMap map;
    map.fine = fine;
    // compact the base: alive vertices and triangles in index order
    std::vector<int> vIndex(fine.vertexCount(), -1), tIndex(s.T.size(), -1);
    for (size_t v = 0; v < fine.vertexCount(); ++v)
        if (s.vertAlive[v]) {
            vIndex[v] = int(map.baseVertexFine.size());
            map.baseVertexFine.push_back(int(v));
            map.base.points.push_back(s.P[v]);
        }
    for (size_t t = 0; t < s.T.size(); ++t)
        if (s.triAlive[t]) {
            tIndex[t] = int(map.base.triangles.size());
            const Tri& c = s.T[t];
            map.base.triangles.push_back({vIndex[c[0]], vIndex[c[1]], vIndex[c[2]]});
        }
    map.base.vertexLevel.assign(map.base.points.size(), 0);
    const size_t nv = fine.vertexCount();
    map.fineFace.assign(nv, -1);
    map.fineBary.assign(nv, {0, 0, 0});
    for (size_t v = 0; v < nv; ++v) {
        if (s.vertAlive[v] && s.fineFace[v] < 0) {
            const int t = s.vt[v].front();
            map.fineFace[v] = tIndex[t];
            for (int i = 0; i < 3; ++i) map.fineBary[v][i] = s.T[t][i] == int(v) ? 1.0 : 0.0;
        } else if (s.fineFace[v] >= 0) {
            const int t = s.fineFace[v];
            map.fineFace[v] = tIndex[t];
            const Tri& c = s.T[t];
            closest_point_on_triangle(fine.points[v], s.P[c[0]], s.P[c[1]], s.P[c[2]], &map.fineBary[v]);
        }
    }
    // patches: a fine triangle belongs to the base triangles of its corners (all of a base vertex's fan)
    std::vector<std::pair<int, int>> pairs; // (base triangle, fine triangle)
    pairs.reserve(fine.triangleCount() * 3);
    std::vector<int> sets;
    for (size_t f = 0; f < fine.triangleCount(); ++f) {
        sets.clear();
        for (int c : fine.triangles[f]) {
            if (s.vertAlive[c]) {
                for (int t : s.vt[c]) sets.push_back(tIndex[t]);
            }
            if (s.fineFace[c] >= 0) sets.push_back(tIndex[s.fineFace[c]]);
        }
        std::sort(sets.begin(), sets.end());
        sets.erase(std::unique(sets.begin(), sets.end()), sets.end());
        for (int T : sets) pairs.emplace_back(T, int(f));
    }
    std::sort(pairs.begin(), pairs.end());
    map.patchOffset.assign(map.base.triangles.size() + 1, 0);
    for (const auto& pr : pairs) ++map.patchOffset[pr.first + 1];
    for (size_t T = 0; T < map.base.triangles.size(); ++T) map.patchOffset[T + 1] += map.patchOffset[T];
    map.patchTris.resize(pairs.size());
    for (size_t k = 0; k < pairs.size(); ++k) map.patchTris[k] = pairs[k].second;

    st.baseTriangles = map.base.triangleCount();
    st.baseVertices = map.base.vertexCount();
    st.maxAssignedDistance = std::sqrt(s.maxAssigned2);
    st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    require_valid(map.base, "build_base_map: base mesh", ValidateOptions{0.0, 180.0, false});
    if (statsOut) *statsOut = st;
    return map;
}

} // namespace vdb_isofit
