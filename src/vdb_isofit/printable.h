#pragma once
/// @file printable.h
/// The one escaping of a file's bytes before they reach a message (issue 11: bytes of a corrupt file
/// reached stderr unescaped, not valid UTF-8).

#include <cstddef>
#include <string>
#include <string_view>

namespace vdb_isofit {

/// `text` safe to print on a terminal or in a log: every byte that is an ASCII control character (below
/// 0x20, and 0x7f) or not part of a well-formed UTF-8 sequence is written as `\xNN`; printable ASCII and
/// valid UTF-8 (accented paths) stay as they are. Applied to every error message and progress line the
/// CLI prints, to the stats JSON's strings, and to the names vdb_check quotes. Cost O(text size).
std::string printable(std::string_view text);

/// printable() of at most the first `maxBytes` bytes of `text`, then "... (N bytes in all)" when it is
/// longer: for text a library reports about a file (an OpenVDB or ITK exception), which can quote the
/// file's own bytes at any length (a corrupt .vdb made OpenVDB quote a 2.4 GB type name, vdb fuzz target).
std::string printable_excerpt(std::string_view text, size_t maxBytes = 1000);

} // namespace vdb_isofit
