/// @file unfold.cpp
/// Fold repair on S^0 (unfold.h).
///
/// Why the ring centroid: in a pleat two vertices of the folded edge's triangles lie almost on top of each
/// other in the surface's tangent plane (measured on the soak's blobs: 0.1 voxel apart, across a crease
/// whose sheets' normals are 120 degrees apart); the centroid of a vertex's ring is where the uniform
/// Laplacian would put it, on the side of the edge its ring spans, and the walk onto S^0 keeps it on the
/// surface. Why the acceptance test counts folds first and then the worst angle: the worst angle alone could
/// improve while a second edge of the same star folds.

#include "vdb_isofit/unfold.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/iso_pull.h"
#include "vdb_isofit/mesh_edit.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <string>

namespace vdb_isofit {

namespace {

Vec3 face_normal(const Mesh& mesh, const std::vector<Vec3>& P, int t)
{
    const Tri& tri = mesh.triangles[t];
    return (P[tri[1]] - P[tri[0]]).cross(P[tri[2]] - P[tri[0]]);
}

/// Cosine of the angle between two (unnormalized) triangle normals; -1 when one is degenerate (the worst
/// fold).
double normals_cos(const Vec3& n0, const Vec3& n1)
{
    const double l = n0.length() * n1.length();
    return l > 0.0 ? n0.dot(n1) / l : -1.0;
}

/// Cosine of the angle between the normals of the two triangles of edge (a, b); -1 when one is degenerate
/// (treated as the worst fold) or the edge is not in a's ring (a bug; also -1).
double edge_cos(const Mesh& mesh, const Adjacency& adj, const std::vector<Vec3>& P, int a, int b)
{
    const int s = adj.offset[a], e = adj.offset[a + 1], k = e - s;
    for (int i = 0; i < k; ++i) {
        if (adj.ring[s + i] != b) continue;
        return normals_cos(face_normal(mesh, P, adj.ringFaces[s + i]),
                           face_normal(mesh, P, adj.ringFaces[s + (i + k - 1) % k]));
    }
    return -1.0;
}

/// Vertices of the folded edges' triangles, ascending.
std::vector<int> fold_vertices(const Mesh& mesh, const Adjacency& adj, const std::vector<Vec3>& P, double cosFold,
                               size_t* folded)
{
    const size_t n = P.size();
    std::vector<unsigned char> mark(n, 0);
    std::vector<size_t> count(n, 0);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 1024), [&](const tbb::blocked_range<size_t>& r) {
        for (size_t a = r.begin(); a != r.end(); ++a) {
            for (int i = adj.offset[a]; i < adj.offset[a + 1]; ++i) {
                const int b = adj.ring[i];
                if (b < int(a)) continue; // each edge once, from its lower end
                if (edge_cos(mesh, adj, P, int(a), b) < cosFold) ++count[a];
            }
        }
    });
    size_t total = 0;
    for (size_t a = 0; a < n; ++a) {
        total += count[a];
        if (!count[a]) continue;
        const int s = adj.offset[a], k = adj.offset[a + 1] - s;
        for (int i = 0; i < k; ++i) {
            const int b = adj.ring[s + i];
            if (b < int(a) || edge_cos(mesh, adj, P, int(a), b) >= cosFold) continue;
            mark[a] = mark[b] = 1;
            mark[adj.ring[s + (i + 1) % k]] = 1;
            mark[adj.ring[s + (i + k - 1) % k]] = 1;
        }
    }
    if (folded) *folded = total;
    std::vector<int> out;
    for (size_t v = 0; v < n; ++v)
        if (mark[v]) out.push_back(int(v));
    return out;
}

void check_options(const UnfoldOptions& o)
{
    if (!(o.foldAngleDegrees > 90.0 && o.foldAngleDegrees <= 180.0))
        throw OptionError("unfold: fold angle must be in (90, 180] degrees, got " + std::to_string(o.foldAngleDegrees));
    if (o.maxPasses < 0) throw OptionError("unfold: passes must be >= 0");
    if (!(o.minAngleDegrees >= 0.0 && o.minAngleDegrees < 60.0))
        throw OptionError("unfold: minimum angle must be in [0, 60) degrees, got " + std::to_string(o.minAngleDegrees));
    if (!(o.footRadiusVoxels > 0.0))
        throw OptionError("unfold: foot radius must be > 0 voxels, got " + std::to_string(o.footRadiusVoxels));
    if (o.flipPasses < 0) throw OptionError("unfold: flip passes must be >= 0, got " + std::to_string(o.flipPasses));
    if (!(o.flipMaxErrorVoxels > 0.0))
        throw OptionError("unfold: flip error bound must be > 0 voxels, got " + std::to_string(o.flipMaxErrorVoxels));
}

} // namespace

