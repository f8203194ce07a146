/// @file volume.cpp
/// Reading, checking and normalizing the input grid (see volume.h for the conventions).

#include "vdb_isofit/volume.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/leaf_load.h"
#include "vdb_isofit/printable.h"
#include "vdb_isofit/vdb_check.h"
#include "vdb_isofit/iso_value.h"
#include "vdb_isofit/scan_io.h"

#include <openvdb/io/File.h>
#include <openvdb/tools/Count.h>
#include <openvdb/tools/Prune.h>
#include <openvdb/tools/Interpolation.h>
#include <openvdb/tools/SignedFloodFill.h>
#include <openvdb/tools/ValueTransformer.h>
#include <openvdb/tools/VolumeToMesh.h>
#include <openvdb/tree/LeafManager.h>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/tick_count.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <sstream>

namespace vdb_isofit {

namespace {

std::string quote(const std::string& s) { return "'" + printable(s) + "'"; }

std::string fmt(double v)
{
    std::ostringstream os;
    os.precision(6);
    os << v;
    return os.str();
}

std::string join(const std::vector<std::string>& v)
{
    std::string out;
    for (size_t i = 0; i < v.size(); ++i) out += (i ? ", " : "") + v[i];
    return out.empty() ? "none" : out;
}

/// Trilinear resampling of `in` (linear transform) onto `target` (linear), the same for any thread count
/// and run: each output voxel is sampled at its own back-projected position, in parallel over output leaves
/// made independently and inserted in origin order. (OpenVDB's GridTransformer steps through each input
/// leaf's output box by accumulated increments and merges per-thread trees, so a voxel that two leaves'
/// boxes share gets either one's rounding: the liver's resampled grid, and so its mesh, differed from run
/// to run; measured in session 17.) Active where a sample's stencil holds an active voxel (BoxSampler), as
/// there; a level set keeps leaves only and gets its inside sign back by flood fill, as there.
/// Cost: O(output voxels near the input's leaves and non-background tiles).
openvdb::FloatGrid::Ptr resample_trilinear(const openvdb::FloatGrid& in, openvdb::math::Transform::Ptr target,
                                           bool levelSet)
{
    using openvdb::Coord;
    using openvdb::Vec3d;
    using LeafT = openvdb::FloatTree::LeafNodeType;
    auto out = openvdb::FloatGrid::create(in.background());
    out->setTransform(target);
    const openvdb::math::Transform& src = in.transform();
    // output index -> input index
    auto toInput = [&](const Vec3d& xyz) { return src.worldToIndex(target->indexToWorld(xyz)); };
    auto toOutput = [&](const Vec3d& ijk) { return target->worldToIndex(src.indexToWorld(ijk)); };
    // The output leaves a box of input voxels reaches: its samples lie within one voxel of it (the
    // trilinear stencil), so the output box of the box grown by one, and one voxel more for rounding.
    std::vector<Coord> origins;
    auto reach = [&](const openvdb::CoordBBox& box) {
        Vec3d lo(std::numeric_limits<double>::max()), hi(-std::numeric_limits<double>::max());
        for (int c = 0; c < 8; ++c) {
            const Vec3d p((c & 1 ? box.max().x() + 1 : box.min().x() - 1), (c & 2 ? box.max().y() + 1 : box.min().y() - 1),
                          (c & 4 ? box.max().z() + 1 : box.min().z() - 1));
            const Vec3d q = toOutput(p);
            lo = openvdb::math::minComponent(lo, q);
            hi = openvdb::math::maxComponent(hi, q);
        }
        const Coord a = Coord::floor(lo).offsetBy(-1), b = Coord::ceil(hi).offsetBy(1);
        const int m = ~int(LeafT::DIM - 1);
        for (int x = a.x() & m; x <= b.x(); x += LeafT::DIM)
            for (int y = a.y() & m; y <= b.y(); y += LeafT::DIM)
                for (int z = a.z() & m; z <= b.z(); z += LeafT::DIM) origins.emplace_back(x, y, z);
    };
    for (auto it = in.tree().cbeginLeaf(); it; ++it) reach(it->getNodeBoundingBox());
    if (!levelSet) {
        auto tiles = in.tree().cbeginValueAll();
        tiles.setMaxDepth(tiles.getLeafDepth() - 1); // tiles only
        for (; tiles; ++tiles) {
            if (!tiles.isTileValue() || (!tiles.isValueOn() && *tiles == in.background())) continue;
            openvdb::CoordBBox box;
            tiles.getBoundingBox(box);
            reach(box);
        }
    }
    std::sort(origins.begin(), origins.end());
    origins.erase(std::unique(origins.begin(), origins.end()), origins.end());
    std::vector<LeafT*> leaves(origins.size(), nullptr);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, origins.size(), 16), [&](const tbb::blocked_range<size_t>& r) {
        openvdb::tree::ValueAccessor<const openvdb::FloatTree> acc(in.tree());
        for (size_t i = r.begin(); i != r.end(); ++i) {
            auto leaf = std::make_unique<LeafT>(origins[i], in.background(), false);
            bool keep = false;
            for (openvdb::Index n = 0; n < LeafT::SIZE; ++n) {
                const Coord xyz = leaf->offsetToGlobalCoord(n);
                float v = in.background();
                const bool on = openvdb::tools::BoxSampler::sample(acc, toInput(xyz.asVec3d()), v);
                if (on) leaf->setValueOn(n, v);
                else leaf->setValueOnly(n, v);
                keep = keep || on || v != in.background();
            }
            if (keep) leaves[i] = leaf.release();
        }
    });
    for (LeafT* leaf : leaves)
        if (leaf) out->tree().addLeaf(leaf);
    if (levelSet) {
        openvdb::tools::pruneLevelSet(out->tree());
        openvdb::tools::signedFloodFill(out->tree());
    }
    return out;
}

