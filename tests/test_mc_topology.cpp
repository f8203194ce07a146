// count_mc_surface (mc_topology.h) against the polygon mesh volumeToMesh builds from the same grid and
// iso-value: per component exactly the same vertices, edges and faces (so components and Euler
// characteristic), the same area and vertex bounds up to rounding. White noise (many ambiguous cells, holes
// where neighbours resolve a face differently), random activity, tiles next to leaves, level sets.
#include "helpers.h"

#include "vdb_isofit/mc_topology.h"
#include "vdb_isofit/pyramid.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>

#include <openvdb/tools/Prune.h>
#include <openvdb/tools/VolumeToMesh.h>

#include <algorithm>
#include <map>
#include <numeric>
#include <random>
#include <tuple>

#include <tbb/global_control.h>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

namespace {

/// Per component of a polygon mesh: V (used vertices), E (distinct edges), F, area (quads split along
/// 0-2, as volumeToMesh's quads are summed), bounds. Serial, by sorting edges: the reference.
std::vector<McComponent> mesh_components(const std::vector<openvdb::Vec3s>& points,
                                         const std::vector<openvdb::Vec4I>& quads,
                                         const std::vector<openvdb::Vec3I>& tris)
{
    std::vector<uint32_t> parent(points.size());
    std::iota(parent.begin(), parent.end(), 0u);
    auto find = [&](uint32_t a) {
        while (parent[a] != a) a = parent[a] = parent[parent[a]];
        return a;
    };
    std::vector<std::pair<uint32_t, uint32_t>> edges;
    std::vector<char> used(points.size(), 0);
    auto add = [&](const unsigned* v, int n) {
        for (int k = 0; k < n; ++k) {
            const uint32_t a = v[k], b = v[(k + 1) % n];
            used[a] = 1;
            const uint32_t ra = find(a), rb = find(b);
            if (ra != rb) parent[std::max(ra, rb)] = std::min(ra, rb);
            edges.emplace_back(std::min(a, b), std::max(a, b));
        }
    };
    for (const auto& q : quads) add(q.asPointer(), 4);
    for (const auto& t : tris) add(t.asPointer(), 3);
    std::sort(edges.begin(), edges.end());
    edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
    std::vector<int> comp(points.size(), -1);
    std::vector<McComponent> out;
    for (uint32_t v = 0; v < points.size(); ++v) {
        if (!used[v]) continue;
        const uint32_t r = find(v);
        if (comp[r] < 0) {
            comp[r] = int(out.size());
            out.emplace_back();
        }
        ++out[size_t(comp[r])].vertices;
        out[size_t(comp[r])].bounds.expand(openvdb::Vec3d(points[v]));
    }
    for (const auto& e : edges) ++out[size_t(comp[find(e.first)])].edges;
    auto area = [&](unsigned a, unsigned b, unsigned c) {
        const openvdb::Vec3d pa(points[a]), pb(points[b]), pc(points[c]);
        return 0.5 * (pb - pa).cross(pc - pa).length();
    };
    for (const auto& q : quads) {
        McComponent& c = out[size_t(comp[find(q[0])])];
        ++c.faces;
        c.area += area(q[0], q[1], q[2]) + area(q[0], q[2], q[3]);
    }
    for (const auto& t : tris) {
        McComponent& c = out[size_t(comp[find(t[0])])];
        ++c.faces;
        c.area += area(t[0], t[1], t[2]);
    }
    return out;
}

/// volumeToMesh's points are floats: a quad's area moves by up to ~1e-6 voxels^2 from rounding them
/// (measured at most 2.0e-6 per quad on these grids, 3e-5 relative on components above 0.1 voxels^2).
constexpr double kAreaRounding = 4e-6;  // largest relative area difference seen (printed by the first case)

struct Compared
{
    size_t components = 0;
    long euler = 0;
    long holeEdges = 0;  // 2E - 4F summed: non-zero when the mesh is not closed
};

/// Count g (unit transform) both ways and compare component by component (both list components in the
/// order of their first vertex in volumeToMesh's point order).
Compared compare_on(openvdb::FloatGrid& phi)
{
    Compared c;
    with_marching_cubes_input(phi, 0.0, [&](const openvdb::FloatGrid& g, double iso) {
        REQUIRE(g.transform().isIdentity());
        std::vector<openvdb::Vec3s> points;
        std::vector<openvdb::Vec3I> tris;
        std::vector<openvdb::Vec4I> quads;
        openvdb::tools::volumeToMesh(g, points, tris, quads, iso, 0.0, false);
        CHECK(tris.empty());
        const std::vector<McComponent> ref = mesh_components(points, quads, tris);
        const McSurface got = count_mc_surface(g, iso);
        CHECK(got.quads == quads.size());
        REQUIRE(got.components.size() == ref.size());
        for (size_t k = 0; k < ref.size(); ++k) {
            CAPTURE(k);
            CHECK(got.components[k].vertices == ref[k].vertices);
            CHECK(got.components[k].edges == ref[k].edges);
            CHECK(got.components[k].faces == ref[k].faces);
            // The reference sums the areas of volumeToMesh's float points, ours the same points in double,
            // both along each returned quad's 0-2 diagonal (a reversed quad's is v1-v3 of the cell order;
            // the other diagonal differs by up to 0.44% per component on noise, whose quads are far from
            // planar).
            CHECK(got.components[k].area == Approx(ref[k].area).epsilon(1e-5).margin(kAreaRounding * double(ref[k].faces)));
            for (int a = 0; a < 3; ++a) {
                CHECK(got.components[k].bounds.min()[a] == Approx(ref[k].bounds.min()[a]).margin(1e-4));
                CHECK(got.components[k].bounds.max()[a] == Approx(ref[k].bounds.max()[a]).margin(1e-4));
            }
            c.euler += long(ref[k].euler());
            c.holeEdges += 2 * ref[k].edges - 4 * ref[k].faces;
        }
        c.components = ref.size();
    });
    return c;
}

/// White noise in [-1, 1) on [lo, hi)^3 (all active), the class given; integers -2..2 when `integer`
/// (samples exactly at 0: the shifted iso-value).
openvdb::FloatGrid::Ptr noise(unsigned seed, int lo, int hi, bool integer, openvdb::GridClass cls,
                              double activeFraction = 1.0)
{
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(-1.0f, 1.0f);
    std::uniform_int_distribution<int> n(-2, 2);
    std::uniform_real_distribution<double> a(0.0, 1.0);
    auto g = openvdb::FloatGrid::create(cls == openvdb::GRID_LEVEL_SET ? 1.0f : 1.0f);
    g->setGridClass(cls);
    auto acc = g->getAccessor();
    for (int i = lo; i < hi; ++i)
        for (int j = lo; j < hi; ++j)
            for (int k = lo; k < hi; ++k) {
                acc.setValue({i, j, k}, integer ? float(n(rng)) : u(rng));
                if (a(rng) >= activeFraction) acc.setValueOff({i, j, k});
            }
    return g;
}

} // namespace

