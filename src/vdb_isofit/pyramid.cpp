/// @file pyramid.cpp
/// Max-dilation pyramid (paper eq. 2) on the sparse tree; see pyramid.h for conventions and alignment.
///
/// Parallel idiom: "pull". The coarse topology is made serially (one touchLeaf per fine leaf or leaf-sized
/// tile, one fill per larger tile: cheap, O(nodes)), then every coarse leaf computes its 512 voxels from
/// the (at most 8) fine leaves under it, in parallel over coarse leaves. Every coarse voxel is a pure
/// function of fine data, so the result is the same for any thread count and nothing needs merging.

#include "vdb_isofit/pyramid.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/mc_topology.h"
#include "vdb_isofit/volume.h"

#include <openvdb/tools/Prune.h>
#include <openvdb/tree/LeafManager.h>

#include <tbb/parallel_for.h>
#include <tbb/tick_count.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <sstream>

namespace vdb_isofit {

namespace {

using TreeT = openvdb::FloatTree;
using LeafT = TreeT::LeafNodeType;
static_assert(LeafT::DIM == 8, "the pull step assumes 8^3 leaves");

openvdb::Coord half(const openvdb::Coord& c) { return openvdb::Coord(c.x() / 2, c.y() / 2, c.z() / 2); }

} // namespace

openvdb::math::Transform::Ptr level_transform(const openvdb::math::Transform& level0, int level)
{
    auto t = level0.copy();
    if (level <= 0) return t;
    const double s = std::ldexp(1.0, level);
    // world = M0(2^l i + (2^l - 1)/2): pre-operations apply to index space, the last one first.
    t->preTranslate(openvdb::Vec3d(0.5 * (s - 1.0)));
    t->preScale(s);
    return t;
}

openvdb::FloatGrid::Ptr max_dilate(const openvdb::FloatGrid& fine)
{
    const TreeT& ftree = fine.tree();
    const float bg = ftree.background();
    auto coarse = openvdb::FloatGrid::create(bg);
    {
        auto t = fine.transform().copy();
        t->preTranslate(openvdb::Vec3d(0.5));  // coarse i -> fine 2i + 0.5 (centre of the block)
        t->preScale(2.0);
        coarse->setTransform(t);
    }
    coarse->setGridClass(fine.getGridClass());
    coarse->setName(fine.getName());
    TreeT& ctree = coarse->tree();

    // 1. Topology (serial). Tiles bigger than a leaf map to coarse tiles (uniform blocks reduce to their
    //    value); leaf-sized tiles and leaves map to a 4^3 part of a coarse leaf, filled in step 2.
    // The iterator stops above the leaves: visiting every leaf voxel only to skip it took half of
    // max_dilate on the dense 256^3 vessel (16.7M voxels).
    auto it = ftree.cbeginValueAll();
    it.setMaxDepth(TreeT::ValueAllCIter::LEAF_DEPTH - 1);
    for (; it; ++it) {
        if (!it.isValueOn() && *it == bg) continue;  // plain background
        openvdb::CoordBBox b;
        it.getBoundingBox(b);
        if (b.dim().x() <= int(LeafT::DIM)) {
            ctree.touchLeaf(half(b.min()));
        } else {
            const openvdb::CoordBBox cb(half(b.min()), half(b.max() + openvdb::Coord(1)) - openvdb::Coord(1));
            ctree.fill(cb, *it, it.isValueOn());
        }
    }
    for (auto it = ftree.cbeginLeaf(); it; ++it) ctree.touchLeaf(half(it->origin()));

    // 2. Values (parallel over coarse leaves, grain 1 leaf: each leaf is 4096 fine reads).
    openvdb::tree::LeafManager<TreeT> leaves(ctree);
    tbb::parallel_for(leaves.leafRange(1), [&](const openvdb::tree::LeafManager<TreeT>::LeafRange& range) {
        openvdb::FloatGrid::ConstAccessor acc = fine.getConstAccessor();
        for (auto leafIt = range.begin(); leafIt; ++leafIt) {
            LeafT& cl = *leafIt;
            const openvdb::Coord O = cl.origin();
            for (int s = 0; s < 8; ++s) {
                const int sx = (s >> 2) & 1, sy = (s >> 1) & 1, sz = s & 1;
                const openvdb::Coord F(2 * O.x() + 8 * sx, 2 * O.y() + 8 * sy, 2 * O.z() + 8 * sz);
                const LeafT* fl = acc.probeConstLeaf(F);
                const float tileValue = fl ? 0.0f : acc.getValue(F);
                const bool tileOn = fl ? false : acc.isValueOn(F);
                for (int x = 0; x < 4; ++x)
                    for (int y = 0; y < 4; ++y)
                        for (int z = 0; z < 4; ++z) {
                            const openvdb::Index coff = openvdb::Index(((4 * sx + x) << 6) | ((4 * sy + y) << 3) | (4 * sz + z));
                            if (!fl) {
                                cl.setValueOnly(coff, tileValue);
                                cl.setActiveState(coff, tileOn);
                                continue;
                            }
                            float m = std::numeric_limits<float>::max();
                            bool on = false;
                            for (int d = 0; d < 8; ++d) {
                                const openvdb::Index foff = openvdb::Index(((2 * x + ((d >> 2) & 1)) << 6) |
                                                                           ((2 * y + ((d >> 1) & 1)) << 3) |
                                                                           (2 * z + (d & 1)));
                                m = std::min(m, fl->getValue(foff));
                                on = on || fl->isValueOn(foff);
                            }
                            cl.setValueOnly(coff, m);
                            cl.setActiveState(coff, on);
                        }
            }
        }
    });
    // Uniform coarse leaves become tiles (exact, tolerance 0): the tree stays as sparse as the input.
    openvdb::tools::prune(ctree);
    return coarse;
}

SurfaceTopology surface_topology(openvdb::FloatGrid& phi, double h0, const PyramidOptions& options)
{
    (void)h0;
    // As OpenVDB's mesher sees the input (ambiguous cells resolved on the density's side for fog inputs):
    // the guard compares against the topology a user's marching cubes gives. Counted from the cells
    // (mc_topology.h), not meshed: the same V, E, F per component as the polygon mesh.
    McSurface mc;
    with_marching_cubes_input(phi, 0.0, [&](const openvdb::FloatGrid& g, double iso) { mc = count_mc_surface(g, iso); });
    SurfaceTopology topo;
    topo.triangles = 2 * mc.quads;
    if (mc.components.empty()) return topo;

    // Areas come in voxels^2 of this level (index units: phi's voxels are cubic, volume.h), so the speck
    // threshold compares them as they are; bounds come in index space and are mapped to world once below.
    // Significant = at least speckAreaFraction of the whole surface (the benchmark's 0.1% rule) and at
    // least speckMinArea voxels^2 of this level; the largest component always counts.
    double maxArea = 0.0, totalArea = 0.0;
    for (const McComponent& c : mc.components) {
        maxArea = std::max(maxArea, c.area);
        totalArea += c.area;
    }
    const double minArea = std::max(options.speckAreaFraction * totalArea, options.speckMinArea);
    for (const McComponent& c : mc.components) {
        if (c.area < minArea && c.area < maxArea) {
            ++topo.specks;
            continue;
        }
        ++topo.components;
        topo.eulerCharacteristic += int(c.euler());
        const openvdb::BBoxd& b = c.bounds;
        for (int k = 0; k < 8; ++k)
            topo.bounds.expand(phi.transform().indexToWorld(openvdb::Vec3d(
                (k & 1) ? b.max()[0] : b.min()[0], (k & 2) ? b.max()[1] : b.min()[1], (k & 4) ? b.max()[2] : b.min()[2])));
    }
    return topo;
}

Pyramid build_pyramid(openvdb::FloatGrid::Ptr phi0, const PyramidOptions& options)
{
    if (!phi0) throw InternalError("build_pyramid: no level-0 grid (a bug)");
    if (options.levels < 0 || options.levels > 16)
        throw OptionError("--levels must be between 1 and 16 (or 0 for automatic), got " +
                          std::to_string(options.levels));
    if (options.maxLevels < 1 || options.maxLevels > 16)
        throw OptionError("maximum pyramid levels must be between 1 and 16");
    if (options.minVoxelsAcross < 1) throw OptionError("minimum voxels across the object must be >= 1");
    if (!(options.speckAreaFraction >= 0.0 && options.speckAreaFraction <= 1.0) || !(options.speckMinArea >= 0.0))
        throw OptionError("speck thresholds must be a fraction in [0,1] and an area >= 0");

    const tbb::tick_count t0 = tbb::tick_count::now();
    Pyramid pyr;
    PyramidStats& st = pyr.stats;
    const double h0 = phi0->voxelSize()[0];
    const openvdb::math::Transform& xform0 = phi0->transform();
    pyr.levels.push_back(phi0);

    auto add_level = [&](openvdb::FloatGrid::Ptr g) {
        // Transforms come from level 0 directly (no accumulated rounding through repeated pre-scales).
        g->setTransform(level_transform(xform0, int(pyr.levels.size())));
        pyr.levels.push_back(g);
    };

    if (options.levels > 0) {
        st.automatic = false;
        for (int l = 1; l < options.levels; ++l) add_level(max_dilate(*pyr.levels.back()));
        st.sizeLimit = options.levels;
        st.reason = "levels given (--levels " + std::to_string(options.levels) + ")";
    } else {
        st.automatic = true;
        const tbb::tick_count g0 = tbb::tick_count::now();
        SurfaceTopology topo0;
        openvdb::BBoxd bounds;
        if (options.topologyGuard) {
            topo0 = surface_topology(*phi0, h0, options);
            st.topology.push_back(topo0);
            bounds = topo0.bounds;
        } else {
            bounds = phi0->transform().indexToWorld(phi0->evalActiveVoxelBoundingBox());
        }
        st.secondsGuard += (tbb::tick_count::now() - g0).seconds();
        const openvdb::Vec3d ext = bounds.extents();
        const double across = std::min({ext[0], ext[1], ext[2]});
        int limit = 1;
        while (limit < options.maxLevels && across / (std::ldexp(1.0, limit) * h0) >= options.minVoxelsAcross)
            ++limit;
        st.sizeLimit = limit;
        std::ostringstream why;
        for (int l = 1; l < limit; ++l) {
            auto g = max_dilate(*pyr.levels.back());
            if (options.topologyGuard) {
                const tbb::tick_count g1 = tbb::tick_count::now();
                g->setTransform(level_transform(xform0, l));
                const SurfaceTopology t = surface_topology(*g, h0, options);
                st.secondsGuard += (tbb::tick_count::now() - g1).seconds();
                if (t.components != topo0.components || t.eulerCharacteristic != topo0.eulerCharacteristic) {
                    st.refusedByGuard = limit - l;
                    why << "topology guard: level " << l << " has " << t.components << " component(s), Euler "
                        << t.eulerCharacteristic << " vs level 0's " << topo0.components << ", "
                        << topo0.eulerCharacteristic << "; refused " << st.refusedByGuard << " level(s)";
                    break;
                }
                st.topology.push_back(t);
            }
            add_level(g);
        }
        if (st.refusedByGuard == 0) {
            why << "size rule: " << limit << " level(s) keep >= " << options.minVoxelsAcross
                << " voxels across the object's smallest side (" << across << " world units)";
            if (limit == options.maxLevels) why << ", capped at " << options.maxLevels;
        }
        st.reason = why.str();
    }
    st.levels = int(pyr.levels.size());
    for (size_t l = 0; l < pyr.levels.size(); ++l) {
        st.activeVoxels.push_back(pyr.levels[l]->activeVoxelCount());
        st.voxelSize.push_back(pyr.levels[l]->voxelSize()[0]);
    }
    st.seconds = (tbb::tick_count::now() - t0).seconds();
    return pyr;
}

} // namespace vdb_isofit
