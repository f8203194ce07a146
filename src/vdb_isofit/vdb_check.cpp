/// @file vdb_check.cpp
/// The structural check of a .vdb file (see vdb_check.h). The layout mirrors OpenVDB 10's readers:
/// io::Archive::readHeader, MetaMap::readMeta, io::GridDescriptor::read, io::Archive::readGrid,
/// math::Transform::read, Tree/RootNode/InternalNode/LeafNode::readTopology and readBuffers, and
/// io::readCompressedValues. Every field is read through a cursor that refuses to move past the end of
/// the region it is in, so the check itself never reads outside the file.

#include "vdb_isofit/vdb_check.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/mapped_file.h"
#include "vdb_isofit/printable.h"

#include <openvdb/Grid.h>
#include <openvdb/io/DelayedLoadMetadata.h>
#include <openvdb/io/io.h>
#include <openvdb/openvdb.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cstring>
#include <map>
#include <sstream>


namespace vdb_isofit {

namespace {

/// A read position inside [begin, end) of the file's bytes; every read checks the bytes left.
class Cursor
{
public:
    Cursor(const unsigned char* data, size_t size, const std::string& label)
        : mData(data), mEnd(size), mLabel(label) {}

    size_t pos() const { return mPos; }
    size_t left() const { return mEnd - mPos; }
    size_t end() const { return mEnd; }

    [[noreturn]] void fail(const std::string& what) const
    {
        throw InputError("'" + mLabel + "' is not a valid .vdb file: " + printable(what) + " (at byte " +
                         std::to_string(mPos) + " of " + std::to_string(mFull) +
                         "); the file is truncated or corrupt, re-export or re-download it");
    }

    void need(uint64_t bytes, const char* what) const
    {
        if (bytes > left())
            fail(std::string(what) + " needs " + std::to_string(bytes) + " bytes but only " +
                 std::to_string(left()) + " are left");
    }

    template<typename T>
    T get(const char* what)
    {
        need(sizeof(T), what);
        T v;
        std::memcpy(&v, mData + mPos, sizeof(T));
        mPos += sizeof(T);
        return v;
    }

    const unsigned char* bytes(uint64_t n, const char* what)
    {
        need(n, what);
        const unsigned char* p = mData + mPos;
        mPos += size_t(n);
        return p;
    }

    void skip(uint64_t n, const char* what) { bytes(n, what); }

    /// openvdb::readString: uint32 length, then the bytes.
    std::string string(const char* what)
    {
        const uint32_t n = get<uint32_t>(what);
        const unsigned char* p = bytes(n, what);
        return std::string(reinterpret_cast<const char*>(p), n);
    }

    /// Move to `to` (an offset read from the file), which must lie in [pos, end].
    void seek(uint64_t to, const char* what)
    {
        if (to > mEnd) fail(std::string(what) + " " + std::to_string(to) + " lies past the end of the file");
        mPos = size_t(to);
    }

