/// @file mapped_file.cpp
/// Read-only memory map of a whole file (mapped_file.h). Mapped, not read: the checks touch only the
/// headers of a file's elements, so a 300 MB .vdb or a multi-frame DICOM costs its page tables, not a copy.

#include "vdb_isofit/mapped_file.h"

#include <cerrno>
#include <cstring>

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

namespace vdb_isofit::detail {

MappedFile::MappedFile(const std::string& path)
{
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) {
        mStatus = Status::CannotOpen;
        mReason = std::strerror(errno);
        return;
    }
    struct stat st;
    if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
        ::close(fd);
        mStatus = Status::NotRegular;
        return;
    }
    if (st.st_size == 0) {
        ::close(fd);
        mStatus = Status::Empty;
        return;
    }
    void* map = ::mmap(nullptr, size_t(st.st_size), PROT_READ, MAP_PRIVATE, fd, 0);
    const int err = errno;
    ::close(fd);
    if (map == MAP_FAILED) {
        mStatus = Status::MapFailed;
        mReason = std::strerror(err);
        return;
    }
    mData = static_cast<const unsigned char*>(map);
    mSize = size_t(st.st_size);
}

MappedFile::~MappedFile()
{
    if (mData) ::munmap(const_cast<unsigned char*>(mData), mSize);
}

} // namespace vdb_isofit::detail
