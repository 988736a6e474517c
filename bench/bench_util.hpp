#pragma once
// Small helpers shared by the whole-pipeline benchmark apps: summary statistics over runs and
// the machine description they print with their configuration. Not installed.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

namespace mirrorcal::bench {

inline double Median(std::vector<double> v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// Linear interpolation between order statistics (the "type 7" quantile of R and NumPy).
inline double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const std::size_t lo = static_cast<std::size_t>(std::floor(pos));
  const std::size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

inline double Max(const std::vector<double>& v) {
  return v.empty() ? std::numeric_limits<double>::quiet_NaN()
                   : *std::max_element(v.begin(), v.end());
}

inline double Mean(const std::vector<double>& v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  double s = 0.0;
  for (double x : v) s += x;
  return s / static_cast<double>(v.size());
}

// Sample standard deviation (N - 1).
inline double Std(const std::vector<double>& v) {
  if (v.size() < 2) return std::numeric_limits<double>::quiet_NaN();
  const double m = Mean(v);
  double s = 0.0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / static_cast<double>(v.size() - 1));
}

inline double Rms(const std::vector<double>& v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  double s = 0.0;
  for (double x : v) s += x * x;
  return std::sqrt(s / static_cast<double>(v.size()));
}

inline const char* PassFail(bool ok) { return ok ? "PASS" : "FAIL"; }

// Opens the file of --csv for writing; false, with the reason on stderr, when it cannot be.
inline bool OpenCsv(const std::string& path, std::ofstream* out) {
  out->open(path);
  if (*out) return true;
  std::fprintf(stderr, "--csv: cannot write '%s'\n", path.c_str());
  return false;
}

// The first line of a file, or with `key` the value of the first line starting with it
// ("model name : ..." in /proc/cpuinfo).
inline std::string ReadFirstLine(const char* path, const char* key = nullptr) {
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    if (!key || line.rfind(key, 0) == 0) {
      if (key) {
        const auto colon = line.find(':');
        if (colon != std::string::npos) line = line.substr(colon + 1);
        line.erase(0, line.find_first_not_of(" \t"));
      }
      return line;
    }
  }
  return "unknown";
}

inline std::string Hostname() {
  char buf[256] = {};
  if (gethostname(buf, sizeof(buf) - 1) != 0) return "unknown";
  return buf;
}

}  // namespace mirrorcal::bench
