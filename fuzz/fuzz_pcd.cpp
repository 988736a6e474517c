// PCD clouds and truth files: ReadCloud (".pcd") and ReadTruth share the header parser, each
// with its own field checks.
#include "fuzz_common.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/geometry/error.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = mirrorcal::fuzz::WriteInput("cloud.pcd", data, size);
  try {
    int w = 0, h = 0;
    const mirrorcal::Points3 P = mirrorcal::datasets::ReadCloud(path, &w, &h);
    if (P.cols() != static_cast<Eigen::Index>(w) * h) std::abort();
  } catch (const mirrorcal::InputError&) {
  }
  try {
    int w = 0, h = 0;
    const mirrorcal::datasets::ScanTruth t = mirrorcal::datasets::ReadTruth(path, &w, &h);
    if (t.label.size() != static_cast<std::size_t>(w) * static_cast<std::size_t>(h)) std::abort();
  } catch (const mirrorcal::InputError&) {
  }
  return 0;
}
