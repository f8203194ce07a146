#pragma once
/// @file errors.h
/// Typed exceptions of vdb_isofit. The library reports every failure by throwing one of these; it never
/// exits and never prints. Each message names the problem and, where there is one, the fix, in one line,
/// so that the CLI can print it as it is.

#include <stdexcept>
#include <string>

namespace vdb_isofit {

/// Base of every exception the library throws.
class Error : public std::runtime_error
{
public:
    using std::runtime_error::runtime_error;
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
