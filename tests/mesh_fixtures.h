#pragma once
// Hand-made closed meshes with known combinatorics, shared by the mesh, hierarchy and mesh_io tests.
#include "vdb_isofit/mesh.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <utility>

namespace vdb_isofit {
namespace fixtures {

/// Number of distinct undirected edges (the E of V - E + F), by brute force for the tests.
inline size_t edge_count(const Mesh& m)
{
    std::set<std::pair<int, int>> e;
    for (const Tri& t : m.triangles)
        for (int i = 0; i < 3; ++i) e.insert({std::min(t[i], t[(i + 1) % 3]), std::max(t[i], t[(i + 1) % 3])});
    return e.size();
}

/// Regular-ish tetrahedron, outward winding. V=4 E=6 F=4.
inline Mesh tetrahedron()
{
    Mesh m;
    m.points = {Vec3(1, 1, 1), Vec3(1, -1, -1), Vec3(-1, 1, -1), Vec3(-1, -1, 1)};
    m.triangles = {Tri{0, 1, 2}, Tri{0, 3, 1}, Tri{0, 2, 3}, Tri{1, 3, 2}};
    return m;
}

/// Unit octahedron (vertices at +-1 on the axes), outward winding. V=6 E=12 F=8, volume 4/3.
inline Mesh octahedron()
{
    Mesh m;
    m.points = {Vec3(1, 0, 0), Vec3(-1, 0, 0), Vec3(0, 1, 0), Vec3(0, -1, 0), Vec3(0, 0, 1), Vec3(0, 0, -1)};
    m.triangles = {Tri{0, 2, 4}, Tri{2, 1, 4}, Tri{1, 3, 4}, Tri{3, 0, 4},
                   Tri{2, 0, 5}, Tri{1, 2, 5}, Tri{3, 1, 5}, Tri{0, 3, 5}};
    return m;
}

/// Axis-aligned cube [0,s]^3 split into 12 triangles, outward winding. V=8 E=18 F=12.
inline Mesh cube(double s = 1.0)
{
    Mesh m;
    for (int i = 0; i < 8; ++i) m.points.push_back(Vec3(i & 1 ? s : 0, i & 2 ? s : 0, i & 4 ? s : 0));
    // Quads CCW seen from outside.
    const int quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
    for (const auto& q : quads) {
        m.triangles.push_back(Tri{q[0], q[1], q[2]});
        m.triangles.push_back(Tri{q[0], q[2], q[3]});
    }
    return m;
}

/// Torus with major radius R and minor radius r, n x k grid. V=n*k E=3nk F=2nk, genus 1.
inline Mesh torus(int n = 12, int k = 8, double R = 2.0, double r = 0.7)
{
    Mesh m;
    for (int i = 0; i < n; ++i) {
        const double u = 2 * M_PI * i / n;
        for (int j = 0; j < k; ++j) {
            const double v = 2 * M_PI * j / k;
            m.points.push_back(Vec3((R + r * std::cos(v)) * std::cos(u), (R + r * std::cos(v)) * std::sin(u),
                                    r * std::sin(v)));
        }
    }
    auto id = [n, k](int i, int j) { return ((i % n + n) % n) * k + ((j % k + k) % k); };
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < k; ++j) {
            // du x dv points outward on this parameterization.
            const int a = id(i, j), b = id(i + 1, j), c = id(i + 1, j + 1), d = id(i, j + 1);
            m.triangles.push_back(Tri{a, b, c});
            m.triangles.push_back(Tri{a, c, d});
        }
    return m;
}

/// Icosphere-like sphere: octahedron with vertices projected; used as a moderately sized mesh.
inline Mesh sphere_uv(int n = 16, int k = 8, double radius = 1.0)
{
    // Latitude-longitude sphere with poles: V = n*(k-1)+2, F = 2n(k-1).
    Mesh m;
    m.points.push_back(Vec3(0, 0, radius));
    for (int j = 1; j < k; ++j) {
        const double th = M_PI * j / k;
        for (int i = 0; i < n; ++i) {
            const double ph = 2 * M_PI * i / n;
            m.points.push_back(radius * Vec3(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th)));
        }
    }
    m.points.push_back(Vec3(0, 0, -radius));
    const int south = static_cast<int>(m.points.size()) - 1;
    auto id = [n](int j, int i) { return 1 + (j - 1) * n + ((i % n + n) % n); };
    for (int i = 0; i < n; ++i) m.triangles.push_back(Tri{0, id(1, i), id(1, i + 1)});
    for (int j = 1; j + 1 < k; ++j)
        for (int i = 0; i < n; ++i) {
            m.triangles.push_back(Tri{id(j, i), id(j + 1, i), id(j + 1, i + 1)});
            m.triangles.push_back(Tri{id(j, i), id(j + 1, i + 1), id(j, i + 1)});
        }
    for (int i = 0; i < n; ++i) m.triangles.push_back(Tri{south, id(k - 1, i + 1), id(k - 1, i)});
    return m;
}

} // namespace fixtures
} // namespace vdb_isofit
