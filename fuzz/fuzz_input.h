#pragma once
/// @file fuzz_input.h
/// Shared by the libFuzzer targets: the project's readers take paths, so each input is written to a
/// private temporary file (in /dev/shm when it exists: no disk traffic) with the extension the reader
/// expects, then read through the reader exactly as the CLI reads it. An InputError (or any
/// vdb_isofit::Error) is the expected answer to a bad file; anything else escaping (std::bad_alloc, an
/// OpenVDB exception, a crash) is a finding.

#include "vdb_isofit/errors.h"

#include <cstdint>
#include <cstdio>
#include <string>
#include <unistd.h>

namespace vdb_isofit_fuzz {

/// A file holding the fuzzer's bytes, removed when the object goes away. One name per process, so
/// several targets (or -jobs) can run at once.
class InputFile
{
public:
    InputFile(const uint8_t* data, size_t size, const std::string& extension)
    {
        const char* dir = ::access("/dev/shm", W_OK) == 0 ? "/dev/shm" : (getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp");
        mPath = std::string(dir) + "/vdb_isofit_fuzz_" + std::to_string(::getpid()) + extension;
        FILE* f = std::fopen(mPath.c_str(), "wb");
        if (!f) std::abort();
        if (size && std::fwrite(data, 1, size, f) != size) std::abort();
        std::fclose(f);
    }
    ~InputFile() { std::remove(mPath.c_str()); }
    const std::string& path() const { return mPath; }

private:
    std::string mPath;
};

/// Run `read` on the input; the library's own errors are the expected outcome of a bad file.
template<typename Read>
int run(const uint8_t* data, size_t size, const std::string& extension, Read read)
{
    InputFile file(data, size, extension);
    try {
        read(file.path());
    } catch (const vdb_isofit::Error&) {
    }
    return 0;
}

} // namespace vdb_isofit_fuzz
