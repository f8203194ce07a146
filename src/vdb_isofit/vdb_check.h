#pragma once
/// @file vdb_check.h
/// Bounded reading of .vdb files: a structural check of the whole file against its size, made before
/// OpenVDB parses any of it. OpenVDB's readers trust every count and length in the file (a string length,
/// a metadata size, a root node's child count, a compressed block's size) and do not check the stream
/// for failure, so a few flipped bytes make them allocate gigabytes or loop for minutes. This walks the
/// same layout OpenVDB 10 reads (io::File header, file MetaMap, GridDescriptors, per grid: compression
/// flags, MetaMap, Transform, tree topology and leaf buffers) and checks each field against the bytes the
/// file has left, without allocating more than a small multiple of the file's size.
///
/// What is checked:
/// - header: the magic, file version 222..224 (written by OpenVDB 3.0 and later), grid offsets present;
/// - every string and metadata length against the bytes left; fixed-size metadata types hold exactly
///   their size; OpenVDB's delayed-load metadata ("file_delayed_load") is consistent with its length and
///   with the grid's leaves (count, per-leaf mask byte, per-leaf compressed size);
/// - every grid descriptor: known grid and map types, gridPos right after the descriptor, gridPos <=
///   blockPos <= endPos <= file size, an instance's parent earlier in the file;
/// - for float and double trees (Tree_float_5_4_3, Tree_double_5_4_3, also saved as half): the root's
///   tile and child counts against the bytes left, child origins aligned and strictly increasing,
///   every internal node's masks and compressed values, the topology ending exactly at blockPos, and every
///   leaf buffer's compressed block (zip/blosc sizes, blosc headers) ending exactly at endPos.
///   Grids of other value types are checked down to their transform (vdb_isofit never reads their trees).
///
/// After the check, OpenVDB's reading of the file allocates at most about 40x the file's size (an
/// internal node of 32768 tiles, 256 KiB in memory, takes 8 KiB of masks in the file) and ends in one
/// pass; a truncated file fails here at once.
///
/// Cost: one pass over the file's bytes (memory-mapped), no decompression; a small fraction of the read.

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace vdb_isofit {

/// Where one grid lies in the file, as the check found it.
struct VdbGridLayout
{
    std::string name;           ///< unique name in the file (GridDescriptor::uniqueName)
    std::string type;           ///< grid type without the "_HalfFloat" suffix, e.g. "Tree_float_5_4_3"
    bool halfFloat = false;     ///< values saved as 16-bit halves
    bool instance = false;      ///< shares the tree of an earlier grid
    bool treeChecked = false;   ///< the topology and leaf buffers were walked (float/double trees)
    int64_t gridPos = 0, blockPos = 0, endPos = 0; ///< byte offsets of the grid, its leaf buffers, its end
    size_t leaves = 0;          ///< leaf nodes (when treeChecked)
    size_t internalNodes = 0;   ///< internal nodes of both levels (when treeChecked)
};

/// The file's layout.
struct VdbLayout
{
    uint32_t fileVersion = 0;   ///< 222..224
    size_t fileBytes = 0;       ///< size of the file
    std::vector<VdbGridLayout> grids;
};

/// Check `size` bytes of a .vdb file held in memory. `label` names the file in messages (its path).
/// Throws InputError naming the file, the byte offset and the first inconsistency found.
VdbLayout check_vdb_bytes(const unsigned char* data, size_t size, const std::string& label);

/// Check the file at `path` (memory-mapped, read-only). Throws InputError for a missing, unreadable or
/// inconsistent file.
VdbLayout check_vdb_file(const std::string& path);

} // namespace vdb_isofit
