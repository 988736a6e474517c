// The calibration file: LoadCalibrationFile.
#include "fuzz_common.hpp"
#include "mirrorcal/calib/calibration_file.hpp"
#include "mirrorcal/geometry/error.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = mirrorcal::fuzz::WriteInput("calibration.yaml", data, size);
  try {
    mirrorcal::calib::LoadCalibrationFile(path);
  } catch (const mirrorcal::InputError&) {
  }
  return 0;
}
