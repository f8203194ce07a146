#pragma once
/// @file output_file.h
/// How every output file is written: to a temporary file created (mkstemp) in the destination's directory,
/// with every write checked (a full disk, ENOSPC, is an OutputError naming the file and the cause), then
/// renamed over the destination. A failure, an exception or a destructor before commit() removes the
/// temporary file, so no partial output and no temporary is ever left behind. Live temporary files are also
/// kept in a fixed table that remove_temp_files() empties without allocating: the programs call
/// install_signal_cleanup() so that SIGINT, SIGTERM or SIGHUP during a write leaves no temporary file.

#include <cstddef>
#include <ostream>
#include <memory>
#include <string>

namespace vdb_isofit {

/// One output being written. Not copyable; use from one thread.
class OutputFile
{
public:
    /// Create the temporary file next to `path` (".NAME.tmpXXXXXX", mode 0666 & ~umask at commit).
    /// Throws OutputError when the directory is missing or not writable (the message says which and how
    /// to fix it). Cost: one mkstemp.
    explicit OutputFile(const std::string& path);
    /// Removes the temporary file unless commit() succeeded.
    ~OutputFile();
    OutputFile(const OutputFile&) = delete;
    OutputFile& operator=(const OutputFile&) = delete;

    /// Append `size` bytes. Throws OutputError (with strerror, e.g. "No space left on device") and removes
    /// the temporary file on a failed or short write.
    void write(const void* data, size_t size);
    /// A seekable binary stream over the same file (buffered; for writers that take a std::ostream, such
    /// as OpenVDB's archives). Its failures surface as an OutputError from commit(), or from the stream's
    /// next write once the file is gone.
    std::ostream& stream();
    /// Flush, close (checked), set the permissions, rename over the destination. Throws OutputError and
    /// removes the temporary file on any failure.
    void commit();

    const std::string& path() const { return mPath; }
    /// The temporary file's path (empty after commit() or a failure).
    std::string tempPath() const;

private:
    [[noreturn]] void fail(const std::string& what, int err);
    std::string mPath;
    int mSlot = -1;  // entry in the signal-safe table of live temporary files
    int mFd = -1;
    struct Stream;
    std::unique_ptr<Stream> mStream;
};

/// Write `data` to `path` through an OutputFile (see above).
void write_file_atomically(const std::string& path, const std::string& data);

/// Unlink every live temporary file. Async-signal-safe (reads a fixed table, calls only unlink).
void remove_temp_files() noexcept;

/// Install handlers for SIGINT, SIGTERM and SIGHUP that call remove_temp_files() and then re-raise the
/// signal with its default action (the process ends as it would have, exit status 128 + signal in a shell).
/// For programs (the CLI tools); the library itself never installs handlers.
void install_signal_cleanup();

namespace testing {
/// Fault injection for the tests: every write of an OutputFile goes through `fn` (signature of ::write)
/// while it is set; nullptr restores ::write. Lets a test fail a write mid-file (e.g. ENOSPC after N bytes).
using WriteFn = long (*)(int fd, const void* data, size_t size);
void set_write_function(WriteFn fn);
} // namespace testing

} // namespace vdb_isofit
