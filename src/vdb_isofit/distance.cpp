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
#include <array>
#include <limits>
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

/// The 3x3x3 leaves around a leaf: a voxel at local coordinates in [-8, 16) per axis is one pointer and
/// one offset away, so a voxel's 26 neighbours cost no accessor walks (the transfer reads 26 per voxel).
template<typename LeafType>
struct LeafBlock
{
    std::array<const LeafType*, 27> leaves{};

    template<typename AccT>
    void fetch(AccT& acc, const openvdb::Coord& origin)
    {
        int i = 0;
        for (int dx = -1; dx <= 1; ++dx)
            for (int dy = -1; dy <= 1; ++dy)
                for (int dz = -1; dz <= 1; ++dz)
                    leaves[size_t(i++)] = acc.probeConstLeaf(origin.offsetBy(dx * DIM, dy * DIM, dz * DIM));
    }
    const LeafType* at(int x, int y, int z, openvdb::Index& off) const
    {
        off = offset(x & 7, y & 7, z & 7);
        return leaves[size_t(((x + DIM) >> 3) * 9 + ((y + DIM) >> 3) * 3 + ((z + DIM) >> 3))];
    }
};

using IntTreeT = openvdb::Int32Tree;
using IntLeafT = IntTreeT::LeafNodeType;

/// A crossing voxel's surface foot: index-space position and unit world normal.
struct Foot
{
    openvdb::Vec3d index;
    openvdb::Vec3d normal;
};

/// FootTransfer (see distance.h). `local` is the level without a distance grid (its sampler walks phi).
openvdb::FloatGrid::Ptr foot_transfer_band(const LevelField& local, int dilation, float band)
{
    const openvdb::FloatGrid& phi = *local.phi;
    const openvdb::math::MapBase::ConstPtr map = phi.transform().baseMap();
    const double h = local.voxelSize;
    // Cumulative layer masks: layers[k] holds the voxels within Chebyshev distance k of a crossing voxel.
    std::vector<openvdb::BoolTree::Ptr> layers(size_t(dilation) + 1);
    layers[0] = surface_band_mask(phi, 0);
    for (size_t k = 1; k < layers.size(); ++k) {
        layers[k] = std::make_shared<openvdb::BoolTree>(*layers[k - 1]);
        openvdb::tools::dilateActiveValues(*layers[k], 1, openvdb::tools::NN_FACE_EDGE_VERTEX,
                                           openvdb::tools::IGNORE_TILES);
    }
    const openvdb::BoolTree& full = *layers.back();
    openvdb::FloatGrid::Ptr dist = band_grid(phi, full, band); // values: phi (its sign) until overwritten
    // Every band voxel names its foot by an index into `feet` (-1: none). 4 bytes per voxel rather than a
    // foot and a normal each (24): the trees' fresh pages cost more than the lookups on this machine.
    IntTreeT ref(full, -1, -1, openvdb::TopologyCopy());
    // Index-space differences to world: the (constant) Jacobian's columns.
    const openvdb::Vec3d J[3] = {map->applyJacobian(openvdb::Vec3d(1, 0, 0)),
                                 map->applyJacobian(openvdb::Vec3d(0, 1, 0)),
                                 map->applyJacobian(openvdb::Vec3d(0, 0, 1))};

    // Layer 0: the Newton walk (within a voxel of S^l here, so it converges in a few steps). Feet are
    // numbered in leaf order, then voxel order: the same numbers for any thread count.
    std::vector<const BoolLeafT*> crossing;
    layers[0]->getNodes(crossing);
    std::vector<size_t> first(crossing.size() + 1, 0);
    for (size_t n = 0; n < crossing.size(); ++n) first[n + 1] = first[n] + crossing[n]->onVoxelCount();
    if (first.back() > size_t(std::numeric_limits<int32_t>::max()))
        throw InternalError("foot transfer: more than 2^31 crossing voxels at one level");
    std::vector<Foot> feet(first.back());
    tbb::parallel_for(tbb::blocked_range<size_t>(0, crossing.size(), 4), [&](const tbb::blocked_range<size_t>& r) {
        const LevelField::Sampler smp(local);
        for (size_t n = r.begin(); n != r.end(); ++n) {
            const BoolLeafT& m = *crossing[n];
            LeafT* d = dist->tree().probeLeaf(m.origin());
            IntLeafT* rl = ref.probeLeaf(m.origin());
            size_t idx = first[n];
            for (auto it = m.cbeginValueOn(); it; ++it, ++idx) {
                const openvdb::Index i = it.pos();
                const openvdb::Coord c = m.offsetToGlobalCoord(i);
                const Vec3 w = map->applyMap(c.asVec3d());
                const bool inside = d->getValue(i) < 0.0f;
                Vec3 foot;
                if (!smp.surfaceFoot(w, 2.0 * h, foot)) {
                    d->setValueOnly(i, inside ? -band : band);  // flat field: no foot to pass on
                    continue;
                }
                d->setValueOnly(i, float((inside ? -1.0 : 1.0) * (w - foot).length()));
                const Vec3 g = smp.phiGradient(foot);
                const double gl = g.length();
                if (!(gl > 0.0)) continue;
                feet[idx] = Foot{map->applyInverseMap(foot), g / gl};
                rl->setValueOnly(i, int32_t(idx));
            }
        }
    });
    // Layers 1..D: each voxel takes the nearest foot among its 26 neighbours of the layers before. A pass
    // reads only voxels of earlier layers and writes only its own layer's, so it has no races and its
    // result does not depend on the order of the leaves.
    for (size_t k = 1; k < layers.size(); ++k) {
        std::vector<const BoolLeafT*> leaves;
        layers[k]->getNodes(leaves);
        const openvdb::BoolTree& prev = *layers[k - 1];
        tbb::parallel_for(tbb::blocked_range<size_t>(0, leaves.size(), 4), [&](const tbb::blocked_range<size_t>& r) {
            openvdb::tree::ValueAccessor<const openvdb::BoolTree> prevAcc(prev);
            openvdb::tree::ValueAccessor<const IntTreeT> refAcc(ref);
            LeafBlock<BoolLeafT> pb;
            LeafBlock<IntLeafT> rb;
            int32_t pad[DIM + 2][DIM + 2][DIM + 2];
            for (size_t n = r.begin(); n != r.end(); ++n) {
                const BoolLeafT& m = *leaves[n];
                const openvdb::Coord o = m.origin();
                // This leaf's voxels of layer k: in layers[k], not in layers[k - 1].
                BoolLeafT::NodeMaskType layer = m.getValueMask();
                if (const BoolLeafT* here = prevAcc.probeConstLeaf(o)) layer -= here->getValueMask();
                if (layer.isOff()) continue;
                pb.fetch(prevAcc, o);
                rb.fetch(refAcc, o);
                // The earlier layers' feet around this leaf, -1 elsewhere, gathered once: a layer is a thin
                // shell, so a leaf holds ~100 of its voxels, and 26 reads each through the leaf pointers cost
                // more than these 1000.
                for (int x = -1; x <= DIM; ++x)
                    for (int y = -1; y <= DIM; ++y)
                        for (int z = -1; z <= DIM; ++z) {
                            openvdb::Index off;
                            const BoolLeafT* pm = pb.at(x, y, z, off);
                            pad[x + 1][y + 1][z + 1] =
                                pm && pm->isValueOn(off) ? rb.at(x, y, z, off)->getValue(off) : int32_t(-1);
                        }
                LeafT* d = dist->tree().probeLeaf(o);
                IntLeafT* rl = ref.probeLeaf(o);
                for (auto it = layer.beginOn(); it; ++it) {
                    const openvdb::Index i = it.pos();
                    const int x = int(i >> 6) + 1, y = int((i >> 3) & 7) + 1, z = int(i & 7) + 1;
                    const openvdb::Vec3d p = m.offsetToGlobalCoord(i).asVec3d();
                    double best = std::numeric_limits<double>::infinity();
                    openvdb::Vec3d bestWorld(0.0);
                    int32_t bestRef = -1;
                    int32_t seen = -1;  // neighbours mostly share feet: skip a repeat of the last one
                    for (int dx = -1; dx <= 1; ++dx)
                        for (int dy = -1; dy <= 1; ++dy)
                            for (int dz = -1; dz <= 1; ++dz) {
                                const int32_t fr = pad[x + dx][y + dy][z + dz];
                                if (fr < 0 || fr == seen) continue;  // (the voxel itself is -1: layer k)
                                seen = fr;
                                const openvdb::Vec3d rel = feet[size_t(fr)].index - p;  // q - p, index space
                                const openvdb::Vec3d wv = J[0] * rel[0] + J[1] * rel[1] + J[2] * rel[2];
                                const double d2 = wv.lengthSqr();
                                if (d2 < best || (d2 == best && fr < bestRef)) {
                                    best = d2;
                                    bestWorld = wv;
                                    bestRef = fr;
                                }
                            }
                    const bool inside = d->getValue(i) < 0.0f;
                    if (bestRef < 0) {
                        d->setValueOnly(i, inside ? -band : band);
                        continue;
                    }
                    // The distance from the foot's tangent plane: exact for a plane wherever the foot lies
                    // on it, and on a curved surface its error is d/R times that of the distance to the foot
                    // itself (lateral offset t: ~t^2 d / 2R^2 against ~t^2 / 2d).
                    const double plane = std::abs(bestWorld.dot(feet[size_t(bestRef)].normal));
                    d->setValueOnly(i, float(inside ? -plane : plane));
                    rl->setValueOnly(i, bestRef);
                }
            }
        });
    }
    return dist;
}

} // namespace

