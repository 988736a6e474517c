#pragma once
/// @file random.hpp
/// Counter-based hashing for reproducible randomness: every random choice in mirrorcal's
/// simulator, datasets and studies is a pure function of (seed, stream ids, counter), so results
/// never depend on thread count or order. SplitMix64's finaliser (Steele, Lea, Flood 2014,
/// "Fast splittable pseudorandom number generators").

#include <cstddef>
#include <cstdint>
#include <string>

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

/// FNV-1a 64 (Fowler, Noll, Vo; offset basis 14695981039346656037, prime 2^40 + 2^8 + 0xb3),
/// fed incrementally. Its values are part of mirrorcal's files: the capture hash
/// (docs/formats.md) that calibration files and evaluation-set indexes store, and the studies'
/// cell hash, so it cannot change. Each step is h = (h ^ byte) * prime.
struct Fnv1a64 {
  std::uint64_t h = 14695981039346656037ull;
  void Update(const void* data, std::size_t n) {
    const auto* p = static_cast<const unsigned char*>(data);
    std::uint64_t x = h;
    for (std::size_t i = 0; i < n; ++i) x = (x ^ p[i]) * 1099511628211ull;
    h = x;
  }
  void Update(const std::string& s) { Update(s.data(), s.size()); }
};

}  // namespace mirrorcal::datasets
