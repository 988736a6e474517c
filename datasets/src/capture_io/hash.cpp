// HashCapture: the content hash calibration files record to identify their input captures.
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "common.hpp"
#include "manifest.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/datasets/random.hpp"

namespace mirrorcal::datasets {
namespace {

// Hashes the bytes of `path` as they stream in, preceded by their count (little-endian
// uint64).
void UpdateWithFile(Fnv1a64* h, const std::string& path, std::vector<char>* chunk) {
  internal::FileReader in(path);
  const std::uint64_t len = in.remaining();
  h->Update(&len, sizeof(len));
  std::uint64_t seen = 0;
  for (std::size_t got; (got = in.Read(chunk->data(), chunk->size())) > 0; seen += got)
    h->Update(chunk->data(), got);
  if (seen != len) internal::Fail(path, "<file>", "the file changed while it was hashed");
}

}  // namespace

std::string HashCapture(const std::string& dir) {
  const internal::Manifest m = internal::ParseManifest(dir);
  const std::string src = internal::ManifestPath(dir);
  std::vector<char> chunk(internal::kChunkBytes);
  Fnv1a64 h;
  {
    // The manifest's bytes without a length prefix.
    internal::FileReader in(src);
    for (std::size_t got; (got = in.Read(chunk.data(), chunk.size())) > 0;)
      h.Update(chunk.data(), got);
  }
  for (std::size_t i = 0; i < m.scans.size(); ++i) {
    const std::string cloud_path = (std::filesystem::path(dir) / m.scans[i].cloud).string();
    if (const std::string why = NotRegularFileReason(cloud_path); !why.empty())
      internal::Fail(src, internal::Indexed("scans", i) + ".cloud",
                     "cloud file '" + cloud_path + "' " + why);
    // Path and content are each prefixed by their length so that concatenation boundaries
    // cannot collide.
    const std::uint64_t path_len = m.scans[i].cloud.size();
    h.Update(&path_len, sizeof(path_len));
    h.Update(m.scans[i].cloud);
    UpdateWithFile(&h, cloud_path, &chunk);
  }
  char buf[32];
  std::snprintf(buf, sizeof(buf), "fnv1a64:%016llx", static_cast<unsigned long long>(h.h));
  return buf;
}

}  // namespace mirrorcal::datasets