const char* distance_method_name(DistanceMethod m)
{
    switch (m) {
    case DistanceMethod::Local: return "local";
    case DistanceMethod::NewtonBand: return "newton-band";
    case DistanceMethod::FootTransfer: return "foot-transfer";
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
    const float band = float(f.bandWidth);
    openvdb::FloatGrid::Ptr dist;
    if (options.method == DistanceMethod::FootTransfer && phi->transform().isLinear()) {
        LevelField local = f;  // distance == null: the sampler's local estimate
        dist = foot_transfer_band(local, dilation, band);
    } else if (options.method == DistanceMethod::FastSweeping) {
        const auto mask = surface_band_mask(*phi, dilation);
        auto grid = band_grid(*phi, *mask, std::numeric_limits<float>::max());
        dist = openvdb::tools::sdfToSdf(*grid, 0.0f, options.sweeps);
        if (!dist) throw InternalError("fast sweeping returned no grid");
        dist->setTransform(phi->transform().copy());
    } else {
        const auto mask = surface_band_mask(*phi, dilation);
        dist = band_grid(*phi, *mask, band);
        LevelField local = f;  // distance == null: the sampler's local estimate
        openvdb::tree::LeafManager<TreeT> leaves(dist->tree());
        leaves.foreach([&local](LeafT& leaf, size_t) {
            const LevelField::Sampler smp(local);
            const auto& xf = local.phi->transform();
            for (auto it = leaf.beginValueOn(); it; ++it)
                it.setValue(float(smp.walkDistance(xf.indexToWorld(it.getCoord()))));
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
