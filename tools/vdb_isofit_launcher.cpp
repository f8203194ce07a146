// vdb_isofit: the command users run. It starts the CLI proper, vdb_isofit-core (tools/vdb_isofit.cpp),
// with glibc's huge pages for malloc's heap already in the environment (huge_pages.h), so the CLI starts
// once. It links nothing but the C and C++ runtimes: starting it costs ~1 ms, where the CLI's own start
// (OpenVDB, TBB, ITK and GDCM, their relocations and static initializers) costs ~0.17 s.
//
// Where the CLI proper is: next to this program (the build tree), else in the install's libexec directory
// relative to it (VDB_ISOFIT_BIN_TO_LIBEXEC, set by CMake), so a moved installation still runs. Arguments,
// environment, standard streams and the process itself (exec keeps its id, so signals reach the CLI) pass
// through unchanged.
#include "huge_pages.h"

#include <cerrno>
#include <climits>
#include <cstdio>
#include <cstring>
#include <string>
#include <unistd.h>

#ifndef VDB_ISOFIT_BIN_TO_LIBEXEC
#define VDB_ISOFIT_BIN_TO_LIBEXEC "../libexec"
#endif

int main(int, char* argv[])
{
    char self[PATH_MAX];
    const ssize_t n = readlink("/proc/self/exe", self, sizeof self - 1);
    std::string dir = n > 0 ? std::string(self, size_t(n)) : std::string(argv[0] ? argv[0] : "");
    const size_t slash = dir.rfind('/');
    dir = slash == std::string::npos ? std::string(".") : dir.substr(0, slash);
    const std::string candidates[2] = {dir + "/vdb_isofit-core",
                                       dir + "/" VDB_ISOFIT_BIN_TO_LIBEXEC "/vdb_isofit-core"};
    const vdb_isofit_cli::HugePagesEnv env = vdb_isofit_cli::request_huge_pages();
    // Mark the environment either way, so that the CLI never re-executes itself for huge pages.
    if (!env.changed) setenv("VDB_ISOFIT_HUGETLB", "0", /*overwrite=*/0);  // a value the user set stays
    int err = ENOENT;
    std::string tried;
    for (const std::string& path : candidates) {
        execv(path.c_str(), argv);
        if (errno != ENOENT) {
            err = errno;
            tried = path;
            break;
        }
        tried += (tried.empty() ? "" : " or ") + path;
    }
    std::fprintf(stderr, "vdb_isofit: cannot start the CLI proper %s (%s); the installation is incomplete or "
                         "damaged: reinstall vdb_isofit\n", tried.c_str(), std::strerror(err));
    return 2;
}