bool is_scalar_supported(const openvdb::GridBase& g)
{
    return g.isType<openvdb::FloatGrid>() || g.isType<openvdb::DoubleGrid>();
}

/// A numeric metadata value of any scalar type: pyopenvdb and Houdini write iso_value as a double,
/// vdb_isofit_synth as a float, other tools as an int32 or int64. Empty when absent; a value of another
/// type (string, vector) or a non-finite one is ignored with a warning rather than an error, because the
/// iso-value can still come from --iso or the default.
std::optional<double> scalar_metadata(const openvdb::MetaMap& meta, const std::string& key,
                                      std::vector<std::string>& warnings)
{
    const openvdb::Metadata::ConstPtr m = meta[key];
    if (!m) return std::nullopt;
    std::optional<double> v;
    if (auto f = openvdb::DynamicPtrCast<const openvdb::FloatMetadata>(m)) v = double(f->value());
    else if (auto d = openvdb::DynamicPtrCast<const openvdb::DoubleMetadata>(m)) v = d->value();
    else if (auto i = openvdb::DynamicPtrCast<const openvdb::Int32Metadata>(m)) v = double(i->value());
    else if (auto l = openvdb::DynamicPtrCast<const openvdb::Int64Metadata>(m)) v = double(l->value());
    if (!v) {
        warnings.push_back("the grid's " + key + " metadata is a " + m->typeName() +
                           ", not a number; ignored");
        return std::nullopt;
    }
    if (!std::isfinite(*v)) {
        warnings.push_back("the grid's " + key + " metadata is not finite (" + fmt(*v) + "); ignored");
        return std::nullopt;
    }
    return v;
}

/// Check that the file exists and is readable before OpenVDB sees it, so the message can say which.
void check_readable(const std::string& path)
{
    namespace fs = std::filesystem;
    std::error_code ec;
    if (path.empty()) throw InputError("no input file given: pass the path of a .vdb file");
    if (!fs::exists(path, ec))
        throw InputError("cannot open " + quote(path) + ": no such file; check the path");
    if (fs::is_directory(path, ec))
        throw InputError("cannot read " + quote(path) + ": it is a directory; pass a .vdb file");
    std::ifstream in(path, std::ios::binary);
    if (!in) throw InputError("cannot read " + quote(path) + ": permission denied or unreadable; check its permissions");
}

/// Open a .vdb after its structural check. `delayLoad`: leaf buffers stay in the memory-mapped file
/// until load_leaves() reads them in parallel (read_volume); safe only because check_vdb_file() proved
/// every buffer's offsets, sizes and OpenVDB's delayed-load table consistent with the file.
void open_file(openvdb::io::File& file, const std::string& path, bool delayLoad = false)
{
    check_readable(path);
    // Bounded reading: OpenVDB trusts every count and length in the file, so its structure is checked
    // against the file's size first (a few flipped bytes otherwise make it allocate gigabytes or hang).
    check_vdb_file(path);
    // No private copy of the file for delayed loading: OpenVDB copies files below 500 MB to a temporary
    // file before mapping them (a guard against the file changing while leaves are still unread), which
    // wrote 38 MB (0.11 s) for the 256^3 vessel and 305 MB for the 512^3 one. Here every leaf is decoded
    // right after opening (load_leaves) and the file is closed, so the window is the read itself, as for
    // a non-delayed read; the structure was checked just before.
    if (delayLoad) file.setCopyMaxBytes(0);
    try {
        file.open(delayLoad);
    } catch (const std::exception& e) {
        throw InputError(quote(path) + " is not a readable .vdb file (" + printable_excerpt(e.what()) +
                         "); pass an OpenVDB .vdb file");
    }
}

/// Read every delay-loaded leaf buffer now, in parallel over leaves (each leaf decodes its own block
/// from the mapped file), so that the read stage is the whole I/O and a bad block fails here. Measured
/// on the 256^3 CT vessel: see docs/BENCHMARKS.md ("read").
template<typename GridT>
void load_leaves(GridT& grid)
{
    openvdb::tree::LeafManager<typename GridT::TreeType> leaves(grid.tree());
    // load_leaf_buffer, not buffer().data(): a block that fails to decode must not leave the leaf
    // half-loaded (leaf_load.h: OpenVDB would then free the voxel array as its file record).
    leaves.foreach([](typename GridT::TreeType::LeafNodeType& leaf, size_t) { load_leaf_buffer(leaf.buffer()); });
}

std::string describe(const openvdb::GridBase& g)
{
    return printable(g.getName()) + " [" + printable(g.valueType()) + "]";
}

