/// @file output_file.cpp
/// Why a table of fixed slots: a signal handler may not allocate or lock, so the paths it unlinks live in
/// static storage, and a slot is published (state kLive) before mkstemp() creates the file in it: there is
/// no moment when a temporary file exists that the handler cannot see. The handler may read a slot while
/// mkstemp() fills in its name; it then unlinks a name that does not exist, which is harmless.
#include "vdb_isofit/output_file.h"

#include "vdb_isofit/errors.h"

#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <streambuf>
#include <vector>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

namespace vdb_isofit {

namespace {

constexpr int kSlots = 64;
constexpr size_t kPathMax = 4096;
enum : int { kFree = 0, kClaimed = 1, kLive = 2 };
struct Slot
{
    std::atomic<int> state{kFree};
    char path[kPathMax];
};
Slot g_slots[kSlots];

std::atomic<testing::WriteFn> g_write{nullptr};

long do_write(int fd, const void* data, size_t size)
{
    const testing::WriteFn fn = g_write.load(std::memory_order_relaxed);
    return fn ? fn(fd, data, size) : long(::write(fd, data, size));
}

int claim_slot()
{
    for (int i = 0; i < kSlots; ++i) {
        int expected = kFree;
        if (g_slots[i].state.compare_exchange_strong(expected, kClaimed)) return i;
    }
    return -1;
}

void release_slot(int slot)
{
    if (slot >= 0) g_slots[slot].state.store(kFree, std::memory_order_release);
}

extern "C" void cleanup_and_reraise(int sig)
{
    const int saved = errno;
    remove_temp_files();
    std::signal(sig, SIG_DFL);  // the default action runs when this handler returns
    std::raise(sig);
    errno = saved;
}

} // namespace

/// A buffered, seekable streambuf over the OutputFile's descriptor; writes go through OutputFile::write so
/// that a full disk is reported once, with errno, and the temporary file is removed at once.
struct OutputFile::Stream : std::streambuf
{
    explicit Stream(OutputFile& f) : file(f), buffer(1 << 16), os(this) { setp(buffer.data(), buffer.data() + buffer.size()); }

    bool flush_buffer()
    {
        const size_t n = size_t(pptr() - pbase());
        if (n == 0) return true;
        if (failed) return false;
        try {
            file.write(pbase(), n);
        } catch (const OutputError& e) {
            failed = true;
            error = e.what();
            return false;
        }
        setp(buffer.data(), buffer.data() + buffer.size());
        return true;
    }
    int_type overflow(int_type c) override
    {
        if (!flush_buffer()) return traits_type::eof();
        if (!traits_type::eq_int_type(c, traits_type::eof())) {
            *pptr() = traits_type::to_char_type(c);
            pbump(1);
        }
        return traits_type::not_eof(c);
    }
    int sync() override { return flush_buffer() ? 0 : -1; }
    pos_type seekoff(off_type off, std::ios_base::seekdir dir, std::ios_base::openmode) override
    {
        if (!flush_buffer() || file.mFd < 0) return pos_type(off_type(-1));
        const int whence = dir == std::ios_base::beg ? SEEK_SET : dir == std::ios_base::cur ? SEEK_CUR : SEEK_END;
        const off_t r = ::lseek(file.mFd, off_t(off), whence);
        return r < 0 ? pos_type(off_type(-1)) : pos_type(off_type(r));
    }
    pos_type seekpos(pos_type pos, std::ios_base::openmode which) override
    {
        return seekoff(off_type(pos), std::ios_base::beg, which);
    }

