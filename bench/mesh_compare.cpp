// mesh_compare: metrics of a mesh against the full-resolution reference mesh (issue 4), as JSON.
//
//   mesh_compare MESH REFERENCE [--voxel H] [--json OUT.json] [--max-subdivision K]
//
// Surface distance, two-sided: sample points on each mesh — its vertices and points inside its faces —
// and measure the exact distance from each sample to the other mesh's surface (point-triangle distance,
// nearest triangle found with a bounding-volume hierarchy). Face samples: each triangle is split into k^2
// congruent sub-triangles, k = ceil(longest edge / (1.5 H)) (1..K, K = 8), and their centroids are the
// samples, so samples are at most about 1.5 voxels apart (a marching-cubes triangle gets its centroid).
// Means and RMS are area-weighted over the face samples (each carries area/k^2: a midpoint rule), so meshes
// of very different triangle counts are compared on the same footing; max is over all samples, vertices
// included. Each is reported in world units, in voxels
// (H) and in % of the reference's bounding-box diagonal (the paper's error column), per direction and
// for both directions together ("symmetric": the mean over both sample sets, the max of both).
//
// Per mesh: vertices, triangles, minimum angle per triangle (mean; share below 10, 20, 30 degrees), share
// of vertices of valence 6, closed / manifold / oriented (validate()), components, Euler characteristic,
// genus (mesh_topology()), components above 0.1% of the surface area and their total genus, area, volume.
// H defaults to the reference's mean edge length when not given (give the volume's voxel size).
// Exit status 0; 2 usage; 1 other errors.
#include "cli_args.h"

#include "vdb_isofit/bvh.h"
#include "vdb_isofit/mesh.h"
#include "vdb_isofit/mesh_io.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <limits>
#include <numeric>
#include <sstream>
#include <string>
#include <vector>

using vdb_isofit::Mesh;
using vdb_isofit::Vec3;
using vdb_isofit::TriangleBvh;
using vdb_isofit::closest_on_triangle;