/// phi = s (f - iso), in place, over every value (active and inactive, voxels and tiles) and background.
void normalize(openvdb::FloatGrid& grid, double s, double iso)
{
    const float bg = grid.background();
    // Leaf voxels: straight over each leaf's buffer, in parallel over leaves (tools::foreach over a
    // per-voxel tree iterator took 0.27 s of the 256^3 CT vessel's 2.7 s; this takes 0.025 s). Same
    // per-value formula, so the result is byte-identical and does not depend on the thread count.
    openvdb::tree::LeafManager<openvdb::FloatTree> leaves(grid.tree());
    leaves.foreach([s, iso](openvdb::FloatTree::LeafNodeType& leaf, size_t) {
        float* data = leaf.buffer().data();
        for (openvdb::Index i = 0; i < openvdb::FloatTree::LeafNodeType::SIZE; ++i)
            data[i] = float(s * (double(data[i]) - iso));
    });
    // Tiles of the root and internal nodes (few): serial, the iterator stops above the leaves.
    auto tiles = grid.beginValueAll();
    tiles.setMaxDepth(openvdb::FloatGrid::ValueAllIter::LEAF_DEPTH - 1);
    for (; tiles; ++tiles) tiles.setValue(float(s * (double(*tiles) - iso)));
    grid.tree().root().setBackground(float(s * (double(bg) - iso)), /*updateChildNodes=*/false);
}

Volume prepare(openvdb::GridBase::ConstPtr input, openvdb::GridBase::Ptr owned, const VolumeOptions& options);

/// NaN and infinite values are refused (README "Bad input"): they have no inside or outside, and one of them
/// in a trilinear stencil makes every derived quantity (S^0, gradients, distances, the pyramid's minima)
/// NaN or infinite, so a guess would silently move the surface. Every value counts (active and inactive
/// voxels, tiles, the background): all of them feed interpolation. Parallel over leaves; the first
/// position reported is the smallest (i, j, k) in lexicographic order, the same for any thread count.
void refuse_non_finite(const openvdb::FloatGrid& phi, const std::string& name)
{
    if (!std::isfinite(phi.background()))
        throw InputError("grid " + name + " has a non-finite background value (" + fmt(phi.background()) +
                         "); vdb_isofit refuses NaN and infinite values: give the grid a finite background");
    struct Found
    {
        uint64_t count = 0;
        openvdb::Coord first = openvdb::Coord::max();
        float value = 0.0f;
        void add(uint64_t n, const openvdb::Coord& c, float v)
        {
            count += n;
            if (c < first) {
                first = c;
                value = v;
            }
        }
    };
    std::vector<const openvdb::FloatTree::LeafNodeType*> leaves;
    leaves.reserve(phi.tree().leafCount());
    for (auto it = phi.tree().cbeginLeaf(); it; ++it) leaves.push_back(it.getLeaf());
    Found f = tbb::parallel_reduce(
        tbb::blocked_range<size_t>(0, leaves.size()), Found(),
        [&](const tbb::blocked_range<size_t>& r, Found acc) {
            using LeafT = openvdb::FloatTree::LeafNodeType;
            for (size_t i = r.begin(); i != r.end(); ++i) {
                // straight over the buffer (a per-voxel iterator cost ~0.1 s on the 256^3 vessel); the
                // rare leaf with a non-finite value is walked again for the positions
                const float* data = leaves[i]->buffer().data();
                bool bad = false;
                for (openvdb::Index k = 0; k < LeafT::SIZE; ++k) bad |= !std::isfinite(data[k]);
                if (!bad) continue;
                for (openvdb::Index k = 0; k < LeafT::SIZE; ++k)
                    if (!std::isfinite(data[k])) acc.add(1, leaves[i]->offsetToGlobalCoord(k), data[k]);
            }
            return acc;
        },
        [](Found a, const Found& b) {
            if (b.count) a.add(b.count, b.first, b.value);
            return a;
        });
    auto it = phi.tree().cbeginValueAll();
    it.setMaxDepth(openvdb::FloatTree::ValueAllCIter::LEAF_DEPTH - 1); // tiles only: the leaves are done
    for (; it; ++it)
        if (!std::isfinite(*it)) {
            openvdb::CoordBBox box;
            it.getBoundingBox(box);
            f.add(box.volume(), box.min(), *it);
        }
    if (f.count == 0) return;
    std::ostringstream os;
    os << "grid " << name << " has " << f.count << " NaN or infinite value(s), the first at voxel ("
       << f.first.x() << ", " << f.first.y() << ", " << f.first.z() << ") = " << f.value
       << "; vdb_isofit refuses non-finite values: replace them (e.g. with the background value) first";
    throw InputError(os.str());
}

/// OpenVDB's grid setters (setGridClass, setName, setSaveFloatAsHalf, ...) replace their standard metadata
/// entry with insertMeta, which throws TypeError when the file gave that entry another type. Found by the
/// vdb fuzz target: a "class" entry that is not a string made setGridClass throw an openvdb::TypeError
/// out of read_volume. Such a file is corrupt: refused here, where the reader turns errors into
/// InputError.
void check_standard_metadata(const openvdb::GridBase& grid)
{
    using openvdb::GridBase;
    const std::pair<const char*, std::string> expected[] = {
        {GridBase::META_GRID_CLASS, openvdb::StringMetadata::staticTypeName()},
        {GridBase::META_GRID_CREATOR, openvdb::StringMetadata::staticTypeName()},
        {GridBase::META_GRID_NAME, openvdb::StringMetadata::staticTypeName()},
        {GridBase::META_VECTOR_TYPE, openvdb::StringMetadata::staticTypeName()},
        {GridBase::META_SAVE_HALF_FLOAT, openvdb::BoolMetadata::staticTypeName()},
        {GridBase::META_IS_LOCAL_SPACE, openvdb::BoolMetadata::staticTypeName()},
        {GridBase::META_FILE_BBOX_MIN, openvdb::Vec3IMetadata::staticTypeName()},
        {GridBase::META_FILE_BBOX_MAX, openvdb::Vec3IMetadata::staticTypeName()},
        {GridBase::META_FILE_MEM_BYTES, openvdb::Int64Metadata::staticTypeName()},
        {GridBase::META_FILE_VOXEL_COUNT, openvdb::Int64Metadata::staticTypeName()},
    };
    for (const auto& [name, type] : expected) {
        const auto meta = grid[name];
        if (meta && meta->typeName() != type)
            throw InputError("grid metadata " + quote(name) + " has type " + quote(meta->typeName()) +
                             " where OpenVDB stores " + type + "; the file is corrupt, re-export it");
    }
}

} // namespace

