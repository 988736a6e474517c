#pragma once
// Shared by the fuzz targets: the input written to a file (the loaders take paths) in a private
// temporary directory of this process, removed at exit. Every loader's contract is "returns or
// throws mirrorcal::InputError"; any other exception escapes LLVMFuzzerTestOneInput and
// libFuzzer reports it as a crash (uncaught exception -> abort), as are sanitizer findings.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

namespace mirrorcal::fuzz {

inline const std::filesystem::path& ScratchDir() {
  static const std::filesystem::path dir = [] {
    const char* base = std::getenv("TMPDIR");
    std::string tmpl = std::string(base && *base ? base : "/tmp") + "/mirrorcal-fuzz-XXXXXX";
    if (!::mkdtemp(tmpl.data())) std::abort();
    std::atexit([] { std::error_code ec; std::filesystem::remove_all(ScratchDir(), ec); });
    return std::filesystem::path(tmpl);
  }();
  return dir;
}

// Writes the input to `name` inside the scratch directory (plainly: the atomic writer is not
// under test here) and returns its path.
inline std::string WriteInput(const std::string& name, const std::uint8_t* data, std::size_t size) {
  const std::string path = (ScratchDir() / name).string();
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) std::abort();
  if (size > 0 && std::fwrite(data, 1, size, f) != size) std::abort();
  std::fclose(f);
  return path;
}

}  // namespace mirrorcal::fuzz
