#pragma once
/// @file cli_args.h
/// The command-line argument loop shared by the programs in tools/ and bench/ (header-only, no library
/// code): options with values, numbers checked once, positional arguments into named slots, and one
/// UsageError type that every main() turns into "<tool>: <message>" + usage on stderr and exit status 2.

#include <cmath>
#include <cstdlib>
#include <initializer_list>
#include <stdexcept>
#include <string>
#include <utility>

namespace vdb_isofit::cli {

/// A bad command line (exit status 2).
struct UsageError : std::runtime_error
{
    using std::runtime_error::runtime_error;
};

/// `v` as a finite number, else UsageError "<opt> needs a number, not '<v>'".
inline double parse_number(const std::string& opt, const std::string& v)
{
    char* end = nullptr;
    const double x = std::strtod(v.c_str(), &end);
    if (v.empty() || end == v.c_str() || *end != '\0' || !std::isfinite(x))
        throw UsageError(opt + " needs a number, not '" + v + "'");
    return x;
}

/// `v` as an integer in [lo, hi], else UsageError naming the range.
inline int parse_int(const std::string& opt, const std::string& v, int lo, int hi)
{
    const double x = parse_number(opt, v);
    if (x != std::floor(x) || x < lo || x > hi)
        throw UsageError(opt + " needs an integer in " + std::to_string(lo) + ".." + std::to_string(hi) + ", not '" +
                         v + "'");
    return int(x);
}

/// Walks argv once: `while (a.next()) { if (a.is("--iso")) iso = a.number(); ... else a.positional({&in, &out}); }`
class Args
{
public:
    Args(int argc, char** argv) : mArgc(argc), mArgv(argv) {}

    /// Advance to the next argument; false after the last.
    bool next()
    {
        if (++mI >= mArgc) return false;
        mArg = mArgv[mI];
        return true;
    }
    const std::string& arg() const { return mArg; }
    bool is(const char* name) const { return mArg == name; }
    bool is(const char* name, const char* alias) const { return mArg == name || mArg == alias; }

    /// The value that follows the current option, else UsageError "<opt> needs a value".
    std::string value()
    {
        if (mI + 1 >= mArgc) throw UsageError(mArg + " needs a value");
        return mArgv[++mI];
    }
    double number() { return parse_number(mArg, value()); }
    int integer(int lo, int hi) { return parse_int(mArg, value(), lo, hi); }

    /// The current argument as the first empty slot; UsageError for an unknown option ("-x") or when every
    /// slot is taken.
    void positional(std::initializer_list<std::string*> slots)
    {
        if (mArg.size() > 1 && mArg[0] == '-') throw UsageError("unknown option " + mArg);
        for (std::string* s : slots)
            if (s->empty()) {
                *s = mArg;
                return;
            }
        throw UsageError("too many arguments ('" + mArg + "')");
    }

private:
    int mArgc;
    char** mArgv;
    int mI = 0;
    std::string mArg;
};

} // namespace vdb_isofit::cli