std::vector<std::string> list_grids(const std::string& path)
{
    openvdb::io::File file(path);
    open_file(file, path);
    std::vector<std::string> names;
    try {
        auto grids = file.readAllGridMetadata();
        for (const auto& g : *grids) names.push_back(describe(*g));
    } catch (const std::exception& e) {
        throw InputError(quote(path) + " is truncated or corrupt (" + printable_excerpt(e.what()) +
                         "); re-export the file");
    }
    file.close();
    return names;
}

namespace {
/// prepare(), with OpenVDB's own exceptions (a transform it cannot invert, ...) turned into InputError: a
/// grid from a file or a caller is input, and the library throws only its typed errors (vdb fuzz target:
/// an untyped ArithmeticError from a scale map OpenVDB read but cannot make affine).
Volume prepare_typed(openvdb::GridBase::ConstPtr input, openvdb::GridBase::Ptr owned, const VolumeOptions& options)
{
    try {
        return prepare(std::move(input), std::move(owned), options);
    } catch (const openvdb::Exception& e) {
        throw InputError(std::string("the grid cannot be used: OpenVDB refused it (") + printable_excerpt(e.what()) +
                         "); the file is corrupt or its transform is degenerate, re-export it");
    }
}
} // namespace

Volume read_volume(const std::string& path, const VolumeOptions& options)
{
    const tbb::tick_count t0 = tbb::tick_count::now();
    if (is_scan_path(path)) {
        ScanReadOptions so;
        so.series = options.series;
        ScanVolume scan = read_scan(path, so);
        const double secondsRead = (tbb::tick_count::now() - t0).seconds();
        Volume v = prepare_typed(scan.grid, scan.grid, options);
        for (const auto& note : scan.info.notes) v.warnings.push_back(note);
        v.path = path;
        v.secondsRead = secondsRead;
        return v;
    }
    openvdb::io::File file(path);
    open_file(file, path, /*delayLoad=*/true);

    openvdb::GridBase::Ptr grid;
    try {
        auto metas = file.readAllGridMetadata();
        std::vector<std::string> names;
        for (const auto& g : *metas) names.push_back(describe(*g));
        if (metas->empty()) throw InputError(quote(path) + " contains no grids; pass a .vdb file with a float grid");
        std::string chosen;
        if (!options.gridName.empty()) {
            openvdb::GridBase::Ptr meta;
            for (const auto& g : *metas)
                if (g->getName() == options.gridName) { meta = g; break; }
            if (!meta)
                throw InputError("no grid named " + quote(options.gridName) + " in " + quote(path) +
                                 "; grids: " + join(names) + " (choose one with --grid)");
            if (!is_scalar_supported(*meta))
                throw InputError("grid " + quote(options.gridName) + " holds " + meta->valueType() +
                                 " values, not float or double scalars; choose a scalar grid with --grid (grids: " +
                                 join(names) + ")");
            chosen = options.gridName;
        } else {
            for (const auto& g : *metas)
                if (is_scalar_supported(*g)) { chosen = g->getName(); break; }
            if (chosen.empty())
                throw InputError(quote(path) + " has no float or double scalar grid (grids: " + join(names) +
                                 "); convert the volume to a float grid");
        }
        grid = file.readGrid(chosen);
        check_standard_metadata(*grid);
        if (auto fg = openvdb::GridBase::grid<openvdb::FloatGrid>(grid)) load_leaves(*fg);
        else if (auto dg = openvdb::GridBase::grid<openvdb::DoubleGrid>(grid)) load_leaves(*dg);
    } catch (const InputError&) {
        throw;
    } catch (const std::exception& e) {
        throw InputError(quote(path) + " is truncated or corrupt (" + printable_excerpt(e.what()) +
                         "); re-export or re-download the file");
    }
    file.close();
    const double secondsRead = (tbb::tick_count::now() - t0).seconds();

    Volume v = prepare_typed(grid, grid, options);
    v.path = path;
    v.secondsRead = secondsRead;
    return v;
}

Volume make_volume(openvdb::GridBase::ConstPtr input, const VolumeOptions& options)
{
    return prepare_typed(input, nullptr, options);
}

