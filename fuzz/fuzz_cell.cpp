// The cell file: ParseCell from memory, and LoadCell of the same bytes from a file. A cell
// that parses must also survive its own round trip (CellToYaml -> ParseCell).
#include "fuzz_common.hpp"
#include "mirrorcal/datasets/cell.hpp"
#include "mirrorcal/geometry/error.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const mirrorcal::datasets::CellConfig c = mirrorcal::datasets::ParseCell(text, "<fuzz>");
    // What the emitter writes, the parser must read back.
    mirrorcal::datasets::ParseCell(mirrorcal::datasets::CellToYaml(c), "<round trip>");
  } catch (const mirrorcal::InputError&) {
  }
  try {
    mirrorcal::datasets::LoadCell(mirrorcal::fuzz::WriteInput("cell.yaml", data, size));
  } catch (const mirrorcal::InputError&) {
  }
  return 0;
}
