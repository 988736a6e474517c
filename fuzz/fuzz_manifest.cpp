// The capture manifest: the input is capture.yaml of a capture directory that also holds two
// small valid clouds (scan_000.pcd 2 x 2, scan_001.ply 4 vertices) and a truth file, so that
// mutated manifests reach the cloud checks (dimensions, paths, truth). LoadCapture with and
// without truth, and HashCapture.
#include "fuzz_common.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace {

const std::string& CaptureDir() {
  static const std::string dir = [] {
    namespace fs = std::filesystem;
    const fs::path d = mirrorcal::fuzz::ScratchDir() / "capture";
    fs::create_directories(d);
    const std::string pcd =
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 2\n"
        "POINTS 4\nDATA ascii\n0 0 1\n0.1 0 1\n0 0.1 1\nnan nan nan\n";
    const std::string truth =
        "VERSION 0.7\nFIELDS label via_mirror mirror_index\nSIZE 4 1 2\nTYPE I U I\n"
        "WIDTH 2\nHEIGHT 2\nDATA ascii\n0 0 -1\n1 1 0\n-1 0 -1\n2 0 -1\n";
    const std::string ply =
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
        "property float z\nend_header\n0 0 1\n0.1 0 1\n0 0.1 1\n0.1 0.1 1\n";
    auto put = [&](const char* name, const std::string& s) {
      mirrorcal::fuzz::WriteInput(std::string("capture/") + name,
                                  reinterpret_cast<const std::uint8_t*>(s.data()), s.size());
    };
    put("scan_000.pcd", pcd);
    put("scan_000.truth.pcd", truth);
    put("scan_001.ply", ply);
    return d.string();
  }();
  return dir;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string& dir = CaptureDir();
  mirrorcal::fuzz::WriteInput("capture/capture.yaml", data, size);
  for (const bool truth : {false, true}) {
    try {
      mirrorcal::datasets::LoadOptions o;
      o.load_truth = truth;
      const mirrorcal::datasets::Capture c = mirrorcal::datasets::LoadCapture(dir, o);
      if (c.scans.empty()) std::abort();
    } catch (const mirrorcal::InputError&) {
    }
  }
  try {
    mirrorcal::datasets::HashCapture(dir);
  } catch (const mirrorcal::InputError&) {
  }
  return 0;
}
