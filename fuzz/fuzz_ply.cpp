// PLY clouds: ReadCloud (".ply").
#include "fuzz_common.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/geometry/error.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = mirrorcal::fuzz::WriteInput("cloud.ply", data, size);
  try {
    int w = 0, h = 0;
    const mirrorcal::Points3 P = mirrorcal::datasets::ReadCloud(path, &w, &h);
    if (P.cols() != w || h != 1) std::abort();
  } catch (const mirrorcal::InputError&) {
  }
  return 0;
}