namespace {

/// `owned` (may be null) is `input` when the caller gives it away (read_volume): then a FloatGrid is
/// normalized in place instead of copied (one pass less over the voxels).
Volume prepare(openvdb::GridBase::ConstPtr input, openvdb::GridBase::Ptr owned, const VolumeOptions& options)
{
    const tbb::tick_count t0 = tbb::tick_count::now();
    if (!input) throw InputError("no grid given (null pointer)");
    if (!(options.anisotropyTolerance >= 0.0))
        throw OptionError("anisotropy tolerance must be >= 0");
    if (!(options.resampleAboveStretch >= 1.0))
        throw OptionError("the stretch above which anisotropic voxels are resampled must be >= 1, got " +
                          fmt(options.resampleAboveStretch));
    if (options.iso && !std::isfinite(*options.iso))
        throw OptionError("the iso-value must be a finite number; pass e.g. --iso 500");

    Volume v;
    v.gridName = input->getName();
    v.inputClass = input->getGridClass();
    const std::string name = quote(v.gridName.empty() ? std::string("(unnamed)") : v.gridName);

    if (!is_scalar_supported(*input))
        throw InputError("grid " + name + " holds " + input->valueType() +
                         " values, not float or double scalars; choose a scalar grid with --grid");
    v.inputValueType = input->valueType();
    if (input->activeVoxelCount() == 0)
        throw InputError("grid " + name + " is empty (no active voxels); choose a grid with data with --grid");

    const openvdb::math::Transform& xform = input->constTransform();
    if (!xform.isLinear())
        throw InputError("grid " + name + " has a non-linear (" + xform.mapType() +
                         ") transform; resample it to a linear transform first (e.g. with vdb_tool or Houdini)");

    // One float copy of the input: phi is built in place on it.
    openvdb::FloatGrid::Ptr phi;
    if (auto og = owned ? openvdb::GridBase::grid<openvdb::FloatGrid>(owned) : openvdb::FloatGrid::Ptr()) {
        phi = og;
    } else if (auto fg = openvdb::GridBase::constGrid<openvdb::FloatGrid>(input)) {
        phi = fg->deepCopy();
    } else {
        auto dg = openvdb::GridBase::constGrid<openvdb::DoubleGrid>(input);
        auto tree = std::make_shared<openvdb::FloatTree>(dg->tree());  // value-converting copy
        phi = openvdb::FloatGrid::create(tree);
        phi->setTransform(dg->transform().copy());
        phi->insertMeta(*dg);
        v.warnings.push_back("grid " + name + " holds doubles; converted to float");
    }
    phi->setName(v.gridName);
    refuse_non_finite(*phi, name);

    // Decide "inside" once.
    VolumeKind kind = options.kind;
    if (kind == VolumeKind::Auto)
        kind = v.inputClass == openvdb::GRID_LEVEL_SET ? VolumeKind::LevelSet : VolumeKind::Fog;
    v.kind = kind;
    v.sign = kind == VolumeKind::LevelSet ? 1.0 : -1.0;

    const auto mm = openvdb::tools::minMax(phi->tree());
    const double bg = phi->background();
    const double lo = std::min<double>(mm.min(), bg), hi = std::max<double>(mm.max(), bg);
    std::optional<double> metaIso = scalar_metadata(*input, "iso_value", v.warnings);
    if (options.iso) {
        v.iso = *options.iso;
        v.isoSource = "option";
    } else if (options.isoAuto && kind == VolumeKind::LevelSet) {
        v.iso = 0.0;
        v.isoSource = "level set zero";
        v.warnings.push_back("--iso auto on a level set: its surface is the zero crossing, iso 0");
    } else if (options.isoAuto) {
        const IsoSuggestion sug = suggest_iso(*phi);
        v.iso = sug.otsu;
        v.isoSource = "otsu";
        v.warnings.push_back("--iso auto: Otsu threshold " + fmt(v.iso) + " of the value range [" + fmt(sug.lo) +
                             ", " + fmt(sug.hi) + "] (" + std::to_string(sug.samples) + " voxels)");
    } else if (metaIso) {
        v.iso = *metaIso;
        v.isoSource = "metadata";
        v.warnings.push_back("no iso-value given: using the grid's iso_value metadata, " + fmt(v.iso));
    } else if (kind == VolumeKind::LevelSet) {
        v.iso = 0.0;
        v.isoSource = "level set zero";
    } else {
        v.iso = 0.5 * (lo + hi);
        v.isoDefaulted = true;
        v.isoSource = "midpoint";
        const IsoSuggestion sug = suggest_iso(*phi);
        v.warnings.push_back("no iso-value given: using " + fmt(v.iso) + ", the midpoint of the value range [" +
                             fmt(lo) + ", " + fmt(hi) + "]; suggested: " + fmt(sug.otsu) +
                             " (Otsu threshold, --iso auto); pass --iso V for the material's threshold");
    }
    if (auto wf = input->getMetadata<openvdb::StringMetadata>("world_frame")) v.worldFrame = wf->value();

    // Is there a surface? The background must be outside and some value inside.
    const char* materialSide = kind == VolumeKind::LevelSet ? "below" : "above";
    const double phiBg = v.sign * (bg - v.iso);
    const double phiActiveMin = std::min(v.sign * (mm.min() - v.iso), v.sign * (mm.max() - v.iso));
    if (!(phiBg > 0.0))
        throw NoSurfaceError("iso-value " + fmt(v.iso) + " puts the background (" + fmt(bg) +
                             ") inside the material, so the surface is not closed; pass an --iso with the "
                             "background " + (kind == VolumeKind::LevelSet ? "above" : "below") + " it");
    if (!(phiActiveMin < 0.0))
        throw NoSurfaceError("iso-value " + fmt(v.iso) + " is crossed by no voxel of grid " + name +
                             " (no value " + materialSide + " it; values range over [" + fmt(lo) + ", " +
                             fmt(hi) + "]); pass an --iso inside that range");

    normalize(*phi, v.sign, v.iso);
    phi->setGridClass(kind == VolumeKind::LevelSet ? openvdb::GRID_LEVEL_SET : openvdb::GRID_UNKNOWN);

    // Cubic voxels.
    const openvdb::Vec3d vs = xform.voxelSize();
    v.inputVoxelSize = vs;
    const double hmin = std::min({vs[0], vs[1], vs[2]}), hmax = std::max({vs[0], vs[1], vs[2]});
    // OpenVDB's linear maps refuse a determinant below 3 * Tolerance<double> (3e-15): getAffineMap() below
    // and the cubic working transform built for non-cubic voxels (createLinearTransform(hmin)) would throw an
    // untyped ArithmeticError (vdb fuzz target: mutated scale maps). Voxels whose smallest size cubed is
    // below that are units mixed up (metres for a micro-CT) or a corrupt transform: say so, with the fix.
    // hmin^3 bounds the determinant of both maps from below; prepare_typed() still catches what a map
    // refuses for another reason.
    const double minVoxel = std::cbrt(3.0 * openvdb::math::Tolerance<double>::value());
    if (!(hmin >= minVoxel))
        throw InputError("grid " + name + " has voxels of " + fmt(vs[0]) + " x " + fmt(vs[1]) + " x " + fmt(vs[2]) +
                         " world units: OpenVDB cannot build a transform with voxels below " + fmt(minVoxel) +
                         "; the file is corrupt or its units are far too small: scale the grid's transform up "
                         "(e.g. millimetres instead of metres)");
    // The far end: mesh coordinates are 32-bit floats, and so are distances (world units) in phi and
    // d^l. Measured: a level-set bunny fits alike from voxel 0.005 to 5e34 (coordinates near 1.5e36);
    // at a voxel of 1e300 (mha fuzz input) the distances overflow and the base mesh vanished with a
    // misleading hint. The active box, widened by 16 voxels for the pyramid and the band, must stay
    // within 1e36 (float's range ends at 3.4e38).
    {
        const double maxWorld = 1e36;
        openvdb::CoordBBox box = phi->evalActiveVoxelBoundingBox();
        box.expand(16);
        double reach = 0.0;
        for (int c = 0; c < 8; ++c) {
            const openvdb::Vec3d ijk((c & 1) ? box.max().x() : box.min().x(), (c & 2) ? box.max().y() : box.min().y(),
                                     (c & 4) ? box.max().z() : box.min().z());
            const openvdb::Vec3d w = xform.indexToWorld(ijk);
            for (int a = 0; a < 3; ++a) reach = std::isnan(w[a]) ? HUGE_VAL : std::max(reach, std::abs(w[a]));
        }
        if (!(hmax * 16.0 <= maxWorld && reach <= maxWorld))
            throw InputError("grid " + name + " has voxels of " + fmt(vs[0]) + " x " + fmt(vs[1]) + " x " +
                             fmt(vs[2]) + " world units and reaches world coordinates of " + fmt(reach) +
                             ", beyond what 32-bit float coordinates and distances hold (" + fmt(maxWorld) +
                             "); the file is corrupt or its units are far too large: scale the grid's transform "
                             "down or move its origin");
    }
    // Axis-aligned: the map's linear part is diagonal (an oblique scan's AffineMap is not, even when its
    // voxels are cubic); such transforms are fitted in index space like anisotropic voxels.
    const openvdb::Mat3d lin = xform.baseMap()->getAffineMap()->getMat4().getMat3();
    bool axisAligned = true;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c)
            if (r != c && std::abs(lin(r, c)) > 1e-9 * hmax) axisAligned = false;
    const bool cubic = (hmax - hmin) <= options.anisotropyTolerance * hmax && xform.hasUniformScale() && axisAligned;
    // The stretch: largest over smallest singular value of the linear part (the square roots of the
    // eigenvalues of L^T L), the most a direction is lengthened against another by the map to world.
    double stretch = 1.0;
    {
        const openvdb::Mat3d ltl = lin.transpose() * lin;
        openvdb::Mat3d q;
        openvdb::Vec3d d;
        if (openvdb::math::diagonalizeSymmetricMatrix(ltl, q, d)) {
            const double lo = std::min({d[0], d[1], d[2]}), hi = std::max({d[0], d[1], d[2]});
            stretch = lo > 0.0 ? std::sqrt(hi / lo) : HUGE_VAL;
        } else {
            stretch = hmax / hmin;
        }
    }
    // Resampling to cubic voxels of the smallest spacing multiplies the voxels by det / hmin^3; Auto does
    // not where that exceeds kMaxAutoResampleFactor (a file whose spacings differ a thousandfold would
    // otherwise cost a thousand times its memory: the bound stays what the file can hold).
    constexpr double kMaxAutoResampleFactor = 16.0;
    const double factor = std::abs(lin.det()) / (hmin * hmin * hmin);
    const bool stretched = stretch > options.resampleAboveStretch;
    Anisotropy mode = options.anisotropy;
    if (mode == Anisotropy::Auto) {
        mode = stretched && factor <= kMaxAutoResampleFactor ? Anisotropy::Resample : Anisotropy::IndexSpace;
        if (stretched && mode == Anisotropy::IndexSpace)
            v.warnings.push_back("the transform stretches " + fmt(stretch) + ":1, but resampling to cubic voxels "
                                 "would multiply the voxels by " + fmt(factor) + " (more than " +
                                 fmt(kMaxAutoResampleFactor) + "): fitted in index space, whose triangles are as "
                                 "stretched in world units (--anisotropy resample forces it)");
    }
    if (!cubic && mode == Anisotropy::Refuse)
        throw InputError("grid " + name + " has non-cubic voxels (" + fmt(vs[0]) + " x " + fmt(vs[1]) + " x " +
                         fmt(vs[2]) + "); allow them (index space or resampling) or resample the grid to cubic voxels");
    if (!cubic && mode == Anisotropy::IndexSpace) {
        // Same samples, cubic working transform: the stages see cubic voxels; results are mapped back.
        auto work = openvdb::math::Transform::createLinearTransform(hmin);
        work->postTranslate(xform.indexToWorld(openvdb::Vec3d(0.0)));
        v.inputTransform = xform.copy();  // before setTransform: xform may be phi's own (read_volume owns it)
        phi->setTransform(work);
        v.warnings.push_back(std::string(axisAligned ? "anisotropic" : "oblique (rotated or sheared)") + " voxels " +
                             fmt(vs[0]) + " x " + fmt(vs[1]) + " x " + fmt(vs[2]) +
                             ": fitted on the input's samples in a cubic index space (voxel " + fmt(hmin) +
                             "), vertices mapped to the input's transform; distances in the statistics are "
                             "in that space");
    } else if (!cubic) {
        auto target = openvdb::math::Transform::createLinearTransform(hmin);
        target->postTranslate(xform.indexToWorld(openvdb::Vec3d(0.0)));
        // Trilinear values; a level set's inside sign restored by flood fill (resampleToMatch would
        // rebuild it through a mesh instead).
        auto out = resample_trilinear(*phi, target, kind == VolumeKind::LevelSet);
        out->setName(phi->getName());
        out->setGridClass(phi->getGridClass());
        phi = out;
        v.resampled = true;
        std::string why;
        if (options.anisotropy == Anisotropy::Auto)
            why = " (the transform stretches " + fmt(stretch) + ":1, above " + fmt(options.resampleAboveStretch) +
                  ":1, where triangles fitted on the input's samples would be as stretched in world units; "
                  "--anisotropy index keeps the samples)";
        v.warnings.push_back(std::string(axisAligned ? "anisotropic" : "oblique (rotated or sheared)") + " voxels " +
                             fmt(vs[0]) + " x " + fmt(vs[1]) + " x " + fmt(vs[2]) +
                             " resampled (trilinear) to cubic voxels of " + fmt(hmin) + why);
        if (phi->activeVoxelCount() == 0)
            throw InputError("grid " + name + " became empty when resampled to cubic voxels; "
                             "it is thinner than one voxel of " + fmt(hmin));
    }
    v.voxelSize = phi->voxelSize()[0];

