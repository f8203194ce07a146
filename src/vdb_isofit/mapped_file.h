#pragma once
/// @file mapped_file.h
/// A read-only memory map of a whole regular file, for the structural checks that walk a file's bytes
/// before a library parses it (vdb_check.h, dicom_check.h). Internal to the library.

#include <cstddef>
#include <string>

namespace vdb_isofit::detail {

class MappedFile
{
public:
    enum class Status { Ok, CannotOpen, NotRegular, Empty, MapFailed };
    /// Maps `path`; status() says why not when it could not. Never throws.
    explicit MappedFile(const std::string& path);
    ~MappedFile();
    MappedFile(const MappedFile&) = delete;
    MappedFile& operator=(const MappedFile&) = delete;

    Status status() const { return mStatus; }
    /// strerror of the failed call (CannotOpen, MapFailed), else "".
    const std::string& reason() const { return mReason; }
    const unsigned char* data() const { return mData; }
    size_t size() const { return mSize; }

private:
    Status mStatus = Status::Ok;
    std::string mReason;
    const unsigned char* mData = nullptr;
    size_t mSize = 0;
};

} // namespace vdb_isofit::detail