namespace detail {

StarScore star_score(const Mesh& mesh, const Adjacency& adj, const std::vector<Vec3>& P, int v, double cosFold)
{
    StarScore sc;
    const int s = adj.offset[v], e = adj.offset[v + 1], k = e - s;
    auto add = [&](double c) {
        sc.folded += c < cosFold;
        sc.worst = std::min(sc.worst, c);
    };
    for (int i = 0; i < k; ++i) {
        const int w = adj.ring[s + i], x = adj.ring[s + (i + 1) % k];
        add(edge_cos(mesh, adj, P, v, w));
        add(edge_cos(mesh, adj, P, w, x));
    }
    return sc;
}

bool star_degenerate(const Mesh& mesh, const Adjacency& adj, const std::vector<Vec3>& P, int v, double minArea2)
{
    for (int i = adj.offset[v]; i < adj.offset[v + 1]; ++i)
        if (!(face_normal(mesh, P, adj.ringFaces[i]).lengthSqr() > minArea2)) return true;
    return false;
}

double star_min_angle(const Mesh& mesh, const Adjacency& adj, const std::vector<Vec3>& P, int v)
{
    double mn = 180.0;
    for (int i = adj.offset[v]; i < adj.offset[v + 1]; ++i) {
        const Tri& t = mesh.triangles[adj.ringFaces[i]];
        for (int k = 0; k < 3; ++k) {
            const Vec3 a = P[t[(k + 1) % 3]] - P[t[k]], b = P[t[(k + 2) % 3]] - P[t[k]];
            const double l = a.length() * b.length();
            if (!(l > 0.0)) return 0.0;
            mn = std::min(mn, std::acos(std::max(-1.0, std::min(1.0, a.dot(b) / l))) * 180.0 / M_PI);
        }
    }
    return mn;
}

// A move of v may not make a sliver (measured: the spoke-midpoint candidates alone took armadillo_ls's
// smallest output angle from 0.25 to 6e-5 degrees, a triangle validate() calls zero-area).
bool star_sliver(const Mesh& mesh, const Adjacency& adj, const std::vector<Vec3>& P, int v, double oldMin, double minAngle)
{
    return star_min_angle(mesh, adj, P, v) < std::min(oldMin, minAngle);
}

} // namespace detail

using detail::StarScore;
using detail::star_score;
using detail::star_degenerate;
using detail::star_min_angle;
using detail::star_sliver;

size_t count_folded_edges(const Mesh& mesh, const Adjacency& adj, const std::vector<Vec3>& points,
                          double foldAngleDegrees)
{
    size_t folded = 0;
    fold_vertices(mesh, adj, points, std::cos(foldAngleDegrees * M_PI / 180.0), &folded);
    return folded;
}