TEST_CASE("count_mc_surface: exactly the polygon mesh's V, E, F per component on random grids", "[mc_topology]")
{
    SECTION("white noise, density and level-set classes, real and integer values")
    {
        long holes = 0;
        for (unsigned seed = 1; seed <= 6; ++seed)
            for (bool integer : {false, true})
                for (auto cls : {openvdb::GRID_FOG_VOLUME, openvdb::GRID_LEVEL_SET}) {
                    CAPTURE(seed, integer, int(cls));
                    auto g = noise(seed, -9, 13, integer, cls);
                    const Compared c = compare_on(*g);
                    CHECK(c.components > 10);
                    holes += c.holeEdges;
                }
        // OpenVDB's ambiguous-face correction keeps white noise closed (measured): E = 2F here.
        CHECK(holes == 0);
    }
    SECTION("random activity: OpenVDB's rule for sign changes between inactive voxels")
    {
        long holes = 0;
        for (unsigned seed = 11; seed <= 16; ++seed) {
            CAPTURE(seed);
            auto g = noise(seed, 0, 24, false, seed % 2 ? openvdb::GRID_FOG_VOLUME : openvdb::GRID_LEVEL_SET, 0.5);
            holes += compare_on(*g).holeEdges;
        }
        // sign changes between inactive voxels leave holes at the rim of the marked cells: E != 2F there,
        // so the per-face edge count is exercised
        CHECK(holes != 0);
    }
    SECTION("tiles next to leaves: active and inactive tiles, both signs")
    {
        for (unsigned seed = 21; seed <= 24; ++seed) {
            CAPTURE(seed);
            auto g = openvdb::FloatGrid::create(1.0f);
            g->setGridClass(seed % 2 ? openvdb::GRID_FOG_VOLUME : openvdb::GRID_LEVEL_SET);
            // A 64^3 block of tiles (an 8-voxel checkerboard of inside/outside, active on one parity),
            // with noise leaves cut into it.
            auto acc = g->getAccessor();
            for (int i = 0; i < 64; i += 8)
                for (int j = 0; j < 64; j += 8)
                    for (int k = 0; k < 64; k += 8) {
                        const int par = (i + j + k) / 8;
                        g->tree().addTile(1, openvdb::Coord(i, j, k), par % 3 == 0 ? -1.0f : 1.0f, par % 2 == 0);
                    }
            std::mt19937 rng(seed);
            std::uniform_real_distribution<float> u(-1.0f, 1.0f);
            std::uniform_int_distribution<int> pick(0, 7);
            for (int n = 0; n < 40; ++n) {
                const openvdb::Coord o(8 * pick(rng), 8 * pick(rng), 8 * pick(rng));
                for (int i = 0; i < 8; ++i)
                    for (int j = 0; j < 8; ++j)
                        for (int k = 0; k < 8; ++k)
                            if (u(rng) > -0.6f) acc.setValue(o + openvdb::Coord(i, j, k), u(rng));
            }
            compare_on(*g);
        }
    }
    SECTION("level sets and fog volumes of the test shapes (closed surfaces: Euler as the shapes')")
    {
        for (ShapeKind k : {ShapeKind::Sphere, ShapeKind::Torus, ShapeKind::HollowSphere, ShapeKind::Vessel}) {
            const TestShape shape = standard_shape(k, 48);
            for (bool fog : {false, true}) {
                CAPTURE(shape.name, fog);
                auto g = fog ? make_fog_grid(shape, 1.0) : make_level_set_grid(shape, 1.0);
                // as the pyramid sees it: normalized phi (density class kept for fog)
                Volume vol = make_volume(g, fog ? VolumeOptions{"", 500.0} : VolumeOptions{});
                openvdb::FloatGrid::Ptr phi = vol.phi->deepCopy();
                phi->setTransform(openvdb::math::Transform::createLinearTransform(1.0));
                const Compared c = compare_on(*phi);
                CHECK(long(c.components) == shape.components);
                CHECK(c.euler == shape.eulerCharacteristic);
                CHECK(c.holeEdges == 0);
            }
        }
    }
}