    if (v.resampled) {
        const auto pm = openvdb::tools::minMax(phi->tree());
        v.phiMin = std::min(pm.min(), phi->background());
        v.phiMax = std::max(pm.max(), phi->background());
    } else {  // the range is known from the input's: no second pass
        const float a = float(v.sign * (mm.min() - v.iso)), b = float(v.sign * (mm.max() - v.iso));
        v.phiMin = std::min({a, b, phi->background()});
        v.phiMax = std::max({a, b, phi->background()});
    }
    if (!(v.phiMin < 0.0f))
        throw NoSurfaceError("iso-value " + fmt(v.iso) + " is crossed by no voxel of grid " + name +
                             " after resampling; pass an --iso further inside the value range");
    v.activeVoxels = phi->activeVoxelCount();
    v.phi = phi;
    v.secondsPrepare = (tbb::tick_count::now() - t0).seconds();
    return v;
}

} // namespace

bool Volume::input_world_mirrors() const
{
    if (!inputTransform || !phi) return false;
    // The map's linear part, column by column: images of the working space's unit vectors.
    const openvdb::Vec3d o = to_input_world(openvdb::Vec3d(0.0));
    const openvdb::Vec3d ex = to_input_world(openvdb::Vec3d(1, 0, 0)) - o;
    const openvdb::Vec3d ey = to_input_world(openvdb::Vec3d(0, 1, 0)) - o;
    const openvdb::Vec3d ez = to_input_world(openvdb::Vec3d(0, 0, 1)) - o;
    return ex.dot(ey.cross(ez)) < 0.0;
}