UnfoldStats unfold(const Mesh& mesh, std::vector<Vec3>& P, const LevelField& field, const UnfoldOptions& o,
                   const CoverageGuard* guard)
{
    check_options(o);
    UnfoldStats st;
    const Adjacency adj = Adjacency::build(mesh);
    const double cosFold = std::cos(o.foldAngleDegrees * M_PI / 180.0);
    const double h = field.voxelSize;
    const double minArea2 = std::pow(1e-6 * h * h, 2); // |2 * area|^2 below (1e-6 voxel^2)^2: degenerate
    const LevelField::Sampler smp(field);
    std::vector<int> verts = fold_vertices(mesh, adj, P, cosFold, &st.foldedBefore);
    st.foldedAfter = st.foldedBefore;
    std::vector<Vec3> cand;
    std::vector<CoverageGuard::Corners> starBefore, starAfter;
    for (int pass = 0; pass < o.maxPasses && st.foldedAfter > 0; ++pass) {
        ++st.passes;
        size_t moved = 0;
        for (int v : verts) {
            const int s = adj.offset[v], e = adj.offset[v + 1];
            if (e - s < 3) continue;
            Vec3 c(0.0);
            for (int i = s; i < e; ++i) c += P[adj.ring[i]];
            c /= double(e - s);
            const Vec3 old = P[v];
            StarScore best = star_score(mesh, adj, P, v, cosFold);
            const double oldMin = star_min_angle(mesh, adj, P, v);
            Vec3 bestPos = old;
            // The centroid, halfway to it (a full step can overshoot on a thin ring), and the vertex's own
            // foot (a vertex the projection left off S^0).
            // Candidates, each walked onto S^0: the vertex's own foot (a vertex the projection left off S^0),
            // the ring centroid and four points on the way to it (a full step can overshoot on a thin ring),
            // the midpoint of every spoke and the centroid of every star triangle (a pleat whose ring is
            // lopsided opens towards one side only; the centroid then moves the vertex the wrong way).
            cand.clear();
            if (guard) star_corners(mesh, adj, P, v, starBefore);
            for (const double w : {1.0, 0.75, 0.5, 0.25, 0.0}) cand.push_back(old + w * (c - old));
            for (int i = s; i < e; ++i) {
                const Vec3& w0 = P[adj.ring[i]];
                const Vec3& w1 = P[adj.ring[s + (i - s + 1) % (e - s)]];
                cand.push_back(0.5 * (old + w0));
                cand.push_back((old + w0 + w1) / 3.0);
            }
            // With a coverage guard, the best candidate that keeps the star's crossings covered wins; when
            // none does, the best one (a fold is the worse defect: measured on a noisy sphere, refusing
            // those repairs left 4 folded edges where the unguarded fit had none).
            StarScore bestAny = best;
            Vec3 bestAnyPos = old;
            for (const Vec3& q : cand) {
                Vec3 foot;
                if (!smp.surfaceFoot(q, o.footRadiusVoxels * h, foot)) continue;
                P[v] = foot;
                const StarScore sc = star_score(mesh, adj, P, v, cosFold);
                // (bestAny is at least as good as best, so a candidate better than bestAny is better than best)
                if (sc.better_than(best) && !star_degenerate(mesh, adj, P, v, minArea2) && !star_sliver(mesh, adj, P, v, oldMin, o.minAngleDegrees)) {
                    if (sc.better_than(bestAny)) {
                        bestAny = sc;
                        bestAnyPos = foot;
                    }
                    if (sc.better_than(best) &&
                        (!guard || guard->keeps(starBefore, star_corners(mesh, adj, P, v, starAfter), (foot - old).length()))) {
                        best = sc;
                        bestPos = foot;
                    }
                }
                P[v] = old;
            }
            if (guard && bestPos == old) bestPos = bestAnyPos;
            if (bestPos != old) {
                P[v] = bestPos;
                ++moved;
            }
        }
        st.moves += moved;
        verts = fold_vertices(mesh, adj, P, cosFold, &st.foldedAfter);
        if (moved == 0) break;
    }
    return st;
}

namespace {

/// Cosine of the angle between the normals of edge (u, v)'s two triangles in the editor; -1 when one is
/// degenerate (the worst fold) or the edge is missing.
double editor_edge_cos(const detail::MeshEditor& ed, int u, int v)
{
    int t0, t1;
    return ed.edgeTriangles(u, v, t0, t1) ? normals_cos(ed.normal(t0), ed.normal(t1)) : -1.0;
}

/// Folded edges (u < v) of the editor's mesh, ascending.
std::vector<std::pair<int, int>> editor_folds(const detail::MeshEditor& ed, double cosFold)
{
    std::vector<std::pair<int, int>> out;
    for (size_t t = 0; t < ed.tris.size(); ++t) {
        if (!ed.triAlive[t]) continue;
        const Tri& tri = ed.tris[t];
        for (int k = 0; k < 3; ++k) {
            const int u = tri[k], v = tri[(k + 1) % 3];
            if (u < v && editor_edge_cos(ed, u, v) < cosFold) out.emplace_back(u, v);
        }
    }
    std::sort(out.begin(), out.end());
    return out;
}

} // namespace

