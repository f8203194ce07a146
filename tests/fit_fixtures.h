#pragma once
/// @file fit_fixtures.h
/// Small meshes and analytic LevelFields for the fitting-stage unit tests (project, relax, refine):
/// icospheres and tori as inputs, OpenVDB level-set spheres/shells as fields (an SDF grid is both phi and
/// distance: normalized already, < 0 inside).

#include "vdb_isofit/field.h"
#include "vdb_isofit/hierarchy.h"
#include "vdb_isofit/mesh.h"

#include <openvdb/openvdb.h>
#include <openvdb/tools/LevelSetSphere.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <utility>

namespace vdb_isofit::test {

/// Icosphere: icosahedron subdivided `subdiv` times, vertices on the sphere of `radius` at `centre`;
/// outward winding. F = 20 * 4^subdiv.
inline Mesh icosphere(int subdiv, double radius, const Vec3& centre = Vec3(0.0))
{
    const double t = (1.0 + std::sqrt(5.0)) / 2.0;
    std::vector<Vec3> p = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                           {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
    std::vector<Tri> f = {{0, 11, 5}, {0, 5, 1}, {0, 1, 7}, {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                          {11, 10, 2}, {10, 7, 6}, {7, 1, 8}, {3, 9, 4}, {3, 4, 2}, {3, 2, 6}, {3, 6, 8},
                          {3, 8, 9}, {4, 9, 5}, {2, 4, 11}, {6, 2, 10}, {8, 6, 7}, {9, 8, 1}};
    for (auto& q : p) q.normalize();
    for (int s = 0; s < subdiv; ++s) {
        std::map<std::pair<int, int>, int> mid;
        auto midpoint = [&](int a, int b) {
            const auto key = std::make_pair(std::min(a, b), std::max(a, b));
            auto it = mid.find(key);
            if (it != mid.end()) return it->second;
            Vec3 m = 0.5 * (p[a] + p[b]);
            m.normalize();
            p.push_back(m);
            return mid[key] = int(p.size()) - 1;
        };
        std::vector<Tri> g;
        for (const Tri& tri : f) {
            const int a = midpoint(tri[0], tri[1]), b = midpoint(tri[1], tri[2]), c = midpoint(tri[2], tri[0]);
            g.push_back({tri[0], a, c});
            g.push_back({tri[1], b, a});
            g.push_back({tri[2], c, b});
            g.push_back({a, b, c});
        }
        f.swap(g);
    }
    Mesh m;
    for (auto& q : p) m.points.push_back(centre + radius * q);
    m.triangles = f;
    return m;
}

/// Torus around z: major radius R, minor r, n x k quads split in two; outward winding.
inline Mesh torus_mesh(int n, int k, double R, double r)
{
    Mesh m;
    const double pi = 3.14159265358979323846;
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < k; ++j) {
            const double u = 2 * pi * i / n, v = 2 * pi * j / k;
            m.points.emplace_back((R + r * std::cos(v)) * std::cos(u), (R + r * std::cos(v)) * std::sin(u),
                                  r * std::sin(v));
        }
    auto id = [&](int i, int j) { return ((i % n + n) % n) * k + ((j % k + k) % k); };
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < k; ++j) {
            const int a = id(i, j), b = id(i + 1, j), c = id(i + 1, j + 1), d = id(i, j + 1);
            m.triangles.push_back({a, b, c});
            m.triangles.push_back({a, c, d});
        }
    return m;
}

/// Reverse the winding (normals point the other way).
inline Mesh flipped(Mesh m)
{
    for (Tri& t : m.triangles) std::swap(t[1], t[2]);
    return m;
}

/// LevelField of an SDF grid (used as both phi and distance).
inline LevelField field_of(openvdb::FloatGrid::Ptr sdf, double halfWidthVoxels, int level = 0)
{
    LevelField f;
    f.level = level;
    f.voxelSize = sdf->voxelSize()[0];
    f.phi = sdf;
    f.distance = sdf;
    f.bandWidth = halfWidthVoxels * f.voxelSize;
    return f;
}

/// Level-set sphere field: radius and voxel size in world units.
inline LevelField sphere_field(double radius, double voxelSize = 1.0, double halfWidthVoxels = 6.0)
{
    auto g = openvdb::tools::createLevelSetSphere<openvdb::FloatGrid>(
        float(radius), openvdb::Vec3f(0.0f), float(voxelSize), float(halfWidthVoxels));
    return field_of(g, halfWidthVoxels);
}

/// Dense SDF grid of an analytic function over the box [-extent, extent]^3 (world units).
template<typename F>
inline LevelField dense_field(F sdf, double extent, double voxelSize, double clampWidth)
{
    auto g = openvdb::FloatGrid::create(float(clampWidth));
    g->setTransform(openvdb::math::Transform::createLinearTransform(voxelSize));
    g->setGridClass(openvdb::GRID_LEVEL_SET);
    auto acc = g->getAccessor();
    const int n = int(std::ceil(extent / voxelSize));
    for (int i = -n; i <= n; ++i)
        for (int j = -n; j <= n; ++j)
            for (int k = -n; k <= n; ++k) {
                const double d = sdf(Vec3(i, j, k) * voxelSize);
                acc.setValue(openvdb::Coord(i, j, k), float(std::max(-clampWidth, std::min(clampWidth, d))));
            }
    return field_of(g, clampWidth / voxelSize);
}

/// Thick spherical shell (material between radii inner < outer) as a dense SDF field.
inline LevelField shell_field(double inner, double outer, double voxelSize = 1.0)
{
    return dense_field(
        [=](const Vec3& p) {
            const double r = p.length();
            return std::max(r - outer, inner - r);
        },
        outer + 6 * voxelSize, voxelSize, 8 * voxelSize);
}

/// Edges of leaf triangles that have a midpoint vertex (hanging nodes: a closed red-green mesh has none).
inline size_t hanging_vertices(const Hierarchy& h)
{
    size_t n = 0;
    for (const Tri& t : h.mesh().triangles)
        for (int e = 0; e < 3; ++e) n += h.midpoint(t[e], t[(e + 1) % 3]) >= 0 ? 1 : 0;
    return n;
}

} // namespace vdb_isofit::test