bool phi_is_density(const openvdb::FloatGrid& phi) { return phi.getGridClass() != openvdb::GRID_LEVEL_SET; }

namespace {

struct ExactScan
{
    bool exact = false;
    double maxAbs = 0.0;
};

/// Any sample (leaf voxels, active or not, and active tiles) equal to iso, and the largest |value - iso|:
/// straight over the leaf buffers, in parallel over leaves (a per-voxel iterator cost ~10% of the 256^3
/// vessel's volume stages).
ExactScan scan_exact(const openvdb::FloatGrid& phi, double iso)
{
    using LeafT = openvdb::FloatTree::LeafNodeType;
    openvdb::tree::LeafManager<const openvdb::FloatTree> leaves(phi.tree());
    ExactScan tiles;
    auto it = phi.cbeginValueOn();
    it.setMaxDepth(openvdb::FloatGrid::ValueOnCIter::LEAF_DEPTH - 1);
    for (; it; ++it) {
        const double v = double(*it) - iso;
        tiles.exact |= (v == 0.0);
        tiles.maxAbs = std::max(tiles.maxAbs, std::abs(v));
    }
    const float isoF = float(iso);
    const bool isoExact = double(isoF) == iso;  // otherwise no float sample can equal it
    return tbb::parallel_reduce(
        leaves.leafRange(), tiles,
        [&](const auto& range, ExactScan acc) {
            for (auto leaf = range.begin(); leaf; ++leaf) {
                const float* data = leaf->buffer().data();
                float lo = data[0], hi = data[0];
                bool hit = false;
                for (openvdb::Index i = 0; i < LeafT::SIZE; ++i) {
                    lo = std::min(lo, data[i]);
                    hi = std::max(hi, data[i]);
                    hit |= (data[i] == isoF);
                }
                acc.exact |= hit && isoExact;
                acc.maxAbs = std::max({acc.maxAbs, std::abs(double(lo) - iso), std::abs(double(hi) - iso)});
            }
            return acc;
        },
        [](ExactScan a, const ExactScan& b) {
            a.exact |= b.exact;
            a.maxAbs = std::max(a.maxAbs, b.maxAbs);
            return a;
        });
}

/// marching_cubes() and marching_cubes_in_place(): `self`, when given, is phi itself, negated in place
/// (and restored) instead of copied.
IsoPolygons marching_cubes_impl(const openvdb::FloatGrid& phi, double isoPhi, openvdb::FloatGrid* self);

} // namespace

