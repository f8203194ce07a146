/// @file vdb_io.cpp
/// Writing the pyramid and distance fields as one .vdb (see vdb_io.h).

#include "vdb_isofit/vdb_io.h"

#include "vdb_isofit/distance.h"
#include "vdb_isofit/errors.h"
#include "vdb_isofit/output_file.h"
#include "vdb_isofit/pyramid.h"

#include <openvdb/io/File.h>
#include <openvdb/tree/LeafManager.h>

#include <tbb/tick_count.h>

#include <filesystem>
#include <system_error>
#include <unistd.h>

namespace vdb_isofit {

namespace fs = std::filesystem;

namespace {

/// OpenVDB's archive writer on a stream of ours: io::File::write opens its own std::ofstream and never
/// checks it, so a full disk would give a truncated file renamed into place; Archive::write on the
/// OutputFile's stream (seekable, like io::File's) reports every failed write instead.
class StreamArchive : public openvdb::io::Archive
{
public:
    void write_to(std::ostream& os, const openvdb::GridCPtrVec& grids, const openvdb::MetaMap& meta) const
    {
        Archive::write(os, grids, /*seekable=*/true, meta);
    }
};

void add_meta(openvdb::GridBase& g, const Volume& volume, int level, double iso)
{
    // Level 0 carries the input's metadata, whose keys may already exist with another type (pyopenvdb
    // and Houdini write iso_value as a double): MetaMap::insertMeta refuses to change a key's type, so
    // our keys are removed first. The input's other metadata is written back as it came.
    for (const char* key : {"iso_value", "level", "voxel_size", "source_grid", "vdb_isofit_version"})
        g.removeMeta(key);
    g.insertMeta("iso_value", openvdb::FloatMetadata(float(iso)));
    g.insertMeta("level", openvdb::Int32Metadata(level));
    g.insertMeta("voxel_size", openvdb::DoubleMetadata(g.voxelSize()[0]));
    g.insertMeta("source_grid", openvdb::StringMetadata(volume.gridName));
    g.insertMeta("vdb_isofit_version", openvdb::StringMetadata(VDB_ISOFIT_VERSION));
}

/// The grid names of level l (see vdb_io.h): level 0 takes the names Blender and Houdini look for, so the
/// file renders as it opens (Blender's default volume material reads `density`, Houdini shows an SDF
/// called `surface`); the coarser levels keep their level suffixes.
std::string value_grid_name(const Volume& volume, size_t l)
{
    if (l > 0) return "density_l" + std::to_string(l);
    return volume.kind == VolumeKind::LevelSet ? "surface" : "density";
}

std::string distance_grid_name(const Volume& volume, size_t l)
{
    // A level-set input's value grid already holds the name `surface` at level 0.
    if (l == 0 && volume.kind != VolumeKind::LevelSet) return "surface";
    return "distance_l" + std::to_string(l);
}

} // namespace

void check_writable(const std::string& path)
{
    if (path.empty()) throw OutputError("no output path given; pass a file name");
    const fs::path p(path);
    std::error_code ec;
    if (fs::is_directory(p, ec))
        throw OutputError("cannot write " + path + ": it is a directory; pass a file name");
    const fs::path dir = p.has_parent_path() ? p.parent_path() : fs::path(".");
    if (!fs::is_directory(dir, ec))
        throw OutputError("cannot write " + path + ": directory " + dir.string() +
                          " does not exist; create it or choose another path");
    if (::access(dir.c_str(), W_OK) != 0)
        throw OutputError("cannot write " + path + ": no permission to write in " + dir.string() +
                          "; choose another directory");
    if (fs::exists(p, ec) && ::access(p.c_str(), W_OK) != 0)
        throw OutputError("cannot write " + path + ": the existing file is read-only; remove it or choose another path");
}

WritePyramidStats write_pyramid(const std::string& path, const Volume& volume,
                                const std::vector<openvdb::FloatGrid::Ptr>& levels,
                                const std::vector<LevelField>& fields)
{
    const tbb::tick_count t0 = tbb::tick_count::now();
    check_writable(path);
    if (!fields.empty() && fields.size() != levels.size())
        throw InternalError("write_pyramid: " + std::to_string(levels.size()) + " levels but " +
                            std::to_string(fields.size()) + " distance fields (a bug)");

    openvdb::GridPtrVec grids;
    const double s = volume.sign, iso = volume.iso;
    for (size_t l = 0; l < levels.size(); ++l) {
        openvdb::FloatGrid::Ptr g = levels[l]->deepCopy();
        // Back to the input's units: f = iso + s * phi. Leaf buffers directly, in parallel (a tree value
        // iterator over every voxel cost 0.3 s on a dense 256^3 level, more than writing it), then the tiles.
        const auto to_input = [s, iso](float v) { return float(iso + s * double(v)); };
        const float bg = g->background();
        openvdb::tree::LeafManager<openvdb::FloatTree> leaves(g->tree());
        leaves.foreach([&to_input](openvdb::FloatTree::LeafNodeType& leaf, size_t) {
            float* v = leaf.buffer().data();
            for (openvdb::Index i = 0; i < openvdb::FloatTree::LeafNodeType::SIZE; ++i) v[i] = to_input(v[i]);
        });
        auto tiles = g->tree().beginValueAll();
        tiles.setMaxDepth(openvdb::FloatTree::ValueAllIter::LEAF_DEPTH - 1);
        for (; tiles; ++tiles) tiles.setValue(to_input(*tiles));
        g->tree().root().setBackground(to_input(bg), false);
        g->setGridClass(volume.inputClass);
        // Anisotropic input fitted in a cubic index space: the grids go out on the input's own transform
        // (level l: its 2^l blocks), so they overlay the input and the meshes in Houdini or Blender.
        if (volume.inputTransform) g->setTransform(level_transform(*volume.inputTransform, int(l)));
        g->setName(value_grid_name(volume, l));
        add_meta(*g, volume, int(l), iso);
        grids.push_back(g);
    }
    const tbb::tick_count tLevels = tbb::tick_count::now();
    for (size_t l = 0; l < fields.size(); ++l) {
        openvdb::FloatGrid::ConstPtr d = fields[l].distance;
        if (!d) {
            DistanceOptions o;
            o.method = DistanceMethod::FootTransfer;
            o.bandVoxels = fields[l].bandWidth > 0 ? fields[l].bandWidth / fields[l].voxelSize : 3.0;
            d = build_distance_field(fields[l].phi, int(l), o).distance;
        }
        openvdb::FloatGrid::Ptr g = d->deepCopy();
        g->setGridClass(openvdb::GRID_LEVEL_SET);
        if (volume.inputTransform) g->setTransform(level_transform(*volume.inputTransform, int(l)));
        g->setName(distance_grid_name(volume, l));
        add_meta(*g, volume, int(l), 0.0);
        grids.push_back(g);
    }

    const tbb::tick_count t1 = tbb::tick_count::now();
    openvdb::MetaMap meta;
    meta.insertMeta("creator", openvdb::StringMetadata(std::string("vdb_isofit ") + VDB_ISOFIT_VERSION));
    // Blosc is several times faster than zip at a similar ratio for float grids.
    write_vdb(path, openvdb::GridCPtrVec(grids.begin(), grids.end()), meta,
              openvdb::io::Archive::hasBloscCompression()
                  ? openvdb::io::COMPRESS_BLOSC | openvdb::io::COMPRESS_ACTIVE_MASK
                  : openvdb::io::COMPRESS_ZIP | openvdb::io::COMPRESS_ACTIVE_MASK);
    std::error_code ec;
    const fs::path p(path);
    WritePyramidStats st;
    st.grids = grids.size();
    st.bytes = size_t(fs::file_size(p, ec));
    const tbb::tick_count t2 = tbb::tick_count::now();
    st.seconds = (t2 - t0).seconds();
    st.secondsLevels = (tLevels - t0).seconds();
    st.secondsDistance = (t1 - tLevels).seconds();
    st.secondsWrite = (t2 - t1).seconds();
    return st;
}

void write_vdb(const std::string& path, const openvdb::GridCPtrVec& grids, const openvdb::MetaMap& meta,
               std::optional<uint32_t> compression)
{
    OutputFile out(path);
    StreamArchive archive;
    if (compression) archive.setCompression(*compression);
    try {
        archive.write_to(out.stream(), grids, meta);
    } catch (const OutputError&) {
        throw;
    } catch (const std::exception& e) {
        throw OutputError("cannot write " + path + " (" + e.what() + ")");
    }
    out.commit();
}

} // namespace vdb_isofit