TEST_CASE("surface_topology: areas in voxels^2 of the level, bounds in world units, any voxel size", "[mc_topology]")
{
    for (double h : {0.005, 1.0, 3.7}) {
        CAPTURE(h);
        const TestShape shape = standard_shape(ShapeKind::Sphere, 40, h);
        Volume vol = make_volume(make_level_set_grid(shape, h));
        const SurfaceTopology t = surface_topology(*vol.phi, h);
        CHECK(t.components == 1);
        CHECK(t.eulerCharacteristic == 2);
        CHECK(t.specks == 0);
        // the bounds are those of the sphere within a voxel
        for (int a = 0; a < 3; ++a) {
            CHECK(t.bounds.min()[a] == Approx(shape.bounds.min()[a]).margin(h));
            CHECK(t.bounds.max()[a] == Approx(shape.bounds.max()[a]).margin(h));
        }
    }
}

namespace {

/// The guard as it was computed before mc_topology (main at ed939dc): volumeToMesh's polygons through
/// marching_cubes(), V, E, F, world area and world bounds per component by union-find and an edge sort,
/// the same speck rule (areas in voxels^2 of phi's level: world area / h^2).
SurfaceTopology mesh_based_topology(const openvdb::FloatGrid& phi, const PyramidOptions& options)
{
    const IsoPolygons mc = marching_cubes(phi, 0.0);
    const std::vector<McComponent> comps = mesh_components(mc.points, mc.quads, mc.triangles);
    SurfaceTopology topo;
    topo.triangles = mc.triangles.size() + 2 * mc.quads.size();
    if (comps.empty()) return topo;
    const double h = phi.voxelSize()[0];
    double maxArea = 0.0, totalArea = 0.0;
    for (const McComponent& c : comps) {
        maxArea = std::max(maxArea, c.area / (h * h));
        totalArea += c.area / (h * h);
    }
    const double minArea = std::max(options.speckAreaFraction * totalArea, options.speckMinArea);
    for (const McComponent& c : comps) {
        if (c.area / (h * h) < minArea && c.area / (h * h) < maxArea) {
            ++topo.specks;
            continue;
        }
        ++topo.components;
        topo.eulerCharacteristic += int(c.euler());
        topo.bounds.expand(c.bounds);
    }
    return topo;
}

void check_same_topology(openvdb::FloatGrid& phi, const PyramidOptions& options = {})
{
    const SurfaceTopology ref = mesh_based_topology(phi, options);
    const SurfaceTopology got = surface_topology(phi, phi.voxelSize()[0], options);
    CHECK(got.components == ref.components);
    CHECK(got.eulerCharacteristic == ref.eulerCharacteristic);
    CHECK(got.specks == ref.specks);
    CHECK(got.triangles == ref.triangles);
    // world bounds: ref from float world points, ours from double index points mapped once
    const double h = phi.voxelSize()[0];
    for (int a = 0; a < 3; ++a) {
        const double tol = 1e-5 * h + 1e-6 * std::abs(ref.bounds.max()[a]) + 1e-6 * std::abs(ref.bounds.min()[a]);
        CHECK(got.bounds.min()[a] == Approx(ref.bounds.min()[a]).margin(tol));
        CHECK(got.bounds.max()[a] == Approx(ref.bounds.max()[a]).margin(tol));
    }
}

bool same_surface(const McSurface& a, const McSurface& b)
{
    if (a.quads != b.quads || a.components.size() != b.components.size()) return false;
    for (size_t k = 0; k < a.components.size(); ++k) {
        const McComponent &x = a.components[k], &y = b.components[k];
        if (x.vertices != y.vertices || x.edges != y.edges || x.faces != y.faces || x.area != y.area ||
            x.bounds.min() != y.bounds.min() || x.bounds.max() != y.bounds.max())
            return false;
    }
    return true;
}

} // namespace

