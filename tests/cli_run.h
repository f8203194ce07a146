#pragma once
/// @file cli_run.h
/// Running the built vdb_isofit CLI from a test (VDB_ISOFIT_CLI, tests/CMakeLists.txt): its exit status
/// and what it printed on stdout and stderr (captured in the test case's own temp_dir(), helpers.h).

#include "helpers.h"

#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <sys/wait.h>

namespace vdb_isofit::test {

struct CliResult
{
    int status = -1;  ///< exit status (-1: killed by a signal)
    std::string out, err;
};

inline std::string slurp(const std::string& path)
{
    std::ifstream in(path);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

/// `vdb_isofit ARGS` through the shell (quote paths with q()).
inline CliResult run_cli(const std::string& args)
{
    const std::string out = temp_path("cli_stdout.txt"), err = temp_path("cli_stderr.txt");
    const std::string cmd = std::string("\"") + VDB_ISOFIT_CLI + "\" " + args + " >\"" + out + "\" 2>\"" + err + "\"";
    const int rc = std::system(cmd.c_str());
    CliResult r;
    r.status = WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
    r.out = slurp(out);
    r.err = slurp(err);
    return r;
}

/// Number of lines (newlines) in `s`.
inline size_t lines(const std::string& s)
{
    size_t n = 0;
    for (char c : s) n += c == '\n';
    return n;
}

/// `s` in double quotes, for a shell command line.
inline std::string q(const std::string& s) { return "\"" + s + "\""; }

} // namespace vdb_isofit::test
