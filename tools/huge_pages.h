#pragma once
/// @file huge_pages.h
/// Transparent huge pages for malloc's heap through glibc's tunable glibc.malloc.hugetlb=1 (glibc >= 2.35).
/// Tunables are read only at process start, so there is no call for it: the environment must hold it
/// when the CLI starts. The launcher (vdb_isofit_launcher.cpp, the `vdb_isofit` users run) sets it and
/// executes the CLI proper once; the CLI run directly re-executes itself with it (a second start-up of
/// ~0.17 s with ITK's and OpenVDB's libraries, which the launcher avoids: vessel256 whole run 1.70 ->
/// 1.34 s).
///
/// Why huge pages: the volume stages touch every page of the grids once (leaf buffers, pyramid levels,
/// marking trees), and on a virtual machine a 4 KiB page fault costs ~4.4 us of CPU (measured: first touch
/// of 64 MiB, 0.29 s CPU; with MADV_HUGEPAGE 0.01 s). Measured on the 512^3 CT vessel's volume stages:
/// 195k -> 13k page faults, task clock 7.5-11.7 -> 5.9-7.1 s (one thread, loaded machine); on the 256^3
/// one 31k -> 4k faults, -10 to -15% CPU; same output bytes (allocation addresses never reach results).
/// Only when the kernel gives huge pages on request ("[madvise]"; "[always]" needs nothing, "[never]"
/// gives nothing) and the user has not set the tunable; VDB_ISOFIT_HUGETLB (any value, e.g. 0) turns it
/// off, and marks a process that was started with it already.

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

namespace vdb_isofit_cli {

/// What request_huge_pages() changed in the environment, to undo it when the exec fails.
struct HugePagesEnv
{
    bool changed = false;
    bool hadTunables = false;
    std::string tunables;
};

/// Puts glibc.malloc.hugetlb=1 into GLIBC_TUNABLES and sets VDB_ISOFIT_HUGETLB=1 when it applies (see the
/// file comment); changed == false and the environment untouched otherwise.
inline HugePagesEnv request_huge_pages()
{
    HugePagesEnv env;
    if (std::getenv("VDB_ISOFIT_HUGETLB")) return env;  // started with it already, or turned off
    const char* tunables = std::getenv("GLIBC_TUNABLES");
    if (tunables && std::strstr(tunables, "glibc.malloc.hugetlb")) return env;
    char mode[128] = {0};
    if (std::FILE* f = std::fopen("/sys/kernel/mm/transparent_hugepage/enabled", "r")) {
        if (!std::fgets(mode, sizeof mode, f)) mode[0] = 0;
        std::fclose(f);
    }
    if (!std::strstr(mode, "[madvise]")) return env;
    env.hadTunables = tunables != nullptr;
    if (tunables) env.tunables = tunables;
    const std::string value = tunables && *tunables ? std::string(tunables) + ":glibc.malloc.hugetlb=1"
                                                    : std::string("glibc.malloc.hugetlb=1");
    setenv("VDB_ISOFIT_HUGETLB", "1", 1);
    setenv("GLIBC_TUNABLES", value.c_str(), 1);
    env.changed = true;
    return env;
}

/// Restores what request_huge_pages() changed.
inline void undo_huge_pages(const HugePagesEnv& env)
{
    if (!env.changed) return;
    if (env.hadTunables) setenv("GLIBC_TUNABLES", env.tunables.c_str(), 1);
    else unsetenv("GLIBC_TUNABLES");
    unsetenv("VDB_ISOFIT_HUGETLB");
}

} // namespace vdb_isofit_cli