TEST_CASE("surface_topology equals the mesh-based guard: tori, spheres, shells, noise at voxels 0.005, 1, 3.7",
          "[mc_topology]")
{
    for (double h : {0.005, 1.0, 3.7}) {
        for (ShapeKind k : {ShapeKind::Sphere, ShapeKind::Torus, ShapeKind::HollowSphere, ShapeKind::Vessel,
                            ShapeKind::Blob}) {
            const TestShape shape = standard_shape(k, 40, h);
            for (bool fog : {false, true}) {
                CAPTURE(h, shape.name, fog);
                Volume vol = make_volume(fog ? make_fog_grid(shape, h) : make_level_set_grid(shape, h),
                                         fog ? VolumeOptions{"", 500.0} : VolumeOptions{});
                check_same_topology(*vol.phi);
                if (k != ShapeKind::Blob) {
                    const SurfaceTopology t = surface_topology(*vol.phi, h);
                    CHECK(t.components == shape.components);
                    CHECK(t.eulerCharacteristic == shape.eulerCharacteristic);
                }
            }
        }
        // White noise: hundreds of small components around the speck thresholds (both rules exercised).
        for (unsigned seed = 31; seed <= 34; ++seed)
            for (auto cls : {openvdb::GRID_FOG_VOLUME, openvdb::GRID_LEVEL_SET}) {
                CAPTURE(h, seed, int(cls));
                auto g = noise(seed, -9, 13, seed % 2 == 0, cls);
                g->setTransform(openvdb::math::Transform::createLinearTransform(h));
                PyramidOptions po;
                // Only the absolute rule, at a few cells' worth of voxels^2: noise has components on both sides
                // of it (the 0.1% rule would keep only the largest here).
                po.speckAreaFraction = 0.0;
                po.speckMinArea = 1.0;
                check_same_topology(*g, po);
                const SurfaceTopology t = surface_topology(*g, h, po);
                CHECK(t.specks > 0);
                CHECK(t.components > 1);
            }
    }
}

TEST_CASE("count_mc_surface is identical for 1 and 2 threads", "[mc_topology][threads]")
{
    auto count = [](const openvdb::FloatGrid& g, int threads) {
        tbb::global_control gc(tbb::global_control::max_allowed_parallelism, size_t(threads));
        return count_mc_surface(g, 0.0);
    };
    for (unsigned seed = 41; seed <= 43; ++seed) {
        CAPTURE(seed);
        auto g = noise(seed, -20, 28, false, openvdb::GRID_LEVEL_SET);
        CHECK(same_surface(count(*g, 1), count(*g, 2)));
    }
    const TestShape shape = standard_shape(ShapeKind::Torus, 64, 3.7);
    Volume vol = make_volume(make_level_set_grid(shape, 3.7));
    const McSurface one = count(*vol.phi, 1);
    CHECK(one.components.size() == 1);
    CHECK(same_surface(one, count(*vol.phi, 2)));
}