    /// Narrow the region to [pos, to): reads past `to` fail.
    void limit(uint64_t to, const char* what)
    {
        if (to < mPos || to > mEnd) fail(std::string(what) + " " + std::to_string(to) + " is out of range");
        mEnd = size_t(to);
    }
    void unlimit(size_t end) { mEnd = end; }
    size_t full() const { return mFull; }
    const unsigned char* at(size_t offset) const { return mData + offset; }

private:
    const unsigned char* mData;
    size_t mPos = 0;
    size_t mEnd;
    const std::string& mLabel;
    size_t mFull = mEnd;
};

uint32_t popcount(const unsigned char* p, size_t bytes)
{
    uint32_t n = 0;
    for (size_t i = 0; i < bytes; ++i) n += uint32_t(__builtin_popcount(p[i]));
    return n;
}

/// Size in the file of the registered fixed-size metadata types (TypedMetadata<T>::readValue reads
/// sizeof(T) whatever the stored length says, so the length must be exactly that).
int fixed_metadata_size(const std::string& type)
{
    static const std::map<std::string, int> kSizes = {
        {"bool", 1},   {"int32", 4},  {"int64", 8},  {"float", 4},  {"double", 8},
        {"vec2i", 8},  {"vec2s", 8},  {"vec2d", 16}, {"vec3i", 12}, {"vec3s", 12},
        {"vec3d", 24}, {"vec4i", 16}, {"vec4s", 16}, {"vec4d", 32}, {"mat4s", 64}, {"mat4d", 128}};
    const auto it = kSizes.find(type);
    return it == kSizes.end() ? -1 : it->second;
}

/// OpenVDB's delayed-load metadata of one grid (the per-leaf mask byte and compressed size it uses to
/// skip leaf buffers when loading lazily), read through OpenVDB once its framing is known to be sound.
struct DelayedLoad
{
    bool present = false;
    bool sizes = false;     ///< per-leaf compressed sizes stored
    uint32_t count = 0;
    openvdb::io::DelayedLoadMetadata meta;
};

/// A blosc block header (16 bytes): nbytes (uncompressed) at 4, cbytes (compressed, with header) at 12.
/// `padding`: the uncompressed size may exceed `nbytes` by up to nbytes + 256 (OpenVDB's delayed-load
/// table compresses its padded vector; the reader reserves what the header says).
void check_blosc_header(Cursor& c, const unsigned char* p, uint64_t cbytes, uint64_t nbytes, const char* what,
                        bool padding = false)
{
    if (cbytes < 16) c.fail(std::string(what) + ": a blosc block of " + std::to_string(cbytes) + " bytes");
    uint32_t n, cb;
    std::memcpy(&n, p + 4, 4);
    std::memcpy(&cb, p + 12, 4);
    const bool sizeOk = padding ? (n >= nbytes && n <= 2 * nbytes + 256) : n == nbytes;
    if (!sizeOk || cb != cbytes)
        c.fail(std::string(what) + ": blosc header announces " + std::to_string(n) + " -> " + std::to_string(cb) +
               " bytes, expected " + std::to_string(nbytes) + " -> " + std::to_string(cbytes));
}

/// The value of one "file_delayed_load" metadata item, `numBytes` long at the cursor.
void check_delayed_load(Cursor& c, uint32_t numBytes, uint64_t regionBytes, DelayedLoad& out)
{
    const size_t start = c.pos();
    const size_t end = c.end();
    c.limit(uint64_t(start) + numBytes, "the delayed-load metadata's end");
    if (numBytes > 0) {
        const uint32_t count = c.get<uint32_t>("delayed-load leaf count");
        // One mask byte per leaf, and a leaf takes at least its 64-byte value mask in the grid.
        if (uint64_t(count) * 64 > regionBytes)
            c.fail("delayed-load metadata announces " + std::to_string(count) + " leaves, more than the grid's " +
                   std::to_string(regionBytes) + " bytes can hold");
        for (int part = 0; part < 2; ++part) {
            const uint64_t itemBytes = part == 0 ? 1 : 8;
            const uint32_t bytes = c.get<uint32_t>("delayed-load block size");
            if (part == 1 && bytes == 0xffffffffu) break; // no compressed sizes stored
            if (part == 1) out.sizes = true;
            if (bytes > 0) {
                const unsigned char* p = c.bytes(bytes, "delayed-load block");
                check_blosc_header(c, p, bytes, uint64_t(count) * itemBytes, "delayed-load metadata", true);
                if (!openvdb::io::Archive::hasBloscCompression())
                    c.fail("delayed-load metadata is blosc-compressed but this OpenVDB has no blosc");
            } else {
                c.skip(uint64_t(count) * itemBytes, "delayed-load values");
            }
        }
        out.count = count;
    }
    // Parse it with OpenVDB now that every size inside is known to fit (Metadata::read: the length word
    // just before the value, then the value).
    std::string copy(reinterpret_cast<const char*>(c.at(start - 4)), size_t(numBytes) + 4);
    std::istringstream is(copy);
    out.meta.read(is);
    out.present = numBytes > 0;
    c.seek(uint64_t(start) + numBytes, "the delayed-load metadata's end");
    c.unlimit(end);
}

/// MetaMap::readMeta: count, then per item name, type name, uint32 length and the value. `saveHalf`, when
/// given, receives the value of the last "is_saved_as_half_float" item (left alone when there is none).
void check_meta_map(Cursor& c, const char* what, uint64_t regionBytes, DelayedLoad* delayed,
                    bool* saveHalf = nullptr)
{
    const uint32_t count = c.get<uint32_t>(what);
    // An item takes at least 12 bytes (three lengths).
    if (uint64_t(count) * 12 > c.left())
        c.fail(std::string(what) + " announces " + std::to_string(count) + " metadata items, more than the " +
               std::to_string(c.left()) + " bytes left can hold");
    for (uint32_t i = 0; i < count; ++i) {
        const std::string name = c.string("metadata name");
        const std::string type = c.string("metadata type name");
        const uint32_t numBytes = c.get<uint32_t>("metadata length");
        c.need(numBytes, ("metadata '" + name + "'").c_str());
        const int fixed = fixed_metadata_size(type);
        if (fixed >= 0) {
            if (numBytes != uint32_t(fixed))
                c.fail("metadata '" + name + "' of type " + type + " says " + std::to_string(numBytes) +
                       " bytes, the type holds " + std::to_string(fixed));
            const unsigned char* value = c.bytes(numBytes, "metadata value");
            // BoolMetadata reads the byte straight into a bool: any other byte than 0 or 1 is no bool.
            if (type == "bool" && value[0] > 1)
                c.fail("metadata '" + name + "' of type bool holds the byte " + std::to_string(value[0]));
            if (saveHalf && name == openvdb::GridBase::META_SAVE_HALF_FLOAT) {
                if (type != "bool") c.fail("metadata '" + name + "' is of type " + type + ", not bool");
                *saveHalf = value[0] != 0;
            }
        } else if (type == openvdb::io::DelayedLoadMetadata::staticTypeName()) {
            DelayedLoad ignored;
            check_delayed_load(c, numBytes, regionBytes, delayed ? *delayed : ignored);
        } else {
            if (saveHalf && name == openvdb::GridBase::META_SAVE_HALF_FLOAT)
                c.fail("metadata '" + name + "' is of type " + type + ", not bool");
            // string, and unregistered types (read as raw bytes): exactly numBytes.
            c.skip(numBytes, "metadata value");
        }
    }
}

/// Transform::read: the map's type name, then the map (see math/Maps.h, read()).
void check_map(Cursor& c, int depth)
{
    const std::string type = c.string("transform map type");
    static const std::map<std::string, int> kSizes = {
        {"AffineMap", 128},          {"UnitaryMap", 128},       {"ScaleMap", 120},
        {"UniformScaleMap", 120},    {"TranslationMap", 24},    {"ScaleTranslateMap", 144},
        {"UniformScaleTranslateMap", 144}};
    const auto it = kSizes.find(type);
    if (it != kSizes.end()) {
        c.skip(uint64_t(it->second), "transform map");
    } else if (type == "NonlinearFrustumMap" && depth == 0) {
        c.skip(48 + 16, "frustum map"); // bbox, taper, depth
        check_map(c, depth + 1);        // its affine second map
    } else {
        c.fail("unknown transform map type '" + type + "'");
    }
}

/// What readCompressedValues consumed for one node, for the delayed-load comparison.
struct ValuesRecord
{
    int8_t mode = 0;
    uint64_t dataBytes = 0; ///< bytes readData consumed (the size word and the block)
};

/// io::readCompressedValues for a node of `total` values whose value mask has `active` bits on.
ValuesRecord check_values(Cursor& c, uint32_t compression, bool half, size_t valueBytes, uint32_t total,
                          uint32_t active, size_t maskBytes, const char* node)
{
    ValuesRecord r;
    const bool maskCompressed = compression & openvdb::io::COMPRESS_ACTIVE_MASK;
    r.mode = c.get<int8_t>("node compression mode");
    if (r.mode < 0 || r.mode > 6) c.fail(std::string(node) + " has an unknown compression mode " + std::to_string(r.mode));
    const size_t diskBytes = half ? 2 : valueBytes;
    if (r.mode == 2 || r.mode == 4 || r.mode == 5) c.skip(valueBytes * (r.mode == 5 ? 2 : 1), "inactive values");
    if (r.mode == 3 || r.mode == 4 || r.mode == 5) c.skip(maskBytes, "selection mask");
    const uint32_t count = (maskCompressed && r.mode != 6) ? active : total;
    if (half && count < 1) return r; // HalfReader reads nothing for no values
    const uint64_t raw = uint64_t(count) * diskBytes;
    const size_t before = c.pos();
    if (compression & (openvdb::io::COMPRESS_BLOSC | openvdb::io::COMPRESS_ZIP)) {
        const int64_t n = c.get<int64_t>("compressed block size");
        if (n <= 0) {
            if (uint64_t(-n) != raw)
                c.fail(std::string(node) + " stores " + std::to_string(-n) + " raw bytes, expected " + std::to_string(raw));
            c.skip(raw, "raw values");
        } else {
            const unsigned char* p = c.bytes(uint64_t(n), "compressed values");
            if (compression & openvdb::io::COMPRESS_BLOSC) {
                if (!openvdb::io::Archive::hasBloscCompression())
                    c.fail("the grid is blosc-compressed but this OpenVDB has no blosc");
                check_blosc_header(c, p, uint64_t(n), raw, node);
            } else if (n < 2) {
                c.fail(std::string(node) + " has a zip block of " + std::to_string(n) + " bytes");
            }
        }
    } else {
        c.skip(raw, "values");
    }
    r.dataBytes = c.pos() - before;
    return r;
}

/// Topology and buffers of a float or double tree (Tree_*_5_4_3): RootNode, InternalNode<5>,
/// InternalNode<4>, LeafNode<3>.
void check_tree(Cursor& c, VdbGridLayout& g, uint32_t compression, size_t valueBytes, DelayedLoad& delayed)
{
    constexpr size_t kMask5 = 4096, kMask4 = 512, kMask3 = 64;
    constexpr uint32_t kValues5 = 32768, kValues4 = 4096, kValues3 = 512;
    c.limit(uint64_t(g.blockPos), "the grid's block position");
    const int32_t bufferCount = c.get<int32_t>("tree buffer count");
    if (bufferCount != 1) c.fail("tree has " + std::to_string(bufferCount) + " buffers; OpenVDB writes 1");
    c.skip(valueBytes, "background value");
    const uint32_t numTiles = c.get<uint32_t>("root tile count");
    const uint32_t numChildren = c.get<uint32_t>("root child count");
    const uint64_t tileBytes = 12 + valueBytes + 1, childBytes = 12 + 2 * kMask5 + 1;
    if (uint64_t(numTiles) * tileBytes + uint64_t(numChildren) * childBytes > c.left())
        c.fail("root announces " + std::to_string(numTiles) + " tiles and " + std::to_string(numChildren) +
               " children, more than the topology's " + std::to_string(c.left()) + " bytes can hold");
    std::vector<std::array<int32_t, 3>> origins;
    origins.reserve(numTiles + numChildren);
    auto origin = [&](const char* what) {
        std::array<int32_t, 3> o;
        for (int a = 0; a < 3; ++a) {
            o[a] = c.get<int32_t>(what);
            if (o[a] & 4095) c.fail(std::string(what) + " " + std::to_string(o[a]) + " is not a multiple of 4096");
        }
        origins.push_back(o);
        return o;
    };
    for (uint32_t t = 0; t < numTiles; ++t) {
        origin("root tile origin");
        c.skip(valueBytes + 1, "root tile value");
    }
    // Leaf buffers come in the root's (sorted) order, so the children must be stored sorted and unique for
    // the buffers to line up with the topology.
    std::vector<const unsigned char*> leafMasks; // each leaf's value mask in the topology, in file order
    // One internal node (level 5 or 4): child and value masks, the tile values; returns the child count,
    // checked against the bytes left (each child needs at least minChildBytes).
    auto internalNode = [&](size_t maskBytes, uint32_t valueCount, uint64_t minChildBytes, const char* kids) {
        const unsigned char* childMask = c.bytes(maskBytes, "node child mask");
        const unsigned char* valueMask = c.bytes(maskBytes, "node value mask");
        check_values(c, compression, g.halfFloat, valueBytes, valueCount, popcount(valueMask, maskBytes),
                     maskBytes, "an internal node");
        ++g.internalNodes;
        const uint32_t children = popcount(childMask, maskBytes);
        if (uint64_t(children) * minChildBytes > c.left())
            c.fail("an internal node announces " + std::to_string(children) + " " + kids + ", more than the " +
                   std::to_string(c.left()) + " bytes left can hold");
        return children;
    };
    std::array<int32_t, 3> previous{};
    for (uint32_t n = 0; n < numChildren; ++n) {
        const auto o = origin("root child origin");
        if (n > 0 && !(previous < o)) c.fail("root children are not stored in increasing order");
        previous = o;
        const uint32_t children5 = internalNode(kMask5, kValues5, 2 * kMask4 + 1, "children");
        for (uint32_t i = 0; i < children5; ++i) {
            const uint32_t leaves = internalNode(kMask4, kValues4, kMask3, "leaves");
            for (uint32_t l = 0; l < leaves; ++l) leafMasks.push_back(c.bytes(kMask3, "leaf value mask"));
        }
    }
    std::sort(origins.begin(), origins.end());
    if (std::adjacent_find(origins.begin(), origins.end()) != origins.end())
        c.fail("two root entries share one origin");
    if (c.left() != 0)
        c.fail("the topology ends " + std::to_string(c.left()) + " bytes before the grid's block position");
    g.leaves = leafMasks.size();

    // Leaf buffers: value mask (skipped by OpenVDB on a seekable file), then the compressed values.
    c.unlimit(c.full());
    c.limit(uint64_t(g.endPos), "the grid's end position");
    if (delayed.present && delayed.count != g.leaves)
        c.fail("delayed-load metadata lists " + std::to_string(delayed.count) + " leaves, the tree has " +
               std::to_string(g.leaves));
    const bool compressedData = compression & (openvdb::io::COMPRESS_BLOSC | openvdb::io::COMPRESS_ZIP);
    for (size_t l = 0; l < leafMasks.size(); ++l) {
        // A full read decodes the values with the topology's mask, a delayed load with this copy: they
        // must agree for both to read the same bytes.
        if (std::memcmp(c.bytes(kMask3, "leaf value mask"), leafMasks[l], kMask3) != 0)
            c.fail("leaf " + std::to_string(l) + "'s value mask differs from the one in the topology");
        const ValuesRecord r = check_values(c, compression, g.halfFloat, valueBytes, kValues3,
                                            popcount(leafMasks[l], kMask3), kMask3, "a leaf");
        if (delayed.present) {
            if ((compression & openvdb::io::COMPRESS_ACTIVE_MASK) && delayed.meta.getMask(l) != r.mode)
                c.fail("delayed-load metadata disagrees with leaf " + std::to_string(l) + "'s compression mode");
            // OpenVDB skips a compressed leaf by the stored size, and reads past the list when there is none.
            if (compressedData && (!delayed.sizes || delayed.meta.getCompressedSize(l) < 0 ||
                                   uint64_t(delayed.meta.getCompressedSize(l)) != r.dataBytes))
                c.fail("delayed-load metadata disagrees with leaf " + std::to_string(l) + "'s compressed size");
        }
    }
    if (c.left() != 0)
        c.fail("the leaf buffers end " + std::to_string(c.left()) + " bytes before the grid's end position");
    g.treeChecked = true;
}

/// One grid from gridPos: compression flags, metadata, transform, and for float/double trees the tree.
void check_grid(Cursor& c, VdbGridLayout& g)
{
    c.limit(uint64_t(g.endPos), "the grid's end position");
    const uint32_t compression = c.get<uint32_t>("grid compression flags");
    if (compression & ~uint32_t(openvdb::io::COMPRESS_ZIP | openvdb::io::COMPRESS_ACTIVE_MASK |
                                openvdb::io::COMPRESS_BLOSC))
        c.fail("unknown compression flags " + std::to_string(compression));
    DelayedLoad delayed;
    // Which values are halves: Archive::readGrid replaces the grid's metadata with the file's
    // (MetaMap::readMeta clears first), and Grid::readTopology/readBuffers then take the flag from
    // GridBase::saveFloatAsHalf(), the "is_saved_as_half_float" item, false when it is missing; the
    // descriptor's "_HalfFloat" suffix is overridden. Checking by the suffix instead let a file whose
    // item was altered send OpenVDB's bloscFromStream a size read from the middle of the data (fuzz
    // finding, tests/fuzz/regressions/vdb_half_flag_name_altered_blosc_size.vdb).
    bool saveHalf = false;
    check_meta_map(c, "grid metadata count", uint64_t(g.endPos - g.gridPos), &delayed, &saveHalf);
    g.halfFloat = saveHalf;
    check_map(c, 0);
    if (g.instance) {
        if (c.left() != 0) c.fail("an instance grid holds " + std::to_string(c.left()) + " bytes after its transform");
        return;
    }
    if (uint64_t(g.blockPos) < c.pos()) c.fail("the grid's block position lies inside its metadata");
    size_t valueBytes = 0;
    if (g.type == openvdb::FloatGrid::gridType()) valueBytes = 4;
    else if (g.type == openvdb::DoubleGrid::gridType()) valueBytes = 8;
    if (valueBytes == 0) return; // not read by vdb_isofit: checked down to its offsets
    check_tree(c, g, compression, valueBytes, delayed);
}

} // namespace

VdbLayout check_vdb_bytes(const unsigned char* data, size_t size, const std::string& label)
{
    openvdb::initialize(); // the registries of grid types (idempotent)
    Cursor c(data, size, label);
    VdbLayout out;
    out.fileBytes = size;
    const int64_t magic = c.get<int64_t>("magic number");
    if (magic != int64_t(openvdb::OPENVDB_MAGIC))
        throw InputError("'" + label + "' is not a readable .vdb file (no OpenVDB magic number); pass an OpenVDB .vdb file");
    out.fileVersion = c.get<uint32_t>("file version");
    if (out.fileVersion < openvdb::OPENVDB_FILE_VERSION_NODE_MASK_COMPRESSION ||
        out.fileVersion > openvdb::OPENVDB_FILE_VERSION)
        c.fail("file format version " + std::to_string(out.fileVersion) + " is not " +
               std::to_string(openvdb::OPENVDB_FILE_VERSION_NODE_MASK_COMPRESSION) + ".." +
               std::to_string(openvdb::OPENVDB_FILE_VERSION) + " (OpenVDB 3.0 to 10); re-save it with OpenVDB 10");
    c.skip(8, "library version");
    const char hasOffsets = c.get<char>("grid offsets flag");
    if (hasOffsets != 1)
        c.fail("the file has no grid offsets (written to a stream); re-save it as a file with OpenVDB");
    // OpenVDB 10 reads the UUID with boost's operator>>, which skips white space before every character
    // and stops (failbit) at one that is not a hex digit or a hyphen where one belongs: a byte inserted
    // there moved all that follows by one for OpenVDB and not for this check, which then passed a file
    // whose transform string OpenVDB read as 2.4 GB long (vdb fuzz target). So the 36 bytes must be the
    // canonical 8-4-4-4-12 form every OpenVDB writes.
    {
        const unsigned char* uuid = c.bytes(36, "file UUID");
        for (int i = 0; i < 36; ++i) {
            const bool hyphen = i == 8 || i == 13 || i == 18 || i == 23;
            if (hyphen ? uuid[i] != '-' : !std::isxdigit(uuid[i]))
                c.fail("the file UUID '" + std::string(reinterpret_cast<const char*>(uuid), 36) +
                       "' is not 36 hex digits and hyphens (8-4-4-4-12), so OpenVDB would read the header "
                       "that follows from another place");
        }
    }
    check_meta_map(c, "file metadata count", size, nullptr);
    const int32_t gridCount = c.get<int32_t>("grid count");
    // A descriptor takes at least three lengths and three offsets, a grid at least 4 + 4 + 4 bytes more.
    if (gridCount < 0 || uint64_t(gridCount) * 48 > c.left())
        c.fail("the file announces " + std::to_string(gridCount) + " grids, more than its " +
               std::to_string(c.left()) + " bytes left can hold");
    for (int32_t i = 0; i < gridCount; ++i) {
        VdbGridLayout g;
        g.name = c.string("grid name");
        g.type = c.string("grid type");
        static const std::string kHalf = "_HalfFloat";
        if (g.type.size() > kHalf.size() && g.type.compare(g.type.size() - kHalf.size(), kHalf.size(), kHalf) == 0) {
            g.halfFloat = true;
            g.type.resize(g.type.size() - kHalf.size());
        }
        const std::string parent = c.string("instance parent name");
        if (!openvdb::GridBase::isRegistered(g.type)) c.fail("grid type '" + g.type + "' is not known to OpenVDB");
        g.instance = !parent.empty();
        if (g.instance &&
            std::none_of(out.grids.begin(), out.grids.end(),
                         [&](const VdbGridLayout& p) { return !p.instance && p.name == parent; }))
            c.fail("grid '" + g.name + "' is an instance of '" + parent + "', which is not an earlier grid");
        g.gridPos = c.get<int64_t>("grid position");
        g.blockPos = c.get<int64_t>("grid block position");
        g.endPos = c.get<int64_t>("grid end position");
        if (g.gridPos != int64_t(c.pos()))
            c.fail("grid '" + g.name + "' starts at " + std::to_string(g.gridPos) + ", not right after its descriptor");
        if (g.endPos < g.gridPos || uint64_t(g.endPos) > size ||
            (!g.instance && (g.blockPos < g.gridPos || g.blockPos > g.endPos)))
            c.fail("grid '" + g.name + "' has offsets " + std::to_string(g.gridPos) + ", " +
                   std::to_string(g.blockPos) + ", " + std::to_string(g.endPos) + " outside the file or out of order");
        check_grid(c, g);
        c.unlimit(size);
        c.seek(uint64_t(g.endPos), "grid end position");
        out.grids.push_back(std::move(g));
    }
    return out;
}

VdbLayout check_vdb_file(const std::string& path)
{
    const detail::MappedFile file(path);
    switch (file.status()) {
    case detail::MappedFile::Status::Ok: break;
    case detail::MappedFile::Status::CannotOpen:
        throw InputError("cannot open '" + path + "': " + file.reason() + "; check the path");
    case detail::MappedFile::Status::NotRegular:
        throw InputError("cannot read '" + path + "': not a regular file; pass a .vdb file");
    case detail::MappedFile::Status::Empty: throw InputError("'" + path + "' is empty; pass an OpenVDB .vdb file");
    case detail::MappedFile::Status::MapFailed: throw InputError("cannot read '" + path + "': " + file.reason());
    }
    return check_vdb_bytes(file.data(), file.size(), path);
}

} // namespace vdb_isofit
