#pragma once
/// @file random.hpp
/// Counter-based hashing for reproducible randomness: every random choice in mirrorcal's
/// simulator, datasets and studies is a pure function of (seed, stream ids, counter), so results
/// never depend on thread count or order. SplitMix64's finaliser (Steele, Lea, Flood 2014,
/// "Fast splittable pseudorandom number generators").

#include <cstdint>

namespace mirrorcal::datasets {

/// SplitMix64 finaliser: a bijective 64-bit mix.
inline std::uint64_t Mix64(std::uint64_t z) {
  z += 0x9e3779b97f4a7c15ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

/// Combines a key with another value (order matters).
inline std::uint64_t HashCombine(std::uint64_t a, std::uint64_t b) { return Mix64(a ^ Mix64(b)); }

}  // namespace mirrorcal::datasets
