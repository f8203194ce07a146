#pragma once
/// @file leaf_load.h
/// Loading one delay-loaded OpenVDB leaf buffer so that a block that fails to decode cannot corrupt the
/// heap (found by the vdb fuzz target under ASan/UBSan, tests/fuzz/regressions/vdb_bad_block_leaf_half_loaded.vdb).
///
/// OpenVDB 10's LeafBuffer keeps the voxel array and the out-of-core FileInfo in one union, told apart by
/// the out-of-core flag. LeafBuffer::doLoad() hands the FileInfo to a unique_ptr, allocates the voxel array
/// in its place and decodes the block; if decoding throws (a zip/blosc block that does not inflate to the
/// leaf's size: "Expected to decompress 2048 bytes, got -1 bytes"), the FileInfo is freed but the flag still
/// says out-of-core, so the leaf's destructor deletes the voxel array as a FileInfo (measured: "member call
/// on misaligned address 0xbebebebebebebebe" in ~shared_ptr, i.e. uninitialised heap read as pointers).
/// load_leaf_buffer() marks such a buffer in-core again (its array is then an ordinary, partly filled
/// buffer, freed as one) and rethrows, so the caller's InputError is the only effect.
/// Cost: nothing on the normal path (one try block around the load).

#include <openvdb/tree/LeafNode.h>

namespace vdb_isofit {
/// Tag of the LeafNode specialisation below; never instantiated otherwise.
struct LeafBufferRepair;
} // namespace vdb_isofit

namespace openvdb {
OPENVDB_USE_VERSION_NAMESPACE
namespace OPENVDB_VERSION_NAME {
namespace tree {
/// LeafBuffer befriends every LeafNode specialisation (to let the node manage its buffer); this one, for a
/// tag type of vdb_isofit, uses that access only to clear the out-of-core flag of a buffer whose load threw.
template<>
class LeafNode<vdb_isofit::LeafBufferRepair, 3>
{
public:
    template<typename T, Index Log2Dim>
    static void markInCore(LeafBuffer<T, Log2Dim>& buffer)
    {
        buffer.setOutOfCore(false);
    }
};
} // namespace tree
} // namespace OPENVDB_VERSION_NAME
} // namespace openvdb

namespace vdb_isofit {

/// Load `buffer` (a no-op when it is in core already); on any exception the buffer is left a valid
/// in-core buffer (values undefined) and the exception is rethrown.
template<typename T, openvdb::Index Log2Dim>
void load_leaf_buffer(openvdb::tree::LeafBuffer<T, Log2Dim>& buffer)
{
    try {
        buffer.data();
    } catch (...) {
        // doLoad() has freed the FileInfo already (its unique_ptr), and the union holds the new array
        // (or nullptr if allocate() threw): in-core is the state that matches.
        if (buffer.isOutOfCore()) openvdb::tree::LeafNode<LeafBufferRepair, 3>::markInCore(buffer);
        throw;
    }
}

} // namespace vdb_isofit