IsoPolygons marching_cubes(const openvdb::FloatGrid& phi, double isoPhi)
{
    return marching_cubes_impl(phi, isoPhi, nullptr);
}

IsoPolygons marching_cubes_in_place(openvdb::FloatGrid& phi, double isoPhi)
{
    return marching_cubes_impl(phi, isoPhi, &phi);
}

namespace {

/// The iso-value (phi units) marching cubes uses: isoPhi, moved off exact samples (see marching_cubes()).
double marching_cubes_iso(const openvdb::FloatGrid& phi, double isoPhi, double* shift)
{
    double iso = isoPhi;
    const ExactScan scan = scan_exact(phi, isoPhi);
    if (scan.exact && scan.maxAbs > 0) {
        double delta = 1e-4 * scan.maxAbs;
        for (int tries = 0; tries < 8; ++tries) {
            const float target = float(isoPhi + delta);
            if (!scan_exact(phi, double(target)).exact) break;
            delta *= 1.37;
        }
        iso = double(float(isoPhi + delta));
    }
    if (shift) *shift = iso - isoPhi;
    return iso;
}

IsoPolygons marching_cubes_impl(const openvdb::FloatGrid& phi, double isoPhi, openvdb::FloatGrid* self)
{
    IsoPolygons out;
    auto mesh = [&](const openvdb::FloatGrid& g, double iso) {
        openvdb::tools::volumeToMesh(g, out.points, out.triangles, out.quads, iso, /*adaptivity=*/0.0,
                                     /*relaxDisorientedTriangles=*/false);
    };
    const bool density = phi_is_density(phi);
    if (self) {
        out.isoShift = with_marching_cubes_input(*self, isoPhi, mesh);
    } else if (density) {
        const double iso = marching_cubes_iso(phi, isoPhi, &out.isoShift);
        openvdb::FloatGrid::Ptr g = phi.deepCopy();
        normalize(*g, -1.0, 0.0);  // exact negation of every value and the background
        g->setGridClass(openvdb::GRID_LEVEL_SET);
        mesh(*g, -iso);
    } else {
        mesh(phi, marching_cubes_iso(phi, isoPhi, &out.isoShift));  // a level set: meshed as it is
    }
    if (!density) {
        // wound towards phi < 0, the inside: reverse every polygon
        for (auto& t : out.triangles) std::swap(t[1], t[2]);
        for (auto& q : out.quads) std::swap(q[1], q[3]);
    }
    return out;
}

} // namespace

double with_marching_cubes_input(openvdb::FloatGrid& phi, double isoPhi,
                                 const std::function<void(const openvdb::FloatGrid&, double)>& mesh)
{
    double shift = 0.0;
    const double iso = marching_cubes_iso(phi, isoPhi, &shift);
    // volumeToMesh picks its winding from the grid class ("inside is above the iso-value" for every class
    // but GRID_LEVEL_SET), so the grid it meshes is tagged as a level set: its polygons are then wound
    // towards the side below the iso-value.
    const openvdb::GridClass cls = phi.getGridClass();
    struct Restore
    {
        openvdb::FloatGrid& g;
        openvdb::GridClass cls;
        bool negated;
        ~Restore()
        {
            if (negated) normalize(g, -1.0, 0.0);
            g.setGridClass(cls);
        }
    };
    if (phi_is_density(phi)) {
        // The density's side: g = -phi meshed at -iso, g < -iso being phi's outside, so the polygons come
        // wound outward for phi already; samples equal to isoPhi are on g's inside-the-material side.
        // Negation is exact and its own inverse (signed zeros included): phi comes back bit for bit, also
        // when meshing throws.
        normalize(phi, -1.0, 0.0);
        Restore restore{phi, cls, true};
        phi.setGridClass(openvdb::GRID_LEVEL_SET);
        mesh(phi, -iso);
    } else {
        Restore restore{phi, cls, false};
        mesh(phi, iso);
    }
    return shift;
}

} // namespace vdb_isofit
