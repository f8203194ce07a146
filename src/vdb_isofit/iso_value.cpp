/// @file iso_value.cpp
/// Otsu threshold of a grid's histogram (see iso_value.h).

#include "vdb_isofit/iso_value.h"

#include "vdb_isofit/errors.h"

#include <openvdb/tools/Count.h>
#include <openvdb/tree/LeafManager.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace vdb_isofit {

IsoSuggestion suggest_iso(const openvdb::FloatGrid& grid, int bins)
{
    if (bins < 2 || bins > 65536) throw OptionError("the Otsu histogram needs 2 .. 65536 bins");
    IsoSuggestion s;
    const auto mm = openvdb::tools::minMax(grid.tree());
    const double bg = grid.background();
    const openvdb::CoordBBox box = grid.evalActiveVoxelBoundingBox();
    s.lo = std::min<double>(mm.min(), bg);
    s.hi = std::max<double>(mm.max(), bg);
    if (box.empty() || !(s.hi > s.lo)) {
        s.otsu = s.lo;
        return s;
    }
    // Inactive leaf voxels may hold values outside the active min/max: widen the range over all leaves.
    using LeafT = openvdb::FloatTree::LeafNodeType;
    openvdb::tree::LeafManager<const openvdb::FloatTree> leaves(grid.tree());
    struct Range { double lo, hi; };
    const Range r = tbb::parallel_reduce(
        leaves.leafRange(), Range{s.lo, s.hi},
        [](const auto& range, Range acc) {
            for (auto leaf = range.begin(); leaf; ++leaf) {
                const float* d = leaf->buffer().data();
                for (openvdb::Index i = 0; i < LeafT::SIZE; ++i) {
                    acc.lo = std::min(acc.lo, double(d[i]));
                    acc.hi = std::max(acc.hi, double(d[i]));
                }
            }
            return acc;
        },
        [](Range a, const Range& b) { return Range{std::min(a.lo, b.lo), std::max(a.hi, b.hi)}; });
    s.lo = r.lo;
    s.hi = r.hi;
    const double width = (s.hi - s.lo) / bins;
    auto bin = [&](double v) { return std::min(bins - 1, std::max(0, int((v - s.lo) / width))); };

    using Hist = std::vector<uint64_t>;
    Hist hist = tbb::parallel_reduce(
        leaves.leafRange(), Hist(size_t(bins), 0),
        [&](const auto& range, Hist h) {
            for (auto leaf = range.begin(); leaf; ++leaf) {
                const float* d = leaf->buffer().data();
                for (openvdb::Index i = 0; i < LeafT::SIZE; ++i) ++h[size_t(bin(d[i]))];
            }
            return h;
        },
        [](Hist a, const Hist& b) {
            for (size_t i = 0; i < a.size(); ++i) a[i] += b[i];
            return a;
        });
    uint64_t counted = uint64_t(leaves.leafCount()) * LeafT::SIZE;
    auto tiles = grid.cbeginValueOn();
    tiles.setMaxDepth(openvdb::FloatGrid::ValueOnCIter::LEAF_DEPTH - 1);
    for (; tiles; ++tiles) {
        const uint64_t n = tiles.getVoxelCount();
        hist[size_t(bin(*tiles))] += n;
        counted += n;
    }
    const uint64_t boxVoxels = box.volume();
    if (boxVoxels > counted) hist[size_t(bin(bg))] += boxVoxels - counted;
    s.samples = std::max(boxVoxels, counted);

    // Otsu: maximise w0 w1 (mu0 - mu1)^2 over the split after bin k (bin centres as values).
    double total = 0.0, sumAll = 0.0;
    for (int k = 0; k < bins; ++k) {
        total += double(hist[size_t(k)]);
        sumAll += double(hist[size_t(k)]) * (k + 0.5);
    }
    double w0 = 0.0, sum0 = 0.0, best = -1.0;
    int bestK = 0;
    for (int k = 0; k < bins - 1; ++k) {
        w0 += double(hist[size_t(k)]);
        sum0 += double(hist[size_t(k)]) * (k + 0.5);
        const double w1 = total - w0;
        if (w0 <= 0.0 || w1 <= 0.0) continue;
        const double d = sum0 / w0 - (sumAll - sum0) / w1;
        const double between = w0 * w1 * d * d;
        if (between > best) {
            best = between;
            bestK = k;
        }
    }
    s.otsu = s.lo + width * (bestK + 1);
    return s;
}

} // namespace vdb_isofit