namespace {

/// Axis-aligned bounding box (the reference's diagonal).
struct Box
{
    Vec3 lo{std::numeric_limits<double>::max()}, hi{-std::numeric_limits<double>::max()};
    void add(const Vec3& p)
    {
        for (int d = 0; d < 3; ++d) {
            lo[d] = std::min(lo[d], p[d]);
            hi[d] = std::max(hi[d], p[d]);
        }
    }
};

// ---------------------------------------------------------------- samples and distances
struct Samples
{
    std::vector<Vec3> points;
    std::vector<double> weights; // area carried by each sample
    size_t vertexSamples = 0;
};

double tri_area(const Mesh& m, const vdb_isofit::Tri& t)
{
    return 0.5 * (m.points[t[1]] - m.points[t[0]]).cross(m.points[t[2]] - m.points[t[0]]).length();
}

Samples make_samples(const Mesh& m, double h, int maxK)
{
    Samples s;
    std::vector<char> used(m.points.size(), 0);
    for (const auto& t : m.triangles)
        for (int k = 0; k < 3; ++k) used[t[k]] = 1;
    // Vertices count for the max only (weight 0): as quadrature points they would put a third of a large
    // triangle's area on its corners, where a fitted mesh is most exact or least (the face samples alone
    // are a midpoint rule over the surface).
    for (size_t v = 0; v < m.points.size(); ++v)
        if (used[v]) {
            s.points.push_back(m.points[v]);
            s.weights.push_back(0.0);
        }
    s.vertexSamples = s.points.size();
    for (const auto& t : m.triangles) {
        const Vec3 &A = m.points[t[0]], &B = m.points[t[1]], &C = m.points[t[2]];
        const double longest = std::max({(B - A).length(), (C - B).length(), (A - C).length()});
        const int k = std::clamp(int(std::ceil(longest / (1.5 * h))), 1, maxK);
        const double w = tri_area(m, t) / double(k * k);
        // Centroids of the k^2 sub-triangles of the regular subdivision, in barycentric steps of 1/k.
        for (int i = 0; i < k; ++i)
            for (int j = 0; i + j < k; ++j) {
                // upward sub-triangle (i,j),(i+1,j),(i,j+1)
                double u = (i + 1.0 / 3.0) / k, v = (j + 1.0 / 3.0) / k;
                s.points.push_back(A + (B - A) * u + (C - A) * v);
                s.weights.push_back(w);
                if (i + j + 1 < k) { // downward sub-triangle (i+1,j),(i,j+1),(i+1,j+1)
                    u = (i + 2.0 / 3.0) / k;
                    v = (j + 2.0 / 3.0) / k;
                    s.points.push_back(A + (B - A) * u + (C - A) * v);
                    s.weights.push_back(w);
                }
            }
    }
    return s;
}

struct DistanceStats
{
    double mean = 0, rms = 0, max = 0, weight = 0, sum = 0, sum2 = 0;
    size_t samples = 0, vertexSamples = 0;
};

DistanceStats distances(const Samples& s, const TriangleBvh& bvh)
{
    std::vector<double> d(s.points.size());
    tbb::parallel_for(tbb::blocked_range<size_t>(0, s.points.size(), 1024), [&](const tbb::blocked_range<size_t>& r) {
        for (size_t i = r.begin(); i != r.end(); ++i) d[i] = bvh.distance(s.points[i]);
    });
    DistanceStats st;
    // Serial sums in sample order: the same result for any thread count.
    for (size_t i = 0; i < d.size(); ++i) {
        st.sum += s.weights[i] * d[i];
        st.sum2 += s.weights[i] * d[i] * d[i];
        st.weight += s.weights[i];
        st.max = std::max(st.max, d[i]);
    }
    st.samples = d.size();
    st.vertexSamples = s.vertexSamples;
    if (st.weight > 0) {
        st.mean = st.sum / st.weight;
        st.rms = std::sqrt(st.sum2 / st.weight);
    }
    return st;
}

// ---------------------------------------------------------------- mesh metrics
struct MeshMetrics
{
    size_t vertices = 0, triangles = 0;
    double minAngleMean = 0, below10 = 0, below20 = 0, below30 = 0, valence6 = 0;
    double meanEdge = 0, area = 0, volume = 0;
    bool closed = false, manifold = false, oriented = false;
    size_t degenerate = 0, folded = 0;
    int components = 0, euler = 0, genus = 0, significantComponents = 0, significantGenus = 0;
    std::string validation;
    Box bbox;
};

MeshMetrics mesh_metrics(const Mesh& m)
{
    MeshMetrics r;
    r.vertices = m.points.size();
    r.triangles = m.triangles.size();
    for (const auto& p : m.points) r.bbox.add(p);
    // Minimum angle per triangle.
    size_t b10 = 0, b20 = 0, b30 = 0;
    double sumMin = 0;
    for (const auto& t : m.triangles) {
        double mn = 0.0;
        const Vec3 &A = m.points[t[0]], &B = m.points[t[1]], &C = m.points[t[2]];
        auto angle = [](const Vec3& u, const Vec3& v) {
            return std::atan2(u.cross(v).length(), u.dot(v)) * 180.0 / M_PI;
        };
        if ((B - A).lengthSqr() > 0 && (C - A).lengthSqr() > 0 && (C - B).lengthSqr() > 0)
            mn = std::min({angle(B - A, C - A), angle(A - B, C - B), angle(A - C, B - C)});
        sumMin += mn;
        b10 += mn < 10.0;
        b20 += mn < 20.0;
        b30 += mn < 30.0;
    }
    if (r.triangles) {
        r.minAngleMean = sumMin / r.triangles;
        r.below10 = double(b10) / r.triangles;
        r.below20 = double(b20) / r.triangles;
        r.below30 = double(b30) / r.triangles;
    }
    // Unique edges: valence (distinct neighbours) and per-component edge counts.
    std::vector<std::pair<uint64_t, int>> edges;
    edges.reserve(3 * m.triangles.size());
    for (size_t t = 0; t < m.triangles.size(); ++t)
        for (int k = 0; k < 3; ++k) {
            const uint32_t a = uint32_t(m.triangles[t][k]), b = uint32_t(m.triangles[t][(k + 1) % 3]);
            edges.push_back({(uint64_t(std::min(a, b)) << 32) | std::max(a, b), int(t)});
        }
    std::sort(edges.begin(), edges.end());
    std::vector<int> valence(m.points.size(), 0);
    double edgeSum = 0;
    size_t edgeCount = 0;
    const auto topo = vdb_isofit::mesh_topology(m);
    r.components = topo.components;
    r.euler = topo.euler;
    r.genus = topo.genus;
    std::vector<long> compV(topo.components, 0), compE(topo.components, 0), compF(topo.components, 0);
    std::vector<double> compArea(topo.components, 0.0);
    for (size_t i = 0; i < edges.size(); ++i) {
        if (i > 0 && edges[i].first == edges[i - 1].first) continue;
        const int a = int(edges[i].first >> 32), b = int(edges[i].first & 0xffffffffu);
        ++valence[a];
        ++valence[b];
        edgeSum += (m.points[a] - m.points[b]).length();
        ++edgeCount;
        if (!topo.componentOfTriangle.empty()) ++compE[topo.componentOfTriangle[edges[i].second]];
    }
    r.meanEdge = edgeCount ? edgeSum / edgeCount : 0.0;
    size_t usedVertices = 0, six = 0;
    for (int v : valence)
        if (v > 0) {
            ++usedVertices;
            six += v == 6;
        }
    r.valence6 = usedVertices ? double(six) / usedVertices : 0.0;
    if (!topo.componentOfTriangle.empty()) {
        std::vector<int> compOfVertex(m.points.size(), -1);
        for (size_t t = 0; t < m.triangles.size(); ++t) {
            const int c = topo.componentOfTriangle[t];
            ++compF[c];
            compArea[c] += tri_area(m, m.triangles[t]);
            for (int k = 0; k < 3; ++k) compOfVertex[m.triangles[t][k]] = c;
        }
        for (int c : compOfVertex)
            if (c >= 0) ++compV[c];
    }
    r.area = vdb_isofit::surface_area(m);
    r.volume = vdb_isofit::enclosed_volume(m);
    for (int c = 0; c < topo.components; ++c)
        if (compArea[c] > 1e-3 * r.area) {
            ++r.significantComponents;
            r.significantGenus += int((2 - (compV[c] - compE[c] + compF[c])) / 2);
        }
    vdb_isofit::ValidateOptions vo;
    const auto rep = vdb_isofit::validate(m, vo);
    r.closed = rep.closed;
    r.manifold = rep.manifold;
    r.oriented = rep.oriented;
    r.degenerate = rep.degenerateTriangles;
    r.folded = rep.foldedEdges;
    r.validation = rep.message;
    return r;
}

std::string json_string(const std::string& s)
{
    std::string o = "\"";
    for (char c : s) {
        if (c == '"' || c == '\\') o += '\\';
        if (c == '\n') { o += "\\n"; continue; }
        o += c;
    }
    return o + "\"";
}

void write_metrics(std::ostream& o, const MeshMetrics& r, const std::string& indent)
{
    o << "{\n"
      << indent << "  \"vertices\": " << r.vertices << ",\n"
      << indent << "  \"triangles\": " << r.triangles << ",\n"
      << indent << "  \"min_angle_mean_deg\": " << r.minAngleMean << ",\n"
      << indent << "  \"min_angle_below_10\": " << r.below10 << ",\n"
      << indent << "  \"min_angle_below_20\": " << r.below20 << ",\n"
      << indent << "  \"min_angle_below_30\": " << r.below30 << ",\n"
      << indent << "  \"valence6\": " << r.valence6 << ",\n"
      << indent << "  \"mean_edge\": " << r.meanEdge << ",\n"
      << indent << "  \"closed\": " << (r.closed ? "true" : "false") << ",\n"
      << indent << "  \"manifold\": " << (r.manifold ? "true" : "false") << ",\n"
      << indent << "  \"oriented\": " << (r.oriented ? "true" : "false") << ",\n"
      << indent << "  \"degenerate_triangles\": " << r.degenerate << ",\n"
      << indent << "  \"folded_edges\": " << r.folded << ",\n"
      << indent << "  \"validation\": " << json_string(r.validation) << ",\n"
      << indent << "  \"components\": " << r.components << ",\n"
      << indent << "  \"euler\": " << r.euler << ",\n"
      << indent << "  \"genus\": " << r.genus << ",\n"
      << indent << "  \"significant_components\": " << r.significantComponents << ",\n"
      << indent << "  \"significant_genus\": " << r.significantGenus << ",\n"
      << indent << "  \"area\": " << r.area << ",\n"
      << indent << "  \"volume\": " << r.volume << "\n"
      << indent << "}";
}

void write_distance(std::ostream& o, const DistanceStats& d, double h, double diag, const std::string& indent)
{
    o << "{\"samples\": " << d.samples << ", \"vertex_samples\": " << d.vertexSamples << ",\n"
      << indent << "  \"mean\": " << d.mean << ", \"rms\": " << d.rms << ", \"max\": " << d.max << ",\n"
      << indent << "  \"mean_voxels\": " << d.mean / h << ", \"rms_voxels\": " << d.rms / h
      << ", \"max_voxels\": " << d.max / h << ",\n"
      << indent << "  \"mean_pct_diag\": " << 100.0 * d.mean / diag << ", \"rms_pct_diag\": " << 100.0 * d.rms / diag
      << ", \"max_pct_diag\": " << 100.0 * d.max / diag << "}";
}

/// A closed cube of side 2*half centred at the origin, 12 triangles wound outward.
Mesh cube(double half)
{
    Mesh m;
    for (int i = 0; i < 8; ++i) m.points.emplace_back(i & 1 ? half : -half, i & 2 ? half : -half, i & 4 ? half : -half);
    const int q[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
    for (const auto& f : q) {
        m.triangles.push_back({f[0], f[1], f[2]});
        m.triangles.push_back({f[0], f[2], f[3]});
    }
    return m;
}

/// Checks of the distance machinery against closed forms and brute force. Returns the number of failures.
int self_test()
{
    int failures = 0;
    auto expect = [&](bool ok, const std::string& what) {
        if (!ok) {
            ++failures;
            std::cerr << "mesh_compare self-test FAILED: " << what << "\n";
        }
    };
    // Point-triangle distance by regions of the triangle (0,0,0), (1,0,0), (0,1,0).
    const Vec3 a(0, 0, 0), b(1, 0, 0), c(0, 1, 0);
    auto d = [&](const Vec3& p) { return (closest_on_triangle(p, a, b, c) - p).length(); };
    expect(std::abs(d(Vec3(0.2, 0.2, 0.5)) - 0.5) < 1e-12, "face region");
    expect(std::abs(d(Vec3(-1, -1, 0)) - std::sqrt(2.0)) < 1e-12, "vertex region a");
    expect(std::abs(d(Vec3(2, 0, 1)) - std::sqrt(2.0)) < 1e-12, "vertex region b");
    expect(std::abs(d(Vec3(0.5, -2, 0)) - 2.0) < 1e-12, "edge region ab");
    expect(std::abs(d(Vec3(1, 1, 0)) - std::sqrt(0.5)) < 1e-12, "edge region bc");
    // BVH nearest distance equals brute force on a mesh with many triangles (a subdivided cube, jittered).
    Mesh m = cube(1.0);
    for (int round = 0; round < 3; ++round) { // 1-to-4 splits: 12 -> 768 triangles
        Mesh n;
        n.points = m.points;
        for (const auto& t : m.triangles) {
            const int base = int(n.points.size());
            for (int k = 0; k < 3; ++k) n.points.push_back(0.5 * (m.points[t[k]] + m.points[t[(k + 1) % 3]]));
            const int ab = base, bc = base + 1, ca = base + 2;
            n.triangles.push_back({t[0], ab, ca});
            n.triangles.push_back({ab, t[1], bc});
            n.triangles.push_back({ca, bc, t[2]});
            n.triangles.push_back({ab, bc, ca});
        }
        m = n;
    }
    uint64_t state = 12345;
    auto rnd = [&]() {
        state = state * 6364136223846793005ull + 1442695040888963407ull;
        return double(state >> 11) / 9007199254740992.0;
    };
    for (auto& p : m.points) p += Vec3(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5) * 0.05;
    const TriangleBvh bvh(m);
    double worst = 0.0;
    for (int i = 0; i < 2000; ++i) {
        const Vec3 p(6 * rnd() - 3, 6 * rnd() - 3, 6 * rnd() - 3);
        double brute = std::numeric_limits<double>::infinity();
        for (const auto& t : m.triangles)
            brute = std::min(brute, (closest_on_triangle(p, m.points[t[0]], m.points[t[1]], m.points[t[2]]) - p).length());
        worst = std::max(worst, std::abs(bvh.distance(p) - brute));
    }
    expect(worst < 1e-12, "BVH distance equals brute force (worst difference " + std::to_string(worst) + ")");
    // Two concentric cubes, half sides 1 and 1.1: samples of the outer cube are 0.1 from the inner one on
    // faces, up to 0.1*sqrt(3) at the corners; samples of the inner one are exactly 0.1 away.
    const Mesh inner = cube(1.0), outer = cube(1.1);
    const TriangleBvh innerBvh(inner), outerBvh(outer);
    const DistanceStats out2in = distances(make_samples(outer, 0.1, 8), innerBvh);
    const DistanceStats in2out = distances(make_samples(inner, 0.1, 8), outerBvh);
    expect(std::abs(out2in.max - 0.1 * std::sqrt(3.0)) < 1e-12, "outer cube max distance is the corner's");
    expect(out2in.mean > 0.1 - 1e-12 && out2in.mean < 0.11, "outer cube mean distance about 0.1");
    expect(std::abs(in2out.max - 0.1) < 1e-12 && std::abs(in2out.mean - 0.1) < 1e-12, "inner cube distance 0.1");
    // Metrics of the cube: closed, manifold, genus 0, one component, minimum angles 45 degrees.
    const MeshMetrics cm = mesh_metrics(inner);
    expect(cm.closed && cm.manifold && cm.components == 1 && cm.genus == 0, "cube topology");
    expect(std::abs(cm.minAngleMean - 45.0) < 1e-9 && cm.below30 == 0.0, "cube minimum angles 45 degrees");
    expect(std::abs(cm.area - 24.0) < 1e-9 && std::abs(cm.volume - 8.0) < 1e-9, "cube area and volume");
    if (failures == 0) std::cout << "mesh_compare self-test passed\n";
    return failures;
}

using vdb_isofit::cli::UsageError;

const char* kUsage = "usage: mesh_compare MESH REFERENCE [--voxel H] [--json OUT.json] [--max-subdivision K]\n"
                     "       mesh_compare --self-test\n";

} // namespace

int main(int argc, char* argv[])
{
    std::string meshPath, refPath, jsonPath;
    double h = 0.0;
    int maxK = 8;
    try {
        vdb_isofit::cli::Args a(argc, argv);
        while (a.next()) {
            if (a.is("-h", "--help")) {
                std::cout << kUsage;
                return 0;
            } else if (a.is("--self-test")) {
                return self_test() == 0 ? 0 : 1;
            } else if (a.is("--voxel")) {
                h = a.number();
                if (!(h > 0)) throw UsageError("--voxel needs a positive number");
            } else if (a.is("--json")) jsonPath = a.value();
            else if (a.is("--max-subdivision")) maxK = a.integer(1, 64);
            else a.positional({&meshPath, &refPath});
        }
        if (meshPath.empty() || refPath.empty()) throw UsageError("need MESH and REFERENCE");
    } catch (const UsageError& e) {
        std::cerr << "mesh_compare: " << e.what() << "\n" << kUsage;
        return 2;
    }
    try {
        const Mesh mesh = vdb_isofit::read_mesh(meshPath);
        const Mesh ref = vdb_isofit::read_mesh(refPath);
        if (mesh.triangles.empty()) throw std::runtime_error("'" + meshPath + "' has no triangles");
        if (ref.triangles.empty()) throw std::runtime_error("'" + refPath + "' has no triangles");
        const MeshMetrics mm = mesh_metrics(mesh), rm = mesh_metrics(ref);
        if (h <= 0) h = rm.meanEdge;
        const double diag = (rm.bbox.hi - rm.bbox.lo).length();
        const TriangleBvh meshBvh(mesh), refBvh(ref);
        const DistanceStats toRef = distances(make_samples(mesh, h, maxK), refBvh);
        const DistanceStats toMesh = distances(make_samples(ref, h, maxK), meshBvh);
        DistanceStats both;
        both.samples = toRef.samples + toMesh.samples;
        both.vertexSamples = toRef.vertexSamples + toMesh.vertexSamples;
        both.weight = toRef.weight + toMesh.weight;
        both.mean = (toRef.sum + toMesh.sum) / both.weight;
        both.rms = std::sqrt((toRef.sum2 + toMesh.sum2) / both.weight);
        both.max = std::max(toRef.max, toMesh.max);

        std::ostringstream o;
        o.precision(8);
        o << "{\n  \"mesh_file\": " << json_string(meshPath) << ",\n  \"reference_file\": " << json_string(refPath)
          << ",\n  \"voxel_size\": " << h << ",\n  \"reference_diagonal\": " << diag << ",\n  \"mesh\": ";
        write_metrics(o, mm, "  ");
        o << ",\n  \"reference\": ";
        write_metrics(o, rm, "  ");
        o << ",\n  \"distance\": {\n    \"mesh_to_reference\": ";
        write_distance(o, toRef, h, diag, "    ");
        o << ",\n    \"reference_to_mesh\": ";
        write_distance(o, toMesh, h, diag, "    ");
        o << ",\n    \"symmetric\": ";
        write_distance(o, both, h, diag, "    ");
        o << "\n  }\n}\n";
        if (jsonPath.empty()) {
            std::cout << o.str();
        } else {
            const std::string tmp = jsonPath + ".tmp";
            {
                std::ofstream out(tmp);
                out << o.str();
                if (!out) throw std::runtime_error("cannot write '" + jsonPath + "'");
            }
            if (std::rename(tmp.c_str(), jsonPath.c_str()) != 0)
                throw std::runtime_error("cannot rename to '" + jsonPath + "'");
        }
        return 0;
    } catch (const std::exception& e) {
        std::cerr << "mesh_compare: " << e.what() << "\n";
        return 1;
    }
}