    OutputFile& file;
    std::vector<char> buffer;
    std::ostream os;
    bool failed = false;
    std::string error;
};

OutputFile::OutputFile(const std::string& path) : mPath(path)
{
    namespace fs = std::filesystem;
    const fs::path target(path);
    const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
    std::error_code ec;
    if (!fs::is_directory(dir, ec))
        throw OutputError("cannot write " + path + ": directory '" + dir.string() + "' does not exist (create it first)");
    const std::string tmpl = (dir / ("." + target.filename().string() + ".tmpXXXXXX")).string();
    if (tmpl.size() >= kPathMax) throw OutputError("cannot write " + path + ": path too long");
    mSlot = claim_slot();
    if (mSlot < 0) throw OutputError("cannot write " + path + ": more than 64 outputs open at once");
    Slot& s = g_slots[mSlot];
    std::memcpy(s.path, tmpl.c_str(), tmpl.size() + 1);
    s.state.store(kLive, std::memory_order_release);  // visible to the handler before the file exists
    mFd = ::mkstemp(s.path);
    if (mFd < 0) {
        const int err = errno;
        release_slot(mSlot);
        mSlot = -1;
        throw OutputError("cannot write " + path + ": cannot create a file in '" + dir.string() + "' (" +
                          std::strerror(err) + "; check that the directory is writable)");
    }
}

OutputFile::~OutputFile()
{
    if (mFd >= 0) ::close(mFd);
    if (mSlot >= 0) {
        ::unlink(g_slots[mSlot].path);
        release_slot(mSlot);
    }
}

std::string OutputFile::tempPath() const { return mSlot >= 0 ? std::string(g_slots[mSlot].path) : std::string(); }

void OutputFile::fail(const std::string& what, int err)
{
    if (mFd >= 0) ::close(mFd);
    mFd = -1;
    if (mSlot >= 0) {
        ::unlink(g_slots[mSlot].path);
        release_slot(mSlot);
        mSlot = -1;
    }
    std::string msg = "cannot write " + mPath + ": " + what + " (" + std::strerror(err) + ")";
    if (err == ENOSPC || err == EDQUOT) msg += "; free some space or write elsewhere; no file was written";
    throw OutputError(msg);
}

void OutputFile::write(const void* data, size_t size)
{
    if (mFd < 0) throw OutputError("cannot write " + mPath + ": the file was already closed after an error");
    const char* p = static_cast<const char*>(data);
    while (size > 0) {
        const long n = do_write(mFd, p, size);
        if (n < 0) {
            if (errno == EINTR) continue;
            fail("write failed", errno);
        }
        if (n == 0) fail("write failed", ENOSPC);  // no progress: the file system is full
        p += n;
        size -= size_t(n);
    }
}

std::ostream& OutputFile::stream()
{
    if (!mStream) mStream = std::make_unique<Stream>(*this);
    return mStream->os;
}

void OutputFile::commit()
{
    if (mStream) {
        mStream->os.flush();
        if (mStream->failed) throw OutputError(mStream->error);
        if (!mStream->os) fail("write failed", errno ? errno : EIO);
    }
    if (mFd < 0) throw OutputError("cannot write " + mPath + ": the file was already closed after an error");
    // mkstemp creates 0600; give the output the usual permissions (subject to the umask).
    const mode_t mask = ::umask(0);
    ::umask(mask);
    ::fchmod(mFd, 0666 & ~mask);
    const int fd = mFd;
    mFd = -1;
    if (::close(fd) != 0) fail("closing failed", errno);
    if (std::rename(g_slots[mSlot].path, mPath.c_str()) != 0) fail("renaming the temporary file failed", errno);
    release_slot(mSlot);
    mSlot = -1;
}

void write_file_atomically(const std::string& path, const std::string& data)
{
    OutputFile f(path);
    f.write(data.data(), data.size());
    f.commit();
}

void remove_temp_files() noexcept
{
    for (Slot& s : g_slots)
        if (s.state.load(std::memory_order_acquire) == kLive) ::unlink(s.path);
}

void install_signal_cleanup()
{
    struct sigaction sa;
    std::memset(&sa, 0, sizeof sa);
    sa.sa_handler = cleanup_and_reraise;
    sigemptyset(&sa.sa_mask);
    for (int sig : {SIGINT, SIGTERM, SIGHUP}) sigaction(sig, &sa, nullptr);
}

namespace testing {
void set_write_function(WriteFn fn) { g_write.store(fn); }
} // namespace testing

} // namespace vdb_isofit
