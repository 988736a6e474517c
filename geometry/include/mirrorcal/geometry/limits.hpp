#pragma once
/// @file limits.hpp
/// Limits on what inputs (options, flags, files) may ask for, checked up front so that a typo
/// or a hostile value is an error naming the field rather than a crash or an exhausted machine
/// (docs/fuzzing.md).

#include <cstdint>

namespace mirrorcal {

/// The largest thread count any option or flag accepts. Thread counts are validated against
/// it everywhere (options' Validate(), the CLI's --threads) before they reach a thread pool or
/// OpenMP: an unchecked --threads 100000 once crashed PCL's OpenMP FPFH.
inline constexpr int kMaxThreads = 256;

/// The largest sensor a cell may describe, width * height (2^26 = 67 M pixels, about 8K x 8K;
/// depth sensors have at most a few M): ValidateCell refuses more, so that a typo in
/// resolution_px is an error naming the key rather than a simulator that runs out of memory.
inline constexpr std::int64_t kMaxSensorPixels = std::int64_t{1} << 26;

}  // namespace mirrorcal
