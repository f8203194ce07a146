#pragma once
/// @file timer.h
/// Wall-clock seconds for the stages' stats (std::chrono::steady_clock, so never negative).

#include <chrono>

namespace vdb_isofit {
namespace detail {

using Clock = std::chrono::steady_clock;

/// Seconds elapsed since t0.
inline double seconds_since(Clock::time_point t0)
{
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

} // namespace detail
} // namespace vdb_isofit
