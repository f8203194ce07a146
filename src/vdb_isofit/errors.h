#pragma once
/// @file errors.h
/// Typed exceptions of vdb_isofit. The library reports every failure by throwing one of these; it never
/// exits and never prints. Each message names the problem and, where there is one, the fix, in one line,
/// so that the CLI can print it as it is.

#include <stdexcept>
#include <string>
#include <string_view>

namespace vdb_isofit {

/// `text` safe to print on a terminal or in a log: every byte that is an ASCII control character (below
/// 0x20, and 0x7f) or not part of a well-formed UTF-8 sequence is written as `\xNN`; printable ASCII and
/// valid UTF-8 (accented paths) stay as they are. Bytes of a corrupt file (grid names, header fields,
/// OpenVDB's messages quoting them) reach messages only through this, because every Error applies it.
/// Cost O(text size).
std::string printable(std::string_view text);

/// Base of every exception the library throws. The message is passed through printable(), so no raw
/// byte of an input file can reach stderr through what().
class Error : public std::runtime_error
{
public:
    explicit Error(const std::string& what) : std::runtime_error(printable(what)) {}
    explicit Error(const char* what) : Error(std::string(what)) {}
};

/// The input is unusable: missing or unreadable file, not a .vdb, truncated, no such grid,
/// non-scalar grid, empty grid, frustum transform, unreadable scan header.
class InputError : public Error
{
public:
    using Error::Error;
};

/// The iso-value is crossed by no voxel: the requested iso-surface is empty.
class NoSurfaceError : public InputError
{
public:
    using InputError::InputError;
};

/// An option is out of its documented range or options contradict each other.
class OptionError : public Error
{
public:
    using Error::Error;
};

/// An output file cannot be written (directory missing, no permission, disk full).
class OutputError : public Error
{
public:
    using Error::Error;
};

/// An internal invariant was broken (a bug): e.g. a mutation left the mesh non-manifold.
class InternalError : public Error
{
public:
    using Error::Error;
};

} // namespace vdb_isofit