FoldFlipStats flip_folds(Mesh& mesh, const LevelField& field, const UnfoldOptions& o)
{
    check_options(o);
    FoldFlipStats st;
    const double cosFold = std::cos(o.foldAngleDegrees * M_PI / 180.0);
    const double h = field.voxelSize;
    const double minArea2 = std::pow(1e-6 * h * h, 2); // as unfold()
    detail::MeshEditor ed(mesh);
    const detail::IsoPuller puller(*field.phi);
    std::vector<std::pair<int, int>> folds = editor_folds(ed, cosFold);
    st.foldedBefore = st.foldedAfter = folds.size();
    // The score of the five edges a flip of (a, b) changes, with the diagonal `x`-`y` ((a, b) or (c, d)).
    auto score = [&](int x, int y, int a, int b, int c, int d) {
        StarScore sc;
        for (const auto& e : {std::make_pair(x, y), std::make_pair(a, c), std::make_pair(c, b),
                              std::make_pair(b, d), std::make_pair(d, a)}) {
            const double cs = editor_edge_cos(ed, e.first, e.second);
            sc.folded += cs < cosFold;
            sc.worst = std::min(sc.worst, cs);
        }
        return sc;
    };
    auto tri_min = [&](int t) {
        const Tri& tri = ed.tris[t];
        return detail::tri_min_angle(ed.points[tri[0]], ed.points[tri[1]], ed.points[tri[2]]);
    };
    for (int pass = 0; pass < o.flipPasses && !folds.empty(); ++pass) {
        ++st.passes;
        size_t flipped = 0;
        for (const auto& [a, b] : folds) {
            int t0, t1;
            if (!ed.edgeTriangles(a, b, t0, t1) || editor_edge_cos(ed, a, b) >= cosFold) continue; // gone or opened
            if (ed.valence(a) < 5 || ed.valence(b) < 5) continue;
            const int c = ed.opposite(t0, a, b), d = ed.opposite(t1, a, b);
            const StarScore old = score(a, b, a, b, c, d);
            const double oldMin = std::min(tri_min(t0), tri_min(t1));
            ed.begin();
            if (!ed.flip(a, b)) {
                ed.rollback();
                continue;
            }
            // flip() rewrites t0 and t1 in place: (a, d, c) and (d, b, c)
            bool ok = score(c, d, a, b, c, d).better_than(old);
            for (int t : {t0, t1}) {
                if (!ok) break;
                const Tri& tri = ed.tris[t];
                const Vec3 &p = ed.points[tri[0]], &q = ed.points[tri[1]], &r = ed.points[tri[2]];
                ok = ed.normal(t).lengthSqr() > minArea2 && tri_min(t) >= std::min(oldMin, o.minAngleDegrees) &&
                     detail::triangle_faces_out(puller, p, q, r) &&
                     detail::triangle_near_surface(puller, p, q, r, o.flipMaxErrorVoxels * h);
            }
            if (ok) {
                ed.commit();
                ++flipped;
            } else {
                ed.rollback();
            }
        }
        st.flips += flipped;
        folds = editor_folds(ed, cosFold);
        st.foldedAfter = folds.size();
        if (flipped == 0) break;
    }
    // flips kill no triangle and no vertex: the editor's arrays are the mesh's, index for index
    if (st.flips > 0) mesh.triangles = std::move(ed.tris);
    return st;
}

std::vector<unsigned char> triangles_against_surface(const Mesh& mesh, const std::vector<Vec3>& points,
                                                     const LevelField& f)
{
    std::vector<unsigned char> against(mesh.triangles.size(), 0);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, mesh.triangles.size(), 2048),
                      [&](const tbb::blocked_range<size_t>& r) {
                          const LevelField::Sampler smp(f);
                          for (size_t t = r.begin(); t != r.end(); ++t) {
                              const Tri& tri = mesh.triangles[t];
                              const Vec3 a = points[tri[0]], b = points[tri[1]], c = points[tri[2]];
                              const Vec3 n = (b - a).cross(c - a);
                              against[t] = n.dot(smp.phiGradient((a + b + c) / 3.0)) < 0.0;
                          }
                      });
    return against;
}

} // namespace vdb_isofit
