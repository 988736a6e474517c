#pragma once
// Counter-based random numbers (internal). Every random choice in the simulator is a pure
// function of (seed, stream, counter), so results never depend on thread count or order:
// SplitMix64's finaliser (Steele, Lea, Flood 2014, "Fast splittable pseudorandom number
// generators") applied to a combined key.

#include <cmath>
#include <cstdint>

#include "mirrorcal/datasets/random.hpp"

namespace mirrorcal::datasets::internal {

using datasets::HashCombine;
using datasets::Mix64;

// Uniform in (0, 1): the top 53 bits, offset by half an ulp so that log(u) is finite.
inline double ToUniform(std::uint64_t h) {
  return (static_cast<double>(h >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}

inline double UniformAt(std::uint64_t key, std::uint64_t counter) {
  return ToUniform(HashCombine(key, counter));
}

// The counter-th output of the SplitMix64 sequence seeded with `key` (one mix per number): the
// per-pixel streams of the simulator, counter = 2 * pixel + stream.
inline double SplitMixUniform(std::uint64_t key, std::uint64_t counter) {
  return ToUniform(Mix64(key + counter * 0x9e3779b97f4a7c15ULL));
}

// Standard normal quantile Phi^-1(p), p in (0, 1): P. J. Acklam's rational approximation
// (relative error < 1.15e-9). One uniform per normal deviate, and no transcendental function in
// the central 95 % of p: several times cheaper than Box-Muller's log, sqrt and cos.
inline double NormalQuantile(double p) {
  constexpr double a0 = -3.969683028665376e+01, a1 = 2.209460984245205e+02,
                   a2 = -2.759285104469687e+02, a3 = 1.383577518672690e+02,
                   a4 = -3.066479806614716e+01, a5 = 2.506628277459239e+00;
  constexpr double b0 = -5.447609879822406e+01, b1 = 1.615858368580409e+02,
                   b2 = -1.556989798598866e+02, b3 = 6.680131188771972e+01,
                   b4 = -1.328068155288572e+01;
  constexpr double c0 = -7.784894002430293e-03, c1 = -3.223964580411365e-01,
                   c2 = -2.400758277161838e+00, c3 = -2.549732539343734e+00,
                   c4 = 4.374664141464968e+00, c5 = 2.938163982698783e+00;
  constexpr double d0 = 7.784695709041462e-03, d1 = 3.224671290700398e-01,
                   d2 = 2.445134137142996e+00, d3 = 3.754408661907416e+00;
  constexpr double p_low = 0.02425;
  if (p < p_low || p > 1.0 - p_low) {
    const double q = std::sqrt(-2.0 * std::log(p < p_low ? p : 1.0 - p));
    const double x = (((((c0 * q + c1) * q + c2) * q + c3) * q + c4) * q + c5) /
                     ((((d0 * q + d1) * q + d2) * q + d3) * q + 1.0);
    return p < p_low ? x : -x;
  }
  const double q = p - 0.5, r = q * q;
  return (((((a0 * r + a1) * r + a2) * r + a3) * r + a4) * r + a5) * q /
         (((((b0 * r + b1) * r + b2) * r + b3) * r + b4) * r + 1.0);
}

}  // namespace mirrorcal::datasets::internal
