/// @file distance.cpp
/// Narrow-band distance fields d^l (see distance.h for the methods and why Local is the default).

#include "vdb_isofit/distance.h"

#include "vdb_isofit/errors.h"

#include <openvdb/tools/FastSweeping.h>
#include <openvdb/tools/Morphology.h>
#include <openvdb/tools/SignedFloodFill.h>
#include <openvdb/tree/LeafManager.h>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/tick_count.h>

#include <algorithm>
#include <cmath>
#include <memory>

namespace vdb_isofit {

namespace {

using TreeT = openvdb::FloatTree;
using LeafT = TreeT::LeafNodeType;
using BoolLeafT = openvdb::BoolTree::LeafNodeType;
constexpr int DIM = int(LeafT::DIM);

inline openvdb::Index offset(int x, int y, int z) { return openvdb::Index((x << 6) | (y << 3) | z); }

/// The band grid: topology of `mask`, every voxel of its leaves (active or not) holding phi's value, so
/// that inactive voxels carry the right side of S^l.
openvdb::FloatGrid::Ptr band_grid(const openvdb::FloatGrid& phi, const openvdb::BoolTree& mask, float background)
{
    auto tree = std::make_shared<TreeT>(mask, background, openvdb::TopologyCopy());
    openvdb::tree::LeafManager<TreeT> leaves(*tree);
    leaves.foreach([&phi](LeafT& leaf, size_t) {
        auto acc = phi.getConstAccessor();
        const LeafT* src = acc.probeConstLeaf(leaf.origin());
        if (src) {
            for (openvdb::Index i = 0; i < LeafT::SIZE; ++i) leaf.setValueOnly(i, src->getValue(i));
        } else {
            const float v = acc.getValue(leaf.origin());
            for (openvdb::Index i = 0; i < LeafT::SIZE; ++i) leaf.setValueOnly(i, v);
        }
    });
    auto grid = openvdb::FloatGrid::create(tree);
    grid->setTransform(phi.transform().copy());
    return grid;
}

/// Clamp active values to +-band, set inactive ones to +-band by the side phi says, flood-fill tiles.
void finish_band(openvdb::FloatGrid& dist, const openvdb::FloatGrid& phi, float band)
{
    openvdb::tree::LeafManager<TreeT> leaves(dist.tree());
    leaves.foreach([&phi, band](LeafT& leaf, size_t) {
        auto acc = phi.getConstAccessor();
        for (openvdb::Index i = 0; i < LeafT::SIZE; ++i) {
            if (leaf.isValueOn(i)) {
                leaf.setValueOnly(i, std::clamp(leaf.getValue(i), -band, band));
            } else {
                const float p = acc.getValue(leaf.offsetToGlobalCoord(i));
                leaf.setValueOnly(i, p < 0.0f ? -band : band);
            }
        }
    });
    dist.tree().root().setBackground(band, /*updateChildNodes=*/false);
    openvdb::tools::signedFloodFill(dist.tree());
    dist.setGridClass(openvdb::GRID_LEVEL_SET);
}

} // namespace

const char* distance_method_name(DistanceMethod m)
{
    switch (m) {
    case DistanceMethod::Local: return "local";
    case DistanceMethod::NewtonBand: return "newton-band";
    case DistanceMethod::FastSweeping: return "fast-sweeping";
    }
    return "?";
}

openvdb::BoolTree::Ptr surface_band_mask(const openvdb::FloatGrid& phi, int dilation)
{
    std::vector<const LeafT*> leaves;
    phi.tree().getNodes(leaves);
    std::vector<std::unique_ptr<BoolLeafT>> out(leaves.size());
    // Grain 8 leaves: a mixed leaf costs ~3000 reads, a one-sided one ~400.
    tbb::parallel_for(tbb::blocked_range<size_t>(0, leaves.size(), 8), [&](const tbb::blocked_range<size_t>& r) {
        auto acc = phi.getConstAccessor();
        for (size_t n = r.begin(); n != r.end(); ++n) {
            const LeafT& L = *leaves[n];
            const openvdb::Coord o = L.origin();
            std::unique_ptr<BoolLeafT> m;
            auto mark = [&](openvdb::Index off) {
                if (!m) m = std::make_unique<BoolLeafT>(o, false);
                m->setValueOn(off);
            };
            bool anyIn = false, anyOut = false;
            for (openvdb::Index i = 0; i < LeafT::SIZE; ++i) (L.getValue(i) < 0.0f ? anyIn : anyOut) = true;
            if (anyIn && anyOut) {
                for (int x = 0; x < DIM; ++x)
                    for (int y = 0; y < DIM; ++y)
                        for (int z = 0; z < DIM; ++z) {
                            const openvdb::Index off = offset(x, y, z);
                            const bool in = L.getValue(off) < 0.0f;
                            const int c[3] = {x, y, z};
                            bool change = false;
                            for (int a = 0; a < 3 && !change; ++a)
                                for (int s = -1; s <= 1 && !change; s += 2) {
                                    int q[3] = {c[0], c[1], c[2]};
                                    q[a] += s;
                                    float v;
                                    if (q[a] >= 0 && q[a] < DIM) v = L.getValue(offset(q[0], q[1], q[2]));
                                    else v = acc.getValue(o + openvdb::Coord(q[0], q[1], q[2]));
                                    change = (v < 0.0f) != in;
                                }
                            if (change) mark(off);
                        }
            } else {
                // One-sided leaf: S^l can only cross its faces. Compare each face with the neighbour.
                const bool in = anyIn;
                for (int a = 0; a < 3; ++a)
                    for (int s = -1; s <= 1; s += 2) {
                        openvdb::Coord no = o;
                        no[a] += s * DIM;
                        const LeafT* N = acc.probeConstLeaf(no);
                        const int face = s < 0 ? 0 : DIM - 1, nface = s < 0 ? DIM - 1 : 0;
                        if (!N) {
                            if ((acc.getValue(no) < 0.0f) == in) continue;
                        }
                        for (int u = 0; u < DIM; ++u)
                            for (int w = 0; w < DIM; ++w) {
                                int c[3], q[3];
                                c[a] = face;
                                q[a] = nface;
                                c[(a + 1) % 3] = q[(a + 1) % 3] = u;
                                c[(a + 2) % 3] = q[(a + 2) % 3] = w;
                                const bool nin = N ? N->getValue(offset(q[0], q[1], q[2])) < 0.0f : !in;
                                if (nin != in) mark(offset(c[0], c[1], c[2]));
                            }
                    }
            }
            out[n] = std::move(m);
        }
    });
    auto mask = std::make_shared<openvdb::BoolTree>(false);
    for (auto& m : out)
        if (m) mask->addLeaf(m.release());  // serial, in leaf order: deterministic
    if (dilation > 0)
        openvdb::tools::dilateActiveValues(*mask, dilation, openvdb::tools::NN_FACE_EDGE_VERTEX,
                                           openvdb::tools::IGNORE_TILES);
    return mask;
}

LevelField build_distance_field(openvdb::FloatGrid::ConstPtr phi, int level, const DistanceOptions& options,
                                size_t* bandVoxels)
{
    if (!phi) throw InternalError("build_distance_field: no phi grid (a bug)");
    if (!(options.bandVoxels > 0.0) || options.bandVoxels > 64.0)
        throw OptionError("distance band width must be in (0, 64] voxels");
    if (options.sweeps < 1) throw OptionError("fast sweeping needs at least 1 sweep");
    LevelField f;
    f.level = level;
    f.voxelSize = phi->voxelSize()[0];
    f.phi = phi;
    f.bandWidth = options.bandVoxels * f.voxelSize;
    if (bandVoxels) *bandVoxels = 0;
    if (options.method == DistanceMethod::Local) return f;

    // Crossing voxels are within one voxel of S^l; a voxel within bandVoxels of S^l is within
    // ceil(bandVoxels) + 1 (Chebyshev) of a crossing voxel.
    const int dilation = int(std::ceil(options.bandVoxels)) + 1;
    const auto mask = surface_band_mask(*phi, dilation);
    const float band = float(f.bandWidth);
    openvdb::FloatGrid::Ptr dist;
    if (options.method == DistanceMethod::FastSweeping) {
        auto grid = band_grid(*phi, *mask, std::numeric_limits<float>::max());
        dist = openvdb::tools::sdfToSdf(*grid, 0.0f, options.sweeps);
        if (!dist) throw InternalError("fast sweeping returned no grid");
        dist->setTransform(phi->transform().copy());
    } else {
        dist = band_grid(*phi, *mask, band);
        LevelField local = f;  // distance == null: the sampler's local estimate
        openvdb::tree::LeafManager<TreeT> leaves(dist->tree());
        leaves.foreach([&local](LeafT& leaf, size_t) {
            const LevelField::Sampler smp(local);
            const auto& xf = local.phi->transform();
            for (auto it = leaf.beginValueOn(); it; ++it)
                it.setValue(float(smp.distance(xf.indexToWorld(it.getCoord()))));
        });
    }
    finish_band(*dist, *phi, band);
    dist->setName("distance_l" + std::to_string(level));
    if (bandVoxels) *bandVoxels = dist->activeVoxelCount();
    f.distance = dist;
    return f;
}

std::vector<LevelField> build_distance_fields(const std::vector<openvdb::FloatGrid::Ptr>& levels,
                                              const DistanceOptions& options, DistanceStats* stats)
{
    const tbb::tick_count t0 = tbb::tick_count::now();
    std::vector<LevelField> out;
    if (stats) {
        *stats = DistanceStats();
        stats->method = distance_method_name(options.method);
    }
    for (size_t l = 0; l < levels.size(); ++l) {
        const tbb::tick_count t1 = tbb::tick_count::now();
        size_t n = 0;
        out.push_back(build_distance_field(levels[l], int(l), options, &n));
        if (stats) {
            stats->bandVoxels.push_back(n);
            stats->seconds.push_back((tbb::tick_count::now() - t1).seconds());
        }
    }
    if (stats) stats->secondsTotal = (tbb::tick_count::now() - t0).seconds();
    return out;
}

} // namespace vdb_isofit
